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
    args = ap.parse_args()
    rows = []
    for directory in args.data:
        with open(os.path.join(directory, "factors.json")) as f:
            rows += json.load(f)
    traces = np.load(os.path.join(args.data[0], "traces.npz"))
    fig, (bars, trace, torque) = plt.subplots(1, 3, figsize=(17, 5.2), gridspec_kw={"width_ratios": [1.25, 1, 1]})
    labels = [r["factor"] for r in rows]
    remote = np.array([r["saturated"][1] for r in rows]) * 100
    peak = np.array([r["peak_asked"][1] for r in rows])
    y = np.arange(len(rows))[::-1]
    bars.barh(y, remote, color=["tab:red" if i == 0 else "tab:blue" for i in range(len(rows))])
    for yi, s, pk in zip(y, remote, peak):
        bars.text(s + 0.05, yi, f"{s:.2f} %  (peak {pk:.2f} N·m)", va="center", fontsize=8)
    bars.set_yticks(y, labels, fontsize=8)
    bars.set_xlabel("remote arm: periods at tau_max after the ramp (%)")
    bars.set_xlim(0, max(remote.max() * 1.6, 1.0))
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
    fig.tight_layout()
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
