"""Time-varying communication delays T(t) (Assumption 4, eqs. (9)–(10)) and their typed configs.

A direction of the channel is a :class:`DelayConfig`: the bounds ``h`` (max T) and ``mu``
(max |Ṫ|) that the certificate uses, and a ``profile``, one of the registered kinds, read by
``yaml_load_typed`` as a tagged union::

    forward_delay: {h: 0.8, mu: 0.72}                                  # Random (the default)
    forward_delay: {h: 0.8, mu: 0.5, profile: !Constant {value: 0.4}}
    forward_delay: {h: 0.8, mu: 0.5, profile: !Sinusoid {mean: 0.45, amplitude: 0.3, frequency: 0.2, phase: 0.0}}
    forward_delay: {h: 0.8, mu: 0.5, profile: !Recorded {csv: trace.csv}}

A new kind is one dataclass with ``validate(h, mu, prefix)`` and ``make(h, mu, duration, seed,
prefix)``, registered with :func:`delay_kind`.  Profiles are pure functions of time:
``delay(t)`` and ``rate(t)``.
"""

import bisect
import csv
import dataclasses as dc
import math
import typing
import warnings

import numpy as np

from .errors import ConfigError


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
    """T(t) = mean + amplitude sin(2π f t + phase); |Ṫ| <= 2π f amplitude."""

    def __init__(self, mean: float, amplitude: float, frequency: float, phase: float = 0.0):
        self.mean, self.amplitude, self.omega = float(mean), float(amplitude), 2 * math.pi * float(frequency)
        self.phase = float(phase)
        self.h, self.mu = self.mean + self.amplitude, self.omega * self.amplitude

    def delay(self, t):
        return self.mean + self.amplitude * np.sin(self.omega * np.asarray(t, dtype=float) + self.phase)

    def rate(self, t):
        return self.amplitude * self.omega * np.cos(self.omega * np.asarray(t, dtype=float) + self.phase)


class PiecewiseLinearDelay(DelayProfile):
    """T(t) linear between knots (t_k, T_k), held constant outside; rate is the segment slope."""

    def __init__(self, times, values):
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(values, dtype=float)
        if self.times.ndim != 1 or self.times.shape != self.values.shape or len(self.times) < 1:
            raise ConfigError("delay.csv", "needs matching 1-D time and delay columns")
        if not np.all(np.isfinite(self.times)):
            raise ConfigError("delay.csv", "times must be finite")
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
    level = float(rng.uniform(t_min, h))
    slopes = rng.uniform(-0.999 * mu, 0.999 * mu, size=count - 1).tolist()
    values = [level]
    low, high, step = float(t_min), float(h), float(segment)
    for slope in slopes:            # plain floats: the same IEEE operations as on numpy scalars, faster
        level = min(high, max(low, level + slope * step))
        values.append(level)
    profile = PiecewiseLinearDelay(times, np.array(values))
    profile.h, profile.mu = float(h), float(mu)
    return profile


def load_delay_csv(path: str, field: str = "delay.csv") -> PiecewiseLinearDelay:
    """A recorded delay trace: CSV with columns time, delay (a header row is allowed)."""
    rows = []
    try:
        with open(path, newline="") as f:
            for row in csv.reader(f):
                if not row or row[0].strip().startswith("#"):
                    continue
                try:
                    t, T = float(row[0]), float(row[1])
                except (ValueError, IndexError):
                    if rows:
                        raise ConfigError(field, f"{path}: bad row {row!r}") from None
                    continue  # a header row
                if not (math.isfinite(t) and math.isfinite(T)):
                    raise ConfigError(field, f"{path}: non-finite value in row {row!r}")
                if len([c for c in row if c.strip()]) != 2:
                    raise ConfigError(field, f"{path}: row {row!r} needs 2 fields (time, delay)")
                rows.append((t, T))
    except OSError as exc:
        raise ConfigError(field, f"cannot read {path}: {exc.strerror}") from None
    except (UnicodeDecodeError, csv.Error):
        raise ConfigError(field, f"{path}: not a text CSV file") from None
    if not rows:
        raise ConfigError(field, f"{path}: no (time, delay) rows")
    t, T = zip(*rows)
    try:
        return PiecewiseLinearDelay(t, T)
    except ConfigError as exc:          # named by the config field that gave the file
        raise ConfigError(field, f"{path}: {str(exc).split(': ', 1)[-1]}") from None


DELAY_KINDS: dict = {}


def delay_kind(cls):
    """Register a delay-kind config dataclass (its class name is its YAML tag)."""
    DELAY_KINDS[cls.__name__] = cls
    return cls


@delay_kind
@dc.dataclass
class Random:
    """Bounded-rate random delay (Fig. 3), seeded: t_min <= T <= h, |Ṫ| <= 0.999 mu, piecewise linear."""

    t_min: float = 0.1
    segment: float = 0.05

    def validate(self, h: float, mu: float, prefix: str) -> None:
        """ConfigError naming the bad field."""
        if not (math.isfinite(self.t_min) and 0 < self.t_min <= h):
            raise ConfigError(f"{prefix}.t_min", f"must satisfy 0 < t_min <= h = {h}, got {self.t_min!r}")
        if not (math.isfinite(self.segment) and self.segment > 0):
            raise ConfigError(f"{prefix}.segment", f"must be > 0, got {self.segment!r}")

    def make(self, h, mu, duration, seed, prefix):
        """The profile over [0, duration + h]."""
        return random_delay(h, mu, self.t_min, duration + h, seed, self.segment)


@delay_kind
@dc.dataclass
class Constant:
    """T(t) = value (the constant-delay case of the spectrum analysis)."""

    value: float = 0.5

    def validate(self, h: float, mu: float, prefix: str) -> None:
        """ConfigError naming the bad field."""
        if not (math.isfinite(self.value) and 0 <= self.value <= h):
            raise ConfigError(f"{prefix}.value", f"must satisfy 0 <= value <= h = {h}, got {self.value!r}")

    def make(self, h, mu, duration, seed, prefix):
        """The constant profile."""
        return ConstantDelay(self.value)


@delay_kind
@dc.dataclass
class Sinusoid:
    """T(t) = mean + amplitude sin(2π frequency t + phase)."""

    mean: float = 0.45
    amplitude: float = 0.3
    frequency: float = 0.2
    phase: float = 0.0

    def validate(self, h: float, mu: float, prefix: str) -> None:
        """ConfigError naming the bad field (bounds h and mu must hold)."""
        for name in ("mean", "amplitude", "frequency", "phase"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{prefix}.{name}", f"must be finite, got {getattr(self, name)!r}")
        if not (self.amplitude >= 0 and self.mean - self.amplitude > 0 and self.mean + self.amplitude <= h):
            raise ConfigError(f"{prefix}.amplitude",
                              f"need 0 < mean - amplitude and mean + amplitude <= h = {h} "
                              f"(mean={self.mean}, amplitude={self.amplitude})")
        if self.frequency < 0:
            raise ConfigError(f"{prefix}.frequency", f"must be >= 0, got {self.frequency!r}")
        rate = 2 * math.pi * self.frequency * self.amplitude
        if self.amplitude > 0 and rate > mu:
            raise ConfigError(f"{prefix}.frequency",
                              f"the rate 2π·frequency·amplitude = {rate:.4g} must not exceed mu = {mu}")

    def make(self, h, mu, duration, seed, prefix):
        """The sinusoidal profile."""
        return SinusoidDelay(self.mean, self.amplitude, self.frequency, self.phase)


@delay_kind
@dc.dataclass
class Recorded:
    """A recorded trace: CSV with columns time, delay (linear in between, held after the end)."""

    csv: str = ""

    def validate(self, h: float, mu: float, prefix: str) -> None:
        """ConfigError naming the bad field (the file itself is read by ``make``)."""
        if not self.csv:
            raise ConfigError(f"{prefix}.csv", "a recorded delay needs a CSV file (columns: time, delay)")

    def make(self, h, mu, duration, seed, prefix):
        """The recorded profile; refused if it breaks h or mu, warned if shorter than the run."""
        profile = load_delay_csv(self.csv, f"{prefix}.csv")
        if profile.h > h:
            raise ConfigError(f"{prefix}.csv", f"recorded trace exceeds h = {h} (max {profile.h:.4g})")
        if profile.mu > mu:
            raise ConfigError(f"{prefix}.csv", f"recorded trace's rate {profile.mu:.4g} exceeds mu = {mu}")
        if profile.times[-1] < duration:
            warnings.warn(f"{prefix}.csv: the trace ends at {profile.times[-1]:g} s, before the run's "
                          f"{duration:g} s; its last delay is held", stacklevel=2)
        return profile


DelayKind = typing.Union[tuple(DELAY_KINDS.values())]


#: Largest delay bound h (s): the delay history it needs stays in memory.
MAX_DELAY = 1e4


@dc.dataclass
class DelayConfig:
    """One direction of the channel: bounds h (max T, s) and mu (max |Ṫ|), and the profile kind.

    Defaults: the paper's forward path, h = 0.8 s, μ = 0.72, a seeded random profile.
    """

    h: float = 0.8
    mu: float = 0.72
    profile: DelayKind = dc.field(default_factory=Random)

    def validate(self, prefix: str = "delay") -> None:
        """Raise ConfigError naming the first bad field (h <= 0, mu outside [0, 1), ...)."""
        if not (isinstance(self.h, (int, float)) and math.isfinite(self.h) and self.h > 0):
            raise ConfigError(f"{prefix}.h", f"the delay bound must be > 0, got {self.h!r}")
        if self.h > MAX_DELAY:
            raise ConfigError(f"{prefix}.h", f"the delay bound must be at most {MAX_DELAY:g} s, got {self.h!r}")
        if not (isinstance(self.mu, (int, float)) and math.isfinite(self.mu) and 0 <= self.mu < 1):
            raise ConfigError(f"{prefix}.mu", f"the delay-rate bound must satisfy 0 <= mu < 1, got {self.mu!r}")
        if type(self.profile).__name__ not in DELAY_KINDS:
            raise ConfigError(f"{prefix}.profile", f"must be one of {sorted(DELAY_KINDS)}, got {self.profile!r}")
        self.profile.validate(self.h, self.mu, f"{prefix}.profile")


def make_profile(cfg: DelayConfig, duration: float, seed: int, prefix: str = "delay") -> DelayProfile:
    """The delay profile a DelayConfig describes (random profiles are seeded by ``seed``)."""
    cfg.validate(prefix)
    return cfg.profile.make(cfg.h, cfg.mu, duration, seed, f"{prefix}.profile")
