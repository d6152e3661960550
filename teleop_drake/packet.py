"""The packet channel: typed configs (``!Packet``, jitter and loss kinds) and its Drake System.

``channel: !Packet {period: 0.001, jitter: !Uniform {width: 0.025}, loss: !GilbertElliott {p: 0.01,
r: 0.3}}`` in a TeleopConfig (or a preset name, :mod:`teleop_drake.channel`) sends each direction's
signal as packets every ``period`` seconds with the schedule of :mod:`teleop_drake.packet_schedule`
(docs/network.md §1).  The per-packet base delay is the direction's delay profile
(``forward_delay``/``backward_delay``, any kind), or ``delay`` when the packet config gives one.

:class:`PacketChannel` is a LeafSystem with discrete state only, updated every period: per direction a
ring of the last L sent samples (L = the schedule's span), the held packet, its index and send time.
Its outputs are functions of that state (zero-order hold, no direct feedthrough), or with
``receiver: extrapolate`` of the state and the time (q_b + q̇_b (t − t_b), arm states only).
"""


import dataclasses as dc
import math
import typing

import numpy as np
from pydrake.systems.framework import LeafSystem

from . import packet_schedule as ps
from .delay_profiles import DelayConfig, make_profile
from .errors import ConfigError

DIRECTIONS = ("forward", "backward")
RECEIVERS = ("hold", "extrapolate")
#: Most packets a run's schedule may hold per direction (duration / period), and most values in flight
#: (ring slots × packet width) a direction may keep: beyond them the schedule or the discrete state that
#: Drake copies at every tick would not fit a run's time or memory.
MAX_PACKETS = 20_000_000
MAX_IN_FLIGHT = 2_000_000


def _positive(prefix, name, value, allow_zero=True):
    ok = isinstance(value, (int, float)) and math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ConfigError(f"{prefix}.{name}", f"must be a finite number {'>= 0' if allow_zero else '> 0'}, got {value!r}")


def _probability(prefix, name, value, open_low=False):
    number = isinstance(value, (int, float)) and math.isfinite(value)
    if not (number and (0 < value <= 1 if open_low else 0 <= value <= 1)):
        raise ConfigError(f"{prefix}.{name}", f"must be a probability in {'(0' if open_low else '[0'}, 1], got {value!r}")


@dc.dataclass
class NoJitter:
    """Every packet takes the base delay."""

    def validate(self, prefix):
        """Nothing to check."""

    def draw(self, rng, count):
        """Zeros."""
        return np.zeros(count)


@dc.dataclass
class Uniform:
    """netem's default jitter: uniform in [−width, width] s (``delay T width``)."""

    width: float = 0.0

    def validate(self, prefix):
        """ConfigError naming ``width``."""
        _positive(prefix, "width", self.width)

    def draw(self, rng, count):
        """:func:`teleop_drake.packet_schedule.uniform_jitter`."""
        return ps.uniform_jitter(rng, count, self.width)


@dc.dataclass
class Normal:
    """netem's ``distribution normal``: N(0, sigma²) truncated at ±truncate·sigma."""

    sigma: float = 0.0
    truncate: float = 4.0

    def validate(self, prefix):
        """ConfigError naming the bad field."""
        _positive(prefix, "sigma", self.sigma)
        _positive(prefix, "truncate", self.truncate, allow_zero=False)

    def draw(self, rng, count):
        """:func:`teleop_drake.packet_schedule.normal_jitter`."""
        return ps.normal_jitter(rng, count, self.sigma, self.truncate)


@dc.dataclass
class ParetoNormal:
    """netem's ``distribution paretonormal``: sigma·(¼ normal + ¾ Pareto(α = 3)), heavy-tailed late packets."""

    sigma: float = 0.0

    def validate(self, prefix):
        """ConfigError naming ``sigma``."""
        _positive(prefix, "sigma", self.sigma)

    def draw(self, rng, count):
        """:func:`teleop_drake.packet_schedule.pareto_normal_jitter`."""
        return ps.pareto_normal_jitter(rng, count, self.sigma)


@dc.dataclass
class NoLoss:
    """No packet is lost."""

    def validate(self, prefix):
        """Nothing to check."""

    def draw(self, rng, count):
        """All False."""
        return np.zeros(count, dtype=bool)


@dc.dataclass
class Bernoulli:
    """Each packet lost independently with probability p (netem ``loss random``)."""

    p: float = 0.0

    def validate(self, prefix):
        """ConfigError naming ``p``."""
        _probability(prefix, "p", self.p)

    def draw(self, rng, count):
        """:func:`teleop_drake.packet_schedule.bernoulli_loss`."""
        return ps.bernoulli_loss(rng, count, self.p)


@dc.dataclass
class GilbertElliott:
    """netem's ``gemodel p r 1-h 1-k``: Good → Bad with p, Bad → Good with r, loss 1 − h in Bad, 1 − k in Good.

    The defaults (1 − h = 1, 1 − k = 0) are Gilbert's simple model: every packet in Bad is lost, bursts
    last 1/r packets on average and the loss rate is p/(p + r)."""

    p: float = 0.01
    r: float = 0.5
    one_minus_h: float = 1.0
    one_minus_k: float = 0.0

    def validate(self, prefix):
        """ConfigError naming the bad field."""
        _probability(prefix, "p", self.p)
        _probability(prefix, "r", self.r, open_low=True)
        _probability(prefix, "one_minus_h", self.one_minus_h)
        _probability(prefix, "one_minus_k", self.one_minus_k)

    def draw(self, rng, count):
        """:func:`teleop_drake.packet_schedule.gilbert_elliott_loss`."""
        return ps.gilbert_elliott_loss(rng, count, self.p, self.r, self.one_minus_h, self.one_minus_k)

    def rate(self) -> float:
        """The stationary loss rate."""
        return ps.gilbert_elliott_rate(self.p, self.r, self.one_minus_h, self.one_minus_k)


JitterKind = typing.Union[NoJitter, Uniform, Normal, ParetoNormal]
LossKind = typing.Union[NoLoss, Bernoulli, GilbertElliott]


@dc.dataclass
class Packet:
    """A packet channel (docs/network.md §1): send ``period`` (s), jitter and loss per packet, the receiver
    rule (``hold``: newest timestamp wins, zero-order hold; ``extrapolate``: the held arm state moved on
    by its velocity), an optional base ``delay`` for both directions (else the run's forward_delay and
    backward_delay), and recorded traces to replay instead of drawing (CSV: send_time, delay, lost)."""

    period: float = 0.001
    delay: typing.Optional[DelayConfig] = None
    jitter: JitterKind = dc.field(default_factory=NoJitter)
    loss: LossKind = dc.field(default_factory=NoLoss)
    receiver: str = "hold"
    forward_trace: str = ""
    backward_trace: str = ""

    def validate(self, prefix: str = "channel") -> None:
        """ConfigError naming the first bad field."""
        _positive(prefix, "period", self.period, allow_zero=False)
        if self.period < 1e-5:
            raise ConfigError(f"{prefix}.period", f"must be at least 1e-05 s (100 kHz), got {self.period!r}")
        if self.delay is not None:
            self.delay.validate(f"{prefix}.delay")
        for name in ("jitter", "loss"):
            kind = getattr(self, name)
            if not hasattr(kind, "draw"):
                raise ConfigError(f"{prefix}.{name}", f"needs a tagged kind, got {kind!r}")
            kind.validate(f"{prefix}.{name}")
        if self.receiver not in RECEIVERS:
            raise ConfigError(f"{prefix}.receiver", f"must be one of {RECEIVERS}, got {self.receiver!r}")

    def schedules(self, profiles: dict, duration: float, seeds: dict, prefix: str = "channel") -> dict:
        """Per direction the seeded :class:`~teleop_drake.packet_schedule.Schedule` over [0, duration]
        (a replayed trace when one is given; it must cover the run)."""
        self.validate(prefix)
        count = int(math.ceil(duration / self.period)) + 2
        if count > MAX_PACKETS:
            raise ConfigError(f"{prefix}.period", f"{count} packets per direction for {duration:g} s at {self.period:g} s "
                                                  f"exceed {MAX_PACKETS}; send less often or run shorter")
        out = {}
        for d in DIRECTIONS:
            trace = getattr(self, f"{d}_trace")
            if trace:
                sched = ps.read_trace(trace, f"{prefix}.{d}_trace")
                if len(sched.delay) < count:
                    raise ConfigError(f"{prefix}.{d}_trace", f"{trace}: {len(sched.delay)} packets end before the "
                                      f"run's {count} (duration {duration:g} s)")
                if abs(sched.period - self.period) > 1e-9 * self.period:
                    raise ConfigError(f"{prefix}.{d}_trace", f"{trace}: send period {sched.period:g} s is not "
                                      f"the channel's {self.period:g} s")
                out[d] = ps.Schedule(self.period, sched.delay[:count], sched.lost[:count])
                continue
            profile = profiles[d] if self.delay is None else make_profile(self.delay, duration, seeds[d], f"{prefix}.delay")
            out[d] = ps.schedule(self.period, count, profile.delay, self.jitter.draw, self.loss.draw, seeds[d])
        return out


class AgeProfile:
    """A direction's effective delay t − t_{b_k} (the held sample's age), in the delay-profile interface
    (``delay(t)``) that the station's logs read; ``h`` its largest value over the run."""

    def __init__(self, sched: ps.Schedule):
        self.schedule = sched
        ages = np.arange(len(sched.held)) * sched.period - sched.held * sched.period
        valid = sched.held >= 0
        self.h = float(ages[valid].max()) + sched.period if valid.any() else math.inf
        self.mu = 1.0

    def delay(self, t):
        """The held sample's age at t (before the first arrival: t, the age of the initial value)."""
        age = self.schedule.age(t)
        return np.where(np.isnan(age), np.asarray(t, dtype=float), age)


class PacketChannel(LeafSystem):
    """Both directions as packets (docs/network.md §1): per direction d an input ``<d>_state`` (size w),
    outputs ``<d>_delayed`` and ``<d>_delay`` (the held sample's age), and ``delayed`` = both directions.

    ``mode="state"``: the input is an arm's [q; q̇] (w = 2m) and ``<d>_delayed`` is q of the held packet
    (``receiver="extrapolate"``: q + q̇ (t − t_b)), as the controllers' ``delayed_position`` expects.
    ``mode="signal"``: the input is what a controller sends (w = any) and ``<d>_delayed`` is
    [held packet (w); its send time t_b] (−Ts before the first arrival), so a receiver can tell a fresh
    packet from a held one.  Every period the sender's sample enters the ring and the receiver takes the
    newest arrived packet (b_k of the schedule)."""

    def __init__(self, width: int, schedules: dict, mode: str = "state", receiver: str = "hold"):
        super().__init__()
        if mode not in ("state", "signal"):
            raise ValueError(f"mode must be 'state' or 'signal', got {mode!r}")
        self.width, self.mode, self.receiver = int(width), mode, receiver
        self.schedules = {d: schedules[d] for d in DIRECTIONS}
        self.period = float(self.schedules["forward"].period)
        self.profiles = {d: AgeProfile(s) for d, s in self.schedules.items()}
        self._held = tuple(s.held.tolist() for s in self.schedules.values())
        self._rings = tuple(s.span() for s in self.schedules.values())
        w = self.width
        if max(self._rings) * w > MAX_IN_FLIGHT:
            raise ConfigError("channel", f"{max(self._rings)} packets of {w} values in flight exceed {MAX_IN_FLIGHT} "
                                         f"values (the longest delay over the period); send less often")
        self.out_size = w // 2 if mode == "state" else w + 1
        # Layout per direction: ring (L·w) | held sample (w) | held index | held send time.
        self._offsets, offset = [], 0
        for ring in self._rings:
            self._offsets.append(offset)
            offset += ring * w + w + 2
        self._inputs = tuple(self.DeclareVectorInputPort(f"{d}_state", w) for d in DIRECTIONS)
        self._xd = self.DeclareDiscreteState(offset)
        deps = {self.xd_ticket()} if receiver == "hold" else {self.xd_ticket(), self.time_ticket()}
        self.DeclareVectorOutputPort("delayed", 2 * self.out_size, self._calc_both, prerequisites_of_calc=deps)
        for i, d in enumerate(DIRECTIONS):
            self.DeclareVectorOutputPort(f"{d}_delayed", self.out_size,
                                         lambda c, o, i=i: self._calc_one(c, o, i), prerequisites_of_calc=deps)
            self.DeclareVectorOutputPort(f"{d}_delay", 1, lambda c, o, d=d: o.SetAtIndex(
                0, float(self.profiles[d].delay(c.get_time()))), prerequisites_of_calc={self.time_ticket()})
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._tick)

    def _initialize(self, context, state):
        """Before any packet: every slot and the held sample are the sender's value at t = 0."""
        x = state.get_mutable_vector(self._xd).get_mutable_value()
        w = self.width
        for i, port in enumerate(self._inputs):
            u = port.Eval(context)
            o, ring = self._offsets[i], self._rings[i]
            x[o:o + ring * w] = np.tile(u, ring)
            x[o + ring * w:o + ring * w + w] = u
            x[o + ring * w + w] = -1.0
            x[o + ring * w + w + 1] = -self.period

    def _tick(self, context, state):
        """Tick k: the sample enters slot k mod L; a newer arrived packet b_k becomes the held one (§1.2)."""
        k = int(round(context.get_time() / self.period))
        x = state.get_mutable_vector(self._xd).get_mutable_value()
        w = self.width
        for i, port in enumerate(self._inputs):
            o, ring, held = self._offsets[i], self._rings[i], self._held[i]
            slot = o + (k % ring) * w
            x[slot:slot + w] = port.Eval(context)
            b = held[k] if k < len(held) else held[-1]
            h = o + ring * w
            if b >= 0 and b != int(x[h + w]):
                src = o + (b % ring) * w
                x[h:h + w] = x[src:src + w]
                x[h + w] = b
                x[h + w + 1] = b * self.period

    def _value(self, context, x, i, out, j):
        w, o, ring = self.width, self._offsets[i], self._rings[i]
        h = o + ring * w
        if self.mode == "signal":
            out[j:j + w] = x[h:h + w]
            out[j + w] = x[h + w + 1]
            return
        m = w // 2
        if self.receiver == "extrapolate":
            age = context.get_time() - max(x[h + w + 1], 0.0)
            out[j:j + m] = x[h:h + m] + age * x[h + m:h + w]
        else:
            out[j:j + m] = x[h:h + m]

    def _calc_both(self, context, output):
        x = context.get_discrete_state(self._xd).get_value()
        out = output.get_mutable_value()
        self._value(context, x, 0, out, 0)
        self._value(context, x, 1, out, self.out_size)

    def _calc_one(self, context, output, i):
        x = context.get_discrete_state(self._xd).get_value()
        self._value(context, x, i, output.get_mutable_value(), 0)

    def held_index(self, context, direction: str) -> int:
        """The index b of the packet ``direction`` holds in this channel's ``context`` (−1: none yet)."""
        i = DIRECTIONS.index(direction)
        x = context.get_discrete_state(self._xd).get_value()
        return int(x[self._offsets[i] + self._rings[i] * self.width + self.width])
