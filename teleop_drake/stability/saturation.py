"""The arm's constants behind the sampled loop's norm-bounded terms, and the torque the rig's controller
asks over a certified set, against ``motor.tau_max`` (docs/theory.md §9).

The constants are maxima over a grid of the joint box (each revolute joint over one period, so the
grid covers every configuration of the 2-link arm's periodic terms) and over the corners of the mass
box: a sampled enclosure, each maximum multiplied by ``SAFETY`` = 1.1 (the gravity maxima by
1 / cos(spacing sqrt(n) / 2), the most a unit-frequency sinusoid can exceed its grid maximum) and labelled as
such in every verdict that uses it
(the rigorous interval enclosure of docs/theory.md §5.5 is not extended to these quantities).
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import math

import numpy as np

from teleop_drake.errors import ConfigError

GRID_POINTS = 19
SAFETY = 1.1  # every sampled maximum is multiplied by this (the grid misses the true maxima by ~1.5 % at 19 points)


@dc.dataclass(frozen=True)
class ArmBounds:
    """Sampled constants of an arm (module docstring), with cbar(q, u) = Cbar(q, u)^T u (quadratic in u):
    ``k_gbar`` >= ||d gbar/dq||_2; ``kappa_C`` >= |cbar(q, u)| / |u|^2; ``kappa_1`` >= ||d cbar/du|| / |u|;
    ``kappa_2`` >= ||d cbar/dq|| / |u|^2; ``L_theta`` >= ||sum_k e_k d(Mbar^-1)/dq_k|| over unit e;
    ``lam_bar_max`` >= lambda_max(Mbar); ``c_m`` >= ||Mbar' - Mbar M^-1 M'||_2 / |q_dot| over the mass box
    (0 for ``eps`` = 0); ``g_max`` per joint >= |g_j(q)| of the true gravity over the mass box."""

    k_gbar: float
    kappa_C: float
    kappa_1: float
    kappa_2: float
    L_theta: float
    lam_bar_max: float
    c_m: float
    g_max: tuple
    points: int
    eps: float


def _dirs(n: int, k: int = 12):
    if n == 1:
        return [np.ones(1)]
    if n == 2:
        return [np.array([math.cos(a), math.sin(a)]) for a in np.linspace(0, math.pi, k, endpoint=False)]
    rng = np.random.default_rng(0)
    return list(np.eye(n)) + [x / np.linalg.norm(x) for x in rng.standard_normal((8 * k, n))]


def central_jacobian(f, x, step=1e-6):
    """Central-difference Jacobian of f at x (exact up to rounding for quadratic f)."""
    return np.column_stack([(f(x + step * e) - f(x - step * e)) / (2 * step) for e in np.eye(len(x))])


def arm_bounds(arm_config=None, eps: float = 0.0, points: int = GRID_POINTS) -> ArmBounds:
    """The sampled constants of :class:`ArmBounds` for the arm of ``arm_config`` (default Table I) with true
    masses within +-``eps`` (each body's mass and rotational inertia together, as docs/theory.md §5)."""
    from teleop_drake.arm import make_arm_plant, nominal_masses
    from teleop_drake.nominal import NominalModel

    if not (0 <= eps < 1):
        raise ConfigError("eps", f"mass fraction must lie in [0, 1), got {eps!r}")
    key = (repr(arm_config), eps, points)
    if key in _CACHE:
        return _CACHE[key]
    plant = make_arm_plant(arm_config)
    n = plant.num_velocities()
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    axes = []
    for j in range(n):
        a = max(lo[j], -math.pi) if math.isfinite(lo[j]) else -math.pi
        b = min(hi[j], math.pi) if math.isfinite(hi[j]) else math.pi
        axes.append(np.linspace(a, b, points))
    m0 = nominal_masses(plant)
    nom = NominalModel(plant)
    corners = [m0 * (1 + eps * np.array(s)) for s in itertools.product((-1.0, 1.0), repeat=len(m0))] if eps else []
    models = [NominalModel(plant, masses=m) for m in corners]
    dirs = _dirs(n)
    step = 1e-6

    def dM(model, q):
        return [(model.mass_matrix(q + step * e) - model.mass_matrix(q - step * e)) / (2 * step) for e in np.eye(n)]

    def cbar(q, u, dMq=None):  # Cbar^T u = Mbar' u - Cbar u (Property 2)
        dMq = dM(nom, q) if dMq is None else dMq
        return sum(uk * dMq[k] for k, uk in enumerate(u)) @ u - nom.bias(q, u)

    k_g = kap = kap1 = kap2 = L_th = lam = c_m = 0.0
    g_max = np.zeros(n)
    for q in itertools.product(*axes):
        q = np.array(q)
        k_g = max(k_g, float(np.linalg.norm(central_jacobian(nom.gravity, q), 2)))
        Mb = nom.mass_matrix(q)
        lam = max(lam, float(np.linalg.eigvalsh(Mb)[-1]))
        Mbi = np.linalg.inv(Mb)
        dMb = dM(nom, q)
        shifted = [(q + step * e, dM(nom, q + step * e), q - step * e, dM(nom, q - step * e)) for e in np.eye(n)]
        for u in dirs:
            kap = max(kap, float(np.linalg.norm(cbar(q, u, dMb))))
            kap1 = max(kap1, float(np.linalg.norm(central_jacobian(lambda x: cbar(q, x, dMb), u), 2)))
            J = np.column_stack([(cbar(a, u, da) - cbar(b, u, db)) / (2 * step) for a, da, b, db in shifted])
            kap2 = max(kap2, float(np.linalg.norm(J, 2)))
            L_th = max(L_th, float(np.linalg.norm(sum(uk * (Mbi @ dMb[k] @ Mbi) for k, uk in enumerate(u)), 2)))
        for mdl in (models or [nom]):
            g_max = np.maximum(g_max, np.abs(mdl.gravity(q)))
        for mdl in models:
            N = Mb @ np.linalg.inv(mdl.mass_matrix(q))
            dMt = dM(mdl, q)
            for u in dirs:
                A = sum(uk * (dMb[k] - N @ dMt[k]) for k, uk in enumerate(u))
                c_m = max(c_m, float(np.linalg.norm(A, 2)))
    f = SAFETY
    spacing = max((ax[1] - ax[0]) if len(ax) > 1 else 0.0 for ax in axes)
    fg = 1.0 / math.cos(min(spacing * math.sqrt(n) / 2, 1.0))  # grid maximum of a unit-frequency sinusoid
    out = ArmBounds(f * k_g, f * kap, f * kap1, f * kap2, f * L_th, f * lam, f * c_m,
                    tuple(fg * float(x) for x in g_max), points, eps)
    _CACHE[key] = out
    return out


_CACHE: dict = {}


def command_rows(gains, n: int = 1):
    """The linear part of each arm's command in the reduced state (docs/theory.md §9): per side a 7-vector c
    (d, s~_l, s~_r, p_l, p_r, eta_l, eta_r) with tau_i = c^T zeta (x) I_n + gravity + tau0 + the bounded terms
    of :func:`torque_bound`: local s~_l + f23 (d + eta_l) + f22 p_l, remote s~_r + f57 (-d + eta_r) + f56 p_r."""
    from .model import IDX

    out = {}
    for side, key, sgn in (("l", "local", 1.0), ("r", "remote", -1.0)):
        c = np.zeros(7)
        f22, f23 = getattr(gains, key)[1], getattr(gains, key)[2]
        c[IDX[f"s_{side}"]] = 1.0
        c[IDX["d"]] = sgn * f23
        c[IDX[f"eta_{side}"]] = f23
        c[IDX[f"p_{side}"]] = f22
        out[side] = c
    return out


def torque_bound(P, level: float, gains, arm: ArmBounds, force_max: dict, speed: float, delta_M: float,
                 remote_age: float) -> dict:
    """Per side and joint, a bound on the torque the held command asks (before the motor's clip) over
    {zeta^T (P (x) I_n) zeta <= level} (docs/theory.md §9):

        |tau_ij| <= (level c^T P^-1 c)^(1/2) + g_max_j + max_t |tau0_ij| + |f22| delta_M v + |f23| a v + kappa_C v^2,

    the terms: the linear part at the sample (:func:`command_rows`, the sample lies in the set as the
    trajectory does), the true gravity g(q_k) = gbar(q_k) + dg(q_k), the configured force table (the
    rate form carries tau0 in s~), the damping through Mbar instead of M (|u| <= delta_M |q_dot|), the
    other side's position older than the network delay by at most a = ``remote_age``, and the
    Coriolis compensation; v = ``speed`` bounds |q_dot| on the set.  ``force_max``: side -> per-joint
    maxima of |tau0|."""
    Pinv = np.linalg.inv(0.5 * (P + P.T))
    rows = command_rows(gains)
    out = {}
    for side, key in (("l", "local"), ("r", "remote")):
        c = rows[side]
        f22, f23 = abs(getattr(gains, key)[1]), abs(getattr(gains, key)[2])
        lin = math.sqrt(max(level, 0.0) * float(c @ Pinv @ c))
        rest = f22 * delta_M * speed + f23 * remote_age * speed + arm.kappa_C * speed ** 2
        per_joint = [lin + arm.g_max[j] + float(force_max[side][j]) + rest for j in range(len(arm.g_max))]
        out[side] = {"bound": per_joint, "linear": lin, "gravity": list(arm.g_max),
                     "force": [float(x) for x in force_max[side]], "mismatch_and_coriolis": rest}
    out["peak"] = max(max(out["l"]["bound"]), max(out["r"]["bound"]))
    return out
