"""Uncertainty box (issue 3 item 1) against the closed-form M(q) of Section 4 (independent oracle)."""

import math

import numpy as np
import pytest

from teleop_drake.stability.model import LoopGains
from teleop_drake.stability.uncertainty import (DelayBounds, beta_bounds, compute_uncertainty,
                                                default_uncertainty, enumerate_vertices, format_vertices)

M1, M2, L1, L2 = 0.11, 0.14, 0.2, 0.18


def closed_form_M(q2, m1=M1, m2=M2):
    c2 = math.cos(q2)
    m11 = L2 ** 2 * m2 + L1 ** 2 * (m1 + m2) + 2 * L1 * L2 * m2 * c2
    m12 = L2 ** 2 * m2 + L1 * L2 * m2 * c2
    return np.array([[m11, m12], [m12, L2 ** 2 * m2]])


def test_inertia_range_matches_closed_form():
    """The default box is a rigorous enclosure (docs/theory.md §5.5): it contains the exact eigenvalue
    range of the closed form (extremes at q2 in {0, pi}: M is affine in cos q2) and is within its
    relative tolerance 1e-4 of it; the sampled cross-check hits the exact extremes (grid holds 0, pi)."""
    unc = default_uncertainty()
    assert unc.rigorous and "rigorous enclosure" in unc.source
    ev = np.array([np.linalg.eigvalsh(closed_form_M(q2)) for q2 in np.linspace(-math.pi, math.pi, 2001)])
    exact = np.array([np.linalg.eigvalsh(closed_form_M(q2)) for q2 in (0.0, math.pi)])
    lo, hi = exact[:, 0].min(), exact[:, 1].max()
    assert lo == pytest.approx(ev.min(), rel=1e-12)
    assert hi == pytest.approx(ev.max(), rel=1e-12)
    assert lo * (1 - 1e-4) <= unc.lam_min <= lo
    assert hi <= unc.lam_max <= hi * (1 + 1e-4)
    assert unc.theta_nominal[0] <= 1 / hi and unc.theta_nominal[1] >= 1 / lo
    assert unc.theta_nominal == pytest.approx((1 / hi, 1 / lo), rel=1e-4)
    sampled = compute_uncertainty(method="sampled")
    assert not sampled.rigorous
    assert (sampled.lam_min, sampled.lam_max) == pytest.approx((lo, hi), rel=1e-9)
    # the paper's bound 0.0006 I < M < 0.031 I is valid but loose (docs/errata.md §4)
    assert 0.0006 < unc.lam_min
    assert unc.lam_max < 0.031


def test_mass_box_bounds():
    unc = default_uncertainty()
    ev_lo = min(np.linalg.eigvalsh(closed_form_M(q2, 0.9 * M1, 0.9 * M2))[0] for q2 in np.linspace(-3.2, 3.2, 801))
    assert unc.theta_uncertain[1] == pytest.approx(1 / ev_lo, rel=1e-3)
    assert unc.ratio == pytest.approx((1 / 1.1, 1 / 0.9), rel=1e-6)
    # delta_M: 10 % of the largest eigenvalue (M linear in the masses); the paper prints 0.0028
    assert unc.delta_M == pytest.approx(0.1 * unc.lam_max, rel=1e-6)
    assert 0.001 < unc.delta_C < 0.003


def closed_form_gravity_gradient(q1, q2, e1, e2, g=9.81):
    """d(g_true - gbar)/dq for the point-mass arm (docs/errata.md §2), masses scaled by (1 + e_i)."""
    dm1, dm2 = e1 * M1, e2 * M2
    s1, s12 = math.sin(q1), math.sin(q1 + q2)
    return -g * np.array([[(dm1 + dm2) * L1 * s1 + dm2 * L2 * s12, dm2 * L2 * s12],
                          [dm2 * L2 * s12, dm2 * L2 * s12]])


def test_gravity_gradient_matches_closed_form():
    unc = default_uncertainty()
    grid = np.linspace(-math.pi, math.pi, 121)
    exact = max(np.linalg.norm(closed_form_gravity_gradient(q1, q2, e1, e2), 2)
                for q1 in grid for q2 in grid for e1 in (-0.1, 0.1) for e2 in (-0.1, 0.1))
    # the rigorous bound is above every sample and within 1e-3 of the grid's maximum (the grid's own
    # spacing, 0.05 rad, misses the continuum maximum by less than that); the sampled path stays below
    assert unc.gravity_gradient >= exact * (1 - 1e-12)
    assert unc.gravity_gradient <= exact * (1 + 1e-3)
    sampled = compute_uncertainty(method="sampled").gravity_gradient
    assert 0.99 * exact <= sampled <= unc.gravity_gradient


def test_sixteen_vertices_and_beta():
    unc = default_uncertainty()
    g = LoopGains.symmetric(-1.3, -14, -1.5, -0.01)
    verts = enumerate_vertices(g, unc, uncertain=True)
    assert len(verts) == 16
    assert len(set(verts)) == 16
    assert "theta_l" in format_vertices(verts)
    lo, hi = beta_bounds(-14, unc, uncertain=True)
    assert lo < -14 * unc.ratio[1]
    assert -14 * unc.ratio[0] < hi < 0
    assert beta_bounds(-14, unc, uncertain=False) == (-14, -14)
    # docs/errata.md §10: the absolute reading of delta_M admits beta > 0
    assert beta_bounds(-14, unc, uncertain=True, reading="absolute")[1] > 0


@pytest.mark.parametrize("kw,field", [({"mu_l": 1.0}, "mu_l"), ({"mu_r": -0.1}, "mu_r"),
                                      ({"h_l": 0.0}, "h_l"), ({"h_r": -1.0}, "h_r")])
def test_bad_delays_name_field(kw, field):
    with pytest.raises(ValueError, match=field):
        DelayBounds(**kw)


def test_bad_inputs():
    with pytest.raises(ValueError, match="v_max"):
        compute_uncertainty(v_max=0)
    with pytest.raises(ValueError, match="method"):
        compute_uncertainty(method="grid")
    with pytest.raises(ValueError, match="rel_tol"):
        compute_uncertainty(rel_tol=0)
    with pytest.raises(ValueError, match="reading"):
        beta_bounds(-1, default_uncertainty(), True, reading="other")
    with pytest.raises(ValueError, match="gains.local"):
        LoopGains((1, 2, 3), (1, 2, 3, 4))


def test_mass_matrix_independent_of_first_joint():
    """compute_uncertainty grids every joint but the first: check that symmetry on the plant."""
    from teleop_drake.arm import ArmConfig, make_arm_plant
    from teleop_drake.nominal import NominalModel

    model = NominalModel(make_arm_plant(ArmConfig()))
    for q1, q2 in [(0.7, 0.3), (-2.0, 1.9), (3.0, -1.0)]:
        assert np.allclose(model.mass_matrix([q1, q2]), model.mass_matrix([0.0, q2]), atol=1e-14)
        assert np.allclose(model.coriolis_matrix([q1, q2], [0.4, -1.1]),
                           model.coriolis_matrix([0.0, q2], [0.4, -1.1]), atol=1e-14)


def test_norm_bounded_mismatch_never_helps():
    """The norm-bounded inputs only add admissible motions: the optimal margin cannot grow, and it
    shrinks as the mass uncertainty grows (docs/theory.md §5.2)."""
    from teleop_drake.stability.certificate import NormBounded, teleop_problem, theta_pairs
    from teleop_drake.stability.lmi import solve_lk

    g = LoopGains.symmetric(-10, -200, -0.5, -0.01)
    unc = default_uncertainty()
    pairs = theta_pairs(*unc.theta_uncertain, matrix=False)
    margins = []
    for nb in (None, NormBounded(0.02, unc.delta_C), NormBounded(0.2, unc.delta_C)):
        r = solve_lk(teleop_problem(g, DelayBounds(), pairs, [-200.0], [-200.0], n=1, nb=nb))
        margins.append(r.margin if r.certified else 0.0)
    assert margins[0] > 0
    assert margins[1] <= margins[0] * (1 + 1e-6)
    assert margins[2] < margins[1]


def test_sublevel_set_bounds_the_speed():
    """On {zeta^T P zeta <= c*} no point has theta_max |p_i| above v_max, and the bound is attained
    (docs/theory.md §5.3): random points of the ellipsoid and its analytic maximiser, for a random P
    in scaled coordinates."""
    import types

    from teleop_drake.stability.certificate import velocity_sublevel
    from teleop_drake.stability.model import IDX, ZETA

    rng = np.random.default_rng(4)
    n, nz = 2, len(ZETA)
    A = rng.normal(size=(nz, nz))
    P_small = A @ A.T + 0.5 * np.eye(nz)
    scale = np.ones(9)
    scale[IDX["p_l"]] = scale[IDX["p_r"]] = 1 / 300.0
    res = types.SimpleNamespace(P=P_small, scale=scale)
    unc = default_uncertainty()
    sub = velocity_sublevel(res, LoopGains.symmetric(-3, -200, -0.1, -0.3), unc, n)
    # the ellipsoid in original coordinates: zeta = D zeta_tilde, zeta_tilde^T (P (x) I) zeta_tilde <= c*
    D = np.kron(scale[:nz], np.ones(n))
    Pt = np.kron(P_small, np.eye(n))
    L = np.linalg.cholesky(Pt)
    theta_max = unc.theta_uncertain[1]
    x = rng.normal(size=(4000, nz * n))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    zt = np.sqrt(sub["c_star"]) * np.linalg.solve(L.T, x.T).T
    z = zt * D
    speeds = [theta_max * np.linalg.norm(z[:, IDX[k] * n:(IDX[k] + 1) * n], axis=1).max() for k in ("p_l", "p_r")]
    assert max(speeds) <= unc.v_max * (1 + 1e-9)
    best = 0.0
    Pinv = np.linalg.inv(Pt)
    for k in ("p_l", "p_r"):
        i = IDX[k] * n
        blk = Pinv[i:i + n, i:i + n]
        w, V = np.linalg.eigh(blk)
        e = np.zeros(nz * n)
        e[i:i + n] = V[:, -1]
        zt_star = np.sqrt(sub["c_star"]) * Pinv @ e / np.sqrt(e @ Pinv @ e)
        best = max(best, theta_max * np.linalg.norm((zt_star * D)[i:i + n]))
    assert best == pytest.approx(unc.v_max, rel=1e-9)


@pytest.mark.parametrize("functional,constant", [("bessel-legendre:3", False), ("bessel-legendre:4", True)])
def test_sublevel_kronecker_with_moment_states(functional, constant):
    """Scalar gains, n = 2: the decision matrix is P (x) I_2 even when the Bessel-Legendre moments make
    P larger than 2 x 7 (N >= 3 time-varying, N >= 4 constant: P is 15 x 15).  c* must be the one of the
    Kronecker ellipsoid (docs/theory.md §5.3), computed here independently from (P (x) I_2)^-1, and equal
    to the 1-joint reading of the same P (the Kronecker p-block of the inverse is [P^-1]_pp (x) I)."""
    import types

    from teleop_drake.stability.certificate import velocity_sublevel
    from teleop_drake.stability.model import IDX, XI, ZETA

    N = int(functional.split(":")[1])
    nP = len(ZETA) + (4 * (N - 1) if not constant else 2 * N)
    assert nP >= 2 * len(ZETA)  # the case the shape test misread as full matrices
    rng = np.random.default_rng(7)
    n = 2
    A = rng.normal(size=(nP, nP))
    P_small = A @ A.T + 0.5 * np.eye(nP)
    extra = (0 if constant else 4) + 6
    scale = np.ones(len(XI) + extra)
    scale[IDX["p_l"]] = scale[IDX["p_r"]] = 1 / 300.0
    unc = default_uncertainty()
    gains = LoopGains.symmetric(-10, -200, -0.03, -1)
    res = types.SimpleNamespace(P=P_small, scale=scale, block=n)
    sub = velocity_sublevel(res, gains, unc, n)
    Pinv = np.linalg.inv(np.kron(P_small, np.eye(n)))
    dz = np.ones(nP * n)
    dz[:len(ZETA) * n] = np.kron(scale[:len(ZETA)], np.ones(n))
    worst = 0.0
    for k in ("p_l", "p_r"):
        i = IDX[k] * n
        blk = Pinv[i:i + n, i:i + n] * np.outer(dz[i:i + n], dz[i:i + n])
        worst = max(worst, np.linalg.eigvalsh(blk)[-1])
    expected = unc.v_max ** 2 / (unc.theta_uncertain[1] ** 2 * worst)
    assert sub["c_star"] == pytest.approx(expected, rel=1e-9)


def test_sublevel_kronecker_equals_one_joint_reading():
    """The same Kronecker certificate read for n = 1 and n = 2 gives the same c* (moment states present)."""
    import types

    from teleop_drake.stability.certificate import velocity_sublevel
    from teleop_drake.stability.model import IDX, XI

    rng = np.random.default_rng(8)
    A = rng.normal(size=(15, 15))
    P_small = A @ A.T + 0.5 * np.eye(15)
    scale = np.ones(len(XI) + 10)
    scale[IDX["p_l"]] = scale[IDX["p_r"]] = 1 / 300.0
    unc = default_uncertainty()
    gains = LoopGains.symmetric(-10, -200, -0.03, -1)
    two = velocity_sublevel(types.SimpleNamespace(P=P_small, scale=scale, block=2), gains, unc, 2)
    one = velocity_sublevel(types.SimpleNamespace(P=P_small, scale=scale, block=1), gains, unc, 1)
    assert two["c_star"] == pytest.approx(one["c_star"], rel=1e-9)
