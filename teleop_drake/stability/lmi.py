"""Generic delay-dependent Lyapunov-Krasovskii LMI engine (docs/theory.md §2 and §3).

A problem is a set of vertices, each giving zeta0' = F xi0 (zeta0 = E xi0, the base Lyapunov state)
and, per delay channel k (0 <= T_k(t) <= h_k, |T_k'| <= mu_k), linear maps of xi0: the signal
sigma_k under the S integrals and its delayed values, the derivative y_k' of the delayed quantity y_k
(the integrand of the R double integral) and the delay differences eta1 = y(t) - y(t - T),
eta2 = y(t - T) - y(t - h).  The functional is chosen by name (:func:`parse_functional`):

``jensen``
    V = zeta0' P zeta0 + sum_k int_{t-T}^t sigma' S sigma + sum_k int_{-h}^0 int_{t+a}^t y'' R y' with
    Jensen's bound int_{t-T}^t y'' R y' >= (1/h) eta1' R eta1 (docs/theory.md §2.1).
``bessel-legendre:N`` (``wirtinger`` = order 1)
    The P-state is augmented with Legendre moments of y over the delay window(s) and the double
    integral is bounded by the Bessel-Legendre inequality of order N (docs/theory.md §2.2).  For a
    constant delay (``constant=True``: T = h) one window [t - h, t]; for a time-varying delay two
    windows [t - T, t] and [t - h, t - T], S1 and S2 integrals, and the reciprocally convex
    combination (slack X) that removes the 1/alpha, 1/(1 - alpha) factors (docs/theory.md §2.3).

Every vertex quadratic form is multi-affine in (T, parameters) plus convex terms, so Phi < 0 at the
vertices (T_k in {0, h_k} for the time-varying two-window case) implies Phi < 0 on the polytope, for
parameters that vary arbitrarily in time (one common P, S, R, X).  Strict feasibility is posed as
margin maximisation: max t s.t. Phi_v <= -t I, P >= t I, S, R >= 0, RCC >= 0,
tr P + sum tr S + sum tr R <= 1, assembled directly for Clarabel (or CVXOPT, :mod:`.solvers`).  A positive answer
is re-verified in double precision from the returned matrices before it is called certified
(:func:`verify`).  Solver failures give the verdict "numerically inconclusive", never an exception.

This module holds the solve (:func:`solve_lk`, :func:`bisect_h`) and re-exports the engine's parts:
:mod:`.functional`, :mod:`.lkproblem`, :mod:`.lmi_compile`, :mod:`.conic`, :mod:`.textbook`, :mod:`.gain_step`.
"""

from __future__ import annotations

import math
import time

import numpy as np

from teleop_drake.errors import ConfigError

from .conic import (_eval_terms, _psd, _solve_direct, _svec, _svec_index, _term_block, _term_columns,  # noqa: F401
                    assemble_margin, verify)
from .functional import FUNCTIONAL_NAMES, MAX_ORDER, Functional, legendre_coefficients, parse_functional  # noqa: F401
from .gain_step import gain_step  # noqa: F401
from .lkproblem import CERTIFIED, INCONCLUSIVE, NOT_FOUND, ChannelTerms, LKProblem, LKResult, LKVertex  # noqa: F401
from .lmi_compile import (_compile, _Compiled, _multiplier_terms, _scale_problem, _shift, _stack_blocks,  # noqa: F401
                          _Term, _Var, compile_problem)
from .solvers import SOLVERS, solve_cvxopt
from .textbook import textbook_problem  # noqa: F401


def solve_lk(problem: LKProblem, tol: float = 1e-11, solver_opts: dict | None = None,
             t_floor: float = 1e-9, solver: str = "clarabel") -> LKResult:
    """See :func:`_solve_lk`; runs with single-threaded BLAS (the matrices are small).  ``solver``:
    "clarabel" (default) or "cvxopt" (:mod:`.solvers`); "both" runs :func:`cross_check`."""
    from ._blas import single_thread_blas

    if solver == "both":
        with single_thread_blas():
            return cross_check(problem, tol=tol)[0]
    with single_thread_blas():
        return _solve_lk(problem, tol, solver_opts, t_floor, solver)


def cross_check(problem, tol: float = 1e-11):
    """Solve ``problem`` with both back ends (each answer re-verified in double precision,
    :func:`solve_lk`) and return (the verdict's result, {solver: figures}).

    The verdict is "certified" iff at least one solver's matrices pass the re-verification; its margin
    is the larger verified one and ``result.solver`` names the solver that found it.  Both figures stay
    in the second value: verdict, margin t*, status and seconds per solver."""
    results = {s: solve_lk(problem, tol=tol, solver=s) for s in SOLVERS}
    figures = {s: {"verdict": r.verdict, "margin": r.margin, "status": r.status, "seconds": r.seconds,
                   "max_rel_eig": r.max_rel_eig} for s, r in results.items()}
    certified = [r for r in results.values() if r.verdict == CERTIFIED]
    if certified:
        best = max(certified, key=lambda r: r.margin)
    else:  # neither certifies: prefer a "no certificate found" over "inconclusive", Clarabel first
        best = next((r for r in results.values() if r.verdict != "numerically inconclusive"), results["clarabel"])
    best.cross = figures
    return best, figures


def _solve_lk(problem: LKProblem, tol: float = 1e-11, solver_opts: dict | None = None,
              t_floor: float = 1e-9, solver: str = "clarabel") -> LKResult:
    """Margin maximisation + double-precision re-verification over the problem's scalings
    (docs/theory.md §2.4).

    Verdict ``certified`` iff some scaling yields t* > 0 whose matrices pass :func:`verify`;
    ``no certificate found`` if the solver reports an optimal t* <= ``t_floor`` (zero within the
    solver's accuracy, under the trace normalisation); otherwise ``numerically inconclusive``
    (solver errors, or positive t* that fails re-verification).  A second pass without Clarabel's
    equilibration follows the scalings (it helps on numerical errors).  ``solver="cvxopt"``: the same
    problem by CVXOPT (:func:`.solvers.solve_cvxopt`), over the scalings; the result names its solver.
    """
    if solver not in SOLVERS:
        raise ConfigError("solver", f"must be one of {', '.join(SOLVERS)} or both, got {solver!r}")
    start = time.perf_counter()
    opts = {"max_iter": 400} if solver == "clarabel" else {}
    opts.update(solver_opts or {})
    statuses = []
    best_bad = None
    fname = problem.functional.name
    attempts = [(k, s, opts) for k, s in enumerate(problem.scalings)]
    if solver == "clarabel":
        attempts += [(k, s, {**opts, "equilibrate_enable": False}) for k, s in enumerate(problem.scalings)]
    backend = _solve_direct if solver == "clarabel" else solve_cvxopt
    size = 0
    n_lmis = 0
    for k, scale, run_opts in attempts:
        comp = compile_problem(problem, scale)
        size = comp.lmis[0][1]
        n_lmis = len(comp.lmis)
        try:
            status, sol = backend(comp, run_opts)
        except Exception as exc:  # solver failure: a verdict, never a traceback
            statuses.append(f"scaling {k}: solver error {type(exc).__name__}: {str(exc)[:120]}")
            continue
        statuses.append(f"scaling {k}{'' if run_opts is opts else ' (no equilibration)'}: {status}")
        if sol is None:
            continue
        t_star, values = sol
        if status == "optimal" and t_star <= t_floor:
            return LKResult(NOT_FOUND, margin=t_star, status="; ".join(statuses), scaling=k,
                            seconds=time.perf_counter() - start, n_lmis=n_lmis,
                            detail=f"optimal margin t* = {t_star:.3g} <= {t_floor:g} (solver accuracy)",
                            functional=fname, size=size, solver=solver)
        if t_star > 0:
            ok, worst, cond = verify(comp, values, tol=tol)
            if ok:
                return LKResult(CERTIFIED, margin=t_star, max_rel_eig=worst, cond_P=cond,
                                status="; ".join(statuses), scaling=k,
                                seconds=time.perf_counter() - start, n_lmis=n_lmis,
                                detail="re-verified in double precision", P=values["P"],
                                functional=fname, size=size, values=values,
                                scale=None if scale is None else np.asarray(scale, dtype=float),
                                block=problem.block, solver=solver)
            best_bad = (t_star, worst, cond)
    res = LKResult(INCONCLUSIVE, status="; ".join(statuses), seconds=time.perf_counter() - start,
                   n_lmis=len(problem.vertices), functional=fname, size=size, solver=solver)
    if best_bad is not None:
        res.margin, res.max_rel_eig, res.cond_P = best_bad
        res.detail = "solver margin > 0 but the double-precision re-verification failed"
    else:
        res.detail = "no scaling gave a usable solver answer"
    return res


def bisect_h(make_problem, guess: float, rel_tol: float = 0.01, h_min: float = 1e-4, max_solves: int = 40,
             **kw):
    """Largest certified value of a scalar delay parameter by bisection (docs/theory.md §2.4).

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
