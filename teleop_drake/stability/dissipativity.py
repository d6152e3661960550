"""Dissipativity form of the Lyapunov-Krasovskii functional with the interaction forces as inputs
(docs/theory.md §8).

The functional V of docs/theory.md §2.1 (Jensen) on the reduced state, shifted so that the forces
are inputs:

* ``rate`` form: s~_l = s_l + tau_h0(t) - S_l q_l, s~_r = s_r - tau_e0(t) - S_r q_r.  Then
  p_l' = s~_l + f23 e_l + ... - D_l q_dot_l, s~_l' = (f21 - S_l) theta_l p_l + f24 e_l + tau_h0'(t)
  (remote likewise with -tau_e0'), exactly: the springs S move into the s-rows, the dampers D into the
  p-rows, and the input is w = (tau_h0', tau_e0').  The LMI proves V' <= gamma_h |tau_h0'|^2 +
  gamma_e |tau_e0'|^2 (strictly, minus a margin times |xi|^2), so for a piecewise-linear tau0 table
  V(t) <= V(0) + gamma_h E_h + gamma_e E_e with E = int |tau0'|^2 dt: the amplitude of the forces
  costs nothing, their changes do.
* ``amplitude`` form: s~ = s - S q only; the input is w = (tau_h0, tau_e0) itself, entering the p-rows,
  with the exponentially weighted functional: V' <= -2 alpha V + gamma_h |tau_h0|^2 + gamma_e |tau_e0|^2.
  For any measurable forces with |tau_h0|, |tau_e0| <= F: V(t) <= max(V(0), (gamma_h + gamma_e) F^2 /
  (2 alpha)), and limsup V <= (gamma_h + gamma_e) F^2 / (2 alpha).

Both hold wherever the Coriolis-mismatch bound delta_C(v_max) holds, i.e. while |q_dot_k| <= v_max.
V >= zeta^T P zeta and |q_dot_i| <= theta_max |p_i|, so on {V <= c*}, c* = v_max^2 / (theta_max^2 kappa_p),
kappa_p = max_i lambda_max([P^-1]_{p_i}), the bound holds: if the whole-run level L (above) is below c*,
the trajectory never leaves {V <= L} (a first exit time would contradict the comparison bound), and the
bounds |d| <= sqrt(L lambda_max([P^-1]_dd)), |q_dot_i| <= theta_max sqrt(L kappa_p) hold for all t >= 0.
v_max is thus proved on the set used, never assumed.  Every figure is computed in double precision
from matrices that pass :func:`.lmi.verify`.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from teleop_drake.errors import ConfigError

from .certificate import NormBounded, teleop_problem, theta_pairs
from .lmi import ChannelTerms, LKVertex
from .model import IDX, LoopGains

FORMS = ("rate", "amplitude")


@dc.dataclass(frozen=True)
class Forces:
    """The interaction of a run (eqs. (13)-(14)): tau0 tables and the passive parts, scalar times I.
    ``sign_h``/``sign_e`` = -1 for Remark 4's active spring-dampers (the signs flipped)."""

    h_times: tuple
    h_values: tuple
    e_times: tuple
    e_values: tuple
    S_l: float = 0.0
    D_l: float = 0.0
    S_r: float = 0.0
    D_r: float = 0.0


def rate_energy(times, values) -> float:
    """int |tau0'(t)|^2 dt of a piecewise-linear table held constant outside its times (exact)."""
    t = np.asarray(times, dtype=float)
    v = np.atleast_2d(np.asarray(values, dtype=float))
    if len(t) < 2:
        return 0.0
    dv = np.diff(v, axis=0)
    return float(np.sum(np.sum(dv ** 2, axis=1) / np.diff(t)))


def amplitude(values) -> float:
    """max_t |tau0(t)| (Euclidean) of a piecewise-linear table: the largest norm of its rows (convexity)."""
    v = np.atleast_2d(np.asarray(values, dtype=float))
    return float(np.max(np.linalg.norm(v, axis=1)))


def _with_springs(gains: LoopGains, S_l: float, S_r: float) -> LoopGains:
    """f21 -> f21 - S_l and f55 -> f55 - S_r: the only place f21, f55 enter the reduced dynamics is the
    s-rows, where the springs' rates -S q_dot add (docs/theory.md §8)."""
    loc, rem = list(gains.local), list(gains.remote)
    loc[0] -= S_l
    rem[0] -= S_r
    return LoopGains(tuple(loc), tuple(rem))


def _pad(a, cols):
    return None if a is None else np.hstack([a, np.zeros((a.shape[0], cols))])


def _add_inputs(problem, n: int, form: str, D_l: float, D_r: float, alpha: float):
    """Append the force inputs (2 blocks of n) to every vertex of ``problem`` (and its companion), add the
    dampers to the p-rows (-D theta p, the channel maps sigma = q_dot), and the supply multipliers
    -gamma_h |w_h|^2, -gamma_e |w_e|^2 (as S-procedure terms with coefficient -1)."""
    nx = problem.E.shape[1]
    problem.E = _pad(problem.E, 2 * n)
    rows = {"rate": ("s_l", "s_r"), "amplitude": ("p_l", "p_r")}[form]
    new = []
    for v in problem.vertices:
        F = _pad(v.F, 2 * n)
        g_l, g_r = v.channels[0].s_sig, v.channels[1].s_sig
        il, ir = IDX["p_l"] * n, IDX["p_r"] * n
        F[il:il + n, :nx] -= D_l * g_l
        F[ir:ir + n, :nx] -= D_r * g_r
        sel_h = np.zeros((n, nx + 2 * n))
        sel_e = np.zeros((n, nx + 2 * n))
        sel_h[:, nx:nx + n] = np.eye(n)
        sel_e[:, nx + n:] = np.eye(n)
        a, b = IDX[rows[0]] * n, IDX[rows[1]] * n
        F[a:a + n] += sel_h
        F[b:b + n] -= sel_e
        chans = [ChannelTerms(_pad(c.s_sig, 2 * n), _pad(c.s_del, 2 * n), _pad(c.r_sig, 2 * n), _pad(c.r_int, 2 * n),
                              c.tdot, _pad(c.s_hdel, 2 * n), _pad(c.r_int2, 2 * n), _pad(c.y_now, 2 * n), c.T)
                 for c in v.channels]
        mults = [(name, _pad(L, 2 * n), coef) for name, L, coef in v.multipliers]
        mults += [("gam_h", sel_h, -1.0), ("gam_e", sel_e, -1.0)]
        new.append(LKVertex(F, chans, v.label, mults))
    problem.vertices = new
    problem.scalings = [None if s is None else np.concatenate([s, np.ones(2)]) for s in problem.scalings]
    problem.alpha = alpha
    if problem.small is not None:
        _add_inputs(problem.small, 1, form, D_l, D_r, alpha)


def dissipation_problem(gains: LoopGains, delays, unc, forces: Forces, form: str = "rate", alpha: float = 0.0,
                        uncertain: bool = True, gravity: bool = True, falling_rate_only: bool = True):
    """The LK problem of the dissipation inequality (module docstring) for scalar gains on the n-joint arm:
    the global certificate's vertex set (docs/theory.md §3, the 2-joint check by the two-subspace
    reduction), the mass and gravity mismatch as norm-bounded inputs (docs/theory.md §5.2, §5.4) when
    ``uncertain``, the springs and dampers of ``forces``, and the force inputs of ``form``.
    ``falling_rate_only``: the delay-rate vertices T' = -mu only (exact, docs/theory.md §8.1)."""
    if form not in FORMS:
        raise ConfigError("form", f"must be one of {', '.join(FORMS)}, got {form!r}")
    if not gains.is_scalar:
        raise ConfigError("gains", "the dissipation certificate takes scalar-times-identity gains")
    if form == "rate" and alpha != 0:
        raise ConfigError("alpha", "the rate form is stated with alpha = 0 (an energy bound)")
    if form == "amplitude" and not alpha > 0:
        raise ConfigError("alpha", "the amplitude form needs a decay rate alpha > 0")
    th_min, th_max = unc.theta_range(uncertain)
    nb = NormBounded.from_uncertainty(unc, gravity) if uncertain else None
    g2 = _with_springs(gains, forces.S_l, forces.S_r)
    prob = teleop_problem(g2, delays, theta_pairs(th_min, th_max, True, 16), [gains.local[1]], [gains.remote[1]],
                          n=2, name=f"dissipation-{form}", nb=nb, falling_rate_only=falling_rate_only)
    _add_inputs(prob, 2, form, forces.D_l, forces.D_r, alpha)
    return prob
