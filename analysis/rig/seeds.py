"""Rig-mode simulate against the lock-step emulated hardware run over noise seeds (docs/rig.md).

    python analysis/rig/seeds.py --duration 10 --seeds 0 1 2 3 --out analysis/rig/seeds.json
"""

import argparse
import json
import time

from teleop_drake.config import load_config
from teleop_drake.hardware.lockstep import run_lockstep
from teleop_drake.simulate import simulate


def _row(loop):
    return {"sat_local": loop["local"]["saturated_fraction"], "sat_remote": loop["remote"]["saturated_fraction"],
            "peak_local": loop["local"]["peak_asked_torque"], "peak_remote": loop["remote"]["peak_asked_torque"],
            "mse": loop["mse"]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--scenario", default="scenario2")
    ap.add_argument("--gains", default=None)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    rows = []
    for seed in args.seeds:
        config = load_config(args.scenario)
        if args.gains:
            config.gains = args.gains
        config.simulation.duration = args.duration
        config.rig.enabled = True
        config.rig.noise_seed = seed
        start = time.perf_counter()
        rig = simulate(config).metrics["loop"]
        config = load_config(args.scenario)
        if args.gains:
            config.gains = args.gains
        lock, _ = run_lockstep(config, seed=seed, duration=args.duration)
        row = {"seed": seed, "rig": _row(rig), "lockstep": _row(lock["loop"]), "wall_s": time.perf_counter() - start}
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
