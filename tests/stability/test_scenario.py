"""The run-level certificate (docs/theory.md §8) against the full nonlinear station.

Independent truth: Drake simulations of the whole station (MultibodyPlant arms, delay blocks, forces)
with seeded random true masses (+-10 %) and random time-varying delays within (h, mu).  A covered run's
error and speed bounds must hold on every draw; a gain set whose loop is unstable (the paper's Table II
gains, docs/errata.md §7) must not be covered.  LMI sizes: one v_max, the default 2-joint vertex set.
"""

import copy
import os

import numpy as np
import pytest

from teleop_drake.config import load_config
from teleop_drake.gains import load_gains
from teleop_drake.stability.dissipativity import rate_energy
from teleop_drake.stability.model import LoopGains
from teleop_drake.stability.scenario import forces_of, start_states
from teleop_drake.stability.scenario_check import check_scenario

HERE = os.path.dirname(__file__)
COVERED = os.path.join(HERE, "covered_scenario.yaml")
DRAWS = 50


@pytest.fixture(scope="module")
def covered():
    cfg = load_config(COVERED)
    gains = LoopGains.from_preset(load_gains(cfg.gains), 2)
    return cfg, check_scenario(cfg, gains, True, v_grid=(3.0,))


def test_small_run_is_covered(covered):
    _, verdict = covered
    assert verdict.covered


def test_covered_run_level_below_certified_level(covered):
    _, verdict = covered
    assert verdict.run_level < verdict.certified_level


def test_speed_bound_proved_within_v_max(covered):
    _, verdict = covered
    assert verdict.speed_bound <= verdict.v_max


def test_covered_run_is_solved_by_both_solvers(covered):
    _, verdict = covered
    assert sorted(verdict.by_solver) == ["clarabel", "cvxopt"]


def test_both_solvers_agree_on_the_run_level(covered):
    """Two independent interior-point codes, each answer re-verified: their minimal levels agree."""
    _, verdict = covered
    levels = [f["run_level"] for f in verdict.by_solver.values()]
    assert abs(levels[0] - levels[1]) <= 0.05 * max(levels)


def test_verdict_names_its_solver(covered):
    _, verdict = covered
    assert verdict.as_dict()["solver"] in verdict.by_solver


@pytest.fixture(scope="module")
def draws(covered):
    from teleop_drake.simulate import simulate

    cfg, _ = covered
    out = []
    for seed in range(DRAWS):
        c = copy.deepcopy(cfg)
        c.simulation.seed = seed
        c.simulation.duration = 2.0  # the forces settle at 1.7 s; the peaks of |e| and |q_dot| come earlier
        r = simulate(c)
        out.append((r.metrics.get("status"), float(np.linalg.norm(r.q_l - r.q_r, axis=1).max()),  # Euclidean, as
                    float(max(np.linalg.norm(r.v_l, axis=1).max(), np.linalg.norm(r.v_r, axis=1).max())),  # the bounds
                    float(max(r.T_l.max(), r.T_r.max()))))
    return out


def test_draws_complete(draws):
    assert [d[0] for d in draws] == ["complete"] * DRAWS


def test_draws_stay_inside_error_bound(draws, covered):
    _, verdict = covered
    assert max(d[1] for d in draws) <= verdict.error_bound


def test_draws_stay_inside_speed_bound(draws, covered):
    _, verdict = covered
    assert max(d[2] for d in draws) <= verdict.speed_bound


def test_draws_vary_the_delays(draws):
    assert len({round(d[3], 6) for d in draws}) > DRAWS // 2


def test_unstable_gains_are_not_covered():
    cfg = load_config(COVERED)
    verdict = check_scenario(cfg, LoopGains.symmetric(-1, -12, -1.5, -0.01), True, v_grid=(3.0,))
    assert not verdict.covered


def test_rate_energy_closed_form():
    # a ramp of (0.4, 0.2) over 1 s then held: int |tau'|^2 = 0.2 (N m)^2 / s
    assert rate_energy([0.0, 2.0, 3.0, 5.0], [[0, 0], [0, 0], [0.4, 0.2], [0.4, 0.2]]) == pytest.approx(0.2)


def test_start_state_carries_the_gravity_mismatch_corners():
    cfg = load_config(COVERED)
    gains = LoopGains.from_preset(load_gains(cfg.gains), 2)
    starts = start_states(cfg, gains, forces_of(cfg, 2), "rate", True)
    assert len(starts) == 16  # 2 bodies per arm, both arms: 4 x 4 corners
    s_l = np.array([z[2:4] for z in starts])
    # at q = 0 the gravity mismatch of joint 1 is +-10 % of g1(0) = 9.81 (0.25 * 0.2 + 0.14 * 0.18)
    assert np.abs(s_l[:, 0]).max() == pytest.approx(0.1 * 9.81 * (0.25 * 0.2 + 0.14 * 0.18), rel=1e-6)


def _functional_along(cfg, verdict, result):
    """V(t) of the verified certificate along a full-station trajectory, reconstructed from the logs:
    z by integrating e = q - q_other(t - T), eta by interpolation, p = M_true(q) q_dot, dg = g_true - gbar,
    the S and R integrals by quadrature (rest history before t = 0)."""
    from teleop_drake.arm import make_arm_plant
    from teleop_drake.forces import profile_values
    from teleop_drake.nominal import NominalModel
    from scipy.integrate import cumulative_trapezoid

    gains = LoopGains.from_preset(load_gains(cfg.gains), 2)
    cert = verdict.certificate
    plant = make_arm_plant(cfg.arm)
    nominal = NominalModel(plant)
    true = {side: NominalModel(plant, masses=np.asarray(m)) for side, m in result.true_masses.items()}
    t = result.t
    ql, qr, vl, vr = result.q_l, result.q_r, result.v_l, result.v_r

    def delayed(q, T):
        return np.stack([np.interp(t - T, t, q[:, j], left=q[0, j]) for j in range(q.shape[1])], axis=1)

    qr_del, ql_del = delayed(qr, result.T_r), delayed(ql, result.T_l)
    el = ql - qr_del
    er = qr - ql_del
    zl = cumulative_trapezoid(el, t, axis=0, initial=0.0)
    zr = cumulative_trapezoid(er, t, axis=0, initial=0.0)
    th = profile_values(cfg.human.times, cfg.human.values, t)
    te = profile_values(cfg.environment.times, cfg.environment.values, t)
    f21, f24 = gains.local[0], gains.local[3]
    f55, f58 = gains.remote[0], gains.remote[3]
    sides = sorted(true)
    local, remote = true[sides[0]], true[sides[1]]
    if "local" in true:
        local, remote = true["local"], true["remote"]
    V = np.zeros(len(t))
    zetas = []
    sq = [np.sum(vl ** 2, axis=1), np.sum(vr ** 2, axis=1)]
    cum = [cumulative_trapezoid(s, t, initial=0.0) for s in sq]
    cum_ts = [cumulative_trapezoid(s * t, t, initial=0.0) for s in sq]
    Ts = [result.T_l, result.T_r]
    for i in range(len(t)):
        dgl = local.gravity(ql[i]) - nominal.gravity(ql[i])
        dgr = remote.gravity(qr[i]) - nominal.gravity(qr[i])
        zeta = np.concatenate([ql[i] - qr[i], f21 * ql[i] + f24 * zl[i] - dgl + th[i],
                               f55 * qr[i] + f58 * zr[i] - dgr - te[i],
                               local.mass_matrix(ql[i]) @ vl[i], remote.mass_matrix(qr[i]) @ vr[i],
                               qr[i] - qr_del[i], ql[i] - ql_del[i]])
        windows = []
        for k in range(2):
            a = t[i] - Ts[k][i]
            h = cert.delays[k]
            lo = max(t[i] - h, 0.0)
            A = cum[k][i] - np.interp(max(a, 0.0), t, cum[k])
            # int_lo^t (s - t + h) f ds = int s f - (t - h) int f
            B = (cum_ts[k][i] - np.interp(lo, t, cum_ts[k])) - (t[i] - h) * (cum[k][i] - np.interp(lo, t, cum[k]))
            windows.append((A, B))
        V[i] = cert.functional(zeta, windows)
        zetas.append(zeta)
    return t, V, np.array(zetas)


def _cumulative_rate_energy(times, values, t):
    """int_0^t |tau0'|^2 ds of a piecewise-linear table at each t (slopes times overlaps)."""
    times = np.asarray(times, float)
    values = np.asarray(values, float)
    out = np.zeros(len(t))
    for k in range(len(times) - 1):
        slope2 = np.sum(((values[k + 1] - values[k]) / (times[k + 1] - times[k])) ** 2)
        out += slope2 * np.clip(t - times[k], 0.0, times[k + 1] - times[k])
    return out


@pytest.fixture(scope="module")
def forced_run(covered):
    """The covered run with no start offset and 20 x the forces (still slow: the speeds stay below the
    certificate's v_max, so its dissipation inequality holds pointwise), logged densely."""
    from teleop_drake.simulate import simulate

    cfg, verdict = covered
    c = copy.deepcopy(cfg)
    c.simulation.seed = 3
    c.simulation.log_period = 0.004
    c.initial.q_r = [0.0, 0.0]
    c.human.values = [[20 * x for x in row] for row in cfg.human.values]
    c.environment.values = [[20 * x for x in row] for row in cfg.environment.values]
    r = simulate(c)
    return c, r, _functional_along(c, verdict, r)


def test_forced_run_stays_below_v_max(forced_run, covered):
    _, r, _ = forced_run
    assert max(np.linalg.norm(r.v_l, axis=1).max(), np.linalg.norm(r.v_r, axis=1).max()) < covered[1].v_max


def test_dissipation_inequality_along_the_full_station(forced_run, covered):
    """V(t) <= V(0) + gamma_h int_0^t |tau_h0'|^2 + gamma_e int_0^t |tau_e0'|^2 along a simulated trajectory
    (true masses, random delays)."""
    c, _, (t, V, _) = forced_run
    cert = covered[1].certificate
    supply = V[0] + (cert.gamma_h * _cumulative_rate_energy(c.human.times, c.human.values, t)
                     + cert.gamma_e * _cumulative_rate_energy(c.environment.times, c.environment.values, t))
    assert np.max(V - supply) <= 1e-6 * V.max()


def test_shifted_state_settles_at_the_force_equilibrium(forced_run):
    """The shift of docs/theory.md §8: with tau0 constant the loop settles where s~ = 0 (s_l = -tau_h0,
    s_r = tau_e0), checked on the full station: |s~| at the end is below half the force it absorbs (a
    wrong sign of the shift would leave about twice the force)."""
    c, _, (t, _, Z) = forced_run
    s_l, s_r = Z[-1, 2:4], Z[-1, 4:6]
    assert np.linalg.norm(s_l) < 0.5 * np.linalg.norm(c.human.values[-1])
    assert np.linalg.norm(s_r) < 0.5 * np.linalg.norm(c.environment.values[-1])


def test_start_functional_below_the_certified_start_level(covered):
    """V(0) of a drawn run (held history, no speed) is at most the start level over the mass-box corners."""
    from teleop_drake.simulate import simulate

    cfg, verdict = covered
    c = copy.deepcopy(cfg)
    c.simulation.duration = 0.2
    r = simulate(c)
    _, V, _ = _functional_along(c, verdict, r)
    assert V[0] <= verdict.start_level * (1 + 1e-9)


SCENARIO2_GAINS = (-10.0, -400.0, -0.03, -0.3)  # found by `stability synthesize --scenario scenario2`
SCENARIO2_PRESET = "scenario2-covered"           # the same set, shipped as a preset
SCENARIO2_V_MAX = 3.0 * 1.5 ** 5  # 22.8 rad/s, on the default v_max search


@pytest.fixture(scope="module")
def scenario2_covered():
    """Scenario 2 as configured (0.1 rad offset, forces up to 0.632 N m) with the synthesised gains, at
    the v_max the default search reports."""
    cfg = load_config("scenario2")
    cfg.gains = SCENARIO2_PRESET
    return cfg, check_scenario(cfg, LoopGains.from_preset(load_gains(SCENARIO2_PRESET)), True, v_grid=(SCENARIO2_V_MAX,),
                               cross_check=False)


def test_the_preset_is_the_synthesised_set():
    g = load_gains(SCENARIO2_PRESET)
    assert [(s.position[0], s.damping[0], s.coupling[0], s.integral[0]) for s in (g.local, g.remote)] == \
        [SCENARIO2_GAINS] * 2


def test_scenario2_is_covered_by_the_synthesised_gains(scenario2_covered):
    assert scenario2_covered[1].covered


def test_scenario2_force_bound_covers_its_forces(scenario2_covered):
    _, verdict = scenario2_covered
    assert verdict.force_bound >= verdict.force_amplitude


def test_scenario2_speed_bound_proved_within_v_max(scenario2_covered):
    _, verdict = scenario2_covered
    assert verdict.speed_bound < verdict.v_max


@pytest.fixture(scope="module")
def scenario2_draws(scenario2_covered):
    """Two seeded full-station runs of scenario 2 with the synthesised gains, cut at 12 s: the start
    transient (where |q_l - q_r| and |q_dot| peak) and the first force ramps of both sides; the whole 60 s
    in 50 draws: benchmarks/bench_stability.py --scenario scenario2 --gains=-10,-400,-0.03,-0.3 --draws 50."""
    from teleop_drake.simulate import simulate

    cfg, _ = scenario2_covered
    out = []
    for seed in range(2):
        c = copy.deepcopy(cfg)
        c.simulation.seed = seed
        c.simulation.duration = 12.0
        r = simulate(c)
        out.append((float(np.linalg.norm(r.q_l - r.q_r, axis=1).max()),  # Euclidean, as the bounds
                    float(max(np.linalg.norm(r.v_l, axis=1).max(), np.linalg.norm(r.v_r, axis=1).max()))))
    return out


def test_scenario2_draws_stay_inside_error_bound(scenario2_draws, scenario2_covered):
    assert max(d[0] for d in scenario2_draws) <= scenario2_covered[1].error_bound


def test_scenario2_draws_stay_inside_speed_bound(scenario2_draws, scenario2_covered):
    assert max(d[1] for d in scenario2_draws) <= scenario2_covered[1].speed_bound
