"""An emulated arm device on a pseudo-terminal, speaking the firmware's protocol (PROTOCOL.md).

Each :class:`EmulatedDevice` opens a pty pair, and serves on its master side what the Arduino
firmware does: SAMPLE frames at a fixed rate (500 Hz), COMMAND duties saturated to the ENABLE
limit, a 100 ms command watchdog, STATUS frames (boot, enabled, disabled, watchdog).  Behind it
runs a simulated arm:

* dynamics of the paper's 2-link arm (Section 4, point masses, Christoffel Coriolis and corrected
  gravity of errata items 1-2), M(q) qddot + C(q, qdot) qdot + g(q) + b qdot = tau_motor + tau_ext,
  integrated with RK4 in 0.5 ms substeps in real time;
* the motor law of :mod:`.motor` (duty and shaft speed -> torque; zero torque while disabled);
* an MPU6050 per link, halfway along it: specific force (gravity plus the point's acceleration)
  in the chip frame, gyro z = absolute link rate, with bias, mounting error, white noise,
  quantisation to the firmware's full-scale ranges;
* optional external torques (a scenario's human/environment forces, a payload) as functions of
  time since the first ENABLE.

Fault injection (:class:`FaultConfig`): dropped sample frames, a corrupted byte, truncated frames,
a device that stops answering, and a reset mid-run.  Times are seconds after the first ENABLE(1).
``latency`` adds a one-way USB delay to both directions (rounded up to the 2 ms device loop).

The physics is "held" (q fixed at q0, as if the operator holds the arm) until the first ENABLE,
so the host can calibrate at the start pose even where gravity would make the arm fall.
"""

from __future__ import annotations

import collections
import dataclasses as dc
import math
import os
import random
import termios
import threading
import time
import tty

import numpy as np

from . import protocol as p
from .estimation import ACCEL_LSB_PER_G, GYRO_LSB_PER_RAD_S
from .motor import MotorConfig, MotorModel

GRAVITY = 9.81


@dc.dataclass
class FaultConfig:
    """Injected faults.  Rates are per frame; times are seconds after the first ENABLE(1)."""

    drop_rate: float = 0.0        # sample frames silently not sent
    corrupt_rate: float = 0.0     # frames with one byte flipped (CRC catches it)
    truncate_rate: float = 0.0    # frames cut short
    silent_after: float | None = None   # stop transmitting (TX line dead); commands still obeyed
    reset_at: float | None = None       # device reset: motors off, clock and seq restart, STATUS(boot)


@dc.dataclass
class ImuConfig:
    """MPU6050 errors of the emulated IMUs (per link)."""

    gyro_bias: list[float] = dc.field(default_factory=lambda: [0.02, -0.015])    # rad/s
    accel_bias: list[list[float]] = dc.field(default_factory=lambda: [[0.005, -0.004], [-0.003, 0.006]])  # g
    mount_error: list[float] = dc.field(default_factory=lambda: [0.03, -0.02])   # rad about z
    gyro_noise: float = 0.001     # rad/s RMS (MPU6050: ~0.05 deg/s at 98 Hz bandwidth)
    accel_noise: float = 0.004    # g RMS (~400 ug/sqrt(Hz) at 94 Hz)


class ArmDynamics:
    """Closed-form planar 2-link arm of Section 4 (Table I point masses; errata 1-2), q1 from the
    horizontal, q2 relative, positive angles lift the arm (like ``models/two_link_arm.sdf``)."""

    def __init__(self, m1=0.11, m2=0.14, l1=0.2, l2=0.18, friction=0.002):
        self.m1, self.m2, self.l1, self.l2, self.b = float(m1), float(m2), float(l1), float(l2), float(friction)

    def accel(self, q1, q2, v1, v2, t1, t2):
        """qddot from M qddot = tau - C qdot - g - b qdot."""
        m1, m2, l1, l2 = self.m1, self.m2, self.l1, self.l2
        c2, s2 = math.cos(q2), math.sin(q2)
        m11 = l2 * l2 * m2 + l1 * l1 * (m1 + m2) + 2 * l1 * l2 * m2 * c2
        m12 = l2 * l2 * m2 + l1 * l2 * m2 * c2
        m22 = l2 * l2 * m2
        h = -m2 * l1 * l2 * s2
        cv1 = h * v2 * v1 + h * (v1 + v2) * v2
        cv2 = -h * v1 * v1
        c12 = math.cos(q1 + q2)
        g1 = GRAVITY * ((m1 + m2) * l1 * math.cos(q1) + m2 * l2 * c12)
        g2 = GRAVITY * m2 * l2 * c12
        r1 = t1 - cv1 - g1 - self.b * v1
        r2 = t2 - cv2 - g2 - self.b * v2
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    def tip_gravity_torque(self, q1, q2, mass):
        """tau_e of a point mass at the tip: J_v^T (m g z) (the simulation's payload force)."""
        c12 = math.cos(q1 + q2)
        return (mass * GRAVITY * (self.l1 * math.cos(q1) + self.l2 * c12), mass * GRAVITY * self.l2 * c12)


class EmulatedArm:
    """Physics + motors + IMUs of one emulated arm; ``step(dt)`` advances it in real time."""

    SUBSTEP = 0.0005

    def __init__(self, dynamics: ArmDynamics | None = None, motor: MotorConfig | None = None,
                 imu: ImuConfig | None = None, q0=(-math.pi / 2, 0.0), external=None, seed: int = 0):
        self.dyn = dynamics or ArmDynamics()
        self.motor = MotorModel(motor or MotorConfig())
        self.imu = imu or ImuConfig()
        self.q = np.array(q0, dtype=float)
        self.v = np.zeros(2)
        self.a = np.zeros(2)
        self.external = external      # callable(t, q, v) -> joint torque, or None
        self.rng = np.random.default_rng(seed)
        self.held = True
        self.t = 0.0                  # seconds since release (first ENABLE)

    def motor_torque(self, duty, enabled, v):
        """Shaft torques from the motor law (motor.py) while enabled; zero (coasting) when disabled."""
        if not enabled:
            return (0.0, 0.0)          # H-bridge off: coasting, no back-EMF current
        tau = self.motor.duty_to_torque(duty, v)
        return float(tau[0]), float(tau[1])

    def _f(self, x, duty, enabled, ext):
        q1, q2, v1, v2 = x
        t1, t2 = self.motor_torque(duty, enabled, (v1, v2))
        a1, a2 = self.dyn.accel(q1, q2, v1, v2, t1 + ext[0], t2 + ext[1])
        return (v1, v2, a1, a2)

    def step(self, dt: float, duty, enabled: bool) -> None:
        """Advance the arm (eqs. 1-2 with the point-mass model) by dt with RK4 substeps; frozen while held."""
        if self.held:
            self.v[:] = 0.0
            self.a[:] = 0.0
            return
        steps = max(1, int(math.ceil(dt / self.SUBSTEP - 1e-9)))
        h = dt / steps
        x = (self.q[0], self.q[1], self.v[0], self.v[1])
        for _ in range(steps):
            ext = (0.0, 0.0)
            if self.external is not None:
                e = self.external(self.t, np.array(x[:2]), np.array(x[2:]))
                ext = (float(e[0]), float(e[1]))
            k1 = self._f(x, duty, enabled, ext)
            k2 = self._f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1)), duty, enabled, ext)
            k3 = self._f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2)), duty, enabled, ext)
            k4 = self._f(tuple(xi + h * ki for xi, ki in zip(x, k3)), duty, enabled, ext)
            x = tuple(xi + h / 6.0 * (a + 2 * b + 2 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4))
            self.t += h
            self.a[:] = k1[2:]
        self.q[:] = x[:2]
        self.v[:] = x[2:]

    def imu_counts(self) -> tuple[tuple[int, int, int], ...]:
        """Raw MPU6050 (ax, ay, gz) counts of each link's IMU (chip x along the link, z on the joint axis)."""
        d = self.dyn
        q1, q2 = self.q
        th = (q1, q1 + q2)
        om = (self.v[0], self.v[0] + self.v[1])
        al = (self.a[0], self.a[0] + self.a[1])
        r = (d.l1 / 2, d.l2 / 2)
        # acceleration of each IMU point (world x-z plane), then specific force f = a + g z
        e1 = (math.cos(th[0]), math.sin(th[0]))
        n1 = (-e1[1], e1[0])
        e2 = (math.cos(th[1]), math.sin(th[1]))
        n2 = (-e2[1], e2[0])

        def point(dist, e, n, w, a):
            return (dist * (a * n[0] - w * w * e[0]), dist * (a * n[1] - w * w * e[1]))

        acc1 = point(r[0], e1, n1, om[0], al[0])
        elbow = point(d.l1, e1, n1, om[0], al[0])
        rel = point(r[1], e2, n2, om[1], al[1])
        acc2 = (elbow[0] + rel[0], elbow[1] + rel[1])
        out = []
        for i, acc in enumerate((acc1, acc2)):
            # chip axes: x along the link turned by the mounting error, y perpendicular
            ang = th[i] + self.imu.mount_error[i]
            ex, ey = (math.cos(ang), math.sin(ang)), (-math.sin(ang), math.cos(ang))
            f = (acc[0] / GRAVITY, acc[1] / GRAVITY + 1.0)    # in g
            ax = f[0] * ex[0] + f[1] * ex[1] + self.imu.accel_bias[i][0] + self.rng.normal(0, self.imu.accel_noise)
            ay = f[0] * ey[0] + f[1] * ey[1] + self.imu.accel_bias[i][1] + self.rng.normal(0, self.imu.accel_noise)
            gz = om[i] + self.imu.gyro_bias[i] + self.rng.normal(0, self.imu.gyro_noise)
            out.append(tuple(int(max(-32768, min(32767, round(v)))) for v in
                             (ax * ACCEL_LSB_PER_G, ay * ACCEL_LSB_PER_G, gz * GYRO_LSB_PER_RAD_S)))
        return tuple(out)


def open_pty() -> tuple[int, int, str]:
    """A raw (no echo, no line editing) pseudo-terminal: (master fd, slave fd, slave path)."""
    master, slave = os.openpty()
    tty.setraw(slave, termios.TCSANOW)
    attrs = termios.tcgetattr(slave)
    attrs[3] &= ~termios.ECHO
    termios.tcsetattr(slave, termios.TCSANOW, attrs)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


class EmulatedDevice:
    """The firmware's behaviour on a pty, driving an :class:`EmulatedArm` (see module doc).

    ``start()`` runs it in a daemon thread; ``stop()`` ends it.  ``path`` is the port to open.
    """

    WATCHDOG = 0.1

    def __init__(self, arm: EmulatedArm | None = None, sample_rate: float = 500.0,
                 faults: FaultConfig | None = None, seed: int = 0, name: str = "arm", latency: float = 0.0):
        self.arm = arm or EmulatedArm(seed=seed)
        self.latency = float(latency)          # one-way USB latency (s), rounded up to the device loop
        self._out: collections.deque = collections.deque()
        self._in: collections.deque = collections.deque()
        self.period = 1.0 / sample_rate
        self.faults = faults or FaultConfig()
        self.name = name
        self.rng = random.Random(seed)
        self.master, self.slave, self.path = open_pty()
        self.decoder = p.FrameDecoder()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._reset_done = False
        self.t_release: float | None = None
        self.stats = {"samples_sent": 0, "samples_dropped": 0, "frames_corrupted": 0, "frames_truncated": 0,
                      "tx_overflow": 0, "commands": 0, "watchdog_trips": 0, "resets": 0, "enables": 0}
        self.max_abs_duty = 0
        self.truth: list | None = None     # set to [] to record (t since release, q, v) every tick
        self._boot()

    # ---- firmware state ------------------------------------------------------------------------
    def _boot(self) -> None:
        self.boot_wall = time.perf_counter()
        self.tx_seq = 0
        self.enabled = False
        self.watchdog_tripped = False
        self.saturated = False
        self.duty_limit = p.DUTY_FULL_SCALE
        self.duty = [0, 0]
        self.last_command = 0.0
        self._send_status(p.STATUS_BOOT, 0)

    def _t_us(self) -> int:
        return int((time.perf_counter() - self.boot_wall) * 1e6) % 2**32

    def _flags(self) -> int:
        return ((p.FLAG_ENABLED if self.enabled else 0) | (p.FLAG_WATCHDOG if self.watchdog_tripped else 0)
                | (p.FLAG_SATURATED if self.saturated else 0))

    def _since_release(self) -> float | None:
        return None if self.t_release is None else time.perf_counter() - self.t_release

    def _silent(self) -> bool:
        s = self._since_release()
        return self.faults.silent_after is not None and s is not None and s >= self.faults.silent_after

    def _write(self, frame: bytes, droppable: bool) -> None:
        if self._silent():
            return
        f = self.faults
        if droppable and f.drop_rate and self.rng.random() < f.drop_rate:
            self.stats["samples_dropped"] += 1
            return
        if f.corrupt_rate and self.rng.random() < f.corrupt_rate:
            bad = bytearray(frame)
            bad[self.rng.randrange(3, len(bad))] ^= 1 << self.rng.randrange(8)
            frame = bytes(bad)
            self.stats["frames_corrupted"] += 1
        elif f.truncate_rate and self.rng.random() < f.truncate_rate:
            frame = frame[:self.rng.randrange(1, len(frame))]
            self.stats["frames_truncated"] += 1
        if self.latency > 0:
            self._out.append((time.perf_counter() + self.latency, frame))
        else:
            self._emit(frame)

    def _emit(self, frame: bytes) -> None:
        try:
            written = os.write(self.master, frame)
            if written < len(frame):
                self.stats["tx_overflow"] += 1
        except BlockingIOError:
            self.stats["tx_overflow"] += 1   # nobody reading: like a full USB CDC buffer
        except OSError:
            pass

    def _flush_out(self, now: float) -> None:
        while self._out and self._out[0][0] <= now:
            self._emit(self._out.popleft()[1])

    def _send(self, msg, droppable: bool = False) -> None:
        frame = p.encode(msg, self.tx_seq)
        self.tx_seq = (self.tx_seq + 1) & 0xFF
        self._write(frame, droppable)

    def _send_status(self, code: int, detail: int) -> None:
        self._send(p.Status(code, self._flags(), detail, self._t_us()))

    def _on_message(self, msg, now: float) -> None:
        if isinstance(msg, p.Command):
            if len(msg.duty) != 2:
                return
            self.stats["commands"] += 1
            self.last_command = now
            lim = self.duty_limit
            self.saturated = any(abs(d) > lim for d in msg.duty)
            self.duty = [max(-lim, min(lim, d)) for d in msg.duty]
            self.max_abs_duty = max(self.max_abs_duty, *(abs(d) for d in self.duty))
        elif isinstance(msg, p.Enable):
            self.duty_limit = min(int(msg.limit), p.DUTY_FULL_SCALE)
            self.duty = [0, 0]
            self.enabled = bool(msg.enable)
            if self.enabled:
                self.stats["enables"] += 1
                self.watchdog_tripped = False
                self.last_command = now
                if self.t_release is None:
                    self.t_release = now
                    self.arm.held = False
            self._send_status(p.STATUS_ENABLED if self.enabled else p.STATUS_DISABLED, self.duty_limit)

    def _read_commands(self, now: float) -> None:
        while True:
            try:
                data = os.read(self.master, 4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return   # EIO: no process has the slave open
            if not data:
                return
            if self.latency > 0:
                self._in.append((now + self.latency, data))
            else:
                for _, msg in self.decoder.feed(data):
                    self._on_message(msg, now)

    def _deliver_in(self, now: float) -> None:
        while self._in and self._in[0][0] <= now:
            for _, msg in self.decoder.feed(self._in.popleft()[1]):
                self._on_message(msg, now)

    def tick(self, now: float, dt: float) -> None:
        """One firmware loop iteration: commands, watchdog, physics over dt, one sample."""
        self._read_commands(now)
        self._deliver_in(now)
        s = self._since_release()
        if self.faults.reset_at is not None and not self._reset_done and s is not None and s >= self.faults.reset_at:
            self._reset_done = True
            self.stats["resets"] += 1
            self._boot()
        if self.enabled and now - self.last_command > self.WATCHDOG:
            self.enabled = False
            self.watchdog_tripped = True
            self.duty = [0, 0]
            self.stats["watchdog_trips"] += 1
            self._send_status(p.STATUS_WATCHDOG, int(self.WATCHDOG * 1000))
        self.arm.step(dt, self.duty, self.enabled)
        self._send(p.Sample(self._t_us(), self._flags(), self.arm.imu_counts()), droppable=True)
        self.stats["samples_sent"] += 1
        self._flush_out(now)
        if self.truth is not None and self.t_release is not None:
            self.truth.append((now - self.t_release, *self.arm.q, *self.arm.v))

    def save_truth(self, path: str) -> None:
        """Write the recorded true trajectory: ``t`` (s since the first ENABLE), ``q``, ``v``."""
        data = np.asarray(self.truth or [], dtype=float).reshape(-1, 5)
        np.savez(path, t=data[:, 0], q=data[:, 1:3], v=data[:, 3:5])

    def run(self) -> None:
        """Serve until :meth:`stop`: one tick per sample period, paced to the wall clock."""
        next_t = time.perf_counter()
        last = next_t
        while not self._stop.is_set():
            next_t += self.period
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -5 * self.period:
                next_t = time.perf_counter()   # fell far behind: resynchronise
            now = time.perf_counter()
            self.tick(now, min(now - last, 5 * self.period))
            last = now

    def start(self) -> "EmulatedDevice":
        """Serve in a daemon thread."""
        self._thread = threading.Thread(target=self.run, name=f"emulated-{self.name}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def scenario_forces(config, side: str, dynamics: ArmDynamics):
    """External torque on an emulated arm from a TeleopConfig's forces, in the paper's convention:
    the local arm feels +tau_h (eq. 13), the remote arm -tau_e (eq. 14, payload included).
    Time is seconds since the device was released (first ENABLE)."""
    from teleop_drake.forces import profile_values
    from teleop_drake.gains import as_matrix

    cfg = config.human if side == "local" else config.environment
    times, values = np.asarray(cfg.times, float), np.asarray(cfg.values, float)
    S, D = as_matrix(cfg.stiffness, 2, "stiffness"), as_matrix(cfg.damping, 2, "damping")
    sign = (-1.0 if side == "local" else 1.0) * (-1.0 if cfg.active else 1.0)
    passive = bool(np.any(S) or np.any(D))
    payload = config.payload if side == "remote" and config.payload.enabled and config.payload.mass > 0 else None

    def external(t, q, v):
        """+tau_h (local) or -tau_e (remote) at time t (eqs. 13-14)."""
        tau = profile_values(times, values, t)
        if passive:
            tau = tau + sign * (S @ q + D @ v)
        if payload is not None and payload.t_on <= t < payload.t_off:
            tau = tau + np.array(dynamics.tip_gravity_torque(q[0], q[1], payload.mass))
        return tau if side == "local" else -tau

    return external
