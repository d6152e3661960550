"""docs/images/rig_saturation.png from analysis/rig/factors.py's output (docs/rig.md).

    python analysis/rig/figure.py --data analysis/rig/out/factors analysis/rig/out/factors_extra analysis/rig/out/factors_gate \
        --out docs/images/rig_saturation.png
"""

import argparse
import json
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", nargs="+", default=[os.path.join("analysis", "rig", "out", "factors")],
                    help="factors.py output directories (rows concatenated; traces from the first)")
    ap.add_argument("--out", default=os.path.join("docs", "images", "rig_saturation.png"))
    ap.add_argument("--table", action="store_true", help="also print the rows as a markdown table")
    args = ap.parse_args()
    rows = []
    for directory in args.data:
        with open(os.path.join(directory, "factors.json")) as f:
            rows += json.load(f)
    traces = np.load(os.path.join(args.data[0], "traces.npz"))
    fig, (bars, trace, torque) = plt.subplots(1, 3, figsize=(17, 5.2), gridspec_kw={"width_ratios": [1.25, 1, 1]})
    labels = [r["factor"] for r in rows]
    local = np.array([r["saturated"][0] for r in rows]) * 100
    remote = np.array([r["saturated"][1] for r in rows]) * 100
    peak = np.array([max(r["peak_asked"]) for r in rows])
    y = np.arange(len(rows))[::-1]
    bars.barh(y + 0.18, local, height=0.36, color="tab:orange", label="local")
    bars.barh(y - 0.18, remote, height=0.36, color="tab:blue", label="remote")
    for yi, a, b, pk in zip(y, local, remote, peak):
        bars.text(max(a, b) + 0.3, yi, f"{a:.2f} / {b:.2f} %  (peak {pk:.2f} N·m)", va="center", fontsize=7)
    bars.set_yticks(y, labels, fontsize=7)
    bars.set_xlabel("periods at tau_max after the ramp (%), local / remote")
    bars.set_xlim(0, max(max(local.max(), remote.max()) * 1.7, 1.0))
    bars.legend(fontsize=8, loc="lower right")
    bars.set_title("rig mode, scenario 2, default gains, 10 s: one factor at a time", fontsize=9)
    window = (0.45, 1.2)
    for key, label, style in (("row0", "full rig: estimate (eq. (54))", "tab:red"),
                              ("row2", "estimator off: sampled true state", "tab:green")):
        t, x = traces[f"{key}_t"], traces[f"{key}_x"]
        m = (t >= window[0]) & (t <= window[1])
        trace.step(t[m], x[m, 0], where="post", color=style, label=label)
    tt, qt = traces["row0_truth_t"], traces["row0_truth_q_r"]
    m = (tt >= window[0]) & (tt <= window[1])
    trace.plot(tt[m], qt[m, 0], color="k", lw=1.0, label="full rig: true q_r1")
    trace.set_xlabel("t (s); the arms are let go at 0.5005 s")
    trace.set_ylabel("remote joint 1 (rad)")
    trace.legend(fontsize=8)
    trace.set_title("the estimate under the release's accelerations", fontsize=9)
    for key, label, style in (("row0", "full rig", "tab:red"), ("row2", "estimator off", "tab:green"),
                              ("row9", "f22 = -100", "tab:purple")):
        t, sent = traces[f"{key}_t"], traces[f"{key}_sent"]
        m = (t >= window[0]) & (t <= window[1])
        torque.step(t[m], sent[m, 0], where="post", color=style, label=label, lw=1.0)
    torque.axhline(1.0, color="gray", ls=":", lw=0.8)
    torque.axhline(-1.0, color="gray", ls=":", lw=0.8)
    torque.set_xlabel("t (s)")
    torque.set_ylabel("remote joint 1: torque sent (N·m), tau_max dotted")
    torque.legend(fontsize=8)
    torque.set_title("what the host sends", fontsize=9)
    if args.table:
        print("| factor (one change from the full rig) | at `tau_max` local / remote (%) | remote, in 0.5-1.5 s / after (%) "
              "| peak asked local / remote (N·m) | MSE of the estimates (rad²) | MSE of the true states (rad²) "
              "| largest remote estimate error, joint 1 (rad) |")
        print("|---|---|---|---|---|---|---|")
        for r in rows:
            pct = lambda v: " / ".join(f"{x * 100:.2f}" for x in v)  # noqa: E731
            num = lambda v: " / ".join(f"{x:.3g}" for x in v)  # noqa: E731
            print(f"| {r['factor']} | {pct(r['saturated'])} | {r['saturated_release_window'][1] * 100:.1f} / "
                  f"{r['saturated_after_1.5s'][1] * 100:.1f} | {num(r['peak_asked'])} | {num(r['mse_estimates'])} | "
                  f"{num(r['mse_true'])} | {r['max_estimate_error_j1']['remote']:.3g} |")
    fig.tight_layout()
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
