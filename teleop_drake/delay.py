"""Time-varying communication delays (paper Assumption 4, eqs. 9-10) and the delay block.

Profiles are pure functions of time: ``delay(t)`` and ``rate(t)``; each knows its bounds ``h``
(max T) and ``mu`` (max |Ṫ|).  :class:`VariableDelay` is a Drake LeafSystem with history state
that outputs u(t − T(t)).
"""

import bisect
import csv
import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from .errors import ConfigError

DELAY_KINDS = ("random", "constant", "sinusoid", "recorded")


@dc.dataclass
class DelayConfig:
    """One direction of the channel.  Defaults: the paper's forward path, h = 0.8 s, μ = 0.72.

    ``kind``: ``random`` (bounded-rate random, seeded; t_min <= T <= h, |Ṫ| <= mu),
    ``constant`` (T = value), ``sinusoid`` (T = mean + amplitude sin(2π frequency t)) or
    ``recorded`` (CSV file with columns time, delay; linear in between, held after the end).
    """

    kind: str = "random"
    h: float = 0.8
    mu: float = 0.72
    t_min: float = 0.1
    segment: float = 0.05
    value: float = 0.5
    mean: float = 0.45
    amplitude: float = 0.3
    frequency: float = 0.2
    csv: str = ""

    def validate(self, prefix: str = "delay") -> None:
        """Raise ConfigError naming the first bad field (h <= 0, mu outside [0, 1), ...)."""
        if self.kind not in DELAY_KINDS:
            raise ConfigError(f"{prefix}.kind", f"must be one of {DELAY_KINDS}, got {self.kind!r}")
        if not (math.isfinite(self.h) and self.h > 0):
            raise ConfigError(f"{prefix}.h", f"the delay bound must be > 0, got {self.h!r}")
        if not (math.isfinite(self.mu) and 0 <= self.mu < 1):
            raise ConfigError(f"{prefix}.mu", f"the delay-rate bound must satisfy 0 <= mu < 1, got {self.mu!r}")
        if self.kind == "random":
            if not (0 < self.t_min <= self.h):
                raise ConfigError(f"{prefix}.t_min", f"must satisfy 0 < t_min <= h = {self.h}, got {self.t_min!r}")
            if not self.segment > 0:
                raise ConfigError(f"{prefix}.segment", f"must be > 0, got {self.segment!r}")
        elif self.kind == "constant":
            if not (0 <= self.value <= self.h):
                raise ConfigError(f"{prefix}.value", f"must satisfy 0 <= value <= h = {self.h}, got {self.value!r}")
        elif self.kind == "sinusoid":
            if not (self.amplitude >= 0 and self.mean - self.amplitude > 0 and self.mean + self.amplitude <= self.h):
                raise ConfigError(f"{prefix}.amplitude",
                                  f"need 0 < mean - amplitude and mean + amplitude <= h = {self.h} "
                                  f"(mean={self.mean}, amplitude={self.amplitude})")
            if 2 * math.pi * self.frequency * self.amplitude >= max(self.mu, 1e-300) and self.amplitude > 0:
                raise ConfigError(f"{prefix}.frequency",
                                  f"the rate 2π·frequency·amplitude = {2 * math.pi * self.frequency * self.amplitude:.4g} "
                                  f"must be below mu = {self.mu}")
        elif self.kind == "recorded" and not self.csv:
            raise ConfigError(f"{prefix}.csv", "a recorded delay needs a CSV file (columns: time, delay)")


class DelayProfile:
    """T(t) with bounds h (max T) and mu (max |Ṫ|); ``delay``/``rate`` accept scalars or arrays."""

    h: float
    mu: float

    def delay(self, t):
        """T(t), the delay of eq. (9) (0 < T <= h)."""
        raise NotImplementedError

    def rate(self, t):
        """Ṫ(t), bounded by mu as in eq. (10)."""
        raise NotImplementedError


class ConstantDelay(DelayProfile):
    """T(t) = value (the constant-delay case of the spectrum analysis)."""

    def __init__(self, value: float):
        self.value = float(value)
        self.h, self.mu = self.value, 0.0

    def delay(self, t):
        return np.full_like(np.asarray(t, dtype=float), self.value) if np.ndim(t) else self.value

    def rate(self, t):
        return np.zeros_like(np.asarray(t, dtype=float)) if np.ndim(t) else 0.0


class SinusoidDelay(DelayProfile):
    """T(t) = mean + amplitude sin(2π f t); |Ṫ| <= 2π f amplitude."""

    def __init__(self, mean: float, amplitude: float, frequency: float):
        self.mean, self.amplitude, self.omega = float(mean), float(amplitude), 2 * math.pi * float(frequency)
        self.h, self.mu = self.mean + self.amplitude, self.omega * self.amplitude

    def delay(self, t):
        return self.mean + self.amplitude * np.sin(self.omega * np.asarray(t, dtype=float))

    def rate(self, t):
        return self.amplitude * self.omega * np.cos(self.omega * np.asarray(t, dtype=float))


class PiecewiseLinearDelay(DelayProfile):
    """T(t) linear between knots (t_k, T_k), held constant outside; rate is the segment slope."""

    def __init__(self, times, values):
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(values, dtype=float)
        if self.times.ndim != 1 or self.times.shape != self.values.shape or len(self.times) < 1:
            raise ConfigError("delay.csv", "needs matching 1-D time and delay columns")
        if np.any(np.diff(self.times) <= 0):
            raise ConfigError("delay.csv", "times must be strictly increasing")
        if np.any(self.values <= 0) or not np.all(np.isfinite(self.values)):
            raise ConfigError("delay.csv", "delays must be positive and finite")
        slopes = np.diff(self.values) / np.diff(self.times) if len(self.times) > 1 else np.zeros(0)
        if np.any(np.abs(slopes) >= 1):
            raise ConfigError("delay.csv", f"|dT/dt| reaches {np.abs(slopes).max():.3g} >= 1 (non-causal channel)")
        self._slopes = slopes
        self._t, self._v = self.times.tolist(), self.values.tolist()
        self.h = float(self.values.max())
        self.mu = float(np.abs(slopes).max()) if len(slopes) else 0.0

    def delay(self, t):
        if np.ndim(t):
            return np.interp(t, self.times, self.values)
        k = bisect.bisect_right(self._t, t)
        if k == 0:
            return self._v[0]
        if k == len(self._t):
            return self._v[-1]
        t0, t1 = self._t[k - 1], self._t[k]
        return self._v[k - 1] + (t - t0) * (self._v[k] - self._v[k - 1]) / (t1 - t0)

    def rate(self, t):
        t = np.asarray(t, dtype=float)
        k = np.searchsorted(self.times, t, side="right") - 1
        slopes = np.concatenate([[0.0], self._slopes, [0.0]])
        return slopes[np.clip(k + 1, 0, len(slopes) - 1)]


def random_delay(h: float, mu: float, t_min: float, duration: float, seed: int, segment: float = 0.05):
    """Bounded-rate random delay (Fig. 3): piecewise linear, t_min <= T <= h, |Ṫ| <= 0.999 mu.

    Every segment's slope is drawn uniformly in [−0.999 mu, 0.999 mu]; the level is clipped to
    [t_min, h], which only lowers slopes, so both bounds hold by construction.
    """
    rng = np.random.default_rng(seed)
    count = int(math.ceil(max(duration, segment) / segment)) + 2
    times = np.arange(count) * segment
    values = np.empty(count)
    values[0] = rng.uniform(t_min, h)
    slopes = rng.uniform(-0.999 * mu, 0.999 * mu, size=count - 1)
    for k in range(count - 1):
        values[k + 1] = min(h, max(t_min, values[k] + slopes[k] * segment))
    profile = PiecewiseLinearDelay(times, values)
    profile.h, profile.mu = float(h), float(mu)
    return profile


def load_delay_csv(path: str) -> PiecewiseLinearDelay:
    """A recorded delay trace: CSV with columns time, delay (a header row is allowed)."""
    rows = []
    try:
        with open(path, newline="") as f:
            for row in csv.reader(f):
                if not row or row[0].strip().startswith("#"):
                    continue
                try:
                    rows.append((float(row[0]), float(row[1])))
                except (ValueError, IndexError):
                    if rows:
                        raise ConfigError("delay.csv", f"{path}: bad row {row!r}") from None
    except OSError as exc:
        raise ConfigError("delay.csv", f"cannot read {path}: {exc.strerror}") from None
    if not rows:
        raise ConfigError("delay.csv", f"{path}: no (time, delay) rows")
    t, T = zip(*rows)
    return PiecewiseLinearDelay(t, T)


def make_profile(cfg: DelayConfig, duration: float, seed: int, prefix: str = "delay") -> DelayProfile:
    """The delay profile a DelayConfig describes (random profiles are seeded by ``seed``)."""
    cfg.validate(prefix)
    if cfg.kind == "constant":
        return ConstantDelay(cfg.value)
    if cfg.kind == "sinusoid":
        return SinusoidDelay(cfg.mean, cfg.amplitude, cfg.frequency)
    if cfg.kind == "recorded":
        profile = load_delay_csv(cfg.csv)
        if profile.h > cfg.h or profile.mu >= 1:
            raise ConfigError(f"{prefix}.csv", f"recorded trace exceeds h = {cfg.h} (max {profile.h:.4g})")
        return profile
    return random_delay(cfg.h, cfg.mu, cfg.t_min, duration + cfg.h, seed, cfg.segment)


class History:
    """Samples (t_k, u_k, u̇_k) of a signal, oldest first; copies only the live window."""

    def __init__(self, size: int):
        self.size = size
        self.t: list = []
        self.u: list = []
        self.du: list = []

    def __deepcopy__(self, memo):
        other = History(self.size)
        other.t, other.u, other.du = list(self.t), list(self.u), list(self.du)
        return other

    def append(self, t: float, u: np.ndarray, du: np.ndarray, keep_after: float) -> None:
        """Add the sample at time t (replacing one at the same time) and drop unreachable ones."""
        if self.t and t <= self.t[-1]:
            self.t.pop(), self.u.pop(), self.du.pop()
        self.t.append(t)
        self.u.append(np.array(u))
        self.du.append(np.array(du))
        # Drop samples no query can reach, keeping one at or before keep_after.
        k = bisect.bisect_right(self.t, keep_after) - 1
        if k > 0:
            del self.t[:k], self.u[:k], self.du[:k]


def hermite(t0, u0, d0, t1, u1, d1, t):
    """Cubic Hermite interpolation on [t0, t1] (error <= Δ⁴ max|u⁗| / 384)."""
    dt = t1 - t0
    if dt <= 0:
        return u1
    s = (t - t0) / dt
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * u0 + (s3 - 2 * s2 + s) * dt * d0
            + (-2 * s3 + 3 * s2) * u1 + (s3 - s2) * dt * d1)


class VariableDelay(LeafSystem):
    """Delay block: output ``delayed`` = u(t − T(t)) (the delayed terms of eqs. 16-17, 27-28).

    Ports: input ``u`` (size m) and, if ``with_derivative``, input ``u_dot`` (m, the derivative
    of u, e.g. the velocity when u is a position) which upgrades interpolation from linear
    (error <= Δ² max|ü| / 8) to cubic Hermite (error <= Δ⁴ max|u⁗| / 384), Δ being the spacing of
    stored samples (one per integrator step, so at most the simulator's max step).  Output
    ``delay`` is T(t).  History is abstract state, sampled at initialization and at the start of
    every integrator step; before the first sample the initial value is held.  Between the last
    sample and now, the current input closes the interval, so any T(t) >= 0 is served.
    """

    def __init__(self, size: int, profile: DelayProfile, with_derivative: bool = True):
        super().__init__()
        self.size = int(size)
        self.profile = profile
        self._u = self.DeclareVectorInputPort("u", self.size)
        self._du = self.DeclareVectorInputPort("u_dot", self.size) if with_derivative else None
        self._history = self.DeclareAbstractState(AbstractValue.Make(History(self.size)))
        self.DeclareVectorOutputPort("delayed", self.size, self._calc_delayed)
        self.DeclareVectorOutputPort("delay", 1, self._calc_delay,
                                     prerequisites_of_calc={self.time_ticket()})
        self.DeclareInitializationUnrestrictedUpdateEvent(self._record)
        self.DeclarePerStepUnrestrictedUpdateEvent(self._record)

    def _derivative(self, context):
        return self._du.Eval(context) if self._du is not None else np.zeros(self.size)

    def _record(self, context, state):
        t = context.get_time()
        history = state.get_mutable_abstract_state(self._history).get_mutable_value()
        history.append(t, self._u.Eval(context), self._derivative(context), t - self.profile.h - 1e-9)

    def _calc_delay(self, context, output):
        output.SetAtIndex(0, float(self.profile.delay(context.get_time())))

    def _calc_delayed(self, context, output):
        t = context.get_time()
        tq = t - float(self.profile.delay(t))
        history = context.get_abstract_state(self._history).get_value()
        ts = history.t
        if not ts:
            output.SetFromVector(self._u.Eval(context))
            return
        if tq <= ts[0]:
            output.SetFromVector(history.u[0])
            return
        hermite_mode = self._du is not None
        if tq >= ts[-1]:
            t0, u0, d0 = ts[-1], history.u[-1], history.du[-1]
            t1, u1 = t, self._u.Eval(context)
            d1 = self._derivative(context)
        else:
            k = bisect.bisect_right(ts, tq) - 1
            t0, u0, d0 = ts[k], history.u[k], history.du[k]
            t1, u1, d1 = ts[k + 1], history.u[k + 1], history.du[k + 1]
        if hermite_mode:
            output.SetFromVector(hermite(t0, u0, d0, t1, u1, d1, tq))
        else:
            s = 0.0 if t1 <= t0 else (tq - t0) / (t1 - t0)
            output.SetFromVector((1 - s) * u0 + s * u1)
