"""The certificate for forces bounded by amplitude, |tau_h0(t)|, |tau_e0(t)| <= F of any shape, steps included
(docs/theory.md §8.2).

Two inequalities, one per time scale, closed by a first-exit argument:

* the slow part (the integral mode among them): the exponentially weighted functional V of
  :mod:`.dissipativity` (``amplitude`` form, decay rate alpha): V' <= -2 alpha V + gamma_h |tau_h0|^2 +
  gamma_e |tau_e0|^2, so V(t) <= L = max(V(0), (gamma_h + gamma_e) F^2 / (2 alpha)); normalised by
  P >= c_i c_i^T with c_l zeta = s~_l + f23 e_l, c_r zeta = s~_r + f57 e_r (the drive of the momentum rows),
  so that |s~_i + f2x e_i| <= sqrt(L kappa_c) on {V <= L};
* the fast part, the momenta: p_i' = f22 (p_i + u_i) + w_i - D_i theta_i p_i + r_i with r_i the drive above
  plus the force, |r_i| <= R_i = sqrt(L kappa_c) + F.  W_i = |p_i|^2 satisfies W_i' <= -(H/2) W_i +
  (2/H) |r_i|^2 with the decay budget H of :func:`momentum_budget`, so |p_i(t)| <= max(|p_i(0)|, 2 R_i / H).

Up to the first time some |q_dot_k| reaches v_max both hold (delta_C), and |q_dot_i| <= theta_max |p_i| is then
below v_max when the speed bound is, so that time never comes.  Every figure is computed in double precision
from matrices that pass :func:`.lmi.verify`.
"""

from __future__ import annotations

import math

import numpy as np

from .model import IDX, ZETA, LoopGains

ALPHA_GRID = (0.005, 0.01, 0.02, 0.04, 0.08, 0.16, 0.32)  # decay rates of the slow part tried in turn (1/s)


def drive_rows(gains: LoopGains) -> list:
    """c_l, c_r (one Kronecker factor of the reduced state of docs/theory.md §1): c_l zeta = s~_l + f23 e_l,
    c_r zeta = s~_r + f57 e_r with e_l = d + eta_l, e_r = -d + eta_r -- the state's part of the momentum rows'
    drive (docs/theory.md §8.2)."""
    f23, f57 = gains.local[2], gains.remote[2]
    c_l, c_r = np.zeros(len(ZETA)), np.zeros(len(ZETA))
    c_l[IDX["s_l"]], c_l[IDX["d"]], c_l[IDX["eta_l"]] = 1.0, f23, f23
    c_r[IDX["s_r"]], c_r[IDX["d"]], c_r[IDX["eta_r"]] = 1.0, -f57, f57
    return [c_l, c_r]


def budget_at(f22: float, D: float, eps_rel: float, delta_C: float, theta, lam_u: float, lam_w: float) -> float:
    """H(theta) = -2 f22 + 2 D theta - lam_u eps'^2 theta - f22^2 / (lam_u theta) - lam_w delta_C^2 theta^2 - 1/lam_w
    (docs/theory.md §8.2, eq. (A2); -2 f22 = 2|f22| for the damping gains f22 < 0): W' + 2 a W - g |r|^2 <= 0
    holds at inverse-inertia eigenvalue theta iff 2 a + 1/g <= H(theta)."""
    t = float(theta)
    return (-2 * f22 + 2 * D * t - lam_u * eps_rel ** 2 * t - f22 ** 2 / (lam_u * t)
            - lam_w * delta_C ** 2 * t * t - 1.0 / lam_w)


def momentum_budget(f22: float, D: float, eps_rel: float, delta_C: float, theta_min: float, theta_max: float) -> dict:
    """The decay budget H = min over theta in [theta_min, theta_max] of :func:`budget_at`, maximised over the
    S-procedure multipliers lam_u, lam_w > 0 (docs/theory.md §8.2).  H(theta) is concave in theta, so its
    minimum is at an end; any multipliers give a valid H (the search only makes it larger).  With
    a = H/4, g = 2/H: W' <= -(H/2) W + (2/H) |r|^2, hence |p| <= max(|p(0)|, 2 sup|r| / H).  Nominal masses
    (eps' = delta_C = 0): H = -2 f22 + 2 min(D theta), the exact |p| <= sup|r| / |f22| of the scalar lag when
    D = 0.  H <= 0 proves nothing (:func:`evaluate_amplitude` then reports no speed bound)."""
    from scipy.optimize import minimize

    ends = (theta_min, theta_max)
    if eps_rel == 0 and delta_C == 0:
        h = -2 * f22 + 2 * min(D * t for t in ends)
        return {"H": h, "lam_u": math.inf, "lam_w": math.inf}

    def lams(x):  # a multiplier whose bound is 0 is taken to infinity (its terms vanish)
        return (1e300 if eps_rel == 0 else math.exp(x[0])), (1e300 if delta_C == 0 else math.exp(x[1]))

    def H(x):
        return min(budget_at(f22, D, eps_rel, delta_C, t, *lams(x)) for t in ends)

    x0s = ([math.log(abs(f22) / (max(eps_rel, 1e-12) * math.sqrt(theta_min * theta_max))),
            math.log(1.0 / (max(delta_C, 1e-12) * theta_max))], [0.0, 0.0])
    best = None
    for x0 in x0s:
        r = minimize(lambda x: -H(x), x0, method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12})
        if best is None or -r.fun > best[0]:
            best = (H(r.x), r.x)
    lu, lw = lams(best[1])
    return {"H": best[0], "lam_u": lu, "lam_w": lw}


def payload_bound(arm, mass: float) -> float | None:
    """An upper bound on |J_v(q)^T (m g z)| over every configuration (the payload's torque, docs/theory.md §8.2):
    column j of J_v is a_j x (p_tip - o_j) for a revolute joint (unit axis a_j through o_j), so
    |J_v^T z| <= ||J_v||_F <= (sum_j r_j^2)^(1/2) with r_j = sum_{k >= j} l_k >= |p_tip - o_j|, l_k the fixed
    distance on body k from joint k's origin to the next joint's (or the tip).  None unless the tip hangs
    on a chain of revolute joints from the world."""
    from teleop_drake.arm import make_arm_plant
    from teleop_drake.forces import GRAVITY

    plant = make_arm_plant(arm)
    ctx = plant.CreateDefaultContext()
    tip = plant.GetFrameByName(arm.tip_frame)
    by_child = {plant.get_joint(j).child_body().index(): plant.get_joint(j) for j in plant.GetJointIndices()}
    chain, body = [], tip.body()
    while body.index() != plant.world_body().index():
        joint = by_child.get(body.index())
        if joint is None:
            return None
        if joint.num_velocities() == 1 and joint.type_name() != "revolute":
            return None
        if joint.num_velocities() not in (0, 1):
            return None
        chain.append(joint)
        body = joint.parent_body()
    chain.reverse()
    lengths = []
    for k, joint in enumerate(chain):  # both frames fixed on joint k's child body: their distance is constant
        nxt = chain[k + 1].frame_on_parent() if k + 1 < len(chain) else tip
        lengths.append(float(np.linalg.norm(nxt.CalcPose(ctx, joint.frame_on_child()).translation())))
    radii = [sum(lengths[k:]) for k, joint in enumerate(chain) if joint.num_velocities() == 1]
    return abs(mass) * GRAVITY * math.sqrt(sum(r * r for r in radii))


def _momentum_norms(starts, n: int) -> float:
    """max over the starts and both arms of |p_i(0)| (Euclidean over the joints)."""
    out = 0.0
    for z in starts:
        Z = np.asarray(z, dtype=float).reshape(len(ZETA), n)
        out = max(out, float(np.linalg.norm(Z[IDX["p_l"]])), float(np.linalg.norm(Z[IDX["p_r"]])))
    return out


def evaluate_amplitude(level, rows, starts, F: float, v_max: float, theta_max: float, H: float, n: int,
                       speed_limited: bool = True) -> dict:
    """Figures of one verified amplitude-form certificate (module docstring, docs/theory.md §8.2) for forces
    |tau_h0|, |tau_e0| <= F: run level L, the largest level c* on which the speed bound stays below v_max
    for this F, the error and speed bounds, and the largest amplitude F_max still covered.
    ``rows``: the drive rows c_l, c_r of :func:`drive_rows` (the level problem's normalisation).
    ``speed_limited`` False (nominal masses, no delta_C): every level is covered."""
    alpha = level.alpha
    c_l, c_r = rows
    Pinv = np.linalg.inv(level.P)
    kap_c = max(float(c_l @ Pinv @ c_l), float(c_r @ Pinv @ c_r))
    kap_d = level.kappa("d")
    gam = level.gamma_h + level.gamma_e
    v0 = max(level.level(z) for z in starts)
    p0 = _momentum_norms(starts, n)

    def run_level(f):
        return max(v0, gam * f * f / (2 * alpha))

    def speed(f):
        if not H > 0:  # no decay budget: the momenta are not bounded by (A1)
            return math.inf
        return theta_max * max(p0, 2 * (math.sqrt(run_level(f) * kap_c) + f) / H)

    L = run_level(F)
    if not speed_limited:
        c_star, f_max = math.inf, math.inf
    else:
        room = v_max * H / (2 * theta_max) - F
        c_star = (room ** 2 / kap_c) if (H > 0 and room > 0 and theta_max * p0 < v_max) else 0.0
        lo, hi = 0.0, 1.0
        if speed(0.0) >= v_max:
            f_max = 0.0
        else:
            while speed(hi) < v_max and hi < 1e6:
                lo, hi = hi, 2 * hi
            for _ in range(80):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if speed(mid) < v_max else (lo, mid)
            f_max = lo
    covered = (L < c_star) if speed_limited else True
    return {"covered": covered, "start_level": v0, "certified_level": c_star, "run_level": L,
            "error_bound": math.sqrt(L * kap_d), "speed_bound": speed(F), "force_bound": f_max,
            "gamma": (level.gamma_h, level.gamma_e), "alpha": alpha, "momentum_budget": H,
            "drive_bound": math.sqrt(L * kap_c) + F}


def _better(a: dict, b: dict) -> bool:
    """Ranking of (v_max, alpha) candidates: a covered one first, among covered ones the smaller error bound,
    among the others the larger tolerated amplitude, then the larger c*/L, then the smaller run level."""
    if a["covered"] != b["covered"]:
        return a["covered"]
    if a["covered"]:
        return a["error_bound"] < b["error_bound"]
    if a["force_bound"] != b["force_bound"]:
        return a["force_bound"] > b["force_bound"]
    ra, rb = a["certified_level"] / a["run_level"], b["certified_level"] / b["run_level"]
    return ra > rb if ra != rb else a["run_level"] < b["run_level"]


def _level_at(prob, res, rows, starts, F, alpha, solver, error_cap=None):
    """The amplitude level problem from the margin solution ``res``: t_min = 0.1, 0.3, 0.9 of the margin
    rescaled to the normalisation P >= c c^T; the first answer that re-verifies (or the last failure)."""
    from .level import solve_level

    d = res.scale if res.scale is not None else np.ones(len(res.P))
    Pi = np.linalg.inv(0.5 * (res.P + res.P.T))
    k = 0.0
    for c in rows:
        e = np.zeros(len(Pi))
        e[:len(ZETA)] = np.asarray(c) * d[:len(ZETA)]
        k = max(k, float(e @ Pi @ e))
    tried = []
    for frac in (0.1, 0.3, 0.9):
        level = solve_level(prob, starts, (F * F, F * F), frac * k * res.margin, scale_index=max(res.scaling, 0),
                            amplitude_alpha=alpha, error_cap=error_cap, normal=rows, solver=solver)
        tried.append(f"{solver} at {frac:g} x margin: {level.detail}")
        if level.ok:
            break
    return level, tried


def check_amplitude(cfg, gains: LoopGains, uncertain: bool, delays, v_grid=None, gravity: bool = True, log=None,
                    cross_check: bool = True, alphas=ALPHA_GRID):
    """Is the run as configured covered for forces by amplitude (docs/theory.md §8.2)?  F is the largest
    Euclidean norm of the configured tau0 tables, taken on both sides; every shape with |tau0(t)| <= F is
    covered alike.  For each v_max of :func:`.scenario.v_max_search` and each decay rate of ``alphas`` (ended
    by the first without a certificate): a margin solve, the level problem with the drive normalisation, the
    figures of :func:`evaluate_amplitude`; the best by :func:`_better`.  There the other solver's answer is
    computed too, and (covered) each solver's error-bound solve; the verdict uses the better verified one."""
    import time

    from .dissipativity import amplitude, dissipation_problem
    from .lmi import NOT_FOUND, solve_lk
    from .scenario import ScenarioVerdict, forces_of, not_covered_parts, start_states, v_max_search
    from .uncertainty import compute_uncertainty

    start = time.perf_counter()
    reasons = not_covered_parts(cfg, form="amplitude")
    if uncertain and not gravity:
        reasons.append("the gravity mismatch g - gbar (left out of the certificate: --no-gravity)")
    unc0 = compute_uncertainty(cfg.arm)
    n = unc0.n
    forces = forces_of(cfg, n)
    pay = payload_bound(cfg.arm, cfg.payload.mass) if cfg.payload.hangs else 0.0
    if pay is None:
        reasons.append("payload: no bound on |J_v^T m g z| (the tip does not hang on a revolute chain)")
        pay = 0.0
    F = max(amplitude(forces.h_values), amplitude(forces.e_values) + pay)  # the payload adds to tau_e
    starts = start_states(cfg, gains, forces, "amplitude", uncertain)
    rows = drive_rows(gains)
    grid = v_max_search(v_grid) if uncertain else v_max_search(v_grid)[:1]
    best, cands = None, []
    for v in grid:
        unc = compute_uncertainty(cfg.arm, v_max=v)
        th_min, th_max = unc.theta_range(uncertain)
        eps_rel = unc.mass_fraction / (1 - unc.mass_fraction) if uncertain else 0.0
        dC = unc.delta_C if uncertain else 0.0
        H = min(momentum_budget(gains.local[1], forces.D_l, eps_rel, dC, th_min, th_max)["H"],
                momentum_budget(gains.remote[1], forces.D_r, eps_rel, dC, th_min, th_max)["H"])
        first = True
        for alpha in alphas:
            prob = dissipation_problem(gains, delays, unc, forces, "amplitude", alpha, uncertain, gravity)
            res = solve_lk(prob)
            if not res.certified:
                cands.append({"v_max": v, "alpha": alpha, "verdict": res.verdict})
                if log:
                    log(f"v_max = {v:g}, alpha = {alpha:g}: margin problem {res.verdict}")
                if res.verdict == NOT_FOUND:
                    break
                continue
            first = False
            level, tried = _level_at(prob, res, rows, starts, F, alpha, "clarabel")
            if not level.ok:
                level, tried2 = _level_at(prob, res, rows, starts, F, alpha, "cvxopt")
                tried += tried2
            if not level.ok:
                cands.append({"v_max": v, "alpha": alpha, "verdict": "; ".join(tried)})
                continue
            fig = evaluate_amplitude(level, rows, starts, F, v, th_max, H, n, speed_limited=uncertain)
            fig.update(v_max=v, level=level, solver=level.solver, delta_C=dC, _ctx=(prob, res, th_max, H))
            cands.append(_row(fig))
            if log:
                log(f"v_max = {v:g}, alpha = {alpha:g}: run level {fig['run_level']:.3g} vs certified "
                    f"{fig['certified_level']:.3g}, force bound {fig['force_bound']:.3g} N m ({level.solver})")
            if best is None or _better(fig, best):
                best = fig
        if first and v_grid is None and cands and cands[-1].get("verdict") == NOT_FOUND:
            break  # no certificate even at the smallest decay rate: delta_C only grows with v_max
    by_solver = {}
    if best is not None:
        best, by_solver = _cross_and_tighten(best, rows, starts, F, n, uncertain, cross_check, log)
    from .certificate import polygon_size
    from .scenario import scenario_assumptions

    th = unc0.theta_range(uncertain)
    assumptions = scenario_assumptions(uncertain, delays, unc0, gravity, th, polygon_size(*th), form="amplitude")
    seconds = time.perf_counter() - start
    if best is None:
        return ScenarioVerdict(False, math.nan, math.nan, math.nan, 0.0, F, math.inf, math.inf, math.nan,
                               (math.nan, math.nan), (F, F), "amplitude", assumptions,
                               reasons + ["no certificate found"], cands, seconds, by_solver=by_solver)
    return ScenarioVerdict(best["covered"] and not reasons, best["start_level"], best["certified_level"],
                           best["v_max"], best["force_bound"], F, best["error_bound"], best["speed_bound"],
                           best["run_level"], best["gamma"], (F, F), "amplitude", assumptions, reasons, cands,
                           seconds, best["level"], solver=best["solver"], by_solver=by_solver,
                           delta_C=best["delta_C"], alpha=best["alpha"], momentum_budget=best["momentum_budget"])


def _row(fig) -> dict:
    return {k: fig[k] for k in ("v_max", "alpha", "covered", "start_level", "run_level", "certified_level",
                                "error_bound", "speed_bound", "force_bound", "solver", "delta_C")}


def _cross_and_tighten(best, rows, starts, F, n, uncertain, cross_check, log):
    """At the chosen (v_max, alpha): the other solver's level answer, then (covered) each solver's error-bound
    solve (level capped at 0.98 of the least c* the normalisation allows, max mu with P >= mu e_d e_d^T); the
    figures of both, before and after, kept by solver; the verdict takes the better verified answer."""
    prob, res, th_max, H = best["_ctx"]
    v, alpha = best["v_max"], best["alpha"]
    answers = {best["solver"]: best}
    if cross_check:
        other = "cvxopt" if best["solver"] == "clarabel" else "clarabel"
        level, tried = _level_at(prob, res, rows, starts, F, alpha, other)
        if level.ok:
            fig = evaluate_amplitude(level, rows, starts, F, v, th_max, H, n, speed_limited=uncertain)
            fig.update(v_max=v, level=level, solver=other, delta_C=best["delta_C"], _ctx=best["_ctx"])
            answers[other] = fig
        else:
            answers[other] = {"verdict": "; ".join(tried)}
    by_solver = {}
    out = best
    for solver, fig in answers.items():
        if "level" not in fig:
            by_solver[solver] = {"v_max": v, "alpha": alpha, **fig}
            continue
        by_solver[solver] = _row(fig)
        if _better(fig, out):
            out = fig
        room = v * H / (2 * th_max) - F
        if not (uncertain and fig["covered"] and room > 0):
            continue
        tight, _ = _level_at(prob, res, rows, starts, F, alpha, solver, error_cap=0.98 * room ** 2)
        if not tight.ok:
            continue
        fig2 = evaluate_amplitude(tight, rows, starts, F, v, th_max, H, n, speed_limited=uncertain)
        fig2.update(v_max=v, level=tight, solver=solver, delta_C=best["delta_C"])
        by_solver[solver]["tightened_run_level"] = fig2["run_level"]
        by_solver[solver]["tightened_error_bound"] = fig2["error_bound"]
        if log:
            log(f"v_max = {v:g}: {solver} error-bound solve: run level {fig2['run_level']:.3g}, error bound "
                f"{fig2['error_bound']:.3g} rad")
        if fig2["covered"] and fig2["error_bound"] < out["error_bound"]:
            out = fig2
    return out, by_solver
