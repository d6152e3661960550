"""The correct certificate (docs/theory.md §1-§4) and its agreement with the spectrum."""

import numpy as np
import pytest

from teleop_drake.stability.certificate import certify, theta_pairs
from teleop_drake.stability.lmi import CERTIFIED
from teleop_drake.stability.model import LoopGains, reduced_system
from teleop_drake.stability.spectrum import vertex_spectra
from teleop_drake.stability.uncertainty import DelayBounds, default_uncertainty

DAMPED = LoopGains.symmetric(-1, -50, -0.5, -0.01)
PAPER = LoopGains.symmetric(-1, -12, -1.5, -0.01)
STRONG = LoopGains.symmetric(-10, -200, -0.5, -0.01)


def test_reduced_coordinates_match_full_model():
    """zeta' = F xi reproduces the paper's closed loop for random states and constant delay (T' = 0)."""
    rng = np.random.default_rng(3)
    g = LoopGains((-1.0, -20.0, -0.7, -0.05), (-2.0, -30.0, -0.4, -0.02))
    tl, tr, bl, br = 300.0, 900.0, -20.0, -30.0
    F, gl, gr = reduced_system(g, tl, tr, bl, br, 0.0, 0.0)
    q_l, q_r, z_l, z_r, p_l, p_r, qrd, qld, vl, vr = rng.normal(size=10)
    e_l, e_r = q_l - qrd, q_r - qld
    d, s_l, s_r = q_l - q_r, -1.0 * q_l - 0.05 * z_l, -2.0 * q_r - 0.02 * z_r
    xi = np.array([d, s_l, s_r, p_l, p_r, q_r - qrd, q_l - qld, vl, vr])
    # direct derivatives of the full model
    ql_dot, qr_dot = tl * p_l, tr * p_r
    pl_dot = -1.0 * q_l - 20.0 * p_l - 0.7 * e_l - 0.05 * z_l
    pr_dot = -2.0 * q_r - 30.0 * p_r - 0.4 * e_r - 0.02 * z_r
    expect = [ql_dot - qr_dot, -1.0 * ql_dot - 0.05 * e_l, -2.0 * qr_dot - 0.02 * e_r, pl_dot, pr_dot,
              qr_dot - vr, ql_dot - vl]
    assert np.allclose(F @ xi, expect)
    assert np.allclose(gl @ xi, ql_dot)
    assert np.allclose(gr @ xi, qr_dot)


def test_theta_pairs_cover_extreme_points():
    pairs = theta_pairs(2.0, 10.0, matrix=True, n_poly=16)
    assert len(pairs) == 8 + 8  # upper half of the 16-gon (the rest are mirror images)
    for tl, tr in pairs:
        assert np.linalg.eigvalsh(tl)[0] > 0
        assert np.linalg.eigvalsh(tr)[0] > 0


def test_damped_frozen_certified_and_spectrum_agrees():
    res = certify(DAMPED, "frozen")
    assert res.verdict == CERTIFIED
    assert res.margin > 0
    assert res.cells
    # certified => spectral abscissa < 0 at constant delays within the bounds
    for tl, tr in [(0.0, 0.0), (0.8, 0.79), (0.05, 0.6), (0.4, 0.0)]:
        assert vertex_spectra(DAMPED, tl, tr).abscissa < 0


def test_table2_not_certified():
    assert not certify(PAPER, "frozen").certified
    assert not certify(PAPER, "global-scalar").certified


def test_global_implies_frozen_and_scalar():
    g = certify(STRONG, "global")
    assert g.certified, g.summary()
    assert certify(STRONG, "global-scalar").certified
    assert certify(STRONG, "frozen").certified
    assert vertex_spectra(STRONG, 0.8, 0.79).abscissa < 0


def test_damped_not_globally_certified():
    assert not certify(DAMPED, "global-scalar").certified


def test_smaller_delay_bounds_keep_certificate():
    small = DelayBounds(0.2, 0.2, 0.72, 0.75)
    assert certify(DAMPED, "frozen", delays=small).certified


def test_bad_strength():
    with pytest.raises(ValueError, match="strength"):
        certify(DAMPED, "strongest")


def test_mirror_vertices_redundant():
    """The lower-half polygon vertices hold automatically: a certificate from the reduced set verifies on all 16."""
    from teleop_drake.stability.certificate import _rank_one, teleop_problem
    from teleop_drake.stability.lmi import _compile, _scale_problem, _solve_direct, verify
    unc = default_uncertainty()
    a, b = unc.theta_nominal
    prob = teleop_problem(STRONG, DelayBounds(), theta_pairs(a, b, True, 16), [-200.0], [-200.0], n=2)
    status, sol = _solve_direct(_compile(prob, *_scale_problem(prob, prob.scalings[0])), {})
    t, values = sol
    assert t > 0
    import math
    e1 = _rank_one(a, b, 1.0, 0.0)
    r = 1 / math.cos(math.pi / 16)
    lower = [(e1, _rank_one(a, b, r * math.cos(x), r * math.sin(x)))
             for x in [2 * math.pi * (k + 0.5) / 16 for k in range(16)] if x > math.pi]
    full = teleop_problem(STRONG, DelayBounds(), lower, [-200.0], [-200.0], n=2)
    assert verify(_compile(full, *_scale_problem(full, prob.scalings[0])), values)[0]


def test_certified_h_monotone_in_mu():
    """|T'| <= 0 is a subset of |T'| <= 0.72: what is certified at mu = 0.72 stays certified at mu = 0;
    Table II is certified only for delays of milliseconds, against the paper's 0.8 s."""
    assert certify(PAPER, "frozen", DelayBounds(0.002, 0.002, 0.72, 0.75)).certified
    assert certify(PAPER, "frozen", DelayBounds(0.002, 0.002, 0.0, 0.0)).certified
    assert not certify(PAPER, "frozen", DelayBounds(0.02, 0.02, 0.0, 0.0)).certified


def test_h_cap_flag():
    from teleop_drake.stability.certificate import h_is_capped

    d = DelayBounds()
    assert h_is_capped(d.scaled(64.0), d)
    assert not h_is_capped(d.scaled(10.0), d)
    assert not h_is_capped(None, d)


def test_three_link_arm_frozen_verdict_agrees_with_spectrum():
    """Any arm: the 3-DOF model's inertia range from its plant, the per-joint frozen certificate (exact
    at every equilibrium, docs/theory.md §4) and the spectrum; certified implies spectrally stable."""
    import os

    import teleop_drake
    from teleop_drake.arm import ArmConfig
    from teleop_drake.stability.uncertainty import compute_uncertainty

    urdf = os.path.join(os.path.dirname(teleop_drake.__file__), "models", "three_link_arm.urdf")
    unc = compute_uncertainty(ArmConfig(model_file=urdf), points_per_joint=9)
    assert unc.n == 3
    g = LoopGains.symmetric(-3, -200, -0.1, -0.3)
    res = certify(g, "frozen", unc=unc)
    assert res.certified
    assert vertex_spectra(g, 0.8, 0.79, unc=unc).abscissa < 0
    # n = 3: the global certificate is the 2-joint check with the 3-joint range (docs/theory.md §3)
    assert "two-subspace reduction" in certify(g, "global", unc=unc).detail


# --- diagonal (per-joint) gains: docs/theory.md §3.1 -----------------------------------------------

DIAG = LoopGains((-3.0, (-200.0, -150.0), -0.05, (-0.3, -0.2)), ((-2.0, -4.0), -200.0, (-0.05, -0.1), -0.3))


def _random_theta(rng, a, b):
    """A random symmetric matrix with eigenvalues in [a, b] and a random eigenbasis."""
    phi = rng.uniform(0, np.pi)
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    return R @ np.diag(rng.uniform(a, b, 2)) @ R.T


def test_diagonal_reduced_coordinates_match_full_model():
    """docs/theory.md §3.1: with diagonal gains and non-commuting 2x2 theta, beta, zeta' = F xi reproduces the
    derivatives of the full loop (38)-(39), and the per-joint equilibrium set is the kernel of the full DDE
    at s = 0 and maps to w = 0."""
    from teleop_drake.stability.model import full_dde, structural_zero_vectors
    from teleop_drake.stability.spectrum import loop_spectrum

    rng = np.random.default_rng(5)
    n = 2
    tl, tr = _random_theta(rng, 40, 900), _random_theta(rng, 40, 900)
    bl, br = rng.normal(size=(2, 2)) - 150 * np.eye(2), rng.normal(size=(2, 2)) - 200 * np.eye(2)
    F, gl, gr = reduced_system(DIAG, tl, tr, bl, br, 0.0, 0.0, n=n)
    f21, f22, f23, f24 = (DIAG.matrix("local", k, n) for k in range(4))
    f55, f56, f57, f58 = (DIAG.matrix("remote", k, n) for k in range(4))
    q_l, q_r, z_l, z_r, p_l, p_r, qrd, qld, vl, vr = rng.normal(size=(10, n))
    e_l, e_r = q_l - qrd, q_r - qld
    d, s_l, s_r = q_l - q_r, f21 @ q_l + f24 @ z_l, f55 @ q_r + f58 @ z_r
    xi = np.concatenate([d, s_l, s_r, p_l, p_r, q_r - qrd, q_l - qld, vl, vr])
    ql_dot, qr_dot = tl @ p_l, tr @ p_r
    pl_dot = f21 @ q_l + f23 @ e_l + f24 @ z_l + bl @ p_l
    pr_dot = f55 @ q_r + f57 @ e_r + f58 @ z_r + br @ p_r
    expect = np.concatenate([ql_dot - qr_dot, f21 @ ql_dot + f24 @ e_l, f55 @ qr_dot + f58 @ e_r, pl_dot, pr_dot,
                             qr_dot - vr, ql_dot - vl])
    assert np.allclose(F @ xi, expect, rtol=1e-12, atol=1e-9)
    # the same derivatives from full_dde (x = [q_l, z_l, p_l, q_r, z_r, p_r], constant delays)
    a0, a_tl, a_tr = full_dde(DIAG, tl, tr, bl, br, n=n)
    X, Xl, Xr = (np.concatenate([q_l, z_l, p_l, q_r, z_r, p_r]), np.concatenate([qld, 0 * z_l, 0 * p_l, 0 * q_r, 0 * z_r, 0 * p_r]),
                 np.concatenate([0 * q_l, 0 * z_l, 0 * p_l, qrd, 0 * z_r, 0 * p_r]))
    Xdot = a0 @ X + a_tl @ Xl + a_tr @ Xr
    assert np.allclose(Xdot[4:6], pl_dot)
    assert np.allclose(Xdot[10:12], pr_dot)
    # equilibria: kernel of the full DDE at s = 0, one per joint, mapped to d = s_l = s_r = 0
    Z = structural_zero_vectors(DIAG, n)
    assert np.abs((a0 + a_tl + a_tr) @ Z).max() < 1e-12
    w = np.vstack([Z[0:2] - Z[6:8], f21 @ Z[0:2] + f24 @ Z[2:4], f55 @ Z[6:8] + f58 @ Z[8:10]])
    assert np.abs(w).max() < 1e-12
    sp = loop_spectrum(DIAG, 0.3, 0.2, tl, tr, bl, br, n=n)
    assert sp.nullity0 == 2
    assert len(sp.structural) == 2


def _small_unc():
    import dataclasses

    # a narrow inverse-inertia range keeps a coarse polygon (n_poly = 4) positive definite and the test fast
    return dataclasses.replace(default_uncertainty(), theta_nominal=(300.0, 600.0), theta_uncertain=(280.0, 650.0))


def test_diagonal_certificate_holds_at_random_non_commuting_pairs():
    """docs/theory.md §3.1: the certificate found on the mirror-halved vertex set V x V is re-checked in double
    precision at the mirror images and at random non-commuting pairs aI <= theta_l, theta_r <= bI."""
    from teleop_drake.stability.certificate import diagonal_global_problem, teleop_problem
    from teleop_drake.stability.lmi import _compile, _scale_problem, solve_lk, verify

    unc = _small_unc()
    delays = DelayBounds()
    prob = diagonal_global_problem(DIAG, delays, False, unc, n_poly=4)
    assert len(prob.vertices) == 4 * ((4 + 2) ** 2 + 4) // 2
    res = solve_lk(prob)
    assert res.verdict == CERTIFIED
    rng = np.random.default_rng(11)
    a, b = unc.theta_range(False)
    J = np.diag([1.0, -1.0])
    pairs = [(_random_theta(rng, a, b), _random_theta(rng, a, b)) for _ in range(12)]
    pairs += [(J @ x @ J, J @ y @ J) for x, y in pairs[:3]]
    check = teleop_problem(DIAG, delays, pairs, [DIAG.matrix("local", 1, 2)], [DIAG.matrix("remote", 1, 2)], n=2,
                           full=True)
    comp = _compile(check, *_scale_problem(check, res.scale))
    ok, worst, _ = verify(comp, res.values)
    assert ok
    assert worst < -1e-11


def test_scalar_gains_same_verdict_through_the_diagonal_route():
    """docs/theory.md §3.1: for scalar gains the full-matrix route (independent theta_l, theta_r) agrees with
    the Kronecker route of §3 (common rotation, P (x) I_2): certified for a damped set, not for Table II."""
    from teleop_drake.stability.certificate import diagonal_global_problem, teleop_problem
    from teleop_drake.stability.lmi import solve_lk

    unc = _small_unc()
    a, b = unc.theta_range(False)
    for gains, expect in ((LoopGains.symmetric(-3, -200, -0.05, -0.3), True), (PAPER, False)):
        kron = solve_lk(teleop_problem(gains, DelayBounds(), theta_pairs(a, b, True, 16), [gains.local[1]],
                                       [gains.remote[1]], n=2))
        full = solve_lk(diagonal_global_problem(gains, DelayBounds(), False, unc, n_poly=4))
        assert kron.certified == expect
        assert full.certified == expect


def test_diagonal_gains_strength_dispatch():
    with pytest.raises(ValueError, match="strength"):
        certify(DIAG, "frozen")
    with pytest.raises(ValueError, match="uncertainty"):
        certify(DIAG, "global", uncertain=True, uncertainty="scalar-beta")
    res = certify(DIAG, "global-scalar")  # the per-joint scalar analyses, each joint with its own gains
    per_joint = [certify(DIAG.joint(j), "global-scalar") for j in range(2)]
    assert res.certified == all(r.certified for r in per_joint)
    assert "per-joint" in res.detail


def test_diagonal_pairs_split_into_per_joint_lmis_exactly():
    """docs/theory.md §3: with P (x) I_2 and diagonal theta the vertex LMI is a permuted direct sum of the two
    joints' scalar LMIs; the split problem (LKProblem.small) gives the same margin, and its certificate passes
    the unsplit 2x2 LMIs in double precision."""
    from teleop_drake.stability.certificate import teleop_problem
    from teleop_drake.stability.lmi import compile_problem, solve_lk, verify

    unc = default_uncertainty()
    a, b = unc.theta_range(False)
    pairs = theta_pairs(a, b, True, 16)
    split = teleop_problem(STRONG, DelayBounds(), pairs, [-200.0], [-200.0], n=2)
    whole = teleop_problem(STRONG, DelayBounds(), pairs, [-200.0], [-200.0], n=2, split_diagonal=False)
    assert split.small is not None
    assert len(split.vertices) + len(split.small.vertices) < len(whole.vertices)
    rs, rw = solve_lk(split), solve_lk(whole)
    assert rs.certified
    assert rw.certified
    assert abs(rs.margin - rw.margin) <= 0.02 * rw.margin  # the same optimum, up to the solver's accuracy
    ok, worst, _ = verify(compile_problem(whole, rs.scale), rs.values)
    assert ok
    assert worst < -1e-11


def test_diagonal_certificate_cannot_tell_the_joints_apart():
    """docs/theory.md §3.1: the eigenvalue-range inertia set is invariant under exchanging the joints, so
    diag(g1, g2) and diag(g2, g1) get the same margin (up to the solver's accuracy)."""
    from teleop_drake.stability.certificate import diagonal_global_problem
    from teleop_drake.stability.lmi import solve_lk

    unc = _small_unc()
    swapped = LoopGains(*[tuple(v[::-1] if isinstance(v, tuple) else v for v in side)
                          for side in (DIAG.local, DIAG.remote)])
    assert swapped != DIAG
    r1 = solve_lk(diagonal_global_problem(DIAG, DelayBounds(), False, unc, n_poly=4))
    r2 = solve_lk(diagonal_global_problem(swapped, DelayBounds(), False, unc, n_poly=4))
    assert r1.certified
    assert r2.certified
    assert abs(r1.margin - r2.margin) <= 1e-3 * r1.margin


def test_gravity_mismatch_keeps_the_common_mode_at_zero():
    """docs/theory.md §5.4: with the linearised gravity mismatch p_i' += -K_i q_i (random, non-symmetric K of
    norm up to 10x the sampled bound) the equilibrium line persists (kernel of Delta(0) = gravity_equilibria,
    two roots at s = 0), and the rightmost other root moves as the first-order closed form predicts
    (error O(||K||^2): within 10 % of the shift at the sampled bound ||K|| = 0.084)."""
    from teleop_drake.stability.model import full_dde, gravity_equilibria, gravity_mismatch_dde, root_shift_estimate
    from teleop_drake.stability.spectrum import dde_spectrum

    rng = np.random.default_rng(2)
    g = LoopGains.symmetric(-3, -200, -0.05, -0.3)
    th_l, th_r = _random_theta(rng, 40, 900), _random_theta(rng, 40, 900)
    T = [0.8, 0.79]
    scale = np.ones(12)
    scale[4:6] = scale[10:12] = 1 / 30.0
    for k in (0.084, 0.84):
        K_l, K_r = rng.normal(size=(2, 2)), rng.normal(size=(2, 2))
        K_l, K_r = k * K_l / np.linalg.norm(K_l, 2), k * K_r / np.linalg.norm(K_r, 2)
        a0, al, ar = gravity_mismatch_dde(g, th_l, th_r, K_l, K_r, n=2)
        Z = gravity_equilibria(g, K_l, K_r, n=2)
        assert np.abs((a0 + al + ar) @ Z).max() < 1e-10
        sp = dde_spectrum(a0, [(al, T[0]), (ar, T[1])], N=48, balance_scale=scale)
        assert sp.nullity0 == 2
        assert len(sp.structural) == 2
    # closed-form first-order shift of the rightmost non-structural root, scalar K at the sampled bound
    a0, al, ar = full_dde(g, 300.0, 300.0)
    delayed = [(al, T[0]), (ar, T[1])]
    s0 = dde_spectrum(a0, delayed, N=60).roots[0]
    B = np.zeros((6, 6))
    B[2, 0] = B[5, 3] = -0.084
    est = root_shift_estimate(a0, delayed, s0, B)
    s1 = dde_spectrum(a0 + B, delayed, N=60).roots[0]
    assert abs(est) > 1e-3  # a visible shift
    assert abs((s1 - s0) - est) < 0.1 * abs(est)


def test_gravity_input_reproduces_the_mismatched_loop():
    """docs/theory.md §5.4: with s_i = (F21 - K_i) q_i + F24 z_i (the linearised s_i = F21 q_i + F24 z_i - dg_i) and
    the input g_i = K_i q_dot_i, the certificate's zeta' = F xi reproduces the derivatives of the loop with
    the gravity mismatch (gravity_mismatch_dde) in the rows d, s_l, s_r, p_l, p_r."""
    from teleop_drake.stability.certificate import NormBounded, teleop_problem
    from teleop_drake.stability.model import gravity_mismatch_dde

    rng = np.random.default_rng(4)
    g = LoopGains((-3.0, -200.0, -0.05, -0.3), (-2.0, -150.0, -0.1, -0.2))
    th_l, th_r, K_l, K_r = 300.0, 700.0, 0.084, -0.05
    prob = teleop_problem(g, DelayBounds(), [(th_l, th_r)], [-200.0], [-150.0], n=1,
                          nb=NormBounded(0.1, 0.001, 0.084))
    F = prob.vertices[0].F
    assert F.shape == (7, 15)  # xi = [zeta, v_l, v_r, u_l, u_r, w_l, w_r, g_l, g_r]
    q_l, z_l, p_l, q_r, z_r, p_r, qrd, qld, vl, vr = rng.normal(size=10)
    x = np.array([q_l, z_l, p_l, q_r, z_r, p_r])
    a0, a_tl, a_tr = gravity_mismatch_dde(g, th_l, th_r, K_l, K_r, beta_l=-200.0, beta_r=-150.0)
    xd = a0 @ x + a_tl @ np.array([qld, 0, 0, 0, 0, 0]) + a_tr @ np.array([0, 0, 0, qrd, 0, 0])
    xi = np.array([q_l - q_r, (-3.0 - K_l) * q_l - 0.3 * z_l, (-2.0 - K_r) * q_r - 0.2 * z_r, p_l, p_r, q_r - qrd,
                   q_l - qld, vl, vr, 0.0, 0.0, 0.0, 0.0, K_l * th_l * p_l, K_r * th_r * p_r])
    expect = [xd[0] - xd[3], (-3.0 - K_l) * xd[0] - 0.3 * xd[1], (-2.0 - K_r) * xd[3] - 0.2 * xd[4], xd[2], xd[5]]
    assert np.allclose((F @ xi)[:5], expect, rtol=1e-12, atol=1e-10)
