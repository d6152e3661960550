"""Wave variables (docs/network.md §3): the port powers are the wave powers (W3), under a constant delay
the channel's energy is exactly the wave energy in flight (W4), and under time-varying delays, jitter and
bursty loss the channel never gives out more energy than it took in (W5–W7)."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from teleop_drake.config import load_config
from teleop_drake.controllers.wave import limited_correction, master_port, slave_port
from teleop_drake.delay_profiles import Constant
from teleop_drake.errors import ConfigError
from teleop_drake.station import make_teleop_station


def test_port_power_is_half_the_difference_of_the_squared_waves():
    rng = np.random.default_rng(0)
    b, qdot, wave = rng.uniform(0.1, 5, 3), rng.normal(size=3), rng.normal(size=3)
    force, out = master_port(qdot, wave, b)
    np.testing.assert_allclose(force * qdot, 0.5 * (out ** 2 - wave ** 2), rtol=1e-12, atol=1e-14)
    force, out = slave_port(qdot, wave, b)
    np.testing.assert_allclose(force * qdot, 0.5 * (wave ** 2 - out ** 2), rtol=1e-12, atol=1e-14)
    u, err = rng.normal(size=1000), rng.normal(size=1000)
    corrected = limited_correction(u, err, 2.0, 5.0)
    assert np.all(np.abs(corrected) <= np.abs(u)) and np.all(corrected * u >= 0)


def _ticks(config, seconds):
    """Run the station tick by tick; per tick the two controllers' outgoing packets and memories."""
    diagram, station = make_teleop_station(config)
    simulator = Simulator(diagram)
    context = simulator.get_context()
    local, remote = station.controllers["local"], station.controllers["remote"]
    period = local.period
    rows = []
    for k in range(int(round(seconds / period))):
        simulator.AdvanceTo((k + 0.5) * period)       # tick k's update done, tick k + 1's not yet
        lc, rc = local.GetMyContextFromRoot(context), remote.GetMyContextFromRoot(context)
        rows.append((local.part(lc, "outgoing"), local.part(lc, "memory"),
                     remote.part(rc, "outgoing"), remote.part(rc, "memory")))
    return station, period, rows


def wave_config(forward, backward, filter_hz=0.0, drift_gain=0.0, scenario="scenario1"):
    config = load_config(scenario)
    config.controller = "wave"
    config.params.wave.b, config.params.wave.filter_hz, config.params.wave.drift_gain = [0.1, 0.2], filter_hz, drift_gain
    config.forward_delay.profile, config.backward_delay.profile = Constant(value=forward), Constant(value=backward)
    config.simulation.duration = 1.0
    return config


def test_under_constant_delay_the_channel_energy_is_the_wave_energy_in_flight():
    """(W4): ∑_{k≤K} (F_l q̇_l − F_r q̇_r) Ts = ½ Ts (∑ u_l² + ∑ v_r²) over the waves sent and not yet used,
    at every tick K, to 1e-6 J.  A wave computed at tick k is sent at k + 1, held from k + 1 + D, used at
    k + 2 + D (D = T/Ts): L = D + 2 waves are in flight per direction."""
    station, period, rows = _ticks(wave_config(0.05, 0.03), 0.4)
    n = station.n
    u_l = np.array([r[0][n:] for r in rows])
    v_r = np.array([r[2][n:] for r in rows])
    port = np.array([r[1][n + 1] - r[3][n + 1] for r in rows])     # ∑ F_l q̇_l Ts − ∑ F_r q̇_r Ts
    lag_f, lag_b = 50 + 2, 30 + 2
    stored = np.array([0.5 * period * (np.sum(u_l[max(0, K - lag_f + 1):K + 1] ** 2)
                                       + np.sum(v_r[max(0, K - lag_b + 1):K + 1] ** 2)) for K in range(len(rows))])
    assert stored.max() > 1e-4, "the test needs waves in flight"
    np.testing.assert_allclose(port, stored, rtol=0, atol=1e-6)
    assert np.max(np.abs(port - stored)) <= 1e-9 * stored.max()     # round-off: the identity is exact


@pytest.mark.parametrize("channel", ["bursty", "wan"])
def test_under_jitter_loss_and_varying_delay_the_channel_generates_no_energy(channel):
    """(W5)–(W7) with the filter and the drift correction on: ∑ (F_l q̇_l − F_r q̇_r) Ts ≥ 0 at every tick."""
    config = wave_config(0.05, 0.03, filter_hz=10.0, drift_gain=2.0, scenario="scenario2")
    config.channel = channel
    _, _, rows = _ticks(config, 0.4)
    n = 2
    port = np.array([r[1][n + 1] - r[3][n + 1] for r in rows])
    assert np.max(np.abs([r[1][n + 1] for r in rows])) > 1e-5, "the test needs energy through the ports"
    assert np.all(port >= -1e-12), port.min()


def test_paper_delays_sampled_as_packets_keep_the_channel_passive():
    """The paper's random delays (|Ṫ| ≤ 0.72/0.75) sampled as 1 kHz packets: bunching packets are dropped,
    spreading ones leave ticks without a wave, and the channel still creates no energy."""
    config = load_config("scenario2")
    config.controller = "wave"
    config.simulation.duration = 1.5
    _, _, rows = _ticks(config, 1.0)
    port = np.array([r[1][3] - r[3][3] for r in rows])
    assert np.all(port >= -1e-12), port.min()


def test_bad_wave_parameters_name_the_field():
    config = wave_config(0.05, 0.03)
    config.params.wave.b = [1.0, -1.0]
    with pytest.raises(ConfigError) as info:
        make_teleop_station(config)
    assert info.value.field == "params.wave.b"
    config = wave_config(0.05, 0.03)
    config.params.wave.filter_hz = 600.0
    with pytest.raises(ConfigError) as info:
        make_teleop_station(config)
    assert info.value.field == "params.wave.filter_hz"


@pytest.mark.parametrize("controller", ["wave", "tdpa"])
def test_the_sampled_laws_run_with_hardware_arms(controller):
    """Any System with ``actuation`` in and ``state`` out stands in for an arm (the hardware run's path):
    here the plants themselves, with no force sources; the laws tick at 1 kHz and move the arms."""
    from teleop_drake.arm import arm_plant

    config = load_config("scenario1")
    config.controller = controller
    config.simulation.duration = 0.2
    hardware = {side: arm_plant(config.arm) for side in ("local", "remote")}
    diagram, station = make_teleop_station(config, hardware=hardware)
    assert not station.plants and "human" not in {s.get_name() for s in diagram.GetSystems()}
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.2)
    context = simulator.get_context()
    torque = station.controllers["remote"].GetOutputPort("torque").Eval(
        station.controllers["remote"].GetMyContextFromRoot(context))
    assert np.all(np.isfinite(torque)) and np.linalg.norm(torque) > 0


def test_the_sampling_limit_of_the_held_damping_is_warned_and_real():
    """b·Ts/λ_min(M̄) ≈ 2.8 at 100 Hz with b = 0.2: warned, and scenario 2 (nothing else damps) diverges;
    b = 0.05 (≈ 0.7) is neither warned nor diverges."""
    import warnings

    from teleop_drake.simulate import simulate

    verdicts = {}
    for b in (0.2, 0.05):
        config = load_config("scenario2")
        config.controller, config.channel = "wave", "wan-100hz"
        config.params.wave.b, config.simulation.duration = [b], 1.0
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            verdicts[b] = simulate(config).metrics["verdict"]
        assert any("params.wave.b" in str(w.message) for w in caught) == (b == 0.2)
    assert verdicts == {0.2: "diverged", 0.05: "bounded"}
