"""Joint state from the arm's IMUs: the complementary filter of eq. (54), with calibration.

Each link carries one MPU6050 (paper Section 4.2, Fig. 11).  Only accelerometer x, y and gyro z
are used.  The IMU is mounted with its z axis along the joint axis ("mount sign" s = +1; s = -1 if
it points the other way), so its gyro z reads s times the *absolute* rate of its link, and the
measured gravity reaction turns in the chip's x-y plane opposite to the link:

    theta_a = theta0 - s * atan2(a_y, a_x)        (eq. (54)'s q_a = atan(a_y / a_x), up to mounting)

with theta0 = pi/2 for the standard mounting (chip x along the link, outward; chip y perpendicular,
up when the link is horizontal) and exactly measured by :func:`calibrate_static`.

docs/errata.md §13: an IMU on link 2 measures the absolute angle q1 + q2 and rate q1' + q2'.  The filter
(54) runs per link on absolute angles theta_i = q_1 + ... + q_i, and the estimator returns joint
coordinates q_i = theta_i - theta_{i-1}, like the MultibodyPlant it replaces.
"""

from __future__ import annotations

import dataclasses as dc
import json
import math

import numpy as np

# MPU6050 full-scale settings programmed by the firmware (hardware/firmware/firmware.cpp)
ACCEL_LSB_PER_G = 8192.0                                 # +-4 g
GYRO_LSB_PER_RAD_S = 32.8 * 180.0 / math.pi              # +-1000 deg/s: 32.8 LSB/(deg/s)
STANDARD_THETA0 = math.pi / 2


class CalibrationError(RuntimeError):
    """Calibration was impossible (the arm moved, or too few samples)."""


def wrap_angle(x):
    """Wrap to (-pi, pi]."""
    return (np.asarray(x) + math.pi) % (2 * math.pi) - math.pi


class ComplementaryFilter:
    """Eq. (54) for one link: q(k) = (1 - alpha) q_a(k) + alpha (q(k-1) + T_s qdot(k)).

    The accelerometer angle q_a is unwrapped next to the prediction q(k-1) + T_s qdot(k), so the
    estimate is continuous through +-pi (the paper notes the real positions stay within 2 pi).
    The first call initialises q from q_a alone.
    """

    def __init__(self, alpha: float):
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1], got {alpha}")
        self.alpha = float(alpha)
        self.q: float | None = None

    def reset(self, q: float | None = None) -> None:
        """Forget the estimate (the next update restarts from the accelerometer), or set it."""
        self.q = q

    def update(self, q_a: float, rate: float, dt: float) -> float:
        """One step of eq. (54); returns the new angle estimate."""
        if self.q is None:
            self.q = float(q_a)
            return self.q
        pred = self.q + dt * rate
        q_a_near = pred + ((q_a - pred + math.pi) % (2 * math.pi) - math.pi)
        self.q = (1.0 - self.alpha) * q_a_near + self.alpha * pred
        return self.q


@dc.dataclass
class Calibration:
    """Per-link IMU calibration: gyro bias (rad/s), accelerometer angle offset theta0 (rad),
    accelerometer bias (g, on x and y), mount sign."""

    gyro_bias: list[float]
    theta0: list[float]
    accel_bias: list[list[float]] = dc.field(default_factory=list)
    mount_sign: list[int] = dc.field(default_factory=list)

    def __post_init__(self):
        n = len(self.gyro_bias)
        if len(self.theta0) != n:
            raise ValueError("gyro_bias and theta0 must have one entry per link")
        if not self.accel_bias:
            self.accel_bias = [[0.0, 0.0] for _ in range(n)]
        if not self.mount_sign:
            self.mount_sign = [1] * n

    @property
    def n_links(self) -> int:
        """Number of links (IMUs)."""
        return len(self.gyro_bias)

    @classmethod
    def nominal(cls, n_links: int) -> "Calibration":
        """No bias, standard mounting (theta0 = pi/2): what an uncalibrated arm assumes."""
        return cls([0.0] * n_links, [STANDARD_THETA0] * n_links)

    def to_json(self) -> str:
        """JSON text of the calibration."""
        return json.dumps(dc.asdict(self), indent=2)

    def save(self, path: str) -> None:
        """Write the calibration as JSON."""
        with open(path, "w") as fh:
            fh.write(self.to_json() + "\n")

    @classmethod
    def load(cls, path: str) -> "Calibration":
        """Read a calibration written by :meth:`save`."""
        with open(path) as fh:
            data = json.load(fh)
        return cls(**data)


def link_angles(imu_counts: np.ndarray, cal: Calibration) -> tuple[np.ndarray, np.ndarray]:
    """Absolute link angles from the accelerometers (q_a of eq. (54)) and absolute link rates from
    the gyros, for raw counts ``imu_counts`` of shape (n_links, 3) = (ax, ay, gz)."""
    counts = np.asarray(imu_counts, dtype=float).reshape(-1, 3)
    bias = np.asarray(cal.accel_bias, dtype=float)
    sign = np.asarray(cal.mount_sign, dtype=float)
    ax = counts[:, 0] / ACCEL_LSB_PER_G - bias[:, 0]
    ay = counts[:, 1] / ACCEL_LSB_PER_G - bias[:, 1]
    theta_a = np.asarray(cal.theta0) - sign * np.arctan2(ay, ax)
    rate = sign * (counts[:, 2] / GYRO_LSB_PER_RAD_S - np.asarray(cal.gyro_bias))
    return theta_a, rate


def absolute_to_joint(theta: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """docs/errata.md §13: q_i = theta_i - theta_{i-1}, qdot_i = omega_i - omega_{i-1} (planar serial chain)."""
    theta = np.asarray(theta, dtype=float)
    omega = np.asarray(omega, dtype=float)
    return np.diff(theta, prepend=0.0), np.diff(omega, prepend=0.0)


def joint_to_absolute(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`absolute_to_joint`: theta_i = q_1 + ... + q_i."""
    return np.cumsum(q), np.cumsum(v)


class ArmEstimator:
    """Joint state [q; qdot] of one arm from its raw IMU samples: eq. (54) per link on absolute
    angles, then conversion to joint coordinates (docs/errata.md §13).

    ``update(imu_counts, t_us)`` uses the device timestamps for T_s, so a dropped sample only
    lengthens one step instead of biasing the integration.
    """

    MAX_DT = 0.05   # longer gaps (device reset, stall): restart the filter from the accelerometer

    def __init__(self, n_links: int, alpha: float = 0.98, calibration: Calibration | None = None):
        self.n_links = n_links
        self.calibration = calibration or Calibration.nominal(n_links)
        if self.calibration.n_links != n_links:
            raise ValueError(f"calibration is for {self.calibration.n_links} links, arm has {n_links}")
        self.filters = [ComplementaryFilter(alpha) for _ in range(n_links)]
        self._t_prev: int | None = None
        self.theta = np.zeros(n_links)
        self.theta_a = np.zeros(n_links)     # the latest accelerometer angles q_a of eq. (54)
        self.omega = np.zeros(n_links)
        self.samples = 0

    @property
    def initialized(self) -> bool:
        """True once a sample was processed."""
        return self.samples > 0

    def reset(self) -> None:
        """Restart every link's filter (54) from its accelerometer angle at the next sample."""
        for f in self.filters:
            f.reset()
        self._t_prev = None

    def update(self, imu_counts, t_us: int) -> None:
        """Feed one SAMPLE: raw (ax, ay, gz) counts per link and the device time (us)."""
        cal = self.calibration
        if self._t_prev is None:
            dt = 0.0
        else:
            dt = ((t_us - self._t_prev) % 2**32) * 1e-6
            if dt > self.MAX_DT:
                for f in self.filters:
                    f.reset()
                dt = 0.0
        self._t_prev = t_us
        # scalar math: this runs for every sample (2 x 500 Hz), numpy overhead would dominate
        for i, f in enumerate(self.filters):
            ax, ay, gz = imu_counts[i]
            s = cal.mount_sign[i]
            bias = cal.accel_bias[i]
            theta_a = cal.theta0[i] - s * math.atan2(ay / ACCEL_LSB_PER_G - bias[1], ax / ACCEL_LSB_PER_G - bias[0])
            if f.q is None:     # (re)start on the branch that puts the joint angle in (-pi, pi]
                ref = self.theta[i - 1] if i else 0.0
                theta_a = ref + (theta_a - ref + math.pi) % (2 * math.pi) - math.pi
            rate = s * (gz / GYRO_LSB_PER_RAD_S - cal.gyro_bias[i])
            self.theta[i] = f.update(theta_a, rate, dt)
            self.theta_a[i] = theta_a
            self.omega[i] = rate
        self.samples += 1

    def state(self) -> np.ndarray:
        """[q; qdot] in joint coordinates (the MultibodyPlant ``state`` port layout), docs/errata.md §13."""
        n = self.n_links
        x = np.empty(2 * n)
        prev_t = prev_w = 0.0
        for i in range(n):
            t, w = float(self.theta[i]), float(self.omega[i])
            x[i], x[n + i] = t - prev_t, w - prev_w
            prev_t, prev_w = t, w
        return x


def calibrate_static(imu_counts: np.ndarray, pose_q, mount_sign=None, max_rate_std: float = 0.05,
                     accel_bias=None) -> Calibration:
    """Startup calibration from samples taken with the arm at rest in the known joint pose ``pose_q``.

    Gyro bias: mean gyro z (rad/s).  Accelerometer offset: theta0 such that the mean accelerometer
    direction gives the pose's absolute link angle, theta0 = theta_pose + s * atan2(mean a_y, mean a_x).
    ``imu_counts`` has shape (samples, n_links, 3).  Raises :class:`CalibrationError` if the arm
    moved (gyro standard deviation above ``max_rate_std`` rad/s) or there are fewer than 10 samples.
    """
    counts = np.asarray(imu_counts, dtype=float)
    if counts.ndim != 3 or counts.shape[2] != 3:
        raise CalibrationError(f"expected samples of shape (k, n_links, 3), got {counts.shape}")
    k, n, _ = counts.shape
    if k < 10:
        raise CalibrationError(f"only {k} samples; need at least 10 at rest")
    pose_q = np.asarray(pose_q, dtype=float)
    if pose_q.shape != (n,):
        raise CalibrationError(f"pose has {pose_q.size} joints, the device reports {n} IMUs")
    sign = np.ones(n) if mount_sign is None else np.asarray(mount_sign, dtype=float)
    rates = counts[:, :, 2] / GYRO_LSB_PER_RAD_S
    spread = rates.std(axis=0)
    if np.any(spread > max_rate_std):
        raise CalibrationError(f"the arm moved during calibration (gyro std {np.round(spread, 3).tolist()} rad/s)")
    bias = np.zeros((n, 2)) if accel_bias is None else np.asarray(accel_bias, dtype=float)
    ax = counts[:, :, 0].mean(axis=0) / ACCEL_LSB_PER_G - bias[:, 0]
    ay = counts[:, :, 1].mean(axis=0) / ACCEL_LSB_PER_G - bias[:, 1]
    theta_pose, _ = joint_to_absolute(pose_q, np.zeros(n))
    theta0 = wrap_angle(theta_pose + sign * np.arctan2(ay, ax))
    return Calibration(gyro_bias=rates.mean(axis=0).tolist(), theta0=theta0.tolist(),
                       accel_bias=bias.tolist(), mount_sign=[int(s) for s in sign])
