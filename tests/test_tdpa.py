"""TDPA (docs/network.md §4): over 1000 random jitter and loss patterns the energy each port gives out never
exceeds the input energy it has received from the other port (P2), at any sample; without the passivity
controllers the same coupling does; and the Drake station keeps (P2) over a bursty packet link."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from teleop_drake import packet_schedule as ps
from teleop_drake.config import load_config
from teleop_drake.controllers import tdpa
from teleop_drake.station import make_teleop_station

PATTERNS = 1000
TICKS = 120


class FlatNominal:
    """No gravity: the pure loop's arms are unit-inertia double integrators."""

    def __init__(self, n):
        self.n = n

    def gravity(self, q):
        return np.zeros(self.n)


def _pattern(rng, seed):
    """A random link: base delay 2–30 ms, uniform jitter up to 20 ms at 1 kHz, Gilbert–Elliott loss."""
    base, width = rng.uniform(0.002, 0.03), rng.uniform(0.0, 0.02)
    p, r = rng.uniform(0.0, 0.2), rng.uniform(0.05, 1.0)
    loss = lambda g, c: ps.gilbert_elliott_loss(g, c, p, r, rng.uniform(0.5, 1.0), rng.uniform(0.0, 0.1))  # noqa: E731
    return [ps.schedule(0.001, TICKS, lambda t: base + 0 * t, lambda g, c: ps.uniform_jitter(g, c, width), loss,
                        seed + k) for k in range(2)]


def _loop(seed, controller=tdpa.passivity_controller):
    """One random pattern: the worst (E_out − E_received) over every tick and both ports, and the energy
    the passivity controllers dissipated.  Packet j carries the sender's output of tick j − 1."""
    rng = np.random.default_rng(seed)
    n, period = 2, 0.001
    laws = {side: tdpa.TdpaLaw(side, FlatNominal(n), np.diag(rng.uniform(5, 50, n)), np.diag(rng.uniform(0, 1, n)),
                               period) for side in ("local", "remote")}
    forward, backward = _pattern(rng, seed * 2)
    q = {"local": np.zeros(n), "remote": rng.uniform(-0.2, 0.2, n)}
    v = {"local": rng.normal(0, 0.5, n), "remote": np.zeros(n)}
    push = {"local": rng.normal(0, 2, n), "remote": rng.normal(0, 1, n)}
    memory, sent = {}, {}
    for side, law in laws.items():
        sent[side], memory[side] = law.initial(q[side])
    history = {"local": [sent["local"]], "remote": [sent["remote"]]}     # history[side][j] = packet j's content
    worst, dissipated = -np.inf, 0.0
    original = tdpa.passivity_controller
    tdpa.passivity_controller = controller
    try:
        for k in range(TICKS):
            for side, sched, other in (("remote", forward, "local"), ("local", backward, "remote")):
                b = sched.held[k]
                packet = history[other][b] if b >= 0 else history[other][0]
                stamp = b * period if b >= 0 else -period
                torque, out, _, memory[side] = laws[side].step(q[side], v[side], np.concatenate([packet, [stamp]]),
                                                                memory[side])
                sent[side] = out
                worst = max(worst, memory[side][1] - memory[side][3])
                v[side] = v[side] + period * (torque + push[side] * np.sin(0.02 * k + seed))
                q[side] = q[side] + period * v[side]
            for side in ("local", "remote"):
                history[side].append(sent[side])
            dissipated = memory["local"][4] + memory["remote"][4]
    finally:
        tdpa.passivity_controller = original
    return worst, dissipated


def test_output_energy_never_exceeds_received_input_energy_over_1000_patterns():
    results = [_loop(seed) for seed in range(PATTERNS)]
    worst = max(w for w, _ in results)
    assert worst <= 1e-12, worst
    assert sum(d > 0 for _, d in results) > PATTERNS // 2, "the passivity controllers must act in most patterns"


def test_without_the_passivity_controllers_the_coupling_creates_energy():
    identity = lambda force, qdot, power, e_out, e_received, period: (force, power)  # noqa: E731
    worst = [_loop(seed, identity)[0] for seed in range(50)]
    assert sum(w > 1e-9 for w in worst) > 25


def test_passivity_controller_dissipates_exactly_the_excess():
    force, qdot = np.array([2.0, -1.0]), np.array([0.5, 0.25])
    power = float(force @ qdot)            # 0.75 W out
    new, out = tdpa.passivity_controller(force, qdot, power, e_out=1.0, e_received=1.0002, period=0.001)
    assert out == pytest.approx(0.2) and float(new @ qdot) == pytest.approx(0.2)
    delta = new - force
    assert abs(delta[0] * qdot[1] - delta[1] * qdot[0]) < 1e-15     # changed along q̇ only
    same, out = tdpa.passivity_controller(force, qdot, power, e_out=0.0, e_received=1.0, period=0.001)
    assert out == power and np.array_equal(same, force)


def test_the_station_keeps_the_energy_bound_over_a_bursty_link():
    config = load_config("scenario2")
    config.controller, config.channel = "tdpa", "bursty"
    config.simulation.duration = 0.5
    diagram, station = make_teleop_station(config)
    simulator = Simulator(diagram)
    context = simulator.get_context()
    local, remote = station.controllers["local"], station.controllers["remote"]
    sent_in = {"local": [], "remote": []}
    dissipated = 0.0
    for k in range(500):
        simulator.AdvanceTo((k + 0.5) * 0.001)
        for side, law in (("local", local), ("remote", remote)):
            memory = law.part(law.GetMyContextFromRoot(context), "memory")
            sent_in[side].append(memory[0])
            assert memory[1] <= memory[3] + 1e-12, (k, side, memory)
            dissipated += memory[4] if k == 499 else 0.0
        # what a side received is a value the other side had sent (cumulative, so never ahead of it)
        rm = remote.part(remote.GetMyContextFromRoot(context), "memory")
        assert rm[3] <= sent_in["local"][-1] + 1e-15
    assert dissipated > 0 and max(sent_in["local"]) > 0
