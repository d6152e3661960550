"""Rigorous enclosure of M(q), delta_C, K_g (docs/theory.md §5.5) against samples of Drake's plant, and
the n-joint global certificate (docs/theory.md §3) against an independent n = 3 check."""

import math
import os

import numpy as np
import pytest
from pydrake.symbolic import Variable, cos, exp, sin, sqrt

import teleop_drake
from teleop_drake.arm import ArmConfig, make_arm_plant, nominal_masses
from teleop_drake.errors import ConfigError
from teleop_drake.nominal import NominalModel
from teleop_drake.stability.certificate import certificate_assumptions, certify, teleop_problem, theta_pairs
from teleop_drake.stability.enclosure import arm_enclosure, compile_tape
from teleop_drake.stability.lmi import _compile, _scale_problem, _solve_direct, verify
from teleop_drake.stability.model import LoopGains
from teleop_drake.stability.uncertainty import DelayBounds, compute_uncertainty

URDF = os.path.join(os.path.dirname(teleop_drake.__file__), "models", "three_link_arm.urdf")
CONFIG = os.path.join(os.path.dirname(__file__), "three_link_arm.yaml")


@pytest.fixture(scope="module")
def three_link():
    return compute_uncertainty(ArmConfig(model_file=URDF))


def test_interval_evaluator_contains_point_values():
    """Every point value of an expression with +, *, /, integer powers, sin, cos lies in the interval of
    any box holding the point (outward rounding), and the interval shrinks with the box."""
    x, y = Variable("x"), Variable("y")
    exprs = [sin(x) * cos(y) + x ** 3 / (2 + cos(x)), cos(x) ** 2 - sin(y) ** 3 * x + 0.1 / (1.5 + sin(x * y)),
             (x - y) ** 2 * sin(3 * x)]
    tape = compile_tape(exprs, [x, y])
    rng = np.random.default_rng(0)
    centre = rng.uniform(-4, 4, size=(400, 2))
    width = 10.0 ** rng.uniform(-8, 0.5, size=(400, 1))
    lo, hi = centre - width * rng.random((400, 2)), centre + width * rng.random((400, 2))
    olo, ohi = tape.evaluate(lo, hi)
    for _ in range(5):
        pts = lo + (hi - lo) * rng.random((400, 2))
        for k, e in enumerate(exprs):
            vals = np.array([e.Evaluate({x: p[0], y: p[1]}) for p in pts])
            assert np.all(olo[:, k] <= vals)
            assert np.all(vals <= ohi[:, k])
    small = width[:, 0] < 1e-6
    assert np.all((ohi - olo)[small] < 1e-4)


@pytest.mark.parametrize("make", [lambda x: exp(x), lambda x: sqrt(2 + x), lambda x: abs(x)])
def test_interval_evaluator_refuses_other_functions(make):
    x = Variable("x")
    with pytest.raises(ConfigError, match="not supported"):
        compile_tape([1 + make(x)], [x])


def test_two_link_enclosure_contains_exact_range():
    """Built-in 2-link arm: the closed-form eigenvalue extremes are at q2 in {0, pi} (M affine in cos q2);
    the enclosure contains them and is within its relative tolerance 1e-4."""
    plant = make_arm_plant(ArmConfig())
    model = NominalModel(plant)
    enc = arm_enclosure(plant, 0.1, 1.5, rel_tol=1e-4)
    ev = np.array([np.linalg.eigvalsh(model.mass_matrix([0.0, q2])) for q2 in (0.0, math.pi)])
    lo, hi = ev[:, 0].min(), ev[:, 1].max()
    assert lo * (1 - 1e-4) <= enc.lam[0] <= lo
    assert hi <= enc.lam[1] <= hi * (1 + 1e-4)
    assert enc.converged
    assert enc.results[0].active == (1,)  # M does not depend on q1: only q2 is subdivided


def _plant_samples(plant, n_samples, seed):
    model = NominalModel(plant)
    n = plant.num_positions()
    rng = np.random.default_rng(seed)
    qs = rng.uniform(-math.pi, math.pi, size=(n_samples, n))
    return model, qs


def test_three_link_enclosure_holds_every_plant_sample(three_link):
    """3-DOF arm: random configurations (and near the enclosure's own extremal cells) of Drake's numeric
    plant all lie inside the enclosure; the enclosure is within 1e-4 of the sampled extremes."""
    plant = make_arm_plant(ArmConfig(model_file=URDF))
    model, qs = _plant_samples(plant, 3000, 1)
    ev = np.array([np.linalg.eigvalsh(model.mass_matrix(q)) for q in qs])
    assert ev[:, 0].min() >= three_link.lam_min
    assert ev[:, -1].max() <= three_link.lam_max
    # the sampled cross-check (grid) also lies inside
    sampled = compute_uncertainty(ArmConfig(model_file=URDF), method="sampled", points_per_joint=13)
    assert sampled.lam_min >= three_link.lam_min
    assert sampled.lam_max <= three_link.lam_max
    enc = three_link.enclosure
    assert enc["converged"]
    assert three_link.lam_min >= enc["lam_sampled"][0] * (1 - 1e-4)
    assert three_link.lam_max <= enc["lam_sampled"][1] * (1 + 1e-4)
    # the sampled extreme is a plant value: check one at a nearby point of a fine local search
    lam_min_fine = min(np.linalg.eigvalsh(model.mass_matrix([0.0, math.pi / 2 + d1, d2]))[0]
                       for d1 in np.linspace(-0.02, 0.02, 21) for d2 in np.linspace(-0.05, 0.05, 21))
    assert three_link.lam_min <= lam_min_fine <= three_link.lam_min * (1 + 2e-4)


def test_three_link_mass_box_coriolis_and_gravity_bounds(three_link):
    """True masses inside the box, random q and speed corners: eig M_true inside the uncertain theta
    range, ||C_true - Cbar|| <= delta_C, ||d(g_true - gbar)/dq|| (central differences) <= the K_g bound;
    the bounds are within 1e-3 of the largest sample seen (the samples are not optimised)."""
    plant = make_arm_plant(ArmConfig(model_file=URDF))
    nominal, qs = _plant_samples(plant, 150, 2)
    rng = np.random.default_rng(3)
    m0 = nominal_masses(plant)
    n = 3
    worst_c, worst_g = 0.0, 0.0
    th_lo, th_hi = three_link.theta_uncertain
    for q in qs:
        f = rng.choice([-0.1, 0.1], size=len(m0))
        true = NominalModel(plant, masses=m0 * (1 + f))
        ev = np.linalg.eigvalsh(true.mass_matrix(q))
        assert th_lo <= 1 / ev[-1]
        assert 1 / ev[0] <= th_hi
        v = 1.5 * rng.choice([-1.0, 1.0], size=n)
        dc = true.coriolis_matrix(q, v) - nominal.coriolis_matrix(q, v)
        worst_c = max(worst_c, np.linalg.norm(dc, 2))
        step = 1e-6
        J = np.zeros((n, n))
        for j in range(n):
            e = np.eye(n)[j] * step
            J[:, j] = ((true.gravity(q + e) - nominal.gravity(q + e)) - (true.gravity(q - e) - nominal.gravity(q - e))) / (2 * step)
        worst_g = max(worst_g, np.linalg.norm(J, 2))
    assert worst_c <= three_link.delta_C
    assert worst_g <= three_link.gravity_gradient * (1 + 1e-7)  # central differences: ~1e-9 relative error
    enc = three_link.enclosure
    assert three_link.delta_C <= enc["delta_C_sampled"] * (1 + 1e-4)
    assert three_link.gravity_gradient <= enc["gravity_gradient_sampled"] * (1 + 1e-4)
    assert worst_c >= 0.5 * three_link.delta_C  # the random sample is not degenerate


def test_verdict_assumptions_name_the_enclosure(three_link):
    g = LoopGains.symmetric(-3, -200, -0.05, -0.3)
    res = certify(g, "frozen", unc=three_link)
    assert "rigorous enclosure (interval arithmetic" in res.assumptions[0]
    assert "sampled on a grid" not in res.assumptions[0]
    sampled = compute_uncertainty(ArmConfig(model_file=URDF), method="sampled", points_per_joint=5)
    assert "sampled on a grid, not an enclosure" in certificate_assumptions("frozen", False, sampled)[0]


# ---------------------------------------------------------------------------------------------
# the n-joint global certificate (docs/theory.md §3)
# ---------------------------------------------------------------------------------------------

def _solve_with_values(prob):
    """The certificate's matrices: solve each scaling and keep the first that re-verifies."""
    for scale in prob.scalings:
        E, verts = _scale_problem(prob, scale)
        comp = _compile(prob, E, verts)
        status, sol = _solve_direct(comp, {"max_iter": 400})
        if sol is None:
            continue
        ok = verify(comp, sol[1])[0]
        if ok:
            return scale, sol[1]
    raise AssertionError("no scaling verified")


def _random_theta(rng, a, b, n=3):
    """A random symmetric a I <= theta <= b I: random rotation; eigenvalues at the extremes (an extreme
    point: a I + (b - a) projector) or uniform inside."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    if rng.random() < 0.6:
        lam = rng.choice([a, b], size=n)
    else:
        lam = rng.uniform(a, b, size=n)
    return (Q * lam) @ Q.T


@pytest.fixture(scope="module")
def good_certificate(three_link):
    """The 2-joint global problem of gains (-3, -200, -0.05, -0.3) with the 3-DOF arm's nominal range:
    (gains, scale, matrices) of its re-verified solution (the CLI test checks certify reports it)."""
    g = LoopGains.symmetric(-3, -200, -0.05, -0.3)
    a, b = three_link.theta_nominal
    prob2 = teleop_problem(g, DelayBounds(), theta_pairs(a, b, True), [g.local[1]], [g.remote[1]], n=2)
    return (g, *_solve_with_values(prob2))


def _n3_check(gains, delays, pairs, scale, values):
    prob3 = teleop_problem(gains, delays, pairs, [gains.local[1]], [gains.remote[1]], n=3)
    E, verts = _scale_problem(prob3, scale)
    return verify(_compile(prob3, E, verts), values)


def test_global_n3_certificate_holds_at_random_non_commuting_pairs(three_link, good_certificate):
    """The 2-joint problem with the 3-DOF arm's range is the 3-joint global certificate: its (P, S, R)
    make the n = 3 LMI (built with reduced_system(..., n=3)) negative definite at random non-commuting
    3 x 3 pairs in {a I <= theta <= b I}, and fail once theta leaves the certified range."""
    g, scale, values = good_certificate
    delays = DelayBounds()
    a, b = three_link.theta_nominal
    rng = np.random.default_rng(7)
    pairs = [(_random_theta(rng, a, b), _random_theta(rng, a, b)) for _ in range(60)]
    comm = [np.linalg.norm(tl @ tr - tr @ tl) / (b * b) for tl, tr in pairs]
    assert max(comm) > 0.1  # genuinely non-commuting pairs among them
    ok, worst, _ = _n3_check(g, delays, pairs, scale, values)
    assert ok, worst
    # outside the certified range the same matrices fail somewhere (the check can fail)
    wide = [(_random_theta(rng, a, 6 * b), _random_theta(rng, a, 6 * b)) for _ in range(60)]
    ok_wide, worst_wide, _ = _n3_check(g, delays, wide, scale, values)
    assert not ok_wide
    assert worst_wide > 0


def test_global_n3_uncertified_set_fails_somewhere(three_link, good_certificate):
    """A gain set with less damping is rejected by the reduced check; the certified set's matrices,
    which hold the n = 3 LMI of the certified set at every random pair, fail the n = 3 LMI of the
    rejected set at some of the same pairs."""
    good, scale, values = good_certificate
    bad = LoopGains.symmetric(-3, -100, -0.05, -0.3)
    delays = DelayBounds()
    a, b = three_link.theta_nominal
    assert not certify(bad, "global", delays, unc=three_link).certified
    rng = np.random.default_rng(5)
    pairs = [(_random_theta(rng, a, b), _random_theta(rng, a, b)) for _ in range(40)]
    assert _n3_check(good, delays, pairs, scale, values)[0]
    ok, worst, _ = _n3_check(bad, delays, pairs, scale, values)
    assert not ok
    assert worst > 0


def test_cli_check_three_link_config_reports_global(capsys, monkeypatch):
    """`stability check --config <3-DOF yaml> --method all --json`: n = 3, a global verdict (the
    two-subspace reduction) besides frozen and spectrum, the enclosure named in the assumptions."""
    import json

    from teleop_drake.cli import main

    monkeypatch.chdir(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    # the run-level scenario block is not this test's point (tests/stability/test_scenario.py has it)
    code = main(["stability", "check", "--config", CONFIG, "--system", "nominal", "--method", "all",
                 "--gains", "certified-uncertain-rigorous", "--json", "--no-scenario-check"])
    captured = capsys.readouterr()
    # an empty stdout means the command ended on an error path; say which (its one line is on stderr)
    assert captured.out.strip(), f"exit {code}, no JSON; stderr: {captured.err!r}"
    doc = json.loads(captured.out)
    assert doc["n"] == 3
    glob = doc["certificate"]["global"]
    assert glob["verdict"] == "certified"
    assert "two-subspace" in glob["detail"]
    assert doc["certificate"]["frozen"]["verdict"] == "certified"
    assert doc["spectrum"]["abscissa"] < 0
    assert "rigorous enclosure" in glob["assumptions"][0]
    assert code == 0


def test_prismatic_joint_without_limits_is_refused(tmp_path):
    """A prismatic joint has no period: the enclosure needs its limits and says so (one line)."""
    sdf = tmp_path / "slider.sdf"
    sdf.write_text("""<?xml version="1.0"?>
<sdf version="1.7"><model name="slider">
  <link name="cart"><inertial><mass>0.5</mass><inertia><ixx>1e-3</ixx><iyy>1e-3</iyy><izz>1e-3</izz>
    <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial></link>
  <link name="pole"><pose>0 0 0.1 0 0 0</pose><inertial><mass>0.1</mass><inertia><ixx>1e-4</ixx><iyy>1e-4</iyy>
    <izz>1e-4</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial></link>
  <link name="tip"/>
  <joint name="slide" type="prismatic"><parent>world</parent><child>cart</child><axis><xyz>1 0 0</xyz></axis></joint>
  <joint name="hinge" type="revolute"><parent>cart</parent><child>pole</child><axis><xyz>0 1 0</xyz></axis></joint>
  <joint name="tip_weld" type="fixed"><parent>pole</parent><child>tip</child></joint>
</model></sdf>""")
    with pytest.raises(ConfigError, match="prismatic joint 'slide' needs finite position limits"):
        compute_uncertainty(ArmConfig(model_file=str(sdf)))


def test_cell_cap_is_reported_and_the_bound_stays_rigorous():
    """With a cap of 40 cells and a 1e-9 tolerance the refinement stops, says so, and the bounds still
    enclose the exact 2-link range; the verdict's assumptions then say the tolerance was not reached."""
    import dataclasses as dc

    from teleop_drake.stability.uncertainty import default_uncertainty

    plant = make_arm_plant(ArmConfig())
    enc = arm_enclosure(plant, 0.1, 1.5, rel_tol=1e-9, max_cells=40)
    assert not enc.converged
    assert max(r.cells for r in enc.results) <= 40
    ev = np.linalg.eigvalsh(NominalModel(plant).mass_matrix([0.0, 0.0]))
    assert enc.lam[0] <= ev[0]
    assert enc.lam[1] >= ev[-1]
    unc = default_uncertainty()
    capped = dc.replace(unc, enclosure={**unc.enclosure, "converged": False})
    assert "NOT reached" in certificate_assumptions("frozen", False, capped)[0]
    assert "NOT reached" in capped.summary()
