"""The controller registry: a controller added as one module (PD + gravity) reaches the station,
the command line, the hardware run and the study; its law matches the closed form."""

import numpy as np
import pytest

from teleop_drake import controllers
from teleop_drake.cli import build_parser
from teleop_drake.config import TeleopConfig
from teleop_drake.errors import ConfigError
from teleop_drake.nominal import NominalModel
from teleop_drake.arm import make_arm_plant
from teleop_drake.station import make_teleop_station


def test_every_module_of_the_package_is_registered():
    assert controllers.names()[:2] == ["ida-pbc", "pd"]
    assert "pd-gravity" in controllers.names()
    with pytest.raises(ConfigError, match="pd-gravity"):
        controllers.get("lqr")


def test_pd_gravity_law_is_gravity_minus_pd_on_the_delayed_error():
    """τ* = ḡ(q) − k_p (q − q_other(t − T)) − k_d q̇ against Drake's gravity at a random state."""
    config = TeleopConfig(controller="pd-gravity")
    config.params.pd_gravity.kp, config.params.pd_gravity.kd = [2.0, 3.0], [0.25]
    plant = make_arm_plant(config.arm)
    system = controllers.get("pd-gravity").make_system(config, NominalModel(plant), "local")
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(3)
    q, v, q_other = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2)
    system.GetInputPort("state").FixValue(context, np.concatenate([q, v]))
    system.GetInputPort("delayed_position").FixValue(context, q_other)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, q)
    g = -plant.CalcGravityGeneralizedForces(plant_context)
    expected = g - np.diag([2.0, 3.0]) @ (q - q_other) - 0.25 * v
    np.testing.assert_allclose(system.GetOutputPort("torque").Eval(context), expected, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(system.GetOutputPort("error").Eval(context), q - q_other, atol=1e-15)


def test_station_builds_every_registered_controller_with_the_same_ports():
    for name in controllers.names():
        diagram, station = make_teleop_station(TeleopConfig(controller=name))
        ports = {diagram.get_output_port(k).get_name() for k in range(diagram.num_output_ports())}
        assert {"local_state", "remote_state", "local_torque", "remote_torque",
                "forward_delay", "backward_delay"} <= ports, name


def test_cli_and_hardware_run_offer_every_registered_controller():
    parser = build_parser()
    for name in controllers.names():
        assert parser.parse_args(["simulate", "--controller", name]).controller == name
        args = parser.parse_args(["hardware", "run", "--local", "/dev/null", "--remote", "/dev/null",
                                  "--controller", name])
        assert args.controller == name


def test_bad_controller_parameters_name_the_field():
    config = TeleopConfig(controller="pd-gravity")
    config.params.pd_gravity.kd = [1.0, 2.0, 3.0]
    with pytest.raises(ConfigError) as info:
        make_teleop_station(config)
    assert info.value.field == "params.pd_gravity.kd"


def test_stability_says_when_the_certificate_does_not_cover_a_controller(tmp_path, capsys):
    from teleop_drake.cli import main

    path = tmp_path / "pdg.yaml"
    path.write_text("controller: pd-gravity\n")
    assert main(["stability", "check", "--config", str(path), "--method", "theorem1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "pd-gravity" in err[0]
    assert "IDA-PBC" in err[0]
