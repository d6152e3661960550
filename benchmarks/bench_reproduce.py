"""Time the quick reproduction (the CI path) and one Monte Carlo draw per gain set.

    python benchmarks/bench_reproduce.py [--workers N] [--out /tmp/bench_reproduce]

Prints wall times; the quick path must stay under 2 minutes on a 2-core machine.
"""

import argparse
import time

from teleop_drake.study import pipeline, plan, runner


def main() -> int:
    """Run the benchmark and print the timings."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int)
    ap.add_argument("--out", default="/tmp/bench_reproduce")
    args = ap.parse_args()
    study_plan = plan.Plan.make(quick=False)
    for label, config in plan.monte_carlo_configs(study_plan, plan.gain_sets()).items():
        r = runner.run_task(runner.Task(label, config, seed=study_plan.mc_base_seed))
        print(f"one {study_plan.mc_scenario} Monte Carlo draw, {label}: {r['stats']['wall_time']:.1f} s wall "
              f"({r['metrics'].get('verdict', 'failed')}, {r['metrics'].get('end_time', 0):.1f} s simulated)")
    t = time.perf_counter()
    outcome = pipeline.reproduce(out_dir=args.out, quick=True, workers=args.workers, progress=False)
    print(f"reproduce --quick: {time.perf_counter() - t:.1f} s total "
          f"(simulations {outcome.timings['runs']:.1f} s, figures {outcome.timings['figures']:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
