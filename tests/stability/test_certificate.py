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
