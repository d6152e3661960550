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


@pytest.mark.parametrize("model_file", ["", "teleop_drake/models/three_link_arm.urdf"])
def test_law_terms_equal_the_symbolic_terms_and_are_smaller(model_file):
    """The controllers' compacted ḡ, C̄ q̇, M̄ (angle-sum identities) equal symbolic()'s to rounding on
    random states (relative 1e-12) and are shorter; the 2-link ḡ is one cos(q0 + q1) per joint."""
    from pydrake.symbolic import Evaluate
    model = NominalModel(make_arm_plant(ArmConfig(model_file=model_file)))
    full, law = model.symbolic(), model.law_terms()
    rng = np.random.default_rng(5)
    for _ in range(40):
        q, v = rng.uniform(-4, 4, model.n), rng.uniform(-3, 3, model.n)
        env = {**dict(zip(full.q, q)), **dict(zip(full.v, v))}
        for name in ("g", "bias", "M"):
            a = Evaluate(np.reshape(getattr(full, name), (model.n, -1)), env)
            b = Evaluate(np.reshape(getattr(law, name), (model.n, -1)), env)
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * max(1.0, np.max(np.abs(a))))
    size = lambda exprs: sum(len(str(x)) for x in np.ravel(exprs))  # noqa: E731
    assert size(law.g) < size(full.g) and size(law.bias) <= size(full.bias)
    if not model_file:
        assert all("cos((q(0) + q(1)))" in str(x) and "sin" not in str(x) for x in law.g)


def test_compact_trig_merges_only_exact_identities():
    """0.3 cos q0 cos q1 − 0.3 sin q0 sin q1 becomes 0.3 cos(q0 + q1), and + gives cos(q0 − q1);
    unequal coefficients (0.3, −0.2) are left as they are (the identity would change the value)."""
    from pydrake.symbolic import MakeVectorVariable, cos, sin
    from teleop_drake.nominal import compact_trig
    q = MakeVectorVariable(2, "q")
    exprs = np.array([0.3 * cos(q[0]) * cos(q[1]) - 0.3 * sin(q[0]) * sin(q[1]),
                      0.3 * cos(q[0]) * cos(q[1]) + 0.3 * sin(q[0]) * sin(q[1]),
                      0.3 * cos(q[0]) * cos(q[1]) - 0.2 * sin(q[0]) * sin(q[1]),
                      0.5 * sin(q[0]) * cos(q[1]) + 0.5 * cos(q[0]) * sin(q[1])], dtype=object)
    out = compact_trig(exprs, q)
    assert "cos((q(0) + q(1)))" in str(out[0]) and "sin" not in str(out[0])
    assert "cos((q(0) - q(1)))" in str(out[1]) and "sin" not in str(out[1])
    assert "q(0) + q(1)" not in str(out[2]) and "q(0) - q(1)" not in str(out[2])
    assert "sin((q(0) + q(1)))" in str(out[3])
    for x, y in zip(exprs, out):
        for q0, q1 in ((0.3, -1.2), (2.0, 0.7)):
            env = {q[0]: q0, q[1]: q1}
            assert y.Evaluate(env) == pytest.approx(x.Evaluate(env), rel=1e-14, abs=1e-15)
