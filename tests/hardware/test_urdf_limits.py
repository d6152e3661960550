"""A simulated arm that exceeds its own model's effort / velocity limits is warned about (issue
item 5): the 4-link test arm's URDF says effort 1.0 / 0.5 N m and velocity 7.5 rad/s."""

import os
import warnings

import numpy as np
import pytest

from teleop_drake.arm import make_arm_plant
from teleop_drake.config import load_config
from teleop_drake.urdf_limits import joint_limits

DATA = os.path.join(os.path.dirname(__file__), "data")


def _scenario(tmp_path, q_r):
    path = tmp_path / "four.yaml"
    path.write_text(f"name: four\narm: {{model_file: {DATA}/four_link_arm.urdf}}\nsimulation: {{duration: 1.0}}\n"
                    f"initial: {{q_l: [0, 0, 0, 0], q_r: {q_r}, v_l: [0, 0, 0, 0], v_r: [0, 0, 0, 0]}}\n")
    return load_config(str(path))


def test_the_model_files_limits_are_read():
    limits = joint_limits(make_arm_plant(load_config("scenario2").arm))
    assert all(np.isinf(x["effort"]) for x in limits)              # the built-in arm states none
    from teleop_drake.arm import ArmConfig

    four = joint_limits(make_arm_plant(ArmConfig(model_file=f"{DATA}/four_link_arm.urdf")),
                        f"{DATA}/four_link_arm.urdf")
    assert [x["effort"] for x in four] == [1.0, 0.5, 0.5, 0.5]
    assert [x["velocity"] for x in four] == [7.5] * 4


def test_a_simulation_beyond_the_urdf_limits_warns(tmp_path):
    from teleop_drake.simulate import simulate

    config = _scenario(tmp_path, "[1.0, 1.0, 1.0, 1.0]")
    with pytest.warns(UserWarning, match="the arm model's own limits were exceeded") as record:
        result = simulate(config, progress=False)
    exceeded = result.metrics["urdf_limits"]["exceeded"]
    assert exceeded and {e["kind"] for e in exceeded} >= {"effort"}
    for e in exceeded:
        side = "tau_l" if e["side"] == "local" else "tau_r"
        j = int(e["joint"][-1]) - 1
        values = getattr(result, side) if e["kind"] == "effort" else getattr(result, "v_" + side[-1])
        assert e["max"] == pytest.approx(np.abs(values[:, j]).max()) and e["max"] > e["limit"]
    assert len([w for w in record if "own limits" in str(w.message)]) == 1

    calm = _scenario(tmp_path, "[0, 0, 0, 0]")
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        assert simulate(calm, progress=False).metrics["urdf_limits"]["exceeded"] == []
