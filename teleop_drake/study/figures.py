"""The study's figures (like the paper's Figs. 3–10 and 13–14), PNG and SVG."""

import os

import numpy as np

from .measures import _fmt, integral_time_constant
from .plan import LONG_SET


def make_figures(records: dict, sets: list, fig_dir: str, formats=("png", "svg")) -> dict:
    """Figures like Figs. 3-10 (both scenarios) and 13-14 (payload); returns {name: [paths]}."""
    from .. import plots

    figs = {}
    labels = [g.label for g in sets]
    for scenario, nums in (("scenario1", (5, 6, 7)), ("scenario2", (8, 9, 10))):
        runs = [records.get(f"table3/{scenario}/{g.key}") for g in sets]
        ok = [(r["arrays"], lab) for r, lab in zip(runs, labels) if r and r["ok"]]
        if not ok:
            continue
        arrays, labs = zip(*ok)
        longest = max(arrays, key=lambda a: a["t"][-1])
        figs[f"{scenario}_delays"] = plots.plot_delays(longest, os.path.join(fig_dir, f"{scenario}_delays.png"), formats)
        figs[f"{scenario}_forces"] = plots.plot_forces(longest, os.path.join(fig_dir, f"{scenario}_forces.png"), formats)
        figs[f"{scenario}_positions"] = plots.plot_positions(
            list(arrays), [f"{lab}" for lab in labs], os.path.join(fig_dir, f"{scenario}_positions.png"), formats)
        figs[f"{scenario}_velocities"] = plots.plot_velocities(
            list(arrays), list(labs), os.path.join(fig_dir, f"{scenario}_velocities.png"), formats)
        figs[f"{scenario}_torques"] = plots.plot_torques(
            list(arrays), list(labs), os.path.join(fig_dir, f"{scenario}_torques.png"), formats)
    runs = [(records.get(f"payload/{g.key}"), g.label) for g in sets]
    ok = [(r["arrays"], lab) for r, lab in runs if r and r["ok"]]
    if ok:
        arrays, labs = zip(*ok)
        figs["payload_positions"] = plots.plot_positions(list(arrays), list(labs),
                                                         os.path.join(fig_dir, "payload_positions.png"), formats)
        figs["payload_velocities"] = plots.plot_velocities(list(arrays), list(labs),
                                                           os.path.join(fig_dir, "payload_velocities.png"), formats)
    lr = records.get("long/certified")
    if lr and lr["ok"]:
        figs["long_error"] = plot_long_error(lr["arrays"], LONG_SET.label,
                                             os.path.join(fig_dir, "long_error.png"), formats)
    return figs


def plot_long_error(arrays: dict, label: str, path: str, formats=("png", "svg")) -> list:
    """max_k |e_k| on a log scale over a long scenario-2 run: the slow integral mode (docs/errata.md §8)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = arrays["t"]
    e = np.abs(arrays["q_l"] - arrays["q_r"])
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for k in range(e.shape[1]):
        ax.semilogy(t, np.maximum(e[:, k], 1e-12), label=f"$|e_{k + 1}|$")
    tc = integral_time_constant(arrays)
    ax.set_title(f"{label}, scenario 2: slow integral mode (fitted τ ≈ {_fmt(tc['time_constant'])} s)", fontsize=10)
    ax.set_xlabel("time [s]"), ax.set_ylabel("position error [rad]"), ax.grid(alpha=0.3, which="both"), ax.legend()
    from ..plots import save_figure

    return save_figure(fig, path, formats)
