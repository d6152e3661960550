"""The paper's Theorem 1 checked as printed (eqs. (40)–(41), Remark 2; issue 3 item 2).

pi_x = A_x Q + Q A_x^T + A_xy Q A_xy^T + (xi_l + h_l) Q < 0 and the same for pi_y, with "2 A_x Q"
read as its symmetric part A_x Q + Q A_x^T, one common Q = Q^T > 0, at the 16 vertices of
(theta_l, theta_r, beta_l, beta_r) (:func:`.uncertainty.enumerate_vertices`).  State order of eq. (34):
x = [q, z = int e, p].

It is infeasible for every gain (docs/errata.md §5): the (2,2) block (the z row) is
pi_22 = Q12 + Q12^T + Q11 + c Q22 with c = xi + h > 1, and for Q > 0 and any unit u,
u^T pi_22 u >= (sqrt(a) - sqrt(b))^2 + (c - 1) b > 0 (a = u^T Q11 u, b = u^T Q22 u).  The check reports
that reason with the actual c, next to the solver's answer, rather than a bare status.
"""

from __future__ import annotations

import dataclasses as dc
import time
import warnings

import numpy as np

from teleop_drake.errors import ConfigError

from .model import LoopGains
from .uncertainty import DelayBounds, default_uncertainty, enumerate_vertices


def paper_matrices(side_gains, theta, beta, n: int = 2):
    """A_x and A_xy of eq. (35) for one side: gains (f21, f22, f23, f24), theta = M^-1, beta (scalars
    times I_n or n x n matrices).  For the remote side pass (f55, f56, f57, f58): A_y, A_yx."""
    f21, _, f23, f24 = side_gains
    eye = np.eye(n)
    th = theta * eye if np.ndim(theta) == 0 else np.asarray(theta, dtype=float)
    be = beta * eye if np.ndim(beta) == 0 else np.asarray(beta, dtype=float)
    if th.shape != (n, n):
        raise ConfigError("theta", f"must be scalar or {n}x{n}, got shape {th.shape}")
    if be.shape != (n, n):
        raise ConfigError("beta", f"must be scalar or {n}x{n}, got shape {be.shape}")
    z = np.zeros((n, n))
    a = np.block([[z, z, th], [eye, z, z], [(f21 + f23) * eye, f24 * eye, be]])
    a_d = np.block([[z, z, z], [-eye, z, z], [-f23 * eye, z, z]])
    return a, a_d


def pi_matrix(a, a_d, Q, c):
    """pi = A Q + Q A^T + A_d Q A_d^T + c Q (eq. (40) with 2AQ read as its symmetric part)."""
    return a @ Q + Q @ a.T + a_d @ Q @ a_d.T + c * Q


def block22_lower_bound(Q, c, n: int = 2):
    """Errata item 5: pi_22 = Q12 + Q12^T + Q11 + c Q22; returns (lambda_min(pi_22), (c-1) lambda_min(Q22)).

    For Q > 0 the first is >= the second > 0 (the proof that Theorem 1 is infeasible)."""
    q11 = Q[:n, :n]
    q12 = Q[:n, n:2 * n]
    q22 = Q[n:2 * n, n:2 * n]
    p22 = q12 + q12.T + q11 + c * q22
    return float(np.linalg.eigvalsh(0.5 * (p22 + p22.T))[0]), float((c - 1) * np.linalg.eigvalsh(q22)[0])


@dc.dataclass
class Theorem1Result:
    """Outcome of :func:`check_theorem1`."""

    verdict: str
    solver_status: str
    margin: float
    c_l: float
    c_r: float
    reason: str
    n_vertices: int
    n_lmis: int
    seconds: float
    block22_at_solution: tuple = ()

    def as_dict(self) -> dict:
        """JSON-ready dictionary of the result."""
        return dc.asdict(self)

    def summary(self) -> str:
        """One-line human-readable verdict."""
        return (f"Theorem 1 as printed ({self.n_vertices} vertices, {self.n_lmis} distinct LMIs): {self.verdict} "
                f"(solver: {self.solver_status}, margin t* = {self.margin:.3g}). Reason: {self.reason}")


def check_theorem1(gains: LoopGains, delays: DelayBounds | None = None, uncertain: bool = False,
                   unc=None, reading: str = "relative") -> Theorem1Result:
    """Solve eqs. (40)–(41) at the 16 vertices with cvxpy + Clarabel (margin maximisation:
    max t s.t. pi <= -t I, Q >= t I, tr Q <= 1) and explain the outcome by docs/errata.md §5."""
    if not isinstance(gains, LoopGains):
        raise ConfigError("gains", f"must be a LoopGains, got {type(gains).__name__}")
    import cvxpy as cp

    start = time.perf_counter()
    delays = delays or DelayBounds()
    unc = unc or default_uncertainty()
    n = unc.n
    c_l = 1.0 / (1.0 - delays.mu_l) + delays.h_l
    c_r = 1.0 / (1.0 - delays.mu_r) + delays.h_r
    vertices = enumerate_vertices(gains, unc, uncertain, reading)
    lmis = {}
    for v in vertices:
        lmis[("x", v.theta_l, v.beta_l)] = paper_matrices(gains.local, v.theta_l, v.beta_l, n) + (c_l,)
        lmis[("y", v.theta_r, v.beta_r)] = paper_matrices(gains.remote, v.theta_r, v.beta_r, n) + (c_r,)
    d = 3 * n
    Q = cp.Variable((d, d), symmetric=True)
    t = cp.Variable()
    cons = [Q >> t * np.eye(d), cp.trace(Q) <= 1]
    for a, a_d, c in lmis.values():
        pi = a @ Q + Q @ a.T + a_d @ Q @ a_d.T + c * Q
        cons.append(0.5 * (pi + pi.T) << -t * np.eye(d))
    prob = cp.Problem(cp.Maximize(t), cons)
    status, margin, at_sol = "", float("nan"), ()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            prob.solve(solver=cp.CLARABEL)
        status = prob.status
        if t.value is not None:
            margin = float(t.value)
            q_val = 0.5 * (Q.value + Q.value.T)
            if np.linalg.eigvalsh(q_val)[0] > 1e-6:
                at_sol = block22_lower_bound(q_val, c_l, n)
    except Exception as exc:  # never a traceback
        status = f"solver error ({type(exc).__name__})"
    reason = (f"the (2,2) block (the integral-of-error row) of pi_x is Q12 + Q12^T + Q11 + c Q22 with "
              f"c = xi_l + h_l = 1/(1-{delays.mu_l:g}) + {delays.h_l:g} = {c_l:.4g} > 1 (pi_y: c = {c_r:.4g}); "
              f"for every Q > 0 and unit u, u^T pi_22 u >= (sqrt(u^T Q11 u) - sqrt(u^T Q22 u))^2 + (c - 1) u^T Q22 u "
              f"> 0, so pi_x < 0 is impossible for every gain and every delay (docs/errata.md §5)")
    if not at_sol:
        reason += "; the solver's best Q degenerates to Q -> 0 (t* ~ 0), as the argument predicts"
    else:
        reason += (f"; at the solver's best Q: lambda_min(pi_22) = {at_sol[0]:.3g} >= (c-1) lambda_min(Q22) = "
                   f"{at_sol[1]:.3g}")
    solved_infeasible = status in ("optimal", "optimal_inaccurate") and margin <= 1e-9
    verdict = "infeasible" if solved_infeasible or not (margin > 0) else "numerically inconclusive"
    if "error" in status or status in ("infeasible", "unbounded", "") or t.value is None:
        verdict = "infeasible (by the (2,2)-block argument; solver numerically inconclusive)"
    return Theorem1Result(verdict, status, margin, c_l, c_r, reason, len(vertices), len(lmis),
                          time.perf_counter() - start, at_sol)
