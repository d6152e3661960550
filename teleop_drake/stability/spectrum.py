"""Delay spectrum for constant delays (issue 3 item 4).

The rightmost characteristic roots of x' = A0 x + sum_k A_k x(t - tau_k), i.e. the zeros of
det Delta(s), Delta(s) = s I - A0 - sum_k A_k exp(-s tau_k), by a pseudospectral (Chebyshev
collocation) discretisation of the DDE's infinitesimal generator (Breda, Maset & Vermiglio),
each candidate refined by Newton's method on [Delta(s) v; c^H v - 1] = 0.

For the teleoperator the structural zero root (docs/errata.md §6: one per joint, the equilibrium set) is
identified -- |s| below a tolerance after refinement, and counted against the nullity of Delta(0) --
and set aside; the spectral abscissa is that of the non-structural roots.  Only the round trip
T_l + T_r matters for constant delays (docs/errata.md §12).
"""

from __future__ import annotations

import dataclasses as dc
import math
import time

import numpy as np
import scipy.linalg

from teleop_drake.errors import ConfigError

from ._blas import single_thread_blas
from .model import LoopGains, full_dde
from .uncertainty import default_uncertainty, enumerate_vertices


def cheb(N: int):
    """Chebyshev points x_j = cos(j pi / N) and the differentiation matrix (Trefethen, Spectral Methods)."""
    if N == 0:
        return np.array([1.0]), np.zeros((1, 1))
    x = np.cos(np.pi * np.arange(N + 1) / N)
    c = np.hstack([2.0, np.ones(N - 1), 2.0]) * (-1.0) ** np.arange(N + 1)
    X = np.tile(x, (N + 1, 1)).T
    dX = X - X.T
    D = np.outer(c, 1.0 / c) / (dX + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    return x, D


def _lagrange_row(nodes, point):
    """Values at ``point`` of the Lagrange basis polynomials on ``nodes`` (barycentric form)."""
    diff = point - nodes
    hit = np.flatnonzero(np.abs(diff) < 1e-14 * max(1.0, np.abs(nodes).max()))
    row = np.zeros(len(nodes))
    if hit.size:
        row[hit[0]] = 1.0
        return row
    w = np.array([1.0 / np.prod(nodes[j] - np.delete(nodes, j)) for j in range(len(nodes))])
    terms = w / diff
    return terms / terms.sum()


def _check_system(A0, delayed):
    A0 = np.asarray(A0, dtype=float)
    if A0.ndim != 2 or A0.shape[0] != A0.shape[1]:
        raise ConfigError("A0", f"must be square, got shape {A0.shape}")
    out = []
    for k, (A, tau) in enumerate(delayed):
        A = np.asarray(A, dtype=float)
        if A.shape != A0.shape:
            raise ConfigError(f"delayed[{k}].A", f"must have shape {A0.shape}, got {A.shape}")
        if not (math.isfinite(tau) and tau >= 0):
            raise ConfigError(f"delayed[{k}].tau", f"must be a nonnegative delay, got {tau!r}")
        out.append((A, float(tau)))
    return A0, out


def char_matrix(A0, delayed, s):
    """Delta(s) = s I - A0 - sum_k A_k exp(-s tau_k) and its derivative I + sum_k tau_k A_k exp(-s tau_k)."""
    d = A0.shape[0]
    delta = s * np.eye(d) - A0
    ddelta = np.eye(d, dtype=complex)
    for A, tau in delayed:
        e = np.exp(-s * tau)
        delta = delta - A * e
        ddelta = ddelta + tau * A * e
    return delta, ddelta


def newton_refine(A0, delayed, s0, v0=None, tol: float = 1e-12, max_iter: int = 30):
    """Newton's method on [Delta(s) v; c^H v - 1] = 0 from (s0, v0).  Returns (s, converged, residual)."""
    d = A0.shape[0]
    if v0 is None or not np.all(np.isfinite(v0)) or np.linalg.norm(v0) == 0:
        delta, _ = char_matrix(A0, delayed, s0)
        v0 = np.linalg.svd(delta)[2].conj()[-1]
    v = np.asarray(v0, dtype=complex) / np.linalg.norm(v0)
    c = v.copy()
    s = complex(s0)
    res = math.inf
    for _ in range(max_iter):
        delta, ddelta = char_matrix(A0, delayed, s)
        r = np.concatenate([delta @ v, [c.conj() @ v - 1]])
        scale = max(1.0, abs(s)) + np.linalg.norm(A0, 1)
        res = np.linalg.norm(r[:-1]) / scale
        if res < tol:
            return s, True, res
        J = np.zeros((d + 1, d + 1), dtype=complex)
        J[:d, :d] = delta
        J[:d, d] = ddelta @ v
        J[d, :d] = c.conj()
        try:
            step = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            return s, False, res
        v = v + step[:d]
        s = s + step[d]
        if not np.isfinite(s):
            return s0, False, math.inf
    delta, _ = char_matrix(A0, delayed, s)
    res = np.linalg.norm(delta @ v) / (max(1.0, abs(s)) + np.linalg.norm(A0, 1)) / max(np.linalg.norm(v), 1e-300)
    return s, res < 1e-9, res


@dc.dataclass
class Spectrum:
    """Rightmost roots of one DDE: ``roots`` (refined, sorted by real part, structural zeros removed),
    ``structural`` (the zero roots set aside), ``abscissa`` (max real part of ``roots``)."""

    roots: np.ndarray
    structural: np.ndarray
    abscissa: float
    nullity0: int
    refined: int
    N: int

    def slowest_decay(self) -> float:
        """The least negative real part among the non-structural roots (the slowest mode)."""
        return self.abscissa


def dde_spectrum(A0, delayed, N: int = 40, n_keep: int = 12, zero_tol: float = 1e-7,
                 structural_zero: bool = True, balance_scale=None) -> Spectrum:
    """Rightmost roots of x' = A0 x + sum A_k x(t - tau_k) (Chebyshev collocation + Newton, module doc).

    ``delayed``: list of (A_k, tau_k).  ``N``: collocation degree.  ``structural_zero``: set aside the
    roots with |s| < zero_tol * (1 + ||A||) (the equilibrium-set mode of docs/errata.md §6).
    ``balance_scale``: optional diagonal state scaling (eigenvalues are invariant) for conditioning.
    """
    A0, delayed = _check_system(A0, delayed)
    if N < 2:
        raise ConfigError("N", f"collocation degree must be >= 2, got {N!r}")
    d = A0.shape[0]
    if balance_scale is not None:
        S = np.diag(balance_scale)
        Si = np.diag(1.0 / np.asarray(balance_scale, dtype=float))
        A0 = Si @ A0 @ S
        delayed = [(Si @ A @ S, tau) for A, tau in delayed]
    tau_max = max([tau for _, tau in delayed], default=0.0)
    if tau_max == 0:
        gen = A0 + sum((A for A, _ in delayed), np.zeros_like(A0))
        vals, vecs = np.linalg.eig(gen)
        cand = [(vals[k], vecs[:, k]) for k in range(d)]
    else:
        x, D = cheb(N)
        nodes = tau_max / 2 * (x - 1)  # nodes[0] = 0, nodes[N] = -tau_max
        Dm = D * (2 / tau_max)
        M = np.zeros(((N + 1) * d, (N + 1) * d))
        M[:d, :d] += A0
        for A, tau in delayed:
            row = _lagrange_row(nodes, -tau)
            M[:d, :] += np.kron(row[None, :], A)
        M[d:, :] = np.kron(Dm[1:, :], np.eye(d))
        with single_thread_blas():
            vals = scipy.linalg.eigvals(M, check_finite=False, overwrite_a=True)
        order = np.argsort(-vals.real)
        cand = [(vals[k], None) for k in order[: n_keep + 2 * d] if np.isfinite(vals[k])]
    scale = 1.0 + np.linalg.norm(A0, 1) + sum(np.linalg.norm(A, 1) for A, _ in delayed)
    refined, roots = 0, []
    for s0, v0 in cand:
        with np.errstate(all="ignore"):
            s, ok, _ = newton_refine(A0, delayed, s0, v0)
        if ok and abs(s - s0) <= 1e-3 * (1 + abs(s0)) + 0.05 * (1 + abs(s0)):
            refined += 1
        else:
            s = s0
        roots.append(s)  # no merging: multiplicities come from the discretisation
    roots = np.array(sorted(roots, key=lambda z: -z.real))
    delta0 = A0 + sum((A for A, _ in delayed), np.zeros_like(A0))
    sv = np.linalg.svd(delta0, compute_uv=False)
    nullity0 = int(np.sum(sv < 1e-10 * max(sv[0], 1e-300)))
    if structural_zero:
        mask = np.abs(roots) < zero_tol * scale
    else:
        mask = np.zeros(len(roots), dtype=bool)
    rest = roots[~mask][:n_keep]
    abscissa = float(rest[0].real) if len(rest) else -math.inf
    return Spectrum(rest, roots[mask], abscissa, nullity0, refined, N)


def loop_spectrum(gains: LoopGains, T_l: float, T_r: float, theta_l, theta_r, beta_l=None, beta_r=None,
                  n: int = 1, N: int = 40) -> Spectrum:
    """Spectrum of the linearised loop (38)-(39) (:func:`.model.full_dde`) at constant delays T_l, T_r."""
    for name, val in (("T_l", T_l), ("T_r", T_r)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
            raise ConfigError(name, f"must be a nonnegative delay, got {val!r}")
    a0, a_tl, a_tr = full_dde(gains, theta_l, theta_r, beta_l, beta_r, n=n)
    # long delays carry many oscillations per delay interval: raise the collocation degree with T
    # (N = 40 is converged at T = 0.8 s; checked against N = 96-120 in the tests)
    N = int(max(N if max(T_l, T_r) > 0.1 else min(N, 20), 20 + 25 * max(T_l, T_r)))
    th = max(np.max(np.abs(np.atleast_1d(theta_l))), np.max(np.abs(np.atleast_1d(theta_r))))
    scale = np.ones(6 * n)
    for blk in (2, 5):  # p ~ q_dot / theta: balance
        scale[blk * n:(blk + 1) * n] = 1.0 / math.sqrt(th)
    return dde_spectrum(a0, [(a_tl, T_l), (a_tr, T_r)], N=N, balance_scale=scale)


@dc.dataclass
class VertexSpectra:
    """Spectra of the loop at every vertex for one delay pair; ``abscissa`` is the worst vertex."""

    T_l: float
    T_r: float
    abscissa: float
    worst_vertex: object
    per_vertex: list
    seconds: float
    structural_ok: bool

    def as_dict(self) -> dict:
        """JSON-ready dictionary of the result."""
        return {"T_l": self.T_l, "T_r": self.T_r, "abscissa": self.abscissa, "seconds": self.seconds,
                "structural_zero_per_joint": self.structural_ok,
                "worst_vertex": dc.asdict(self.worst_vertex) if self.worst_vertex else None,
                "rightmost_root_worst": (str(self.per_vertex[0][1].roots[0]) if self.per_vertex else "")}


def vertex_spectra(gains: LoopGains, T_l: float, T_r: float, uncertain: bool = False, unc=None,
                   N: int = 40, reading: str = "relative") -> VertexSpectra:
    """Rightmost non-structural roots at each distinct vertex (theta_l, theta_r, beta_l, beta_r) of the
    box (per-joint scalar theta), for constant delays T_l, T_r.  With the same gains on both sides,
    mirror-image vertices have the same spectrum (only T_l + T_r matters) and are computed once."""
    start = time.perf_counter()
    unc = unc or default_uncertainty()
    seen, out, ok = set(), [], True
    symmetric = gains.local == gains.remote
    for v in enumerate_vertices(gains, unc, uncertain, reading):
        key = (v.theta_l, v.theta_r, v.beta_l, v.beta_r)
        if symmetric:  # swapping the sides only swaps T_l, T_r, and only T_l + T_r matters (docs/errata.md §12)
            key = min(key, (v.theta_r, v.theta_l, v.beta_r, v.beta_l))
        if key in seen:
            continue
        seen.add(key)
        sp = loop_spectrum(gains, T_l, T_r, v.theta_l, v.theta_r, v.beta_l, v.beta_r, n=1, N=N)
        ok = ok and len(sp.structural) == 1 and sp.nullity0 == 1
        out.append((v, sp))
    out.sort(key=lambda vs: -vs[1].abscissa)
    return VertexSpectra(T_l, T_r, out[0][1].abscissa, out[0][0], out, time.perf_counter() - start, ok)


def arm_spectrum(gains: LoopGains, T_l: float, T_r: float, q2: float = 0.0, arm_config=None,
                 N: int = 40) -> Spectrum:
    """Spectrum of the 2n-joint linearisation at the equilibrium q = (0, q2) of the real arm
    (theta_l = theta_r = M(q)^-1 as a full matrix from the MultibodyPlant)."""
    from teleop_drake.arm import ArmConfig, make_arm_plant
    from teleop_drake.nominal import NominalModel

    plant = make_arm_plant(arm_config or ArmConfig())
    n = plant.num_velocities()
    q = np.zeros(n)
    if n > 1:
        q[1] = q2
    theta = np.linalg.inv(NominalModel(plant).mass_matrix(q))
    return loop_spectrum(gains, T_l, T_r, theta, theta, n=n, N=N)



def first_crossing(abscissa, taus, rel_tol: float, tau_max: float) -> float:
    """The first delay at which ``abscissa(tau)`` (the rightmost non-structural root) reaches
    Re s = 0: scanned over ``taus``, then bisected to ``rel_tol``; 0 if unstable without delay,
    ``tau_max`` if stable over the whole scan."""
    if abscissa(0.0) >= 0:
        return 0.0
    prev = 0.0
    for tau in taus:
        if abscissa(tau) >= 0:
            lo, hi = prev, tau
            while hi - lo > rel_tol * hi:
                mid = 0.5 * (lo + hi)
                if abscissa(mid) >= 0:
                    hi = mid
                else:
                    lo = mid
            return lo
        prev = tau
    return float(tau_max)


def single_delay_margin(A0, A1, tau_max: float = 20.0, n_grid: int = 60, rel_tol: float = 1e-6, N: int = 40) -> float:
    """Exact constant-delay margin of x' = A0 x + A1 x(t - tau) (docs/theory.md §6): the first tau at
    which a characteristic root reaches Re s = 0, by a grid scan and bisection of the spectral
    abscissa (:func:`dde_spectrum`, no structural zero).  Returns 0.0 if unstable at tau = 0 and
    ``tau_max`` if stable over the whole scan."""
    def absc(tau):
        nn = int(max(N, 20 + 6 * tau))
        return dde_spectrum(A0, [(A1, tau)], N=nn, structural_zero=False).abscissa

    return first_crossing(absc, np.linspace(tau_max / n_grid, tau_max, n_grid), rel_tol, tau_max)


def frozen_delay_margin(gains: LoopGains, theta_min: float, theta_max: float, tau_max: float = 4.0,
                        n_theta: int = 13, rel_tol: float = 1e-4, N: int = 40):
    """Exact constant round-trip delay margin at frozen inertia (docs/theory.md §4): the smallest over
    theta in [theta_min, theta_max] (theta_l = theta_r = theta, the linearisation at an equilibrium,
    nominal beta) of the first round trip tau = T_l + T_r (T_l = T_r = tau/2; only the sum matters,
    docs/errata.md §12) at which a non-structural root reaches Re s = 0.  A log grid of theta, refined
    around its worst point.  Returns (tau*, worst theta); tau* = ``tau_max`` means stable over the scan."""
    def margin_at(theta):
        def absc(tau):
            return loop_spectrum(gains, tau / 2, tau / 2, theta, theta, N=N).abscissa

        return first_crossing(absc, np.geomspace(1e-4, tau_max, 40), rel_tol, tau_max)

    thetas = list(np.geomspace(theta_min, theta_max, n_theta))
    values = [margin_at(t) for t in thetas]
    k = int(np.argmin(values))
    lo_t, hi_t = thetas[max(k - 1, 0)], thetas[min(k + 1, len(thetas) - 1)]
    for t in np.geomspace(lo_t, hi_t, 7)[1:-1]:
        thetas.append(t)
        values.append(margin_at(t))
    k = int(np.argmin(values))
    return float(values[k]), float(thetas[k])


def abscissa_grid(gains: LoopGains, T_values, uncertain: bool = False, N: int = 40, unc=None):
    """Spectral abscissa (worst vertex) over the grid T_l x T_r of constant delays: array [i, j]."""
    T_values = list(T_values)
    grid = np.zeros((len(T_values), len(T_values)))
    for i, tl in enumerate(T_values):
        for j, tr in enumerate(T_values):
            grid[i, j] = vertex_spectra(gains, tl, tr, uncertain, unc=unc, N=N).abscissa
    return grid


def delay_margin(gains: LoopGains, uncertain: bool = False, tau_max: float = 4.0, n_grid: int = 24,
                 rel_tol: float = 1e-3, N: int = 40, unc=None) -> float:
    """Largest constant round-trip delay tau (T_l = T_r = tau/2; only the sum matters, docs/errata.md §12) such
    that every non-structural root at every vertex has Re < 0 on [0, tau].  Scans a log grid up to
    ``tau_max`` then bisects the first crossing; returns ``tau_max`` if none is found (inf is not claimed),
    0.0 if unstable even without delay."""
    def absc(tau):
        return vertex_spectra(gains, tau / 2, tau / 2, uncertain, unc=unc, N=N).abscissa

    return first_crossing(absc, np.geomspace(1e-4, tau_max, n_grid), rel_tol, tau_max)
