"""``teleop-drake reproduce``: the paper's comparative study (Section 4) regenerated into one report.

Produces, in ``--out`` (default ``analysis/out``):

* **Table III side by side** -- scenario 1 (S = D = I) and scenario 2 (S = D = 0), each with the
  paper's IDA-PBC gains (Table II, as printed), the P+d rival (eqs. 52-53) and the project's
  certified gains (a ``certified*`` gain preset if one exists, else ``damped``, labelled "not yet
  certified"); the paper's printed numbers in the same table, and verdicts on the paper's claims.
* **The payload experiment** (Section 4.2 in simulation; Figs. 13-14).
* **Figures** PNG + SVG like Figs. 3-10 and 13-14, and the Monte Carlo plot.
* **Monte Carlo robustness** (masses ±10 %, fresh random delays; default 200 draws) through a
  ``concurrent.futures.Executor`` (local process pool, or Dask with ``--scheduler``).
* ``REPORT.md`` with Markdown tables, figure links, the git commit and the exact command line.

``--quick`` shortens every run (and uses 4 Monte Carlo draws) so the whole study finishes in under
two minutes on a 2-core machine; it is what CI runs.  Every number in the report comes from the
simulations of this invocation, except the paper's printed numbers, which are labelled as such.
"""

import copy
import dataclasses as dc
import datetime
import glob
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time

import numpy as np

from . import montecarlo as mc

#: Table III of the paper, as printed (scenario 1): MSE(e1), MSE(e2), max|e1|, max|e2| (strings as printed).
PAPER_TABLE3 = {
    "pd": ("18.00", "2.299", "4.600", "1.802"),
    "ida-pbc": ("0.076", "0.009", "2.593", "0.845"),
}


@dc.dataclass
class GainSet:
    """One column of the comparison: a controller with its gains and the label used everywhere."""

    key: str          # "paper", "pd" or "certified"
    label: str        # shown in tables and figure titles
    controller: str   # "ida-pbc" | "pd"
    gains: str        # IDA-PBC preset name (ignored for P+d)
    note: str = ""


def certified_preset() -> tuple:
    """(preset name, is_certified): a ``certified*`` preset if the stability synthesis has added one
    (``certified-uncertain`` first: it covers the ±10 % mass draws), else ``("damped", False)``
    (errata item 9's gains, labelled not yet certified)."""
    from .gains import preset_names

    names = preset_names()
    for preferred in ("certified-uncertain", "certified"):  # the uncertain one covers the ±10 % masses
        if preferred in names:
            return preferred, True
    certified = sorted(n for n in names if n.startswith("certified"))
    if certified:
        return certified[0], True
    return "damped", False


def _gains_text(preset: str) -> str:
    from .gains import load_gains

    g = load_gains(preset).local
    vals = [g.position, g.damping, g.coupling, g.integral]
    return "f21..f24 = f55..f58 = " + ", ".join(_fmt(v[0]) if len(v) == 1 else str(v) for v in vals) + " (× I)"


def gain_sets() -> list:
    """The controllers of the comparison: paper gains (Table II), P+d (eqs. 52-53), and the project's
    certified gains (``certified-uncertain`` as the main set, plus ``certified`` for nominal masses when
    both exist), or the ``damped`` preset labelled "not yet certified" when none exists."""
    from .gains import load_gains, preset_names

    sets = [GainSet("paper", "IDA-PBC, paper gains (Table II as printed)", "ida-pbc", "paper",
                    "Table II, nominal system; " + _gains_text("paper")),
            GainSet("pd", "P+d (Islam et al., eqs. 52-53)", "pd", "paper", "k_p = 1.5 I, k_d = 0.5 I")]
    name, certified = certified_preset()
    if not certified:
        sets.append(GainSet("certified", "IDA-PBC, damped gains (not yet certified)", "ida-pbc", "damped",
                            "errata item 9's gains; no certified preset exists yet; " + _gains_text("damped")))
        return sets
    sets.append(GainSet("certified", f"IDA-PBC, {name} gains", "ida-pbc", name,
                        _gains_text(name) + "; " + load_gains(name).certificate))
    same = "certified" in preset_names() and name == "certified-uncertain" and (
        load_gains("certified").local == load_gains(name).local and load_gains("certified").remote == load_gains(name).remote)
    if same:
        sets[-1].note += "; the `certified` (nominal) preset has the same gains"
    elif name == "certified-uncertain" and "certified" in preset_names():
        sets.append(GainSet("certified-nominal", "IDA-PBC, certified gains (nominal system)", "ida-pbc", "certified",
                            _gains_text("certified") + "; " + load_gains("certified").certificate))
    return sets


@dc.dataclass
class Plan:
    """Durations and sizes of one reproduction (``quick`` shortens everything for CI)."""

    quick: bool = False
    table3_duration: dict = dc.field(default_factory=lambda: {"scenario1": None, "scenario2": None})
    payload_t_on: float | None = None
    payload_duration: float | None = None
    mc_runs: int = 200
    mc_scenario: str = "scenario2"
    mc_duration: float | None = None
    mc_base_seed: int = 1000
    long_duration: float | None = 1200.0

    @classmethod
    def make(cls, quick: bool, runs: int | None = None, mc_scenario: str = "scenario2",
             mc_duration: float | None = None, long_duration: float | None = -1.0) -> "Plan":
        """The quick (CI, < 2 min) or full plan; ``runs``/``mc_*`` override the Monte Carlo part."""
        if quick:
            plan = cls(quick=True, table3_duration={"scenario1": 8.0, "scenario2": 20.0},
                       payload_t_on=10.0, payload_duration=20.0, mc_runs=4, mc_duration=60.0,
                       long_duration=None)
        else:
            plan = cls()
        if runs is not None:
            plan.mc_runs = int(runs)
        plan.mc_scenario = mc_scenario
        if mc_duration is not None:
            plan.mc_duration = mc_duration
        if long_duration is None or long_duration >= 0:
            plan.long_duration = long_duration or None
        return plan


def _config(scenario: str, gs: GainSet, duration: float | None = None):
    from .config import load_config

    config = copy.deepcopy(load_config(scenario))
    config.controller = gs.controller
    if gs.controller == "ida-pbc":
        config.gains = gs.gains
    if duration is not None:
        config.simulation.duration = float(duration)
    config.name = f"{scenario}/{gs.key}"
    return config


def table3_tasks(plan: Plan, sets: list) -> list:
    """Tasks for Table III: scenario 1 and 2 × the gain sets (seed 0 = the configs' seed, with arrays)."""
    tasks = [mc.Task(label=f"table3/{scenario}/{gs.key}", config=_config(scenario, gs, plan.table3_duration[scenario]),
                     keep_arrays=True, name=f"Table III {scenario} {gs.label}")
             for scenario in ("scenario1", "scenario2") for gs in sets]
    for t in tasks:
        t.config = mc.gains_snapshot(t.config)
    return tasks


def payload_tasks(plan: Plan, sets: list) -> list:
    """Tasks for the Section 4.2 payload experiment (Figs. 13-14): every gain set, payload 60-140 s."""
    tasks = []
    for gs in sets:
        config = _config("payload", gs, plan.payload_duration)
        if plan.payload_t_on is not None:
            config.payload.t_on = plan.payload_t_on
        config.payload.t_off = max(config.payload.t_off, config.simulation.duration)
        tasks.append(mc.Task(label=f"payload/{gs.key}", config=mc.gains_snapshot(config), keep_arrays=True,
                             name=f"payload {gs.label}"))
    return tasks


LONG_SET = GainSet("long", "IDA-PBC, damped gains (f24 = f58 = -0.01 as in Table II)", "ida-pbc", "damped")


def long_task(plan: Plan, sets: list):
    """A long scenario-2 run with the paper's integral gain f24 = f58 = -0.01 (the ``damped`` preset,
    which does not diverge) to measure the slow integral mode (errata 8)."""
    if not plan.long_duration:
        return None
    config = _config("scenario2", LONG_SET, plan.long_duration)
    config.simulation.log_period = 0.1
    return mc.Task(label="long/certified", config=mc.gains_snapshot(config), keep_arrays=True,
                   name=f"long {LONG_SET.label}")


def monte_carlo_configs(plan: Plan, sets: list) -> dict:
    """Monte Carlo configs per gain set (``plan.mc_scenario``, shortened in quick mode)."""
    return {gs.label: _config(plan.mc_scenario, gs, plan.mc_duration) for gs in sets}


# --------------------------------------------------------------------------------------------------
# Analysis of the runs

def _fmt(x, digits=3):
    if x is None:
        return "n/a"
    if isinstance(x, (list, tuple)):
        return ", ".join(_fmt(v, digits) for v in x)
    if not math.isfinite(x):
        return str(x)
    return f"{x:.{digits}g}"


def window_metrics(arrays: dict, t0: float, t1: float, tail: float = 1.0) -> dict:
    """Errors and speeds of a run inside [t0, t1] (used for the payload experiment's two phases)."""
    t = arrays["t"]
    sel = (t >= t0) & (t <= t1)
    if not sel.any():
        return {"samples": 0}
    e = arrays["q_l"][sel] - arrays["q_r"][sel]
    v = np.abs(np.concatenate([arrays["v_l"][sel], arrays["v_r"][sel]], axis=1))
    ts = t[sel]
    end = ts >= ts[-1] - tail
    q_r = arrays["q_r"][sel]
    return {"samples": int(sel.sum()), "t_end": float(ts[-1]),
            "max_abs_error": [float(x) for x in np.max(np.abs(e), axis=0)],
            "final_error_max": float(np.max(np.abs(e[end]))),
            "final_speed_max": float(np.max(v[end])),
            "q_r_start": [float(x) for x in q_r[0]], "q_r_end": [float(x) for x in q_r[-1]],
            "q_r_drop": [float(x) for x in q_r[-1] - q_r[0]],
            "max_drop": float(np.max(np.abs(q_r - q_r[0])))}


def drift_metrics(arrays: dict) -> dict:
    """Final absolute position and mean speed over the last 20 % of a run (the P+d drift of Figs. 8-9)."""
    t = arrays["t"]
    tail = t >= t[0] + 0.8 * (t[-1] - t[0])
    q = np.concatenate([arrays["q_l"], arrays["q_r"]], axis=1)
    v = np.concatenate([arrays["v_l"], arrays["v_r"]], axis=1)
    return {"final_abs_q_max": float(np.max(np.abs(q[-1]))),
            "tail_mean_abs_speed": float(np.mean(np.abs(v[tail]))),
            "tail_position_change": float(np.max(np.abs(q[tail][-1] - q[tail][0])))}


def integral_time_constant(arrays: dict, t_start: float = 60.0) -> dict:
    """Decay of max_k |e_k| after ``t_start`` (forces constant there), fitted on a log scale while
    the error is above 1e-5 rad (errata 8), and the time after which it stays below E_TOL."""
    from .metrics import E_TOL

    t = arrays["t"]
    e = np.max(np.abs(arrays["q_l"] - arrays["q_r"]), axis=1)
    sel = (t >= t_start) & (e > 1e-5) & np.isfinite(e)
    if sel.sum() < 10:
        return {"rate": float("nan"), "time_constant": float("nan"), "e_start": float("nan"),
                "e_end": float(e[-1]) if len(e) else float("nan"), "t_converged": float("nan")}
    slope, _ = np.polyfit(t[sel], np.log(e[sel]), 1)
    above = np.nonzero(e > E_TOL)[0]
    t_conv = float(t[above[-1] + 1]) if len(above) and above[-1] + 1 < len(t) else (
        float(t[0]) if not len(above) else float("nan"))
    return {"rate": float(slope), "time_constant": float(-1.0 / slope) if slope < 0 else float("inf"),
            "e_start": float(e[sel][0]), "e_end": float(e[-1]), "t_end": float(t[-1]), "t_converged": t_conv}


def table3_markdown(records: dict, sets: list) -> str:
    """Table III side by side (ours for both scenarios + the paper's printed scenario-1 numbers)."""
    head = ("| scenario | controller / gains | MSE(e1) [rad²] | MSE(e2) [rad²] | max abs e1 [rad] | max abs e2 [rad] "
            "| final max abs e [rad] | final max abs q̇ [rad/s] | final max abs q [rad] | simulated [s] | verdict |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for scenario, title in (("scenario1", "1 (S = D = I)"), ("scenario2", "2 (S = D = 0)")):
        for gs in sets:
            r = records.get(f"table3/{scenario}/{gs.key}")
            if r is None or not r["ok"]:
                err = (r or {}).get("error", "not run").strip().splitlines()[-1:] or ["failed"]
                lines.append(f"| {title} | {gs.label} | failed | | | | | | | | run failed: {err[0]} |")
                continue
            m = r["metrics"]
            d = drift_metrics(r["arrays"])
            verdict = _md_escape(m["verdict"] + (f" ({m['diverged_reason']})" if m["diverged"] else ""))
            lines.append(f"| {title} | {gs.label} | {_fmt(m['mse'][0])} | {_fmt(m['mse'][1])} "
                         f"| {_fmt(m['max_abs_error'][0])} | {_fmt(m['max_abs_error'][1])} "
                         f"| {_fmt(m['final_error_max'])} | {_fmt(m['final_speed_max'])} "
                         f"| {_fmt(d['final_abs_q_max'])} | {m['end_time']:.1f} | {verdict} |")
        if scenario == "scenario1":
            for key, label in (("ida-pbc", "**paper's Table III: proposed method**"),
                               ("pd", "**paper's Table III: Islam et al.**")):
                p = PAPER_TABLE3[key]
                lines.append(f"| 1 (paper, as printed) | {label} | {p[0]} | {p[1]} | {p[2]} | {p[3]} | | | | | |")
    return "\n".join(lines)


def _kinds(counts: dict) -> str:
    return ", ".join(f"{k}: {v}" for k, v in counts.items()) or "none"


def _get(records, key):
    r = records.get(key)
    return r if r is not None and r["ok"] else None


def assess_claims(records: dict, mc_summary: dict, sets: list, plan: Plan) -> list:
    """Plain verdicts on the paper's claims (Section 4.1-4.2, Table III), each from the runs above.

    Returns dicts with ``claim`` (paraphrased, with where it is made), ``verdict``
    (holds / does not hold / partly / not checked) and ``evidence``.
    """
    from .metrics import E_TOL, V_TOL

    labels = {g.key: g.label for g in sets}
    out = []

    def add(claim, verdict, evidence):
        out.append({"claim": claim, "verdict": verdict, "evidence": evidence})

    s1 = {k: _get(records, f"table3/scenario1/{k}") for k in ("paper", "pd", "certified")}
    s2 = {k: _get(records, f"table3/scenario2/{k}") for k in ("paper", "pd", "certified")}

    # 1. scenario 1: both stable
    if s1["paper"] and s1["pd"]:
        bad = [labels[k] for k in ("paper", "pd") if s1[k]["metrics"]["diverged"]]
        add("Sec. 4.1.1: with passive parts (scenario 1) both methods preserve stability",
            "holds" if not bad else "does not hold",
            "neither run diverged" if not bad else f"diverged: {', '.join(bad)}")
    # 2. scenario 1: IDA-PBC errors converge to zero, P+d keeps tracking errors
    if s1["paper"] and s1["pd"]:
        mi, mp = s1["paper"]["metrics"], s1["pd"]["metrics"]
        conv = mi["verdict"] == "converged"
        add("Sec. 4.1.1: the proposed method's position errors converge to zero (integral action), "
            "the rival keeps tracking errors",
            "holds" if conv and mp["final_error_max"] > E_TOL else "does not hold (within the simulated time)",
            f"after {mi['end_time']:.0f} s: IDA-PBC (paper gains) final max abs e = {_fmt(mi['final_error_max'])} rad, "
            f"P+d = {_fmt(mp['final_error_max'])} rad (converged means <= {E_TOL:g} rad and speeds <= {V_TOL:g} rad/s). "
            "The integral mode is very slow (errata 8): see the long run below.")
    # 3. Table III: proposed much lower than rival
    if s1["paper"] and s1["pd"]:
        mi, mp = s1["paper"]["metrics"], s1["pd"]["metrics"]
        ratios = [mp["mse"][0] / max(mi["mse"][0], 1e-300), mp["mse"][1] / max(mi["mse"][1], 1e-300),
                  mp["max_abs_error"][0] / max(mi["max_abs_error"][0], 1e-300),
                  mp["max_abs_error"][1] / max(mi["max_abs_error"][1], 1e-300)]
        paper_ratios = [float(PAPER_TABLE3["pd"][i]) / float(PAPER_TABLE3["ida-pbc"][i]) for i in range(4)]
        lower = ratios[0] > 1 and ratios[1] > 1
        much = all(x > 2 for x in ratios[:2]) and all(x > 1.2 for x in ratios[2:])
        add("Table III: in scenario 1 the proposed method's MSEs and max errors are considerably lower than the rival's",
            "holds" if much else ("partly: lower MSE, but not by the paper's margin" if lower else "does not hold"),
            f"rival/proposed ratios (MSE e1, MSE e2, max e1, max e2): ours {_fmt(ratios)}; "
            f"paper's {_fmt(paper_ratios)}. Absolute values are not comparable: the paper's force profiles "
            "(Fig. 4) are only given as a figure, ours are the config's τ_h0/τ_e0; max abs e2 is set by the "
            "initial offset q_r(0) = 0.1 rad in both runs.")
    # 4. scenario 2: P+d drifts
    if s2["pd"]:
        m = s2["pd"]["metrics"]
        d = drift_metrics(s2["pd"]["arrays"])
        drifting = m["diverged"] or d["tail_mean_abs_speed"] > V_TOL
        add("Sec. 4.1.2: without passive parts (scenario 2) the rival's positions increase without limit "
            "and its velocities do not vanish",
            "holds" if drifting else "does not hold",
            f"P+d: verdict {m['verdict']}" + (f" ({m['diverged_reason']})" if m["diverged"] else "")
            + f", final max abs q = {_fmt(d['final_abs_q_max'])} rad, mean abs q̇ over the last 20 % = "
            f"{_fmt(d['tail_mean_abs_speed'])} rad/s, while max abs e stays {_fmt(max(m['max_abs_error']))} rad: "
            "a drift of the whole teleoperator under a net constant force, not an instability of the error "
            "loop (errata 7).")
    # 5. scenario 2: paper gains asymptotically stable
    if s2["paper"]:
        m = s2["paper"]["metrics"]
        add("Sec. 4.1.2: the proposed controller with the Table II gains yields asymptotic stability in scenario 2",
            "does not hold" if m["diverged"] else ("holds" if m["verdict"] == "converged" else "partly (bounded)"),
            f"paper gains: {m['verdict']}" + (f" ({m['diverged_reason']})" if m["diverged"] else "")
            + ". Errata 7: the printed gains are linearly unstable without the passive parts "
            "(too little momentum damping in the light inertia direction).")
    # 6. certified / damped in scenarios 1 and 2
    for key in ("certified", "certified-nominal"):
        for scen in ("1", "2"):
            runs = {k: _get(records, f"table3/scenario{scen}/{k}") for k in labels}
            r = runs.get(key)
            if not r:
                continue
            m = r["metrics"]
            extra = ""
            pd = runs.get("pd")
            if pd:
                extra = (f"; MSE(e1), MSE(e2) = {_fmt(m['mse'])} rad² vs P+d {_fmt(pd['metrics']['mse'])} rad²"
                         f" (P+d/this = {_fmt([a / max(b, 1e-300) for a, b in zip(pd['metrics']['mse'], m['mse'])])})")
            add(f"Project: {labels[key]} keep scenario {scen} stable (errors and velocities decay)",
                "holds" if m["verdict"] == "converged" else
                ("partly: velocities settle, the errors decay only slowly" if m["verdict"] == "bounded"
                 and m["final_speed_max"] <= V_TOL else ("does not hold" if m["diverged"] else "partly (bounded)")),
                f"verdict {m['verdict']}, final max abs e = {_fmt(m['final_error_max'])} rad, final max abs q̇ = "
                f"{_fmt(m['final_speed_max'])} rad/s after {m['end_time']:.0f} s" + extra)
    # 7. integral mode
    lr = _get(records, "long/certified")
    if lr:
        tc = integral_time_constant(lr["arrays"])
        slow = math.isfinite(tc["time_constant"]) and tc["time_constant"] > 60
        add("Errata 8: the integral mode is very slow (errata: time constant ≈ 250 s for the printed gains), "
            "so 'errors converge to zero' takes minutes of simulated time",
            ("holds (slow: minutes), with a shorter time constant than the errata's value for the printed gains"
             if slow and tc["time_constant"] < 200 else "holds") if slow else "does not hold",
            f"{LONG_SET.label}, scenario 2, {lr['metrics']['end_time']:.0f} s: "
            f"max abs e decays exponentially from {_fmt(tc['e_start'])} rad (t = 60 s) to {_fmt(tc['e_end'])} rad; "
            f"fitted time constant {_fmt(tc['time_constant'])} s; max abs e stays <= {E_TOL:g} rad only after "
            f"t = {_fmt(tc['t_converged'])} s; verdict at the end: {lr['metrics']['verdict']}. "
            "(The paper's gains cannot be run this long in scenario 2: they diverge.)")
    else:
        add("Errata 8: the integral mode is very slow (time constant ≈ 250 s)", "not checked",
            "the long run is skipped in --quick")
    # 8. payload
    pp = {k: _get(records, f"payload/{k}") for k in ("paper", "pd", "certified")}
    if pp["pd"] and pp["certified"]:
        t_on = payload_t_on(plan)
        phases = {k: (window_metrics(r["arrays"], 0.0, t_on), window_metrics(r["arrays"], t_on, 1e9))
                  for k, r in pp.items() if r}
        free_ok = {k: not (pp[k]["metrics"]["diverged"] and pp[k]["metrics"]["end_time"] <= t_on) for k in phases}
        ev = "; ".join(f"{labels[k]}: " + (f"max abs e = {_fmt(max(p[0]['max_abs_error']))} rad, final max abs q̇ = "
                                           f"{_fmt(p[0]['final_speed_max'])} rad/s" if free_ok[k] else
                                           f"diverged at t = {pp[k]['metrics']['end_time']:.1f} s")
                       for k, p in phases.items())
        add("Sec. 4.2: in free motion (before the payload) both controllers are stable",
            "holds for P+d and the project's gains" + ("" if free_ok.get("paper", True) else
                                                        "; does not hold for the paper's gains")
            if free_ok["pd"] and free_ok["certified"] else "does not hold", ev)
        drop = {k: p[1]["max_drop"] for k, p in phases.items() if p[1].get("samples")}
        pdm, cm = pp["pd"]["metrics"], pp["certified"]["metrics"]
        pd_after, c_after = phases["pd"][1], phases["certified"][1]
        if pd_after.get("samples") and c_after.get("samples"):
            pd_falls = pdm["diverged"] or drop["pd"] > max(0.5, 2 * drop["certified"])
            cert_holds = not cm["diverged"] and c_after["final_speed_max"] <= 10 * V_TOL
            cert_tracks = c_after["final_error_max"] <= E_TOL
            ev = (f"largest fall of a remote joint after the payload: P+d {_fmt(drop['pd'])} rad "
                  f"(final remote q = {_fmt(pd_after['q_r_end'])} rad, the hanging configuration is q1 = -1.57), "
                  f"{labels['certified']} {_fmt(drop['certified'])} rad; at the end: P+d verdict {pdm['verdict']}, "
                  f"final max abs e {_fmt(pd_after['final_error_max'])} rad, max abs q̇ {_fmt(pd_after['final_speed_max'])} rad/s; "
                  f"{labels['certified']} verdict {cm['verdict']}, final max abs e {_fmt(c_after['final_error_max'])} rad, "
                  f"max abs q̇ {_fmt(c_after['final_speed_max'])} rad/s"
                  + ("" if not pp.get("paper") or not pp["paper"]["metrics"]["diverged"] else
                     f"; the paper's gains diverge at t = {pp['paper']['metrics']['end_time']:.1f} s"))
            if pd_falls and cert_holds and cert_tracks:
                verdict = "holds (with the project's gains, not the paper's)"
            elif pd_falls and cert_holds:
                verdict = ("partly: the rival's links fall (to the hanging configuration, where the arms rest and "
                           "track each other again) and the project's gains hold the payload, but their tracking "
                           "error has not converged by the end (slow integral mode); the paper's gains diverge")
            elif pd_falls:
                verdict = "partly: the rival's links fall, but the IDA-PBC does not hold the payload either"
            else:
                verdict = "does not hold: the rival's links do not fall"
            add("Sec. 4.2: with the 80 g payload only the proposed controller stays stable and tracks; "
                "the rival's links fall", verdict, ev)
    # 9. Monte Carlo
    cert_mc = mc_summary.get(labels["certified"])
    if cert_mc:
        add(f"Robustness (masses ±10 %, random delays): {labels['certified']} never diverge",
            "holds" if cert_mc["diverged"] == 0 and cert_mc["failed"] == 0 else "does not hold",
            f"{cert_mc['runs']} draws: {cert_mc['converged']} converged, {cert_mc['bounded']} bounded, "
            f"{cert_mc['diverged']} diverged, {cert_mc['failed']} failed ({plan.mc_scenario}, "
            f"{plan.mc_duration or 60:g} s per run)"
            + (f"; {cert_mc['runs'] - cert_mc['converged']} did not converge within the run (slow integral mode): "
               f"final max abs e median {_fmt(cert_mc['final_error']['median'])} rad, p95 "
               f"{_fmt(cert_mc['final_error']['p95'])} rad" if cert_mc["converged"] < cert_mc["runs"] else ""))
    pd_mc = mc_summary.get(labels["pd"])
    if pd_mc:
        add("Robustness: the rival P+d drifts without passive parts in every draw (Sec. 4.1.2)",
            "holds" if pd_mc["diverged_by"].get("position bound", 0) == pd_mc["runs"] else
            f"partly: {pd_mc['diverged_by'].get('position bound', 0)} of {pd_mc['runs']} draws drifted past 2π "
            "within the run (short runs cannot show more)",
            f"{pd_mc['runs']} draws: diverged by {_kinds(pd_mc['diverged_by'])} (position bound = the teleoperator "
            f"drifted past the rig's 2π limit), {pd_mc['bounded']} bounded; max abs e1 median "
            f"{_fmt(pd_mc.get('max_e1', {}).get('median'))} rad: the error stays bounded while both arms drift")
    paper_mc = mc_summary.get(labels["paper"])
    if paper_mc:
        add("Robustness (Remark 2 / Theorem 1): the Table II gains are robustly stable under ±10 % masses and random delays",
            "does not hold: they diverge in every draw" if paper_mc["diverged"] == paper_mc["runs"] else
            f"diverge in {paper_mc['diverged']} of {paper_mc['runs']} draws",
            f"{paper_mc['converged']} converged, {paper_mc['bounded']} bounded, {paper_mc['diverged']} diverged "
            f"(by {_kinds(paper_mc['diverged_by'])}; velocity bound = an oscillatory blow-up, errata 7)")
    return out


def payload_t_on(plan: Plan) -> float:
    """When the payload is attached in this plan (60 s as in Section 4.2; earlier in --quick)."""
    if plan.payload_t_on is not None:
        return float(plan.payload_t_on)
    from .config import load_config

    return float(load_config("payload").payload.t_on)


# --------------------------------------------------------------------------------------------------
# Figures

def make_figures(records: dict, sets: list, fig_dir: str, formats=("png", "svg")) -> dict:
    """Figures like Figs. 3-10 (both scenarios) and 13-14 (payload); returns {name: [paths]}."""
    from . import plots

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
    """max_k |e_k| on a log scale over a long scenario-2 run: the slow integral mode (errata 8)."""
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
    from .plots import save_figure

    return save_figure(fig, path, formats)


# --------------------------------------------------------------------------------------------------
# Report

def git_info() -> dict:
    """The git commit of the checkout this package runs from, and whether it has local changes."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"commit": "unknown", "dirty": False}
    return {"commit": commit or "unknown", "dirty": bool(dirty)}


def _find_table2(out_dir: str) -> str | None:
    """Table II's Markdown written by ``python analysis/table2.py`` (default ``out/table2/table2.md``), if any."""
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for base in (out_dir, os.path.join(out_dir, "table2"), os.path.join(repo, "analysis", "out"),
                 os.path.join(repo, "analysis", "out", "table2"), os.path.join(repo, "out", "table2"),
                 os.path.join("out", "table2")):
        found = sorted(glob.glob(os.path.join(base, "table2*.md")))
        if found:
            return found[0]
    return None


def _rel(path, out_dir):
    return os.path.relpath(path, out_dir).replace(os.sep, "/")


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def write_report(out_dir: str, state: dict, mc_summary: dict, claims: list, figs: dict, timings: dict) -> str:
    """Write ``REPORT.md`` (tables in Markdown, figure links, commit, exact command line); returns its path."""
    from .metrics import E_TOL, V_TOL

    plan, sets, records, mc_records = state["plan"], state["sets"], state["records"], state["mc_records"]
    info, command = state["git"], state.get("command", "teleop-drake reproduce")
    lines = ["# Reproduction of the paper's comparative study (Section 4, Table III, Figs. 3-14)", ""]
    lines += [f"- command: `{command}`",
              f"- invoked as: `{state.get('argv', '')}`",
              f"- git commit: `{info['commit']}`" + (" (with uncommitted changes)" if info["dirty"] else ""),
              f"- date (UTC): {state['date']}",
              f"- machine: {platform.node()}, {os.cpu_count()} cores, Python {platform.python_version()}",
              f"- mode: {'**quick** (shortened runs for CI; numbers are not the full 60 s / 140 s study)' if plan.quick else 'full'}",
              f"- wall time: total {timings.get('total', float('nan')):.1f} s (simulations {timings.get('runs', float('nan')):.1f} s, "
              f"figures {timings.get('figures', float('nan')):.1f} s); executor: {timings.get('executor', '?')}",
              "", "Every number below comes from the simulations of this invocation, except rows marked as the paper's.",
              ""]
    lines += ["## Gain sets", "",
              "| label | controller | preset | gains and certificate |", "|---|---|---|---|"]
    for g in sets:
        lines.append(f"| {g.label} | {g.controller} | {g.gains if g.controller == 'ida-pbc' else '-'} | {_md_escape(g.note)} |")
    lines += ["", f"Verdict criterion: {records and next((r['metrics']['criterion'] for r in records.values() if r['ok']), '')}",
              f"(E_TOL = {E_TOL:g} rad, V_TOL = {V_TOL:g} rad/s). A diverged run stops at the bound; its MSE/max are over "
              "the simulated part only.", ""]
    has = {part: any(k.startswith(part + "/") for k in records) for part in ("table3", "payload", "long")}
    if has["table3"]:
        lines += ["## Table III, side by side", ""]
        d1, d2 = plan.table3_duration["scenario1"], plan.table3_duration["scenario2"]
        lines += [f"Scenario 1: {d1 or 60:g} s simulated; scenario 2: {d2 or 60:g} s (seed 0: true masses and delays "
                  "drawn from the configs' seed). MSE is in rad² (the paper prints 'rad').", "",
                  table3_markdown(records, sets), ""]
    lines += ["## The paper's claims: which hold", "", "| claim | verdict | evidence |", "|---|---|---|"]
    for c in claims:
        lines.append(f"| {_md_escape(c['claim'])} | **{c['verdict']}** | {_md_escape(c['evidence'])} |")
    lines += [""]
    lr = records.get("long/certified")
    if lr and lr["ok"]:
        tc = integral_time_constant(lr["arrays"])
        lines += ["## The slow integral mode (errata 8)", "",
                  f"{LONG_SET.label}, scenario 2, {lr['metrics']['end_time']:.0f} s "
                  f"simulated (the forces are constant after t = 41 s): max abs e = {_fmt(tc['e_start'])} rad at t = 60 s, "
                  f"{_fmt(tc['e_end'])} rad at the end; a log-linear fit after t = 60 s gives a decay rate of "
                  f"{_fmt(tc['rate'])} 1/s (time constant {_fmt(tc['time_constant'])} s); max abs e stays below "
                  f"{E_TOL:g} rad only after t = {_fmt(tc['t_converged'])} s. Run verdict: "
                  f"{lr['metrics']['verdict']}; final max abs q̇ = {_fmt(lr['metrics']['final_speed_max'])} rad/s.", ""]
    if has["payload"]:
        lines += ["## Payload experiment (Section 4.2 in simulation; Figs. 13-14)", ""]
        t_on = payload_t_on(plan)
        lines += [f"Free motion until t = {t_on:g} s, then an 80 g payload on the remote tip to the end of the run; "
                  "no passive parts (S = D = 0).", "",
                  "| controller / gains | phase | max abs e1 [rad] | max abs e2 [rad] | final max abs e [rad] | final max abs q̇ [rad/s] "
                  "| remote joint change in phase [rad] | run verdict |", "|---|---|---|---|---|---|---|---|"]
        for g in sets:
            r = records.get(f"payload/{g.key}")
            if not r or not r["ok"]:
                lines.append(f"| {g.label} | | failed | | | | | |")
                continue
            m = r["metrics"]
            verdict = _md_escape(m["verdict"] + (f" ({m['diverged_reason']})" if m["diverged"] else ""))
            for phase, (a, b) in (("free motion", (0.0, t_on)), ("with payload", (t_on, 1e9))):
                w = window_metrics(r["arrays"], a, b)
                if not w.get("samples"):
                    lines.append(f"| {g.label} | {phase} | not reached | | | | | {verdict} |")
                    continue
                lines.append(f"| {g.label} | {phase} | {_fmt(w['max_abs_error'][0])} | {_fmt(w['max_abs_error'][1])} "
                             f"| {_fmt(w['final_error_max'])} | {_fmt(w['final_speed_max'])} | {_fmt(w['q_r_drop'])} | {verdict} |")
        lines += [""]
    if mc_records:
        lines += [f"## Monte Carlo robustness ({plan.mc_runs} draws per gain set)", "",
                  f"Scenario {plan.mc_scenario}, {plan.mc_duration or 60:g} s per run; seeds {plan.mc_base_seed} ... "
                  f"{plan.mc_base_seed + plan.mc_runs - 1} (the same draws for every gain set; each seed draws the true link masses "
                  "within ±10 % of Table I and fresh random delay profiles within h = 0.8/0.79 s, μ = 0.72/0.75). "
                  "Reproduce one draw with `teleop-drake simulate --scenario "
                  f"{plan.mc_scenario} --duration {plan.mc_duration or 60:g} --controller ida-pbc|pd --gains PRESET --seed SEED`.", "",
                  mc.summary_markdown(mc_summary), ""]
        failed = [r for r in mc_records if not r["ok"]]
        if failed:
            lines += ["Failed runs (reported, not fatal):", ""]
            for r in failed[:20]:
                last = (r["error"].strip().splitlines() or ["?"])[-1]
                lines.append(f"- {r['label']}, seed {r['seed']}: `{_md_escape(last)}`")
            lines.append("")
        for label, s in mc_summary.items():
            if s["diverged_seeds"]:
                seeds = s["diverged_seeds"]
                lines.append(f"- {label}: diverged seeds {seeds[:15]}{' ...' if len(seeds) > 15 else ''}")
        lines.append("")
    table2 = _find_table2(out_dir)
    lines += ["## Table II / stability certificates", ""]
    if table2:
        lines += [f"From `{os.path.relpath(table2, out_dir)}` (generated by `python analysis/table2.py`):", ""]
        with open(table2) as f:
            lines += [f.read().strip(), ""]
    else:
        lines += ["Not generated in this output directory: run `python analysis/table2.py` "
                  "(the stability analysis, `teleop_drake.stability`) and re-run this command to include it.", ""]
    lines += ["## Figures", ""]
    captions = {
        "scenario1_delays": "Fig. 3: the random delays T_l, T_r (scenario 1 run, seed 0)",
        "scenario1_forces": "Fig. 4: interaction forces τ_h, τ_e in scenario 1 (passive parts included)",
        "scenario2_forces": "Fig. 4: interaction forces τ_h = τ_h0, τ_e = τ_e0 in scenario 2",
        "scenario1_positions": "Fig. 5: positions and errors, scenario 1",
        "scenario1_velocities": "Fig. 6: velocities, scenario 1",
        "scenario1_torques": "Fig. 7: control torques, scenario 1",
        "scenario2_delays": "Fig. 3 (scenario 2 run)",
        "scenario2_positions": "Fig. 8: positions and errors, scenario 2",
        "scenario2_velocities": "Fig. 9: velocities, scenario 2",
        "scenario2_torques": "Fig. 10: control torques, scenario 2",
        "payload_positions": "Fig. 13: positions, payload experiment",
        "payload_velocities": "Fig. 14: velocities, payload experiment",
        "long_error": "Errata 8: the slow integral mode (long scenario-2 run)",
        "montecarlo": "Monte Carlo: MSE and max error per draw",
    }
    for name, paths in figs.items():
        png = [p for p in paths if p.endswith(".png")]
        svg = [p for p in paths if p.endswith(".svg")]
        cap = captions.get(name, name)
        if png:
            lines.append(f"### {cap}")
            lines.append("")
            lines.append(f"![{cap}]({_rel(png[0], out_dir)})" + (f" ([SVG]({_rel(svg[0], out_dir)}))" if svg else ""))
            lines.append("")
    lines += ["## Data", "",
              "- `results.json`: every Table III / payload / long run's metrics and stats",
              "- `montecarlo.json`, `montecarlo.csv`: every Monte Carlo record (seed, verdict, metrics, error text)", ""]
    path = os.path.join(out_dir, "REPORT.md")
    with open(path, "w") as f:
        f.write("\n".join(lines))
    return path


def _jsonable(record: dict) -> dict:
    return {k: v for k, v in record.items() if k != "arrays"}


def write_data(out_dir: str, records: dict, mc_records: list, mc_summary: dict) -> None:
    """``results.json``, ``montecarlo.json`` and ``montecarlo.csv`` (no trajectories)."""
    with open(os.path.join(out_dir, "results.json"), "w") as f:
        json.dump({k: _jsonable(r) for k, r in records.items()}, f, indent=1, default=float)
    with open(os.path.join(out_dir, "montecarlo.json"), "w") as f:
        json.dump({"summary": mc_summary, "records": [_jsonable(r) for r in mc_records]}, f, indent=1, default=float)
    with open(os.path.join(out_dir, "montecarlo.csv"), "w") as f:
        f.write("label,seed,ok,verdict,mse_e1,mse_e2,max_e1,max_e2,final_error_max,final_speed_max,end_time,wall_time,error\n")
        for r in mc_records:
            m = r["metrics"]
            vals = [m.get("mse", [None, None]), m.get("max_abs_error", [None, None])] if r["ok"] else [[None, None]] * 2
            err = (r["error"].strip().splitlines() or [""])[-1].replace(",", ";").replace("\n", " ")
            row = [r["label"], r["seed"], r["ok"], m.get("verdict", "failed"), *vals[0][:2], *vals[1][:2],
                   m.get("final_error_max"), m.get("final_speed_max"), m.get("end_time"),
                   r["stats"].get("wall_time"), err]
            f.write(",".join("" if v is None else (f'"{v}"' if isinstance(v, str) and " " in v else str(v)) for v in row) + "\n")


@dc.dataclass
class Outcome:
    """What :func:`reproduce` produced: records by label, Monte Carlo records/summary, claims, paths."""

    records: dict
    mc_records: list
    mc_summary: dict
    claims: list
    figures: dict
    report: str
    timings: dict


RUNS_FILE = "runs.pkl"


def simulate_study(plan: Plan, sets: list, scheduler=None, workers: int | None = None, progress: bool = True,
                   parts=("table3", "payload", "montecarlo", "long")) -> dict:
    """Run every simulation of the study through one executor, most expensive first.

    Returns the study state: ``records`` (Table III / payload / long runs by label, with arrays),
    ``mc_records`` (Monte Carlo, metrics only), ``timings`` and provenance (git, date).
    """
    tasks = []
    if "table3" in parts:
        tasks += table3_tasks(plan, sets)
    if "payload" in parts:
        tasks += payload_tasks(plan, sets)
    if "long" in parts:
        lt = long_task(plan, sets)
        if lt is not None:
            tasks.append(lt)
    mc_tasks = (mc.monte_carlo_tasks(monte_carlo_configs(plan, sets), plan.mc_runs, plan.mc_base_seed)
                if "montecarlo" in parts and plan.mc_runs > 0 else [])
    n_study = len(tasks)
    everything = tasks + mc_tasks
    order = sorted(range(len(everything)), key=lambda i: -_cost(everything[i]))
    executor_name = (f"Dask scheduler {scheduler}" if scheduler is not None else
                     f"local process pool, {workers or os.cpu_count()} workers")
    if progress:
        print(f"reproduce: {len(everything)} simulations ({n_study} study runs, {len(mc_tasks)} Monte Carlo) "
              f"on {executor_name}", flush=True)
    t0 = time.perf_counter()
    with mc.make_executor(scheduler, workers) as ex:
        done = mc.run_tasks([everything[i] for i in order], ex, progress=progress, desc="reproduce")
    results = [None] * len(everything)
    for i, r in zip(order, done):
        results[i] = r
    return {"plan": plan, "sets": sets, "records": {r["label"]: r for r in results[:n_study]},
            "mc_records": results[n_study:], "git": git_info(),
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
            "timings": {"runs": time.perf_counter() - t0, "executor": executor_name}}


def _cost(task) -> float:
    """Rough wall-time estimate of a task (to start the slow ones first)."""
    c = task.config
    stiff = any(abs(x) > 0 for x in list(c.human.stiffness) + list(c.human.damping))
    cost = c.simulation.duration * (0.6 if stiff else 0.12) + 1.5
    if c.controller == "ida-pbc" and c.gains in ("paper", "paper-uncertain") and not stiff:
        cost = max(cost, 15.0)  # diverges at ~6 s through a slow, stiff blow-up
    return cost


def save_runs(out_dir: str, state: dict) -> str:
    """Pickle the study state (``runs.pkl``) so the report can be re-rendered without simulating."""
    import pickle

    path = os.path.join(out_dir, RUNS_FILE)
    with open(path, "wb") as f:
        pickle.dump(state, f)
    return path


def load_runs(out_dir: str) -> dict:
    """The study state saved by :func:`save_runs`."""
    import pickle

    with open(os.path.join(out_dir, RUNS_FILE), "rb") as f:
        return pickle.load(f)


def render(out_dir: str, state: dict, formats=("png", "svg"), progress: bool = False) -> Outcome:
    """Claims, figures, data files and ``REPORT.md`` from a study state (no simulation)."""
    plan, sets = state["plan"], state["sets"]
    records, mc_records = state["records"], state["mc_records"]
    mc_summary = mc.summarize(mc_records) if mc_records else {}
    claims = assess_claims(records, mc_summary, sets, plan)
    t_fig = time.perf_counter()
    fig_dir = os.path.join(out_dir, "figures")
    figs = make_figures(records, sets, fig_dir, formats)
    if mc_records:
        figs["montecarlo"] = mc.plot_monte_carlo(mc_records, os.path.join(fig_dir, "montecarlo.png"), formats)
    timings = dict(state["timings"])
    timings["figures"] = time.perf_counter() - t_fig
    timings.setdefault("total", timings["runs"] + timings["figures"])
    write_data(out_dir, records, mc_records, mc_summary)
    report = write_report(out_dir, state, mc_summary, claims, figs, timings)
    return Outcome(records, mc_records, mc_summary, claims, figs, report, timings)


def reproduce(out_dir: str = os.path.join("analysis", "out"), quick: bool = False, runs: int | None = None,
              scheduler=None, workers: int | None = None, progress: bool = True, command: str = "",
              parts=("table3", "payload", "montecarlo", "long"), mc_scenario: str = "scenario2",
              mc_duration: float | None = None, long_duration: float | None = -1.0,
              formats=("png", "svg")) -> Outcome:
    """Run the whole study (Table III, payload, Monte Carlo, long run), write figures and REPORT.md.

    All simulations go through one executor (:func:`teleop_drake.montecarlo.make_executor`); failed
    runs are reported, never fatal.  ``parts`` selects a subset (used by the analysis scripts).
    """
    t0 = time.perf_counter()
    plan = Plan.make(quick, runs, mc_scenario, mc_duration, long_duration)
    os.makedirs(out_dir, exist_ok=True)
    state = simulate_study(plan, gain_sets(), scheduler, workers, progress, parts)
    state["command"] = command or "teleop-drake reproduce" + (" --quick" if quick else "")
    state["argv"] = shlex.join(sys.argv)
    save_runs(out_dir, state)
    outcome = render(out_dir, state, formats)
    outcome.timings["total"] = time.perf_counter() - t0
    state["timings"] = {**state["timings"], "figures": outcome.timings["figures"], "total": outcome.timings["total"]}
    save_runs(out_dir, state)
    write_report(out_dir, state, outcome.mc_summary, outcome.claims, outcome.figures, outcome.timings)
    return outcome


# --------------------------------------------------------------------------------------------------
# Command line

def _command_line(args) -> str:
    parts = ["teleop-drake", "reproduce"]
    if args.quick:
        parts.append("--quick")
    parts += ["--out", args.out]
    if args.runs is not None:
        parts += ["--runs", str(args.runs)]
    if args.scheduler:
        parts += ["--scheduler", args.scheduler]
    if args.workers:
        parts += ["--workers", str(args.workers)]
    return shlex.join(parts)


def _run(args) -> int:
    if args.runs is not None and args.runs < 0:
        print("teleop-drake reproduce: error: --runs must be >= 0", file=sys.stderr)
        return 2
    outcome = reproduce(out_dir=args.out, quick=args.quick, runs=args.runs, scheduler=args.scheduler,
                        workers=args.workers, progress=not args.quiet, command=_command_line(args))
    failed = [r for r in outcome.records.values() if not r["ok"]]
    print(f"wrote {outcome.report} ({outcome.timings['total']:.1f} s)")
    for c in outcome.claims:
        print(f"  [{c['verdict']}] {c['claim']}")
    for label, s in outcome.mc_summary.items():
        print(f"  Monte Carlo {label}: {s['converged']}/{s['runs']} converged, {s['bounded']} bounded, "
              f"{s['diverged']} diverged, {s['failed']} failed")
    if failed:
        print(f"warning: {len(failed)} study runs failed: " + ", ".join(r["label"] for r in failed), file=sys.stderr)
    return 0


def register(subparsers) -> None:
    """Add the ``reproduce`` subcommand to the ``teleop-drake`` parser."""
    p = subparsers.add_parser("reproduce", help="regenerate Table III, Figs. 3-14, Monte Carlo and REPORT.md",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="shortened runs and 4 Monte Carlo draws (< 2 min; CI)")
    p.add_argument("--out", default=os.path.join("analysis", "out"), help="output directory (default analysis/out)")
    p.add_argument("--runs", type=int, help="Monte Carlo draws per gain set (default 200, 4 with --quick)")
    p.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default: local process pool")
    p.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_run)


def part_main(parts, argv=None, prog: str = "analysis", default_out: str = os.path.join("analysis", "out")) -> int:
    """Entry point of the ``analysis/*.py`` scripts: run one part of the study (or re-render with ``parts=()``).

    ``parts``: a subset of ("table3", "payload", "montecarlo", "long"); an empty tuple re-renders
    ``REPORT.md`` and the figures from ``runs.pkl`` in ``--out`` without simulating.
    """
    import argparse

    parser = argparse.ArgumentParser(prog=prog, description=(sys.modules["__main__"].__doc__ or "").strip() or None)
    parser.add_argument("--out", default=default_out, help=f"output directory (default {default_out})")
    if parts:
        parser.add_argument("--quick", action="store_true", help="shortened runs (CI)")
        parser.add_argument("--runs", type=int, help="Monte Carlo draws per gain set")
        parser.add_argument("--scheduler", help="Dask scheduler address; default a local process pool")
        parser.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
        parser.add_argument("--mc-scenario", default="scenario2", help="Monte Carlo scenario (default scenario2)")
        parser.add_argument("--mc-duration", type=float, help="Monte Carlo run length [s] (default 60, 10 quick)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    if not parts:
        state = load_runs(args.out)
        outcome = render(args.out, state)
        print(f"re-rendered {outcome.report} from {os.path.join(args.out, RUNS_FILE)}")
        return 0
    command = shlex.join(["python", prog] + (list(argv) if argv is not None else sys.argv[1:]))
    outcome = reproduce(out_dir=args.out, quick=args.quick, runs=args.runs, scheduler=args.scheduler,
                        workers=args.workers, progress=not args.quiet, command=command, parts=tuple(parts),
                        mc_scenario=args.mc_scenario, mc_duration=args.mc_duration)
    print(f"wrote {outcome.report} ({outcome.timings['total']:.1f} s)")
    for c in outcome.claims:
        print(f"  [{c['verdict']}] {c['claim']}")
    return 0
