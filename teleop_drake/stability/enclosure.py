"""Rigorous enclosure of the arm's M(q), Coriolis and gravity mismatch over the joint box (docs/theory.md §5.5).

The mass matrix, the Christoffel-form Coriolis matrix and the gravity vector come symbolically from
the MultibodyPlant (:func:`teleop_drake.nominal.symbolic_terms`, ``plant.ToSymbolic()``).  An interval
evaluator walks the Drake ``symbolic.Expression`` trees (+, *, /, integer powers, sin, cos, constants,
variables; anything else is refused) with outward rounding (``np.nextafter`` after every operation),
vectorised over a set of cells of the joint box.  Per cell the interval matrix [M] = Mc +- R bounds
the eigenvalues by Weyl's inequality, lambda_min(M) >= lambda_min(Mc) - ||R||_2 with
||R||_2 <= min(max row sum, Frobenius) of |R|, the eigenvalues of the midpoint computed in floating
point with the slack :data:`EIG_SLACK` n^2 u ||Mc||_F.  Cells are refined adaptively until the rigorous
bound is within a relative tolerance of the sampled extreme (cell-centre values), or a cell cap is hit
(reported).

Masses: each body's mass and rotational inertia scale together (Drake keeps the unit inertia), so
M, C, g are linear in the mass factors; the per-body pieces X_b = X(m0 + m0_b e_b) - X(m0) give the
mismatch at relative factors f_b in [-eps, eps] as sum_b f_b X_b.

What "rigorous" rests on (stated, not proved here): the coefficients of Drake's symbolic Expressions
(computed by Drake in double precision, relative error ~1e-16), libm's sin/cos within 2 ulps, and
LAPACK's backward-stable eigenvalue / singular value routines within :data:`EIG_SLACK` n^2 u ||A||_F.

The interval arithmetic is in :mod:`.interval`, the interval-matrix bounds, Taylor models and the
refinement in :mod:`.interval_matrix` (re-exported here); this module builds the arm's enclosure.
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import math
import time

import numpy as np

from teleop_drake.errors import ConfigError

# the interval arithmetic and the interval-matrix bounds (re-exported)
from .interval import (EIG_SLACK, _U, Tape, _down, _ex, _iadd, _icos, _idiv, _imul, _ipow, _isin,  # noqa: F401,E402
                       _up, compile_tape)
from .interval_matrix import (BoundResult, TaylorModel, _fro, _mid_rad, active_variables, eig_bounds,  # noqa: F401,E402
                              norm2_upper, norm_bounds, refine, taylor_model)


class EnclosureOutOfReach(ConfigError):
    """The arm is past what the symbolic enclosure derives (more than ``SYMBOLIC_MAX_DOF`` joints):
    ``stability check`` then tests the certificate's inertia set from the inside (:mod:`.inner_set`)."""


@dc.dataclass
class ArmEnclosure:
    """Rigorous bounds of the arm model over the joint box and the mass box (docs/theory.md §5.5).

    ``lam``: (lambda_min lower bound, lambda_max upper bound) of the nominal M(q); ``lam_sampled``:
    the cell-centre extremes; ``delta_C``: upper bound of ||C_true - Cbar||_2 at |q_dot_k| <= v_max
    over the mass box; ``gravity_gradient``: upper bound of ||d(g_true - gbar)/dq||_2; ``results``:
    every :class:`BoundResult`; ``seconds``: wall time; ``mass_independent``: ||M(q0) - sum of the
    per-body pieces||_F at a sample (0 for rigid bodies whose inertia scales with the mass)."""

    n: int
    lam: tuple
    lam_sampled: tuple
    delta_C: float
    delta_C_sampled: float
    gravity_gradient: float
    gravity_gradient_sampled: float
    results: list
    seconds: float
    rel_tol: float
    box: tuple
    mass_independent: float = 0.0

    @property
    def cells(self) -> int:
        """Cells of the mass-matrix enclosure."""
        return self.results[0].cells

    @property
    def converged(self) -> bool:
        """True iff every bound reached the relative tolerance within the cell cap."""
        return all(r.converged for r in self.results)

    def as_dict(self) -> dict:
        """JSON-ready summary."""
        return {"lam": list(self.lam), "lam_sampled": list(self.lam_sampled), "delta_C": self.delta_C,
                "delta_C_sampled": self.delta_C_sampled, "gravity_gradient": self.gravity_gradient,
                "gravity_gradient_sampled": self.gravity_gradient_sampled, "seconds": self.seconds,
                "rel_tol": self.rel_tol, "converged": self.converged, "mass_independent": self.mass_independent,
                "cells": {r.name: r.cells for r in self.results}}


def joint_box(plant) -> tuple:
    """The joint box: the plant's position limits, clipped to one period [-pi, pi] (widened by one
    ulp so that the float box holds the real interval; exact for revolute joints, whose terms are
    2 pi-periodic).  Raises :class:`ConfigError` for a prismatic joint without finite limits (no
    periodicity: its range must be stated in the model)."""
    from pydrake.multibody.tree import JointIndex

    pi_up = _up(math.pi)
    lower = np.array(plant.GetPositionLowerLimits(), dtype=float)
    upper = np.array(plant.GetPositionUpperLimits(), dtype=float)
    for k in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(k))
        if joint.num_positions() == 1 and joint.type_name() == "prismatic":
            i = joint.position_start()
            if not (math.isfinite(lower[i]) and math.isfinite(upper[i]) and abs(lower[i]) < 1e9 and abs(upper[i]) < 1e9):
                raise ConfigError("arm.model_file", f"prismatic joint {joint.name()!r} needs finite position limits "
                                  "for the inertia enclosure (docs/theory.md §5.5)")
            continue
        if joint.num_positions() == 1:
            i = joint.position_start()
            lower[i], upper[i] = max(lower[i], -pi_up), min(upper[i], pi_up)
    return lower, upper


def _sym_index(n):
    return [(i, j) for i in range(n) for j in range(i, n)]


def _unpack_sym(vals, n):
    out = np.zeros(vals.shape[:-1] + (n, n))
    for k, (i, j) in enumerate(_sym_index(n)):
        out[..., i, j] = vals[..., k]
        out[..., j, i] = vals[..., k]
    return out


def _mass_pieces(plant, masses0):
    """Symbolic terms at the nominal masses and the per-body pieces X(m0 + m0_b e_b) - X(m0)."""
    from teleop_drake.nominal import symbolic_terms

    base = symbolic_terms(plant, masses0)
    pieces = []
    for b in range(len(masses0)):
        m = np.array(masses0, dtype=float)
        m[b] *= 2.0
        other = symbolic_terms(plant, m)
        # each call makes fresh Variables: rewrite the piece in the base's q, v
        env = {**dict(zip(other.q, base.q)), **dict(zip(other.v, base.v))}
        sub = np.vectorize(lambda e: _ex(e).Substitute(env), otypes=[object])
        with np.errstate(invalid="ignore", over="ignore"):
            pieces.append(dc.replace(other, q=base.q, v=base.v, M=sub(other.M), C=sub(other.C), g=sub(other.g),
                                     bias=sub(other.bias)))
    return base, pieces


def _eig_cells(model: TaylorModel, n: int, scaled: bool = False):
    """cell_fn for the eigenvalue range of a symmetric matrix given by its upper triangle: lambda_min
    of an affine matrix function is concave, lambda_max convex, so over the cell they are bounded by
    the corner values (docs/theory.md §5.5) minus/plus ||radius||_2 and the eigenvalue slack.

    With ``scaled``, lambda_min is also bounded through the congruence S = D M D with D = diag(2^-k_i) scaling the
    centre's diagonal to about 1 (exact in floating point): lambda_min(M) >= lambda_min(S) / max D_ii^2
    when lambda_min(S) > 0 (else / min D_ii^2), x^T M x = y^T S y with y = D^-1 x.  The radius of S is
    D R D, so an ill-conditioned M (a light last link: eigenvalues 2000 apart) is bounded relative to
    each joint's own inertia instead of the largest; the larger of the two lower bounds is kept."""

    def fn(lo, hi):
        corner, rad, centre = model.cells(lo, hi)
        A = _unpack_sym(corner, n)
        ev = np.linalg.eigvalsh(A)
        R = _unpack_sym(rad, n)
        slack = EIG_SLACK * n * n * _U * _fro(A)
        r = norm2_upper(R)[:, None] + slack
        lmin = _down(np.min(ev[..., 0] - r, axis=1))
        lmax = _up(np.max(ev[..., -1] + r, axis=1))
        C = _unpack_sym(centre, n)
        evc = np.linalg.eigvalsh(C)
        if not scaled:
            return np.array([lmin, lmax]), np.array([evc[:, 0], evc[:, -1]])
        diag = np.abs(np.diagonal(C, axis1=-2, axis2=-1))
        k = np.round(np.log2(np.where(diag > 0, diag, 1.0)) / 2)
        d = np.exp2(-k)                                             # (cells, n), powers of two
        S = A * d[:, None, :, None] * d[:, None, None, :]            # exact: scaling by powers of two
        RS = R * d[:, :, None] * d[:, None, :]
        slack_s = EIG_SLACK * n * n * _U * _fro(S)
        smin = _down(np.min(np.linalg.eigvalsh(S)[..., 0] - (norm2_upper(RS)[:, None] + slack_s), axis=1))
        d2 = d * d
        via_s = np.where(smin > 0, _down(smin / _up(d2.max(axis=1))), _down(smin / _down(d2.min(axis=1))))
        return np.array([np.maximum(lmin, via_s), lmax]), np.array([evc[:, 0], evc[:, -1]])

    return fn


def _norm_cells(model: TaylorModel, coefs, shape):
    """cell_fn for max over coefficient rows c (vertices) of ||sum_k c_k X_k||_2, X_k the model's
    outputs in blocks of prod(shape): the norm of an affine matrix function is convex, so the corner
    values plus ||radius||_2 bound it over the cell (docs/theory.md §5.5)."""
    K = coefs.shape[1]
    m = int(np.prod(shape))
    ac = np.abs(coefs)
    gam = (K + 2) * 2 * _U

    def fn(lo, hi):
        corner, rad, centre = model.cells(lo, hi)
        nc, ns = corner.shape[:2]
        cm = np.einsum("vk,cskm->csvm", coefs, corner.reshape(nc, ns, K, m))
        cr = np.einsum("vk,ckm->cvm", ac, rad.reshape(nc, K, m))[:, None] + \
            gam * np.einsum("vk,cskm->csvm", ac, np.abs(corner.reshape(nc, ns, K, m)))
        cr = _up(cr * (1 + gam))
        A = cm.reshape(cm.shape[:3] + shape)
        s = np.linalg.svd(A, compute_uv=False)[..., 0]
        ub = _up(s + norm2_upper(cr.reshape(cr.shape[:3] + shape)) + EIG_SLACK * 9 * _U * _fro(A))
        sc = np.linalg.svd(np.einsum("vk,ckm->cvm", coefs, centre.reshape(nc, K, m)).reshape((nc, -1) + shape),
                           compute_uv=False)[..., 0]
        return ub.reshape(nc, -1).max(axis=1)[None], sc.max(axis=1)[None]

    return fn


#: The positive-definiteness refinement splits the cells whose lambda_min bound is below
#: (1 - PD_FRACTION) x the sampled minimum.
PD_FRACTION = 0.9

#: Cells allowed to the positive-definiteness refinement of M(q) (``stability check --enclosure-cells``).
PD_CELLS = 400000


def positive_refinement(model: TaylorModel, n: int, box_lo, box_hi, max_cells: int = PD_CELLS) -> BoundResult:
    """lambda_min of M(q) refined until the rigorous lower bound is positive (docs/theory.md §5.5): only
    lambda_min is refined, with the congruence-scaled bound of :func:`_eig_cells`, splitting the cells
    whose bound is below (1 - :data:`PD_FRACTION`) x the sampled minimum, up to ``max_cells`` cells (the result says
    whether it got there: ``converged``; the bound stays rigorous either way)."""
    fn = _eig_cells(model, n, scaled=True)
    return refine(lambda lo, hi: tuple(x[:1] for x in fn(lo, hi)), box_lo, box_hi, model.active, ("min",),
                  ("lambda_min M (positive)",), rel_tol=PD_FRACTION, max_cells=max_cells)[0]


def arm_enclosure(plant, mass_fraction: float, v_max: float, rel_tol: float = 1e-4,
                  max_cells: int = 20000, pd_cells: int = PD_CELLS) -> ArmEnclosure:
    """Rigorous eigenvalue range of M(q), delta_C and ||K_g|| of an arm over its joint box
    (docs/theory.md §5.5; module docstring for the method and what it rests on).

    If the eigenvalue refinement to ``rel_tol`` leaves lambda_min's bound at or below 0 (an arm with
    a light last link: its cells' remainders exceed the smallest eigenvalue), lambda_min is refined
    for positivity alone (:func:`positive_refinement`, at most ``pd_cells`` cells)."""
    from teleop_drake.arm import nominal_masses

    from teleop_drake.nominal import SYMBOLIC_MAX_DOF

    start = time.perf_counter()
    n = plant.num_velocities()
    m0 = nominal_masses(plant)
    if n > SYMBOLIC_MAX_DOF:
        raise EnclosureOutOfReach("arm.model_file", f"no rigorous enclosure for a {n}-joint arm: the enclosure "
                          f"(docs/theory.md §5.5) walks the symbolic M(q), C, g, derived for at most "
                          f"{SYMBOLIC_MAX_DOF} joints, and its Coriolis bound takes 2^{len(m0) + n} mass-speed "
                          f"vertices here (docs/panda.md)")
    base, pieces = _mass_pieces(plant, m0)
    q, v = list(base.q), list(base.v)
    box_lo, box_hi = joint_box(plant)
    eps = float(mass_fraction)
    kw = dict(rel_tol=rel_tol, max_cells=max_cells)

    m_model = taylor_model([base.M[i, j] for i, j in _sym_index(n)], q, box_lo, box_hi)
    res_m = refine(_eig_cells(m_model, n), box_lo, box_hi, m_model.active, ("min", "max"),
                   ("lambda_min M", "lambda_max M"), **kw)
    if not res_m[0].bound > 0:
        res_m[0] = positive_refinement(m_model, n, box_lo, box_hi, pd_cells)
        if not res_m[0].bound > 0:
            raise ConfigError("--enclosure-cells", f"the enclosure of M(q) is not positive definite within "
                              f"{res_m[0].cells} cells (lambda_min >= {res_m[0].bound:.3g}, sampled minimum "
                              f"{res_m[0].sampled:.3g}); raise --enclosure-cells (now {pd_cells})")
    # M = M_0 + sum of the pieces; M_0 (mass-independent inertia) is 0 for rigid bodies: check at a point
    from pydrake.symbolic import Evaluate
    env = {qi: 0.3 + 0.1 * k for k, qi in enumerate(q)}
    resid = Evaluate(base.M, env) - sum(Evaluate(p.M, env) - Evaluate(base.M, env) for p in pieces)
    mass_indep = float(np.linalg.norm(resid))

    nb = len(m0)
    signs_f = np.array(list(itertools.product((-1.0, 1.0), repeat=nb)))
    signs_v = np.array(list(itertools.product((-1.0, 1.0), repeat=n)))
    # Coriolis mismatch: sum_b f_b sum_k v_k dC_b/dv_k; (f, v) and (-f, -v) give the same matrix
    with np.errstate(invalid="ignore", over="ignore"):
        c_exprs = []
        for p in pieces:
            dC = p.C - base.C
            for k in range(n):
                c_exprs += [_ex(dC[i, j]).Differentiate(v[k]).Expand() for i in range(n) for j in range(n)]
    c_model = taylor_model(c_exprs, q, box_lo, box_hi)
    verts = np.array([np.kron(sf * eps, sv * v_max) for sf in signs_f if sf[0] > 0 for sv in signs_v])
    res_c = refine(_norm_cells(c_model, verts, (n, n)), box_lo, box_hi, c_model.active, ("max",), ("delta_C",), **kw)
    # gravity mismatch gradient: K_g = sum_b f_b d g_b / dq
    with np.errstate(invalid="ignore", over="ignore"):
        g_exprs = []
        for p in pieces:
            dg = p.g - base.g
            g_exprs += [_ex(dg[i]).Differentiate(q[j]).Expand() for i in range(n) for j in range(n)]
    g_model = taylor_model(g_exprs, q, box_lo, box_hi)
    verts_g = np.array([sf * eps for sf in signs_f if sf[0] > 0])
    res_g = refine(_norm_cells(g_model, verts_g, (n, n)), box_lo, box_hi, g_model.active, ("max",),
                   ("gravity gradient",), **kw)
    results = res_m + res_c + res_g
    return ArmEnclosure(n=n, lam=(res_m[0].bound, res_m[1].bound), lam_sampled=(res_m[0].sampled, res_m[1].sampled),
                        delta_C=res_c[0].bound, delta_C_sampled=res_c[0].sampled,
                        gravity_gradient=res_g[0].bound, gravity_gradient_sampled=res_g[0].sampled,
                        results=results, seconds=time.perf_counter() - start, rel_tol=rel_tol,
                        box=(tuple(box_lo), tuple(box_hi)), mass_independent=mass_indep)
