"""Where the arms can be over a certified run: a bound on the positions q from the certified set and the
integral mode's drift, and the gravity-and-force part of the rig's torque bound over those positions
(docs/theory.md §9.2).

The reduced state zeta = (d, s~_l, s~_r, p_l, p_r, eta_l, eta_r) does not contain q: along the zero mode
(q_l = q_r = q0 with matching integrals) every q0 is an equilibrium.  With a_l = f21 - S_l, a_r = f55 - S_r
and A_l = s~_l + dg_l - tau_h0, A_r = s~_r + dg_r + tau_e0 (the rate form's shifted s, docs/theory.md §8),
a_i q_i + f24_i z_i = A_i and q_l - q_r = d give, with omega = z_l + z_r and k = a_l / f24 + a_r / f58,

    q_l = (A_l / f24 + A_r / f58 + a_r d / f58 - omega) / k,        q_r = q_l - d,          (P1)

an identity.  omega' = e_l + e_r = eta_l + eta_r in the continuous loop; on the rig's loop each integral
integrates the held error, e_i - eta_q,i + eta_s,i (docs/theory.md §9), so per joint
|omega'| <= |eta_l + eta_r| + v (2 (Ts + t_c) + a_l + a_r) with the speed bound v and the remote ages a_i.
On {V <= L} (V >= zeta^T (P (x) I_n) zeta) every linear form c^T zeta is at most (L c^T P^-1 c)^(1/2), so
for 0 <= t <= t_end (omega(0) = 0, z(0) = 0 at the run's start) each joint of each arm lies within

    q_c(tau0) +- [(L c_i^T P^-1 c_i)^(1/2) + |dg terms| / |k| + t_end W / |k|],   W >= max |omega'|,  (P2)

q_c(tau0) = (-tau_h0 / f24 + tau_e0 / f58) / k over the force tables' ranges.  The bound grows with the
horizon t_end (the integral mode is not bounded by the certificate); it is a bound for the run as
configured, not for all time.
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import math

import numpy as np

from teleop_drake.errors import ConfigError

from .model import IDX
from .saturation import SAFETY, central_jacobian   # the sampled constants' margin and central differences

GRID_TOTAL = 1700  # grid points over a position box (41 per joint for 2 joints, fewer for more: the slack widens)


@dc.dataclass(frozen=True)
class PositionBox:
    """Per arm ("l", "r") and joint, the interval [lo, hi] (rad) the joint stays in for t <= ``horizon``
    (:func:`position_box`), with the parts of its half-width: ``set_part`` (the certified set),
    ``drift_part`` (the integral mode over the horizon), ``mismatch_part`` (the gravity mismatch)."""

    lo: dict
    hi: dict
    set_part: dict
    drift_part: tuple
    mismatch_part: tuple
    horizon: float
    drift_rate: tuple


def position_rows(gains, spring_l: float = 0.0, spring_r: float = 0.0):
    """Eq. (P1)'s linear forms on zeta (7-vectors, docs/theory.md §9.2): (c_l, c_r, e_omega, k) with
    q_l = c_l^T zeta + (-tau_h0 / f24 + tau_e0 / f58 + dg terms - omega) / k, c_r = c_l - e_d, and e_omega
    the row of eta_l + eta_r (omega' in the continuous loop)."""
    f21, f24 = gains.local[0], gains.local[3]
    f55, f58 = gains.remote[0], gains.remote[3]
    a_l, a_r = f21 - spring_l, f55 - spring_r
    if f24 == 0 or f58 == 0:
        raise ConfigError("gains", "the position bound needs nonzero integral gains f24, f58 (docs/theory.md §9.2)")
    k = a_l / f24 + a_r / f58
    if not (math.isfinite(k) and abs(k) > 1e-12):
        raise ConfigError("gains", f"the position bound needs (f21 - S_l) / f24 + (f55 - S_r) / f58 != 0, got {k!r}")
    c_l = np.zeros(7)
    c_l[IDX["d"]] = a_r / (f58 * k)
    c_l[IDX["s_l"]] = 1.0 / (f24 * k)
    c_l[IDX["s_r"]] = 1.0 / (f58 * k)
    c_r = c_l.copy()
    c_r[IDX["d"]] -= 1.0
    e_w = np.zeros(7)
    e_w[IDX["eta_l"]] = e_w[IDX["eta_r"]] = 1.0
    return c_l, c_r, e_w, k


def position_box(P, level: float, gains, force_range: dict, horizon: float, dg_max=None, speed: float = 0.0,
                 sampling_age: float = 0.0, springs=(0.0, 0.0)) -> PositionBox:
    """Eq. (P2) of docs/theory.md §9.2 for 0 <= t <= ``horizon`` over {zeta^T (P (x) I_n) zeta <= level}.
    ``force_range``: side -> (min, max) per joint of the tau0 table (tau_h0 for "l", tau_e0 for "r");
    ``dg_max``: per joint max |g - gbar| (None: nominal masses); ``speed``: the proved |q_dot| bound v and
    ``sampling_age``: 2 (Ts + t_c) + a_l + a_r on the rig's loop (0 for the continuous loop), so that
    |omega'| <= |eta_l + eta_r| + v sampling_age."""
    if not (math.isfinite(horizon) and horizon >= 0):
        raise ConfigError("horizon", f"must be a finite number of seconds >= 0, got {horizon!r}")
    if not (math.isfinite(level) and level >= 0):
        raise ConfigError("level", f"must be a finite level >= 0, got {level!r}")
    f24, f58 = gains.local[3], gains.remote[3]
    c_l, c_r, e_w, k = position_rows(gains, *springs)
    Pinv = np.linalg.inv(0.5 * (P + P.T))
    lin = {s: math.sqrt(level * float(c @ Pinv @ c)) for s, c in (("l", c_l), ("r", c_r))}
    w = math.sqrt(level * float(e_w @ Pinv @ e_w)) + speed * sampling_age
    h_lo, h_hi = (np.asarray(x, float) for x in force_range["l"])
    e_lo, e_hi = (np.asarray(x, float) for x in force_range["r"])
    n = len(h_lo)
    dg = np.zeros(n) if dg_max is None else np.asarray(dg_max, float)
    mism = dg * (1 / abs(f24) + 1 / abs(f58)) / abs(k)
    drift = horizon * w / abs(k)
    # q_c = (-tau_h0 / f24 + tau_e0 / f58) / k: each term's extremes over its table's range
    terms = [np.stack([-h_lo / (f24 * k), -h_hi / (f24 * k)]), np.stack([e_lo / (f58 * k), e_hi / (f58 * k)])]
    c_lo = terms[0].min(axis=0) + terms[1].min(axis=0)
    c_hi = terms[0].max(axis=0) + terms[1].max(axis=0)
    lo, hi = {}, {}
    for s in ("l", "r"):
        half = lin[s] + mism + drift
        lo[s], hi[s] = tuple(c_lo - half), tuple(c_hi + half)
    return PositionBox(lo, hi, lin, tuple(np.full(n, drift)), tuple(mism), float(horizon), (w,) * n)


def _points(n: int, total: int) -> int:
    return max(3, int(round(total ** (1.0 / n))))


def gravity_force_bound(box_lo, box_hi, force_lo, force_hi, sign: float, arm_config=None, eps: float = 0.0,
                        points: int | None = None) -> list:
    """Per joint j, a bound on |g_j(q) + sign tau0_j| over q in the box [box_lo, box_hi] (each joint's interval
    clipped to one period), tau0_j in [force_lo_j, force_hi_j] and the true masses within +-``eps`` (the
    corners: gravity is linear in the masses): the grid maximum plus |grad g_j|'s grid maximum (x
    :data:`SAFETY`) times half the grid's diagonal spacing (a sampled bound, as the constants of
    :mod:`.saturation`).  ``sign`` = -1 for the local arm (tau_h0),
    +1 for the remote one (tau_e0); docs/theory.md §9.2."""
    from teleop_drake.arm import make_arm_plant, nominal_masses
    from teleop_drake.nominal import NominalModel

    plant = make_arm_plant(arm_config)
    n = plant.num_velocities()
    points = points or _points(n, GRID_TOTAL)
    axes = []
    for a, b in zip(box_lo, box_hi):
        if not (math.isfinite(a) and math.isfinite(b) and a <= b):
            raise ConfigError("box", f"needs finite intervals lo <= hi, got [{a!r}, {b!r}]")
        if b - a >= 2 * math.pi:
            a, b = -math.pi, math.pi
        axes.append(np.linspace(a, b, points))
    m0 = nominal_masses(plant)
    corners = [m0 * (1 + eps * np.array(s)) for s in itertools.product((-1.0, 1.0), repeat=len(m0))] if eps else [m0]
    models = [NominalModel(plant, masses=m) for m in corners]
    g_hi, g_lo = np.full(n, -np.inf), np.full(n, np.inf)
    grad = np.zeros(n)
    for q in itertools.product(*axes):
        q = np.array(q)
        for mdl in models:
            g = mdl.gravity(q)
            g_hi, g_lo = np.maximum(g_hi, g), np.minimum(g_lo, g)
            grad = np.maximum(grad, np.linalg.norm(central_jacobian(mdl.gravity, q), axis=1))  # |grad g_j|
    spacing = math.sqrt(sum(((ax[1] - ax[0]) if len(ax) > 1 else 0.0) ** 2 for ax in axes)) / 2
    slack = SAFETY * grad * spacing
    f_lo, f_hi = sign * np.asarray(force_lo, float), sign * np.asarray(force_hi, float)
    f_min, f_max = np.minimum(f_lo, f_hi), np.maximum(f_lo, f_hi)
    return [float(max(g_hi[j] + f_max[j], -(g_lo[j] + f_min[j])) + slack[j]) for j in range(n)]


def gravity_mismatch_max(arm_config=None, eps: float = 0.0, points: int | None = None) -> list:
    """Per joint, max |g_j(q) - gbar_j(q)| over the joint box (one period per revolute joint) and the mass
    box's corners: the grid maximum plus the per-joint mismatch gradient's grid maximum (x :data:`SAFETY`)
    times half the diagonal spacing (a sampled bound, as the constants of :mod:`.saturation`); 0 for
    ``eps`` = 0."""
    from teleop_drake.arm import make_arm_plant, nominal_masses
    from teleop_drake.nominal import NominalModel

    plant = make_arm_plant(arm_config)
    n = plant.num_velocities()
    if eps == 0:
        return [0.0] * n
    points = points or _points(n, GRID_TOTAL)
    m0 = nominal_masses(plant)
    nom = NominalModel(plant)
    models = [NominalModel(plant, masses=m0 * (1 + eps * np.array(s)))
              for s in itertools.product((-1.0, 1.0), repeat=len(m0))]
    axes = [np.linspace(-math.pi, math.pi, points)] * n
    out, grad = np.zeros(n), np.zeros(n)
    for q in itertools.product(*axes):
        q = np.array(q)
        for mdl in models:
            out = np.maximum(out, np.abs(mdl.gravity(q) - nom.gravity(q)))
            J = central_jacobian(lambda x, mdl=mdl: mdl.gravity(x) - nom.gravity(x), q)
            grad = np.maximum(grad, np.linalg.norm(J, axis=1))     # per joint: |grad (g_j - gbar_j)|
    spacing = math.sqrt(n) * (axes[0][1] - axes[0][0]) / 2
    return [float(x + SAFETY * g * spacing) for x, g in zip(out, grad)]


def force_ranges(forces) -> dict:
    """Per side, (min, max) per joint of the piecewise-linear tau0 table held outside its times (its extremes
    are at the table's points): "l" tau_h0, "r" tau_e0."""
    out = {}
    for side, values in (("l", forces.h_values), ("r", forces.e_values)):
        v = np.asarray(values, float)
        out[side] = (v.min(axis=0), v.max(axis=0))
    return out


def torque_over_positions(tb: dict, P, level: float, gains, forces, horizon: float, speed: float,
                          sampling_age: float, arm_config=None, eps: float = 0.0) -> dict:
    """The torque bound ``tb`` of :func:`.saturation.torque_bound` with its gravity-and-force part
    g_max_j + max|tau0_j| replaced, where smaller, by the bound of |g_j(q) -+ tau0_j| over the position box
    of :func:`position_box` (docs/theory.md §9.2), valid for 0 <= t <= ``horizon``.  Returns a new dict
    (same keys; per side ``gravity_force`` the part used and ``gravity_force_over_positions`` the new one,
    ``positions`` the box)."""
    if forces.S_l or forces.S_r:
        raise ConfigError("springs", "the position bound's torque takes S = 0 (the spring's S q is not in the "
                                     "torque bound of docs/theory.md §9)")
    fr = force_ranges(forces)
    dg = gravity_mismatch_max(arm_config, eps) if eps else None
    box = position_box(P, level, gains, fr, horizon, dg, speed, sampling_age)
    out = {"peak": 0.0, "positions": {"lo": {s: list(box.lo[s]) for s in "lr"}, "hi": {s: list(box.hi[s]) for s in "lr"},
                                      "set_part": box.set_part, "drift_part": list(box.drift_part),
                                      "mismatch_part": list(box.mismatch_part), "horizon": horizon,
                                      "drift_rate": list(box.drift_rate)}}
    for side, sign in (("l", -1.0), ("r", 1.0)):
        old = tb[side]
        gf_box = gravity_force_bound(box.lo[side], box.hi[side], fr[side][0], fr[side][1], sign, arm_config, eps)
        gf_old = [g + f for g, f in zip(old["gravity"], old["force"])]
        used = [min(a, b) for a, b in zip(gf_old, gf_box)]
        bound = [old["linear"] + u + old["mismatch_and_coriolis"] for u in used]
        out[side] = {**old, "bound": bound, "gravity_force": used, "gravity_force_over_positions": gf_box,
                     "gravity_force_over_joint_box": gf_old}
    out["peak"] = max(max(out["l"]["bound"]), max(out["r"]["bound"]))
    return out
