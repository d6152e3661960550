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
    unc = default_uncertainty()
    ev = np.array([np.linalg.eigvalsh(closed_form_M(q2)) for q2 in np.linspace(-math.pi, math.pi, 2001)])
    assert unc.lam_min == pytest.approx(ev.min(), rel=1e-6)
    assert unc.lam_max == pytest.approx(ev.max(), rel=1e-6)
    assert unc.theta_nominal == pytest.approx((1 / ev.max(), 1 / ev.min()), rel=1e-6)
    # the paper's bound 0.0006 I < M < 0.031 I is valid but loose (docs/errata.md §4)
    assert 0.0006 < unc.lam_min and unc.lam_max < 0.031


def test_mass_box_bounds():
    unc = default_uncertainty()
    ev_lo = min(np.linalg.eigvalsh(closed_form_M(q2, 0.9 * M1, 0.9 * M2))[0] for q2 in np.linspace(-3.2, 3.2, 801))
    assert unc.theta_uncertain[1] == pytest.approx(1 / ev_lo, rel=1e-3)
    assert unc.ratio == pytest.approx((1 / 1.1, 1 / 0.9), rel=1e-6)
    # delta_M: 10 % of the largest eigenvalue (M linear in the masses); the paper prints 0.0028
    assert unc.delta_M == pytest.approx(0.1 * unc.lam_max, rel=1e-6)
    assert 0.001 < unc.delta_C < 0.003


def test_sixteen_vertices_and_beta():
    unc = default_uncertainty()
    g = LoopGains.symmetric(-1.3, -14, -1.5, -0.01)
    verts = enumerate_vertices(g, unc, uncertain=True)
    assert len(verts) == 16 and len(set(verts)) == 16
    assert "theta_l" in format_vertices(verts)
    lo, hi = beta_bounds(-14, unc, uncertain=True)
    assert lo < -14 * unc.ratio[1] < -14 * unc.ratio[0] < hi < 0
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
