"""The level problem of the dissipation certificate: the smallest whole-run level a scenario needs
(docs/theory.md §8).

:func:`level_cone_problem` poses it as a conic program (the vertex LMIs of :mod:`.dissipativity` with a
margin floor, the normalisation P >= e_p e_p^T that fixes c*, and the starts' levels as linear
constraints); :func:`solve_level` solves it with Clarabel or CVXOPT (:mod:`.solvers`), re-verifies the
answer in double precision (:func:`.lmi.verify`) and returns it in physical coordinates, naming its solver.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from teleop_drake.errors import ConfigError

from .lmi import _svec, _Term, _term_columns, assemble_margin, compile_problem, verify
from .model import IDX, ZETA

LEVEL_SOLVERS = ("clarabel", "cvxopt")


@dc.dataclass
class LevelResult:
    """A verified dissipation certificate: physical P (the Kronecker factor: V's matrix is P (x) I_n), the
    supply gains, the margin used, and the solver's word."""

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
    solver: str = "clarabel"
    t_min: float = float("nan")
    multipliers: dict = dc.field(default_factory=dict)  # every S-procedure multiplier lam_name, by name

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


@dc.dataclass
class LevelCone:
    """The level problem as min q^T x s.t. b - A x in ``cones`` (Clarabel's convention), with what is needed
    to read and re-verify an answer: the compiled LMIs, the scaling of zeta, and the problem."""

    A: object
    b: np.ndarray
    cones: list
    q: np.ndarray
    comp: object
    dz: np.ndarray
    problem: object


def _dense_row(cols, entries) -> np.ndarray:
    row = np.zeros((1, cols))
    for j, v in entries:
        row[0, j] += v
    return row


def level_cone_problem(problem, starts, weights, t_min: float, scale_index: int = 0, amplitude_alpha: float = 0.0,
                       error_cap: float | None = None, normal=None, supply=None) -> LevelCone:
    """The conic program of :func:`solve_level` (its docstring states the objective and constraints)."""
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

    def add(row, rhs, cone):
        rows.append(sp.csr_matrix(row))
        bs.append(np.atleast_1d(np.asarray(rhs, dtype=float)))
        cn.append(cone)

    add(_dense_row(cols, [(it, -1.0)]), -t_min, ("nn", 1))  # t >= t_min
    basis = _term_columns(_Term("P", np.eye(m), np.eye(m)), Pv, 1, m)
    if normal is None:  # P >= e_p e_p^T for both momenta
        normal = []
        for name in ("p_l", "p_r"):
            e = np.zeros(len(ZETA))
            e[IDX[name]] = 1.0
            normal.append(e)
    for c in normal:  # P >= c c^T (c in physical coordinates of the Kronecker factor)
        e = np.zeros(m)
        e[:len(ZETA)] = np.asarray(c, dtype=float) * dz[:len(ZETA)]
        Ab = np.zeros((m * (m + 1) // 2, cols))
        Ab[:, Pv.offset:Pv.offset + Pv.size] = -basis
        add(Ab, -_svec(np.outer(e, e)), ("psd", m))
    for z0 in starts:  # z >= zeta0^T P zeta0
        zt = np.asarray(z0, dtype=float).reshape(len(ZETA), -1) / dz[:len(ZETA), None]
        Z = np.zeros((m, m))
        Z[:len(ZETA), :len(ZETA)] = zt @ zt.T
        entries = [(Pv.offset + j, Z[a_, c_] if a_ == c_ else 2 * Z[a_, c_]) for j, (a_, c_) in enumerate(Pv.basis())]
        add(_dense_row(cols, entries + [(iz, -1.0)]), 0.0, ("nn", 1))
    gam = [comp.variables[f"lam_gam_{s}"].offset for s in ("h", "e")]
    weights = list(weights)
    for name, w in (supply or {}).items():  # further supply terms: multiplier lam_name times its bound
        gam.append(comp.variables[f"lam_{name}"].offset)
        weights.append(w)
    q = np.zeros(cols)
    amp = amplitude_alpha > 0
    forcing = [(g, w / (2 * amplitude_alpha) if amp else w) for g, w in zip(gam, weights)]
    if error_cap is None and amp:  # min y, y >= z, y >= sum_j w_j gamma_j / (2 alpha)
        iy = nvar + 1
        add(_dense_row(cols, [(iy, -1.0), (iz, 1.0)]), 0.0, ("nn", 1))
        add(_dense_row(cols, [(iy, -1.0)] + forcing), 0.0, ("nn", 1))
        q[iy] = 1.0
    elif error_cap is not None:
        imu = nvar + 1
        if amp:  # each part of the amplitude level <= error_cap
            add(_dense_row(cols, [(iz, 1.0)]), error_cap, ("nn", 1))
            add(_dense_row(cols, forcing), error_cap, ("nn", 1))
        else:
            add(_dense_row(cols, [(iz, 1.0)] + forcing), error_cap, ("nn", 1))
        e = np.zeros(m)
        e[IDX["d"]] = dz[IDX["d"]]
        Ab = np.zeros((m * (m + 1) // 2, cols))  # P - mu e e^T >= 0
        Ab[:, Pv.offset:Pv.offset + Pv.size] = -basis
        Ab[:, imu] = _svec(np.outer(e, e))
        add(Ab, np.zeros(m * (m + 1) // 2), ("psd", m))
        q[imu] = -1.0
    else:
        q[iz] = 1.0
        for g, w in forcing:
            q[g] = w
    return LevelCone(sp.vstack(rows).tocsc(), np.concatenate(bs), cn, q, comp, dz, problem)


def _clarabel(cone: LevelCone, solver_opts):
    import clarabel
    import scipy.sparse as sp

    cols = cone.A.shape[1]
    ccones = [clarabel.NonnegativeConeT(k) if kind == "nn" else clarabel.PSDTriangleConeT(k) for kind, k in cone.cones]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 400
    for key, value in (solver_opts or {}).items():
        setattr(settings, key, value)
    sol = clarabel.DefaultSolver(sp.csc_matrix((cols, cols)), cone.q, cone.A, cone.b, ccones, settings).solve()
    status = str(sol.status).split(".")[-1]
    x = np.asarray(sol.x)
    ok = status in ("Solved", "AlmostSolved") and np.all(np.isfinite(x))
    return status, (x if ok else None)


def _cvxopt(cone: LevelCone, solver_opts):
    from .solvers import solve_cone_cvxopt

    return solve_cone_cvxopt(cone.A, cone.b, cone.cones, cone.q, solver_opts)


def read_level(cone: LevelCone, x, status: str, solver: str, t_min: float) -> LevelResult:
    """Re-verify an answer x of the level problem in double precision and return it in physical coordinates."""
    comp, dz = cone.comp, cone.dz
    values = {name: v.unpack(x) for name, v in comp.variables.items()}
    ok, worst, _ = verify(comp, values)
    if not ok:
        return LevelResult(False, status=status, max_rel_eig=worst, detail="double-precision re-verification failed",
                           solver=solver, t_min=t_min)
    P = 0.5 * (values["P"] + values["P"].T)
    P_phys = P / np.outer(dz, dz)  # physical coordinates, Kronecker factor (the state is P_phys (x) I_n)
    gh = max(float(values["lam_gam_h"][0, 0]), 0.0)
    ge = max(float(values["lam_gam_e"][0, 0]), 0.0)
    S = tuple(max(float(values[f"S{k}"][0, 0]), 0.0) for k in range(2))
    R = tuple(max(float(values[f"R{k}"][0, 0]), 0.0) for k in range(2))
    mults = {k[4:]: max(float(v[0, 0]), 0.0) for k, v in values.items() if k.startswith("lam_")}
    return LevelResult(True, P_phys, gh, ge, cone.problem.alpha, worst, status, detail="re-verified in double precision",
                       S=S, R=R, delays=tuple(cone.problem.h), solver=solver, t_min=t_min, multipliers=mults)


def solve_level(problem, starts, weights, t_min: float, scale_index: int = 0, amplitude_alpha: float = 0.0,
                error_cap: float | None = None, solver_opts: dict | None = None, solver: str = "clarabel",
                normal=None, supply=None):
    """Minimise the whole-run level needed by the scenario (docs/theory.md §8) under the normalisation
    P >= e_p e_p^T for both momenta (so that c* >= v_max^2 / theta_max^2), every vertex LMI <= -t_min I,
    P >= t_min I: ``rate``: min max_k zeta0_k^T P zeta0_k + sum_j weights_j gamma_j; ``amplitude``
    (``amplitude_alpha`` > 0, weights = F_j^2): min max(max_k zeta0_k^T P zeta0_k, sum_j weights_j gamma_j /
    (2 alpha)).  ``error_cap``: instead, keep that level (amplitude: both of its parts) <= ``error_cap`` and
    maximise mu with P >= mu e_d e_d^T, i.e. minimise the error bound max |d|^2 <= L / mu on the same level
    (docs/theory.md §8).  ``normal``: vectors c (physical reduced coordinates, one Kronecker factor) for the
    normalisation P >= c c^T in place of the momenta's, i.e. max{|c zeta|^2 : zeta^T P zeta <= L} <= L
    (docs/theory.md §8.2).
    ``solver``: "clarabel" or "cvxopt".  The answer is re-verified (:func:`.lmi.verify`) and returned in
    physical coordinates."""
    from ._blas import single_thread_blas
    if solver not in LEVEL_SOLVERS:
        raise ConfigError("solver", f"must be one of {', '.join(LEVEL_SOLVERS)}, got {solver!r}")
    cone = level_cone_problem(problem, starts, weights, t_min, scale_index, amplitude_alpha, error_cap, normal,
                              supply)
    with single_thread_blas():
        try:
            status, x = (_clarabel if solver == "clarabel" else _cvxopt)(cone, solver_opts)
        except Exception as exc:  # solver failure: no certificate, never a traceback
            return LevelResult(False, status="error", detail=f"{solver} error {type(exc).__name__}", solver=solver,
                               t_min=t_min)
        if x is None:
            return LevelResult(False, status=status, detail=f"solver gave no usable answer ({status})", solver=solver,
                               t_min=t_min)
        return read_level(cone, x, status, solver, t_min)
