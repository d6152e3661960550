"""Generic delay-dependent Lyapunov-Krasovskii LMI engine (theory.md section 2).

A problem is a set of vertices, each giving zeta' = F xi (zeta = E xi the Lyapunov state) and, per
delay channel k (0 <= T_k(t) <= h_k, |T_k'| <= mu_k), four linear maps of xi:

* ``s_sig``: the signal sigma_k under the functional's S_k integral, ``s_del``: sigma_k(t - T_k);
* ``r_sig``: the signal rho_k under the double integral with R_k, ``r_int``: int_{t-T_k}^t rho_k.

With V = zeta^T P zeta + sum_k int_{t-T_k}^t sigma^T S_k sigma + sum_k int_{-h_k}^0 int_{t+a}^t rho^T R_k rho
and Jensen's inequality int_{t-T}^t rho^T R rho >= (1/h) (int rho)^T R (int rho),

    V' <= xi^T Phi xi,  Phi = He(E^T P F) + sum_k [s_sig^T S s_sig - (1 - T_k') s_del^T S s_del
                                                  + h_k r_sig^T R r_sig - (1/h_k) r_int^T R r_int].

xi^T Phi xi is convex in any parameter that enters F and the signal maps affinely (the quadratic
terms have S, R >= 0), so Phi < 0 at the vertices implies Phi < 0 on the whole polytope, for
parameters that vary arbitrarily in time (one common P, S, R).  Strict feasibility is posed as
margin maximisation (theory.md section 2): max t s.t. Phi_v <= -t I, P >= t I, S, R >= 0,
tr P + sum tr S + sum tr R <= 1; a positive answer is re-verified in double precision from the
returned matrices (S, R projected onto the PSD cone, P symmetrised) before it is called certified.
Solver failures give the verdict "numerically inconclusive", never an exception.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time
import warnings

import numpy as np

from teleop_drake.errors import ConfigError

CERTIFIED = "certified"
NOT_FOUND = "no certificate found"
INCONCLUSIVE = "numerically inconclusive"


@dc.dataclass
class ChannelTerms:
    """One delay channel's maps at a vertex (rows act on xi) and the delay rate T' there."""

    s_sig: np.ndarray
    s_del: np.ndarray
    r_sig: np.ndarray
    r_int: np.ndarray
    tdot: float


@dc.dataclass
class LKVertex:
    """One vertex of the parameter polytope: zeta' = F xi and the channel terms."""

    F: np.ndarray
    channels: list
    label: str = ""


@dc.dataclass
class LKProblem:
    """A Lyapunov-Krasovskii feasibility problem (theory.md section 2).

    ``E`` selects zeta from xi; ``h``: delay bound per channel; ``block``: if > 1, every decision
    matrix is P_small (x) I_block (the Kronecker structure of theory.md section 3, state blocks of
    size ``block``); ``scalings``: candidate diagonal congruence scalings of xi (vectors of length
    dim xi / block), tried in order until one verifies.
    """

    E: np.ndarray
    vertices: list
    h: list
    block: int = 1
    scalings: list = dc.field(default_factory=lambda: [None])
    name: str = ""

    def __post_init__(self):
        for k, hk in enumerate(self.h):
            if not (math.isfinite(hk) and hk > 0):
                raise ConfigError(f"h[{k}]", f"delay bound must be positive and finite, got {hk!r}")
        for v in self.vertices:
            if v.F.shape != self.E.shape:
                raise ConfigError("F", f"shape {v.F.shape} does not match E {self.E.shape}")
            if len(v.channels) != len(self.h):
                raise ConfigError("channels", f"{len(v.channels)} channel terms for {len(self.h)} channels")
            for c in v.channels:
                if not (-1 < c.tdot < 1):
                    raise ConfigError("mu", f"delay rate must lie in (-1, 1), got {c.tdot!r}")


@dc.dataclass
class LKResult:
    """Outcome of :func:`solve_lk`: verdict, margin t*, double-precision re-verification figures."""

    verdict: str
    margin: float = float("nan")
    max_rel_eig: float = float("nan")
    cond_P: float = float("nan")
    status: str = ""
    scaling: int = -1
    seconds: float = 0.0
    n_lmis: int = 0
    detail: str = ""
    P: np.ndarray | None = None

    @property
    def certified(self) -> bool:
        """True iff the verdict is ``certified`` (re-verified in double precision)."""
        return self.verdict == CERTIFIED

    def as_dict(self) -> dict:
        """JSON-ready dictionary of the result."""
        return {"verdict": self.verdict, "margin": self.margin, "max_rel_eig": self.max_rel_eig,
                "cond_P": self.cond_P, "status": self.status, "scaling": self.scaling,
                "seconds": self.seconds, "n_lmis": self.n_lmis, "detail": self.detail}


def _phi_numeric(E, vertex, P, S, R, h):
    """Phi of one vertex in double precision (module docstring)."""
    phi = E.T @ P @ vertex.F
    phi = phi + phi.T
    for c, Sk, Rk, hk in zip(vertex.channels, S, R, h):
        phi += c.s_sig.T @ Sk @ c.s_sig - (1 - c.tdot) * c.s_del.T @ Sk @ c.s_del
        phi += hk * c.r_sig.T @ Rk @ c.r_sig - (1 / hk) * c.r_int.T @ Rk @ c.r_int
    return 0.5 * (phi + phi.T)


def _scale_problem(problem: LKProblem, scale):
    """Congruence xi = D xi_tilde (zeta = D_zeta zeta_tilde): returns E, vertices in new coordinates."""
    if scale is None:
        return problem.E, problem.vertices
    d = np.kron(np.asarray(scale, dtype=float), np.ones(problem.block))
    D = np.diag(d)
    zeta_idx = np.argmax(problem.E, axis=1)  # E is a selection
    dz_inv = np.diag(1.0 / d[zeta_idx])
    E = dz_inv @ problem.E @ D
    vertices = []
    for v in problem.vertices:
        chans = [ChannelTerms(c.s_sig @ D, c.s_del @ D, c.r_sig @ D, c.r_int @ D, c.tdot) for c in v.channels]
        vertices.append(LKVertex(dz_inv @ v.F @ D, chans, v.label))
    return E, vertices


def verify(E, vertices, P, S, R, h, tol: float = 1e-11, cond_max: float = 1e12):
    """Double-precision re-verification: S, R projected onto the PSD cone, every Phi_v checked.

    Returns (ok, worst max-eigenvalue/norm ratio, cond(P)).
    """
    P = 0.5 * (P + P.T)
    S = [_psd(x) for x in S]
    R = [_psd(x) for x in R]
    ev_p = np.linalg.eigvalsh(P)
    cond = float(ev_p[-1] / ev_p[0]) if ev_p[0] > 0 else float("inf")
    worst = -float("inf")
    for v in vertices:
        phi = _phi_numeric(E, v, P, S, R, h)
        norm = np.linalg.norm(phi, 2)
        worst = max(worst, float(np.linalg.eigvalsh(phi)[-1] / norm) if norm > 0 else 0.0)
    ok = bool(ev_p[0] > 0 and cond < cond_max and worst < -tol)
    return ok, worst, cond


def _psd(x):
    x = 0.5 * (x + x.T)
    w, v = np.linalg.eigh(x)
    return (v * np.maximum(w, 0.0)) @ v.T


def _solve_once(E, vertices, h, block, solver_opts):
    import cvxpy as cp

    nz = E.shape[0] // block
    m = [vertices[0].channels[k].s_sig.shape[0] // block for k in range(len(h))]
    eye_b = np.eye(block)
    P_s = cp.Variable((nz, nz), symmetric=True)
    S_s = [cp.Variable((mk, mk), symmetric=True) for mk in m]
    R_s = [cp.Variable((mk, mk), symmetric=True) for mk in m]
    t = cp.Variable()

    def kron(x):
        return x if block == 1 else cp.kron(x, eye_b)

    P, S, R = kron(P_s), [kron(x) for x in S_s], [kron(x) for x in R_s]
    cons = [P_s >> t * np.eye(nz)]
    cons += [x >> 0 for x in S_s + R_s]
    cons += [cp.trace(P_s) + sum(cp.trace(x) for x in S_s + R_s) <= 1]
    nxi = E.shape[1]
    for v in vertices:
        phi = E.T @ P @ v.F
        phi = phi + phi.T
        for c, Sk, Rk, hk in zip(v.channels, S, R, h):
            phi = phi + c.s_sig.T @ Sk @ c.s_sig - (1 - c.tdot) * (c.s_del.T @ Sk @ c.s_del)
            phi = phi + hk * (c.r_sig.T @ Rk @ c.r_sig) - (1 / hk) * (c.r_int.T @ Rk @ c.r_int)
        phi = 0.5 * (phi + phi.T)
        cons.append(phi << -t * np.eye(nxi))
    prob = cp.Problem(cp.Maximize(t), cons)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prob.solve(solver=cp.CLARABEL, **solver_opts)
    if t.value is None or P_s.value is None:
        return prob.status, None
    expand = (lambda x: x) if block == 1 else (lambda x: np.kron(x, eye_b))
    return prob.status, (float(t.value), expand(P_s.value), [expand(x.value) for x in S_s],
                         [expand(x.value) for x in R_s])


_SVEC_IDX: dict = {}


def _svec(M):
    """Clarabel's PSD-triangle vector of a symmetric matrix: upper triangle by columns, off-diagonals x sqrt 2."""
    m = M.shape[0]
    if m not in _SVEC_IDX:
        iu = np.triu_indices(m)
        order = np.lexsort((iu[0], iu[1]))  # column-major upper triangle: sort by (col, row)
        rows, cols = iu[0][order], iu[1][order]
        _SVEC_IDX[m] = (rows, cols, np.where(rows == cols, 1.0, math.sqrt(2.0)))
    rows, cols, w = _SVEC_IDX[m]
    return M[rows, cols] * w


def _sym_basis(m):
    out = []
    for i in range(m):
        for j in range(i, m):
            B = np.zeros((m, m))
            B[i, j] = B[j, i] = 1.0
            out.append(B)
    return out


def _solve_once_direct(E, vertices, h, block, solver_opts):
    """The margin problem of :func:`solve_lk` assembled directly for Clarabel (same mathematics as
    the cvxpy path :func:`_solve_once`; about ten times faster because nothing is canonicalised)."""
    import clarabel
    import scipy.sparse as sp

    nz = E.shape[0] // block
    m = [vertices[0].channels[k].s_sig.shape[0] // block for k in range(len(h))]
    eye_b = np.eye(block)

    def kron(x):
        return x if block == 1 else np.kron(x, eye_b)

    bp = _sym_basis(nz)
    bs = [_sym_basis(mk) for mk in m]
    nP = len(bp)
    nS = [len(b) for b in bs]
    nvar = nP + 2 * sum(nS) + 1
    it = nvar - 1
    cols_rows, cones = [], []
    b_parts = []
    # trace normalisation: 1 - tr(P) - sum tr(S) - sum tr(R) >= 0
    row = np.zeros(nvar)
    row[:nP] = [np.trace(B) for B in bp]
    off = nP
    for k in range(len(m)):
        for _ in range(2):
            row[off:off + nS[k]] = [np.trace(B) for B in bs[k]]
            off += nS[k]
    cols_rows.append(row[None, :])
    b_parts.append(np.array([1.0]))
    cones.append(clarabel.NonnegativeConeT(1))
    # P - t I >= 0
    blockA = np.zeros((nz * (nz + 1) // 2, nvar))
    for j, B in enumerate(bp):
        blockA[:, j] = -_svec(B)
    blockA[:, it] = _svec(np.eye(nz))
    cols_rows.append(blockA)
    b_parts.append(np.zeros(blockA.shape[0]))
    cones.append(clarabel.PSDTriangleConeT(nz) if nz > 1 else clarabel.NonnegativeConeT(1))
    # S_k, R_k >= 0
    off = nP
    for k in range(len(m)):
        for _ in range(2):
            blk = np.zeros((m[k] * (m[k] + 1) // 2, nvar))
            for j, B in enumerate(bs[k]):
                blk[:, off + j] = -_svec(B)
            off += nS[k]
            cols_rows.append(blk)
            b_parts.append(np.zeros(blk.shape[0]))
            cones.append(clarabel.PSDTriangleConeT(m[k]) if m[k] > 1 else clarabel.NonnegativeConeT(1))
    # vertex LMIs: -Phi_v(x) - t I >= 0
    nxi = E.shape[1]
    sv_eye = _svec(np.eye(nxi))
    P_full = [kron(B) for B in bp]
    S_full = [[kron(B) for B in bs[k]] for k in range(len(m))]
    for v in vertices:
        blk = np.zeros((nxi * (nxi + 1) // 2, nvar))
        for j, Pj in enumerate(P_full):
            phi = E.T @ Pj @ v.F
            blk[:, j] = _svec(phi + phi.T)
        off = nP
        for k, c in enumerate(v.channels):
            for Sj in S_full[k]:
                phi = c.s_sig.T @ Sj @ c.s_sig - (1 - c.tdot) * c.s_del.T @ Sj @ c.s_del
                blk[:, off] = _svec(0.5 * (phi + phi.T))
                off += 1
            for Rj in S_full[k]:
                phi = h[k] * c.r_sig.T @ Rj @ c.r_sig - (1 / h[k]) * c.r_int.T @ Rj @ c.r_int
                blk[:, off] = _svec(0.5 * (phi + phi.T))
                off += 1
        blk[:, it] = sv_eye
        cols_rows.append(blk)
        b_parts.append(np.zeros(blk.shape[0]))
        cones.append(clarabel.PSDTriangleConeT(nxi))
    A = sp.csc_matrix(np.vstack(cols_rows))
    b = np.concatenate(b_parts)
    q = np.zeros(nvar)
    q[it] = -1.0
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in solver_opts.items():  # e.g. max_iter, tol_gap_rel, verbose
        setattr(settings, key, value)
    solver = clarabel.DefaultSolver(sp.csc_matrix((nvar, nvar)), q, A, b, cones, settings)
    sol = solver.solve()
    status = str(sol.status)
    status = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate"}.get(status.split(".")[-1], status)
    x = np.asarray(sol.x)
    if not np.all(np.isfinite(x)) or status not in ("optimal", "optimal_inaccurate"):
        return status, None

    def unpack(vals, basis):
        return sum(v * B for v, B in zip(vals, basis))

    P = kron(unpack(x[:nP], bp))
    off, S, R = nP, [], []
    for k in range(len(m)):
        S.append(kron(unpack(x[off:off + nS[k]], bs[k])))
        off += nS[k]
        R.append(kron(unpack(x[off:off + nS[k]], bs[k])))
        off += nS[k]
    return status, (float(x[it]), P, S, R)


def solve_lk(problem: LKProblem, tol: float = 1e-11, solver_opts: dict | None = None,
             t_floor: float = 1e-9, backend: str = "clarabel") -> LKResult:
    """See :func:`_solve_lk`; runs with single-threaded BLAS (the matrices are small)."""
    from ._blas import single_thread_blas

    with single_thread_blas():
        return _solve_lk(problem, tol, solver_opts, t_floor, backend)


def _solve_lk(problem: LKProblem, tol: float = 1e-11, solver_opts: dict | None = None,
              t_floor: float = 1e-9, backend: str = "clarabel") -> LKResult:
    """Margin maximisation + double-precision re-verification over the problem's scalings.

    Verdict ``certified`` iff some scaling yields t* > 0 whose matrices pass :func:`verify`;
    ``no certificate found`` if the solver reports an optimal t* <= ``t_floor`` (zero within the
    solver's accuracy, under the trace normalisation); otherwise
    ``numerically inconclusive`` (solver errors, or positive t* that fails re-verification).
    ``backend``: "clarabel" (assembled directly, default) or "cvxpy" (cvxpy + Clarabel, the reference).
    """
    if backend not in ("clarabel", "cvxpy"):
        raise ConfigError("backend", f"must be 'clarabel' or 'cvxpy', got {backend!r}")
    solve_once = _solve_once_direct if backend == "clarabel" else _solve_once
    start = time.perf_counter()
    opts = {"max_iter": 400}
    opts.update(solver_opts or {})
    statuses = []
    best_bad = None
    attempts = [(k, s, opts) for k, s in enumerate(problem.scalings)]
    if backend == "clarabel":  # second pass without Clarabel's equilibration (helps on numerical errors)
        attempts += [(k, s, {**opts, "equilibrate_enable": False}) for k, s in enumerate(problem.scalings)]
    for k, scale, run_opts in attempts:
        E, vertices = _scale_problem(problem, scale)
        try:
            status, sol = solve_once(E, vertices, problem.h, problem.block, run_opts)
        except Exception as exc:  # solver failure: a verdict, never a traceback
            statuses.append(f"scaling {k}: solver error {type(exc).__name__}: {str(exc)[:120]}")
            continue
        statuses.append(f"scaling {k}{'' if run_opts is opts else ' (no equilibration)'}: {status}")
        if sol is None:
            continue
        t_star, P, S, R = sol
        if status == "optimal" and t_star <= t_floor:
            return LKResult(NOT_FOUND, margin=t_star, status="; ".join(statuses), scaling=k,
                            seconds=time.perf_counter() - start, n_lmis=len(vertices),
                            detail=f"optimal margin t* = {t_star:.3g} <= {t_floor:g} (solver accuracy)")
        if t_star > 0:
            ok, worst, cond = verify(E, vertices, P, S, R, problem.h, tol=tol)
            if ok:
                return LKResult(CERTIFIED, margin=t_star, max_rel_eig=worst, cond_P=cond,
                                status="; ".join(statuses), scaling=k,
                                seconds=time.perf_counter() - start, n_lmis=len(vertices),
                                detail="re-verified in double precision", P=P)
            best_bad = (t_star, worst, cond)
    res = LKResult(INCONCLUSIVE, status="; ".join(statuses), seconds=time.perf_counter() - start,
                   n_lmis=len(problem.vertices))
    if best_bad is not None:
        res.margin, res.max_rel_eig, res.cond_P = best_bad
        res.detail = "solver margin > 0 but the double-precision re-verification failed"
    else:
        res.detail = "no scaling gave a usable solver answer"
    return res


def bisect_h(make_problem, guess: float, rel_tol: float = 0.01, h_min: float = 1e-4, max_solves: int = 40,
             **kw):
    """Largest certified value of a scalar delay parameter by bisection (theory.md section 2).

    ``make_problem(h)`` builds the LKProblem for that value.  Starting from ``guess`` the bracket is
    grown (x2) or shrunk (/4, down to ``h_min``) until it holds a certified and a failed value, then
    bisected to relative width ``rel_tol``.  Returns (h_certified or 0.0, result there or None, solves).
    """
    if not (math.isfinite(guess) and guess > 0):
        raise ConfigError("h", f"initial guess must be positive, got {guess!r}")
    solves = 0

    def run(h):
        nonlocal solves
        solves += 1
        return solve_lk(make_problem(h), **kw)

    res = run(guess)
    if res.certified:
        lo, lo_res, hi = guess, res, None
        while solves < max_solves:
            cand = 2 * lo
            r = run(cand)
            if r.certified:
                lo, lo_res = cand, r
            else:
                hi = cand
                break
        if hi is None:
            return lo, lo_res, solves
    else:
        hi, lo, lo_res = guess, None, None
        while solves < max_solves:
            cand = hi / 4
            if cand < h_min:
                return 0.0, None, solves
            r = run(cand)
            if r.certified:
                lo, lo_res = cand, r
                break
            hi = cand
        if lo is None:
            return 0.0, None, solves
    while hi / lo - 1 > rel_tol and solves < max_solves:
        mid = math.sqrt(lo * hi) if hi / lo > 1.5 else 0.5 * (lo + hi)
        r = run(mid)
        if r.certified:
            lo, lo_res = mid, r
        else:
            hi = mid
    return lo, lo_res, solves


def textbook_problem(A, Ad, h: float, mu: float = 0.0) -> LKProblem:
    """x' = A x + Ad x(t - T), 0 <= T <= h, |T'| <= mu, with the simple functional
    V = x^T P x + int x^T S x + int int x_dot^T R x_dot and Jensen's bound (theory.md section 6)."""
    A = np.asarray(A, dtype=float)
    Ad = np.asarray(Ad, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ConfigError("A", f"must be square, got shape {A.shape}")
    if Ad.shape != A.shape:
        raise ConfigError("Ad", f"must have the shape of A {A.shape}, got {Ad.shape}")
    if not (math.isfinite(h) and h > 0):
        raise ConfigError("h", f"must be positive, got {h!r}")
    if not (0 <= mu < 1):
        raise ConfigError("mu", f"must lie in [0, 1), got {mu!r}")
    n = A.shape[0]
    eye, zero = np.eye(n), np.zeros((n, n))
    E = np.hstack([eye, zero])
    F = np.hstack([A, Ad])
    rates = [0.0] if mu == 0 else [-mu, mu]
    vertices = [LKVertex(F, [ChannelTerms(E, np.hstack([zero, eye]), F, np.hstack([eye, -eye]), r)])
                for r in rates]
    return LKProblem(E=E, vertices=vertices, h=[h], name="textbook")
