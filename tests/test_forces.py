"""Interaction forces: sign convention (eqs. (11)–(14)), profiles, payload through the Jacobian."""

import numpy as np
import pytest

import closed_form as cf
from teleop_drake.arm import make_arm_plant
from teleop_drake.errors import ConfigError
from teleop_drake.forces import GRAVITY, ForceConfig, PayloadConfig, interaction_force

N = 2


def force_along(system, t, q, v):
    context = system.CreateDefaultContext()
    port = system.GetInputPort("state")
    out = []
    for ti, qi, vi in zip(t, q, v):
        context.SetTime(ti)
        port.FixValue(context, np.concatenate([qi, vi]))
        out.append(system.GetOutputPort("force").Eval(context).copy())
    return np.array(out)


def trajectory():
    t = np.linspace(0, 10, 20001)
    q = np.column_stack([0.7 * np.sin(1.3 * t) + 0.2, 0.4 * np.cos(2.1 * t)])
    v = np.column_stack([0.91 * np.cos(1.3 * t), -0.84 * np.sin(2.1 * t)])
    return t, q, v


def energy(t, v, tau, sign):
    """E(t) − κ = ∓∫ q̇ᵀ τ dσ (eq. (11) for the human, sign −1; eq. (12) for the environment, sign +1)."""
    power = sign * np.sum(v * tau, axis=1)
    return np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(t))])


@pytest.mark.parametrize("side,sign", [("human", -1.0), ("environment", +1.0)])
def test_passive_spring_damper_satisfies_eqs_11_12(side, sign):
    """With τ0 = 0, S, D > 0: E(t) = ∓∫q̇ᵀτ + κ >= 0 with κ = ½ q(0)ᵀ S q(0), and equals the closed-form
    energy balance ½ qᵀSq − ½ q0ᵀSq0 + ∫ q̇ᵀ D q̇."""
    S, D = np.diag([2.0, 1.0]), np.diag([0.5, 0.3])
    system = interaction_force(N, ForceConfig(stiffness=[2.0, 1.0], damping=[0.5, 0.3]), side)
    t, q, v = trajectory()
    tau = force_along(system, t, q, v)
    E = energy(t, v, tau, sign) + 0.5 * q[0] @ S @ q[0]
    assert E.min() >= -1e-6
    dissipated = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * (np.einsum("ij,jk,ik->i", v, D, v)[1:]
                                                                          + np.einsum("ij,jk,ik->i", v, D, v)[:-1]))])
    balance = 0.5 * np.einsum("ij,jk,ik->i", q, S, q) + dissipated
    np.testing.assert_allclose(E, balance, atol=1e-6)


def test_active_forces_inject_energy():
    """Remark 4's active forces (signs flipped) violate eq. (11): E goes negative."""
    system = interaction_force(N, ForceConfig(stiffness=[2.0], damping=[0.5], active=True), "human")
    t, q, v = trajectory()
    E = energy(t, v, force_along(system, t, q, v), -1.0) + 0.5 * q[0] @ (2 * np.eye(2)) @ q[0]
    assert E.min() < -0.1


def test_constant_force_profile_is_piecewise_linear():
    cfg = ForceConfig(times=[0, 1, 3], values=[[0, 0], [0.2, -0.1], [0.2, 0.3]])
    system = interaction_force(N, cfg, "human")
    tau = force_along(system, [-1, 0.5, 2.0, 5.0], np.zeros((4, 2)), np.zeros((4, 2)))
    np.testing.assert_allclose(tau, [[0, 0], [0.1, -0.05], [0.2, 0.1], [0.2, 0.3]], atol=1e-15)


def test_payload_torque_is_gravity_through_the_tip_jacobian():
    """τ_e = m g ∂z_tip/∂q while the payload hangs, 0 before and after (Section 4.2, 80 g)."""
    plant = make_arm_plant()
    payload = PayloadConfig(enabled=True, mass=0.08, t_on=60, t_off=140)
    system = interaction_force(N, ForceConfig(), "environment", payload, plant, "tip")
    q = np.array([[0.3, 0.4]] * 3)
    tau = force_along(system, [59.0, 61.0, 141.0], q, np.zeros((3, 2)))
    np.testing.assert_allclose(tau[1], 0.08 * GRAVITY * cf.tip_jacobian_z(q[1], 0.2, 0.18), atol=1e-12)
    np.testing.assert_array_equal(tau[0], 0)
    np.testing.assert_array_equal(tau[2], 0)


@pytest.mark.parametrize("side,sign", [("human", -1.0), ("environment", +1.0)])
def test_force_and_its_reaction_match_eqs_13_14(side, sign):
    """The one-system force equals eq. (13)/(14) written out (τ0 by profile_values, S, D full),
    and ``negate`` gives exactly its negative (the −τ_e of eq. (2)); tolerance 1e-15."""
    from teleop_drake.forces import profile_values

    cfg = ForceConfig(times=[0, 1, 3], values=[[0, 0], [0.2, -0.1], [0.2, 0.3]],
                      stiffness=[2.0, 0.3, -0.1, 1.0], damping=[0.5, 0.0, 0.1, 0.3])
    S, D = np.array([[2.0, 0.3], [-0.1, 1.0]]), np.array([[0.5, 0.0], [0.1, 0.3]])
    t, q, v = trajectory()
    t, q, v = t[::500] - 1.0, q[::500], v[::500]          # also before and after the table
    expected = profile_values(cfg.times, cfg.values, t) + sign * (q @ S.T + v @ D.T)
    tau = force_along(interaction_force(N, cfg, side), t, q, v)
    np.testing.assert_allclose(tau, expected, atol=1e-15)
    np.testing.assert_array_equal(force_along(interaction_force(N, cfg, side, negate=True), t, q, v), -tau)


def test_payload_reaction_is_the_negated_payload_force():
    plant = make_arm_plant()
    payload = PayloadConfig(enabled=True, mass=0.08, t_on=0.5, t_off=2.0)
    cfg = ForceConfig(stiffness=[1.0], damping=[0.5])
    t, q, v = [0.2, 1.0, 3.0], np.array([[0.3, 0.4]] * 3), np.array([[0.1, -0.2]] * 3)
    tau = force_along(interaction_force(N, cfg, "environment", payload, plant, "tip"), t, q, v)
    minus = force_along(interaction_force(N, cfg, "environment", payload, plant, "tip", negate=True), t, q, v)
    np.testing.assert_array_equal(minus, -tau)
    np.testing.assert_allclose(tau[1], q[1] + 0.5 * v[1] + 0.08 * GRAVITY * cf.tip_jacobian_z(q[1], 0.2, 0.18),
                               atol=1e-12)


@pytest.mark.parametrize("cfg,field", [
    (ForceConfig(times=[0, 1], values=[[0, 0]]), "human.values"),
    (ForceConfig(times=[1, 0], values=[[0, 0], [0, 0]]), "human.times"),
    (ForceConfig(values=[[0, 0, 0]]), "human.values[0]"),
    (ForceConfig(stiffness=[1, 2, 3]), "human.stiffness"),
])
def test_bad_force_config_names_the_field(cfg, field):
    with pytest.raises(ConfigError) as info:
        cfg.validate(N, "human")
    assert info.value.field == field


# ---- the operator's hand and a physical contact environment ----

from teleop_drake.config import load_config  # noqa: E402
from pydrake.multibody.tree import JacobianWrtVariable  # noqa: E402
from teleop_drake.forces import ContactConfig, hand_force  # noqa: E402
from teleop_drake.station import make_teleop_station  # noqa: E402


def test_hand_is_a_spring_damper_towards_the_target():
    """τ_h = S_l (q* − q) − D_l q̇ (eq. (13) with τ_h0 = S_l q*), full matrices included."""
    cfg = ForceConfig(stiffness=[2.0, 0.5, 0.5, 3.0], damping=[0.1, 0.2])
    system = hand_force(N, cfg)
    context = system.CreateDefaultContext()
    q, v, target = np.array([0.3, -0.2]), np.array([1.0, -2.0]), np.array([-1.0, 0.4])
    system.GetInputPort("state").FixValue(context, np.concatenate([q, v]))
    system.GetInputPort("target").FixValue(context, target)
    S = np.array([[2.0, 0.5], [0.5, 3.0]])
    np.testing.assert_allclose(system.GetOutputPort("force").Eval(context),
                               S @ (target - q) - np.diag([0.1, 0.2]) @ v, atol=1e-14)


def test_wall_tau_e_is_the_plant_contact_torque():
    """The remote tip pressed δ = 1 mm into the table, at rest: the table pushes the tip up with
    k δ (k the series stiffness of tip and table, 1/k = 1/k_tip + 1/k_table); the arm feels −τ_e
    (eq. (2)), so τ_e = −J_vᵀ [0, 0, k δ]."""
    config = load_config("wall")
    diagram, systems = make_teleop_station(config)
    context = diagram.CreateDefaultContext()
    remote = systems.plants["remote"]
    rc = remote.GetMyMutableContextFromRoot(context)
    top, radius, depth = config.environment.contact.top, 0.02, 0.001
    # q2 = 0: the tip sphere's centre at z = 0.38 sin q1; press it `depth` below touching
    q1 = np.arcsin((top + radius - depth) / (config.arm.l1 + config.arm.l2))
    remote.SetPositions(rc, [q1, 0.0])
    remote.SetVelocities(rc, [0.0, 0.0])
    tau_e = diagram.GetSubsystemByName("environment_total").get_output_port().Eval(
        diagram.GetSubsystemByName("environment_total").GetMyContextFromRoot(context))
    k_tip = 2e4  # the tip's drake:point_contact_stiffness in models/two_link_arm.sdf
    k = 1.0 / (1.0 / k_tip + 1.0 / config.environment.contact.stiffness)
    world = remote.world_frame()
    J = remote.CalcJacobianTranslationalVelocity(rc, JacobianWrtVariable.kV, remote.GetFrameByName("tip"),
                                                 np.zeros(3), world, world)
    np.testing.assert_allclose(tau_e, -J.T @ np.array([0.0, 0.0, k * depth]), rtol=1e-6)
    monitor = diagram.GetSubsystemByName("contact_monitor")
    force, measured = monitor.get_output_port().Eval(monitor.GetMyContextFromRoot(context))
    assert measured == pytest.approx(depth, rel=1e-9)
    assert force == pytest.approx(k * depth, rel=1e-6)


def test_wall_touches_only_the_remote_arm():
    diagram, systems = make_teleop_station(load_config("wall"))
    assert systems.plants["local"].geometry_source_is_registered() is False
    assert systems.plants["remote"].geometry_source_is_registered() is True


@pytest.mark.parametrize("contact,field", [
    (ContactConfig(enabled=True, size=[0.8, 0.3]), "environment.contact.size"),
    (ContactConfig(enabled=True, stiffness=0.0), "environment.contact.stiffness"),
    (ContactConfig(enabled=True, friction=-0.1), "environment.contact.friction"),
    (ContactConfig(enabled=True, top=float("nan")), "environment.contact.top"),
])
def test_bad_contact_config_names_the_field(contact, field):
    with pytest.raises(ConfigError) as info:
        ForceConfig(contact=contact).validate(N, "environment")
    assert info.value.field == field


def test_contact_belongs_to_the_environment():
    with pytest.raises(ConfigError) as info:
        ForceConfig(contact=ContactConfig(enabled=True)).validate(N, "human")
    assert info.value.field == "human.contact"


@pytest.mark.parametrize("side,negate", [("human", False), ("environment", False), ("environment", True)])
def test_bare_force_law_is_the_wrapped_force_to_the_bit(side, negate):
    """The station's derivative-path force (force_law, one TrajectoryAffineSystem, ports 0) gives
    exactly what interaction_force's Diagram (ports ``state``, ``force``) gives, before, on and after
    the τ0 table."""
    from teleop_drake.forces import force_law

    cfg = ForceConfig(times=[0, 1, 3], values=[[0, 0], [0.2, -0.1], [0.2, 0.3]],
                      stiffness=[2.0, 0.3, -0.1, 1.0], damping=[0.5, 0.0, 0.1, 0.3], active=(side == "human"))
    bare = force_law(N, cfg, side, negate)
    context = bare.CreateDefaultContext()
    t, q, v = trajectory()
    t, q, v = t[::500] - 1.0, q[::500], v[::500]
    out = []
    for ti, qi, vi in zip(t, q, v):
        context.SetTime(ti)
        bare.get_input_port(0).FixValue(context, np.concatenate([qi, vi]))
        out.append(bare.get_output_port(0).Eval(context).copy())
    np.testing.assert_array_equal(np.array(out), force_along(interaction_force(N, cfg, side, negate=negate), t, q, v))
