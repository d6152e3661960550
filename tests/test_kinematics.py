"""Tip kinematics: Drake's forward kinematics and inverse kinematics against the planar closed form."""

import numpy as np
import pytest

from teleop_drake.arm import ArmConfig, make_arm_plant
from teleop_drake.config import load_config
from teleop_drake.kinematics import TipSolver, scripted_target, tip_positions

L1, L2 = 0.2, 0.18
RANGE = (np.full(2, -np.pi), np.full(2, np.pi))


def closed_form(q):
    q = np.atleast_2d(q)
    return np.column_stack([L1 * np.cos(q[:, 0]) + L2 * np.cos(q[:, 0] + q[:, 1]),
                            L1 * np.sin(q[:, 0]) + L2 * np.sin(q[:, 0] + q[:, 1])])


def test_forward_kinematics_is_the_planar_closed_form():
    q = np.random.default_rng(3).uniform(-np.pi, np.pi, size=(50, 2))
    p = tip_positions(make_arm_plant(), "tip", q)
    np.testing.assert_allclose(p[:, [0, 2]], closed_form(q), atol=1e-12)
    np.testing.assert_array_equal(p[:, 1], 0.0)


@pytest.mark.parametrize("target", [(0.3, -0.1), (0.2, -0.25), (0.05, 0.3), (-0.25, 0.1)])
def test_inverse_kinematics_reaches_a_reachable_target(target):
    solver = TipSolver(ArmConfig(), *RANGE, [0.0, 0.0])
    q = solver.solve(target)
    assert np.linalg.norm(closed_form(q)[0] - target) < 1e-4


def test_an_unreachable_target_gives_the_nearest_reachable_tip():
    """Beyond the reach l1 + l2 the nearest tip is the stretched arm pointing at the target."""
    solver = TipSolver(ArmConfig(), *RANGE, [0.3, -0.5])
    target = np.array([0.4, 0.3])
    tip = closed_form(solver.solve(target))[0]
    np.testing.assert_allclose(tip, target / np.linalg.norm(target) * (L1 + L2), atol=1e-3)


def test_a_stream_of_targets_gives_a_continuous_joint_path():
    """Away from the stretched (singular) pose, 2.6 mm tip steps move the joints a little each: the
    warm start keeps one elbow branch (a flip would jump the elbow by ≈ 2 |q2|)."""
    solver = TipSolver(ArmConfig(), *RANGE, [0.2, -1.2])
    path = np.array([solver.solve((0.3 - 0.1 * s, -0.1 - 0.15 * s)) for s in np.linspace(0, 1, 70)])
    assert np.max(np.abs(np.diff(path, axis=0))) < 0.05
    assert np.all(path[:, 1] < 0)                        # one branch throughout


def test_scripted_hand_spring_target_is_s_inverse_tau0():
    """Scenario wall: τ_h0 = [−2.4, 0] N·m with S_l = 2 from 3 to 12 s, so q* = [−1.2, 0]; none in scenario 2."""
    target = scripted_target(load_config("wall"), [0.0, 5.0, 20.0])
    np.testing.assert_allclose(target, [[0.0, 0.0], [-1.2, 0.0], [0.0, 0.0]], atol=1e-12)
    assert scripted_target(load_config("scenario2"), [0.0, 5.0]) is None


def test_simulate_writes_the_tips_and_the_scripted_target(tmp_path):
    from teleop_drake.cli import main

    out = tmp_path / "wall"
    assert main(["simulate", "--scenario", "wall", "--duration", "3", "--quiet", "--out", str(out)]) == 0
    data = np.load(out / "trajectory.npz")
    np.testing.assert_allclose(data["tip_r"][:, [0, 2]], closed_form(data["q_r"]), atol=1e-12)
    np.testing.assert_allclose(data["q_target"][:, 0], np.interp(data["t"], [0, 2, 3], [0, 0, -1.2]), atol=1e-12)
