"""The gain half of the alternating (P-K) synthesis iteration (docs/theory.md §7)."""

from __future__ import annotations

import numpy as np

from teleop_drake.errors import ConfigError

from .conic import _solve_direct
from .lkproblem import LKProblem
from .lmi_compile import _compile, _scale_problem, _Term, _Var


def gain_step(problem: LKProblem, scale, values: dict, gain_maps: list, bounds: list,
              solver_opts: dict | None = None):
    """The gain half of an alternating (P-K) iteration (docs/theory.md §7): with P fixed at the value of
    a previous certificate, the Jensen LMIs are affine in the gains, F(g) = F_const + sum_k g_k F_k, so
    max t over (g, S, R, multipliers) s.t. Phi_v(g) <= -t I, tr S + tr R <= 1 - tr P, g in its box, is
    an SDP.  ``gain_maps``: per vertex (F_const, [F_k]) in the problem's original coordinates;
    ``bounds``: (lo, hi) per gain.  Returns (t, gains) or (None, None).  The previous certificate's
    (S, R, multipliers, gains) is feasible here, so t does not decrease."""
    from ._blas import single_thread_blas

    if problem.functional.kind != "jensen":
        raise ConfigError("functional", "the alternating gain step is implemented for the Jensen functional")
    if problem.small is not None:
        raise ConfigError("small", "the gain step takes a problem without a decoupled companion (split_diagonal=False)")
    E, vertices = _scale_problem(problem, scale)
    d = None if scale is None else np.kron(np.asarray(scale, dtype=float), np.ones(problem.block))
    comp = _compile(problem, E, vertices)
    P = np.kron(values["P"], np.eye(problem.block)) if problem.block > 1 else values["P"]
    nz = P.shape[0]
    PE = P @ E
    comp.variables.pop("P")
    comp.variables["one"] = _Var("one", 1, 1, nz, True)
    ng = len(bounds)
    for k in range(ng):
        comp.variables[f"g{k}"] = _Var(f"g{k}", 1, 1, nz, True)
    zeta_idx = np.argmax(np.abs(problem.E), axis=1)
    D = None if d is None else np.diag(d)
    dz_inv = None if d is None else np.diag(1.0 / d[zeta_idx])

    def tr(Fm):
        return Fm if d is None else dz_inv @ Fm @ D

    new_lmis = []
    for (terms, dim), (F_const, F_ks) in zip(comp.lmis, gain_maps):
        rest = [t for t in terms if t.var != "P"]
        gterms = [_Term("one", PE, tr(F_const), 1.0, True)]
        gterms += [_Term(f"g{k}", PE, tr(Fk), 1.0, True) for k, Fk in enumerate(F_ks)]
        new_lmis.append((gterms + rest, dim))
    comp.lmis = new_lmis
    comp.psd = [c for c in comp.psd if c[0][0].var != "P"]
    comp.trace = [n for n in comp.trace if n != "P"]
    comp.trace_rhs = max(1.0 - float(np.trace(values["P"])), 1e-6)
    comp.bounds = [("one", 1.0, 1.0)] + [(f"g{k}", lo, hi) for k, (lo, hi) in enumerate(bounds)]
    opts = {"max_iter": 400}
    opts.update(solver_opts or {})
    with single_thread_blas():
        status, sol = _solve_direct(comp, opts)
    if sol is None:
        return None, None
    t, vals = sol
    return t, [float(vals[f"g{k}"][0, 0]) for k in range(ng)]
