"""The packet channel's schedule as pure functions: per-packet delays, jitter, loss, arrivals and the
receiver's newest-timestamp-wins rule (docs/network.md §1).

A direction sends packet j at t_j = j·Ts.  Its delay is d_j = max(0, T(t_j) + J_j), T a delay profile
(:mod:`teleop_drake.delay_profiles`) and J_j the jitter; it is lost with the loss model's draw.  The
receiver runs at the same period: packet j is usable from tick

    a_j = max(j + 1, ⌈(t_j + d_j)/Ts⌉)                                   (§1.2)

(a packet is never read in the tick that sends it), and at tick k the receiver holds the packet with
the newest send time among those arrived, b_k = max{j : a_j ≤ k, j not lost} (−1: none yet).  Jitter
larger than Ts reorders packets; an older packet arriving after a newer one is discarded by this rule.

Nothing here depends on the signal carried, so a run's schedule is computed once, before the run,
from the seed: :func:`schedule`.  A schedule is written and read back as a CSV trace (send time,
delay, lost): :func:`write_trace`, :func:`read_trace`.
"""

from __future__ import annotations

import csv
import dataclasses as dc
import math

import numpy as np

from .errors import ConfigError


# --- jitter (netem's delay distributions, docs/network.md §1.1) ---------------------------------------

def uniform_jitter(rng, count: int, width: float) -> np.ndarray:
    """netem's default distribution: J uniform in [−width, width] (``delay T width``)."""
    return rng.uniform(-width, width, size=count)


def normal_jitter(rng, count: int, sigma: float, truncate: float = 4.0) -> np.ndarray:
    """``distribution normal``: J ~ N(0, σ²) truncated to |J| ≤ truncate·σ (redrawn outside)."""
    out = rng.normal(0.0, sigma, size=count)
    if sigma > 0:
        bad = np.abs(out) > truncate * sigma
        while bad.any():
            out[bad] = rng.normal(0.0, sigma, size=int(bad.sum()))
            bad = np.abs(out) > truncate * sigma
    return out


def pareto_normal_jitter(rng, count: int, sigma: float) -> np.ndarray:
    """``distribution paretonormal``: J = σ·(¼ Z + ¾ P), Z ~ N(0, 1) and P a Pareto(α = 3) deviate centred
    and scaled to unit variance (netem's mixture of its normal and Pareto tables, docs/network.md §1.1)."""
    alpha = 3.0
    mean, var = alpha / (alpha - 1), alpha / ((alpha - 1) ** 2 * (alpha - 2))
    pareto = (rng.pareto(alpha, size=count) + 1.0 - mean) / math.sqrt(var)
    return sigma * (0.25 * rng.normal(size=count) + 0.75 * pareto)


# --- loss (Bernoulli; netem's gemodel, docs/network.md §1.3) -----------------------------------------

def bernoulli_loss(rng, count: int, p: float) -> np.ndarray:
    """Each packet lost independently with probability p (netem ``loss random p``)."""
    return rng.random(count) < p


def gilbert_elliott_loss(rng, count: int, p: float, r: float, one_minus_h: float, one_minus_k: float) -> np.ndarray:
    """netem's ``gemodel p r 1-h 1-k``: a two-state Markov chain, Good → Bad with probability p, Bad → Good
    with r; a packet is lost with probability 1 − k in Good and 1 − h in Bad, decided in the state the
    packet finds (netem's order: the transition is drawn first, the loss in the state before it).
    Starts in Good."""
    u_move, u_loss = rng.random(count), rng.random(count)
    lost = np.zeros(count, dtype=bool)
    bad = False
    for j in range(count):      # a Markov chain: sequential, ≈ 0.3 µs per packet
        if bad:
            lost[j] = u_loss[j] < one_minus_h
            if u_move[j] < r:
                bad = False
        else:
            lost[j] = u_loss[j] < one_minus_k
            if u_move[j] < p:
                bad = True
    return lost


def gilbert_elliott_rate(p: float, r: float, one_minus_h: float, one_minus_k: float) -> float:
    """Stationary loss rate π_G (1 − k) + π_B (1 − h), π_B = p/(p + r)."""
    bad = p / (p + r)
    return (1 - bad) * one_minus_k + bad * one_minus_h


def burst_lengths(lost) -> np.ndarray:
    """Lengths of the runs of consecutive lost packets."""
    lost = np.asarray(lost, dtype=np.int8)
    edges = np.diff(np.concatenate([[0], lost, [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


# --- the schedule ------------------------------------------------------------------------------------

@dc.dataclass
class Schedule:
    """One direction's packets: send period, per-packet delay d_j and loss flag, and the receiver's view.

    ``arrival[j]`` = a_j (§1.2), ``held[k]`` = b_k, the packet held at tick k (−1: none yet).
    """

    period: float
    delay: np.ndarray
    lost: np.ndarray
    arrival: np.ndarray = dc.field(init=False)
    held: np.ndarray = dc.field(init=False)

    def __post_init__(self):
        self.delay = np.asarray(self.delay, dtype=float)
        self.lost = np.asarray(self.lost, dtype=bool)
        self.arrival, self.held = receiver(self.period, self.delay, self.lost)

    @property
    def send_times(self) -> np.ndarray:
        """t_j = j·Ts."""
        return np.arange(len(self.delay)) * self.period

    def span(self) -> int:
        """Most ticks a delivered packet waits between sending and use, plus one (the sender's ring size)."""
        j = np.arange(len(self.delay))
        used = np.unique(self.held[self.held >= 0])
        return int(np.max(self.arrival[used] - j[used])) + 1 if len(used) else 1

    def tick_at(self, t) -> np.ndarray:
        """The tick whose held packet the receiver shows at time t as a step ending at t sees it:
        ⌈t/Ts⌉ − 1 (the update of tick k acts at the start of the step from t_k; −1 at t = 0)."""
        t = np.asarray(t, dtype=float)
        return np.minimum(np.ceil(t / self.period - 1e-9).astype(int) - 1, len(self.held) - 1)

    def age(self, t) -> np.ndarray:
        """The age t − t_b of the held sample at times t (NaN before the first arrival): the channel's
        effective delay."""
        t = np.asarray(t, dtype=float)
        k = self.tick_at(t)
        b = np.where(k >= 0, self.held[np.maximum(k, 0)], -1)
        return np.where(b >= 0, t - b * self.period, np.nan)

    def longest_loss_run(self) -> int:
        """The longest run of consecutive lost packets (N of docs/network.md §4)."""
        runs = burst_lengths(self.lost)
        return int(runs.max()) if len(runs) else 0


def receiver(period: float, delay, lost) -> tuple:
    """(a, b): the arrival tick of every packet and the packet held at every tick under newest-timestamp-wins
    with zero-order hold (§1.2); vectorised: b is the running max of the newest packet arriving per tick."""
    count = len(delay)
    j = np.arange(count)
    arrival = np.maximum(j + 1, np.ceil((j * period + np.asarray(delay)) / period - 1e-9).astype(np.int64))
    newest = np.full(count, -1, dtype=np.int64)
    ok = (~np.asarray(lost)) & (arrival < count)
    np.maximum.at(newest, arrival[ok], j[ok])
    return arrival, np.maximum.accumulate(newest)


def schedule(period: float, count: int, base_delay, jitter, loss, seed: int) -> Schedule:
    """The seeded schedule of ``count`` packets: d_j = max(0, base_delay(t_j) + J_j), losses from ``loss``.

    ``jitter(rng, count)`` and ``loss(rng, count)`` are draws (e.g. ``lambda rng, c: uniform_jitter(rng, c, w)``);
    jitter and loss use independent streams of ``seed``."""
    jitter_seed, loss_seed = np.random.SeedSequence(seed).spawn(2)
    t = np.arange(count) * period
    base = np.asarray(base_delay(t), dtype=float) * np.ones(count)
    delay = np.maximum(0.0, base + jitter(np.random.default_rng(jitter_seed), count))
    lost = loss(np.random.default_rng(loss_seed), count)
    return Schedule(period, delay, lost)


def write_trace(sched: Schedule, path: str) -> None:
    """The schedule as CSV: send_time, delay, lost (1 marks a lost packet)."""
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["send_time", "delay", "lost"])
        for t, d, lost in zip(sched.send_times.tolist(), sched.delay.tolist(), sched.lost.tolist()):
            out.writerow([repr(t), repr(d), int(lost)])


def read_trace(path: str, field: str = "trace") -> Schedule:
    """A recorded trace (send_time, delay, lost; header allowed): evenly spaced send times from 0, delays
    ≥ 0; its period is the send-time spacing.  ConfigError naming ``field`` on any bad row."""
    rows = []
    try:
        with open(path, newline="") as f:
            for row in csv.reader(f):
                if not row or row[0].strip().startswith("#"):
                    continue
                try:
                    t, d, lost = float(row[0]), float(row[1]), int(row[2])
                except (ValueError, IndexError):
                    if rows:
                        raise ConfigError(field, f"{path}: bad row {row!r} (send_time, delay, lost)") from None
                    continue   # a header row
                if not (math.isfinite(t) and math.isfinite(d) and d >= 0 and lost in (0, 1)):
                    raise ConfigError(field, f"{path}: row {row!r} needs a finite time, a delay >= 0 and lost 0 or 1")
                rows.append((t, d, lost))
    except OSError as exc:
        raise ConfigError(field, f"cannot read {path}: {exc.strerror}") from None
    except (UnicodeDecodeError, csv.Error):
        raise ConfigError(field, f"{path}: not a text CSV file") from None
    if len(rows) < 2:
        raise ConfigError(field, f"{path}: needs at least 2 packets")
    t, d, lost = (np.array(c) for c in zip(*rows))
    period = float(t[1] - t[0])
    if not (period > 0 and abs(t[0]) <= 1e-9 * period
            and np.allclose(t, np.arange(len(t)) * period, rtol=0, atol=1e-6 * period)):
        raise ConfigError(field, f"{path}: send times must be 0, Ts, 2 Ts, ... (evenly spaced from 0)")
    return Schedule(period, d, lost.astype(bool))
