"""Norm and eigenvalue bounds of interval matrices, first-order Taylor models over a box, and the adaptive
cell refinement (docs/theory.md §5.5)."""

from __future__ import annotations

import dataclasses as dc
import itertools
import math
import time

import numpy as np

from teleop_drake.errors import ConfigError

from .interval import EIG_SLACK, _U, Tape, _down, _ex, _up, compile_tape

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
