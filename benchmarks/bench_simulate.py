"""Benchmark: real-time factor of the default scenario for both controllers, and accuracy.

Prints, per (scenario, controller): simulated seconds per wall second, integrator steps, and the
max position error against the same run at 100x tighter accuracy (the reference's trajectory
interpolated at the default run's samples).  Usage:

    python benchmarks/bench_simulate.py [--scenario scenario2] [--gains PRESET] [--duration 60] [--also-scenario1]
"""

import argparse
import copy
import time

import numpy as np

from teleop_drake.config import load_config
from teleop_drake.simulate import simulate


def position_error(run, ref) -> float:
    """max over joints/arms/samples of |q − q_ref| (ref interpolated at run's sample times)."""
    end = min(run.t[-1], ref.t[-1])
    keep = run.t <= end
    err = 0.0
    for key in ("q_l", "q_r"):
        a, b = getattr(run, key), getattr(ref, key)
        for j in range(a.shape[1]):
            err = max(err, float(np.max(np.abs(a[keep, j] - np.interp(run.t[keep], ref.t, b[:, j])))))
    return err


def bench(name, controller, gains, duration):
    config = load_config(name)
    config.controller = controller
    if gains:
        config.gains = gains
    config.simulation.duration = duration
    simulate(copy.deepcopy(config))  # warm-up (imports, parsing)
    best = None
    for _ in range(3):
        run = simulate(copy.deepcopy(config))
        if best is None or run.stats["wall_time"] < best.stats["wall_time"]:
            best = run
    tight = copy.deepcopy(config)
    tight.simulation.simulator.accuracy /= 100
    ref = simulate(tight)
    label = controller if controller == "pd" else f"ida-pbc/{config.gains}"
    print(f"{name:10s} {label:20s} {best.stats['integrator']:13s} RTF {best.stats['realtime_factor']:6.1f}x "
          f"({best.stats['sim_time']:.0f} s in {best.stats['wall_time']:.2f} s, {best.stats['steps']} steps)  "
          f"|q − q_ref| <= {position_error(best, ref):.2e} rad  [ref: accuracy {tight.simulation.simulator.accuracy:g}, "
          f"RTF {ref.stats['realtime_factor']:.1f}x]  verdict {best.metrics['verdict']}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenario2")
    parser.add_argument("--gains", default=None, help="IDA-PBC preset (default: the scenario's)")
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--also-scenario1", action="store_true")
    args = parser.parse_args()
    start = time.perf_counter()
    scenarios = [args.scenario] + (["scenario1"] if args.also_scenario1 else [])
    for name in scenarios:
        for controller in ("ida-pbc", "pd"):
            bench(name, controller, args.gains, args.duration)
    print(f"total benchmark time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
