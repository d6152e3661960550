"""The delay block against exact shifted signals, and the delay profiles against their bounds."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink
from pydrake.systems.framework import LeafSystem

from teleop_drake.delay import VariableDelay
from teleop_drake.delay_profiles import (Constant, ConstantDelay, DelayConfig, Recorded, Sinusoid, SinusoidDelay,
                                         load_delay_csv, make_profile, random_delay)
from teleop_drake.errors import ConfigError


class Signal(LeafSystem):
    """u(t) and u̇(t) of a known function, as two output ports."""

    def __init__(self, f, df):
        super().__init__()
        self.DeclareVectorOutputPort("u", 2, lambda c, o: o.SetFromVector(f(c.get_time())))
        self.DeclareVectorOutputPort("u_dot", 2, lambda c, o: o.SetFromVector(df(c.get_time())))


def run_delay(profile, f, df, with_derivative, duration=6.0, max_step=0.01):
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("signal", Signal(f, df))
    delay = builder.AddNamedSystem("delay", VariableDelay(2, profile, with_derivative))
    builder.Connect(source.GetOutputPort("u"), delay.GetInputPort("u"))
    if with_derivative:
        builder.Connect(source.GetOutputPort("u_dot"), delay.GetInputPort("u_dot"))
    log = builder.AddNamedSystem("log", VectorLogSink(2, 0.01))
    builder.Connect(delay.GetOutputPort("delayed"), log.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    # No continuous state: force steps of max_step with a periodic publish of the logger.
    simulator.AdvanceTo(duration)
    data = log.FindLog(simulator.get_context())
    return data.sample_times(), data.data().T


def sine(t):
    return np.array([np.sin(2.0 * t), np.cos(0.7 * t)])


def dsine(t):
    return np.array([2.0 * np.cos(2.0 * t), -0.7 * np.sin(0.7 * t)])


def expected(profile, f, t):
    tq = np.maximum(t - profile.delay(t), 0.0)  # before t = 0 the initial value is held
    return np.array([f(x) for x in tq])


@pytest.mark.parametrize("profile", [ConstantDelay(0.37), SinusoidDelay(0.45, 0.3, 0.2),
                                     random_delay(0.8, 0.72, 0.1, 10.0, seed=3)],
                         ids=["constant", "sinusoid", "random"])
def test_delay_block_reproduces_shifted_sine_within_interpolation_error(profile):
    """Output = u(t − T(t)) within the stated bounds: samples every 0.01 s, Hermite error <=
    Δ⁴ max|u⁗| / 384 = 1e-8 · 16 / 384 ≈ 4e-10, linear error <= Δ² max|ü| / 8 = 1e-4 · 4 / 8 = 5e-5."""
    t, y = run_delay(profile, sine, dsine, with_derivative=True)
    np.testing.assert_allclose(y, expected(profile, sine, t), atol=1e-9)
    t, y = run_delay(profile, sine, dsine, with_derivative=False)
    np.testing.assert_allclose(y, expected(profile, sine, t), atol=5e-5)


def test_delay_block_is_exact_on_a_ramp():
    """Linear interpolation is exact for a ramp, whatever the delay."""
    profile = random_delay(0.5, 0.5, 0.05, 10.0, seed=9)
    t, y = run_delay(profile, lambda t: np.array([t, -2 * t]), lambda t: np.array([1.0, -2.0]), False)
    tq = np.maximum(t - profile.delay(t), 0.0)
    np.testing.assert_allclose(y, np.column_stack([tq, -2 * tq]), atol=1e-12)


def test_random_profile_respects_h_and_mu_over_1e4_samples():
    """0 < t_min <= T <= h and |Ṫ| <= mu, checked on 10⁴ samples and on every segment's slope."""
    for seed in range(5):
        p = random_delay(0.79, 0.75, 0.1, 100.0, seed=seed)
        t = np.linspace(0, 100, 10_000)
        T = p.delay(t)
        assert T.min() >= 0.1
        assert T.max() <= 0.79
        assert np.abs(np.diff(T) / np.diff(t)).max() <= 0.75
        assert np.abs(np.diff(p.values) / np.diff(p.times)).max() <= 0.75
        assert T.max() - T.min() > 0.3  # it really varies


def test_random_profile_is_reproducible_by_seed():
    a, b, c = (random_delay(0.8, 0.72, 0.1, 20.0, seed=s) for s in (4, 4, 5))
    np.testing.assert_array_equal(a.values, b.values)
    assert not np.array_equal(a.values, c.values)


def test_two_contexts_never_share_history():
    """History is per-context state: advancing one context leaves a clone's history untouched."""
    delay = VariableDelay(1, ConstantDelay(0.1), with_derivative=False)
    c1 = delay.CreateDefaultContext()
    delay.GetInputPort("u").FixValue(c1, [1.0])
    c2 = c1.Clone()
    sim = Simulator(delay, c1)
    sim.AdvanceTo(0.5)
    h1 = c1.get_abstract_state(0).get_value()
    h2 = c2.get_abstract_state(0).get_value()
    assert len(h1.t) >= 1
    assert len(h2.t) == 0


def test_recorded_trace_replays(tmp_path):
    path = tmp_path / "trace.csv"
    path.write_text("time,delay\n0,0.2\n1,0.4\n3,0.3\n")
    p = load_delay_csv(str(path))
    assert p.delay(0.5) == pytest.approx(0.3)
    assert p.delay(10) == pytest.approx(0.3)
    assert p.h == pytest.approx(0.4)
    assert p.mu == pytest.approx(0.2)
    cfg = DelayConfig(h=0.8, profile=Recorded(csv=str(path)))
    assert make_profile(cfg, 5.0, 0).delay(2.0) == pytest.approx(0.35)


@pytest.mark.parametrize("kwargs,field", [
    (dict(mu=1.0), "delay.mu"), (dict(mu=-0.1), "delay.mu"), (dict(h=0.0), "delay.h"), (dict(h=-1.0), "delay.h"),
    (dict(profile="gaussian"), "delay.profile"), (dict(profile=Constant(value=2.0)), "delay.profile.value"),
    (dict(profile=Sinusoid(mean=0.4, amplitude=0.3, frequency=1.0)), "delay.profile.frequency"),
    (dict(profile=Recorded()), "delay.profile.csv"),
])
def test_bad_delay_config_names_the_field(kwargs, field):
    with pytest.raises(ConfigError) as info:
        DelayConfig(**kwargs).validate()
    assert info.value.field == field


def test_non_causal_recorded_trace_is_refused(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("0,0.1\n0.1,0.5\n")
    with pytest.raises(ConfigError, match="non-causal"):
        load_delay_csv(str(path))


def test_sinusoid_phase_shifts_the_profile():
    """T(t) = mean + amplitude sin(2π f t + phase): a quarter-period phase turns sin into cos."""
    base = SinusoidDelay(0.45, 0.3, 0.2)
    shifted = SinusoidDelay(0.45, 0.3, 0.2, phase=np.pi / 2)
    t = np.linspace(0, 5, 11)
    np.testing.assert_allclose(shifted.delay(t), 0.45 + 0.3 * np.cos(2 * np.pi * 0.2 * t), atol=1e-15)
    np.testing.assert_allclose(shifted.delay(t), base.delay(t + 1.25), atol=1e-12)


def test_delay_kinds_load_as_tagged_yaml():
    from pydrake.common.yaml import yaml_load_typed
    cfg = yaml_load_typed(schema=DelayConfig, data="{h: 0.8, mu: 0.5, profile: !Sinusoid {phase: 1.0}}")
    assert isinstance(cfg.profile, Sinusoid)
    assert cfg.profile.phase == 1.0


@pytest.mark.parametrize("text,message", [("time,delay\n0,0.2\nnan,0.3\n", "non-finite"),
                                          ("time,delay\n0,0.2\n1,nan\n", "non-finite")])
def test_nan_in_recorded_trace_is_a_config_error(tmp_path, text, message):
    path = tmp_path / "nan.csv"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_delay_csv(str(path))


def test_short_recorded_trace_warns(tmp_path):
    path = tmp_path / "short.csv"
    path.write_text("0,0.2\n1,0.3\n")
    with pytest.warns(UserWarning, match="ends at 1 s"):
        make_profile(DelayConfig(h=0.8, profile=Recorded(csv=str(path))), 5.0, 0)


def test_history_copies_share_storage_but_never_samples():
    """Drake copies the history at every step: copies share one buffer, yet each sees only its own samples."""
    import copy
    from teleop_drake.delay import History
    h = History(1)
    for k, tk in enumerate([0.0, 0.1, 0.2, 0.3, 0.4]):
        h.append(tk, [float(k)], [0.0], keep_after=-1.0)
    c = copy.deepcopy(h)
    c.append(0.5, [50.0], [0.0], keep_after=-1.0)
    h.append(0.5, [-50.0], [0.0], keep_after=-1.0)   # the original writes after its copy did
    c.append(0.5, [51.0], [0.0], keep_after=-1.0)    # replaces the copy's own sample at t = 0.5
    assert h.t == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    assert c.t == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    assert h._buf.u[h.end - 1] == [-50.0]
    assert c._buf.u[c.end - 1] == [51.0]
    assert h._buf.coeffs[h.end - 2][0][0] == 4.0  # interval [0.4, 0.5] starts at u = 4 in both
    assert c._buf.coeffs[c.end - 2][0][0] == 4.0


class StackedSignal(LeafSystem):
    """[u(t); u̇(t)] of two known functions as one output ``x`` (an arm's [q; q̇] stand-in)."""

    def __init__(self, f, df):
        super().__init__()
        self.DeclareVectorOutputPort("x", 4, lambda c, o: o.SetFromVector(np.concatenate([f(c.get_time()),
                                                                                          df(c.get_time())])))


def test_delay_channel_equals_two_delay_blocks_and_the_shifted_signals():
    """The two-direction DelayChannel gives, per direction, the very values of a VariableDelay fed the
    same samples (one diagram, so the same steps), on its own port and in its stacked ``delayed``
    port, and both match u(t − T(t)) within the Hermite bound of the first test."""
    from teleop_drake.delay import DelayChannel
    profiles = {"forward": SinusoidDelay(0.45, 0.3, 0.2), "backward": random_delay(0.8, 0.72, 0.1, 10.0, seed=3)}
    signals = {"forward": (sine, dsine), "backward": (lambda t: -sine(t + 1.0), lambda t: -dsine(t + 1.0))}
    builder = DiagramBuilder()
    channel = builder.AddNamedSystem("channel", DelayChannel(2, profiles))
    logs = {}
    for d, (f, df) in signals.items():
        stacked = builder.AddNamedSystem(f"{d}_stacked", StackedSignal(f, df))
        single = builder.AddNamedSystem(f"{d}_signal", Signal(f, df))
        block = builder.AddNamedSystem(f"{d}_block", VariableDelay(2, profiles[d]))
        builder.Connect(stacked.GetOutputPort("x"), channel.GetInputPort(f"{d}_state"))
        builder.Connect(single.GetOutputPort("u"), block.GetInputPort("u"))
        builder.Connect(single.GetOutputPort("u_dot"), block.GetInputPort("u_dot"))
        for name, port in ((f"{d}_channel", channel.GetOutputPort(f"{d}_delayed")),
                           (f"{d}_block", block.GetOutputPort("delayed"))):
            logs[name] = builder.AddNamedSystem(f"log_{name}", VectorLogSink(2, 0.01))
            builder.Connect(port, logs[name].get_input_port())
    logs["both"] = builder.AddNamedSystem("log_both", VectorLogSink(4, 0.01))
    builder.Connect(channel.GetOutputPort("delayed"), logs["both"].get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(6.0)
    context = simulator.get_context()
    data = {k: v.FindLog(context).data().T for k, v in logs.items()}
    t = logs["both"].FindLog(context).sample_times()
    for k, d in enumerate(signals):
        np.testing.assert_array_equal(data[f"{d}_channel"], data[f"{d}_block"])
        np.testing.assert_array_equal(data["both"][:, 2 * k:2 * k + 2], data[f"{d}_block"])
        np.testing.assert_allclose(data[f"{d}_channel"], expected(profiles[d], signals[d][0], t), atol=1e-9)


def test_delay_channel_reports_each_directions_delay():
    """``<d>_delay`` is T_d(t) of that direction's profile."""
    from teleop_drake.delay import DelayChannel
    profiles = {"forward": ConstantDelay(0.3), "backward": SinusoidDelay(0.45, 0.3, 0.2)}
    channel = DelayChannel(1, profiles)
    context = channel.CreateDefaultContext()
    context.SetTime(1.7)
    assert channel.GetOutputPort("forward_delay").Eval(context)[0] == 0.3
    assert channel.GetOutputPort("backward_delay").Eval(context)[0] == pytest.approx(profiles["backward"].delay(1.7))


def test_delay_channel_contexts_never_share_history():
    """The channel appends its samples in place (publish events): a context cloned before a run
    keeps its empty histories, and a clone taken mid-run keeps the samples it had."""
    from teleop_drake.delay import DelayChannel
    channel = DelayChannel(1, {"forward": ConstantDelay(0.1), "backward": ConstantDelay(0.2)})
    c1 = channel.CreateDefaultContext()
    for d in ("forward", "backward"):
        channel.GetInputPort(f"{d}_state").FixValue(c1, [1.0, 0.0])
    before = c1.Clone()
    sim = Simulator(channel, c1)
    sim.AdvanceTo(0.5)
    middle = c1.Clone()
    kept = middle.get_abstract_state(0).get_value().items[0].t
    sim.AdvanceTo(1.0)
    assert len(before.get_abstract_state(0).get_value().items[0].t) == 0
    assert middle.get_abstract_state(0).get_value().items[0].t == kept
    assert c1.get_abstract_state(0).get_value().items[0].t[-1] == 1.0


def _coupled_oscillators(use_channel, profiles):
    """Two damped oscillators, each driven by the other's delayed position (a stand-in for the
    teleoperator's loop), through one DelayChannel or through two VariableDelay blocks."""
    from pydrake.systems.primitives import Demultiplexer, LinearSystem
    from teleop_drake.delay import DelayChannel
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    B = np.array([[0.0], [3.0]])
    builder = DiagramBuilder()
    arms = [builder.AddNamedSystem(f"arm{k}", LinearSystem(A, B, np.eye(2), np.zeros((2, 1)))) for k in range(2)]
    if use_channel:
        channel = builder.AddNamedSystem("channel", DelayChannel(1, profiles))
        split = builder.AddNamedSystem("split", Demultiplexer([1, 1]))
        builder.Connect(channel.GetOutputPort("delayed"), split.get_input_port(0))
        for k, d in enumerate(("forward", "backward")):
            builder.Connect(arms[k].get_output_port(), channel.GetInputPort(f"{d}_state"))
            builder.Connect(split.get_output_port(k), arms[1 - k].get_input_port())
    else:
        for k, d in enumerate(("forward", "backward")):
            block = builder.AddNamedSystem(f"{d}_block", VariableDelay(1, profiles[d]))
            q, v = (builder.AddNamedSystem(f"{d}_{name}", Demultiplexer([1, 1])) for name in ("q", "v"))
            builder.Connect(arms[k].get_output_port(), q.get_input_port(0))
            builder.Connect(q.get_output_port(0), block.GetInputPort("u"))
            builder.Connect(q.get_output_port(1), block.GetInputPort("u_dot"))
            builder.Connect(block.GetOutputPort("delayed"), arms[1 - k].get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    arms[0].GetMyMutableContextFromRoot(context).SetContinuousState([1.0, 0.0])
    from pydrake.systems.analysis import ResetIntegratorFromFlags
    ResetIntegratorFromFlags(simulator, "radau3", 0.2)
    simulator.get_mutable_integrator().set_target_accuracy(1e-5)
    simulator.AdvanceTo(8.0)
    integrator = simulator.get_integrator()
    return (context.get_continuous_state_vector().CopyToVector(), integrator.get_num_steps_taken(),
            integrator.get_num_derivative_evaluations())


def test_delay_channel_in_an_implicit_run_equals_two_delay_blocks_bit_for_bit():
    """In a radau3 run (Newton iterations evaluate the channel again at the same stage times, which
    it answers from its per-step memo) the DelayChannel's loop ends in the very state of the same
    loop through two VariableDelay blocks, with the same steps and evaluations.  The forward delay
    (0.05–0.09 s) is shorter than many steps, so its queries also pass the last sample (the closing
    interval, which depends on the current input and is never memoised)."""
    profiles = {"forward": SinusoidDelay(0.07, 0.02, 1.3), "backward": ConstantDelay(0.4)}
    channel = _coupled_oscillators(True, profiles)
    blocks = _coupled_oscillators(False, profiles)
    assert channel[1] == blocks[1] and channel[2] == blocks[2]
    assert channel[2] > 4 * channel[1]          # implicit: several evaluations per step
    np.testing.assert_array_equal(channel[0], blocks[0])
    assert np.max(np.abs(channel[0])) > 1e-3    # the loop is still moving: the comparison is not of zeros


def test_delay_channel_memo_serves_only_recorded_intervals():
    """At one time, the stacked output is memoised only when no direction's query passed its last
    sample: with the forward query inside the history and the backward one past it, a new input
    changes the backward part (the closing interval) and not the forward part."""
    from teleop_drake.delay import DelayChannel
    channel = DelayChannel(1, {"forward": ConstantDelay(0.3), "backward": ConstantDelay(0.3)})
    context = channel.CreateDefaultContext()
    for d in ("forward", "backward"):
        channel.GetInputPort(f"{d}_state").FixValue(context, [1.0, 0.0])
    sim = Simulator(channel, context)
    sim.AdvanceTo(1.0)                        # samples of u = 1 up to t = 1
    context.SetTime(1.2)                      # both queries at 0.9: inside the history
    first = channel.GetOutputPort("delayed").Eval(context).copy()
    channel.GetInputPort("forward_state").FixValue(context, [5.0, 0.0])
    channel.GetInputPort("backward_state").FixValue(context, [5.0, 0.0])
    np.testing.assert_array_equal(channel.GetOutputPort("delayed").Eval(context), first)
    np.testing.assert_allclose(first, [1.0, 1.0], atol=1e-12)
    context.SetTime(1.5)                      # queries at 1.2, past the last sample t = 1
    moved = channel.GetOutputPort("delayed").Eval(context).copy()
    assert np.all(moved > 1.0)                # interpolating towards the new input 5
    np.testing.assert_array_equal(moved, [channel.GetOutputPort(f"{d}_delayed").Eval(context)[0]
                                          for d in ("forward", "backward")])
    channel.GetInputPort("backward_state").FixValue(context, [9.0, 0.0])
    again = channel.GetOutputPort("delayed").Eval(context)
    assert again[0] == moved[0] and again[1] > moved[1]
