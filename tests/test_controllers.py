"""Controllers against eqs. (27) and (52) computed by hand with the closed-form arm."""

import numpy as np
import pytest

import closed_form as cf
from teleop_drake.arm import make_arm_plant
from teleop_drake.controllers.ida_pbc import IdaPbcController
from teleop_drake.controllers.pd import PdController
from teleop_drake.nominal import NominalModel

TABLE_I = dict(m1=0.11, m2=0.14, l1=0.2, l2=0.18)
GAINS = {"position": np.diag([-1.0, -2.0]), "damping": np.array([[-12.0, 1.0], [0.5, -14.0]]),
         "coupling": -1.5 * np.eye(2), "integral": np.diag([-0.01, -0.03])}


@pytest.fixture(scope="module")
def nominal():
    return NominalModel(make_arm_plant())


def _context(system, x, delayed, z=None):
    context = system.CreateDefaultContext()
    system.GetInputPort("state").FixValue(context, x)
    system.GetInputPort("delayed_position").FixValue(context, delayed)
    if z is not None:
        context.SetContinuousState(z)
    return context


def test_ida_pbc_torque_equals_eq_27_by_hand(nominal):
    """τ* = ḡ − C̄ᵀ q̇ + f21 q + f22 M̄ q̇ + f23 e + f24 ∫e with closed-form M̄, C̄ (Christoffel), ḡ."""
    ctrl = IdaPbcController(nominal, GAINS)
    rng = np.random.default_rng(2)
    for _ in range(20):
        q, v, qd, z = (rng.uniform(-2, 2, 2) for _ in range(4))
        context = _context(ctrl, np.concatenate([q, v]), qd, z)
        e = q - qd
        M, C, g = cf.mass_matrix(q, **TABLE_I), cf.coriolis_christoffel(q, v, **TABLE_I), cf.gravity(q, **TABLE_I)
        expected = (g - C.T @ v + GAINS["position"] @ q + GAINS["damping"] @ M @ v
                    + GAINS["coupling"] @ e + GAINS["integral"] @ z)
        np.testing.assert_allclose(ctrl.GetOutputPort("torque").Eval(context), expected, atol=1e-12)
        np.testing.assert_allclose(ctrl.GetOutputPort("error").Eval(context), e, atol=1e-15)


def test_integral_state_derivative_is_the_error(nominal):
    """d/dt ∫e = e = q − q_other(t − T)."""
    ctrl = IdaPbcController(nominal, GAINS)
    context = _context(ctrl, [0.3, -0.2, 1.0, 2.0], [0.1, 0.4], [0.5, 0.5])
    derivatives = ctrl.AllocateTimeDerivatives()
    ctrl.CalcTimeDerivatives(context, derivatives)
    np.testing.assert_allclose(derivatives.CopyToVector(), [0.2, -0.6])


def test_pd_torque_equals_eq_52_by_hand(nominal):
    """τ* = ḡ + C̄ q̇ − k_p (q − q_r(t − T_r)) − k_d q̇ with k_p = 1.5 I, k_d = 0.5 I."""
    ctrl = PdController(nominal, 1.5 * np.eye(2), 0.5 * np.eye(2))
    q, v, qd = np.array([0.5, 1.0]), np.array([-0.4, 0.9]), np.array([0.2, 0.1])
    context = _context(ctrl, np.concatenate([q, v]), qd)
    expected = (cf.gravity(q, **TABLE_I) + cf.coriolis_christoffel(q, v, **TABLE_I) @ v
                - 1.5 * (q - qd) - 0.5 * v)
    np.testing.assert_allclose(ctrl.GetOutputPort("torque").Eval(context), expected, atol=1e-12)


def test_controllers_are_scalar_convertible_and_their_gradients_are_the_gains(nominal):
    """Both Systems convert to AutoDiffXd and Expression (C++ systems, no Python law); the AutoDiff
    derivative of τ* with respect to the delayed position is −f23 for eq. (27) and +k_p for eq. (52)."""
    from pydrake.autodiffutils import InitializeAutoDiff, ExtractGradient
    kp = np.array([[1.5, 0.2], [0.0, 1.1]])
    for system, expected in ((IdaPbcController(nominal, GAINS), -GAINS["coupling"]),
                             (PdController(nominal, kp, 0.5 * np.eye(2)), kp)):
        ad = system.ToAutoDiffXd()
        system.ToSymbolic()
        context = ad.CreateDefaultContext()
        ad.GetInputPort("state").FixValue(context, InitializeAutoDiff(np.zeros(4), np.zeros((4, 2))).ravel())
        ad.GetInputPort("delayed_position").FixValue(context, InitializeAutoDiff(np.array([0.3, -0.2])).ravel())
        tau = ad.GetOutputPort("torque").Eval(context)
        np.testing.assert_allclose(ExtractGradient(tau), expected, atol=1e-14)


def test_three_link_controller_equals_the_law_with_polarized_terms():
    """Any arm: the 3-link URDF's IDA-PBC System equals eq. (27) evaluated with the polarization
    path's M̄, C̄, ḡ (NominalModel.terms) to 1e-12."""
    from teleop_drake.arm import ArmConfig
    from teleop_drake.controllers.ida_pbc import ida_pbc_torque
    model = NominalModel(make_arm_plant(ArmConfig(model_file="teleop_drake/models/three_link_arm.urdf")))
    n = model.n
    gains = {"position": -np.eye(n), "damping": -20 * np.eye(n) + 0.5, "coupling": -0.7 * np.eye(n),
             "integral": -0.1 * np.eye(n)}
    ctrl = IdaPbcController(model, gains)
    rng = np.random.default_rng(8)
    for _ in range(10):
        q, v, qd, z = (rng.uniform(-2, 2, n) for _ in range(4))
        context = _context(ctrl, np.concatenate([q, v]), qd, z)
        M, C, g = model.terms(q, v)
        np.testing.assert_allclose(ctrl.GetOutputPort("torque").Eval(context),
                                   ida_pbc_torque(q, v, q - qd, z, M, C, g, gains), atol=1e-12)


def test_controller_prototypes_are_independent_clones_keyed_by_the_gains(nominal):
    """Building a controller again gives a new System (a Clone of the model's prototype) with the same
    torque to the bit; other gains give another law, not the cached one."""
    first, second = IdaPbcController(nominal, GAINS), IdaPbcController(nominal, GAINS)
    assert first is not second
    other = IdaPbcController(nominal, {**GAINS, "coupling": -2.5 * np.eye(2)})
    x, delayed, z = [0.3, -0.2, 1.0, 2.0], [0.1, 0.4], [0.5, -0.5]
    torques = [c.GetOutputPort("torque").Eval(_context(c, x, delayed, z)) for c in (first, second, other)]
    np.testing.assert_array_equal(torques[0], torques[1])
    np.testing.assert_allclose(torques[2] - torques[0], -1.0 * (np.array(x[:2]) - delayed), rtol=1e-12)
    pd_first, pd_other = PdController(nominal, 1.5 * np.eye(2), 0.5 * np.eye(2)), PdController(nominal, np.eye(2), 0.5 * np.eye(2))
    e = np.array(x[:2]) - delayed
    difference = (pd_other.GetOutputPort("torque").Eval(_context(pd_other, x, delayed))
                  - pd_first.GetOutputPort("torque").Eval(_context(pd_first, x, delayed)))
    np.testing.assert_allclose(difference, 0.5 * e, rtol=1e-12)
