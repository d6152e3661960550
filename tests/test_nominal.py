"""The nominal model's Coriolis matrix: Christoffel form and Property 2 (Ṁ = C + Cᵀ)."""

import numpy as np
import pytest

import closed_form as cf
from teleop_drake.arm import ArmConfig, make_arm_plant
from teleop_drake.nominal import NominalModel

TABLE_I = dict(m1=0.11, m2=0.14, l1=0.2, l2=0.18)


def mdot(model, q, v, eps=1e-6):
    """Ṁ = dM(q(t))/dt along q̇ = v, by a central difference (truncation error O(eps²))."""
    return (model.mass_matrix(q + eps * v) - model.mass_matrix(q - eps * v)) / (2 * eps)


@pytest.mark.parametrize("model_file", ["", "teleop_drake/models/three_link_arm.urdf"])
def test_property_2_holds_for_drake_coriolis_matrix(model_file):
    """Ṁ = C + Cᵀ (Property 2) to finite-difference accuracy, for the 2-link and a spatial 3-link arm."""
    model = NominalModel(make_arm_plant(ArmConfig(model_file=model_file)))
    rng = np.random.default_rng(1)
    for _ in range(50):
        q, v = rng.uniform(-np.pi, np.pi, model.n), rng.uniform(-2, 2, model.n)
        C = model.coriolis_matrix(q, v)
        np.testing.assert_allclose(C + C.T, mdot(model, q, v), atol=1e-9)
        np.testing.assert_allclose(C @ v, model.bias(q, v), atol=1e-14)


def test_coriolis_matrix_is_the_christoffel_form_not_the_printed_one():
    """Drake's C equals docs/errata.md §1's Christoffel matrix; the paper's printed C has the same C q̇
    but breaks Property 2."""
    model = NominalModel(make_arm_plant())
    q, v = np.array([0.3, 0.9]), np.array([0.7, -1.2])
    C = model.coriolis_matrix(q, v)
    np.testing.assert_allclose(C, cf.coriolis_christoffel(q, v, **TABLE_I), atol=1e-15)
    printed = cf.coriolis_as_printed(q, v, **TABLE_I)
    np.testing.assert_allclose(printed @ v, C @ v, atol=1e-15)
    assert np.abs(printed + printed.T - mdot(model, q, v)).max() > 1e-3
