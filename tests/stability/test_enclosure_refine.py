"""The inertia enclosure for n joints (docs/theory.md §5.5, docs/panda.md): refined until M(q) is
proved positive definite within a stated cell budget (``--enclosure-cells``), a one-line error naming
the option when the budget is spent, a stated reason instead of NaN in the scenario block, and a
one-line reason for an arm past the symbolic terms' reach (the 7-joint Panda)."""

import json
import math
import os

import numpy as np
import pytest

from teleop_drake.arm import ArmConfig, make_arm_plant, nominal_masses
from teleop_drake.cli import main
from teleop_drake.errors import ConfigError
from teleop_drake.stability import enclosure as E
from teleop_drake.stability.uncertainty import ENCLOSURE_OPTIONS, compute_uncertainty, set_enclosure_options

HERE = os.path.dirname(os.path.abspath(__file__))
FOUR_LINK = os.path.join(HERE, "four_link_arm.urdf")


@pytest.fixture(scope="module")
def four_link():
    """(plant, Taylor model of M's upper triangle, joint box) of the 4-DOF planar fixture arm."""
    plant = make_arm_plant(ArmConfig(model_file=FOUR_LINK))
    base, _ = E._mass_pieces(plant, nominal_masses(plant))
    n = plant.num_velocities()
    lo, hi = E.joint_box(plant)
    model = E.taylor_model([base.M[i, j] for i, j in E._sym_index(n)], list(base.q), lo, hi)
    return plant, model, lo, hi


def sampled_eigenvalues(plant, count=3000, seed=4):
    """Eigenvalues of M(q) at random joint configurations (an independent look at the same matrix)."""
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        plant.SetPositions(context, rng.uniform(-math.pi, math.pi, plant.num_positions()))
        out.append(np.linalg.eigvalsh(plant.CalcMassMatrix(context)))
    return np.array(out)


def test_the_four_link_fixture_has_realistic_inertias(four_link):
    """Sampled eig M(q) of the fixture spans three orders of magnitude, as the arm of issue 28 does."""
    ev = sampled_eigenvalues(four_link[0])
    assert 4.0e-5 < ev[:, 0].min() < 5.0e-5 and 0.09 < ev[:, -1].max() < 0.11


def test_positive_refinement_proves_the_four_link_arm_positive_definite(four_link):
    """The tolerance-driven refinement within its 20000 cells leaves lambda_min's bound below zero (a
    finer enclosure is needed); refining lambda_min alone proves it positive, below every sampled
    eigenvalue (a rigorous lower bound) and within a factor 10 of the sampled minimum."""
    plant, model, lo, hi = four_link
    first = E.refine(E._eig_cells(model, 4), lo, hi, model.active, ("min", "max"), ("a", "b"), rel_tol=1e-4,
                     max_cells=20000)[0]
    assert first.bound <= 0 and not first.converged
    proved = E.positive_refinement(model, 4, lo, hi)
    ev_min = sampled_eigenvalues(plant)[:, 0].min()
    assert proved.converged and 0 < proved.bound <= ev_min
    assert proved.bound >= (1 - E.PD_FRACTION) * proved.sampled * (1 - 1e-9)
    assert proved.cells <= E.PD_CELLS


def test_the_scaled_bound_is_rigorous_on_random_cells(four_link):
    """On 200 random small cells, the congruence-scaled lambda_min bound lies below the eigenvalues at
    64 random points of each cell."""
    plant, model, lo, hi = four_link
    rng = np.random.default_rng(9)
    fn = E._eig_cells(model, 4, scaled=True)
    context = plant.CreateDefaultContext()
    for _ in range(200):
        centre = rng.uniform(lo, hi)
        width = rng.uniform(0.01, 0.3, 4)
        c_lo, c_hi = np.maximum(lo, centre - width), np.minimum(hi, centre + width)
        bound = fn(c_lo[None], c_hi[None])[0][0, 0]
        for q in rng.uniform(c_lo, c_hi, (64, 4)):
            plant.SetPositions(context, q)
            assert bound <= np.linalg.eigvalsh(plant.CalcMassMatrix(context))[0]


def test_a_spent_budget_is_a_one_line_error_naming_the_option():
    saved = dict(ENCLOSURE_OPTIONS)
    try:
        set_enclosure_options(pd_cells=1000)
        with pytest.raises(ConfigError) as err:
            compute_uncertainty(ArmConfig(model_file=FOUR_LINK))
    finally:
        ENCLOSURE_OPTIONS.update(saved)
    assert err.value.field == "--enclosure-cells" and "\n" not in str(err.value)
    assert "raise --enclosure-cells" in str(err.value)


@pytest.mark.parametrize("argv, option", [(["--enclosure-tol", "2"], "--enclosure-tol"),
                                          (["--enclosure-cells", "10"], "--enclosure-cells")])
def test_bad_enclosure_options_are_refused_before_work(argv, option, capsys):
    saved = dict(ENCLOSURE_OPTIONS)
    try:
        code = main(["stability", "check", "--config", os.path.join(HERE, "four_link_arm.yaml")] + argv)
    finally:
        ENCLOSURE_OPTIONS.update(saved)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and option in err[0]


def test_a_scenario_block_without_a_certificate_states_why():
    """No run-level certificate at any v_max: the line and the JSON say so, with no NaN in either."""
    from teleop_drake.stability.scenario import ScenarioVerdict

    nan = math.nan
    v = ScenarioVerdict(False, nan, nan, nan, 0.0, 0.3, math.inf, math.inf, nan, (nan, nan), (0.3, 0.3), "amplitude",
                        [], ["no certificate found"], [{"v_max": 0.25, "alpha": 0.0, "verdict": "no certificate"},
                                                       {"v_max": 0.5, "alpha": 0.0, "verdict": "no certificate"}])
    assert "nan" not in v.line().lower()
    assert "no run-level certificate at v_max = 0.25, 0.5 rad/s (no certificate)" in v.line()
    doc = v.as_dict()
    assert doc["start_level"] is None and doc["v_max"] is None and doc["no_certificate"]
    assert "NaN" not in json.dumps(doc)
