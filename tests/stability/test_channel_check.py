"""stability check --channel (docs/network.md §7): delay bounds, burst probabilities, the N search, the CLI."""

import math

import numpy as np
import pytest

from teleop_drake import packet_schedule as ps
from teleop_drake.channel import load_channel
from teleop_drake.packet import Bernoulli, GilbertElliott
from teleop_drake.stability import channel_check as cc
from teleop_drake.stability.lmi import solve_lk


def test_delay_bounds_closed_form():
    lan = cc.packet_bounds(load_channel("lan"))
    assert (lan.period, lan.d_min, lan.d_max) == pytest.approx((0.001, 0.0004, 0.0006))
    assert cc.age_bounds(lan, 0) == pytest.approx((0.001, 0.002))      # D = 1 tick, A = (1 + 0 + 1) Ts
    assert cc.age_bounds(lan, 3) == pytest.approx((0.001, 0.005))
    wan = cc.packet_bounds(load_channel("wan"))
    assert (wan.d_min, wan.d_max) == pytest.approx((0.075, 0.125))
    assert cc.age_bounds(wan, 2) == pytest.approx((0.075, (125 + 3) * 0.001))
    w100 = cc.packet_bounds(load_channel("wan-100hz"))
    assert cc.age_bounds(w100, 0) == pytest.approx((0.08, 0.14))       # ceil(12.5) = 13 ticks + 1


def test_age_bound_holds_on_the_receiver():
    """The held sample's age on the receiver's own schedule never exceeds A(N), N the longest loss run."""
    pk = load_channel("bursty")
    sched = ps.schedule(pk.period, 20000, lambda t: 0.02 + 0 * t, pk.jitter.draw, pk.loss.draw, seed=3)
    N = sched.longest_loss_run()
    h_c, A = cc.age_bounds(cc.packet_bounds(pk), N)
    t = np.linspace(0.1, 19.9, 50000)
    age = sched.age(t)
    assert np.nanmax(age) <= A + 1e-12 and np.nanmin(age) >= h_c - 1e-12
    assert np.nanmax(age) > cc.age_bounds(cc.packet_bounds(pk), N - 2)[1]   # the bound is not loose by bursts


def test_bernoulli_burst_probability():
    p = cc.burst_probability(Bernoulli(p=0.001), 2, 0.001)
    assert p["window"] == pytest.approx(0.001 ** 3)
    assert p["per_packet"] == pytest.approx(0.999 * 0.001 ** 3)
    assert p["per_second"] == pytest.approx(0.999 * 0.001 ** 3 / 0.001)
    deep = cc.burst_probability(Bernoulli(p=0.001), 256, 0.001)           # below double precision: the log
    assert deep["per_packet"] == 0 and deep["per_packet_log10"] == pytest.approx(257 * -3 + math.log10(0.999))


@pytest.mark.parametrize("N", [1, 3, 6])
def test_gilbert_elliott_burst_probability_against_the_generator(N):
    ge = load_channel("bursty").loss
    count = 100_000
    lost = ps.gilbert_elliott_loss(np.random.default_rng(11 + N), count, ge.p, ge.r, ge.one_minus_h, ge.one_minus_k)
    runs = ps.burst_lengths(lost)
    pred = cc.burst_probability(ge, N, 0.001)
    expect = pred["per_packet"] * count
    assert abs(np.sum(runs > N) - expect) <= 3 * math.sqrt(expect)
    windows = np.convolve(lost.astype(int), np.ones(N + 1, dtype=int), "valid") == N + 1
    assert windows.mean() == pytest.approx(pred["window"], rel=0.15)
    # a partial-loss chain (1 - h < 1, 1 - k > 0): the same formula against the generator
    g2 = GilbertElliott(p=0.05, r=0.3, one_minus_h=0.8, one_minus_k=0.01)
    lost2 = ps.gilbert_elliott_loss(np.random.default_rng(5 + N), count, g2.p, g2.r, g2.one_minus_h, g2.one_minus_k)
    e2 = cc.burst_probability(g2, N, 0.001)["per_packet"] * count
    assert abs(np.sum(ps.burst_lengths(lost2) > N) - e2) <= 3 * math.sqrt(e2)


class _Res:
    def __init__(self, ok):
        self.certified, self.verdict, self.margin = ok, "certified" if ok else "no certificate found", 0.0


def test_search_finds_the_largest_certified_burst(monkeypatch):
    """A stand-in solver that certifies iff the age bound A(N) <= 0.030 s: the search lands on N = 7
    for the bursty preset's 1 ms period (D = 22 ticks: A = (23 + N) ms <= 30 ms -> N <= 7)."""
    pk = load_channel("bursty")
    monkeypatch.setattr(cc, "channel_problem", lambda inp, b, N, s=None, g=True: cc.age_bounds(b, N)[1])
    r = cc.burst_check(None, pk, solve=lambda A: _Res(A <= 0.030 + 1e-12))
    assert r["certified"] and r["N"] == 7 and r["age_bound"] == pytest.approx(0.030)
    tried = sorted(s["N"] for s in r["solves"])
    assert 8 in tried and len(tried) <= 8                                 # 0, 1, 3, 7, 15 then bisection
    assert r["burst_probability_beyond"] == cc.burst_probability(pk.loss, 7, 0.001)
    none = cc.burst_check(None, pk, solve=lambda A: _Res(False))
    assert not none["certified"] and none["N"] is None
    lines = cc.channel_lines("bursty", r)
    assert "certified for bursts up to N = 7" in lines[0] and "more than 7 losses" in lines[1]


def test_untruncated_jitter_is_not_covered():
    pk = load_channel("wan")
    from teleop_drake.packet import ParetoNormal

    pk.jitter = ParetoNormal(sigma=0.01)
    r = cc.burst_check(None, pk, solve=lambda p: pytest.fail("no solve for an unbounded delay"))
    assert not r["certified"] and "no upper bound" in r["verdict"]


def test_cli_bad_channel_is_one_line(capsys):
    from teleop_drake.stability.cli import main

    assert main(["check", "--channel", "no-such-link"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--channel" in err[0]
    assert main(["check", "--channel", "lan", "--rig"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--channel" in err[0]


def _linear_held_run(gains, theta, fwd, bwd, Ts, steps_per_tick=4, seconds=20.0):
    """The linear loop of docs/theory.md §1 (one joint, constant theta, no gravity): q' = theta p,
    p' = f21 q + f22 p + f23 e + f24 z, z' = e, e = q - (the other side's held position), each side
    receiving the other's position through its packet schedule (the exact held/lost pattern).
    Returns |q_l - q_r| + |p_l| + |p_r| per tick."""
    dt = Ts / steps_per_tick
    ticks = int(seconds / Ts)
    x = {"l": [0.3, 0.0, 0.0], "r": [-0.2, 0.0, 0.0]}
    hist = {"l": [0.3], "r": [-0.2]}                      # positions at the send instants j Ts
    out = []
    for k in range(ticks):
        held = {"r": fwd.held[k], "l": bwd.held[k]}       # forward carries q_l to r, backward q_r to l
        for _ in range(steps_per_tick):
            for side, other, key in (("l", "r", "local"), ("r", "l", "remote")):
                b = held[side]
                qo = hist[other][b] if b >= 0 else hist[other][0]
                q, p, z = x[side]
                f21, f22, f23, f24 = getattr(gains, key)
                e = q - qo
                x[side] = [q + dt * theta * p, p + dt * (f21 * q + f22 * p + f23 * e + f24 * z), z + dt * e]
        for side in ("l", "r"):
            hist[side].append(x[side][0])
        out.append(abs(x["l"][0] - x["r"][0]) + abs(x["l"][1]) + abs(x["r"][1]))
    return np.array(out)


def test_certified_burst_decays_on_the_held_pattern():
    """One real solve: the lan preset with 5 % Bernoulli loss, N the longest run of the drawn schedules;
    certified there, the linear loop run on exactly those held/lost packets decays."""
    import argparse

    from teleop_drake.stability import cli
    from teleop_drake.stability.cli_inputs import resolve_inputs

    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["stability", "check", "--system", "nominal", "--channel", "lan"])
    inp = resolve_inputs(args)
    pk = load_channel("lan")
    pk.loss = Bernoulli(p=0.05)
    count = 20_000
    fwd, bwd = (ps.schedule(pk.period, count, lambda t: 0.0005 + 0 * t, pk.jitter.draw, pk.loss.draw, seed=s)
                for s in (1, 2))
    N = max(fwd.longest_loss_run(), bwd.longest_loss_run())
    res = solve_lk(cc.channel_problem(inp, cc.packet_bounds(pk), N))
    assert res.certified, res.verdict
    theta = inp.unc.theta_range(False)
    for th in theta:
        err = _linear_held_run(inp.gains, th, fwd, bwd, pk.period)
        assert np.isfinite(err).all() and err[-1] < 1e-2 * err[0]


def test_burst_beyond_the_certified_n_is_reported_not_covered(monkeypatch):
    """A schedule whose longest run exceeds the certified N: its age exceeds A(N), and the report's
    probability of such bursts is positive."""
    pk = load_channel("bursty")
    sched = ps.schedule(pk.period, 20000, lambda t: 0.02 + 0 * t, pk.jitter.draw, pk.loss.draw, seed=4)
    monkeypatch.setattr(cc, "channel_problem", lambda inp, b, N, s=None, g=True: cc.age_bounds(b, N)[1])
    r = cc.burst_check(None, pk, solve=lambda A: _Res(A <= 0.026 + 1e-12))        # N = 3 certified
    assert r["N"] == 3 and sched.longest_loss_run() > 3
    assert np.nanmax(sched.age(np.linspace(0.1, 19.9, 50000))) > r["age_bound"]
    assert r["burst_probability_beyond"]["per_packet"] > 0 and "not covered beyond" in r["verdict"]
