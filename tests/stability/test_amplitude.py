"""The scenario certificate for forces by amplitude (docs/theory.md §8.2).

Independent truth: full-station Drake runs (seeded true masses within +-10 %, random time-varying delays) of a
step and of a square wave of the human force below the tolerated amplitude stay inside the proved Euclidean
bounds; a step above it is not covered; the momenta's inequality (A1) is checked on random states, inputs and
non-commuting inverse inertias that satisfy the norm bounds; the nominal budget is the scalar lag's 2|f22|.
One v_max (6.75 rad/s) and one decay rate (0.04 1/s) keep the LMIs to a few seconds each.
"""

import copy
import os

import numpy as np
import pytest

from teleop_drake.config import load_config
from teleop_drake.gains import load_gains
from teleop_drake.stability.amplitude_form import budget_at, check_amplitude, drive_rows, momentum_budget
from teleop_drake.stability.dissipativity import rate_energy
from teleop_drake.stability.model import IDX, LoopGains
from teleop_drake.stability.uncertainty import DelayBounds

HERE = os.path.dirname(__file__)
STEP = os.path.join(HERE, "amplitude_step.yaml")
V_MAX, ALPHA = (6.75,), (0.04,)


def _check(cfg):
    gains = LoopGains.from_preset(load_gains(cfg.gains))
    d = DelayBounds(cfg.forward_delay.h, cfg.backward_delay.h, cfg.forward_delay.mu, cfg.backward_delay.mu)
    return check_amplitude(cfg, gains, True, d, v_grid=V_MAX, cross_check=False, alphas=ALPHA)


def _scaled(cfg, k):
    c = copy.deepcopy(cfg)
    c.human.values = [[k * x for x in row] for row in cfg.human.values]
    return c


@pytest.fixture(scope="module")
def below():
    cfg = load_config(STEP)
    return cfg, _check(cfg)


@pytest.fixture(scope="module")
def above(below):
    cfg, verdict = below
    k = 1.5 * verdict.force_bound / verdict.force_amplitude  # a step of 1.5 x the tolerated amplitude
    c = _scaled(cfg, k)
    return c, _check(c)


def test_step_below_the_amplitude_bound_is_covered(below):
    _, verdict = below
    assert verdict.covered
    assert verdict.form == "amplitude"
    assert verdict.force_amplitude < verdict.force_bound


def test_step_above_the_amplitude_bound_is_not_covered(above, below):
    _, verdict = above
    assert verdict.force_amplitude == pytest.approx(1.5 * below[1].force_bound)
    assert not verdict.covered
    assert verdict.force_bound < verdict.force_amplitude


def test_speed_bound_below_v_max(below):
    _, verdict = below
    assert verdict.speed_bound < verdict.v_max


def test_json_block_names_the_form(below):
    doc = below[1].as_dict()
    assert doc["form"] == "amplitude"
    assert doc["alpha"] == ALPHA[0]
    assert doc["delta_C"] > 0
    assert "rate_energy" not in doc


def _square_wave(cfg, amplitude_vec, period=0.2, until=3.0):
    """tau_h0 switching between +a and -a every half period (1 ms edges): any shape is covered alike."""
    c = copy.deepcopy(cfg)
    times, values, t, sign = [0.0], [[0.0, 0.0]], 0.0, 1.0
    while t < until:
        times += [t + 0.001, t + period / 2]
        values += [list(sign * np.asarray(amplitude_vec)), list(sign * np.asarray(amplitude_vec))]
        t += period / 2
        sign = -sign
    c.human.times, c.human.values = times, values
    return c


@pytest.fixture(scope="module")
def draws(below):
    """Full-station runs: the step on three seeds, and a 5 Hz square wave of the same amplitude on one."""
    from teleop_drake.simulate import simulate

    cfg, _ = below
    runs = []
    for seed in range(3):
        c = copy.deepcopy(cfg)
        c.simulation.seed = seed
        runs.append(c)
    wave = _square_wave(cfg, cfg.human.values[-1])
    wave.simulation.seed = 7
    runs.append(wave)
    out = []
    for c in runs:
        r = simulate(c)
        out.append((r.metrics.get("status"), float(np.linalg.norm(r.q_l - r.q_r, axis=1).max()),
                    float(max(np.linalg.norm(r.v_l, axis=1).max(), np.linalg.norm(r.v_r, axis=1).max())),
                    float(np.linalg.norm(np.asarray(c.human.values), axis=1).max()), _momentum_peak(c, r)))
    return runs, out


def _momentum_peak(cfg, result) -> float:
    """max over t and both arms of |p_i| = |M_true(q_i) q_dot_i| along a run (the drawn true masses)."""
    from teleop_drake.arm import make_arm_plant
    from teleop_drake.nominal import NominalModel

    plant = make_arm_plant(cfg.arm)
    true = {side: NominalModel(plant, masses=np.asarray(m)) for side, m in result.true_masses.items()}
    local, remote = (true["local"], true["remote"]) if "local" in true else [true[k] for k in sorted(true)]
    return max(max(float(np.linalg.norm(local.mass_matrix(q) @ v)) for q, v in zip(result.q_l, result.v_l)),
               max(float(np.linalg.norm(remote.mass_matrix(q) @ v)) for q, v in zip(result.q_r, result.v_r)))


def test_draws_complete(draws):
    assert [d[0] for d in draws[1]] == ["complete"] * len(draws[1])


def test_draws_stay_inside_the_euclidean_error_bound(draws, below):
    assert max(d[1] for d in draws[1]) <= below[1].error_bound


def test_draws_stay_inside_the_euclidean_speed_bound(draws, below):
    assert max(d[2] for d in draws[1]) <= below[1].speed_bound


def test_draws_keep_the_momenta_inside_their_own_bound(draws, below):
    """(ii) of docs/theory.md §8.2 on the station: |p_i(t)| <= max(|p_i(0)|, 2R/H) = speed_bound / theta_max."""
    from teleop_drake.stability.uncertainty import compute_uncertainty

    cfg, verdict = below
    theta_max = compute_uncertainty(cfg.arm, v_max=verdict.v_max).theta_range(True)[1]
    assert max(d[4] for d in draws[1]) <= verdict.speed_bound / theta_max


def test_square_wave_is_within_the_amplitude_but_far_from_the_rate_form(draws, below):
    """The square wave has the step's amplitude but over 100 x its rate energy: by amplitude they are alike."""
    runs, out = draws
    wave, step = runs[-1], runs[0]
    assert out[-1][3] == pytest.approx(below[1].force_amplitude)
    assert rate_energy(wave.human.times, wave.human.values) > 100 * rate_energy(step.human.times, step.human.values)


def test_nominal_budget_is_the_scalar_lag():
    """eps' = delta_C = 0: H = 2|f22|, so |p| <= sup|r| / |f22|, the exact peak of p' = f22 p + r."""
    assert momentum_budget(-400.0, 0.0, 0.0, 0.0, 30.0, 1500.0)["H"] == pytest.approx(800.0)


def test_anti_damping_has_no_budget():
    """f22 > 0 pumps the momenta: no decay budget, for nominal and uncertain masses alike."""
    assert momentum_budget(10.0, 0.0, 0.0, 0.0, 30.0, 1500.0)["H"] < 0
    assert momentum_budget(10.0, 0.0, 0.11, 0.03, 30.0, 1500.0)["H"] < 0


def test_budget_is_concave_in_theta():
    b = momentum_budget(-400.0, 0.0, 0.11, 0.03, 35.0, 1584.0)
    ts = np.linspace(35.0, 1584.0, 200)
    H = np.array([budget_at(-400.0, 0.0, 0.11, 0.03, t, b["lam_u"], b["lam_w"]) for t in ts])
    assert np.all(np.diff(H, 2) <= 1e-9 * np.abs(H).max())
    assert H.min() >= b["H"] - 1e-9 * abs(b["H"])


def test_momentum_inequality_on_random_admissible_inputs():
    """(A1): W' = 2 p^T (f22 (p + u) + w - D theta p + r) <= -(H/2) |p|^2 + (2/H) |r|^2 for every theta in the
    range (random non-commuting SPD 2x2), u^T theta u <= eps'^2 p^T theta p, |w| <= delta_C |theta p|."""
    rng = np.random.default_rng(5)
    f22, D, eps, dC, a, b = -400.0, 0.2, 0.111, 0.03, 35.0, 1584.0
    H = momentum_budget(f22, D, eps, dC, a, b)["H"]
    assert 0 < H < 2 * abs(f22)
    worst = -np.inf
    for _ in range(4000):
        Q, _ = np.linalg.qr(rng.normal(size=(2, 2)))
        th = Q @ np.diag(rng.uniform(a, b, 2)) @ Q.T
        p, r = rng.normal(size=2), rng.normal(size=2) * rng.uniform(0, 2000)
        # u on (or inside) its ellipse, aligned to do the most harm half the time
        u = rng.normal(size=2)
        u = -p if rng.random() < 0.5 else u
        u *= eps * np.sqrt(p @ th @ p / (u @ th @ u)) * rng.uniform(0.5, 1.0)
        w = rng.normal(size=2)
        w = p.copy() if rng.random() < 0.5 else w
        w *= dC * np.linalg.norm(th @ p) / np.linalg.norm(w)
        lhs = 2 * p @ (f22 * (p + u) + w - D * th @ p + r)
        worst = max(worst, lhs - (-(H / 2) * p @ p + (2 / H) * r @ r))
    assert worst <= 1e-9


def test_drive_rows_are_the_momentum_rows_drive():
    g = LoopGains((-10.0, -400.0, -0.03, -0.3), (-12.0, -400.0, -0.05, -0.3))
    c_l, c_r = drive_rows(g)
    z = np.random.default_rng(1).normal(size=7)
    assert c_l @ z == pytest.approx(z[IDX["s_l"]] - 0.03 * (z[IDX["d"]] + z[IDX["eta_l"]]))
    assert c_r @ z == pytest.approx(z[IDX["s_r"]] - 0.05 * (-z[IDX["d"]] + z[IDX["eta_r"]]))


def test_payload_bound_encloses_the_payload_torque():
    """m g |J_v(q)^T z| on 2000 random configurations (Drake's Jacobian) never exceeds the bound of the chain's
    lengths, and for the planar 2-link arm the bound is within 0.1 % of the sampled maximum."""
    from pydrake.multibody.tree import JacobianWrtVariable

    from teleop_drake.arm import make_arm_plant
    from teleop_drake.stability.amplitude_form import payload_bound
    from teleop_drake.stability.scenario import not_covered_parts

    cfg = load_config("payload")
    bound = payload_bound(cfg.arm, cfg.payload.mass)
    plant = make_arm_plant(cfg.arm)
    ctx = plant.CreateDefaultContext()
    tip, world = plant.GetFrameByName(cfg.arm.tip_frame), plant.world_frame()
    worst = 0.0
    for q in np.random.default_rng(0).uniform(-np.pi, np.pi, (2000, plant.num_positions())):
        plant.SetPositions(ctx, q)
        J = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kV, tip, np.zeros(3), world, world)
        worst = max(worst, float(np.linalg.norm(J.T @ [0.0, 0.0, cfg.payload.mass * 9.81])))
    assert worst <= bound <= 1.001 * worst
    assert not any(r.startswith("payload") for r in not_covered_parts(cfg, form="amplitude"))
    assert any(r.startswith("payload") for r in not_covered_parts(cfg, form="rate"))


AMPLITUDE_PRESET = "scenario2-amplitude"  # found by the amplitude search (docs/theory.md §8.2)


@pytest.fixture(scope="module")
def scenario2_amplitude():
    """Scenario 2 as configured (0.1 rad offset, forces up to 0.632 N m) with the amplitude preset, at the
    v_max and decay rate the search reports (22.8 rad/s, 0.08 1/s)."""
    cfg = load_config("scenario2")
    cfg.gains = AMPLITUDE_PRESET
    gains = LoopGains.from_preset(load_gains(AMPLITUDE_PRESET))
    d = DelayBounds(cfg.forward_delay.h, cfg.backward_delay.h, cfg.forward_delay.mu, cfg.backward_delay.mu)
    return cfg, check_amplitude(cfg, gains, True, d, v_grid=(3.0 * 1.5 ** 5,), cross_check=False, alphas=(0.08,))


def test_scenario2_is_covered_by_amplitude_with_the_preset(scenario2_amplitude):
    _, verdict = scenario2_amplitude
    assert verdict.covered
    assert verdict.force_bound >= verdict.force_amplitude
    assert verdict.speed_bound < verdict.v_max


def test_scenario2_amplitude_draws_stay_inside_the_bounds(scenario2_amplitude):
    """Two seeded full-station runs, cut at 12 s (the start transient and the first force ramps)."""
    from teleop_drake.simulate import simulate

    cfg, verdict = scenario2_amplitude
    for seed in range(2):
        c = copy.deepcopy(cfg)
        c.simulation.seed = seed
        c.simulation.duration = 12.0
        r = simulate(c)
        assert float(np.linalg.norm(r.q_l - r.q_r, axis=1).max()) <= verdict.error_bound
        assert float(max(np.linalg.norm(r.v_l, axis=1).max(), np.linalg.norm(r.v_r, axis=1).max())) <= \
            verdict.speed_bound
