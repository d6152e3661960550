"""Firmware in the loop: the compiled ``firmware.elf`` on simavr, on the simulated arm (Section 4.2).

A :class:`FirmwareDevice` runs ``hardware/simavr/harness.c`` (built by ``make -C hardware/firmware
sim``): an ATmega328P at 16 MHz executing the real firmware, two MPU6050 on its TWI bus, its UART
on a pseudo-terminal, or with ``link="tcp"`` on ``socket://127.0.0.1:PORT`` (``path``, the port
``hardware run`` opens).  This module owns the physics:
every tick (2 ms of AVR time by default) the harness reports the H-bridge outputs (PWM duty of D9/D10, direction
pins) and waits; the device steps its :class:`~teleop_drake.hardware.emulator.EmulatedArm` (the
simulation's Drake plant with motor and IMU models, the same as the Python emulator's) by the AVR
time elapsed, and answers with the IMUs' physical readings, which the harness turns into MPU6050
registers at the full-scale ranges the firmware programmed.

Like the Python emulator, the arm is held at its start pose until the firmware enables its motors
(ENABLE(1), read from the firmware's ``enabled`` variable) and re-armed when it disables them.
``reset_at``: reset the AVR that many seconds after the release (a device reset mid-run).
``host_gate_ms`` (tests, with ``hardware run --pace device``): while the motors are enabled the
AVR runs at most that far past the host's last byte, then waits for the host (harness.c).
"""

from __future__ import annotations

import collections
import os
import shutil
import struct
import subprocess
import threading
import time

import numpy as np

from teleop_drake.errors import ConfigError

from . import protocol as p
from .device_link import LINKS
from .emulator import OPERATOR_HOLD

F_CPU = 16_000_000
TICK = struct.Struct("<c2BBIQ2fQIIII2I4BI")      # harness.c struct tick_msg (version 2: imu_lag last)
STATS = struct.Struct("<c3xIIQQQQQI")            # harness.c struct stats_msg, then u32 hist[64]
STATS_SIZE = STATS.size + 4 * 64
HELLO_SIZE = 68
#: ``stats["imu_lag_ticks"][k]``: ticks with the motors enabled at which the physics' last IMU answer
#: was k ticks old (the last bin: that many or more); harness.c's ``--max-lag`` bounds it.
IMU_LAG_BINS = 8
# fc_decoder_t on the AVR (frame_codec.h; no padding): buf[FC_MAX_FRAME], n, then five uint32 counters
DECODER_LAYOUT = struct.Struct(f"<{p.MAX_FRAME}sBIIIII")   # fc_decoder_t: buf[FC_MAX_FRAME], n, 5 counters
DECODER_FIELDS = ("frames", "crc_errors", "length_errors", "payload_errors", "skipped")


def firmware_symbols(elf: str) -> dict:
    """{name: (address, size)} of the ELF's symbols (``avr-nm``); data addresses are data-space
    offsets (0x800000 removed), text addresses flash byte addresses."""
    nm = shutil.which("avr-nm")
    if nm is None:
        raise RuntimeError("avr-nm not found (apt-get install binutils-avr gcc-avr)")
    out = subprocess.run([nm, "-S", elf], capture_output=True, text=True, check=True).stdout
    symbols = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4:
            addr, size, _, name = parts
        elif len(parts) == 3:
            addr, _, name = parts
            size = "0"
        else:
            continue
        a = int(addr, 16)
        symbols[name] = (a - 0x800000 if a >= 0x800000 else a, int(size, 16))
    return symbols


def find_harness(elf: str, harness: str | None = None) -> str:
    """The harness binary: ``harness``, else ``$TELEOP_SIMAVR_HARNESS``, else ``simavr_harness``
    next to the ELF (``make -C hardware/firmware sim`` builds both into ``build/``)."""
    for path in (harness, os.environ.get("TELEOP_SIMAVR_HARNESS"),
                 os.path.join(os.path.dirname(os.path.abspath(elf)), "simavr_harness")):
        if path and os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    raise ConfigError("--firmware", f"no simavr harness next to {elf}: build it with "
                                    "make -C hardware/firmware sim (needs libsimavr-dev, libelf-dev)")


class FirmwareDevice:
    """One arm of Section 4.2: the firmware in simavr, its peripherals, and an EmulatedArm
    (eqs. (1)–(2) on the simulation's plant; see the module doc).

    ``start()`` spawns the harness and serves in a daemon thread; ``stop()`` ends both.  ``ticks``
    keeps (AVR time s, duty[2], bridge modes[2], last host byte time s) of every 1 ms tick when
    ``record`` is set (tests, benchmarks).  ``tick_us``: physics step and MPU6050 register update
    period in AVR microseconds (default 2000, one per firmware sample; the chip's own output rate
    is 1 kHz).  ``speed``: AVR time per wall-clock time (0 = as
    fast as simavr runs); ``lockstep``: the AVR waits for the physics after every tick
    (deterministic, slower), else it runs on with the latest IMU readings (at most a tick old).
    """

    def __init__(self, elf: str, arm, name: str = "arm", harness: str | None = None, speed: float = 1.0,
                 reset_at: float | None = None, record: bool = False, lockstep: bool = False,
                 tick_us: int = 2000, host_gate_ms: float = 0.0, link: str = "pty"):
        if arm.n != 2:
            raise ConfigError("arm", f"the firmware drives 2 joints, the arm has {arm.n}")
        self.elf = elf
        self.arm = arm
        self.n = 2
        self.name = name
        self.harness = find_harness(elf, harness)
        self.speed = float(speed)
        self.lockstep = bool(lockstep)
        self.tick_us = int(tick_us)
        self.host_gate_us = int(round(host_gate_ms * 1000))
        if link not in LINKS:
            raise ConfigError("--link", f"must be one of {', '.join(LINKS)}, got {link!r}")
        self.link = link
        self.reset_at = reset_at
        self.symbols = firmware_symbols(elf)
        for needed in ("loop", "_ZL7enabled", "_ZL7decoder"):
            if needed not in self.symbols:
                raise ConfigError("--firmware", f"{elf} has no symbol {needed}: not this project's firmware?")
        size = self.symbols["_ZL7decoder"][1]
        if size != DECODER_LAYOUT.size:
            raise ConfigError("--firmware", f"fc_decoder_t is {size} bytes on the AVR, expected {DECODER_LAYOUT.size}")
        self.path = ""
        self.proc: subprocess.Popen | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._write_lock = threading.Lock()
        self._waiting: collections.deque = collections.deque()
        self._failure = ""
        self.enabled = False
        self.t_release: float | None = None     # AVR time of the latest release
        self.avr_time = 0.0
        self.last_tick = None
        self.truth: list | None = None
        self.ticks: list | None = [] if record else None
        self._reset_done = False
        self.stats = {"ticks": 0, "enables": 0, "rearms": 0, "resets": 0, "rx_bytes": 0, "tx_bytes": 0,
                      "tx_dropped": 0, "max_abs_duty": 0.0, "imu_lag_ticks": [0] * (IMU_LAG_BINS + 1)}

    # ---- life cycle --------------------------------------------------------------------------
    def start(self) -> "FirmwareDevice":
        """Spawn the harness (it prints its pty) and serve the lock-step physics in a thread."""
        cmd = [self.harness, self.elf, "--speed", repr(self.speed), "--tick-us", str(self.tick_us),
               "--loop", str(self.symbols["loop"][0]),
               "--watch", str(self.symbols["_ZL7enabled"][0])] + (["--lockstep"] if self.lockstep else []) \
            + (["--host-gate-us", str(self.host_gate_us)] if self.host_gate_us else []) \
            + (["--tcp"] if self.link == "tcp" else [])
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     bufsize=0)
        hello = self._read(HELLO_SIZE)
        if hello[:1] != b"H":
            raise RuntimeError(f"{self.name}: the simavr harness did not start: {self._stderr()}")
        self.path = hello[4:].split(b"\0", 1)[0].decode()
        self._thread = threading.Thread(target=self._run, name=f"firmware-{self.name}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Keep the firmware's final decoder counters and loop timing in ``stats``, quit the
        harness and join the thread (idempotent)."""
        if self.alive() and not self._stop.is_set():
            try:
                self.stats["decoder"] = self.decoder_counters()
                self.stats["loop"] = {k: v for k, v in self.loop_stats().items() if k != "hist"}
            except RuntimeError:
                pass
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait(timeout=5.0)
            for stream in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
                try:
                    stream.close()
                except OSError:
                    pass

    def alive(self) -> bool:
        """True while the harness and the physics thread run."""
        return self.proc is not None and self.proc.poll() is None and (self._thread is None or self._thread.is_alive())

    def failure(self) -> str:
        """Why the device stopped ('' if it did not)."""
        if self._failure:
            return self._failure
        if self.proc is not None and self.proc.poll() is not None:
            return f"{self.name}: harness exited with {self.proc.returncode}: {self._stderr()}"
        return ""

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # ---- requests (answered on the harness's output, in order) --------------------------------
    def _send(self, data: bytes) -> None:
        with self._write_lock:
            self.proc.stdin.write(data)

    def _request(self, cmd: bytes, answer: bool, timeout: float = 10.0):
        box: list = []
        done = threading.Event()
        with self._write_lock:
            if answer:
                self._waiting.append((done, box))
            self.proc.stdin.write(cmd)
        if not answer:
            return None
        if not done.wait(timeout):
            raise RuntimeError(f"{self.name}: the harness did not answer ({self.failure()})")
        return box[0]

    def peek(self, addr: int, size: int) -> bytes:
        """Bytes of the AVR's data space (SRAM, I/O registers)."""
        return self._request(b"P" + struct.pack("<HH", addr, size), True)

    def poke(self, addr: int, data: bytes) -> None:
        """Write bytes into the AVR's data space."""
        self._request(b"W" + struct.pack("<HH", addr, len(data)) + bytes(data), False)

    def reset(self) -> None:
        """Power-on reset of the AVR (the firmware reboots: STATUS(BOOT))."""
        self.stats["resets"] += 1
        self._request(b"R", False)

    def loop_stats(self) -> dict:
        """Cycles of the firmware's loop() iterations (16 MHz): all, and those that sampled the
        IMUs (they used the TWI bus); ``hist``: sample iterations per 1024-cycle bin, from which
        ``sample_cycles_p50`` / ``p99`` (upper bin edges).  ``slips``: times the AVR fell more
        than 50 ms behind the wall clock."""
        raw = self._request(b"S", True)
        tag, loops, sample_loops, lsum, lmax, ssum, smax, imax, slips = STATS.unpack_from(raw)
        hist = list(struct.unpack_from("<64I", raw, STATS.size))
        cum = np.cumsum(hist)

        def quantile(f):
            return int((np.searchsorted(cum, f * cum[-1]) + 1) * 1024) if cum[-1] else float("nan")

        return {"loops": loops, "loop_cycles_mean": lsum / loops if loops else float("nan"),
                "loop_cycles_max": lmax, "sample_loops": sample_loops,
                "sample_cycles_mean": ssum / sample_loops if sample_loops else float("nan"),
                "sample_cycles_p50": quantile(0.5), "sample_cycles_p99": quantile(0.99),
                "sample_cycles_max": smax, "other_cycles_max": imax, "slips": slips, "hist": hist,
                "f_cpu": F_CPU}

    def decoder_counters(self) -> dict:
        """The firmware's own frame decoder (``fc_decoder_t decoder``) read from SRAM."""
        addr, size = self.symbols["_ZL7decoder"]
        _, pending, *counts = DECODER_LAYOUT.unpack(self.peek(addr, size))
        return {"pending": pending, **dict(zip(DECODER_FIELDS, counts))}

    def reset_decoder(self) -> None:
        """Zero the firmware's decoder (its state after fc_decoder_init)."""
        addr, size = self.symbols["_ZL7decoder"]
        self.poke(addr, bytes(size))

    def wait_ticks(self, count: int, timeout: float = 30.0) -> None:
        """Block until ``count`` more ticks (ms of AVR time) have run."""
        target = self.stats["ticks"] + count
        end = time.perf_counter() + timeout
        while self.stats["ticks"] < target:
            if time.perf_counter() > end or not self.alive():
                raise RuntimeError(f"{self.name}: the firmware stopped ticking ({self.failure()})")
            time.sleep(0.002)

    # ---- the lock-step loop --------------------------------------------------------------------
    def _read(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self.proc.stdout.read(n - len(data))
            if not chunk:
                raise EOFError(f"{self.name}: harness closed its output: {self._stderr()}")
            data += chunk
        return data

    def _stderr(self) -> str:
        if self.proc is None or self.proc.poll() is None:
            return "(running)"
        try:
            return self.proc.stderr.read().decode(errors="replace").strip().splitlines()[-1]
        except (OSError, IndexError, ValueError):
            return "(no message)"

    def _run(self) -> None:
        try:
            last_cycle = None
            while not self._stop.is_set():
                tag = self._read(1)
                if tag == b"T":
                    tick = TICK.unpack(tag + self._read(TICK.size - 1))
                    self._on_tick(tick, last_cycle)
                    last_cycle = tick[5]
                    self._send(b"I" + self._imu_bytes())
                elif tag == b"p":
                    head = self._read(2)
                    self._answer(self._read(head[0] | head[1] << 8))
                elif tag == b"s":
                    self._answer(tag + self._read(STATS_SIZE - 1))
                else:
                    raise RuntimeError(f"unexpected record 0x{tag[0]:02x} from the harness")
            self._send(b"Q")
        except (EOFError, BrokenPipeError, ValueError, OSError) as exc:
            if not self._stop.is_set():
                self._failure = f"{self.name}: {exc}"
        except Exception as exc:  # noqa: BLE001 - reported by failure()
            self._failure = f"{self.name}: {type(exc).__name__}: {exc}"
            raise

    def _answer(self, data: bytes) -> None:
        with self._write_lock:
            done, box = self._waiting.popleft()
        box.append(data)
        done.set()

    def _imu_bytes(self) -> bytes:
        return struct.pack("<12f", *self.arm.imu_physical().ravel())

    def _on_tick(self, tick, last_cycle) -> None:
        (_, mode0, mode1, _state, _seq, cycle, duty0, duty1, last_rx, rx, tx, dropped, _resets,
         _r0, _r1, en, _w1, _w2, _w3, imu_lag) = tick
        self.last_tick = tick
        now = cycle / F_CPU
        dt = 0.0 if last_cycle is None else (cycle - last_cycle) / F_CPU
        self.avr_time = now
        enabled = bool(en)
        if enabled and not self.enabled:
            self.stats["enables"] += 1
            if self.t_release is None:
                self.t_release = now
                self._reset_done = False
                self.arm.release(OPERATOR_HOLD)
        elif self.enabled and not enabled and self.t_release is not None:
            self.arm.rearm()
            self.t_release = None
            self.stats["rearms"] += 1
        self.enabled = enabled
        duty = (duty0 * 1000.0, duty1 * 1000.0)
        # per joint: a coasting bridge (both inputs low) gives no torque, a driven one the motor law
        self.arm.step(dt, duty, (mode0 != 0, mode1 != 0))
        if self.t_release is not None and self.reset_at is not None and not self._reset_done \
                and now - self.t_release >= self.reset_at:
            self._reset_done = True
            self.reset()
        if enabled:  # how old the MPU6050 registers were at this tick, in ticks (0 in lock-step)
            self.stats["imu_lag_ticks"][min(imu_lag, IMU_LAG_BINS)] += 1
        self.stats.update(ticks=self.stats["ticks"] + 1, rx_bytes=rx, tx_bytes=tx, tx_dropped=dropped,
                          max_abs_duty=max(self.stats["max_abs_duty"], abs(duty[0]), abs(duty[1])))
        if self.ticks is not None:
            self.ticks.append((now, duty[0], duty[1], mode0, mode1, last_rx / F_CPU, int(enabled)))
        if self.truth is not None and self.t_release is not None:
            self.truth.append((self.arm.t, *self.arm.q, *self.arm.v, now))

    def save_truth(self, path: str) -> None:
        """Write the recorded true trajectory: ``t`` (s since release), ``q``, ``v``, and
        ``t_device`` (AVR time since power-on, s: the clock of the SAMPLE frames' t_us)."""
        data = np.asarray(self.truth or [], dtype=float).reshape(-1, 6)
        np.savez(path, t=data[:, 0], q=data[:, 1:3], v=data[:, 3:5], t_device=data[:, 5])


def make_firmware_devices(elf: str, config=None, count: int = 2, seed: int = 0, forces: bool = True,
                          reset_at: float | None = None, speed: float = 1.0, harness: str | None = None,
                          record: bool = False, host_gate_ms: float = 0.0, lockstep: bool = False,
                          link: str = "pty") -> list:
    """Firmware-in-the-loop devices (Section 4.2) named local/remote on the same arms as
    :func:`teleop_drake.hardware.cli.make_emulated_devices` (simulation plant, true masses,
    start poses and scenario forces of ``config``)."""
    from .emulated_arms import make_emulated_arms

    if not os.path.isfile(elf):
        raise ConfigError("--firmware", f"no such file: {elf} (build it: make -C hardware/firmware sim)")
    arms = make_emulated_arms(config, count, seed=seed, forces=forces)
    return [FirmwareDevice(elf, arm, name, harness=harness, speed=speed, reset_at=reset_at, record=record,
                           host_gate_ms=host_gate_ms, lockstep=lockstep, link=link) for name, arm in arms.items()]
