"""Benchmark: the Monte Carlo draws at two integrator accuracies, paired (same seeds, same gain sets).

Prints, per gain set, how many draws keep their verdict, the summed run wall time and derivative
evaluations at each accuracy, and the largest difference of each metric the study reports
(MSE and max |e| per joint, final error and speed, end time).  It is the evidence for the study's
``Plan.mc_accuracy`` (docs/numerics.md, "The study's schedule").

    python benchmarks/bench_mc_accuracy.py [--draws 10] [--accuracies 1e-4,2e-4] [--workers 2]
"""

import argparse
import collections
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

METRICS = ("mse", "max_abs_error", "final_error_max", "final_speed_max", "end_time")


def sweep(accuracy: float, draws: int, workers: int) -> tuple:
    """(pool wall s, records) of the study's Monte Carlo configs at ``accuracy``."""
    from teleop_drake.study.montecarlo import monte_carlo
    from teleop_drake.study.plan import Plan, gain_sets, monte_carlo_configs
    from teleop_drake.study.runner import make_executor

    plan = Plan.make(False)
    plan.mc_accuracy = accuracy
    configs = monte_carlo_configs(plan, gain_sets())
    start = time.perf_counter()
    with make_executor(workers=workers) as executor:
        records = monte_carlo(configs, n_runs=draws, executor=executor, progress=False)
    return time.perf_counter() - start, records


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=10)
    parser.add_argument("--accuracies", default="1e-4,2e-4", help="the reference accuracy first")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    accuracies = [float(a) for a in args.accuracies.split(",")]
    if len(accuracies) != 2:
        parser.error("--accuracies: give two, e.g. 1e-4,2e-4")
    print(f"load: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (1/5/15 min), {os.cpu_count()} cores", flush=True)
    runs = [sweep(a, args.draws, args.workers) for a in accuracies]
    for a, (wall, records) in zip(accuracies, runs):
        failed = sum(not r["ok"] for r in records)
        print(f"accuracy {a:g}: {len(records)} draws in {wall:.1f} s pool wall, "
              f"{sum(r['stats'].get('wall_time', 0.0) for r in records):.1f} s summed run wall, {failed} failed")
    same = collections.Counter()
    cost = collections.defaultdict(lambda: [0.0, 0.0, 0, 0])
    worst = collections.defaultdict(float)
    for ref, other in zip(runs[0][1], runs[1][1]):
        label = ref["label"]
        same[label] += ref["metrics"].get("verdict") == other["metrics"].get("verdict")
        c = cost[label]
        c[0] += ref["stats"].get("wall_time", 0.0)
        c[1] += other["stats"].get("wall_time", 0.0)
        c[2] += ref["stats"].get("derivative_evaluations", 0)
        c[3] += other["stats"].get("derivative_evaluations", 0)
        for key in METRICS:
            x, y = ref["metrics"].get(key), other["metrics"].get(key)
            if x is None or y is None:
                continue
            pairs = zip(x, y) if isinstance(x, list) else [(x, y)]    # per joint for MSE and max |e|
            for a, b in pairs:
                worst[(label, key)] = max(worst[(label, key)], abs(float(a) - float(b)))
    for label, c in cost.items():
        print(f"{label}\n  same verdict {same[label]}/{args.draws}; run wall {c[0]:.1f} -> {c[1]:.1f} s; "
              f"evaluations {c[2]} -> {c[3]} ({c[3] / max(c[2], 1) - 1:+.0%})")
        print("  largest |difference|: " + ", ".join(f"{k} {worst[(label, k)]:.2g}" for k in METRICS
                                                     if (label, k) in worst))


if __name__ == "__main__":
    main()
