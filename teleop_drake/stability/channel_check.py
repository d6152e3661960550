"""``stability check --channel PRESET``: what the certificate says about a packet channel (docs/network.md §7).

A packet channel with the zero-order-hold receiver (newest timestamp wins, docs/network.md §1.2) and at most
N consecutive losses shows the other side's position with an age that is a sawtooth of rate 1 between
arrivals, bounded by :func:`age_bounds`.  Its constant lower part h_c is a constant delay (rate 0); the
rest, at most A - h_c, is a held sample of that delay and goes through the rate-free channel of
:func:`.sampled_lk.rate_free_channel` exactly as the rig's held remote sample does: the problem is
:func:`.sampled.rig_problem` with the network delay T = h_c and the remote sample's extra age A - h_c.
:func:`burst_check` searches N upward (doubling, then bisection after the first failure); :func:`burst_probability`
says how often a burst longer than the certified N occurs.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from teleop_drake.errors import ConfigError

from .sampled_lk import RigSampling

CONTINUOUS_OWN_AGE = 1e-4  # s: the own-state age bound that covers a continuous controller (age 0 lies in [0, it])
MAX_BURST = 256  # the search stops here (larger bursts are not tried)


@dc.dataclass(frozen=True)
class PacketBounds:
    """Per-packet delay bounds of a :class:`teleop_drake.packet.Packet` (docs/network.md §7): send
    ``period`` Ts, ``d_min`` <= d_j <= ``d_max``; ``covered`` False (with ``reason``) when d_max is not
    finite (an untruncated jitter) or the profile has no bound."""

    period: float
    d_min: float
    d_max: float
    covered: bool = True
    reason: str = ""


def packet_bounds(packet) -> PacketBounds:
    """d_j = max(0, base(t_j) + J_j) (docs/network.md §1.1): base in [value, value] for a Constant profile,
    else [0, delay.h]; J in [-w, w] (Uniform), [-truncate sigma, truncate sigma] (Normal), none (NoJitter);
    a ParetoNormal jitter has no upper bound (not covered)."""
    Ts = float(packet.period)
    if packet.delay is None:
        return PacketBounds(Ts, 0.0, math.inf, False, "the base delay comes from the run's delays, not the preset")
    prof = packet.delay.profile
    lo, hi = (float(prof.value),) * 2 if type(prof).__name__ == "Constant" else (0.0, float(packet.delay.h))
    kind = type(packet.jitter).__name__
    if kind == "NoJitter":
        j = 0.0
    elif kind == "Uniform":
        j = float(packet.jitter.width)
    elif kind == "Normal":
        j = float(packet.jitter.truncate * packet.jitter.sigma)
    else:
        return PacketBounds(Ts, 0.0, math.inf, False, f"the {kind} jitter has no upper bound")
    return PacketBounds(Ts, max(0.0, lo - j), hi + j)


def age_bounds(b: PacketBounds, N: int) -> tuple:
    """(h_c, A): the held sample's age lies in (h_c, A] when at most N consecutive packets are lost.  The
    receiver ticks every Ts and a packet is used from tick max(j + 1, ceil((j Ts + d_j)/Ts))
    (:func:`teleop_drake.packet_schedule.receiver`), so with D = max(1, ceil(d_max/Ts)) one of the packets
    k - D - N .. k - D is held at tick k and A = (D + N + 1) Ts >= d_max + (N + 1) Ts; the held packet is
    at least D_min = max(1, ceil(d_min/Ts)) ticks old, so h_c = D_min Ts."""
    Ts = b.period
    D = max(1, math.ceil(b.d_max / Ts - 1e-9))
    Dm = max(1, math.ceil(b.d_min / Ts - 1e-9))
    return Dm * Ts, (D + N + 1) * Ts


def _loss_chain(loss):
    """(pi, T, L): stationary distribution, transition matrix and per-state loss probabilities of the
    loss model (a one-state chain for Bernoulli / NoLoss; netem's gemodel, docs/network.md §1.3)."""
    kind = type(loss).__name__
    if kind == "NoLoss":
        return np.array([1.0]), np.eye(1), np.array([0.0])
    if kind == "Bernoulli":
        return np.array([1.0]), np.eye(1), np.array([float(loss.p)])
    p, r = float(loss.p), float(loss.r)
    pi_b = p / (p + r) if p + r > 0 else 0.0
    return (np.array([1 - pi_b, pi_b]), np.array([[1 - p, p], [r, 1 - r]]),
            np.array([float(loss.one_minus_k), float(loss.one_minus_h)]))


def burst_probability(loss, N: int, period: float) -> dict:
    """For the stationary loss chain (netem's order: a packet's loss is decided in the state it finds,
    then the chain moves): ``window`` = P(packets j .. j + N all lost) = pi D (T D)^N 1, D = diag(loss
    probabilities) (Bernoulli: p^(N + 1)); ``per_packet`` = P(a burst longer than N starts at packet j)
    = pi (I - D) T D (T D)^N 1; ``per_second`` = per_packet / Ts (docs/network.md §7)."""
    pi, T, L = _loss_chain(loss)
    D = np.diag(L)
    run, log_scale = np.ones(len(L)), 0.0           # (T D)^N 1 with rescaling: no underflow in the log
    for _ in range(N):
        run = T @ D @ run
        top = float(run.max())
        if top <= 0:
            break
        run, log_scale = run / top, log_scale + math.log10(top)
    run = D @ run
    w, b = float(pi @ run), float(pi @ (np.eye(len(L)) - D) @ T @ run)
    return {"window": w * 10 ** log_scale, "per_packet": b * 10 ** log_scale, "per_second": b * 10 ** log_scale / period,
            "per_packet_log10": math.log10(b) + log_scale if b > 0 else None}


def channel_problem(inp, b: PacketBounds, N: int, sampling: RigSampling | None = None, gravity: bool = True):
    """The rig problem (:func:`.sampled.rig_problem`) for the packet channel with bursts <= N: network delay
    T = h_c constant both ways (rate 0), the remote sample's extra age A - h_c rate-free, the own state
    sampled as ``sampling`` (default: a continuous controller, own age <= CONTINUOUS_OWN_AGE, t_c = 0)."""
    from .sampled import rig_problem
    from .uncertainty import DelayBounds

    h_c, A = age_bounds(b, N)
    s = sampling or RigSampling(CONTINUOUS_OWN_AGE, 0.0)
    s = RigSampling(s.control_period, s.computation_delay, remote_period=A - h_c)
    return rig_problem(inp.gains, DelayBounds(h_c, h_c, 0.0, 0.0), inp.unc, inp.uncertain, s, gravity,
                       arm_config=inp.config.arm if inp.config is not None else None)


def burst_check(inp, packet, sampling: RigSampling | None = None, gravity: bool = True, solver: str = "clarabel",
                max_burst: int = MAX_BURST, solve=None) -> dict:
    """The largest N <= ``max_burst`` with a re-verified certificate: N = 0, 1, 3, 7, ... (one solve each) up
    to the first failure, then bisection between the last success and it (a certificate at N covers every
    age <= A(N), hence every burst <= N); its age bound and the probability of the bursts beyond it."""
    from .lmi import solve_lk

    solve = solve or (lambda prob: solve_lk(prob, solver=solver))
    b = packet_bounds(packet)
    out = {"period": b.period, "delay_min": b.d_min, "delay_max": b.d_max, "receiver": packet.receiver,
           "loss": type(packet.loss).__name__, "sampling": None if sampling is None else dc.asdict(sampling)}
    if not b.covered:
        return {**out, "certified": False, "N": None, "verdict": f"not covered: {b.reason}", "solves": []}
    if packet.receiver != "hold":
        return {**out, "certified": False, "N": None, "solves": [],
                "verdict": f"not covered: the receiver {packet.receiver!r} is not a zero-order hold"}
    solves, best, worst = [], None, max_burst + 1

    def attempt(N):
        res = solve(channel_problem(inp, b, N, sampling, gravity))
        h_c, A = age_bounds(b, N)
        solves.append({"N": N, "age_bound": A, "constant_part": h_c, "verdict": res.verdict, "margin": res.margin})
        return res.certified

    N = 0                                   # N = 0, 1, 3, 7, ... until the first failure, then bisection
    while N <= max_burst and attempt(N):
        best, N = N, min(2 * N + 1, max_burst) if N < max_burst else max_burst + 1
    worst = min(N, max_burst + 1)
    while best is not None and worst - best > 1:
        mid = (best + worst) // 2
        best, worst = (mid, worst) if attempt(mid) else (best, mid)
    if best is None:
        return {**out, "certified": False, "N": None, "solves": solves,
                "burst_probability_beyond": burst_probability(packet.loss, 0, b.period),
                "verdict": f"not certified even without loss (age bound {age_bounds(b, 0)[1]:g} s: "
                           f"{solves[0]['verdict']})"}
    h_c, A = age_bounds(b, best)
    prob = burst_probability(packet.loss, best, b.period)
    capped = best == max_burst
    return {**out, "certified": True, "N": best, "age_bound": A, "constant_part": h_c, "solves": solves,
            "search_capped": capped, "burst_probability_beyond": prob,
            "verdict": f"certified for bursts up to N = {best} (delay bound {A:g} s), not covered beyond"}


def channel_lines(preset: str, r: dict) -> list:
    """The text lines of the verdict."""
    lines = [f"packet channel {preset!r} (Ts = {r['period']:g} s, per-packet delay in [{r['delay_min']:g}, "
             f"{r['delay_max']:g}] s, loss {r['loss']}): {r['verdict']}"]
    p = r.get("burst_probability_beyond")
    if p is not None:
        n = r["N"] if r["N"] is not None else -1
        if p["per_packet"] == 0 and p["per_packet_log10"] is not None:
            lines.append(f"    bursts of more than {n} losses: 10^{p['per_packet_log10']:.1f} per packet (below double "
                         "precision)")
        lines.append(f"    bursts of more than {n} losses: {p['per_packet']:.3g} per packet ({p['per_second']:.3g} per "
                     f"second); {n + 1} consecutive losses at a given packet: {p['window']:.3g}")
    for s in r["solves"]:
        lines.append(f"    N = {s['N']}: age <= {s['age_bound']:g} s -> {s['verdict']} (margin {s['margin']:.3g})")
    if r.get("search_capped"):
        lines.append(f"    search stopped at N = {r['N']} (the cap), larger bursts not tried")
    return lines


def channel_check(args, inp) -> tuple:
    """The CLI's ``--channel`` block: (doc, lines, exit code): 0 certified for some N, 1 not."""
    from teleop_drake.channel import CONTINUOUS, load_channel

    packet = load_channel(args.channel, "--channel")
    if packet == CONTINUOUS:
        raise ConfigError("--channel", "needs a packet preset or a Packet YAML file, not 'continuous'")
    if str(getattr(args, "functional", "jensen")).strip().lower() != "jensen":
        raise ConfigError("--functional", "the packet certificate is built on the jensen functional (docs/theory.md §9)")
    if not inp.gains.is_scalar:
        raise ConfigError("gains", "the packet certificate takes scalar-times-identity gains")
    r = burst_check(inp, packet, gravity=not getattr(args, "no_gravity", False))
    doc = {"channel": {"preset": args.channel, **r}}
    return doc, channel_lines(args.channel, r), 0 if r["certified"] else 1
