"""How well the serial links carried a run (docs/hardware.md, "Load"; hardware/PROTOCOL.md), and
repeated log lines printed once with a count.

``link_quality`` turns each arm's counters into rates -- frames lost on the way to the host (SEQ
gaps) per frame the device sent, bad frames the host received (CRC, length, payload errors) per
frame, bad frames the device received from the host (its STATUS rx-errors) per frame the host
sent, the samples per second of device time -- and judges them against
``HardwareConfig.max_lost_rate`` / ``max_bad_frame_rate`` and 90 % of the 500 Hz sample rate: a
run outside any is ``degraded`` (exit 4), like one that kept too few periods on time.

:class:`RepeatFilter` sits on the ``teleop_drake.hardware`` logger during a run: a message that
repeats (the same text with its numbers masked: a pulled cable fails every read) is printed the
first time only; :meth:`RepeatFilter.summary` gives one line per repeated message with its count.
"""

import logging
import re

_NUMBER = re.compile(r"[-+]?\d+(\.\d+)?")


def _rate(count: int, total: int) -> float:
    return float(count) / total if total > 0 else 0.0


SAMPLE_RATE = 500.0    # SAMPLE frames per second of device time (the firmware's 2 ms loop)


def link_quality(stats: dict, max_lost_rate: float, max_bad_frame_rate: float, min_sample_share: float = 0.9) -> dict:
    """{"arms": {side: rates and counts}, thresholds, "degraded", "message"} from ``{side:
    ArmLink.stats()}`` (module doc); also the samples received per second of the device's own
    clock, which must be at least ``min_sample_share`` of 500 Hz (a device that skips its loop,
    e.g. an emulated one starved of CPU, sends fewer without a SEQ gap)."""
    arms, bad_words = {}, []
    for side, s in stats.items():
        bad_in = s["crc_errors"] + s["length_errors"] + s["payload_errors"]
        received = s["samples"] + len(s.get("statuses", [])) + bad_in
        lost = s["dropped_frames"]
        rates = {"lost_rate": _rate(lost, received + lost),
                 "bad_frame_rate": _rate(bad_in, received),
                 "device_bad_frame_rate": _rate(s["device_rx_errors"], s["frames_sent"]),
                 "lost_frames": lost, "bad_frames": bad_in, "device_bad_frames": s["device_rx_errors"]}
        span = s.get("device_seconds", 0.0)
        rates["sample_rate_hz"] = (s["samples"] - 1) / span if span > 1.0 else None
        arms[side] = rates
        if rates["sample_rate_hz"] is not None and rates["sample_rate_hz"] < min_sample_share * SAMPLE_RATE:
            bad_words.append(f"{side}: {rates['sample_rate_hz']:.0f} samples per second of device time "
                             f"(< {min_sample_share * 100:g} % of {SAMPLE_RATE:g}: the device skipped its loop)")
        if rates["lost_rate"] > max_lost_rate:
            bad_words.append(f"{side}: {lost} frames lost ({rates['lost_rate'] * 100:.2f} % > "
                             f"{max_lost_rate * 100:g} %, hardware.max_lost_rate)")
        for key, what in (("bad_frame_rate", "bad frames from the device"),
                          ("device_bad_frame_rate", "bad frames at the device")):
            if rates[key] > max_bad_frame_rate:
                count = rates["bad_frames" if key == "bad_frame_rate" else "device_bad_frames"]
                bad_words.append(f"{side}: {count} {what} ({rates[key] * 100:.2f} % > "
                                 f"{max_bad_frame_rate * 100:g} %, hardware.max_bad_frame_rate)")
    message = ("degraded link: " + "; ".join(bad_words) + ": check the cable, the USB port and the "
               "ground (docs/hardware.md)") if bad_words else ""
    return {"arms": arms, "max_lost_rate": max_lost_rate, "max_bad_frame_rate": max_bad_frame_rate,
            "min_sample_rate_hz": min_sample_share * SAMPLE_RATE,
            "degraded": bool(bad_words), "message": message}


class RepeatFilter(logging.Filter):
    """Pass a log message the first time, count its repeats (module doc)."""

    def __init__(self):
        super().__init__()
        self.counts: dict = {}
        self.first: dict = {}

    def filter(self, record: logging.LogRecord) -> bool:
        """True for the first record of its kind (its text with the numbers masked)."""
        text = record.getMessage()
        key = (record.levelno, _NUMBER.sub("#", text))
        self.counts[key] = self.counts.get(key, 0) + 1
        if key in self.first:
            return False
        self.first[key] = text
        return True

    def summary(self) -> list[str]:
        """One line per message seen more than once: its first text and how often it came."""
        return [f"{self.first[key]} (repeated {count - 1} more times)" for key, count in self.counts.items()
                if count > 1]


class repeats_once:
    """``with repeats_once(logger) as f:`` installs a :class:`RepeatFilter` on the logger and its
    handlers' output; at exit removes it and logs the summary lines (once each)."""

    def __init__(self, logger: logging.Logger):
        self.logger = logger
        self.filter = RepeatFilter()

    def __enter__(self) -> RepeatFilter:
        self.logger.addFilter(self.filter)
        return self.filter

    def __exit__(self, *exc) -> None:
        self.logger.removeFilter(self.filter)
        for line in self.filter.summary():
            self.logger.warning("%s", line)
