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
from .lmi import LKVertex, ChannelTerms, _Term, _svec, _term_columns, assemble_margin, compile_problem, verify
from .model import IDX, ZETA, LoopGains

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
                        uncertain: bool = True, gravity: bool = True):
    """The LK problem of the dissipation inequality (module docstring) for scalar gains on the n-joint arm:
    the global certificate's vertex set (docs/theory.md §3, the 2-joint check by the two-subspace
    reduction), the mass and gravity mismatch as norm-bounded inputs (docs/theory.md §5.2, §5.4) when
    ``uncertain``, the springs and dampers of ``forces``, and the force inputs of ``form``."""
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
                          n=2, name=f"dissipation-{form}", nb=nb)
    _add_inputs(prob, 2, form, forces.D_l, forces.D_r, alpha)
    return prob


@dc.dataclass
class LevelResult:
    """A verified dissipation certificate: physical P (the Kronecker factor: V's matrix is P (x) I_n), the supply gains,
    the margin used, and the solver's word."""

    ok: bool
    P: np.ndarray | None = None
    gamma_h: float = float("nan")
    gamma_e: float = float("nan")
    alpha: float = 0.0
    max_rel_eig: float = float("nan")
    status: str = ""
    form: str = "rate"
    detail: str = ""
    S: tuple = ()  # per delay channel (l, r): the S_k, R_k of the functional (physical, times I_n)
    R: tuple = ()
    delays: tuple = ()  # (h_l, h_r)

    def functional(self, zeta, qdot_windows) -> float:
        """V = zeta^T P zeta + sum_k int_{t-T_k}^t S_k |q_dot_k|^2 + sum_k int_{t-h_k}^t (s - t + h_k) R_k |q_dot_k|^2
        (docs/theory.md §2.1) from the reduced state and, per channel, (int over [t - T_k, t] of |q_dot_k|^2,
        int over [t - h_k, t] of (s - t + h_k) |q_dot_k|^2)."""
        v = self.level(zeta)
        for k, (a, b) in enumerate(qdot_windows):
            v += self.S[k] * a + self.R[k] * b
        return v

    def kappa(self, name: str) -> float:
        """lambda_max of the ``name`` block (e.g. p_l, d) of (P (x) I_n)^-1, i.e. [P^-1]_{name}: max |x|^2
        over {zeta^T (P (x) I_n) zeta <= 1}, the same for every n (Kronecker)."""
        Pinv = np.linalg.inv(self.P)
        return float(Pinv[IDX[name], IDX[name]])

    def level(self, zeta) -> float:
        """zeta^T (P (x) I_n) zeta for a physical reduced state of n joints (length 7 n; the two-subspace
        reduction makes the 2-joint certificate valid for every n, docs/theory.md §3)."""
        Z = np.asarray(zeta, dtype=float).reshape(len(ZETA), -1)
        return float(np.sum((self.P @ Z) * Z))


def _p_rows(var, dim, coefs):
    """svec rows (dim(dim+1)/2 x var.size) of sum of the basis contributions (for P >= ...)."""
    return _term_columns(_Term("P", np.eye(dim), np.eye(dim)), var, 1, dim)


def solve_level(problem, starts, weights, t_min: float, scale_index: int = 0, amplitude_alpha: float = 0.0,
                error_cap: float | None = None):
    """Minimise the whole-run level needed by the scenario (module docstring) under the normalisation
    P >= e_p e_p^T for both momenta (so that c* >= v_max^2 / theta_max^2), every vertex LMI <= -t_min I,
    P >= t_min I: ``rate``: min max_k zeta0_k^T P zeta0_k + sum_j weights_j gamma_j; ``amplitude``
    (``amplitude_alpha`` > 0, weights = F_j^2): min max(max_k zeta0_k^T P zeta0_k, sum_j weights_j gamma_j /
    (2 alpha)).  ``error_cap`` (rate form): instead, keep that level <= ``error_cap`` and maximise mu with
    P >= mu e_d e_d^T, i.e. minimise the error bound max |d|^2 <= L / mu on the same level (docs/theory.md §8).
    The answer is re-verified (:func:`.lmi.verify`) and returned in physical coordinates."""
    import clarabel
    import scipy.sparse as sp

    scale = problem.scalings[scale_index]
    comp = compile_problem(problem, scale)
    comp.trace = []  # the normalisation below replaces the trace bound
    A, b, cones, nvar, it = assemble_margin(comp)
    Pv = comp.variables["P"]
    m = Pv.m1
    d = np.ones(len(ZETA) + 100) if scale is None else np.asarray(scale, dtype=float)
    dz = d[:m]
    extra = 2 if (amplitude_alpha > 0 or error_cap is not None) else 1  # z (and y, or mu)
    iz = nvar
    cols = nvar + extra
    A = sp.hstack([A, sp.csc_matrix((A.shape[0], extra))]).tocsr()
    rows, bs, cn = [A], [b], list(cones)
    r = np.zeros((1, cols))
    r[0, it] = -1.0
    rows.append(sp.csr_matrix(r))
    bs.append(np.array([-t_min]))
    cn.append(("nn", 1))
    basis = _p_rows(Pv, m, None)
    for name in ("p_l", "p_r"):
        e = np.zeros(m)
        e[IDX[name]] = dz[IDX[name]]
        Ab = np.zeros((m * (m + 1) // 2, cols))
        Ab[:, Pv.offset:Pv.offset + Pv.size] = -basis
        rows.append(sp.csr_matrix(Ab))
        bs.append(-_svec(np.outer(e, e)))
        cn.append(("psd", m))
    for z0 in starts:
        zt = (np.asarray(z0, dtype=float).reshape(len(ZETA), -1) / dz[:len(ZETA), None])
        Z = np.zeros((m, m))
        Z[:len(ZETA), :len(ZETA)] = zt @ zt.T
        row = np.zeros((1, cols))
        for j, (a_, c_) in enumerate(Pv.basis()):
            row[0, Pv.offset + j] = Z[a_, c_] if a_ == c_ else 2 * Z[a_, c_]
        row[0, iz] = -1.0
        rows.append(sp.csr_matrix(row))
        bs.append(np.zeros(1))
        cn.append(("nn", 1))
    gam = [comp.variables[f"lam_gam_{s}"].offset for s in ("h", "e")]
    q = np.zeros(cols)
    if amplitude_alpha > 0:
        iy = nvar + 1
        for src in ("z", "gam"):
            row = np.zeros((1, cols))
            row[0, iy] = -1.0
            if src == "z":
                row[0, iz] = 1.0
            else:
                for g, w in zip(gam, weights):
                    row[0, g] = w / (2 * amplitude_alpha)
            rows.append(sp.csr_matrix(row))
            bs.append(np.zeros(1))
            cn.append(("nn", 1))
        q[iy] = 1.0
    elif error_cap is not None:
        imu = nvar + 1
        row = np.zeros((1, cols))  # cap - z - sum w gamma >= 0
        row[0, iz] = 1.0
        for g, w in zip(gam, weights):
            row[0, g] = w
        rows.append(sp.csr_matrix(row))
        bs.append(np.array([error_cap]))
        cn.append(("nn", 1))
        e = np.zeros(m)
        e[IDX["d"]] = dz[IDX["d"]]
        Ab = np.zeros((m * (m + 1) // 2, cols))  # P - mu e e^T >= 0
        Ab[:, Pv.offset:Pv.offset + Pv.size] = -basis
        Ab[:, imu] = _svec(np.outer(e, e))
        rows.append(sp.csr_matrix(Ab))
        bs.append(np.zeros(m * (m + 1) // 2))
        cn.append(("psd", m))
        q[imu] = -1.0
    else:
        q[iz] = 1.0
        for g, w in zip(gam, weights):
            q[g] = w
    A2 = sp.vstack(rows).tocsc()
    b2 = np.concatenate(bs)
    ccones = [clarabel.NonnegativeConeT(k) if kind == "nn" else clarabel.PSDTriangleConeT(k) for kind, k in cn]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 400
    sol = clarabel.DefaultSolver(sp.csc_matrix((cols, cols)), q, A2, b2, ccones, settings).solve()
    status = str(sol.status).split(".")[-1]
    x = np.asarray(sol.x)
    if status not in ("Solved", "AlmostSolved") or not np.all(np.isfinite(x)):
        return LevelResult(False, status=status, detail=f"solver gave no usable answer ({status})")
    values = {name: v.unpack(x) for name, v in comp.variables.items()}
    ok, worst, _ = verify(comp, values)
    if not ok:
        return LevelResult(False, status=status, max_rel_eig=worst, detail="double-precision re-verification failed")
    P = 0.5 * (values["P"] + values["P"].T)
    P_phys = P / np.outer(dz, dz)  # physical coordinates, Kronecker factor (the state is P_phys (x) I_n)
    gh = max(float(values["lam_gam_h"][0, 0]), 0.0)
    ge = max(float(values["lam_gam_e"][0, 0]), 0.0)
    S = tuple(max(float(values[f"S{k}"][0, 0]), 0.0) for k in range(2))
    R = tuple(max(float(values[f"R{k}"][0, 0]), 0.0) for k in range(2))
    return LevelResult(True, P_phys, gh, ge, problem.alpha, worst, status, detail="re-verified in double precision",
                       S=S, R=R, delays=tuple(problem.h))
