"""Figures like the paper's Figs. 3-10 and 13-14, from one or more runs side by side.

Every function takes a list of runs (``SimResult`` or dicts of trajectory arrays) with labels
and draws one panel column per run, as the paper puts each controller in its own panel.
"""

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _arrays(run) -> dict:
    return run.arrays() if hasattr(run, "arrays") else run


def save_figure(fig, path: str, formats=("png",)) -> list:
    """Save fig as path with each extension in formats (dirs created), close it; returns the paths."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    base, _ = os.path.splitext(path)
    paths = []
    for fmt in formats:
        p = f"{base}.{fmt}"
        fig.savefig(p, dpi=120, bbox_inches="tight")
        paths.append(p)
    plt.close(fig)
    return paths


def _columns(runs, rows, height=2.4):
    fig, axes = plt.subplots(rows, len(runs), figsize=(5.2 * len(runs), height * rows),
                             squeeze=False, sharex="col")
    return fig, axes


def plot_delays(run, path, formats=("png",)):
    """Fig. 3: forward T_l(t) and backward T_r(t) delays."""
    a = _arrays(run)
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(a["t"], a["T_l"], label="forward $T_l$ (local→remote)")
    ax.plot(a["t"], a["T_r"], label="backward $T_r$ (remote→local)")
    ax.set_xlabel("time [s]"), ax.set_ylabel("delay [s]"), ax.legend(), ax.grid(alpha=0.3)
    ax.set_title("Communication delays (cf. Fig. 3)")
    return save_figure(fig, path, formats)


def plot_forces(run, path, formats=("png",)):
    """Fig. 4: the interaction forces τ_h (human, local) and τ_e (environment, remote)."""
    a = _arrays(run)
    n = a["tau_h"].shape[1]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3), sharey=True)
    for ax, key, title in zip(axes, ("tau_h", "tau_e"), ("human $\\tau_h$", "environment $\\tau_e$")):
        for j in range(n):
            ax.plot(a["t"], a[key][:, j], label=f"joint {j + 1}")
        ax.set_title(f"{title} (cf. Fig. 4)"), ax.set_xlabel("time [s]"), ax.grid(alpha=0.3)
    axes[0].set_ylabel("torque [N·m]"), axes[0].legend()
    return save_figure(fig, path, formats)


def plot_positions(runs, labels, path, formats=("png",)):
    """Figs. 5/8/13: joint positions of both arms and the errors e_k = q_kl − q_kr, one column per run."""
    n = _arrays(runs[0])["q_l"].shape[1]
    fig, axes = _columns(runs, n + 1)
    for c, (run, label) in enumerate(zip(runs, labels)):
        a = _arrays(run)
        for j in range(n):
            ax = axes[j, c]
            ax.plot(a["t"], a["q_l"][:, j], label=f"$q_{{{j + 1}l}}$ local")
            ax.plot(a["t"], a["q_r"][:, j], "--", label=f"$q_{{{j + 1}r}}$ remote")
            ax.set_ylabel(f"joint {j + 1} [rad]"), ax.grid(alpha=0.3), ax.legend(fontsize=7)
        ax = axes[n, c]
        for j in range(n):
            ax.plot(a["t"], a["q_l"][:, j] - a["q_r"][:, j], label=f"$e_{j + 1}$")
        ax.set_ylabel("error [rad]"), ax.set_xlabel("time [s]"), ax.grid(alpha=0.3), ax.legend(fontsize=7)
        axes[0, c].set_title(label)
    return save_figure(fig, path, formats)


def plot_velocities(runs, labels, path, formats=("png",)):
    """Figs. 6/9/14: joint velocities of both arms, one column per run."""
    n = _arrays(runs[0])["v_l"].shape[1]
    fig, axes = _columns(runs, n)
    for c, (run, label) in enumerate(zip(runs, labels)):
        a = _arrays(run)
        for j in range(n):
            ax = axes[j, c]
            ax.plot(a["t"], a["v_l"][:, j], label="local")
            ax.plot(a["t"], a["v_r"][:, j], "--", label="remote")
            ax.set_ylabel(f"$\\dot q_{j + 1}$ [rad/s]"), ax.grid(alpha=0.3), ax.legend(fontsize=7)
        axes[-1, c].set_xlabel("time [s]")
        axes[0, c].set_title(label)
    return save_figure(fig, path, formats)


def plot_torques(runs, labels, path, formats=("png",)):
    """Figs. 7/10: control torques τ*_l, τ*_r, one column per run."""
    n = _arrays(runs[0])["tau_l"].shape[1]
    fig, axes = _columns(runs, 2)
    for c, (run, label) in enumerate(zip(runs, labels)):
        a = _arrays(run)
        for r, (key, name) in enumerate((("tau_l", "local $\\tau^*_l$"), ("tau_r", "remote $\\tau^*_r$"))):
            ax = axes[r, c]
            for j in range(n):
                ax.plot(a["t"], a[key][:, j], label=f"joint {j + 1}")
            ax.set_ylabel(f"{name} [N·m]"), ax.grid(alpha=0.3), ax.legend(fontsize=7)
        axes[-1, c].set_xlabel("time [s]")
        axes[0, c].set_title(label)
    return save_figure(fig, path, formats)


def plot_run(run, out_dir, label=None, formats=("png",)) -> list:
    """All figures of one run into out_dir (delays, forces, positions, velocities, torques)."""
    label = label or "run"
    paths = plot_delays(run, os.path.join(out_dir, "delays.png"), formats)
    a = _arrays(run)
    if np.any(a["tau_h"]) or np.any(a["tau_e"]):
        paths += plot_forces(run, os.path.join(out_dir, "forces.png"), formats)
    paths += plot_positions([run], [label], os.path.join(out_dir, "positions.png"), formats)
    paths += plot_velocities([run], [label], os.path.join(out_dir, "velocities.png"), formats)
    paths += plot_torques([run], [label], os.path.join(out_dir, "torques.png"), formats)
    return paths
