"""The study's figures (like the paper's Figs. 3–10 and 13–14), PNG, SVG or PDF, in the styles of
:mod:`teleop_drake.plots` (no titles unless ``titles=True``; ``size`` "single" or "double")."""

import os

import numpy as np

from .measures import _fmt, integral_time_constant
from .plan import LONG_SET


SCENARIO_NAMES = {"scenario1": "Scenario 1 (Section 4.1.1, passive forces)",
                  "scenario2": "Scenario 2 (Section 4.1.2, non-passive forces)",
                  "payload": "Payload (Section 4.2)"}


def run_marks(record: dict, payload: bool = False):
    """:class:`teleop_drake.plots.Marks` of a study record: where it diverged (its metrics), and for
    the payload runs when the payload went on (the first sample with τ_e ≠ 0: in that scenario the
    payload is the only environment force)."""
    from ..plots import Marks

    metrics = record.get("metrics") or {}
    marks = Marks(diverged_at=metrics.get("end_time") if metrics.get("diverged") else None)
    if payload:
        a = record["arrays"]
        on = np.flatnonzero(np.any(np.asarray(a["tau_e"]) != 0, axis=1))
        if on.size:
            marks.events.append((float(a["t"][on[0]]), "payload on"))
    return marks


def _seed(scenario: str) -> int:
    from ..config import load_config

    return load_config(scenario).simulation.seed


def figure_title(scenario: str, what: str, arrays) -> str:
    """'Scenario 2 (…), seed 0, 20 s: what' — the scenario, its seed (the configs' own, as Table III
    uses) and the run length."""
    seed = _seed(scenario)
    length = max(float(a["t"][-1]) for a in arrays)
    return f"{SCENARIO_NAMES.get(scenario, scenario)}, seed {seed}, {length:g} s: {what}"


def make_figures(records: dict, sets: list, fig_dir: str, formats=("png", "svg"), titles: bool = False,
                 size: str = "double") -> dict:
    """Figures like Figs. 3-10 (both scenarios) and 13-14 (payload); returns {name: [paths]}.

    One column per controller (its gains at the column's head), for a two-column page by default
    (``size``: "single" or "double"); a × and "diverged at" where a run diverged; a dotted line where
    the payload goes on.  ``titles``: a title naming the scenario, seed and run length (for slides)."""
    from .. import plots

    kw = {"titles": titles, "size": size}
    figs = {}
    labels = [g.label for g in sets]
    what = {"positions": "joint positions $q_{kl}$ (local), $q_{kr}$ (remote) and errors $e_k = q_{kl} - q_{kr}$",
            "velocities": "joint velocities", "torques": "control torques $\\tau^*_l$, $\\tau^*_r$"}
    for scenario in ("scenario1", "scenario2"):
        runs = [records.get(f"table3/{scenario}/{g.key}") for g in sets]
        ok = [(r, lab) for r, lab in zip(runs, labels) if r and r["ok"]]
        if not ok:
            continue
        recs, labs = zip(*ok)
        arrays = [r["arrays"] for r in recs]
        marks = [run_marks(r) for r in recs]
        longest = max(arrays, key=lambda a: a["t"][-1])
        figs[f"{scenario}_delays"] = plots.plot_delays(
            longest, os.path.join(fig_dir, f"{scenario}_delays.png"), formats,
            title=figure_title(scenario, "delays (cf. Fig. 3)", [longest]), **kw)
        figs[f"{scenario}_forces"] = plots.plot_forces(
            longest, os.path.join(fig_dir, f"{scenario}_forces.png"), formats,
            title=figure_title(scenario, "interaction forces (cf. Fig. 4)", [longest]), **kw)
        for kind, plot in (("positions", plots.plot_positions), ("velocities", plots.plot_velocities),
                           ("torques", plots.plot_torques)):
            figs[f"{scenario}_{kind}"] = plot(list(arrays), list(labs), os.path.join(fig_dir, f"{scenario}_{kind}.png"),
                                              formats, title=figure_title(scenario, what[kind], arrays), marks=marks,
                                              **kw)
    runs = [(records.get(f"payload/{g.key}"), g.label) for g in sets]
    ok = [(r, lab) for r, lab in runs if r and r["ok"]]
    if ok:
        recs, labs = zip(*ok)
        arrays = [r["arrays"] for r in recs]
        marks = [run_marks(r, payload=True) for r in recs]
        for kind, plot in (("positions", plots.plot_positions), ("velocities", plots.plot_velocities)):
            figs[f"payload_{kind}"] = plot(list(arrays), list(labs), os.path.join(fig_dir, f"payload_{kind}.png"),
                                           formats, title=figure_title("payload", what[kind], arrays), marks=marks,
                                           **kw)
    lr = records.get("long/certified")
    if lr and lr["ok"]:
        figs["long_error"] = plot_long_error(lr["arrays"], LONG_SET.label,
                                             os.path.join(fig_dir, "long_error.png"), formats, **kw)
    return figs


def plot_long_error(arrays: dict, label: str, path: str, formats=("png", "svg"), titles: bool = False,
                    size: str = "double") -> list:
    """max_k |e_k| on a log scale over a long scenario-2 run: the slow integral mode (docs/errata.md §8)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..figure_style import ERRORS, figure_width, style_of
    from ..plots import STYLE, finish, wrap

    t = arrays["t"]
    e = np.abs(arrays["q_l"] - arrays["q_r"])
    width = figure_width(size, 2)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(width, 2.2), layout="constrained")
        handles = [ax.semilogy(t, np.maximum(e[:, k], 1e-12), **style_of(ERRORS, k))[0] for k in range(e.shape[1])]
        tc = integral_time_constant(arrays)
        if titles:
            ax.set_title(wrap(f"{SCENARIO_NAMES['scenario2']}, seed {_seed('scenario2')}, {t[-1]:g} s: "
                              f"{label}; slow integral mode (fitted τ ≈ {_fmt(tc['time_constant'])} s)",
                              int(width * 14)))
        ax.set_xlabel("time [s]"), ax.set_ylabel("$|e_k| = |q_{kl} - q_{kr}|$ [rad]")
        ax.grid(alpha=0.3, which="both")
        fig.legend(handles, [f"$|e_{k + 1}|$" for k in range(e.shape[1])], loc="outside lower center",
                   ncol=e.shape[1], frameon=False)
    return finish(fig, path, formats)
