"""The cause of the rig's saturation, one factor at a time: the host's computation delay (docs/rig.md,
"The computation delay's cliff").  Rig-mode ``simulate`` of scenario 2 with the default gains, 10 s,
seed 0, with ``rig.computation_delay`` swept and nothing else changed (periods at tau_max after the ramp,
peak torque asked), beside the exact sampled map's spectral radius of the held 200 Hz loop at the same
t_c (:func:`teleop_drake.stability.sampled.exact_radius`; the structural eigenvalue 1 removed) at the
worst corner of the inertia box and at the nominal masses.  Writes the rows (JSON, written after each
one) and docs/images/rig_computation_delay.png.

    python analysis/rig/computation_delay.py --out analysis/rig/out/computation_delay
    python analysis/rig/computation_delay.py --out analysis/rig/out/computation_delay --figure-only
"""

import argparse
import json
import os

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from teleop_drake import figure_style as fs  # noqa: E402

DELAYS_MS = (0.0, 1.0, 2.0, 2.5, 3.0, 3.25, 3.5, 3.75, 4.0, 4.5)


def radii(t_c: float) -> dict:
    """Exact sampled radius at the worst corner of the uncertain inertia box and at the nominal masses."""
    from teleop_drake.config import load_config
    from teleop_drake.gains import load_gains
    from teleop_drake.stability.model import LoopGains
    from teleop_drake.stability.sampled import exact_radius
    from teleop_drake.stability.uncertainty import compute_uncertainty

    cfg = load_config("scenario2")
    g = LoopGains.from_preset(load_gains(cfg.gains))
    unc = compute_uncertainty(cfg.arm)
    eps = unc.mass_fraction
    Ts = 1.0 / cfg.rig.rate
    worst = max(exact_radius(g, t, t, Ts, t_c, 0, 0, (b, b)) for t in unc.theta_range(True)
                for b in (1 / (1 + eps), 1 / (1 - eps)))
    nominal = max(exact_radius(g, t, t, Ts, t_c, 0, 0) for t in unc.theta_range(False))
    return {"worst_corner": worst, "nominal": nominal}


def sweep(out: str, duration: float) -> dict:
    from teleop_drake.config import load_config
    from teleop_drake.gains import load_gains
    from teleop_drake.stability.model import LoopGains
    from teleop_drake.stability.rig_synthesis import rig_run

    rows = []
    path = os.path.join(out, "computation_delay.json")
    for ms in DELAYS_MS:
        cfg = load_config("scenario2")
        cfg.rig.computation_delay = ms * 1e-3
        r = rig_run(cfg, LoopGains.from_preset(load_gains(cfg.gains)), duration)
        row = {"t_c_ms": ms, "saturated_fraction": r["saturated_fraction"], "peak_asked_torque": r["peak_asked_torque"],
               "mse": r["mse"], "failure": r["failure"], "radius": radii(ms * 1e-3)}
        rows.append(row)
        print(f"t_c {ms:g} ms: at tau_max {100 * row['saturated_fraction'][0]:.2f} / "
              f"{100 * row['saturated_fraction'][1]:.2f} %, peak asked {row['peak_asked_torque'][0]:.3g} / "
              f"{row['peak_asked_torque'][1]:.3g} N m, exact radius {row['radius']['worst_corner']:.4f} (worst corner) / "
              f"{row['radius']['nominal']:.4f} (nominal)", flush=True)
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            json.dump({"partial": ms != DELAYS_MS[-1], "scenario": "scenario2", "duration": duration, "seed": 0,
                       "rows": rows}, f, indent=1)
        os.replace(tmp, path)
    return {"rows": rows}


def figure(res: dict, path: str, size: str = "single") -> None:
    """Left axis: periods at tau_max after the ramp (remote, local) against t_c; right axis: the exact
    radius (worst corner, nominal masses) with 1 drawn."""
    rows = res["rows"]
    x = [r["t_c_ms"] for r in rows]
    plt.rcParams.update({"font.size": 7})
    fig, ax = plt.subplots(figsize=(fs.SIZES[size], 2.4), constrained_layout=True)
    for k, (side, (c, ls)) in enumerate((("local", fs.LOCAL), ("remote", fs.REMOTE))):
        ax.plot(x, [100 * r["saturated_fraction"][k] for r in rows], ls, color=c, marker="os"[k], ms=4,
                label=f"rig mode, {side}: periods at tau_max (%)")
    ax.set_xlabel("host computation delay t_c (ms), control period 5 ms")
    ax.set_ylabel("periods at tau_max after the ramp (%)")
    right = ax.twinx()
    for key, (c, m), name in (("worst_corner", fs.SERIES[2][:2], "exact radius, worst inertia corner"),
                              ("nominal", fs.SERIES[3][:2], "exact radius, nominal masses")):
        right.plot(x, [r["radius"][key] for r in rows], m, color=c, ms=4, ls=":", label=name)
    right.axhline(1.0, color=fs.EVENT, lw=0.8)
    right.set_ylabel("spectral radius of the held loop (1 = limit)")
    lines = ax.get_legend_handles_labels()
    more = right.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], fontsize=6, loc="upper left")
    fig.savefig(path, dpi=200)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join("analysis", "rig", "out", "computation_delay"))
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--figure", default=os.path.join("docs", "images", "rig_computation_delay.png"))
    ap.add_argument("--figure-only", action="store_true")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    if args.figure_only:
        with open(os.path.join(args.out, "computation_delay.json")) as f:
            res = json.load(f)
    else:
        res = sweep(args.out, args.duration)
    figure(res, args.figure)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
