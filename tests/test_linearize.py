"""The stability toolchain's hand-written linear model against Drake's own linearization of the Diagram.

The delay-free closed loop — both arm plants and both IDA-PBC controllers (eqs. (27)–(28)), the
delayed positions q_r(t − T_r), q_l(t − T_l) exported as one input port — is linearized by Drake's
``Linearize`` (AutoDiffXd through the MultibodyPlants and the SymbolicVectorSystem controllers) at
an equilibrium with the nominal masses.  In the coordinates X = [q_l, ∫e_l, p_l, q_r, ∫e_r, p_r]
(p = M(q0) q̇) its A must equal A0 of :func:`teleop_drake.stability.model.full_dde`, and its B the
columns of A_Tr and A_Tl that multiply the delayed positions (eqs. (38)–(39)).
"""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder, OutputPortSelection
from pydrake.systems.primitives import Demultiplexer, Linearize

from teleop_drake.arm import ArmConfig, make_arm_plant
from teleop_drake.controllers.ida_pbc import IdaPbcController
from teleop_drake.nominal import NominalModel
from teleop_drake.stability.model import LoopGains, full_dde

GAINS = LoopGains(local=(-1.0, -50.0, -0.5, -0.3), remote=(-3.0, -200.0, -0.1, -0.2))
SIDES = ("local", "remote")


def delay_free_loop(arm: ArmConfig, gains: LoopGains):
    """Plants + controllers; input ``delayed`` = [q_r(t − T_r) (to the local law); q_l(t − T_l) (remote)]."""
    nominal = NominalModel(make_arm_plant(arm))
    n = nominal.n
    builder = DiagramBuilder()
    split = builder.AddNamedSystem("delayed", Demultiplexer([n, n]))
    builder.ExportInput(split.get_input_port(0), "delayed")
    systems = {}
    for k, side in enumerate(SIDES):
        f = getattr(gains, side)
        matrices = {name: value * np.eye(n) for name, value in zip(("position", "damping", "coupling", "integral"), f)}
        plant = builder.AddNamedSystem(f"{side}_arm", make_arm_plant(arm))
        controller = builder.AddNamedSystem(f"{side}_controller", IdaPbcController(nominal, matrices))
        builder.Connect(plant.get_state_output_port(), controller.GetInputPort("state"))
        builder.Connect(controller.GetOutputPort("torque"), plant.get_actuation_input_port())
        builder.Connect(split.get_output_port(k), controller.GetInputPort("delayed_position"))
        systems[side] = (plant, controller)
    return builder.Build(), systems, nominal


def state_offsets(diagram, subsystem, size):
    """Indices of a subsystem's continuous state inside the diagram's continuous state vector."""
    context = diagram.CreateDefaultContext()
    context.SetContinuousState(np.zeros(context.num_continuous_states()))
    sub = subsystem.GetMyMutableContextFromRoot(context)
    sub.SetContinuousState(np.arange(1.0, size + 1.0))
    x = context.get_continuous_state_vector().CopyToVector()
    return [int(np.flatnonzero(x == k + 1.0)[0]) for k in range(size)]


def paper_coordinates(diagram, systems, M, n):
    """T with X = T x: rows pick q, ∫e and p = M(q0) q̇ of each side out of Drake's state x."""
    T = np.zeros((6 * n, diagram.CreateDefaultContext().num_continuous_states()))
    for k, side in enumerate(SIDES):
        plant, controller = systems[side]
        arm_idx = state_offsets(diagram, plant, 2 * n)
        z_idx = state_offsets(diagram, controller.GetSubsystemByName("law"), n)
        base = 3 * n * k
        for i in range(n):
            T[base + i, arm_idx[i]] = 1.0
            T[base + n + i, z_idx[i]] = 1.0
            T[base + 2 * n + i, [arm_idx[n + j] for j in range(n)]] = M[i]
    return T


def linearize(diagram, context):
    """Drake's Linearize about the context, the ``delayed`` port as the input, no output."""
    return Linearize(diagram, context, input_port_index=diagram.GetInputPort("delayed").get_index(),
                     output_port_index=OutputPortSelection.kNoOutput, equilibrium_check_tolerance=1e-9)


@pytest.mark.parametrize("q0", [[0.3, -0.4], [1.1, 0.9]])
def test_drake_linearization_equals_the_hand_written_model(q0):
    """T A T⁻¹ = A0 and T B = [A_Tr(:, q_r), A_Tl(:, q_l)] of full_dde with θ = M(q0)⁻¹, to 1e-9
    (AutoDiff is exact; the tolerance covers rounding in M⁻¹ with entries up to ≈ 1670 s⁻¹·kg⁻¹m⁻²)."""
    arm = ArmConfig()
    diagram, systems, nominal = delay_free_loop(arm, GAINS)
    n = nominal.n
    q0 = np.asarray(q0)
    M = nominal.mass_matrix(q0)
    context = diagram.CreateDefaultContext()
    for side in SIDES:
        plant, controller = systems[side]
        f21, _, _, f24 = getattr(GAINS, side)
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q0)
        law = controller.GetSubsystemByName("law")
        law.GetMyMutableContextFromRoot(context).SetContinuousState(-f21 / f24 * q0)  # f21 q + f24 ∫e = 0
    diagram.GetInputPort("delayed").FixValue(context, np.concatenate([q0, q0]))  # e = 0
    linear = linearize(diagram, context)
    A, B = linear.A(), linear.B()
    T = paper_coordinates(diagram, systems, M, n)
    A0, A_Tl, A_Tr = full_dde(GAINS, np.linalg.inv(M), np.linalg.inv(M), n=n)
    np.testing.assert_allclose(T @ A @ np.linalg.inv(T), A0, atol=1e-9)
    # delayed q_r enters the local rows through A_Tr's q_r columns; delayed q_l the remote rows via A_Tl.
    np.testing.assert_allclose(T @ B[:, :n], A_Tr[:, 3 * n:4 * n], atol=1e-9)
    np.testing.assert_allclose(T @ B[:, n:], A_Tl[:, 0:n], atol=1e-9)


def test_linearization_sees_a_changed_gain():
    """The comparison is sharp: the model with f23 changed by 10 % differs from Drake's A by > 1e-3."""
    diagram, systems, nominal = delay_free_loop(ArmConfig(), GAINS)
    n = nominal.n
    q0 = np.zeros(n)  # an equilibrium: ḡ cancels gravity, e = 0, ∫e = 0
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("delayed").FixValue(context, np.zeros(2 * n))
    M = nominal.mass_matrix(q0)
    T = paper_coordinates(diagram, systems, M, n)
    drake_A = T @ linearize(diagram, context).A() @ np.linalg.inv(T)
    local = list(GAINS.local)
    local[2] *= 1.1
    wrong, _, _ = full_dde(LoopGains(tuple(local), GAINS.remote), np.linalg.inv(M), np.linalg.inv(M), n=n)
    right, _, _ = full_dde(GAINS, np.linalg.inv(M), np.linalg.inv(M), n=n)
    np.testing.assert_allclose(drake_A, right, atol=1e-9)
    assert np.abs(drake_A - wrong).max() > 1e-3
