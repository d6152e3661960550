"""Rig mode's figures against the release instant within the control period (docs/rig.md).

The emulated operator lets the arms go ``rig.hold`` after the device's first loop; on the paced rig
that instant falls anywhere within a control period.  This sweeps it over one period.

    python analysis/rig/release.py --duration 10 --gains certified-robust --steps 10
"""

import argparse
import json

import numpy as np

from teleop_drake.config import load_config
from teleop_drake.simulate import simulate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--gains", default=None)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--scenario", default="scenario2")
    args = ap.parse_args()
    for hold in 0.5 + np.arange(args.steps) * 0.005 / args.steps:
        config = load_config(args.scenario)
        config.simulation.duration = args.duration
        if args.gains:
            config.gains = args.gains
        config.rig.enabled = True
        config.rig.hold = float(hold)
        loop = simulate(config).metrics["loop"]
        print(json.dumps({"hold": round(float(hold), 6), "sat": [loop[s]["saturated_fraction"] for s in ("local", "remote")],
                          "peak": [loop[s]["peak_asked_torque"] for s in ("local", "remote")], "mse": loop["mse"]}),
              flush=True)


if __name__ == "__main__":
    main()
