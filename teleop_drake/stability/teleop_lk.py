"""The teleoperator's Lyapunov-Krasovskii problem: the vertex LMIs of docs/theory.md §2 over the
parameter polytope, with the mass mismatch as norm-bounded inputs (docs/theory.md §5.2, §5.4)."""

from __future__ import annotations

import dataclasses as dc
import itertools
import math

import numpy as np

from teleop_drake.errors import ConfigError

from .lmi import ChannelTerms, LKProblem, LKVertex, parse_functional
from .model import IDX, XI, ZETA, LoopGains, reduced_system, selector
from .uncertainty import DelayBounds

MU_FLOOR = 1e-6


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
