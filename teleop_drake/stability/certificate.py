"""The correct delay-dependent certificate of the teleoperator (docs/theory.md §1-§4).

Reduced coordinates (section 1, no zero mode), the functional of section 2 with one S_i, R_i per
delay channel on the velocity q_dot_i, Jensen's bound, and the parameter polytope

    theta_l, theta_r (inverse inertias), beta_l, beta_r (eq. (35)), T_l', T_r' in {-mu, +mu}.

Strengths, always reported by name:

* ``global`` -- one (P, S, R) for independently and arbitrarily time-varying M_l^-1, M_r^-1 as n x n
  matrices (docs/theory.md §3): P (x) I_n, the non-commuting pair checked on 2x2 blocks at the vertices
  of a polygon (16-gon or finer) circumscribing the circle of rank-one directions; rigorous for n = 2
  and, by the two-subspace reduction (docs/theory.md §3), for every n >= 2.
* ``global-scalar`` -- the same with scalar theta (a per-joint analysis, labelled as such).
* ``frozen`` -- frozen inertia (section 4): log-spaced theta cells with one (P, S, R) per cell and
  theta_l = theta_r inside a cell (nominal); for the uncertain system the two arms' true masses
  differ, so theta_r ranges over the cell widened by kappa = (1+eps)/(1-eps).  Covers the
  linearisation at every equilibrium and slow inertia variation, not arbitrary motion.  Failing
  cells are split (up to ``max_depth`` times) before the verdict is "no certificate found".

Uncertain systems use the relative reading of delta_M (docs/errata.md §10, :func:`.uncertainty.beta_bounds`),
beta treated as a scalar multiple of the identity on its interval (stated simplification).

The vertex sets are in :mod:`.theta_vertices`, the LK problem in :mod:`.teleop_lk`, the sublevel set and
the assumption sentences in :mod:`.sublevel` (re-exported here).
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import math
import os
import time

import numpy as np

from teleop_drake.errors import ConfigError

from .lmi import CERTIFIED, INCONCLUSIVE, NOT_FOUND, LKProblem, parse_functional, solve_lk
from .model import LoopGains
from .sublevel import _MODEL_WORDS, certificate_assumptions, velocity_sublevel  # noqa: F401
from .teleop_lk import MU_FLOOR, NormBounded, _scalings, _sqrt_psd, teleop_problem  # noqa: F401
from .theta_vertices import (N_POLY_DIAGONAL, _rank_one, polygon_size, theta_pairs,  # noqa: F401
                             theta_pairs_diagonal)
from .uncertainty import DelayBounds, beta_bounds, default_uncertainty

STRENGTHS = ("global", "global-scalar", "frozen")
UNCERTAINTY_MODELS = ("norm-bounded", "scalar-beta")


def solve_many(problems: list, solver: str = "clarabel") -> list:
    """:func:`.lmi.solve_lk` for independent problems (e.g. the frozen certificate's cells, docs/theory.md §4)
    on up to ``os.cpu_count()`` threads (Clarabel releases the GIL), BLAS single-threaded; results in order.
    ``solver``: "clarabel", "cvxopt" or "both" (:func:`.lmi.cross_check`)."""
    from concurrent.futures import ThreadPoolExecutor

    from ._blas import single_thread_blas
    from .lmi import _solve_lk
    from .lmi import cross_check

    def one(p):
        return cross_check(p)[0] if solver == "both" else _solve_lk(p, solver=solver)

    workers = min(len(problems), os.cpu_count() or 1)
    with single_thread_blas():
        if workers <= 1:
            return [one(p) for p in problems]
        with ThreadPoolExecutor(workers) as ex:
            return list(ex.map(one, problems))


@dc.dataclass
class CertificateResult:
    """Verdict of one strength of the certificate, with margin and the per-cell detail."""

    strength: str
    verdict: str
    uncertain: bool
    delays: DelayBounds
    margin: float = float("nan")
    seconds: float = 0.0
    n_lmis: int = 0
    cells: list = dc.field(default_factory=list)
    detail: str = ""
    functional: str = "jensen"
    constant: bool = False
    assumptions: list = dc.field(default_factory=list)
    sublevel: dict = dc.field(default_factory=dict)
    solver: str = "clarabel"      # the interior-point code whose re-verified answer gives the margin
    solvers: dict = dc.field(default_factory=dict)  # both codes' figures when cross-checked

    @property
    def certified(self) -> bool:
        """True iff the verdict is ``certified`` (re-verified in double precision)."""
        return self.verdict == CERTIFIED

    def as_dict(self) -> dict:
        """JSON-ready dictionary of the result."""
        return {"strength": self.strength, "verdict": self.verdict, "uncertain": self.uncertain,
                "h_l": self.delays.h_l, "h_r": self.delays.h_r, "mu_l": self.delays.mu_l,
                "mu_r": self.delays.mu_r, "margin": self.margin, "seconds": self.seconds,
                "n_lmis": self.n_lmis, "detail": self.detail, "functional": self.functional,
                "delay": "constant T = h" if self.constant else "time-varying 0 <= T <= h, |T'| <= mu",
                "assumptions": list(self.assumptions), "sublevel": dict(self.sublevel),
                "solver": self.solver, "solvers": dict(self.solvers),
                "cells": [{"theta": c[0], "verdict": c[1], "margin": c[2]} for c in self.cells]}

    def summary(self) -> str:
        """One-line human-readable verdict."""
        d = self.delays
        delay = "constant T = h" if self.constant else f"mu = {d.mu_l:g}/{d.mu_r:g}"
        s = (f"{self.strength} certificate [{self.functional}] ({'uncertain' if self.uncertain else 'nominal'}, "
             f"h = {d.h_l:g}/{d.h_r:g}, {delay}): {self.verdict}")
        if self.certified:
            s += f", margin {self.margin:.3g} ({self.solver}"
            other = [f"{k} {v['margin']:.3g}" if v.get("verdict") == CERTIFIED else f"{k}: {v.get('verdict')}"
                     for k, v in self.solvers.items() if k != self.solver and isinstance(v, dict) and "verdict" in v]
            s += (f"; {', '.join(other)}" if other else "") + ")"
        if self.detail:
            s += f" [{self.detail}]"
        return s


def certify(gains: LoopGains, strength: str = "frozen", delays: DelayBounds | None = None,
            uncertain: bool = False, unc=None, reading: str = "relative", n_poly: int = 16,
            cells: int = 6, max_depth: int = 2, functional="jensen", constant: bool = False,
            uncertainty: str = "norm-bounded", gravity: bool | None = None,
            solver: str = "clarabel") -> CertificateResult:
    """Run one strength of the correct certificate (docs/theory.md §2-§4) at the given delay bounds,
    with the named functional (docs/theory.md §2); ``constant``: constant delays T = h.
    ``uncertainty`` (uncertain system only): "norm-bounded" (the matrix-valued mismatch as
    norm-bounded inputs, docs/theory.md §5.2) or "scalar-beta" (beta a scalar times I on its
    interval, docs/theory.md §5.1).  The result lists the assumptions the verdict rests on, and for
    the global norm-bounded certificate the sublevel set on which the speed bound is proved.
    ``gravity``: cover the gravity mismatch as a norm-bounded input with the gradient bound
    ``unc.gravity_gradient`` (a rigorous enclosure by default; docs/theory.md §5.4).  None (default):
    on for the uncertain norm-bounded certificate of scalar gains, where it applies; False leaves it
    out (the verdict then says it is not covered).  ``solver``: "clarabel", "cvxopt" or "both" (both
    interior-point codes, each answer re-verified; the margin is the larger verified one and the result
    names its solver and keeps both figures, docs/theory.md §2.4)."""
    from .solvers import SOLVER_CHOICES

    if solver not in SOLVER_CHOICES:
        raise ConfigError("solver", f"must be one of {', '.join(SOLVER_CHOICES)}, got {solver!r}")
    if uncertainty not in UNCERTAINTY_MODELS:
        raise ConfigError("uncertainty", f"must be one of {', '.join(UNCERTAINTY_MODELS)}, got {uncertainty!r}")
    fn = parse_functional(functional)
    unc = unc or default_uncertainty()
    if gravity is None:
        gravity = bool(uncertain and uncertainty == "norm-bounded" and getattr(gains, "is_scalar", True))
    if gravity and not (uncertain and uncertainty == "norm-bounded"):
        raise ConfigError("gravity", "the gravity mismatch is covered by the uncertain norm-bounded certificate only")
    res = _certify(gains, strength, delays, uncertain, unc, reading, n_poly, cells, max_depth, fn, constant,
                   uncertainty, gravity, solver)
    res.functional, res.constant = fn.name, bool(constant)
    res.assumptions = certificate_assumptions(strength, uncertain, unc, reading, uncertainty, res.sublevel, gravity)
    return res


def _certify(gains: LoopGains, strength: str = "frozen", delays: DelayBounds | None = None,
            uncertain: bool = False, unc=None, reading: str = "relative", n_poly: int = 16,
            cells: int = 6, max_depth: int = 2, functional="jensen", constant: bool = False,
            uncertainty: str = "norm-bounded", gravity: bool = False, solver: str = "clarabel") -> CertificateResult:
    """:func:`certify` without the assumption list."""
    if strength not in STRENGTHS:
        raise ConfigError("strength", f"must be one of {', '.join(STRENGTHS)}, got {strength!r}")
    if not isinstance(gains, LoopGains):
        raise ConfigError("gains", f"must be a LoopGains, got {type(gains).__name__}")
    delays = delays or DelayBounds()
    unc = unc or default_uncertainty()
    start = time.perf_counter()
    th_min, th_max = unc.theta_range(uncertain)
    if not gains.is_scalar:
        if gravity:
            raise ConfigError("gravity", "the gravity mismatch is not covered for diagonal gains")
        return _certify_diagonal(gains, strength, delays, uncertain, unc, reading, functional, constant,
                                 uncertainty, start, solver)
    nb = None
    if uncertain and uncertainty == "norm-bounded":
        nb = NormBounded.from_uncertainty(unc, gravity)
        bl, br = [gains.local[1]], [gains.remote[1]]
    else:
        bl = beta_bounds(gains.local[1], unc, uncertain, reading)
        br = beta_bounds(gains.remote[1], unc, uncertain, reading)
    if strength in ("global", "global-scalar"):
        matrix = strength == "global" and unc.n >= 2
        # n >= 2 joints: the two-subspace reduction (docs/theory.md §3) makes the n-joint LMI at any pair
        # of extreme points congruent to a direct sum of 1- and 2-joint LMIs, so the 2-joint problem with
        # the n-joint range [a, b] is the n-joint global certificate; n = 1: matrix = scalar
        n = 2 if matrix else 1
        prob = teleop_problem(gains, delays, theta_pairs(th_min, th_max, matrix, n_poly), bl, br, n=n,
                              name=strength, functional=functional, constant=constant, nb=nb)
        res = solve_lk(prob, solver=solver)
        detail = res.detail if res.verdict != CERTIFIED else (
            f"{res.n_lmis} vertex LMIs, max eig/norm {res.max_rel_eig:.2e}, cond P {res.cond_P:.2e}")
        if matrix:
            detail += (f"; non-commuting 2x2 pair on a {polygon_size(th_min, th_max, n_poly)}-gon"
                       + ("" if unc.n == 2 else f", valid for n = {unc.n} joints by the two-subspace reduction "
                          "(docs/theory.md §3)"))
        elif strength == "global":
            detail += "; n = 1: the scalar problem is the matrix one"
        else:
            detail += "; per-joint scalar analysis"
        out = CertificateResult(strength, res.verdict, uncertain, delays, res.margin,
                                time.perf_counter() - start, res.n_lmis, [], detail, solver=res.solver,
                                solvers=res.cross or {})
        if res.certified and nb is not None:
            out.sublevel = velocity_sublevel(res, gains, unc, unc.n if matrix else n)
        return out
    # frozen inertia: log-spaced cells, split failing cells; the cells of one round are independent LMI
    # problems, solved on parallel threads (:func:`solve_many`)
    kappa = (1 + unc.mass_fraction) / (1 - unc.mass_fraction) if uncertain else 1.0
    edges = np.geomspace(th_min, th_max, cells + 1)
    todo = [(edges[k], edges[k + 1], 0) for k in range(cells)]
    done, n_lmis, worst = [], 0, math.inf
    won = {}  # certified cells per solver whose answer gave the cell's margin
    verdict = CERTIFIED
    failed = None

    def cell_problem(a, b):
        if kappa == 1.0:
            pairs = [(a, a), (b, b)]
        else:
            pairs = list(itertools.product((a, b), (max(a / kappa, th_min), min(b * kappa, th_max))))
        return teleop_problem(gains, delays, pairs, bl, br, n=1, name="frozen", functional=functional,
                              constant=constant, nb=nb)

    while todo and failed is None:
        batch, todo = todo, []
        results = solve_many([cell_problem(a, b) for a, b, _ in batch], solver=solver)
        for (a, b, depth), res in zip(batch, results):
            n_lmis += res.n_lmis
            if res.certified:
                won[res.solver] = won.get(res.solver, 0) + 1
                done.append(((a, b), res.verdict, res.margin))
                worst = min(worst, res.margin)
            elif depth < max_depth:
                mid = math.sqrt(a * b)
                todo += [(a, mid, depth + 1), (mid, b, depth + 1)]
            elif failed is None:
                failed = ((a, b), res.verdict, res.margin)
                done.append(failed)
                verdict = INCONCLUSIVE if res.verdict == INCONCLUSIVE else NOT_FOUND
    done.sort(key=lambda c: c[0][0])
    if verdict == CERTIFIED:
        detail = (f"{len(done)} theta cells (theta_l = theta_r{' up to kappa = %.3g' % kappa if kappa != 1 else ''}), "
                  f"per-joint; worst cell margin {worst:.3g}")
    else:
        bad = failed
        detail = f"cell theta in [{bad[0][0]:.4g}, {bad[0][1]:.4g}]: {bad[1]} (after {max_depth} splits)"
    return CertificateResult("frozen", verdict, uncertain, delays, worst if verdict == CERTIFIED else float("nan"),
                             time.perf_counter() - start, n_lmis, done, detail,
                             solver=solver if solver != "both" else "per cell, the larger of both",
                             solvers={"certified_cells_by_solver": won} if solver == "both" else {})


def diagonal_global_problem(gains: LoopGains, delays: DelayBounds, uncertain: bool, unc, functional="jensen",
                            constant: bool = False, n_poly: int = N_POLY_DIAGONAL) -> LKProblem:
    """The global certificate's LK problem with full (reflection-invariant) decision matrices on the 2-dim
    joint blocks and the independent theta_l, theta_r vertex sets of :func:`theta_pairs_diagonal`
    (docs/theory.md §3.1); nominal, or uncertain with the norm-bounded mismatch of docs/theory.md §5.2.
    Valid for scalar gains too (then it is a second route to the Kronecker problem's verdict)."""
    if unc.n != 2:
        raise ConfigError("strength", "the global certificate for diagonal gains is implemented for n = 2 joints")
    th_min, th_max = unc.theta_range(uncertain)
    nb = None
    if uncertain:  # diagonal gains do not carry the gravity input (docs/theory.md §3.1)
        nb = NormBounded.from_uncertainty(unc, gravity=False)
    bl, br = [gains.matrix("local", 1, 2)], [gains.matrix("remote", 1, 2)]
    return teleop_problem(gains, delays, theta_pairs_diagonal(th_min, th_max, n_poly), bl, br, n=2,
                          name="global", functional=functional, constant=constant, nb=nb, full=True)


def _certify_diagonal(gains, strength, delays, uncertain, unc, reading, functional, constant, uncertainty, start,
                      solver="clarabel"):
    """The strengths for diagonal (per-joint) gains (docs/theory.md §3.1): ``global`` with full decision
    matrices; ``global-scalar`` as the worst of the per-joint scalar analyses (labelled); ``frozen`` is
    not available (the linearisation at an equilibrium does not decouple along the eigenvectors of M(q0)
    when the gains are not scalar)."""
    if strength == "frozen":
        raise ConfigError("strength", "the frozen certificate is not available for diagonal (per-joint) gains "
                          "(docs/theory.md §3.1); use --strength global")
    if uncertain and uncertainty == "scalar-beta":
        raise ConfigError("uncertainty", "the scalar-beta reading is not available for diagonal gains; use norm-bounded")
    if strength == "global-scalar":
        n = gains.n_joints
        parts = [_certify(gains.joint(j), "global-scalar", delays, uncertain, unc, reading, 16, 6, 2, functional,
                          constant, uncertainty) for j in range(n)]
        worst = min(parts, key=lambda r: (r.certified, r.margin if r.certified else -math.inf))
        verdict = CERTIFIED if all(r.certified for r in parts) else worst.verdict
        return CertificateResult("global-scalar", verdict, uncertain, delays,
                                 min(r.margin for r in parts) if verdict == CERTIFIED else float("nan"),
                                 time.perf_counter() - start, sum(r.n_lmis for r in parts), [],
                                 f"per-joint scalar analysis with each joint's gains (worst: {worst.detail})")
    prob = diagonal_global_problem(gains, delays, uncertain, unc, functional, constant)
    res = solve_lk(prob, solver=solver)
    detail = res.detail if res.verdict != CERTIFIED else (
        f"{res.n_lmis} vertex LMIs, max eig/norm {res.max_rel_eig:.2e}, cond P {res.cond_P:.2e}")
    detail += (f"; diagonal gains: full reflection-invariant decision matrices, independent theta_l, theta_r "
               f"on a {N_POLY_DIAGONAL}-gon")
    out = CertificateResult("global", res.verdict, uncertain, delays, res.margin, time.perf_counter() - start,
                            res.n_lmis, [], detail, solver=res.solver, solvers=res.cross or {})
    if res.certified and uncertain:
        out.sublevel = velocity_sublevel(res, gains, unc, 2)
    return out


def max_certified_h(gains: LoopGains, strength: str = "frozen", delays: DelayBounds | None = None,
                    uncertain: bool = False, rel_tol: float = 0.02, unc=None, max_factor: float = 64.0, **kw):
    """Largest certified delay bound at the given mu by bisection on a common factor of (h_l, h_r)
    (docs/theory.md §2).  Returns (DelayBounds certified or None, CertificateResult or None, solves).
    The search stops at ``max_factor`` times the given bounds: a result equal to that cap means
    "certified at least up to here" (see :func:`h_is_capped`)."""

    delays = delays or DelayBounds()
    cache = {}

    def run(factor):
        if factor not in cache:
            cache[factor] = certify(gains, strength, delays.scaled(factor), uncertain, unc=unc, **kw)
        return cache[factor]

    lo, hi = None, None
    r = run(1.0)
    if r.certified:
        lo = 1.0
        f = 1.0
        while f < max_factor:
            f *= 2
            if run(f).certified:
                lo = f
            else:
                hi = f
                break
        if hi is None:
            return delays.scaled(lo), run(lo), len(cache)
    else:
        hi = 1.0
        f = 1.0
        while f > 1e-4:
            f /= 4
            if run(f).certified:
                lo = f
                break
            hi = f
        if lo is None:
            return None, None, len(cache)
    while hi / lo - 1 > rel_tol:
        mid = math.sqrt(lo * hi)
        if run(mid).certified:
            lo = mid
        else:
            hi = mid
    return delays.scaled(lo), run(lo), len(cache)


def h_is_capped(certified: DelayBounds | None, delays: DelayBounds | None = None, max_factor: float = 64.0) -> bool:
    """True when :func:`max_certified_h` stopped at its cap (the certified h is a lower bound only)."""
    delays = delays or DelayBounds()
    return certified is not None and certified.h_l >= max_factor * delays.h_l * (1 - 1e-9)
