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


@pytest.mark.parametrize("model_file,masses", [("", None), ("", [0.121, 0.133]),
                                               ("teleop_drake/models/three_link_arm.urdf", None)],
                         ids=["two-link", "two-link-other-masses", "three-link"])
def test_symbolic_terms_equal_the_polarization_path(model_file, masses):
    """M̄, C̄ (½ ∂(C̄q̇)/∂q̇ differentiated symbolically) and ḡ from plant.ToSymbolic() equal the numeric
    polarization of Drake's bias term to 1e-12, at 30 random states, for any arm and masses."""
    plant = make_arm_plant(ArmConfig(model_file=model_file))
    model = NominalModel(plant, masses=masses)
    terms = model.symbolic()
    rng = np.random.default_rng(5)
    for _ in range(30):
        q, v = rng.uniform(-np.pi, np.pi, model.n), rng.uniform(-3, 3, model.n)
        M, C, g = terms.evaluate(q, v)
        np.testing.assert_allclose(M, model.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(C, model.coriolis_matrix(q, v), atol=1e-12)
        np.testing.assert_allclose(g, model.gravity(q), atol=1e-12)


def test_symbolic_terms_are_the_closed_form_of_table_i():
    """For the Table I arm the symbolic terms are docs/errata.md §1–§2's closed form (to 1e-15)."""
    terms = NominalModel(make_arm_plant()).symbolic()
    q, v = np.array([-0.7, 2.1]), np.array([1.3, -0.4])
    M, C, g = terms.evaluate(q, v)
    np.testing.assert_allclose(M, cf.mass_matrix(q, **TABLE_I), atol=1e-15)
    np.testing.assert_allclose(C, cf.coriolis_christoffel(q, v, **TABLE_I), atol=1e-15)
    np.testing.assert_allclose(g, cf.gravity(q, **TABLE_I), atol=1e-14)
