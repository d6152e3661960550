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
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import math
import time

import numpy as np
from pydrake.symbolic import Expression, ExpressionKind

from teleop_drake.errors import ConfigError

#: floating-point slack factor for eigenvalues / singular values of a midpoint matrix: c n^2 u ||A||_F
EIG_SLACK = 8.0
_U = np.finfo(float).eps / 2
_TWO_PI = 2 * math.pi


# ---------------------------------------------------------------------------------------------
# interval arithmetic on numpy arrays (vectorised over cells), outward rounded
# ---------------------------------------------------------------------------------------------

def _down(x):
    return np.nextafter(x, -np.inf)


def _up(x):
    return np.nextafter(x, np.inf)


def _iadd(a, b):
    return _down(a[0] + b[0]), _up(a[1] + b[1])


def _imul(a, b):
    p = (a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1])
    lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
    hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
    return _down(lo), _up(hi)


def _idiv(a, b):
    if np.any((b[0] <= 0) & (b[1] >= 0)):
        raise ConfigError("arm.model_file", "interval enclosure: a divisor's interval contains 0")
    inv = (_down(1.0 / b[1]), _up(1.0 / b[0]))
    return _imul(a, inv)


def _ipow(a, p: int):
    if p == 0:
        return np.ones_like(a[0]), np.ones_like(a[1])
    if p < 0:
        return _idiv((np.ones_like(a[0]), np.ones_like(a[1])), _ipow(a, -p))
    if p % 2 == 0:
        # |x| interval, then repeated multiplication of nonnegative intervals
        lo_abs = np.where((a[0] <= 0) & (a[1] >= 0), 0.0, np.minimum(np.abs(a[0]), np.abs(a[1])))
        hi_abs = np.maximum(np.abs(a[0]), np.abs(a[1]))
        base = (lo_abs, hi_abs)
    else:
        base = a
    out = base
    for _ in range(p - 1):
        out = _imul(out, base)
    return out


def _widen_unit(lo, hi):
    """2 ulps outward (libm sin/cos accuracy), clipped to [-1, 1]."""
    return np.maximum(_down(_down(lo)), -1.0), np.minimum(_up(_up(hi)), 1.0)


def _has_point(lo, hi, phase):
    """True where some phase + 2 k pi lies in [lo, hi] (tested with a conservative margin)."""
    delta = 1e-12 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    k = np.ceil((lo - delta - phase) / _TWO_PI)
    return phase + _TWO_PI * k <= hi + delta


def _isin(a):
    lo, hi = a
    s0, s1 = np.sin(lo), np.sin(hi)
    out_lo, out_hi = _widen_unit(np.minimum(s0, s1), np.maximum(s0, s1))
    out_hi = np.where(_has_point(lo, hi, math.pi / 2), 1.0, out_hi)
    out_lo = np.where(_has_point(lo, hi, -math.pi / 2), -1.0, out_lo)
    full = hi - lo >= _TWO_PI
    return np.where(full, -1.0, out_lo), np.where(full, 1.0, out_hi)


def _icos(a):
    lo, hi = a
    c0, c1 = np.cos(lo), np.cos(hi)
    out_lo, out_hi = _widen_unit(np.minimum(c0, c1), np.maximum(c0, c1))
    out_hi = np.where(_has_point(lo, hi, 0.0), 1.0, out_hi)
    out_lo = np.where(_has_point(lo, hi, math.pi), -1.0, out_lo)
    full = hi - lo >= _TWO_PI
    return np.where(full, -1.0, out_lo), np.where(full, 1.0, out_hi)


# ---------------------------------------------------------------------------------------------
# compiling Expression trees into a tape of interval operations
# ---------------------------------------------------------------------------------------------

@dc.dataclass
class Tape:
    """A list of interval operations evaluating several Expressions in the given Variables
    (docs/theory.md §5.5).  ``ops``: (kind, argument slots, payload); ``outputs``: slot per Expression."""

    variables: list
    ops: list
    outputs: list

    def evaluate(self, lo, hi):
        """Interval values of the outputs for variable intervals ``lo``, ``hi`` (arrays of shape
        (cells, n_variables)); returns (out_lo, out_hi) of shape (cells, n_outputs)."""
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        ncell = lo.shape[0]
        vals = []
        for kind, args, payload in self.ops:
            if kind == "const":
                v = (np.full(ncell, payload[0]), np.full(ncell, payload[1]))
            elif kind == "var":
                v = (lo[:, payload], hi[:, payload])
            elif kind == "add":
                v = vals[args[0]]
                for j in args[1:]:
                    v = _iadd(v, vals[j])
            elif kind == "mul":
                v = vals[args[0]]
                for j in args[1:]:
                    v = _imul(v, vals[j])
            elif kind == "div":
                v = _idiv(vals[args[0]], vals[args[1]])
            elif kind == "pow":
                v = _ipow(vals[args[0]], payload)
            elif kind == "sin":
                v = _isin(vals[args[0]])
            elif kind == "cos":
                v = _icos(vals[args[0]])
            else:  # pragma: no cover - compile refuses other kinds
                raise AssertionError(kind)
            vals.append(v)
        out_lo = np.stack([vals[k][0] for k in self.outputs], axis=1) if self.outputs else np.zeros((ncell, 0))
        out_hi = np.stack([vals[k][1] for k in self.outputs], axis=1) if self.outputs else np.zeros((ncell, 0))
        return out_lo, out_hi


def compile_tape(exprs, variables) -> Tape:
    """Compile Drake Expressions into a :class:`Tape` over ``variables`` (docs/theory.md §5.5).

    Supported: constants, the given variables, +, *, /, pow with an integer exponent, sin, cos.
    Anything else raises :class:`ConfigError` naming the expression kind."""
    var_index = {v.get_id(): k for k, v in enumerate(variables)}
    names = [v.get_name() for v in variables]
    if len(set(names)) != len(names):
        # sub-expressions are shared by their printed form, which names variables by name only
        raise ConfigError("variables", f"interval enclosure: variable names must be distinct, got {names}")
    ops, memo = [], {}

    def const(x: float):
        key = ("c", float(x))
        if key not in memo:
            ops.append(("const", (), (float(x), float(x))))
            memo[key] = len(ops) - 1
        return memo[key]

    def visit(e) -> int:
        if not isinstance(e, Expression):
            return const(float(e))
        key = e.to_string()
        if key in memo:
            return memo[key]
        kind = e.get_kind()
        if kind == ExpressionKind.Constant:
            slot = const(e.Evaluate())
            memo[key] = slot
            return slot
        if kind == ExpressionKind.Var:
            (var,) = list(e.GetVariables())
            if var.get_id() not in var_index:
                raise ConfigError("arm.model_file", f"interval enclosure: unexpected variable {var}")
            ops.append(("var", (), var_index[var.get_id()]))
        else:
            _, args = e.Unapply()
            if kind == ExpressionKind.Add:
                ops.append(("add", tuple(visit(a) for a in args), None))
            elif kind == ExpressionKind.Mul:
                ops.append(("mul", tuple(visit(a) for a in args), None))
            elif kind == ExpressionKind.Div:
                ops.append(("div", tuple(visit(a) for a in args), None))
            elif kind == ExpressionKind.Pow:
                base, expo = args
                if isinstance(expo, Expression) and expo.get_kind() != ExpressionKind.Constant:
                    raise ConfigError("arm.model_file", f"interval enclosure: non-constant exponent in {e}")
                p = float(expo.Evaluate()) if isinstance(expo, Expression) else float(expo)
                if p != int(p):
                    raise ConfigError("arm.model_file", f"interval enclosure: non-integer power in {e}")
                ops.append(("pow", (visit(base),), int(p)))
            elif kind == ExpressionKind.Sin:
                ops.append(("sin", (visit(args[0]),), None))
            elif kind == ExpressionKind.Cos:
                ops.append(("cos", (visit(args[0]),), None))
            else:
                raise ConfigError("arm.model_file", f"interval enclosure: expression kind {kind.name} is not "
                                  f"supported (only +, *, /, integer powers, sin, cos): {str(e)[:80]}")
        memo[key] = len(ops) - 1
        return memo[key]

    outputs = [visit(e) for e in exprs]
    return Tape(list(variables), ops, outputs)


# ---------------------------------------------------------------------------------------------
# norm and eigenvalue bounds of interval matrices
# ---------------------------------------------------------------------------------------------

def _mid_rad(lo, hi):
    """Midpoint and an outward-rounded radius: [lo, hi] is inside mid +- rad."""
    mid = 0.5 * (lo + hi)
    rad = _up(np.maximum(hi - mid, mid - lo))
    return mid, rad


def norm2_upper(R):
    """Rigorous upper bound of ||R||_2 for entrywise-nonnegative R (..., n, m): min of the Frobenius
    norm and sqrt(||R||_1 ||R||_inf), each rounded up (Perron–Frobenius: ||E||_2 <= || |E| ||_2)."""
    k = R.shape[-1] * R.shape[-2]
    grow = 1 + 4 * (k + 2) * _U
    fro = _up(np.sqrt(_up(np.sum(R * R, axis=(-2, -1)) * grow)) * grow)
    one = np.max(np.sum(R, axis=-2), axis=-1) * grow
    inf = np.max(np.sum(R, axis=-1), axis=-1) * grow
    return np.minimum(fro, _up(np.sqrt(_up(one * inf)) * grow))


def _fro(A):
    return np.sqrt(np.sum(A * A, axis=(-2, -1)))


def eig_bounds(lo, hi):
    """Rigorous (lambda_min lower, lambda_max upper) and midpoint (lambda_min, lambda_max) for each
    symmetric interval matrix [lo, hi] (..., n, n) (Weyl's inequality, module docstring)."""
    n = lo.shape[-1]
    mid, rad = _mid_rad(lo, hi)
    mid = 0.5 * (mid + np.swapaxes(mid, -1, -2))
    ev = np.linalg.eigvalsh(mid)
    slack = EIG_SLACK * n * n * _U * _fro(mid)
    r = norm2_upper(rad) + slack
    return _down(ev[..., 0] - r), _up(ev[..., -1] + r), ev[..., 0], ev[..., -1]


def norm_bounds(mid, rad):
    """Rigorous upper bound of ||A||_2 over A in mid +- rad, and ||mid||_2 (the sample)."""
    n = max(mid.shape[-1], mid.shape[-2])
    s = np.linalg.svd(mid, compute_uv=False)[..., 0]
    slack = EIG_SLACK * n * n * _U * _fro(mid)
    return _up(s + norm2_upper(rad) + slack), s


# ---------------------------------------------------------------------------------------------
# second-order Taylor enclosure per cell and adaptive refinement over the joint box
# ---------------------------------------------------------------------------------------------

@dc.dataclass
class BoundResult:
    """One rigorous bound (docs/theory.md §5.5): ``bound`` (a lower bound of a minimum or an upper
    bound of a maximum), ``sampled`` (the extreme of the cell-centre samples), the cells used, whether
    the relative tolerance was reached and the active (subdivided) variable indices."""

    name: str
    sense: str
    bound: float
    sampled: float
    cells: int
    converged: bool
    active: tuple
    argext: tuple = ()

    @property
    def gap(self) -> float:
        """Relative gap |bound - sampled| / |sampled| (0 when both vanish)."""
        if self.sampled == 0:
            return 0.0 if self.bound == 0 else math.inf
        return abs(self.bound - self.sampled) / abs(self.sampled)


def active_variables(tape: Tape, box_lo, box_hi, rel: float = 1e-9, samples: int = 24, seed: int = 0) -> tuple:
    """Indices of the variables the outputs depend on numerically (more than ``rel`` relative): the
    cells are split along these only; the others keep their whole range in every cell (still
    rigorous; Drake's symbolic arithmetic leaves ~1e-18 residues in variables that cancel exactly)."""
    rng = np.random.default_rng(seed)
    box_lo, box_hi = np.asarray(box_lo, float), np.asarray(box_hi, float)
    nv = len(box_lo)
    pts = box_lo + (box_hi - box_lo) * rng.random((samples, nv))
    base = tape.evaluate(pts, pts)[0]
    scale = max(float(np.max(np.abs(base))), 1e-300)
    out = []
    for j in range(nv):
        moved = pts.copy()
        moved[:, j] = box_lo[j] + (box_hi[j] - box_lo[j]) * rng.random(samples)
        diff = np.max(np.abs(tape.evaluate(moved, moved)[0] - base))
        if diff > rel * scale:
            out.append(j)
    return tuple(out)


@dc.dataclass
class TaylorModel:
    """Value, gradient and Hessian tapes of m Expressions in the active variables (docs/theory.md §5.5)."""

    value: Tape
    grad: Tape
    hess: Tape
    active: tuple
    m: int
    box_lo: np.ndarray
    box_hi: np.ndarray

    def cells(self, lo, hi):
        """Per cell: (corner midpoints (cells, 2^d, m), radius (cells, m), centre midpoints (cells, m)).

        f(qc + delta) = f(qc) + grad f(qc) delta + 1/2 delta^T H(xi) delta (Lagrange remainder, xi in
        the cell); the affine part is represented by its values at the 2^d cell corners, everything else
        (remainder from the Hessian enclosure over the cell, the width of the point evaluations at qc,
        float rounding of the corner sums) goes into the radius.  Inactive variables keep their whole
        range."""
        act = list(self.active)
        d = len(act)
        centre_lo, centre_hi = lo.copy(), hi.copy()
        qc = 0.5 * (lo[:, act] + hi[:, act])
        centre_lo[:, act] = qc
        centre_hi[:, act] = qc
        hw = _up(np.maximum(hi[:, act] - qc, qc - lo[:, act]))
        vm, vr = _mid_rad(*self.value.evaluate(centre_lo, centre_hi))
        ncell = lo.shape[0]
        if d == 0:
            return vm[:, None, :], vr, vm
        gm, gr = _mid_rad(*self.grad.evaluate(centre_lo, centre_hi))
        gm, gr = gm.reshape(ncell, self.m, d), gr.reshape(ncell, self.m, d)
        hlo, hhi = self.hess.evaluate(lo, hi)
        habs = np.maximum(np.abs(hlo), np.abs(hhi)).reshape(ncell, self.m, -1)
        pairs = [(j, k) for j in range(d) for k in range(j, d)]
        rem = np.zeros((ncell, self.m))
        for p, (j, k) in enumerate(pairs):
            rem += (0.5 if j == k else 1.0) * habs[:, :, p] * (hw[:, j] * hw[:, k])[:, None]
        signs = np.array(list(itertools.product((-1.0, 1.0), repeat=d)))
        corner = vm[:, None, :] + np.einsum("sd,cmd,cd->csm", signs, gm, hw)
        lin = np.abs(vm) + np.einsum("cmd,cd->cm", np.abs(gm), hw)
        gam = (d + 3) * 2 * _U
        rad = vr + np.einsum("cmd,cd->cm", gr, hw) + rem + gam * lin
        return corner, _up(rad * (1 + gam)), vm


def taylor_model(exprs, variables, box_lo, box_hi) -> TaylorModel:
    """Compile value, gradient and Hessian tapes of ``exprs`` over the active ``variables``
    (:func:`active_variables`) for :meth:`TaylorModel.cells` (docs/theory.md §5.5)."""
    exprs = [_ex(e) for e in exprs]
    value = compile_tape(exprs, variables)
    active = active_variables(value, box_lo, box_hi)
    with np.errstate(invalid="ignore", over="ignore"):
        grads = [e.Differentiate(variables[j]) for e in exprs for j in active]
        pairs = [(j, k) for a, j in enumerate(active) for k in active[a:]]
        hess = [e.Differentiate(variables[j]).Differentiate(variables[k]) for e in exprs for j, k in pairs]
    return TaylorModel(value, compile_tape(grads, variables), compile_tape(hess, variables), active, len(exprs),
                       np.asarray(box_lo, float), np.asarray(box_hi, float))


def refine(cell_fn, box_lo, box_hi, active, senses, names, rel_tol: float = 1e-4, max_cells: int = 40000,
           initial: int = 8) -> list:
    """Adaptive bisection of the joint box (docs/theory.md §5.5).

    ``cell_fn(lo, hi)`` -> (bounds, samples), each (n_metrics, cells): a rigorous per-cell bound
    (lower bound of the minimum for sense "min", upper bound of the maximum for "max") and the value
    at the cell centre.  A cell is split in two along its widest active variable while some metric's
    bound is worse than the sampled extreme by more than ``rel_tol`` (relative); at ``max_cells`` the
    refinement stops and the result says not converged (the bound stays rigorous, only looser).
    Returns one :class:`BoundResult` per metric."""
    box_lo, box_hi = np.asarray(box_lo, float), np.asarray(box_hi, float)
    active = tuple(active)
    nv = len(box_lo)
    if active:
        per = max(1, int(round(initial ** (1.0 / len(active)))))
        axes = [np.linspace(box_lo[j], box_hi[j], per + 1) for j in active]
        cells_lo, cells_hi = [], []
        for idx in itertools.product(range(per), repeat=len(active)):
            lo, hi = box_lo.copy(), box_hi.copy()
            for d, (j, k) in enumerate(zip(active, idx)):
                lo[j], hi[j] = axes[d][k], axes[d][k + 1]
            cells_lo.append(lo)
            cells_hi.append(hi)
        new_lo, new_hi = np.array(cells_lo), np.array(cells_hi)
    else:
        new_lo, new_hi = box_lo[None, :].copy(), box_hi[None, :].copy()
    nm = len(senses)
    bounds, samples = np.zeros((nm, 0)), np.zeros((nm, 0))
    keep_lo, keep_hi = np.zeros((0, nv)), np.zeros((0, nv))
    while True:
        nb, ns = cell_fn(new_lo, new_hi)
        bounds = np.concatenate([bounds, nb], axis=1)
        samples = np.concatenate([samples, ns], axis=1)
        all_lo = np.concatenate([keep_lo, new_lo])
        all_hi = np.concatenate([keep_hi, new_hi])
        flag = np.zeros(all_lo.shape[0], dtype=bool)
        for m, sense in enumerate(senses):
            if sense == "min":
                s = samples[m].min()
                flag |= bounds[m] < s - rel_tol * abs(s)
            else:
                s = samples[m].max()
                flag |= bounds[m] > s + rel_tol * abs(s)
        if not flag.any() or not active:
            converged = not flag.any()
            break
        if all_lo.shape[0] + flag.sum() > max_cells:
            converged = False
            break
        keep_lo, keep_hi = all_lo[~flag], all_hi[~flag]
        bounds, samples = bounds[:, ~flag], samples[:, ~flag]
        split_lo, split_hi = all_lo[flag], all_hi[flag]
        rows = np.arange(split_lo.shape[0])
        dim = np.array(active)[np.argmax((split_hi - split_lo)[:, list(active)], axis=1)]
        mid = 0.5 * (split_lo[rows, dim] + split_hi[rows, dim])
        a_hi, b_lo = split_hi.copy(), split_lo.copy()
        a_hi[rows, dim] = mid
        b_lo[rows, dim] = mid
        new_lo = np.concatenate([split_lo, b_lo])
        new_hi = np.concatenate([a_hi, split_hi])
    centres = 0.5 * (all_lo + all_hi)
    out = []
    for m, (name, sense) in enumerate(zip(names, senses)):
        pick = np.argmin if sense == "min" else np.argmax
        worst = np.min if sense == "min" else np.max
        k = int(pick(samples[m]))
        out.append(BoundResult(name, sense, float(worst(bounds[m])), float(samples[m][k]), all_lo.shape[0],
                               converged, active, tuple(centres[k])))
    return out


# ---------------------------------------------------------------------------------------------
# the arm's enclosure
# ---------------------------------------------------------------------------------------------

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


def _ex(x):
    return x if isinstance(x, Expression) else Expression(float(x))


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


def _eig_cells(model: TaylorModel, n: int):
    """cell_fn for the eigenvalue range of a symmetric matrix given by its upper triangle: lambda_min
    of an affine matrix function is concave, lambda_max convex, so over the cell they are bounded by
    the corner values (docs/theory.md §5.5) minus/plus ||radius||_2 and the eigenvalue slack."""

    def fn(lo, hi):
        corner, rad, centre = model.cells(lo, hi)
        A = _unpack_sym(corner, n)
        ev = np.linalg.eigvalsh(A)
        slack = EIG_SLACK * n * n * _U * _fro(A)
        r = norm2_upper(_unpack_sym(rad, n))[:, None] + slack
        lmin = _down(np.min(ev[..., 0] - r, axis=1))
        lmax = _up(np.max(ev[..., -1] + r, axis=1))
        evc = np.linalg.eigvalsh(_unpack_sym(centre, n))
        return np.array([lmin, lmax]), np.array([evc[:, 0], evc[:, -1]])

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


def arm_enclosure(plant, mass_fraction: float, v_max: float, rel_tol: float = 1e-4,
                  max_cells: int = 20000) -> ArmEnclosure:
    """Rigorous eigenvalue range of M(q), delta_C and ||K_g|| of an arm over its joint box
    (docs/theory.md §5.5; module docstring for the method and what it rests on)."""
    from teleop_drake.arm import nominal_masses

    start = time.perf_counter()
    n = plant.num_velocities()
    m0 = nominal_masses(plant)
    base, pieces = _mass_pieces(plant, m0)
    q, v = list(base.q), list(base.v)
    box_lo, box_hi = joint_box(plant)
    eps = float(mass_fraction)
    kw = dict(rel_tol=rel_tol, max_cells=max_cells)

    m_model = taylor_model([base.M[i, j] for i, j in _sym_index(n)], q, box_lo, box_hi)
    res_m = refine(_eig_cells(m_model, n), box_lo, box_hi, m_model.active, ("min", "max"),
                   ("lambda_min M", "lambda_max M"), **kw)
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
