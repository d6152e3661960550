"""Run metrics (Table III) and the one definition of divergence.

Table III reports, per joint k, the mean square and the maximum of e_k = q_kl − q_kr (undelayed
positions).  The mean square is the time average (1/t_end) ∫ e_k² dt by the trapezoid rule, so it
does not depend on how the logged samples are spaced (the logger records every integrator step).

*Diverged*: a non-finite state, or |q| > q_bound, or |q̇| > v_bound on any joint (defaults 2π rad,
the rig's physical limit, and 50 rad/s).  *Converged*: not diverged and, at the end of the run,
max_k |e_k| <= E_TOL and max |q̇| <= V_TOL.  Otherwise *bounded*.
"""

import numpy as np

E_TOL = 1e-2   # rad
V_TOL = 1e-2   # rad/s


def diverged_reason(q_l, q_r, v_l, v_r, q_bound: float, v_bound: float) -> str:
    """Empty if the state is within bounds, else which bound it broke (the divergence definition)."""
    x = np.concatenate([q_l, q_r, v_l, v_r])
    if not np.all(np.isfinite(x)):
        return "non-finite state"
    q = np.concatenate([q_l, q_r])
    v = np.concatenate([v_l, v_r])
    if np.max(np.abs(q)) > q_bound:
        return f"|q| = {np.max(np.abs(q)):.3g} rad > q_bound = {q_bound:.3g}"
    if np.max(np.abs(v)) > v_bound:
        return f"|q̇| = {np.max(np.abs(v)):.3g} rad/s > v_bound = {v_bound:.3g}"
    return ""


def time_average(t, y) -> np.ndarray:
    """(1/(t_end − t_0)) ∫ y dt by the trapezoid rule, per column; the plain mean for one sample."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(t) < 2 or t[-1] <= t[0]:
        return y.mean(axis=0)
    return np.trapezoid(y, t, axis=0) / (t[-1] - t[0])


def tracking_metrics(t, q_l, q_r, v_l, v_r, diverged: str = "", final_window: float = 1.0) -> dict:
    """Table III metrics: per-joint MSE and max |e_k|, final errors/speeds, verdict."""
    t = np.asarray(t)
    e = np.asarray(q_l) - np.asarray(q_r)
    finite = np.all(np.isfinite(e), axis=1)
    ef = e[finite] if finite.any() else np.zeros((1, e.shape[1]))
    tf = t[finite] if finite.any() else np.zeros(1)
    tail = t >= (t[-1] - final_window) if len(t) else np.zeros(0, bool)
    tail &= finite
    speeds = np.abs(np.concatenate([v_l, v_r], axis=1))
    final_error = float(np.max(np.abs(e[tail]))) if tail.any() else float("nan")
    final_speed = float(np.max(speeds[tail])) if tail.any() else float("nan")
    if diverged:
        verdict = "diverged"
    elif final_error <= E_TOL and final_speed <= V_TOL:
        verdict = "converged"
    else:
        verdict = "bounded"
    return {
        "mse": [float(x) for x in time_average(tf, ef ** 2)],
        "max_abs_error": [float(x) for x in np.max(np.abs(ef), axis=0)],
        "final_abs_error": [float(x) for x in np.abs(e[-1])] if len(e) else [],
        "final_speed": [float(x) for x in speeds[-1]] if len(speeds) else [],
        "final_error_max": final_error,
        "final_speed_max": final_speed,
        "diverged": bool(diverged),
        "diverged_reason": diverged,
        "end_time": float(t[-1]) if len(t) else 0.0,
        "verdict": verdict,
        "criterion": (f"diverged: non-finite, |q| > q_bound or |q̇| > v_bound; converged: over the last "
                      f"{final_window:g} s max|e| <= {E_TOL:g} rad and max|q̇| <= {V_TOL:g} rad/s; else bounded"),
    }


def loop_metrics(t, q_l, q_r, commands: dict, tau_max: float, ramp_s: float) -> dict:
    """The rig loop's figures (``metrics["loop"]``), one definition for ``hardware run`` and rig-mode
    ``simulate`` (docs/rig.md).

    ``commands``: {side: (t_cmd, sent, raw)}, every control period's command time, torque sent (after
    the safety layer) and the controller's τ*.  Per arm, over the periods at least ``ramp_s`` after its
    first command (after the ramp): ``saturated_fraction``, the fraction with some joint's |τ sent| at
    ``tau_max`` (one for all joints or one per joint; to 1e-9 relative); ``peak_asked_torque``, the largest |τ*| (N m); ``periods``.
    ``mse``: the tracking MSE per joint of e = q_l − q_r on the samples (t, q_l, q_r)
    (:func:`tracking_metrics`' definition: trapezoid time average)."""
    limit = np.atleast_1d(np.asarray(tau_max, dtype=float))       # one for all joints, or one per joint
    out = {"tau_max": float(limit[0]) if limit.size == 1 else [float(x) for x in limit], "ramp_s": float(ramp_s)}
    for side, (t_cmd, sent, raw) in commands.items():
        t_cmd, sent, raw = (np.asarray(a, dtype=float) for a in (t_cmd, sent, raw))
        after = t_cmd >= t_cmd[0] + ramp_s - 1e-9 if t_cmd.size else np.zeros(0, bool)
        at_max = np.any(np.abs(sent[after]) >= limit * (1 - 1e-9), axis=1) if after.any() else np.zeros(0, bool)
        out[side] = {"saturated_fraction": float(at_max.mean()) if at_max.size else 0.0,
                     "peak_asked_torque": float(np.abs(raw[after]).max()) if after.any() and raw[after].size else 0.0,
                     "periods": int(after.sum())}
    e = np.asarray(q_l, dtype=float) - np.asarray(q_r, dtype=float)
    out["mse"] = [float(x) for x in time_average(t, e ** 2)] if len(e) else []
    return out
