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
from teleop_drake.stability.scenario import check_scenario, start_states, forces_of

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


@pytest.fixture(scope="module")
def draws(covered):
    from teleop_drake.simulate import simulate

    cfg, _ = covered
    out = []
    for seed in range(DRAWS):
        c = copy.deepcopy(cfg)
        c.simulation.seed = seed
        r = simulate(c)
        out.append((r.metrics.get("status"), float(np.abs(r.q_l - r.q_r).max()),
                    float(max(np.abs(r.v_l).max(), np.abs(r.v_r).max())),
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
