"""Benchmark: the floor of the Diagram's cost — per derivative evaluation, per subsystem, per step.

Prints, for a scenario's station (default scenario 2, default gains) advanced to t = 5 s:

(a) the whole station: one ``EvalTimeDerivatives`` after ``SetAllCacheEntriesOutOfDate`` (every
    cache recomputed once, what an integrator's evaluation at a new (t, x) costs), and the same
    after only ``SetTime`` + ``SetContinuousState`` (the integrator's own invalidation);
(b) each top-level subsystem alone (``diagram.GetSystems()``): its own caches out of date, its
    derivatives (if it has continuous state) and all its vector outputs evaluated (a plant: its
    state output only), upstream values cached.  Only the systems that the derivatives pull are on
    the hot path (plants, controllers, the delay channel and its Demultiplexer, force sources); the
    logger and its Multiplexer are evaluated once per step;
(c) the station with the delay channel (both directions) replaced by constant sources (no Python on the hot path);
(d) per Drake integrator (with error control at the scenario's accuracy and max step): steps,
    derivative evaluations, evaluations per step and wall time for a run of ``--duration`` s;
(e) with ``--callback``: what the channel's one Python callback costs inside an evaluation, piece
    by piece (an empty callback, then adding the time, the history read, the output's memory, the
    memo answer), and how many of a run's callbacks its per-step memo answers;

and from them the lowest Diagram time reachable for the run (fewest evaluations × the cheapest
evaluation) against JiTCDDE's (if ``--jitcdde-time`` is given, e.g. from bench_simulate.py).

    python benchmarks/bench_floor.py [--scenario scenario2] [--duration 80] [--integrators radau3,runge_kutta3]
"""

import argparse
import copy
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402
from pydrake.systems.primitives import ConstantVectorSource, PassThrough  # noqa: E402

from teleop_drake import station as station_module  # noqa: E402
from teleop_drake.config import load_config, with_gains_loaded  # noqa: E402
from teleop_drake.simulate import simulate  # noqa: E402
from teleop_drake.station import make_teleop_station  # noqa: E402


def per_call(fn, repeat=2000):
    """Median over 5 batches of the µs per call of fn()."""
    fn()
    out = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeat):
            fn()
        out.append((time.perf_counter() - start) / repeat * 1e6)
    return float(np.median(out))


def built(config, t_end=5.0, constant_delays=False):
    """(diagram, systems, simulator, context) advanced to t_end."""
    loaded = with_gains_loaded(config)
    original = station_module.DelayChannel
    if constant_delays:
        station_module.DelayChannel = ConstantDelayChannel
    try:
        diagram, systems = make_teleop_station(loaded)
    finally:
        station_module.DelayChannel = original
    simulator = Simulator(diagram)          # the default context is the configured run
    context = simulator.get_mutable_context()
    ApplySimulatorConfig(loaded.simulation.simulator, simulator)   # ``auto`` resolved by the build
    simulator.Initialize()
    simulator.AdvanceTo(t_end)
    return diagram, systems, simulator, context


def ConstantDelayChannel(n, profiles):
    """Stand-in for the DelayChannel with its ports: inputs swallowed, every delayed output 0, T = T(0)."""
    builder = DiagramBuilder()
    for name in profiles:
        sink = builder.AddNamedSystem(f"{name}_in", PassThrough(2 * n))
        builder.ExportInput(sink.get_input_port(), f"{name}_state")
        delayed = builder.AddNamedSystem(f"{name}_delayed_value", ConstantVectorSource(np.zeros(n)))
        delay = builder.AddNamedSystem(f"{name}_delay_value", ConstantVectorSource([float(profiles[name].delay(0.0))]))
        builder.ExportOutput(delayed.get_output_port(), f"{name}_delayed")
        builder.ExportOutput(delay.get_output_port(), f"{name}_delay")
    both = builder.AddNamedSystem("delayed_value", ConstantVectorSource(np.zeros(2 * n)))
    builder.ExportOutput(both.get_output_port(), "delayed")
    diagram = builder.Build()
    diagram.profiles = profiles
    return diagram


def whole_cost(diagram, context):
    """µs per derivative evaluation: all caches out of date; and time + state set (an integrator's stage)."""
    def all_out():
        context.SetAllCacheEntriesOutOfDate()
        diagram.EvalTimeDerivatives(context)

    t0 = context.get_time()
    x0 = context.get_continuous_state_vector().CopyToVector()
    k = [0]

    def stage():
        k[0] += 1
        context.SetTime(t0 + 1e-9 * (k[0] % 7))
        context.SetContinuousState(x0)
        diagram.EvalTimeDerivatives(context)

    return per_call(all_out), per_call(stage)


def subsystem_costs(diagram, context):
    """[(name, class, µs)] per top-level subsystem: its caches out of date, derivatives + outputs."""
    rows = []
    for system in diagram.GetSystems():
        sub = system.GetMyContextFromRoot(context)
        outputs = [system.get_output_port(i) for i in range(system.num_output_ports())
                   if system.get_output_port(i).get_data_type().name == "kVectorValued"]
        if type(system).__name__ == "MultibodyPlant":   # only what the loop reads: derivatives, state
            outputs = [system.get_state_output_port()]
        has_state = sub.num_continuous_states() > 0

        def call(system=system, sub=sub, outputs=outputs, has_state=has_state):
            sub.SetAllCacheEntriesOutOfDate()
            if has_state:
                system.EvalTimeDerivatives(sub)
            for port in outputs:
                port.Eval(sub)

        rows.append((system.get_name(), type(system).__name__, per_call(call, 1000)))
    return rows


def integrator_rows(config, schemes, duration):
    """Per integrator: steps, evaluations, evaluations/step, wall time of a run."""
    rows = []
    for scheme in schemes:
        cfg = copy.deepcopy(config)
        cfg.simulation.duration = duration
        cfg.simulation.simulator.integration_scheme = scheme
        run = simulate(cfg)
        s = run.stats
        rows.append((scheme, s["steps"], s["derivative_evaluations"], s["derivative_evaluations"] / max(s["steps"], 1),
                     s["wall_time"], run.metrics.get("verdict", "")))
    return rows


def callback_pieces(config, duration):
    """(e): stage µs with the channel's callback cut down to each piece, and the memo's hit rate."""
    from teleop_drake import delay

    full = delay.DelayChannel._calc_both
    impl = [full]
    counts = {"calls": 0, "hits": 0}

    def piece(*steps):
        def calc(self, context, output):
            t = context.get_time() if "time" in steps else 0.0
            value = context.get_abstract_state(self._history).get_value() if "history" in steps else None
            out = output.get_mutable_value() if "output" in steps else None
            if "memo" in steps:
                known = value.memo.get(t)
                if known is None:
                    return full(self, context, output)
                for j, x in enumerate(known):
                    out[j] = x
        return calc

    def counting(self, context, output):
        counts["calls"] += 1
        counts["hits"] += context.get_time() in context.get_abstract_state(self._history).get_value().memo
        full(self, context, output)

    delay.DelayChannel._calc_both = lambda self, context, output: impl[0](self, context, output)
    try:
        diagram, _, _, context = built(config)
        rows = [("the callback as shipped", full), ("an empty callback", piece()), ("+ get_time", piece("time")),
                ("+ the history read", piece("time", "history")),
                ("+ the output's memory", piece("time", "history", "output")),
                ("+ the memo's answer (4 writes)", piece("time", "history", "output", "memo"))]
        for label, fn in rows:
            impl[0] = fn
            print(f"      {label:34s} {whole_cost(diagram, context)[1]:6.1f} µs (stage)", flush=True)
        impl[0] = counting
        cfg = copy.deepcopy(config)
        cfg.simulation.duration = duration
        simulate(cfg)
        print(f"      memo: {counts['hits']} of {counts['calls']} callbacks of a {duration:g} s run answered "
              f"({counts['hits'] / max(counts['calls'], 1):.0%})")
    finally:
        delay.DelayChannel._calc_both = full


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenario2")
    parser.add_argument("--gains", default=None)
    parser.add_argument("--duration", type=float, default=80.0)
    parser.add_argument("--integrators", default="radau3,radau1,implicit_euler,runge_kutta3,bogacki_shampine3,runge_kutta5")
    parser.add_argument("--jitcdde-time", type=float, default=None, help="JiTCDDE's wall s for the same run")
    parser.add_argument("--costs-only", action="store_true", help="only (a) and (c): per-evaluation costs")
    parser.add_argument("--callback", action="store_true", help="only (a), (c) and (e): the channel callback's pieces")
    args = parser.parse_args()
    print(f"load: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (1/5/15 min), {os.cpu_count()} cores", flush=True)
    config = load_config(args.scenario)
    if args.gains:
        config.gains = args.gains
    diagram, systems, simulator, context = built(config)
    full, stage = whole_cost(diagram, context)
    print(f"(a) whole station ({len(diagram.GetSystems())} top-level systems, "
          f"{context.num_continuous_states()} continuous states): {full:.1f} µs per evaluation (all caches out of date), "
          f"{stage:.1f} µs (SetTime + SetContinuousState)", flush=True)
    if args.costs_only or args.callback:
        d2, _, _, c2 = built(config, constant_delays=True)
        print(f"(c) delays as constant sources: {whole_cost(d2, c2)[1]:.1f} µs (stage)")
        if args.callback:
            print("(e) the delay channel's callback, piece by piece:")
            callback_pieces(config, args.duration)
        return
    rows = subsystem_costs(diagram, context)
    print("(b) per subsystem (own caches out of date; derivatives + vector outputs):")
    for name, cls, us in sorted(rows, key=lambda r: -r[2]):
        print(f"      {name:28s} {cls:22s} {us:7.2f} µs")
    print(f"      sum {sum(r[2] for r in rows):.1f} µs", flush=True)
    d2, _, _, c2 = built(config, constant_delays=True)
    full_c, stage_c = whole_cost(d2, c2)
    print(f"(c) delays as constant sources: {full_c:.1f} µs (all out of date), {stage_c:.1f} µs (stage); "
          f"the Python delay channel (both directions) costs ≈ {stage - stage_c:.1f} µs per evaluation", flush=True)
    print(f"(d) integrators on {args.scenario}, {args.duration:g} s, accuracy {config.simulation.simulator.accuracy:g}, "
          f"max_step {config.simulation.simulator.max_step_size:g} s:")
    best = None
    for scheme, steps, evals, per_step, wall, verdict in integrator_rows(config, args.integrators.split(","), args.duration):
        print(f"      {scheme:18s} {steps:7d} steps {evals:8d} evaluations ({per_step:5.1f}/step) "
              f"{wall:7.2f} s wall = {wall / max(evals, 1) * 1e6:5.1f} µs/evaluation all-in  {verdict}", flush=True)
        if best is None or evals < best[1]:
            best = (scheme, evals, steps)
    floor = best[1] * stage_c * 1e-6
    print(f"floor: fewest evaluations {best[1]} ({best[0]}, {best[2]} steps) × cheapest evaluation "
          f"{stage_c:.1f} µs (no Python delay) = {floor:.3f} s; with the Python delay {best[1] * stage * 1e-6:.3f} s")
    if args.jitcdde_time:
        print(f"      JiTCDDE {args.jitcdde_time:.3f} s: floor ratio {floor / args.jitcdde_time:.2f}, "
              f"with Python delay {best[1] * stage * 1e-6 / args.jitcdde_time:.2f}")


if __name__ == "__main__":
    main()
