"""Measures over logged trajectories for the study: windows, drift and the integral mode's time constant."""

import math

import numpy as np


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
    the error is above 1e-5 rad (docs/errata.md §8), and the time after which it stays below E_TOL."""
    from ..metrics import E_TOL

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
