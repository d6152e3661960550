"""Replay and session read-outs: joint torques always, the tip force only away from a singularity
(at the straight arm a tip force read from joint torques is ill-conditioned)."""

import numpy as np
import pytest

from teleop_drake.arm import make_arm_plant
from teleop_drake.config import load_config
from teleop_drake.visualization import SINGULAR_RATIO, TeleopReadout, start_meshcat


@pytest.fixture(scope="module")
def readout():
    config = load_config("scenario2")
    plants = {side: make_arm_plant(config.arm) for side in ("local", "remote")}
    return TeleopReadout(start_meshcat(), plants, config.arm.tip_frame, 2)


def _sigma_ratio(readout, q):
    readout.regular("local", q)                   # sets the plant's positions
    s = np.linalg.svd(readout._jacobian("local"), compute_uv=False)
    return s[1] / s[0]


def test_the_tip_force_is_read_out_only_away_from_the_straight_arm(readout):
    straight, bent = np.array([0.3, 0.0]), np.array([0.3, 1.2])
    assert _sigma_ratio(readout, straight) < 1e-6                 # the straight arm: rank 1
    assert not readout.regular("local", straight)
    assert not readout.regular("local", np.array([0.3, 0.05]))    # near it
    assert _sigma_ratio(readout, bent) > SINGULAR_RATIO
    assert readout.regular("local", bent)
    # what it guards: near the straight arm a small torque reads as a large force
    _, f_near = readout.tip_force("local", np.array([0.3, 0.05]), [0.0, 0.1])
    _, f_bent = readout.tip_force("local", bent, [0.0, 0.1])
    assert np.linalg.norm(f_near) > 5 * np.linalg.norm(f_bent)


def test_joint_torques_are_read_out_by_name(readout):
    assert readout.torque_readouts("τ_h", [0.25, -1.5]) == {"τ_h joint 1 (N·m)": 0.25, "τ_h joint 2 (N·m)": -1.5}
