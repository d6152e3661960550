"""Sensitivity of rig mode and the lock-step emulated run to the device loop's phase (docs/rig.md).

    python analysis/rig/phase.py --duration 10 --phases 0.0003 0.0005 0.0007 [--gains damped] [--accel-gate 0.15]
"""

import argparse
import json

from teleop_drake.config import load_config
from teleop_drake.hardware.lockstep import run_lockstep
from teleop_drake.simulate import simulate


def _short(loop):
    return {"sat": [round(loop[s]["saturated_fraction"], 4) for s in ("local", "remote")],
            "peak": [round(loop[s]["peak_asked_torque"], 3) for s in ("local", "remote")],
            "mse": [round(x, 6) for x in loop["mse"]]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--phases", type=float, nargs="+", default=[0.0003, 0.0005, 0.0007])
    ap.add_argument("--gains", default=None)
    ap.add_argument("--scenario", default="scenario2")
    ap.add_argument("--no-lockstep", action="store_true")
    ap.add_argument("--accel-gate", type=float, default=0.0, help="eq. (54) gated in both loops (g)")
    args = ap.parse_args()
    for phase in args.phases:
        config = load_config(args.scenario)
        config.simulation.duration = args.duration
        if args.gains:
            config.gains = args.gains
        config.rig.enabled = True
        config.rig.device_phase = phase
        config.rig.accel_gate = args.accel_gate
        row = {"phase": phase, "gains": args.gains or "default", "rig": _short(simulate(config).metrics["loop"])}
        if not args.no_lockstep:
            config = load_config(args.scenario)
            if args.gains:
                config.gains = args.gains
            row["lockstep"] = _short(run_lockstep(config, device_phase=phase, duration=args.duration,
                                                  accel_gate=args.accel_gate)[0]["loop"])
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
