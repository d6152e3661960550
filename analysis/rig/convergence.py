"""Rig mode with the true state at the samples, no motor, no safety layer and no hold, against the
continuous ``simulate`` as the control rate grows (docs/rig.md).

    python analysis/rig/convergence.py --duration 1 --rates 250 1000 4000
"""

import argparse

import numpy as np

from teleop_drake.config import load_config
from teleop_drake.simulate import simulate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[250.0, 1000.0, 4000.0])
    args = ap.parse_args()
    config = load_config("scenario2")
    config.simulation.duration = args.duration
    reference = simulate(config)
    for rate in args.rates:
        config = load_config("scenario2")
        config.simulation.duration = args.duration
        rig = config.rig
        rig.enabled, rig.rate, rig.device_rate, rig.device_phase = True, rate, 2 * rate, 0.25 / rate
        rig.estimator = rig.motor = rig.safety = False
        rig.hold = rig.friction = 0.0
        run = simulate(config)
        err = {name: max(float(np.max(np.abs(np.interp(run.t, reference.t, getattr(reference, name)[:, j])
                                             - getattr(run, name)[:, j]))) for j in range(2))
               for name in ("q_l", "q_r")}
        print(f"{rate:g} Hz: max |q - q_continuous| local {err['q_l']:.3g} rad, remote {err['q_r']:.3g} rad")


if __name__ == "__main__":
    main()
