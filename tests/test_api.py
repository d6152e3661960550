"""The Python API is Drake's own path: the station's default context is the configured run, and
``Simulator`` + ``ApplySimulatorConfig`` on it reproduce the command line's run."""

import os
import re
import warnings

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from teleop_drake.arm import set_masses
from teleop_drake.cli import main
from teleop_drake.config import dump_config, load_config, simulator_fields
from teleop_drake.integrator import choose_integrator
from teleop_drake.station import logged_arrays, make_teleop_station, set_initial_conditions

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_default_context_holds_the_initial_state_and_the_drawn_masses():
    config = load_config("scenario2")
    diagram, station = make_teleop_station(config)
    context = diagram.CreateDefaultContext()
    for side, q in (("local", config.initial.q_l), ("remote", config.initial.q_r)):
        plant = station.plants[side]
        plant_context = plant.GetMyContextFromRoot(context)
        np.testing.assert_array_equal(plant.GetPositions(plant_context), q)
        masses = [b.get_mass(plant_context) for b in (plant.GetBodyByName("link1"), plant.GetBodyByName("link2"))]
        np.testing.assert_allclose(masses, station.true_masses[side], rtol=1e-15)


def test_default_dynamics_equal_drakes_setmass_on_the_nominal_plant():
    """Independent truth: the nominal plant with RigidBody.SetMass in its context (Drake's own
    parameter path) has the same mass matrix and gravity as the station's default context."""
    config = load_config("scenario2")
    diagram, station = make_teleop_station(config)
    context = diagram.CreateDefaultContext()
    nominal = station.nominal_plant
    q = np.array([0.7, -1.1])
    for side in ("local", "remote"):
        plant = station.plants[side]
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositions(plant_context, q)
        reference = nominal.CreateDefaultContext()
        set_masses(nominal, reference, station.true_masses[side])
        nominal.SetPositions(reference, q)
        np.testing.assert_allclose(plant.CalcMassMatrix(plant_context), nominal.CalcMassMatrix(reference),
                                   rtol=1e-14, atol=1e-18)
        np.testing.assert_allclose(plant.CalcGravityGeneralizedForces(plant_context),
                                   nominal.CalcGravityGeneralizedForces(reference), rtol=1e-14, atol=1e-18)


def test_drawn_masses_are_not_the_nominal_ones():
    """The masses check above would hold trivially if nothing were drawn."""
    config = load_config("scenario2")
    _, station = make_teleop_station(config)
    assert not np.allclose(station.true_masses["remote"], station.nominal_masses)


def test_loaded_config_is_a_valid_drake_simulator_config_once_built():
    config = load_config("scenario2")
    diagram, station = make_teleop_station(config)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(config.simulation.simulator, simulator)   # raised "Unknown integration scheme: auto"
    assert config.simulation.simulator.integration_scheme == "radau3"


def test_scheme_reason_names_the_choice():
    config = load_config("scenario2")
    make_teleop_station(config)
    assert "radau3" in config.simulation.scheme_reason


def test_non_stiff_loop_resolves_to_the_explicit_scheme():
    """pd gains give no large damping through M⁻¹: the same rule picks runge_kutta3, as the
    command line's choose_integrator does on an unresolved copy."""
    config = load_config("scenario2")
    config.controller = "pd"
    unresolved = load_config("scenario2")
    unresolved.controller = "pd"
    _, station = make_teleop_station(config)
    assert choose_integrator(unresolved, station) == "runge_kutta3"
    assert config.simulation.simulator.integration_scheme == "runge_kutta3"


def test_an_explicit_scheme_is_kept():
    config = load_config("scenario2")
    config.simulation.simulator.integration_scheme = "runge_kutta5"
    make_teleop_station(config)
    assert config.simulation.simulator.integration_scheme == "runge_kutta5"


def test_dump_config_round_trips_after_the_build(tmp_path):
    config = load_config("scenario2")
    make_teleop_station(config)
    path = tmp_path / "config.yaml"
    path.write_text(dump_config(config))
    again = load_config(str(path))
    assert simulator_fields(again.simulation.simulator) == simulator_fields(config.simulation.simulator)
    assert dump_config(again) == dump_config(config)


def test_nonzero_initial_velocity_is_not_silently_dropped():
    """A MultibodyPlant has no default velocities: the build warns, set_initial_conditions writes them."""
    config = load_config("scenario2")
    config.initial.v_r = [0.3, 0.0]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        diagram, station = make_teleop_station(config)
    assert any("initial.v_l/v_r" in str(w.message) for w in caught)
    context = diagram.CreateDefaultContext()
    set_initial_conditions(diagram, context, station, config)
    remote = station.plants["remote"]
    np.testing.assert_array_equal(remote.GetVelocities(remote.GetMyContextFromRoot(context)), [0.3, 0.0])


def _drake_run(config):
    diagram, station = make_teleop_station(config)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(config.simulation.simulator, simulator)
    simulator.AdvanceTo(config.simulation.duration)
    return logged_arrays(station, simulator.get_context())


def test_drake_simulator_reproduces_the_cli_run(tmp_path):
    """``simulate --scenario scenario2 --duration 20`` and Drake's own path (default context,
    ApplySimulatorConfig, one AdvanceTo) end within 1e-5 rad of each other on every joint (the
    accuracy contract: ``simulate`` also refreshes the implicit integrator's Newton matrices,
    teleop_drake/refresh.py, so their steps differ; measured 4.1e-6 rad)."""
    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "scenario2", "--duration", "20", "--out", str(out), "--quiet"]) == 0
    cli = np.load(out / "trajectory.npz")
    config = load_config("scenario2")
    config.simulation.duration = 20.0
    api = _drake_run(config)
    assert api["t"][-1] == pytest.approx(cli["t"][-1], abs=1e-12)
    error = max(np.max(np.abs(api[k][-1] - cli[k][-1])) for k in ("q_l", "q_r"))
    assert error < 1e-5, error


def test_make_simulator_reproduces_the_cli_run_to_the_bit(tmp_path):
    """The documented helper (Drake's Simulator with the CLI's monitor set by ``Simulator.set_monitor``)
    takes the same steps as ``simulate --scenario scenario2 --duration 20``: every logged sample equal."""
    from teleop_drake.simulate import make_simulator

    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "scenario2", "--duration", "20", "--out", str(out), "--quiet"]) == 0
    cli = np.load(out / "trajectory.npz")
    config = load_config("scenario2")
    config.simulation.duration = 20.0
    run = make_simulator(config)
    run.simulator.AdvanceTo(config.simulation.duration)
    api = logged_arrays(run.station, run.simulator.get_context())
    assert run.failure["status"] == "complete"
    for key in ("t", "q_l", "q_r", "v_l", "v_r", "tau_l", "tau_r"):
        np.testing.assert_array_equal(api[key], cli[key], err_msg=key)


def _readme_example() -> str:
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert blocks, "README's Python API section has no python block"
    return blocks[0]


def test_readme_python_api_example_runs_the_configured_run():
    namespace = {}
    exec(compile(_readme_example(), "README.md (Python API)", "exec"), namespace)
    log = namespace["log"]
    np.testing.assert_array_equal(log["q_r"][0], [0.1, 0.1])   # scenario 2's start, not the plant's zero
    assert log["t"][-1] == pytest.approx(namespace["config"].simulation.duration)
