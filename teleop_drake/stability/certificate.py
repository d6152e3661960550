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
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import math
import os
import time

import numpy as np

from teleop_drake.errors import ConfigError

from .lmi import CERTIFIED, INCONCLUSIVE, NOT_FOUND, ChannelTerms, LKProblem, LKVertex, parse_functional, solve_lk
from .model import IDX, XI, ZETA, LoopGains, reduced_system, selector
from .uncertainty import DelayBounds, beta_bounds, default_uncertainty

STRENGTHS = ("global", "global-scalar", "frozen")
UNCERTAINTY_MODELS = ("norm-bounded", "scalar-beta")
MU_FLOOR = 1e-6


def _rank_one(a: float, b: float, c: float, s: float) -> np.ndarray:
    """a I + (b - a) (I + R(c, s)) / 2 with R = [[c, s], [s, -c]]: for c^2 + s^2 = 1 the extreme point
    a I + (b - a) v v^T of {a I <= theta <= b I} (docs/theory.md §3)."""
    return a * np.eye(2) + (b - a) * 0.5 * (np.eye(2) + np.array([[c, s], [s, -c]]))


def polygon_size(theta_min: float, theta_max: float, n_poly: int = 16) -> int:
    """Smallest even number of polygon vertices >= ``n_poly`` whose vertex matrices stay positive
    semidefinite (docs/theory.md §3): a vertex of the circumscribing polygon is a I + (b - a)(I + r R)/2
    with r = 1/cos(pi/N) > 1, eigenvalue a - (b - a)(r - 1)/2; it is kept >= a/2 so that theta^(1/2) of
    the norm-bounded multipliers (docs/theory.md §5.2) is the exact square root at every vertex."""
    a, b = theta_min, theta_max
    N = n_poly
    while N < 4096 and (b - a) * (1.0 / math.cos(math.pi / N) - 1.0) > a:
        N += 2
    return N


def theta_pairs(theta_min: float, theta_max: float, matrix: bool, n_poly: int = 16) -> list:
    """The (theta_l, theta_r) vertex pairs of the global certificate (docs/theory.md §3).

    Scalar: the 4 corners.  Matrix (2 x 2 blocks; by the two-subspace reduction of docs/theory.md §3
    the same pairs certify any n >= 2): both scalar extremes a I, b I and the rank-one extreme points;
    after a common rotation theta_l's rank-one direction is e1 and the other's direction is any point
    (c, s) of the unit circle, covered by the vertices of a circumscribing polygon of
    :func:`polygon_size` (>= ``n_poly``, even) vertices (only those with s > 0 are kept, the others
    being mirror images).
    """
    if n_poly < 4 or n_poly % 2:
        raise ConfigError("n_poly", f"must be an even number >= 4, got {n_poly!r}")
    a, b = theta_min, theta_max
    if not matrix:
        return list(itertools.product((a, b), (a, b)))
    n_poly = polygon_size(a, b, n_poly)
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


N_POLY_DIAGONAL = 16


def theta_pairs_diagonal(theta_min: float, theta_max: float, n_poly: int = N_POLY_DIAGONAL) -> list:
    """The (theta_l, theta_r) vertex pairs of the global certificate for diagonal (per-joint) gains, n = 2
    (docs/theory.md §3.1).  Without the common-rotation reduction theta_l and theta_r each range over
    {a I, b I} and the ``n_poly`` vertices of a polygon circumscribing the circle of rank-one extreme
    points a I + (b - a) v v^T (affine in (cos 2phi, sin 2phi)), independently.  The common reflection
    J = diag(1, -1) commutes with diagonal gains and maps the polygon onto itself; with J-invariant
    decision matrices (``LKProblem.joint_pattern``) one pair of each mirror orbit is kept."""
    if n_poly < 4 or n_poly % 2:
        raise ConfigError("n_poly", f"must be an even number >= 4, got {n_poly!r}")
    a, b = theta_min, theta_max
    radius = 1.0 / math.cos(math.pi / n_poly)
    pts = [a * np.eye(2), b * np.eye(2)]
    for k in range(n_poly):
        ang = 2 * math.pi * (k + 0.5) / n_poly
        pts.append(_rank_one(a, b, radius * math.cos(ang), radius * math.sin(ang)))
    if min(np.linalg.eigvalsh(x)[0] for x in pts) <= 0:
        raise ConfigError("n_poly", f"a {n_poly}-gon reaches theta with a nonpositive eigenvalue for "
                          f"[{a:.4g}, {b:.4g}]: use more vertices")

    def mirror(i):  # index of J x J: scalars fixed, polygon vertex k (angle psi) -> n_poly - 1 - k (angle -psi)
        return i if i < 2 else 2 + (n_poly - 1 - (i - 2))

    pairs = []
    for i in range(len(pts)):
        for j in range(len(pts)):
            if (i, j) <= (mirror(i), mirror(j)):
                pairs.append((pts[i], pts[j]))
    return pairs


def _scalings(theta_min, theta_max, extra: int = 0, momentum_like: int = 0):
    """Diagonal congruence scalings of xi0 tried in turn (docs/theory.md §2.4, solver practice);
    ``extra`` trailing blocks (eta2, sigma(t - h) of the two-window functionals) keep scale 1, the
    last ``momentum_like`` ones (the norm-bounded inputs u, w) scale like p."""
    ref = math.sqrt(theta_min * theta_max)
    out = []
    for r in (ref, 1.0, theta_max):
        d = np.ones(len(XI) + extra + momentum_like)
        d[IDX["p_l"]] = d[IDX["p_r"]] = 1.0 / r
        if momentum_like:
            d[-momentum_like:] = 1.0 / r
        out.append(d)
    return out


@dc.dataclass(frozen=True)
class NormBounded:
    """The matrix-valued mass mismatch as norm-bounded inputs (docs/theory.md §5.2):
    u = (Mbar - M) q_dot with u^T M^-1 u <= eps_rel^2 q_dot^T M q_dot, eps_rel = eps / (1 - eps), and
    w = dC^T q_dot with |w| <= delta_C |q_dot| (valid while |q_dot_k| <= v_max); ``k_g`` > 0: also the gravity
    mismatch, carried by s_i = F21 q_i + F24 z_i - dg_i(q_i) as g_i = K_g(q_i) q_dot_i entering s_i' with
    |g_i| <= k_g |q_dot_i| (docs/theory.md §5.4)."""

    eps_rel: float
    delta_C: float
    k_g: float = 0.0

    @classmethod
    def from_uncertainty(cls, unc, gravity: bool) -> "NormBounded":
        """The bounds of an uncertainty set: eps_rel = eps / (1 - eps), delta_C, and k_g = the gravity
        gradient bound when ``gravity`` (docs/theory.md §5.2, §5.4), else 0."""
        eps = unc.mass_fraction
        return cls(eps / (1 - eps), unc.delta_C, unc.gravity_gradient if gravity else 0.0)


def _sqrt_psd(t):
    t = np.atleast_2d(np.asarray(t, dtype=float))
    if t.shape == (1, 1):
        return np.sqrt(t)
    w, v = np.linalg.eigh(0.5 * (t + t.T))
    return (v * np.sqrt(np.maximum(w, 0.0))) @ v.T


def teleop_problem(gains: LoopGains, delays: DelayBounds, theta_pairs_list, beta_l_range, beta_r_range,
                   n: int = 1, name: str = "", functional="jensen", constant: bool = False,
                   nb: NormBounded | None = None, full: bool | None = None,
                   split_diagonal: bool = True, falling_rate_only: bool = False) -> LKProblem:
    """The LK problem of docs/theory.md §2 for the given (theta_l, theta_r) vertex pairs.

    Vertices: every theta pair x beta_l ends x beta_r ends x T_l' in {-mu_l, mu_l} x T_r' in {-mu_r, mu_r}
    (x T_l in {0, h_l} x T_r in {0, h_r} for the two-window Bessel-Legendre functionals).  Channel l:
    velocity q_dot_l (S_l, R_l), delayed v_l, integral eta_r, bound h_l; channel r likewise.  The
    delayed quantity y = q is not part of the reduced state: the moments are taken relative to
    y(t) (unanchored, docs/theory.md §2.3).  ``constant``: constant delays T = h (mu ignored).
    ``beta_l_range``, ``beta_r_range``: the vertex values of beta (scalars or n x n matrices).
    ``nb``: the mass mismatch as norm-bounded inputs instead of a beta range (docs/theory.md §5.2):
    xi0 gains u_l, u_r, w_l, w_r, p_i' gets f22 u_i + w_i, and S-procedure multipliers.
    ``full`` (default: the gains are not all scalar): full decision matrices on the n-dim blocks
    (block = 1) instead of P (x) I_n, invariant under the common reflection (docs/theory.md §3.1).
    ``split_diagonal`` (Kronecker case, n > 1): a pair of diagonal theta (with scalar beta) decouples into
    per-joint scalar LMIs (exact: Phi is then a permuted direct sum of the joints' Phi), which go into a
    block-1 companion problem (``LKProblem.small``, duplicates dropped) instead of one LMI of size 9n.
    ``falling_rate_only`` (Jensen functional): only the vertices T_k' = -mu_k; exact, because with
    nu_k = (1 - T_k') v_k the vertex form no longer depends on T_k' except through the term
    -S_k |nu_k|^2 / (1 - T_k'), largest at T_k' = -mu_k (docs/theory.md §8.1), so that vertex implies
    every T_k' in [-mu_k, 1).
    """
    if full is None:
        full = not gains.is_scalar and n > 1
    if split_diagonal and not full and n > 1:
        def is_diag(x):
            x = np.atleast_2d(np.asarray(x, dtype=float))
            return x.shape == (n, n) and np.array_equal(x, np.diag(np.diag(x)))

        def is_scalar_eye(x):
            x = np.atleast_2d(np.asarray(x, dtype=float))
            return x.size == 1 or np.array_equal(x, x[0, 0] * np.eye(x.shape[0]))

        scalar_beta = all(is_scalar_eye(x) for x in list(beta_l_range) + list(beta_r_range))
        diag = [p for p in theta_pairs_list if scalar_beta and is_diag(p[0]) and is_diag(p[1])]
        rest = [p for p in theta_pairs_list if not any(p is q for q in diag)]
        if diag and rest:
            per_joint = []
            for tl, tr in diag:
                for j in range(n):
                    pair = (float(np.asarray(tl)[j, j]), float(np.asarray(tr)[j, j]))
                    if pair not in per_joint:
                        per_joint.append(pair)

            def scalar(b):
                return [float(np.atleast_2d(np.asarray(x, dtype=float))[0, 0]) for x in b]

            small = teleop_problem(gains, delays, per_joint, scalar(beta_l_range), scalar(beta_r_range), n=1,
                                   name=name, functional=functional, constant=constant, nb=nb, full=False,
                                   split_diagonal=False,
                                  falling_rate_only=falling_rate_only)
            main = teleop_problem(gains, delays, rest, beta_l_range, beta_r_range, n=n, name=name,
                                  functional=functional, constant=constant, nb=nb, full=False, split_diagonal=False,
                                  falling_rate_only=falling_rate_only)
            main.small = small
            return main
    fn = parse_functional(functional)
    two = fn.kind != "jensen" and not constant
    extra_range = 4 if two else 0
    extra_nb = (6 if nb.k_g > 0 else 4) if nb is not None else 0
    extra = extra_range + extra_nb
    nblk = len(XI) + extra
    E = np.hstack([selector(ZETA, n), np.zeros((len(ZETA) * n, extra * n))])

    def pad(a):
        return np.hstack([a, np.zeros((a.shape[0], extra * n))])

    def sel_extra(j):
        s = np.zeros((n, nblk * n))
        s[:, (len(XI) + j) * n:(len(XI) + j + 1) * n] = np.eye(n)
        return s

    sel_pl, sel_pr = pad(selector(["p_l"], n)), pad(selector(["p_r"], n))

    sel_vl, sel_vr = pad(selector(["v_l"], n)), pad(selector(["v_r"], n))
    sel_etal, sel_etar = pad(selector(["eta_l"], n)), pad(selector(["eta_r"], n))
    if fn.kind == "jensen":
        constant = False  # the Jensen functional covers every T(t) in [0, h], constant delays included
        # mu = 0 makes Clarabel fail numerically on the Jensen problem; certifying the slightly
        # larger set |T'| <= 1e-6 instead is rigorous for mu = 0 and solves cleanly
        mu_l, mu_r = max(delays.mu_l, MU_FLOOR), max(delays.mu_r, MU_FLOOR)
        rates_l, rates_r = ([-mu_l], [-mu_r]) if falling_rate_only else ([-mu_l, mu_l], [-mu_r, mu_r])
    elif falling_rate_only:
        raise ConfigError("functional", "falling_rate_only is proved for the Jensen functional only")
    elif constant:
        rates_l = rates_r = [0.0]
    else:
        rates_l = [0.0] if delays.mu_l == 0 else [-delays.mu_l, delays.mu_l]
        rates_r = [0.0] if delays.mu_r == 0 else [-delays.mu_r, delays.mu_r]
    T_l = [0.0, delays.h_l] if two else [None]
    T_r = [0.0, delays.h_r] if two else [None]
    vertices = []
    uniq = []
    for b in (beta_l_range, beta_r_range):
        vals = []
        for x in b:
            if not any(np.array_equal(np.asarray(x), np.asarray(y)) for y in vals):
                vals.append(x)
        uniq.append(vals)
    for (tl, tr), bl, br, dl, dr, Tl, Tr in itertools.product(theta_pairs_list, uniq[0], uniq[1], rates_l, rates_r,
                                                             T_l, T_r):
        F, g_l, g_r = reduced_system(gains, tl, tr, bl, br, dl, dr, n=n)
        F, g_l, g_r = pad(F), pad(g_l), pad(g_r)
        mults = []
        if nb is not None:
            u_l, u_r, w_l, w_r = (sel_extra(extra_range + j) for j in range(4))
            il, ir = IDX["p_l"] * n, IDX["p_r"] * n
            F[il:il + n] += gains.matrix("local", 1, n) @ u_l + w_l
            F[ir:ir + n] += gains.matrix("remote", 1, n) @ u_r + w_r
            for side, th, sel_p, u, w, g in (("l", tl, sel_pl, u_l, w_l, g_l), ("r", tr, sel_pr, u_r, w_r, g_r)):
                root = _sqrt_psd(th) if n > 1 else float(np.sqrt(th))
                mults += [(f"u_{side}", root @ sel_p if n > 1 else root * sel_p, nb.eps_rel ** 2),
                          (f"u_{side}", root @ u if n > 1 else root * u, -1.0),
                          (f"w_{side}", g, nb.delta_C ** 2), (f"w_{side}", w, -1.0)]
            if nb.k_g > 0:  # s_i' gets -g_i, |g_i| <= k_g |q_dot_i| (docs/theory.md §5.4)
                gv_l, gv_r = sel_extra(extra_range + 4), sel_extra(extra_range + 5)
                sl, sr = IDX["s_l"] * n, IDX["s_r"] * n
                F[sl:sl + n] -= gv_l
                F[sr:sr + n] -= gv_r
                mults += [("g_l", g_l, nb.k_g ** 2), ("g_l", gv_l, -1.0),
                          ("g_r", g_r, nb.k_g ** 2), ("g_r", gv_r, -1.0)]
        if two:
            chans = [ChannelTerms(g_l, sel_vl, g_l, sel_etar, dl, s_hdel=sel_extra(2), r_int2=sel_extra(0), T=Tl),
                     ChannelTerms(g_r, sel_vr, g_r, sel_etal, dr, s_hdel=sel_extra(3), r_int2=sel_extra(1), T=Tr)]
        else:
            chans = [ChannelTerms(g_l, sel_vl, g_l, sel_etar, dl), ChannelTerms(g_r, sel_vr, g_r, sel_etal, dr)]
        vertices.append(LKVertex(F, chans, multipliers=mults))
    thetas = [np.min(np.linalg.eigvalsh(np.atleast_2d(t))) for pair in theta_pairs_list for t in pair]
    thetas_hi = [np.max(np.linalg.eigvalsh(np.atleast_2d(t))) for pair in theta_pairs_list for t in pair]
    scalings = _scalings(max(min(thetas), 1e-12), max(thetas_hi), extra_range, extra_nb)
    if full and n > 1:
        return LKProblem(E=E, vertices=vertices, h=[delays.h_l, delays.h_r], block=1,
                         scalings=[np.kron(sc, np.ones(n)) for sc in scalings], name=name, functional=fn,
                         constant=constant, joint_pattern=n if n == 2 else 0)
    return LKProblem(E=E, vertices=vertices, h=[delays.h_l, delays.h_r], block=n,
                     scalings=scalings, name=name, functional=fn, constant=constant)


def solve_many(problems: list, solver: str = "clarabel") -> list:
    """:func:`.lmi.solve_lk` for independent problems (e.g. the frozen certificate's cells, docs/theory.md §4)
    on up to ``os.cpu_count()`` threads (Clarabel releases the GIL), BLAS single-threaded; results in order.
    ``solver``: "clarabel", "cvxopt" or "both" (:func:`.solvers.cross_check`)."""
    from concurrent.futures import ThreadPoolExecutor

    from ._blas import single_thread_blas
    from .lmi import _solve_lk
    from .solvers import cross_check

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


def velocity_sublevel(res, gains: LoopGains, unc, n: int, q_r0=(0.1, 0.1), q_l0=(0.0, 0.0)) -> dict:
    """The sublevel set on which the speed bound |q_dot| <= v_max behind delta_C is proved
    (docs/theory.md §5.3).  V >= zeta^T P zeta, |q_dot_i| <= theta_max |p_i| and
    max{|p_i|^2 : zeta^T P zeta <= c} = c lambda_max([P^-1]_{p_i}), so on {V <= c*} with
    c* = v_max^2 / (theta_max^2 max_i lambda_max([P^-1]_{p_i})) the bound holds; V is then
    non-increasing, so trajectories that start there stay there.  A rest history (q_dot = 0 on
    [-h, 0]) has V(0) = zeta0^T P zeta0 with zeta0 = [d0, s_l0 - s_l*, s_r0 - s_r*, 0, ...].
    Reported: c*, V(0) of the scenario start (q_l = ``q_l0``, q_r = ``q_r0``, integrals 0, no force),
    the largest equal offset |q_r - q_l| per joint certified from rest, and the largest constant
    force norm certified from rest at the unforced equilibrium."""
    # full decision matrices (docs/theory.md §3.1) iff the problem was solved with block = 1 for n > 1 joints;
    # the size of P says nothing (Bessel-Legendre moments enlarge the Kronecker P beyond 7n)
    full = n > 1 and int(getattr(res, "block", n)) == 1
    if res.scale is None:
        d = np.ones(res.P.shape[0] * (1 if full else n) + 8 * n)
    else:
        d = np.asarray(res.scale, dtype=float) if full else np.kron(res.scale, np.ones(n))
    nz = res.P.shape[0] * (1 if full else n)
    Pt = np.kron(res.P, np.eye(n)) if (n > 1 and not full) else np.array(res.P)
    Pt = 0.5 * (Pt + Pt.T)
    dz = np.ones(nz)
    dz[:len(ZETA) * n] = d[:len(ZETA) * n]
    Pinv = np.linalg.inv(Pt)
    theta_max = unc.theta_uncertain[1]
    worst = 0.0
    for name in ("p_l", "p_r"):
        i = IDX[name] * n
        blk = Pinv[i:i + n, i:i + n] * np.outer(dz[i:i + n], dz[i:i + n])
        worst = max(worst, float(np.linalg.eigvalsh(blk)[-1]))
    c_star = unc.v_max ** 2 / (theta_max ** 2 * worst)

    def V0(zeta):
        z = np.zeros(nz)
        z[:len(zeta)] = np.asarray(zeta, dtype=float) / dz[:len(zeta)]
        return float(z @ Pt @ z)

    f21, f55 = gains.diagonal("local", 0, n), gains.diagonal("remote", 0, n)
    q_l0 = np.resize(np.asarray(q_l0, dtype=float), n)
    q_r0 = np.resize(np.asarray(q_r0, dtype=float), n)
    zeta0 = np.concatenate([q_l0 - q_r0, f21 * q_l0, f55 * q_r0])
    v_start = V0(zeta0)
    # equal offset per joint: d0 = -r (1..1), s_r0 = f55 r (1..1), q_l = 0
    unit = np.concatenate([-np.ones(n), np.zeros(n), f55 * np.ones(n)])  # f55 per joint
    r_offset = math.sqrt(c_star / V0(unit))
    # constant forces from rest at the unforced equilibrium: zeta0 = [0, tau_h, -tau_e]
    ev = []
    k0 = IDX["s_l"] * n
    blk = Pt[k0:k0 + 2 * n, k0:k0 + 2 * n] / np.outer(dz[k0:k0 + 2 * n], dz[k0:k0 + 2 * n])
    ev = float(np.linalg.eigvalsh(0.5 * (blk + blk.T))[-1])
    r_force = math.sqrt(c_star / ev)
    return {"v_max": unc.v_max, "c_star": c_star, "V0_scenario_start": v_start,
            "scenario_start_certified": bool(v_start <= c_star), "q_l0": list(q_l0), "q_r0": list(q_r0),
            "max_equal_offset_rad": r_offset, "max_constant_force_norm_Nm": r_force}


_MODEL_WORDS = {
    "global": "nonlinear arm through the exact reduced model (docs/theory.md §1: eqs. (32)–(33) in d, s, p, eta, "
              "no linearisation), inverse inertias arbitrarily time-varying in their range; with uncertain masses "
              "regional in the state (the sublevel set below), without them global",
    "global-scalar": "nonlinear arm through the exact reduced model (docs/theory.md §1), per joint",
    "frozen": "linearisation at an equilibrium (eqs. (38)–(39) with the inertia frozen per cell)",
}


def certificate_assumptions(strength: str, uncertain: bool, unc, reading: str = "relative",
                            uncertainty: str = "norm-bounded", sublevel: dict | None = None,
                            gravity: bool = False) -> list:
    """The assumptions a verdict rests on, as sentences (docs/theory.md §5); listed in every output."""
    th = unc.theta_range(uncertain)
    if getattr(unc, "rigorous", False):
        enc = unc.enclosure or {}
        tol = enc.get("rel_tol", float("nan"))
        how = (f"{unc.source}, docs/theory.md §5.5; over the joint box, within {tol:g} relative of the sampled "
               "extremes" + ("" if enc.get("converged", True) else " NOT reached: cell cap hit, the bound is looser"))
        out = [f"{_MODEL_WORDS[strength]}; inertia range from the plant's mass matrix: eig M(q)^-1 "
               f"in [{th[0]:.5g}, {th[1]:.5g}] ({how})"]
    else:
        out = [f"{_MODEL_WORDS[strength]}; inertia range from the plant's mass matrix: eig M(q)^-1 "
               f"in [{th[0]:.5g}, {th[1]:.5g}] over {unc.n_configurations} configurations ({unc.source}); "
               + ("exact for the built-in 2-link arm (M depends on cos q2 only, the grid holds q2 = 0 and pi)"
                  if unc.n == 2 and "built-in" in unc.source else "sampled on a grid, not an enclosure")]
    if strength == "frozen":
        out.append("frozen inertia: theta_l = theta_r inside each cell (slow inertia variation, "
                   "linearisation at every equilibrium), not arbitrary motion")
        if uncertain and unc.n > 1:
            out.append("per-joint scalar analysis: with uncertain masses the two arms' inverse inertias differ at an "
                       "equilibrium and need not commute (a stated simplification; exact for the nominal system)")
    elif strength == "global-scalar":
        out.append("per-joint scalar analysis: the n x n inverse inertias are treated as scalars")
    elif strength == "global" and unc.n > 2:
        out.append(f"n = {unc.n} joints: scalar-times-identity gains and decision matrices P (x) I_n; the "
                   f"non-commuting {unc.n} x {unc.n} inverse inertias reduce to 1- and 2-joint blocks by the "
                   "two-subspace theorem (docs/theory.md §3), so the 2-joint check covers them")
    if not uncertain:
        out.append("true masses equal the nominal ones (Mbar = M, beta = f22, Remark 1)")
        return out
    eps = unc.mass_fraction
    out.append(f"true masses within +-{100 * eps:.3g} % of the nominal ones, each body's mass and rotational inertia "
               f"scaled together, so (1 - eps) Mbar <= M <= (1 + eps) Mbar (relative reading, docs/errata.md §10)")
    if uncertainty == "scalar-beta":
        out.append("beta treated as a scalar times I on its interval (per joint): not proved for the "
                   "non-symmetric 2x2 beta")
    else:
        out.append(f"matrix-valued damping mismatch f22 (Mbar - M) q_dot as a norm-bounded input "
                   f"u^T M^-1 u <= ({eps / (1 - eps):.4g})^2 q_dot^T M q_dot (no scalar-beta reading)")
    if sublevel:
        out.append(f"Coriolis mismatch |dC^T q_dot| <= delta_C |q_dot|, delta_C = {unc.delta_C:.4g}, valid for "
                   f"|q_dot_k| <= {unc.v_max:g} rad/s: proved on the sublevel set V <= c* = {sublevel['c_star']:.3g} "
                   f"(from rest: equal offsets |q_r - q_l| <= {sublevel['max_equal_offset_rad']:.3g} rad per joint, "
                   f"or constant forces of norm <= {sublevel['max_constant_force_norm_Nm']:.3g} N m"
                   + (", the gravity mismatch at the start counted in that force (docs/theory.md §5.4)" if gravity else "")
                   + f"; the scenario start{' (gravity mismatch aside)' if gravity else ''} has "
                   f"V(0) = {sublevel['V0_scenario_start']:.3g}: "
                   f"{'inside' if sublevel['scenario_start_certified'] else 'OUTSIDE'})")
    else:
        out.append(f"Coriolis mismatch bound delta_C = {unc.delta_C:.4g} assumes |q_dot_k| <= {unc.v_max:g} rad/s "
                   "(not proved by this certificate)")
    kg = getattr(unc, "gravity_gradient", float("nan"))
    kind = "rigorous bound" if getattr(unc, "rigorous", False) else "sampled"
    if gravity:
        out.append(f"gravity mismatch g - gbar covered as a norm-bounded input |K_g(q) q_dot| <= {kg:.3g} |q_dot| in "
                   f"s_i = F21 q_i + F24 z_i - dg_i(q_i) (docs/theory.md §5.4); the gradient bound: {kind}")
        return out
    out.append(f"NOT covered by this verdict: the gravity mismatch g - gbar (gradient up to ||K_g|| = {kg:.3g} N m/rad, "
               f"{kind}); it is covered by the uncertain norm-bounded certificate of scalar gains (docs/theory.md §5.4)")
    return out
