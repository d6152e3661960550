"""n <= 4 joints end to end, and bad frames / lost samples that count (issue items 8 and 9)."""

import json
import logging
import os

import pytest
import serial

from teleop_drake.config import load_config
from teleop_drake.hardware import cli
from teleop_drake.hardware.emulator import FaultConfig
from teleop_drake.hardware.link_quality import link_quality, repeats_once
from teleop_drake.hardware.serial_arm import ArmLink

from .test_cli import call

DATA = os.path.join(os.path.dirname(__file__), "data")
QUICK = ("calibration_time: 0.3\nstartup_timeout: 2.0\nstale_after: 0.1\nmin_on_time: 0.0\nsample_timeout: 2.0\n"
         "starved_after: 1.5\nmax_lost_rate: 1.0\nmin_sample_share: 0.0\n")     # a loaded machine: only bad frames judged
RELAXED = QUICK + "max_bad_frame_rate: 1.0\n"


def _pair(config, **kw):
    devices = cli.make_emulated_devices(config, **kw)
    for dev in devices:
        dev.WATCHDOG = 2.0
        dev.start()
    return devices


def test_a_four_joint_arm_runs(tmp_path, capsys):
    """PROTOCOL.md allows n <= 4: a 4-joint arm's LIMITS (33 bytes) ended in ``ProtocolError: payload of 33
    bytes exceeds 32``.  The whole loop (dry run: zero torque, arms held) with 4 joints completes."""
    scenario = tmp_path / "four.yaml"
    scenario.write_text(f"name: four\narm: {{model_file: {DATA}/four_link_arm.urdf}}\n"
                        "initial: {q_l: [0, 0, 0, 0], q_r: [0, 0, 0, 0], v_l: [0, 0, 0, 0], v_r: [0, 0, 0, 0]}\n")
    hw = tmp_path / "hw.yaml"
    hw.write_text(RELAXED + "n_links: 4\nmount_sign: [1, 1, 1, 1]\n")
    devices = _pair(load_config(str(scenario)))
    try:
        rc = call(["hardware", "run", "--local", devices[0].path, "--remote", devices[1].path, "--config", str(scenario),
                   "--hardware-config", str(hw), "--duration", "0.5", "--dry-run", "--no-plot",
                   "--out", str(tmp_path / "run")])
    finally:
        for dev in devices:
            dev.stop()
    out = capsys.readouterr().out
    assert rc == 0, out
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["stop_reason"] == "completed"
    assert len(metrics["safety"]["q_max"]) == 4
    assert [dev.stats["commands"] > 50 for dev in devices] == [True, True]


def test_bad_frames_above_the_threshold_make_the_run_degraded(tmp_path, capsys):
    """3 % of the device's frames corrupted: before, the run ended ``completed``, exit 0."""
    hw = tmp_path / "hw.yaml"
    hw.write_text(QUICK)
    devices = _pair(load_config("scenario2"), faults=FaultConfig(corrupt_rate=0.03))
    try:
        rc = call(["hardware", "run", "--local", devices[0].path, "--remote", devices[1].path, "--duration", "0.8",
                   "--hardware-config", str(hw), "--no-plot", "--out", str(tmp_path / "run")])
    finally:
        for dev in devices:
            dev.stop()
    captured = capsys.readouterr()
    assert rc == 4, captured.out
    quality = json.loads((tmp_path / "run" / "metrics.json").read_text())["link_quality"]
    assert quality["degraded"] is True
    assert quality["arms"]["local"]["bad_frame_rate"] > quality["max_bad_frame_rate"]
    assert "degraded link" in captured.err and "hardware.max_bad_frame_rate" in captured.err


def test_link_quality_rates_and_thresholds():
    base = {"samples": 990, "statuses": ["boot"] * 10, "crc_errors": 0, "length_errors": 0, "payload_errors": 0,
            "dropped_frames": 0, "device_rx_errors": 0, "frames_sent": 1000}
    assert link_quality({"local": base}, 0.01, 0.001)["degraded"] is False
    lost = link_quality({"local": {**base, "dropped_frames": 20}}, 0.01, 0.001)
    assert lost["degraded"] and lost["arms"]["local"]["lost_rate"] == pytest.approx(20 / 1020)
    at_device = link_quality({"remote": {**base, "device_rx_errors": 37}}, 0.01, 0.001)
    assert at_device["degraded"] and "37 bad frames at the device" in at_device["message"]
    slow = link_quality({"local": {**base, "device_seconds": 7.0}}, 0.01, 0.001)     # 989 samples in 7 s
    assert slow["degraded"] and slow["arms"]["local"]["sample_rate_hz"] == pytest.approx(989 / 7.0)
    assert "skipped its loop" in slow["message"]
    assert not link_quality({"local": {**base, "device_seconds": 1.978}}, 0.01, 0.001)["degraded"]   # 500 Hz


class _Unplugged:
    """A port whose cable was pulled: every read fails."""

    in_waiting = property(lambda self: (_ for _ in ()).throw(serial.SerialException("device disconnected")))

    def write(self, data):
        raise serial.SerialException("device disconnected")

    def close(self):
        pass


def test_repeated_errors_are_printed_once_with_a_count():
    """A pulled cable: every poll fails (about 100 lines in 0.2 s before); now one line, then the count."""
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    logger = logging.getLogger("teleop_drake.hardware")
    logger.addHandler(handler)
    try:
        link = ArmLink("/dev/ttyACM9", "local", port=_Unplugged())
        with repeats_once(logger):
            for _ in range(100):
                link.poll()
    finally:
        logger.removeHandler(handler)
    texts = [r.getMessage() for r in records]
    assert sum("read from /dev/ttyACM9 failed" in t for t in texts) == 2       # the first, and the count
    assert texts[-1].endswith("(repeated 99 more times)")


def test_log_csv_has_duty_saturation_delays_and_an_optional_raw_imu_log(tmp_path, capsys):
    """Issue item 11: log.csv lacked the duty, the saturation flags and T_l / T_r; --imu-log writes
    every raw SAMPLE (500 Hz per arm) to imu.csv."""
    import csv

    import numpy as np

    from teleop_drake.station import delay_profiles

    hw = tmp_path / "hw.yaml"
    hw.write_text(RELAXED)
    config = load_config("scenario2")
    devices = _pair(config)
    try:
        rc = call(["hardware", "run", "--local", devices[0].path, "--remote", devices[1].path, "--duration", "1.0",
                   "--hardware-config", str(hw), "--no-plot", "--imu-log", "--out", str(tmp_path / "run")])
    finally:
        for dev in devices:
            dev.stop()
    assert rc == 0, capsys.readouterr().out
    with open(tmp_path / "run" / "log.csv") as fh:
        rows = list(csv.DictReader(fh))
    for col in ("duty_l0", "duty_r1", "flags_l", "sat_l", "limited_r", "T_l", "T_r"):
        assert col in rows[0], col
    t = np.array([float(r["t"]) for r in rows])
    profiles = delay_profiles(config)
    assert np.allclose([float(r["T_l"]) for r in rows], profiles["forward"].delay(t))
    assert np.allclose([float(r["T_r"]) for r in rows], profiles["backward"].delay(t))
    duty = np.array([[float(r[f"duty_{s}{j}"]) for s in "lr" for j in range(2)] for r in rows])
    assert np.abs(duty).max() > 50 and np.abs(duty).max() <= 800       # driven, within the duty limit
    assert {r["limited_l"] for r in rows} >= {"1"}                      # the ramp limits the first commands
    assert {r["sat_l"] for r in rows} <= {"0", "1"}
    with open(tmp_path / "run" / "imu.csv") as fh:
        imu = list(csv.DictReader(fh))
    per_arm = {arm: sum(r["arm"] == arm for r in imu) for arm in ("local", "remote")}
    assert min(per_arm.values()) > 500                                  # calibration + 1 s at 500 Hz
    assert set(imu[0]) == {"arm", "t_us", "ax0", "ay0", "gz0", "ax1", "ay1", "gz1"}
