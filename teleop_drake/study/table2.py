"""Table II side by side (issue 3 item 7).

For the paper's nominal and uncertain gains and the synthesised presets: the paper's claim, the
Theorem 1 verdict (as printed), the correct certificate's verdicts and largest certified h at the
paper's mu, the spectral abscissa at the paper's delay bounds, the exact constant round-trip delay
margin, and the scenario-2 simulated outcome.  Plots: spectral abscissa vs round-trip delay, and the
certified (h, mu) region (frozen-inertia strength).

    python analysis/table2.py [--out analysis/out/table2] [--quick] [--no-sim] [--no-plots]

It writes ``table2.md`` (read into REPORT.md by ``teleop_drake.study.report`` when it lies in
``OUT/table2``), ``table2.json`` and the plots.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from .. import outputs
from ..gains import load_gains, preset_names
from ..stability.certificate import certify, h_is_capped, max_certified_h
from ..stability.model import LoopGains
from ..stability.spectrum import delay_margin, vertex_spectra
from ..stability.synthesis import confirm_by_simulation
from ..stability.theorem1 import check_theorem1
from ..stability.uncertainty import DelayBounds, default_uncertainty

ROWS = [  # (preset, system, paper's claim)
    ("paper", "nominal", "Table II nominal: Theorem 1 feasible, asymptotically stable"),
    ("paper-uncertain", "uncertain", "Table II uncertain: Theorem 1 feasible, robustly stable"),
    ("damped", "nominal", "- (docs/errata.md §9 example)"),
    ("certified", "nominal", "- (synthesised)"),
    ("certified-uncertain", "uncertain", "- (synthesised)"),
    ("certified-uncertain-rigorous", "uncertain", "- (synthesised, norm-bounded mismatch)"),
    ("certified-robust", "uncertain", "- (synthesised, norm-bounded mismatch and gravity gradient)"),
]
#: Rows without a (T_l, T_r) abscissa-grid plot: the paper's gains are drawn once (nominal), the errata example not.
NO_GRID_PLOT = ("paper-uncertain", "damped")


def row(preset_name, system, claim, delays, sim=True, quick=False):
    """All judges for one gain set (one table row, as a dict)."""
    gains = LoopGains.from_preset(load_gains(preset_name))
    uncertain = system == "uncertain"
    t1 = check_theorem1(gains, delays, uncertain)
    out = {"preset": preset_name, "gains": gains.label(), "system": system, "claim": claim,
           "theorem1": t1.verdict}
    for strength in ("frozen", "global"):
        out[strength] = certify(gains, strength, delays, uncertain).verdict
    d, _, _ = max_certified_h(gains, "frozen", delays, uncertain, rel_tol=0.05 if quick else 0.02)
    out["frozen_h"] = (d.h_l, d.h_r) if d else (0.0, 0.0)
    out["frozen_h_capped"] = h_is_capped(d, delays)
    if out["global"] == "certified" and not quick:
        d, _, _ = max_certified_h(gains, "global", delays, uncertain, rel_tol=0.05)
        out["global_h"] = (d.h_l, d.h_r) if d else (0.0, 0.0)
        out["global_h_capped"] = h_is_capped(d, delays)
    else:
        out["global_h"] = None
    vs = vertex_spectra(gains, delays.h_l, delays.h_r, uncertain)
    out["abscissa"] = vs.abscissa
    out["round_trip_margin"] = delay_margin(gains, uncertain, tau_max=4.0, rel_tol=1e-2)
    if sim:
        s = confirm_by_simulation(gains, uncertain, duration=20.0 if quick else 60.0)
        out["simulation"] = (f"{s['verdict']}" + (f" ({s.get('end_time', 0):.1f} s)" if s["diverged"] else
                                                  f", final |e| {s['final_error_max']:.2g}, |q_dot| {s['final_speed_max']:.2g}"))
    else:
        out["simulation"] = "not run"
    return out


def markdown(rows, delays) -> str:
    """Table II side by side as a Markdown table."""
    head = (f"Delay bounds h = {delays.h_l:g}/{delays.h_r:g} s, mu = {delays.mu_l:g}/{delays.mu_r:g}.\n\n"
            "| preset | gains (f21, f22, f23, f24) | system | paper's claim | Theorem 1 (as printed) | "
            "frozen-inertia cert. | global cert. | largest certified h (frozen) | largest certified h (global) | "
            "spectral abscissa at (h_l, h_r) | constant round-trip margin | scenario 2 (sim) |\n"
            "|" + "---|" * 12 + "\n")
    lines = []
    for r in rows:
        fh = ("&ge; " if r.get("frozen_h_capped") else "") + f"{r['frozen_h'][0]:.3g}/{r['frozen_h'][1]:.3g}"
        if r["frozen_h"][0] == 0:
            fh = "none (down to 1e-4 x bounds)"
        gh = (("&ge; " if r.get("global_h_capped") else "") + f"{r['global_h'][0]:.3g}/{r['global_h'][1]:.3g}"
              if r["global_h"] else "-")
        rt = f"{r['round_trip_margin']:.3g} s" + (" (>= scan limit)" if r["round_trip_margin"] >= 4.0 else "")
        lines.append(f"| {r['preset']} | {r['gains']} | {r['system']} | {r['claim']} | {r['theorem1']} | "
                     f"{r['frozen']} | {r['global']} | {fh} | {gh} | {r['abscissa']:.4g} | {rt} | {r['simulation']} |")
    return head + "\n".join(lines) + "\n"


def plots(rows, delays, out_dir, quick=False, formats=("png",), titles: bool = False, size: str = "double"):
    """Abscissa vs round-trip delay, certified (h, mu) region, abscissa over the (T_l, T_r) grid.

    In the figures' styles (:mod:`teleop_drake.figure_style`): each gain set its own colour, marker
    and line style, the legend below the panel (never over the data), ``size`` "single" or "double"
    for the two line plots (the grids take one column), no title unless ``titles``; ``formats`` any of
    png, svg, pdf.  Returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    from ..figure_style import ONE_COLUMN, SERIES, figure_width
    from ..plots import STYLE, save_figure

    width = figure_width(size, 2)

    def series(k):
        colour, marker, ls = SERIES[k % len(SERIES)]
        return {"color": colour, "marker": marker, "linestyle": ls, "ms": 3.5}

    def legend(fig, ax):
        handles, labels = ax.get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=1 if width < 5 else 2, frameon=False,
                   fontsize=6.5)

    taus = np.linspace(0.0, 2.0, 9 if quick else 25)
    paths = []
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(width, 2.4 + 0.12 * len(rows)), layout="constrained")
        for k, r in enumerate(rows):
            g = LoopGains.from_preset(load_gains(r["preset"]))
            a = [vertex_spectra(g, t / 2, t / 2, r["system"] == "uncertain").abscissa for t in taus]
            ax.plot(taus, a, label=f"{r['preset']} {r['gains']}", **series(k))
        ax.axhline(0, color="k", lw=0.8)
        ax.axvline(delays.h_l + delays.h_r, color="0.35", ls=":", lw=0.9)
        ax.set_xlabel("constant round-trip delay $T_l + T_r$ [s]")
        ax.set_ylabel("spectral abscissa\n(non-structural) [1/s]")
        ax.set_yscale("symlog", linthresh=1e-2)
        legend(fig, ax)
        if titles:
            ax.set_title("Spectral abscissa vs constant round-trip delay")
        paths += save_figure(fig, os.path.join(out_dir, "abscissa_vs_delay.png"), formats)

        mus = np.array([0.0, 0.3, 0.6, 0.72, 0.9]) if not quick else np.array([0.0, 0.72])
        fig, ax = plt.subplots(figsize=(width, 2.4 + 0.12 * len(rows)), layout="constrained")
        for k, r in enumerate(rows):
            if r["frozen"] != "certified":
                continue
            g = LoopGains.from_preset(load_gains(r["preset"]))
            hs = []
            for mu in mus:
                d, _, _ = max_certified_h(g, "frozen", DelayBounds(delays.h_l, delays.h_r, mu, mu),
                                          r["system"] == "uncertain", rel_tol=0.05)
                hs.append(d.h_l if d else 0.0)
            ax.plot(mus, hs, label=f"{r['preset']} {r['gains']}", **series(k))
        ax.axhline(delays.h_l, color="0.35", ls=":", lw=0.9)
        ax.set_xlabel("delay-rate bound $\\mu$ (both directions)")
        ax.set_ylabel("largest certified $h_l$\n(frozen-inertia) [s]")
        ax.set_yscale("log")
        legend(fig, ax)
        if titles:
            ax.set_title("Certified (h, mu) region")
        paths += save_figure(fig, os.path.join(out_dir, "certified_region.png"), formats)
        # spectral abscissa over the (T_l, T_r) grid for each synthesised set (and the paper's)
        from teleop_drake.stability.spectrum import abscissa_grid

        tv = np.linspace(0.0, 0.8, 5 if quick else 9)
        for r in rows:
            if r["preset"] in NO_GRID_PLOT:
                continue
            g = LoopGains.from_preset(load_gains(r["preset"]))
            grid = np.asarray(abscissa_grid(g, tv, r["system"] == "uncertain"), dtype=float)
            fig, ax = plt.subplots(figsize=(ONE_COLUMN, 2.6), layout="constrained")
            lo, hi = float(np.nanmin(grid)), float(np.nanmax(grid))
            norm = TwoSlopeNorm(0.0, lo, hi) if lo < 0 < hi else None   # the sign is the verdict: white at 0
            im = ax.imshow(grid, origin="lower", extent=[tv[0], tv[-1], tv[0], tv[-1]], aspect="auto",
                           cmap="RdBu_r", norm=norm)
            fig.colorbar(im, ax=ax, label="spectral abscissa [1/s]")
            ax.set_xlabel("$T_r$ [s]")
            ax.set_ylabel("$T_l$ [s]")
            if titles:
                ax.set_title(f"{r['preset']} {r['gains']}", fontsize=7)
            paths += save_figure(fig, os.path.join(out_dir, f"abscissa_grid_{r['preset']}.png"), formats)
    return paths


def main(argv=None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(prog="analysis/table2.py", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join("analysis", "out", "table2"))
    ap.add_argument("--quick", action="store_true", help="coarser bisections and plots, 20 s simulations")
    ap.add_argument("--no-sim", action="store_true")
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    try:
        lock = outputs.open_output_dir(args.out)
    except outputs.OutputError as exc:
        print(f"analysis/table2.py: error: {exc}", file=sys.stderr)
        return 3
    start = time.perf_counter()
    delays = DelayBounds()
    print(default_uncertainty().summary())
    available = set(preset_names())
    rows = []
    for name, system, claim in ROWS:
        if name not in available:
            print(f"(preset {name} not found: run `teleop-drake stability synthesize` first)")
            continue
        rows.append(row(name, system, claim, delays, sim=not args.no_sim, quick=args.quick))
        print(f"  {name}: done ({time.perf_counter() - start:.0f} s)", flush=True)
    table = markdown(rows, delays)
    print(table)
    outputs.write_text(os.path.join(args.out, "table2.md"), table)
    outputs.write_json(os.path.join(args.out, "table2.json"), rows)
    if not args.no_plots:
        for p in plots(rows, delays, args.out, quick=args.quick):
            print("wrote", p)
    print(f"total {time.perf_counter() - start:.0f} s")
    lock.close()
    return 0
