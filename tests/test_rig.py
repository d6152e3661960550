"""Rig mode (teleop_drake/rig.py, docs/rig.md): the held controller is the law at the sample instants, the
sampled loop converges to the continuous one as the rate grows, the default context is the run, bad
``rig:`` values are one-line errors naming the field."""

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from teleop_drake.config import load_config, with_gains_loaded
from teleop_drake.errors import ConfigError
from teleop_drake.simulate import simulate
from teleop_drake.station import make_teleop_station, rig_metrics


def _rig_config(duration, **rig):
    config = with_gains_loaded(load_config("scenario2"))
    config.simulation.duration = duration
    config.rig.enabled = True
    for key, value in rig.items():
        setattr(config.rig, key, value)
    return config


def test_held_command_is_the_controllers_law_at_the_sample_instants_to_the_bit():
    """At each sample instant t_k the host takes the device's latest estimate and the command it holds
    until t_{k+1} is the continuous controller's output on that estimate at t_k, bit for bit; between
    samples the command does not move (zero-order hold)."""
    config = _rig_config(0.8)
    diagram, systems = make_teleop_station(config)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(config.simulation.simulator, simulator)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    checked = 0
    for k in (20, 101, 102, 103, 130, 150):      # before, at and after the release at 0.5005 s
        t_k = k / config.rig.rate
        simulator.AdvanceTo(t_k)                  # the updates at t_k are still to come
        expected = {}
        for side, path in systems.rig.items():
            probe = context.Clone()
            estimate = path.device.GetOutputPort("estimate").Eval(path.device.GetMyContextFromRoot(probe)).copy()
            path.host.GetMyMutableContextFromRoot(probe).SetDiscreteState(0, estimate)
            controller = systems.controllers[side]
            expected[side] = (estimate, controller.GetOutputPort("torque").Eval(
                controller.GetMyContextFromRoot(probe)).copy())
        simulator.AdvanceTo(t_k + 1e-4)           # before the next device loop (t_k + 0.5 ms)
        held = {side: _sent(path, context) for side, path in systems.rig.items()}
        simulator.AdvanceTo(t_k + 0.99 / config.rig.rate)
        for side, path in systems.rig.items():
            log = path.host.log()
            row = int(np.flatnonzero(np.isclose(log["t"], t_k, rtol=0, atol=1e-12))[0])
            assert np.array_equal(log["x"][row], expected[side][0])
            assert np.array_equal(log["raw"][row], expected[side][1])
            assert np.array_equal(_sent(path, context), held[side])
            checked += 1
    assert checked == 12


def _sent(path, root_context):
    host = path.host
    return host.GetOutputPort("sent").Eval(host.GetMyContextFromRoot(root_context)).copy()


def test_sampled_loop_converges_to_the_continuous_simulation_as_the_rate_grows():
    """With the true state at the samples, no motor, no safety layer, no hold: the error against the
    continuous ``simulate`` shrinks about in proportion to the period (250 Hz -> 1 kHz: more than 3x),
    and at 1 kHz it is below 5 mrad over the transient from q_r(0) = 0.1 rad."""
    duration = 0.4
    reference = simulate(_continuous(duration))
    errors = []
    for rate in (250.0, 1000.0):
        config = _rig_config(duration, rate=rate, device_rate=2 * rate, device_phase=0.25 / rate, estimator=False,
                             motor=False, safety=False, hold=0.0, friction=0.0)
        run = simulate(config)
        assert run.metrics["status"] == "complete"
        errors.append(max(np.max(np.abs(np.interp(run.t, reference.t, getattr(reference, name)[:, j])
                                        - getattr(run, name)[:, j]))
                          for name in ("q_l", "q_r") for j in range(2)))
    assert errors[1] < errors[0] / 3
    assert errors[1] < 5e-3


def _continuous(duration):
    config = load_config("scenario2")
    config.simulation.duration = duration
    return config


def test_default_context_is_the_configured_rig_run():
    """Drake's own Simulator + ApplySimulatorConfig on the built Diagram reproduce ``simulate``'s rig loop
    figures exactly (the primed estimator and the noise seed are in the default context)."""
    config = _rig_config(0.7)
    metrics = simulate(config).metrics["loop"]
    config = _rig_config(0.7)
    diagram, systems = make_teleop_station(config)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(config.simulation.simulator, simulator)
    simulator.AdvanceTo(0.7)
    assert rig_metrics(systems)["loop"] == metrics
    assert metrics["local"]["periods"] == 40          # 0.5 s ramp, 200 Hz, 0.7 s


def test_computation_delay_moves_the_command_to_t_k_plus_delay():
    """The command computed at t_k acts at t_k + computation_delay: just before it the previous one
    is still held, just after it the new one."""
    config = _rig_config(0.2, computation_delay=0.003)
    diagram, systems = make_teleop_station(config)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(config.simulation.simulator, simulator)
    context = simulator.get_mutable_context()
    host = systems.rig["remote"].host
    t_k = 0.1
    simulator.AdvanceTo(t_k + 0.0029)
    before = _sent(systems.rig["remote"], context)
    simulator.AdvanceTo(t_k + 0.0031)
    after = _sent(systems.rig["remote"], context)
    log = host.log()
    row = int(np.flatnonzero(np.isclose(log["t"], t_k, rtol=0, atol=1e-12))[0])
    assert np.array_equal(before, log["sent"][row - 1])
    assert np.array_equal(after, log["sent"][row])
    assert not np.array_equal(before, after)


@pytest.mark.parametrize("field, value, named", [
    ("rate", -5.0, "rig.rate"), ("computation_delay", 0.005, "rig.computation_delay"),
    ("device_phase", 0.01, "rig.device_phase"), ("tau_max", 0.0, "rig.tau_max"),
    ("ramp_s", 0.1, "rig.ramp_s"), ("noise_seed", -1, "rig.noise_seed")])
def test_bad_rig_values_are_one_line_errors_naming_the_field(field, value, named):
    config = load_config("scenario2")
    config.rig.enabled = True
    setattr(config.rig, field, value)
    with pytest.raises(ConfigError) as err:
        make_teleop_station(config)
    assert err.value.field == named and "\n" not in str(err.value)


def test_rig_options_need_rig_on_the_command_line():
    from teleop_drake.cli import main

    with pytest.raises(SystemExit):
        main(["simulate", "--rig", "--rig-rate", "abc"])
    assert main(["simulate", "--computation-delay", "0.001", "--dry-run"]) == 2


def test_gated_filter_takes_no_angle_from_an_accelerometer_reading_more_than_gravity():
    """ArmEstimator(accel_gate=0.15): a sample reading 3 g at the wrong angle leaves the angle to the
    gyro's integration (eq. (54) without its accelerometer term); without the gate it pulls the angle."""
    import math

    from teleop_drake.hardware.estimation import ACCEL_LSB_PER_G, ArmEstimator, Calibration

    cal = Calibration([0.0], [math.pi / 2])
    at_rest = [(0, ACCEL_LSB_PER_G, 0)]                   # gravity along chip y: theta = pi/2 - pi/2 = 0
    jolt = [(3 * ACCEL_LSB_PER_G, 0, 0)]                  # 3 g along chip x: q_a = pi/2
    out = {}
    for gate in (0.0, 0.15):
        est = ArmEstimator(1, 0.98, cal, accel_gate=gate)
        est.update(at_rest, 0)
        est.update(jolt, 2000)
        out[gate] = est.state()[0]
    assert out[0.15] == 0.0
    assert out[0.0] == pytest.approx(0.02 * math.pi / 2)


def test_simulate_rig_writes_the_loop_figures_and_the_control_periods(tmp_path):
    """``teleop-drake simulate --rig``: metrics.json's ``loop`` block and trajectory.npz's ``rig_*``
    arrays, one row per control period, the torques sent within tau_max."""
    import json

    from teleop_drake.cli import main

    out = tmp_path / "run"
    assert main(["simulate", "--rig", "--duration", "0.6", "--quiet", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    data = np.load(out / "trajectory.npz")
    assert metrics["loop"]["remote"]["periods"] == 20 and len(data["rig_t"]) == 120
    assert np.allclose(np.diff(data["rig_t"]), 0.005)
    assert np.max(np.abs(data["rig_sent_r"])) <= 1.0 < np.max(np.abs(data["rig_raw_r"]))
    assert metrics["stats"]["integrator"] == "runge_kutta3"
