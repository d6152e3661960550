"""Emulated arm devices on pseudo-terminals, speaking the firmware's protocol (PROTOCOL.md),
around the simulation's own arm model (paper Section 4.2).

Each :class:`EmulatedDevice` opens a pty pair and serves on its master side what the Arduino
firmware does: SAMPLE frames at a fixed rate (500 Hz), COMMAND duties saturated to the ENABLE
limit, a 100 ms command watchdog, STATUS frames (boot, enabled, disabled, watchdog, rx-errors).
Behind it runs an :class:`EmulatedArm`:

* the arm is the simulation's MultibodyPlant (``teleop_drake.arm.make_arm_plant``, eqs. (1)–(2), any
  URDF/SDF arm the simulation accepts), with the seeded true masses, stepped by a Drake Simulator;
  external torques are the simulation's own force systems (``teleop_drake.forces``: the human's
  tau_h of eq. (13) on the local arm, the environment's -tau_e of eq. (14) with the payload on the
  remote arm) connected to the plant's applied generalized force;
* the motor law of :mod:`.motor` (duty and shaft speed -> torque, zero torque while the bridge is
  off) plus a viscous gearbox friction, held over each 1 ms physics step;
* an MPU6050 per link, halfway along it: specific force (gravity plus the point's acceleration,
  from Drake's body accelerations) and angular velocity in the chip frame (z on the joint axis,
  x along the link), with bias, mounting error, white noise, and the firmware's full-scale ranges.

Fault injection (:class:`FaultConfig`): dropped sample frames, a corrupted byte, truncated frames,
a device that stops answering, and a reset mid-run.  Times are seconds after the latest release
(ENABLE(1) of a run).  ``latency`` adds a one-way USB delay to both directions (rounded up to the
2 ms device loop).

The arm is "held" (at rest in its start pose q0, as if the operator holds it) until ENABLE(1)
and through the 0.5 s torque ramp after it (``OPERATOR_HOLD``, the bring-up procedure of
docs/hardware.md), so the host can calibrate at the start pose where gravity would make the arm
fall, and the arm does not sag while the torque limit ramps up.  When a run
ends (ENABLE(0), or the device watchdog) the device re-arms: the arm is put back at q0 and held
until the next ENABLE(1), so consecutive ``hardware run`` sessions against one emulator work.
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
OPERATOR_HOLD = 0.5    # s the emulated operator holds an arm after its enable: the torque ramp (firmware RAMP_MS)


@dc.dataclass
class FaultConfig:
    """Injected faults.  Rates are per frame; times are seconds after the latest release."""

    drop_rate: float = 0.0        # sample frames silently not sent
    corrupt_rate: float = 0.0     # frames with one byte flipped (CRC catches it)
    truncate_rate: float = 0.0    # frames cut short
    silent_after: float | None = None   # stop transmitting (TX line dead); commands still obeyed
    reset_at: float | None = None       # device reset: motors off, clock and seq restart, STATUS(boot)

    def validate(self) -> None:
        """ConfigError naming the first bad option (rates in [0, 1], times >= 0); the fault cases of Section 4.2's rig."""
        from teleop_drake.errors import ConfigError

        for name in ("drop_rate", "corrupt_rate", "truncate_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ConfigError(f"--{name.replace('_', '-')}", f"must lie in [0, 1], got {value!r}")
        for name in ("silent_after", "reset_at"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"--{name.replace('_', '-')}", f"must be >= 0 seconds, got {value!r}")


@dc.dataclass
class ImuConfig:
    """MPU6050 errors of the emulated IMUs (per link; lists shorter than the arm repeat)."""

    gyro_bias: list[float] = dc.field(default_factory=lambda: [0.02, -0.015])    # rad/s
    accel_bias: list[list[float]] = dc.field(default_factory=lambda: [[0.005, -0.004], [-0.003, 0.006]])  # g
    mount_error: list[float] = dc.field(default_factory=lambda: [0.03, -0.02])   # rad about z
    gyro_noise: float = 0.001     # rad/s RMS (MPU6050: ~0.05 deg/s at 98 Hz bandwidth)
    accel_noise: float = 0.004    # g RMS (~400 ug/sqrt(Hz) at 94 Hz)

    def link(self, i: int) -> tuple[float, tuple[float, float], float]:
        """(gyro bias, accelerometer bias (x, y), mounting error) of link i."""
        return (self.gyro_bias[i % len(self.gyro_bias)], tuple(self.accel_bias[i % len(self.accel_bias)]),
                self.mount_error[i % len(self.mount_error)])


@dc.dataclass
class ImuMount:
    """Where an IMU sits on its link: body, point p_BP, chip axes R_BC (z on the joint axis)."""

    body: object
    p_BP: np.ndarray
    R_BC: np.ndarray


def imu_mounts(plant) -> list[ImuMount]:
    """One IMU per 1-DOF joint, in velocity order, on the joint's child body: halfway from the
    joint to the next joint on that body (or to the tip frame / centre of mass of the last link),
    chip z along the joint axis, chip x along the link outward (paper Section 4.2, Fig. 11)."""
    from pydrake.multibody.tree import JointIndex

    context = plant.CreateDefaultContext()
    joints = [plant.get_joint(JointIndex(i)) for i in range(plant.num_joints())]
    moving = sorted((j for j in joints if j.num_velocities() == 1), key=lambda j: j.velocity_start())
    mounts = []
    for joint in moving:
        body = joint.child_body()
        X_BM = joint.frame_on_child().CalcPoseInBodyFrame(context)
        axis = np.asarray(joint.revolute_axis() if hasattr(joint, "revolute_axis") else joint.translation_axis(),
                          dtype=float)
        z = X_BM.rotation().matrix() @ axis
        z /= np.linalg.norm(z)
        origin = X_BM.translation()
        target = None
        for other in moving:
            if other.parent_body().index() == body.index():
                target = other.frame_on_parent().CalcPoseInBodyFrame(context).translation()
                break
        if target is None:
            for name in ("tip",):
                if plant.HasFrameNamed(name) and plant.GetFrameByName(name).body().index() == body.index():
                    target = plant.GetFrameByName(name).CalcPoseInBodyFrame(context).translation()
            if target is None:
                target = body.default_com()
        link = np.asarray(target, dtype=float) - origin
        x = link - z * float(z @ link)
        if np.linalg.norm(x) < 1e-9:       # link along the axis: any perpendicular direction
            x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        mounts.append(ImuMount(body, origin + 0.5 * link, np.column_stack([x, y, z])))
    return mounts


def _cross(a, b) -> np.ndarray:
    """3-vector cross product (np.cross costs ~20 us a call, this ~2)."""
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]))


class EmulatedArm:
    """The simulation's arm plant (eqs. (1)–(2)) in its own Drake Simulator, with the motor model,
    gearbox friction and one MPU6050 per link (see the module doc).

    ``arm``: an :class:`~teleop_drake.arm.ArmConfig` (default: Table I 2-link arm).  ``masses``:
    true body masses (``teleop_drake.arm.massive_bodies`` order).  ``external``:
    ``callable(builder, plant) -> OutputPort`` of a generalized force added to the plant (see
    :func:`scenario_forces`).  ``step(dt, duty, enabled)`` advances it by dt in ``physics_step``
    pieces, the motor torque held over each.  Time ``t`` counts from the latest :meth:`release`.
    """

    def __init__(self, arm=None, masses=None, motor: MotorConfig | None = None, imu: ImuConfig | None = None,
                 q0=None, external=None, seed: int = 0, friction: float = 0.002, physics_step: float = 0.001):
        from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
        from pydrake.systems.framework import DiagramBuilder

        from teleop_drake.arm import make_arm_plant, set_masses

        builder = DiagramBuilder()
        plant = self.plant = builder.AddSystem(make_arm_plant(arm))
        plant.set_name("arm")
        n = self.n = plant.num_velocities()
        builder.ExportInput(plant.get_actuation_input_port(), "actuation")
        if external is not None:
            builder.Connect(external(builder, plant), plant.get_applied_generalized_force_input_port())
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        ResetIntegratorFromFlags(self.simulator, "runge_kutta2", 0.0005)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        if masses is not None:
            set_masses(plant, self.plant_context, masses)
        self._actuation = self.diagram.get_input_port(0)
        self._actuation.FixValue(self.context, np.zeros(n))
        self.motor = MotorModel(motor or MotorConfig())
        self.imu = imu or ImuConfig()
        self.friction = float(friction)
        self.physics_step = float(physics_step)
        self.q0 = np.zeros(n) if q0 is None else np.asarray(q0, dtype=float)
        if self.q0.shape != (n,):
            raise ValueError(f"q0 has {self.q0.size} entries, the arm has {n} joints")
        self.mounts = imu_mounts(plant)
        self._accelerations = plant.get_body_spatial_accelerations_output_port()
        self._gravity = np.asarray(plant.gravity_field().gravity_vector(), dtype=float)
        self.rng = np.random.default_rng(seed)
        self.held = True
        self._hold_left = 0.0
        self.rearm()

    # ---- state -------------------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        """Joint positions (rad)."""
        return self.plant.GetPositions(self.plant_context)

    @property
    def v(self) -> np.ndarray:
        """Joint velocities (rad/s)."""
        return self.plant.GetVelocities(self.plant_context)

    @property
    def t(self) -> float:
        """Seconds since the latest release."""
        return self.context.get_time()

    def rearm(self) -> None:
        """Back to rest at q0, held (the operator puts the arm back and holds it, Section 4.2)."""
        self.held = True
        self._hold_left = 0.0
        self.context.SetTime(0.0)
        self.plant.SetPositions(self.plant_context, self.q0)
        self.plant.SetVelocities(self.plant_context, np.zeros(self.n))
        self._actuation.FixValue(self.context, np.zeros(self.n))

    def release(self, hold: float = 0.0) -> None:
        """The first ENABLE of a run, t = 0: the operator keeps holding the arm at q0 for ``hold``
        seconds (through the torque ramp, docs/hardware.md), then lets go: eqs. (1)–(2) run from there."""
        self.context.SetTime(0.0)
        self.simulator.Initialize()
        self.held = hold > 0
        self._hold_left = float(hold)

    def motor_torque(self, duty, enabled, v) -> np.ndarray:
        """Joint torque of the drive (Section 4.2 motor law of motor.py) minus the gearbox's viscous friction: the law on the
        joints whose bridge is driven (``enabled``: one flag, or one per joint), zero on the
        coasting ones (both bridge inputs low: no current, no back-EMF braking)."""
        v = np.asarray(v, dtype=float)
        driven = np.broadcast_to(np.asarray(enabled, dtype=bool), (self.n,))
        tau = np.where(driven, self.motor.duty_to_torque(duty, v), 0.0) if driven.any() else np.zeros(self.n)
        return tau - self.friction * v

    def step(self, dt: float, duty, enabled) -> None:
        """Advance eqs. (1)–(2) of the true arm by dt (Drake, fixed-step RK2 at 0.5 ms), the motor
        torque held over each ``physics_step``; frozen while held."""
        if self._hold_left > 0 and dt > 0:      # still held after the release: time runs, the arm does not
            used = min(dt, self._hold_left)
            self.context.SetTime(self.context.get_time() + used)
            self._hold_left -= used
            dt -= used
            if self._hold_left <= 1e-12:
                self._hold_left = 0.0
                self.held = False
                self.simulator.Initialize()
        if self.held or dt <= 0:
            return
        steps = max(1, int(math.ceil(dt / self.physics_step - 1e-9)))
        h = dt / steps
        for _ in range(steps):
            self._actuation.FixValue(self.context, self.motor_torque(duty, enabled, self.v))
            self.simulator.AdvanceTo(self.context.get_time() + h)

    # ---- IMUs ----------------------------------------------------------------------------------
    def imu_physical(self) -> np.ndarray:
        """The MPU6050s of Section 4.2 (Fig. 11), per link (rows): specific force in the chip frame (g; x, y, z) and angular velocity in
        the chip frame (rad/s; x, y, z), with the ImuConfig's bias, mounting error and noise."""
        plant, ctx = self.plant, self.plant_context
        out = np.empty((len(self.mounts), 6))
        accelerations = None if self.held else self._accelerations.Eval(ctx)
        for i, m in enumerate(self.mounts):
            X_WB = plant.EvalBodyPoseInWorld(ctx, m.body)
            R_WB = X_WB.rotation().matrix()
            r = R_WB @ m.p_BP
            if self.held:
                w = np.zeros(3)
                a = np.zeros(3)
            else:
                V = plant.EvalBodySpatialVelocityInWorld(ctx, m.body)
                A = accelerations[int(m.body.index())]
                w = V.rotational()
                a = A.translational() + _cross(A.rotational(), r) + _cross(w, _cross(w, r))
            gyro_bias, accel_bias, mount_error = self.imu.link(i)
            c, s = math.cos(mount_error), math.sin(mount_error)
            R_WC = R_WB @ m.R_BC @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            f = R_WC.T @ (a - self._gravity) / GRAVITY
            f[:2] += accel_bias
            f += self.rng.normal(0.0, self.imu.accel_noise, 3)
            wc = R_WC.T @ w + self.rng.normal(0.0, self.imu.gyro_noise, 3)
            wc[2] += gyro_bias
            out[i, :3], out[i, 3:] = f, wc
        return out

    def imu_counts(self) -> tuple[tuple[int, int, int], ...]:
        """Raw MPU6050 (ax, ay, gz) counts of each link (the inputs of eq. (54)) at the firmware's full scale (+-4 g,
        +-1000 deg/s), as the SAMPLE frame carries them."""
        phys = self.imu_physical()
        out = []
        for row in phys:
            vals = (row[0] * ACCEL_LSB_PER_G, row[1] * ACCEL_LSB_PER_G, row[5] * GYRO_LSB_PER_RAD_S)
            out.append(tuple(int(max(-32768, min(32767, round(v)))) for v in vals))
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
    """The firmware's behaviour (PROTOCOL.md device rules) on a pty, driving an :class:`EmulatedArm`.

    ``start()`` runs it in a daemon thread; ``stop()`` ends it.  ``path`` is the port to open.
    """

    WATCHDOG = 0.1
    RX_ERROR_REPORT = 0.1      # at most one STATUS(RX_ERRORS) per 100 ms, like the firmware
    DUTY_LIMIT_MAX = 800       # the firmware's cap of the ENABLE limit (per mille)
    RAMP = 0.5                 # the firmware's duty-limit ramp after an enable (s)
    CONE_SAMPLES = 10          # the firmware's debounce of the direction cone (samples in a row)
    RATE_LIMIT_COUNTS = 28185  # the firmware's link-rate soft limit (15 rad/s in gyro counts)

    def __init__(self, arm: EmulatedArm | None = None, sample_rate: float = 500.0,
                 faults: FaultConfig | None = None, seed: int = 0, name: str = "arm", latency: float = 0.0):
        if not (math.isfinite(sample_rate) and sample_rate > 0):
            raise ValueError(f"sample_rate must be positive, got {sample_rate!r}")
        self.arm = arm or EmulatedArm(q0=(-math.pi / 2, 0.0), seed=seed)
        self.n = self.arm.n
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
                      "tx_overflow": 0, "commands": 0, "watchdog_trips": 0, "resets": 0, "enables": 0,
                      "rearms": 0, "estops": 0, "limits": 0}
        self.max_abs_duty = 0
        self.truth: list | None = None     # set to [] to record (t since release, q, v) every tick
        self._reported_rx_errors = 0
        self._last_rx_report = -1.0
        self._boot()

    # ---- firmware state ------------------------------------------------------------------------
    def _boot(self) -> None:
        self.boot_wall = time.perf_counter()
        self.tx_seq = 0
        self.enabled = False
        self.watchdog_tripped = False
        self.saturated = False
        self.duty_limit = self.DUTY_LIMIT_MAX
        self.duty = [0] * self.n
        self.last_command = 0.0
        self.estopped = False
        self.limit_mask = 0
        self.ramp_start = 0.0
        self.max_duty_applied = 0
        self.cones = [None] * self.n                   # (cx, cy, cos) in Q14, or None
        self.cone_out = [0] * self.n                   # consecutive samples outside the cone
        self.rate_limits = [self.RATE_LIMIT_COUNTS] * self.n
        self.decoder = p.FrameDecoder()
        self._reported_rx_errors = 0
        self._send_status(p.STATUS_BOOT, 0)

    def _t_us(self) -> int:
        return int((time.perf_counter() - self.boot_wall) * 1e6) % 2**32

    def _flags(self) -> int:
        return ((p.FLAG_ENABLED if self.enabled else 0) | (p.FLAG_WATCHDOG if self.watchdog_tripped else 0)
                | (p.FLAG_SATURATED if self.saturated else 0) | (p.FLAG_LIMIT if self.limit_mask else 0)
                | (p.FLAG_ESTOP if self.estopped else 0))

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

    def _disabled(self) -> None:
        """A run ended (ENABLE(0) or watchdog): put the arm back at its start pose, held."""
        if self.t_release is not None:
            self.arm.rearm()
            self.t_release = None
            self._reset_done = False
            self.stats["rearms"] += 1

    def _ramp_limit(self, now: float) -> int:
        """The firmware's duty limit now: ramped linearly from 0 over RAMP after an enable."""
        t = now - self.ramp_start
        return self.duty_limit if t >= self.RAMP else int(self.duty_limit * max(t, 0.0) / self.RAMP)

    def _on_message(self, msg, now: float) -> None:
        if isinstance(msg, p.Command):
            if len(msg.duty) != self.n:
                return
            self.stats["commands"] += 1
            self.last_command = now
            lim = self._ramp_limit(now)
            self.saturated = any(abs(d) > lim for d in msg.duty)
            self.duty = [max(-lim, min(lim, d)) for d in msg.duty]
            if self.enabled and not self.limit_mask:
                self.max_abs_duty = max(self.max_abs_duty, *(abs(d) for d in self.duty))
                self.max_duty_applied = max(self.max_duty_applied, *(abs(d) for d in self.duty))
        elif isinstance(msg, p.Enable):
            self.duty_limit = min(int(msg.limit), self.DUTY_LIMIT_MAX)
            self.duty = [0] * self.n
            if not msg.enable:
                self.estopped = False
                self.enabled = False
                self._disabled()
                self._send_status(p.STATUS_DISABLED, self.max_duty_applied)
            elif self.estopped:
                self._send_status(p.STATUS_ESTOP, 1)
            else:
                self.enabled = True
                self.stats["enables"] += 1
                self.watchdog_tripped = False
                self.last_command = now
                self.ramp_start = now
                self.max_duty_applied = 0
                if self.t_release is None:
                    self.t_release = now
                    self.arm.release(OPERATOR_HOLD)
                self._send_status(p.STATUS_ENABLED, self.duty_limit)
        elif isinstance(msg, p.EStop):
            self.enabled = False
            self.estopped = True
            self.duty = [0] * self.n
            self.stats["estops"] += 1
            self._send_status(p.STATUS_ESTOP, 0)
            self._disabled()
        elif isinstance(msg, p.Limits):
            if len(msg.links) != self.n:
                return
            self.cones = [None if c <= -16384 else (x, y, c) for x, y, c, _ in msg.links]
            self.rate_limits = [r if 0 < r < self.RATE_LIMIT_COUNTS else self.RATE_LIMIT_COUNTS
                                for *_, r in msg.links]

    def _check_limits(self, counts, now: float) -> None:
        """The firmware's soft limits on the raw readings (link rate, accelerometer cone)."""
        mask = 0
        for i, (ax, ay, gz) in enumerate(counts):
            if abs(gz) > self.rate_limits[i]:
                mask |= 1 << (4 + i)
            cone = self.cones[i]
            norm = math.hypot(ax, ay)
            if cone is None:
                continue
            if 0.85 * ACCEL_LSB_PER_G <= norm <= 1.15 * ACCEL_LSB_PER_G:    # mostly gravity, as the firmware
                outside = ax * cone[0] + ay * cone[1] < cone[2] * norm
                self.cone_out[i] = min(self.CONE_SAMPLES, self.cone_out[i] + 1) if outside else 0
            if self.cone_out[i] >= self.CONE_SAMPLES:       # outside 10 samples in a row, as the firmware
                mask |= 1 << i
        if mask and self.enabled and mask & ~self.limit_mask:
            self.duty = [0] * self.n
            self.stats["limits"] += 1
            self._send_status(p.STATUS_LIMIT, mask)
        if not mask and self.limit_mask:
            self.ramp_start = now
        self.limit_mask = mask

    def _feed(self, data: bytes, now: float) -> None:
        for _, msg in self.decoder.feed(data):
            self._on_message(msg, now)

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
                self._feed(data, now)

    def _deliver_in(self, now: float) -> None:
        while self._in and self._in[0][0] <= now:
            self._feed(self._in.popleft()[1], now)

    def _report_rx_errors(self, now: float) -> None:
        errors = self.decoder.errors
        if errors != self._reported_rx_errors and now - self._last_rx_report >= self.RX_ERROR_REPORT:
            self._reported_rx_errors = errors
            self._last_rx_report = now
            self._send_status(p.STATUS_RX_ERRORS, min(errors, 0xFFFF))

    def tick(self, now: float, dt: float) -> None:
        """One firmware loop iteration: commands, watchdog, physics over dt, one sample."""
        self._read_commands(now)
        self._deliver_in(now)
        self._report_rx_errors(now)
        s = self._since_release()
        if self.faults.reset_at is not None and not self._reset_done and s is not None and s >= self.faults.reset_at:
            self._reset_done = True
            self.stats["resets"] += 1
            self._boot()
        if self.enabled and now - self.last_command > self.WATCHDOG:
            self.enabled = False
            self.watchdog_tripped = True
            self.duty = [0] * self.n
            self.stats["watchdog_trips"] += 1
            self._send_status(p.STATUS_WATCHDOG, int(self.WATCHDOG * 1000))
            self._disabled()
        # the firmware coasts a joint at duty 0 (both bridge inputs low), drives it otherwise
        driven = self.enabled and not self.limit_mask
        self.arm.step(dt, self.duty, [driven and d != 0 for d in self.duty])
        if self.truth is not None and self.t_release is not None:
            self.truth.append((self.arm.t, *self.arm.q, *self.arm.v, self._t_us() * 1e-6))
        counts = self.arm.imu_counts()
        self._check_limits(counts, now)
        self._send(p.Sample(self._t_us(), self._flags(), counts), droppable=True)
        self.stats["samples_sent"] += 1
        self._flush_out(now)

    def save_truth(self, path: str) -> None:
        """Write the recorded true trajectory: ``t`` (s since release), ``q``, ``v``, and
        ``t_device`` (the device clock of the SAMPLE frames' t_us, s)."""
        n = self.n
        data = np.asarray(self.truth or [], dtype=float).reshape(-1, 2 + 2 * n)
        np.savez(path, t=data[:, 0], q=data[:, 1:1 + n], v=data[:, 1 + n:1 + 2 * n], t_device=data[:, 1 + 2 * n])

    def run(self) -> None:
        """Serve until :meth:`stop`: one tick per sample period, paced to the wall clock."""
        try:
            self._serve()
        except Exception as exc:  # noqa: BLE001 - reported by failure(); the thread ends
            self._failure = f"{self.name} device on {self.path}: {type(exc).__name__}: {exc}"
            raise

    def alive(self) -> bool:
        """True while the device thread serves (or before it was started)."""
        return self._thread is None or self._thread.is_alive() or self._stop.is_set()

    def failure(self) -> str:
        """Why the device stopped serving ('' if it did not)."""
        return getattr(self, "_failure", "") or (f"{self.name} device stopped" if not self.alive() else "")

    def _serve(self) -> None:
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


def scenario_forces(config, side: str):
    """The simulation's force systems for an emulated arm (``teleop_drake.forces``), as a
    ``callable(builder, plant) -> OutputPort`` for :class:`EmulatedArm`: the local arm feels
    +tau_h (eq. (13)), the remote arm -tau_e (eq. (14), payload included), with time counted from
    the release (the run's t = 0)."""
    from pydrake.systems.primitives import Gain

    from teleop_drake.forces import interaction_force

    def connect(builder, plant):
        n = plant.num_velocities()
        if side == "local":
            force = builder.AddNamedSystem("human", interaction_force(n, config.human, "human"))
        else:
            force = builder.AddNamedSystem("environment", interaction_force(
                n, config.environment, "environment", config.payload, plant, config.arm.tip_frame))
        builder.Connect(plant.get_state_output_port(), force.GetInputPort("state"))
        if side == "local":
            return force.GetOutputPort("force")
        minus = builder.AddNamedSystem("environment_reaction", Gain(-1.0, n))
        builder.Connect(force.GetOutputPort("force"), minus.get_input_port())
        return minus.get_output_port()

    return connect
