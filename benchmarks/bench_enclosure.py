"""Figures of the rigorous inertia enclosure (docs/theory.md §5.5) and the n-joint global certificate
(docs/theory.md §3): enclosure time, cells and bounds against the sampled extremes for the built-in
2-link arm and the 3-DOF URDF arm, and the 3-DOF global certificate's time.  Prints the machine load.

    python benchmarks/bench_enclosure.py [--tol 1e-4] [--global]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from teleop_drake.arm import ArmConfig, make_arm_plant  # noqa: E402
from teleop_drake.stability.enclosure import arm_enclosure  # noqa: E402

URDF = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "teleop_drake", "models",
                    "three_link_arm.urdf")


def main() -> None:
    """Print the enclosure figures (and, with --global, the 3-DOF global certificate's)."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--global", dest="glob", action="store_true")
    args = ap.parse_args()
    print(f"load average: {os.getloadavg()}")
    for name, cfg in (("2-link", ArmConfig()), ("3-DOF", ArmConfig(model_file=URDF))):
        plant = make_arm_plant(cfg)
        enc = arm_enclosure(plant, 0.1, 1.5, rel_tol=args.tol)
        print(f"{name}: {enc.seconds:.2f} s, eig M in [{enc.lam[0]:.7g}, {enc.lam[1]:.7g}] vs sampled "
              f"[{enc.lam_sampled[0]:.7g}, {enc.lam_sampled[1]:.7g}]; delta_C <= {enc.delta_C:.5g} (sampled "
              f"{enc.delta_C_sampled:.5g}); ||K_g|| <= {enc.gravity_gradient:.5g} (sampled "
              f"{enc.gravity_gradient_sampled:.5g}); converged {enc.converged}")
        for r in enc.results:
            print(f"    {r.name}: {r.cells} cells, active variables {r.active}, gap {r.gap:.2e}")
    if args.glob:
        from teleop_drake.stability.certificate import certify
        from teleop_drake.stability.model import LoopGains
        from teleop_drake.stability.uncertainty import compute_uncertainty

        unc = compute_uncertainty(ArmConfig(model_file=URDF))
        for uncertain in (False, True):
            t = time.perf_counter()
            r = certify(LoopGains.symmetric(-3, -200, -0.05, -0.3), "global", uncertain=uncertain, unc=unc)
            print(f"3-DOF global ({'uncertain' if uncertain else 'nominal'}): {r.verdict} in "
                  f"{time.perf_counter() - t:.1f} s [{r.detail}]")


if __name__ == "__main__":
    main()
