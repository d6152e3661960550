"""The packet channel (docs/network.md §1): loss statistics against their closed forms, the receiver's
newest-timestamp-wins rule against an event-by-event receiver, a recorded trace replayed to the packet,
and the continuous default left as it was."""

import heapq
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Multiplexer, VectorLogSink

from teleop_drake import packet_schedule as ps
from teleop_drake.channel import load_channel, preset_names, write_traces
from teleop_drake.config import TeleopConfig, load_config
from teleop_drake.delay import DelayChannel
from teleop_drake.errors import ConfigError
from teleop_drake.packet import GilbertElliott, Packet, PacketChannel, Uniform
from teleop_drake.simulate import simulate
from teleop_drake.station import make_teleop_station

COUNT = 100_000


def test_gilbert_elliott_loss_rate_and_mean_burst_match_the_chain_within_3_sigma():
    """Gilbert's model (1 − h = 1, 1 − k = 0) of the bursty preset: rate p/(p + r), bursts geometric with mean 1/r.
    σ of the rate: the chain's autocorrelation λ = 1 − p − r inflates the binomial variance by (1 + λ)/(1 − λ)."""
    ge = load_channel("bursty").loss
    p, r = ge.p, ge.r
    lost = ps.gilbert_elliott_loss(np.random.default_rng(11), COUNT, p, r, 1.0, 0.0)
    rate = p / (p + r)
    lam = 1 - p - r
    sigma_rate = math.sqrt(rate * (1 - rate) / COUNT * (1 + lam) / (1 - lam))
    assert abs(lost.mean() - rate) <= 3 * sigma_rate, (lost.mean(), rate, sigma_rate)
    bursts = ps.burst_lengths(lost)
    sigma_burst = math.sqrt((1 - r) / r ** 2 / len(bursts))
    assert abs(bursts.mean() - 1 / r) <= 3 * sigma_burst, (bursts.mean(), 1 / r, sigma_burst)
    assert abs(ge.rate() - 0.1) < 1e-12


def test_gilbert_elliott_with_loss_in_both_states_matches_the_stationary_rate():
    """1 − h = 0.7 in Bad, 1 − k = 0.02 in Good: rate π_G (1 − k) + π_B (1 − h) within 3σ (batch means)."""
    p, r, bad_loss, good_loss = 0.05, 0.2, 0.7, 0.02
    lost = ps.gilbert_elliott_loss(np.random.default_rng(5), COUNT, p, r, bad_loss, good_loss)
    rate = ps.gilbert_elliott_rate(p, r, bad_loss, good_loss)
    batches = lost.reshape(100, -1).mean(axis=1)        # 1000-packet batches ≫ the chain's memory 1/(p + r)
    assert abs(lost.mean() - rate) <= 3 * batches.std(ddof=1) / math.sqrt(len(batches))


def test_bernoulli_loss_and_jitter_draws_have_their_moments():
    rng = np.random.default_rng(2)
    lost = ps.bernoulli_loss(rng, COUNT, 0.001)
    assert abs(lost.mean() - 0.001) <= 3 * math.sqrt(0.001 * 0.999 / COUNT)
    u = ps.uniform_jitter(rng, COUNT, 0.025)
    assert np.all(np.abs(u) <= 0.025) and abs(u.std() - 0.025 / math.sqrt(3)) < 3e-4
    z = ps.normal_jitter(rng, COUNT, 0.01, truncate=2.0)
    assert np.all(np.abs(z) <= 0.02) and abs(z.mean()) < 2e-4
    pn = ps.pareto_normal_jitter(rng, COUNT, 1.0)
    assert abs(pn.mean()) < 0.02 and abs(pn.std() - math.sqrt(10 / 16)) < 0.05    # Var(¼Z + ¾P) = 1/16 + 9/16
    assert np.mean(pn ** 3) > 0.5          # the Pareto tail: late packets, never early ones as far


def event_receiver(period, delay, lost, ticks):
    """An independent receiver: packets in a heap by arrival time, processed tick by tick; a packet newer
    than the held one replaces it (the held send index per tick, −1 before any)."""
    heap = [(j * period + d, j) for j, (d, x) in enumerate(zip(delay, lost)) if not x]
    heapq.heapify(heap)
    held, out, pending = -1, [], []
    for k in range(ticks):
        ready, pending = pending, []
        while heap and heap[0][0] <= k * period + 1e-9 * period:
            _, j = heapq.heappop(heap)
            (ready if j < k else pending).append(j)     # a packet is never read in the tick that sends it
        for j in ready:
            held = max(held, j)
        out.append(held)
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_newest_timestamp_wins_under_reordering_equals_an_event_receiver(seed):
    """Jitter ±25 ms at 1 kHz reorders most packets; the vectorised rule equals the event-by-event one."""
    sched = ps.schedule(0.001, 3000, lambda t: 0.05 + 0 * t, lambda rng, c: ps.uniform_jitter(rng, c, 0.025),
                        lambda rng, c: ps.bernoulli_loss(rng, c, 0.05), seed)
    order = np.argsort(sched.arrival, kind="stable")
    assert np.any(np.diff(order) < 0), "the schedule must reorder packets"
    np.testing.assert_array_equal(sched.held, event_receiver(0.001, sched.delay, sched.lost, 3000))
    assert np.all(np.diff(sched.held) >= 0)


def _run_channel(sched, duration, receiver="hold"):
    """A PacketChannel carrying u(t) = [t, 1] (as [q; q̇]) both ways; the held q logged at every tick."""
    builder = DiagramBuilder()
    from pydrake.systems.primitives import ConstantVectorSource, Integrator
    clock = builder.AddSystem(Integrator(1))
    one = builder.AddSystem(ConstantVectorSource([1.0]))
    builder.Connect(one.get_output_port(), clock.get_input_port())
    state = builder.AddSystem(Multiplexer([1, 1]))
    builder.Connect(clock.get_output_port(), state.get_input_port(0))
    builder.Connect(one.get_output_port(), state.get_input_port(1))
    channel = builder.AddSystem(PacketChannel(2, {"forward": sched, "backward": sched}, receiver=receiver))
    for d in ("forward", "backward"):
        builder.Connect(state.get_output_port(), channel.GetInputPort(f"{d}_state"))
    log = builder.AddSystem(VectorLogSink(2, sched.period))
    builder.Connect(channel.GetOutputPort("delayed"), log.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    data = log.FindLog(simulator.get_context())
    return data.sample_times(), data.data()[0]


def test_the_system_holds_the_newest_packet_of_the_schedule():
    """Carrying q = t, the held value at tick k is the send time b_k·Ts of the schedule's b_k."""
    sched = ps.schedule(0.001, 600, lambda t: 0.02 + 0 * t, lambda rng, c: ps.uniform_jitter(rng, c, 0.01),
                        lambda rng, c: ps.gilbert_elliott_loss(rng, c, 0.05, 0.3, 1.0, 0.0), 4)
    t, held = _run_channel(sched, 0.5)
    k = sched.tick_at(t)        # a log at t_k sees the state before tick k's update
    b = np.where(k >= 0, sched.held[np.maximum(k, 0)], -1)
    expected = np.where(b >= 0, b * 0.001, 0.0)
    np.testing.assert_allclose(held, expected, atol=1e-12)


def test_extrapolating_receiver_moves_the_held_position_by_its_velocity():
    """q = t, q̇ = 1: hold-and-extrapolate gives q_b + (t − t_b) = t once a packet has arrived."""
    sched = ps.schedule(0.001, 300, lambda t: 0.01 + 0 * t, lambda rng, c: np.zeros(c),
                        lambda rng, c: ps.bernoulli_loss(rng, c, 0.3), 1)
    t, held = _run_channel(sched, 0.2, receiver="extrapolate")
    late = t > 0.02
    np.testing.assert_allclose(held[late], t[late], atol=1e-12)


def test_a_recorded_trace_replays_the_packets_and_the_run(tmp_path):
    """The bursty preset's schedules written as CSV and replayed: the same arrivals, the same run, bit for bit."""
    config = load_config("scenario2")
    config.simulation.duration = 0.6
    config.channel = "bursty"
    first = simulate(config)
    _, station = make_teleop_station(config)
    channel = station.delays["forward"].system
    replay = load_channel("bursty")
    paths = write_traces(station, str(tmp_path))
    for d in ("forward", "backward"):
        path = paths[d]
        back = ps.read_trace(str(path))
        np.testing.assert_array_equal(back.arrival, channel.schedules[d].arrival)
        np.testing.assert_array_equal(back.held, channel.schedules[d].held)
        setattr(replay, f"{d}_trace", str(path))
    replay.jitter, replay.loss = Uniform(width=0.02), GilbertElliott(p=0.5, r=0.1)   # ignored: the trace rules
    config2 = load_config("scenario2")
    config2.simulation.duration = 0.6
    config2.channel = replay                               # same seed, same masses; the packets from the traces
    second = simulate(config2)
    assert first.stats["steps"] == second.stats["steps"]
    np.testing.assert_array_equal(first.q_r, second.q_r)
    np.testing.assert_array_equal(first.T_l, second.T_l)


def test_the_logged_delay_is_the_held_samples_age():
    config = load_config("scenario2")
    config.simulation.duration = 0.3
    config.channel = "bursty"
    result = simulate(config)
    _, station = make_teleop_station(config)
    sched = station.delays["forward"].system.schedules["forward"]
    k = np.ceil(result.t / sched.period - 1e-9).astype(int) - 1
    b = np.where(k >= 0, sched.held[np.maximum(k, 0)], -1)
    arrived = b >= 0
    np.testing.assert_allclose(result.T_l[arrived], result.t[arrived] - b[arrived] * sched.period, atol=1e-12)
    assert np.all(result.T_l[arrived] >= 0.018)       # 20 ms ± 2 ms, read at the next tick at the earliest


def test_the_continuous_default_is_todays_delay_channel():
    """Default and explicit ``continuous`` build the same DelayChannel and run the same, bit for bit."""
    a = load_config("scenario2")
    a.simulation.duration = 3.0
    b = load_config("scenario2")
    b.simulation.duration = 3.0
    b.channel = "continuous"
    assert TeleopConfig().channel == "continuous"
    _, station = make_teleop_station(a)
    assert type(station.delays["forward"].system) is DelayChannel
    ra, rb = simulate(a), simulate(b)
    np.testing.assert_array_equal(ra.q_r, rb.q_r)
    np.testing.assert_array_equal(ra.t, rb.t)


def test_presets_load_and_bad_channels_name_the_field(tmp_path):
    assert {"lan", "wan", "bursty"} <= set(preset_names())
    wan = load_channel("wan")
    assert wan.period == 0.001 and wan.loss.p == 0.001 and wan.jitter.width == 0.025
    with pytest.raises(ConfigError) as info:
        load_channel("nowhere")
    assert info.value.field == "channel"
    bad = tmp_path / "bad.yaml"
    bad.write_text("period: 0.001\njitter: !Uniform {width: -1.0}\n")
    with pytest.raises(ConfigError) as info:
        load_channel(str(bad))
    assert info.value.field == "channel.jitter.width"
    with pytest.raises(ConfigError) as info:
        Packet(loss=GilbertElliott(p=0.1, r=0.0)).validate()
    assert info.value.field == "channel.loss.r"
    config = TeleopConfig(channel=Packet(period=1e-5))
    config.simulation.duration = 1000.0
    with pytest.raises(ConfigError) as info:      # 10⁸ packets: refused before any is drawn
        make_teleop_station(config)
    assert info.value.field == "channel.period"
    config = TeleopConfig(channel=Packet(receiver="later"))
    with pytest.raises(ConfigError) as info:
        make_teleop_station(config)
    assert info.value.field == "channel.receiver"


def test_simulate_takes_a_channel_option_and_names_it_in_errors(capsys):
    from teleop_drake.cli import main

    assert main(["simulate", "--scenario", "scenario2", "--channel", "wan", "--controller", "tdpa",
                 "--duration", "1", "--dry-run"]) == 0
    assert main(["simulate", "--scenario", "scenario2", "--channel", "nowhere", "--dry-run"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("teleop-drake: error: --channel:")


def test_a_packet_channel_round_trips_through_the_saved_config(tmp_path):
    from teleop_drake.config import dump_config

    config = load_config("scenario2")
    config.channel = load_channel("bursty")
    path = tmp_path / "config.yaml"
    path.write_text(dump_config(config))
    assert load_config(str(path)).channel == config.channel
