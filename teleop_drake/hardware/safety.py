"""The host's safety layer of the hardware path (docs/hardware.md, "Safety").

Between the controller's torque (eqs. (15)-(16) or whichever controller runs) and the motor model
sits :class:`TorqueLimiter`:

* a **ramp** at every enable: the torque limit rises linearly from 0 to ``tau_max`` over
  ``ramp_s`` (>= 0.5 s), so during the first half of the ramp |tau| <= tau_max / 2;
* the **torque limit** ``tau_max`` (N m per joint);
* **soft limits** on joint position (``q_min``, ``q_max``) and speed (``v_max``): beyond one, the
  joint's torque that would push it further out is dropped (torque back towards the allowed range
  -- braking -- is kept, so the limit cannot take away the controller's damping) and the event is
  recorded (time, joint, reason, value, limit).

The firmware enforces its own, independent layer (duty cap, ramp, link-rate limit, the direction
cone sent with LIMITS: ``hardware/PROTOCOL.md``); :func:`firmware_limits` derives that cone from
the host's position limits, widened by ``cone_margin`` so the host's limit trips first.

:class:`SafetyConfig` also holds the stillness / convergence check run before the motors are
enabled (:meth:`teleop_drake.hardware.serial_arm.ArmLink.wait_until_settled`).
"""

import dataclasses as dc
import math

import numpy as np

MIN_RAMP_S = 0.5
MAX_EVENTS = 1000


@dc.dataclass
class SafetyConfig:
    """Host-side limits and the pre-enable settle check.

    ``ramp_s``: torque ramp at every enable (s, >= 0.5).  ``q_min``/``q_max``: soft joint-position
    limits (rad, one per joint; set them to the rig's mechanical stops minus a margin).  ``v_max``:
    soft joint-speed limit (rad/s; the MG946R's no-load speed at 6 V is 7.5 rad/s).
    ``cone_margin``: the firmware's direction cone is the host's range widened by this (rad).
    ``settle_window``: the arm must be still and the filter (54) converged for this long (s) before
    the motors are enabled: every link's gyro rate below ``settle_rate`` (rad/s) and its filtered
    angle within ``settle_angle`` (rad) of the accelerometer's; give up after ``settle_timeout``.
    ``start_tolerance``: before the enable every joint must be within this (rad) of the scenario's
    start pose (``initial.q_l`` / ``q_r``).
    """

    ramp_s: float = 0.5
    q_min: list[float] = dc.field(default_factory=list)    # [] = -2.0 for joint 1, -2.6 for the others
    q_max: list[float] = dc.field(default_factory=list)    # [] = +2.0, +2.6
    v_max: float = 6.0
    cone_margin: float = 0.5
    settle_window: float = 0.3
    settle_rate: float = 0.05
    settle_angle: float = 0.02
    settle_timeout: float = 3.0
    start_tolerance: float = 0.15

    def validate(self, n: int, prefix: str = "hardware.safety") -> None:
        """ValueError naming the first bad field (empty q_min / q_max take the defaults for n joints)."""
        if not self.q_min:
            self.q_min = [-2.0] + [-2.6] * (n - 1)
        if not self.q_max:
            self.q_max = [2.0] + [2.6] * (n - 1)
        if not (math.isfinite(self.ramp_s) and self.ramp_s >= MIN_RAMP_S):
            raise ValueError(f"{prefix}.ramp_s: must be >= {MIN_RAMP_S} s, got {self.ramp_s!r}")
        for name in ("v_max", "settle_window", "settle_rate", "settle_angle", "settle_timeout", "start_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{prefix}.{name}: must be a positive number, got {value!r}")
        if not (math.isfinite(self.cone_margin) and self.cone_margin >= 0):
            raise ValueError(f"{prefix}.cone_margin: must be >= 0, got {self.cone_margin!r}")
        for name in ("q_min", "q_max"):
            value = getattr(self, name)
            if len(value) != n or not all(math.isfinite(v) for v in value):
                raise ValueError(f"{prefix}.{name}: needs {n} finite joint angles, got {value!r}")
        if any(lo >= hi for lo, hi in zip(self.q_min, self.q_max)):
            raise ValueError(f"{prefix}.q_min: must be below q_max joint by joint, got {self.q_min} / {self.q_max}")


class TorqueLimiter:
    """Ramp, torque limit and soft limits of one arm (see the module doc); pure arithmetic on
    floats, no allocation beyond the returned torque."""

    def __init__(self, tau_max: float, config: SafetyConfig, n: int):
        config.validate(n)
        self.tau_max = float(tau_max)
        self.config = config
        self.n = n
        self.q_min = [float(v) for v in config.q_min]
        self.q_max = [float(v) for v in config.q_max]
        self.v_max = float(config.v_max)
        self.ramp_s = float(config.ramp_s)
        self._t_ramp: float | None = None
        self._active: set = set()              # (joint, reason) outside its limit now
        self.events: list[dict] = []           # limits_hit: each entry into a limit
        self.max_abs_tau = 0.0                 # largest |tau| let through since the start

    def restart(self) -> None:
        """At an enable: the ramp starts again from zero at the next command."""
        self._t_ramp = None

    def limit(self, t: float) -> float:
        """The torque limit at time t (s): tau_max * min(1, (t - ramp start) / ramp_s)."""
        if self._t_ramp is None:
            return 0.0
        return self.tau_max * min(1.0, max(0.0, (t - self._t_ramp) / self.ramp_s))

    def violations(self, q, v) -> list[tuple[int, str, float]]:
        """(joint, reason, value) of every soft limit the state [q; v] is outside of."""
        out = []
        for j in range(self.n):
            qj, vj = float(q[j]), float(v[j])
            if qj < self.q_min[j] or qj > self.q_max[j]:
                out.append((j, "position", qj))
            if abs(vj) > self.v_max:
                out.append((j, "velocity", vj))
        return out

    def apply(self, t: float, tau, q, v) -> np.ndarray:
        """The torque to send at time t for the controller's ``tau`` at state [q; v]: clipped to the
        ramped limit, and on a joint beyond a soft limit the torque that pushes it further out
        dropped (torque back towards the allowed range, i.e. braking, is kept)."""
        if self._t_ramp is None:
            self._t_ramp = float(t)
        lim = self.limit(t)
        out = np.empty(self.n)
        active = self._active
        for j in range(self.n):
            x = float(tau[j])
            if not math.isfinite(x):
                x = 0.0
            x = lim if x > lim else (-lim if x < -lim else x)
            qj, vj = float(q[j]), float(v[j])
            for reason, value, over, under in (("position", qj, qj > self.q_max[j], qj < self.q_min[j]),
                                              ("velocity", vj, vj > self.v_max, vj < -self.v_max)):
                key = (j, reason)
                if over or under:
                    if over and x > 0:
                        x = 0.0
                    elif under and x < 0:
                        x = 0.0
                    if key not in active:
                        active.add(key)
                        if len(self.events) < MAX_EVENTS:
                            bound = (self.v_max if reason == "velocity" else self.q_max[j]) if over else \
                                (-self.v_max if reason == "velocity" else self.q_min[j])
                            self.events.append({"t": float(t), "joint": j, "reason": reason, "value": value,
                                                "limit": bound})
                elif key in active:
                    active.discard(key)
            out[j] = x
            if abs(x) > self.max_abs_tau:
                self.max_abs_tau = abs(x)
        return out


def firmware_limits(config: SafetyConfig, calibration, v_max_counts_per_rad_s: float,
                    rate_cap_counts: int) -> tuple:
    """The LIMITS message's entries (cone_x, cone_y, cone_cos, rate) per link from the host's limits.

    Link i's absolute angle theta_i = q_1 + ... + q_i (docs/errata.md §13) lies in
    [sum q_min, sum q_max] widened by ``cone_margin``; the accelerometer direction at theta is
    atan2(a_y, a_x) = s (theta0 - theta) (``estimation.link_angles``), so the allowed directions are a
    cone around the middle of that range (no cone when the range spans a full turn).  The rate
    limit of link i is 2 (i + 1) v_max (its absolute rate sums i + 1 joint rates), capped by the
    firmware's own (``rate_cap_counts``).
    """
    out = []
    lo = hi = 0.0
    for i in range(len(config.q_min)):
        lo += config.q_min[i]
        hi += config.q_max[i]
        half = 0.5 * (hi - lo) + config.cone_margin
        rate = min(rate_cap_counts, int(2.0 * (i + 1) * config.v_max * v_max_counts_per_rad_s))
        if half >= math.pi:
            out.append((0, 0, -16384, rate))
            continue
        s = calibration.mount_sign[i]
        phi = s * (calibration.theta0[i] - 0.5 * (lo + hi))
        out.append((int(round(16384 * math.cos(phi))), int(round(16384 * math.sin(phi))),
                    int(round(16384 * math.cos(half))), rate))
    return tuple(out)
