"""The correct delay-dependent certificate of the teleoperator (theory.md sections 1-4).

Reduced coordinates (section 1, no zero mode), the functional of section 2 with one S_i, R_i per
delay channel on the velocity q_dot_i, Jensen's bound, and the parameter polytope

    theta_l, theta_r (inverse inertias), beta_l, beta_r (eq. 35), T_l', T_r' in {-mu, +mu}.

Strengths, always reported by name:

* ``global`` -- one (P, S, R) for independently and arbitrarily time-varying M_l^-1, M_r^-1 as 2x2
  matrices (theory.md section 3): P (x) I_2, the non-commuting pair checked at the vertices of an
  16-gon circumscribing the circle of rank-one directions (rigorous for n = 2).
* ``global-scalar`` -- the same with scalar theta (a per-joint analysis, labelled as such).
* ``frozen`` -- frozen inertia (section 4): log-spaced theta cells with one (P, S, R) per cell and
  theta_l = theta_r inside a cell (nominal); for the uncertain system the two arms' true masses
  differ, so theta_r ranges over the cell widened by kappa = (1+eps)/(1-eps).  Covers the
  linearisation at every equilibrium and slow inertia variation, not arbitrary motion.  Failing
  cells are split (up to ``max_depth`` times) before the verdict is "no certificate found".

Uncertain systems use the relative reading of delta_M (errata item 10, :func:`.uncertainty.beta_bounds`),
beta treated as a scalar multiple of the identity on its interval (stated simplification).
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import math
import time

import numpy as np

from teleop_drake.errors import ConfigError

from .lmi import CERTIFIED, INCONCLUSIVE, NOT_FOUND, ChannelTerms, LKProblem, LKVertex, solve_lk
from .model import IDX, XI, ZETA, LoopGains, reduced_system, selector
from .uncertainty import DelayBounds, beta_bounds, default_uncertainty

STRENGTHS = ("global", "global-scalar", "frozen")
MU_FLOOR = 1e-6


def _rank_one(a: float, b: float, c: float, s: float) -> np.ndarray:
    """a I + (b - a) (I + R(c, s)) / 2 with R = [[c, s], [s, -c]]: for c^2 + s^2 = 1 the extreme point
    a I + (b - a) v v^T of {a I <= theta <= b I} (theory.md section 3)."""
    return a * np.eye(2) + (b - a) * 0.5 * (np.eye(2) + np.array([[c, s], [s, -c]]))


def theta_pairs(theta_min: float, theta_max: float, matrix: bool, n_poly: int = 16) -> list:
    """The (theta_l, theta_r) vertex pairs of the global certificate (theory.md section 3).

    Scalar: the 4 corners.  Matrix (n = 2): both scalar extremes a I, b I and the rank-one extreme
    points; after a common rotation theta_l's rank-one direction is e1 and the other's direction is
    any point (c, s) of the unit circle, covered by the ``n_poly`` vertices of a circumscribing polygon
    (``n_poly`` even; only the vertices with s > 0 are kept, the others being mirror images).
    """
    if n_poly < 4 or n_poly % 2:
        raise ConfigError("n_poly", f"must be an even number >= 4, got {n_poly!r}")
    a, b = theta_min, theta_max
    if not matrix:
        return list(itertools.product((a, b), (a, b)))
    scal = [a * np.eye(2), b * np.eye(2)]
    e1 = _rank_one(a, b, 1.0, 0.0)
    pairs = [(x, y) for x in scal for y in scal]
    pairs += [(x, e1) for x in scal] + [(e1, y) for y in scal]
    radius = 1.0 / math.cos(math.pi / n_poly)
    for k in range(n_poly):
        ang = 2 * math.pi * (k + 0.5) / n_poly
        if ang > math.pi:
            # the mirror image (c, -s) is congruent to (c, s) by the common reflection diag(1, -1), which
            # fixes e1 and every P (x) I_2: its LMI holds iff the upper one does
            continue
        pairs.append((e1, _rank_one(a, b, radius * math.cos(ang), radius * math.sin(ang))))
    return pairs


def _scalings(theta_min, theta_max):
    """Diagonal congruence scalings of xi tried in turn (theory.md section 5, solver practice)."""
    ref = math.sqrt(theta_min * theta_max)
    out = []
    for r in (ref, 1.0, theta_max):
        d = np.ones(len(XI))
        d[IDX["p_l"]] = d[IDX["p_r"]] = 1.0 / r
        out.append(d)
    return out


def teleop_problem(gains: LoopGains, delays: DelayBounds, theta_pairs_list, beta_l_range, beta_r_range,
                   n: int = 1, name: str = "") -> LKProblem:
    """The LK problem of theory.md section 2 for the given (theta_l, theta_r) vertex pairs.

    Vertices: every theta pair x beta_l ends x beta_r ends x T_l' in {-mu_l, mu_l} x T_r' in {-mu_r, mu_r}.
    Channel l: velocity q_dot_l (S_l, R_l), delayed v_l, integral eta_r, bound h_l; channel r likewise.
    """
    E = selector(ZETA, n)
    sel_vl, sel_vr = selector(["v_l"], n), selector(["v_r"], n)
    sel_etal, sel_etar = selector(["eta_l"], n), selector(["eta_r"], n)
    # mu = 0 (constant delays) makes Clarabel fail numerically on this problem; certifying the slightly
    # larger set |T'| <= 1e-6 instead is rigorous for mu = 0 and solves cleanly
    mu_l, mu_r = max(delays.mu_l, MU_FLOOR), max(delays.mu_r, MU_FLOOR)
    rates_l = [-mu_l, mu_l]
    rates_r = [-mu_r, mu_r]
    vertices = []
    for (tl, tr), bl, br, dl, dr in itertools.product(theta_pairs_list, sorted(set(beta_l_range)),
                                                       sorted(set(beta_r_range)), rates_l, rates_r):
        F, g_l, g_r = reduced_system(gains, tl, tr, bl, br, dl, dr, n=n)
        chans = [ChannelTerms(g_l, sel_vl, g_l, sel_etar, dl), ChannelTerms(g_r, sel_vr, g_r, sel_etal, dr)]
        vertices.append(LKVertex(F, chans))
    thetas = [np.min(np.linalg.eigvalsh(np.atleast_2d(t))) for pair in theta_pairs_list for t in pair]
    thetas_hi = [np.max(np.linalg.eigvalsh(np.atleast_2d(t))) for pair in theta_pairs_list for t in pair]
    return LKProblem(E=E, vertices=vertices, h=[delays.h_l, delays.h_r], block=n,
                     scalings=_scalings(max(min(thetas), 1e-12), max(thetas_hi)), name=name)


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

    @property
    def certified(self) -> bool:
        """True iff the verdict is ``certified`` (re-verified in double precision)."""
        return self.verdict == CERTIFIED

    def as_dict(self) -> dict:
        """JSON-ready dictionary of the result."""
        return {"strength": self.strength, "verdict": self.verdict, "uncertain": self.uncertain,
                "h_l": self.delays.h_l, "h_r": self.delays.h_r, "mu_l": self.delays.mu_l,
                "mu_r": self.delays.mu_r, "margin": self.margin, "seconds": self.seconds,
                "n_lmis": self.n_lmis, "detail": self.detail,
                "cells": [{"theta": c[0], "verdict": c[1], "margin": c[2]} for c in self.cells]}

    def summary(self) -> str:
        """One-line human-readable verdict."""
        d = self.delays
        s = (f"{self.strength} certificate ({'uncertain' if self.uncertain else 'nominal'}, h = {d.h_l:g}/{d.h_r:g}, "
             f"mu = {d.mu_l:g}/{d.mu_r:g}): {self.verdict}")
        if self.certified:
            s += f", margin {self.margin:.3g}"
        if self.detail:
            s += f" [{self.detail}]"
        return s


def certify(gains: LoopGains, strength: str = "frozen", delays: DelayBounds | None = None,
            uncertain: bool = False, unc=None, reading: str = "relative", n_poly: int = 16,
            cells: int = 6, max_depth: int = 2) -> CertificateResult:
    """Run one strength of the correct certificate (theory.md sections 2-4) at the given delay bounds."""
    if strength not in STRENGTHS:
        raise ConfigError("strength", f"must be one of {', '.join(STRENGTHS)}, got {strength!r}")
    if not isinstance(gains, LoopGains):
        raise ConfigError("gains", f"must be a LoopGains, got {type(gains).__name__}")
    delays = delays or DelayBounds()
    unc = unc or default_uncertainty()
    start = time.perf_counter()
    th_min, th_max = unc.theta_range(uncertain)
    bl = beta_bounds(gains.local[1], unc, uncertain, reading)
    br = beta_bounds(gains.remote[1], unc, uncertain, reading)
    if strength in ("global", "global-scalar"):
        matrix = strength == "global"
        if matrix and unc.n != 2:
            raise ConfigError("strength", "the matrix global certificate is implemented for n = 2 joints")
        n = 2 if matrix else 1
        prob = teleop_problem(gains, delays, theta_pairs(th_min, th_max, matrix, n_poly), bl, br, n=n,
                              name=strength)
        res = solve_lk(prob)
        detail = res.detail if res.verdict != CERTIFIED else (
            f"{res.n_lmis} vertex LMIs, max eig/norm {res.max_rel_eig:.2e}, cond P {res.cond_P:.2e}")
        if matrix:
            detail += f"; non-commuting 2x2 pair on a {n_poly}-gon"
        else:
            detail += "; per-joint scalar analysis"
        return CertificateResult(strength, res.verdict, uncertain, delays, res.margin,
                                 time.perf_counter() - start, res.n_lmis, [], detail)
    # frozen inertia: log-spaced cells, split failing cells
    kappa = (1 + unc.mass_fraction) / (1 - unc.mass_fraction) if uncertain else 1.0
    edges = np.geomspace(th_min, th_max, cells + 1)
    todo = [(edges[k], edges[k + 1], 0) for k in range(cells)]
    done, n_lmis, worst = [], 0, math.inf
    verdict = CERTIFIED
    while todo:
        a, b, depth = todo.pop(0)
        if kappa == 1.0:
            pairs = [(a, a), (b, b)]
        else:
            pairs = list(itertools.product((a, b), (max(a / kappa, th_min), min(b * kappa, th_max))))
        res = solve_lk(teleop_problem(gains, delays, pairs, bl, br, n=1, name="frozen"))
        n_lmis += res.n_lmis
        if res.certified:
            done.append(((a, b), res.verdict, res.margin))
            worst = min(worst, res.margin)
            continue
        if depth < max_depth:
            mid = math.sqrt(a * b)
            todo[:0] = [(a, mid, depth + 1), (mid, b, depth + 1)]
            continue
        done.append(((a, b), res.verdict, res.margin))
        verdict = INCONCLUSIVE if res.verdict == INCONCLUSIVE and verdict != NOT_FOUND else NOT_FOUND
        break
    done.sort(key=lambda c: c[0][0])
    if verdict == CERTIFIED:
        detail = (f"{len(done)} theta cells (theta_l = theta_r{' up to kappa = %.3g' % kappa if kappa != 1 else ''}), "
                  f"per-joint; worst cell margin {worst:.3g}")
    else:
        bad = done[-1]
        detail = f"cell theta in [{bad[0][0]:.4g}, {bad[0][1]:.4g}]: {bad[1]} (after {max_depth} splits)"
    return CertificateResult("frozen", verdict, uncertain, delays, worst if verdict == CERTIFIED else float("nan"),
                             time.perf_counter() - start, n_lmis, done, detail)


def max_certified_h(gains: LoopGains, strength: str = "frozen", delays: DelayBounds | None = None,
                    uncertain: bool = False, rel_tol: float = 0.02, unc=None, max_factor: float = 64.0, **kw):
    """Largest certified delay bound at the given mu by bisection on a common factor of (h_l, h_r)
    (theory.md section 2).  Returns (DelayBounds certified or None, CertificateResult or None, solves).
    The search stops at ``max_factor`` times the given bounds: a result equal to that cap means
    "certified at least up to here" (see :func:`h_is_capped`)."""
    from .lmi import bisect_h  # noqa: F401  (same bracketing logic, on whole certificates)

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
