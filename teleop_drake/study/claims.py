"""The paper's claims, each checked against this study's runs and labelled holds / does not hold."""

import math

from .measures import _fmt, drift_metrics, integral_time_constant, window_metrics
from .plan import LONG_SET, PAPER_TABLE3, Plan, payload_t_on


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
    from ..metrics import E_TOL, V_TOL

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
            "The integral mode is very slow (docs/errata.md §8): see the long run below.")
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
            "loop (docs/errata.md §7).")
    # 5. scenario 2: paper gains asymptotically stable
    if s2["paper"]:
        m = s2["paper"]["metrics"]
        add("Sec. 4.1.2: the proposed controller with the Table II gains yields asymptotic stability in scenario 2",
            "does not hold" if m["diverged"] else ("holds" if m["verdict"] == "converged" else "partly (bounded)"),
            f"paper gains: {m['verdict']}" + (f" ({m['diverged_reason']})" if m["diverged"] else "")
            + ". docs/errata.md §7: the printed gains are linearly unstable without the passive parts "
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
        add("docs/errata.md §8: the integral mode is very slow (errata: time constant ≈ 250 s for the printed gains), "
            "so 'errors converge to zero' takes minutes of simulated time",
            ("holds (slow: minutes), with a shorter time constant than the errata's value for the printed gains"
             if slow and tc["time_constant"] < 200 else "holds") if slow else "does not hold",
            f"{LONG_SET.label}, scenario 2, {lr['metrics']['end_time']:.0f} s: "
            f"max abs e decays exponentially from {_fmt(tc['e_start'])} rad (t = 60 s) to {_fmt(tc['e_end'])} rad; "
            f"fitted time constant {_fmt(tc['time_constant'])} s; max abs e stays <= {E_TOL:g} rad only after "
            f"t = {_fmt(tc['t_converged'])} s; verdict at the end: {lr['metrics']['verdict']}. "
            "(The paper's gains cannot be run this long in scenario 2: they diverge.)")
    else:
        add("docs/errata.md §8: the integral mode is very slow (time constant ≈ 250 s)", "not checked",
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
    cert_mc = mc_summary.get(labels.get("certified"))
    if cert_mc:
        add(f"Robustness (masses ±10 %, random delays): {labels['certified']} never diverge",
            "holds" if cert_mc["diverged"] == 0 and cert_mc["failed"] == 0 else "does not hold",
            f"{cert_mc['runs']} draws: {cert_mc['converged']} converged, {cert_mc['bounded']} bounded, "
            f"{cert_mc['diverged']} diverged, {cert_mc['failed']} failed ({plan.mc_scenario}, "
            f"{plan.mc_duration or 60:g} s per run)"
            + (f"; {cert_mc['runs'] - cert_mc['converged']} did not converge within the run (slow integral mode): "
               f"final max abs e median {_fmt(cert_mc['final_error']['median'])} rad, p95 "
               f"{_fmt(cert_mc['final_error']['p95'])} rad" if cert_mc["converged"] < cert_mc["runs"] else ""))
    pd_mc = mc_summary.get(labels.get("pd"))
    if pd_mc:
        add("Robustness: the rival P+d drifts without passive parts in every draw (Sec. 4.1.2)",
            "holds" if pd_mc["diverged_by"].get("position bound", 0) == pd_mc["runs"] else
            f"partly: {pd_mc['diverged_by'].get('position bound', 0)} of {pd_mc['runs']} draws drifted past 2π "
            "within the run (short runs cannot show more)",
            f"{pd_mc['runs']} draws: diverged by {_kinds(pd_mc['diverged_by'])} (position bound = the teleoperator "
            f"drifted past the rig's 2π limit), {pd_mc['bounded']} bounded; max abs e1 median "
            f"{_fmt(pd_mc.get('max_e1', {}).get('median'))} rad: the error stays bounded while both arms drift")
    paper_mc = mc_summary.get(labels.get("paper"))
    if paper_mc:
        add("Robustness (Remark 2 / Theorem 1): the Table II gains are robustly stable under ±10 % masses and random delays",
            "does not hold: they diverge in every draw" if paper_mc["diverged"] == paper_mc["runs"] else
            f"diverge in {paper_mc['diverged']} of {paper_mc['runs']} draws",
            f"{paper_mc['converged']} converged, {paper_mc['bounded']} bounded, {paper_mc['diverged']} diverged "
            f"(by {_kinds(paper_mc['diverged_by'])}; velocity bound = an oscillatory blow-up, docs/errata.md §7)")
    return out
