"""Compilation of a Lyapunov-Krasovskii problem into decision variables and LMIs as lists of terms
(docs/theory.md §2.1-§2.3): the functional's vertex forms, in the coordinates of a diagonal scaling."""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from teleop_drake.errors import ConfigError

from .functional import legendre_coefficients
from .lkproblem import ChannelTerms, LKProblem, LKVertex


@dc.dataclass
class _Var:
    name: str
    m1: int
    m2: int
    block: int
    symmetric: bool
    offset: int = 0
    pattern: int = 0  # > 0: only entries (a, c) with a % pattern == c % pattern (LKProblem.joint_pattern)

    def __post_init__(self):
        if self.symmetric:
            pairs = [(a, c) for a in range(self.m1) for c in range(a, self.m1)]
        else:
            pairs = [(a, c) for a in range(self.m1) for c in range(self.m2)]
        if self.pattern > 1:
            pairs = [(a, c) for a, c in pairs if a % self.pattern == c % self.pattern]
        self._basis = pairs

    @property
    def size(self) -> int:
        return len(self._basis)

    def basis(self):
        """(a, c) index pairs of the basis elements, in variable order."""
        return self._basis

    def unpack(self, x):
        V = np.zeros((self.m1, self.m2))
        for val, (a, c) in zip(x[self.offset:self.offset + self.size], self.basis()):
            V[a, c] = val
            if self.symmetric:
                V[c, a] = val
        return V


@dc.dataclass
class _Term:
    """coef * L^T (V (x) I_block) R, plus its transpose when ``he`` (else L = R and V symmetric)."""

    var: str
    L: np.ndarray
    R: np.ndarray
    coef: float = 1.0
    he: bool = False
    block: int | None = None  # overrides the variable's block (LMIs of LKProblem.small: V itself)


@dc.dataclass
class _Compiled:
    variables: dict
    lmis: list          # vertex LMIs: (terms, dim)  -> sum(terms) <= -t I
    psd: list           # (terms, dim, with_margin): sum(terms) >= t I if with_margin else >= 0
    trace: list         # variable names in the trace normalisation
    functional: str
    trace_rhs: float = 1.0
    bounds: list = dc.field(default_factory=list)  # (scalar variable name, lo, hi)


def _shift(a, ncols):
    """Pad the columns of map ``a`` (acting on xi0) with zeros up to ``ncols``."""
    out = np.zeros((a.shape[0], ncols))
    out[:, :a.shape[1]] = a
    return out


def _compile(problem: LKProblem, E, vertices) -> _Compiled:
    """The LMIs of the problem's functional (docs/theory.md §2) in the coordinates given."""
    fn = problem.functional
    b = problem.block
    h = problem.h
    nxi0 = E.shape[1]
    nz0 = E.shape[0]
    variables = {}

    def var(name, m1, m2=None, block=b, symmetric=True):
        variables[name] = _Var(name, m1, m1 if m2 is None else m2, block, symmetric, pattern=problem.joint_pattern)

    if fn.kind == "jensen":
        var("P", nz0 // b)
        lmis = []
        al = problem.alpha  # V' + 2 alpha V <= ...: exponential weights e^{2 alpha (s - t)} (docs/theory.md §8)
        for v in vertices:
            terms = [_Term("P", E, v.F, 1.0, True)]
            if al > 0:
                terms.append(_Term("P", E, E, 2 * al))
            for k, (c, hk) in enumerate(zip(v.channels, h)):
                w = math.exp(-2 * al * hk)
                if c.rate_free:  # no S integral; R bound by Jensen (one window) or the RCC (two windows)
                    if f"R{k}" not in variables:
                        var(f"R{k}", c.r_sig.shape[0] // b)
                        if c.r_int2 is not None:
                            var(f"X{k}", c.r_sig.shape[0] // b, symmetric=False)
                    terms += [_Term(f"R{k}", c.r_sig, c.r_sig, hk), _Term(f"R{k}", c.r_int, c.r_int, -w / hk)]
                    if c.s_sig is not None and c.s_hdel is not None:  # S integral over the constant window [t - h, t]
                        if f"S{k}" not in variables:
                            var(f"S{k}", c.s_sig.shape[0] // b)
                        terms += [_Term(f"S{k}", c.s_sig, c.s_sig), _Term(f"S{k}", c.s_hdel, c.s_hdel, -w)]
                    if c.r_int2 is not None:
                        terms += [_Term(f"R{k}", c.r_int2, c.r_int2, -w / hk),
                                  _Term(f"X{k}", c.r_int, c.r_int2, -w / hk, True)]
                    continue
                my = c.s_sig.shape[0] // b
                if f"S{k}" not in variables:
                    var(f"S{k}", my)
                    var(f"R{k}", c.r_sig.shape[0] // b)
                terms += [_Term(f"S{k}", c.s_sig, c.s_sig), _Term(f"S{k}", c.s_del, c.s_del, -(1 - c.tdot) * w),
                          _Term(f"R{k}", c.r_sig, c.r_sig, hk),
                          _Term(f"R{k}", c.r_int, c.r_int, -w / (hk if c.r_len is None else c.r_len))]
                terms += [_Term(f"R{k}", m, m, -w / length) for m, length in c.r_extra]
            terms += _multiplier_terms(v, variables, b, nxi0)
            lmis.append((terms, nxi0))
        psd = [([_Term(n, np.eye(variables[n].m1), np.eye(variables[n].m1))], variables[n].m1, n == "P")
               for n in variables if not n.startswith("X")]
        for n in [n for n in variables if n.startswith("X")]:  # [[R, X], [X^T, R]] >= 0 (docs/theory.md §9)
            m = variables[n].m1
            s1 = np.hstack([np.eye(m), np.zeros((m, m))])
            s2 = np.hstack([np.zeros((m, m)), np.eye(m)])
            r = "R" + n[1:]
            psd.append(([_Term(r, s1, s1), _Term(r, s2, s2), _Term(n, s1, s2, 1.0, True)], 2 * m, False))
        return _Compiled(variables, lmis, psd, [n for n in variables if not n.startswith(("lam", "X"))], fn.name)

    N = fn.order
    two = not problem.constant
    cmat, dmat = legendre_coefficients(N)
    ch0 = vertices[0].channels
    dys = [c.r_sig.shape[0] for c in ch0]
    anchored = [c.y_now is not None for c in ch0]
    # xi = [xi0, per channel: mu1_0..mu1_{N-1} (, mu2_0..mu2_{N-1})], each moment of size dy
    mom_off, off = [], nxi0
    for dy in dys:
        mom_off.append(off)
        off += (2 if two else 1) * N * dy
    nxi = off
    # moments kept in the P-state: all, except the k = 0 moments of an unanchored channel in the
    # two-window case (their derivative would carry T y'(t): docs/theory.md §2.3)
    kept = [[k for k in range(N) if not (two and not anchored[i] and k == 0)] for i in range(len(dys))]
    nz = nz0 + sum((2 if two else 1) * len(kept[i]) * dys[i] for i in range(len(dys)))

    def mom(i, w, k):
        """Selector of moment k of window w (1 or 2) of channel i on xi."""
        s = np.zeros((dys[i], nxi))
        start = mom_off[i] + ((w - 1) * N + k) * dys[i]
        s[:, start:start + dys[i]] = np.eye(dys[i])
        return s

    var("P", nz // b)
    for i, dy in enumerate(dys):
        var(f"S1_{i}", ch0[i].s_sig.shape[0] // b)
        if two:
            var(f"S2_{i}", ch0[i].s_sig.shape[0] // b)
            var(f"X{i}", (N + 1) * dy // b, symmetric=False)
        var(f"R{i}", dy // b)
    lmis = []
    for v in vertices:
        Ex = np.zeros((nz, nxi))
        Fx = np.zeros((nz, nxi))
        Ex[:nz0] = _shift(E, nxi)
        Fx[:nz0] = _shift(v.F, nxi)
        row = nz0
        terms = []
        for i, (c, hk) in enumerate(zip(v.channels, h)):
            T = hk if problem.constant else c.T
            td = c.tdot
            ydot = _shift(c.r_sig, nxi)
            eta1 = _shift(c.r_int, nxi)
            if anchored[i]:
                ya = _shift(c.y_now, nxi)
                yb = ya - eta1
            else:
                ya = np.zeros_like(eta1)
                yb = -eta1
            yc = yb - _shift(c.r_int2, nxi) if two else None
            for k in kept[i]:
                sgn = (-1) ** k
                # d/dt (T mu1_k): docs/theory.md §2.2 eq. (M1)
                dW = ya - (1 - td) * sgn * yb
                dW = dW - sum((1 - td) * cmat[k, j] * mom(i, 1, j) + td * dmat[k, j] * mom(i, 1, j) for j in range(N))
                if not anchored[i] and k == 0:
                    dW = dW - T * ydot
                Ex[row:row + dy] = T * mom(i, 1, k)
                Fx[row:row + dy] = dW
                row += dy
                if two:
                    dW2 = (1 - td) * yb - sgn * yc
                    dW2 = dW2 - sum(cmat[k, j] * mom(i, 2, j) - td * dmat[k, j] * mom(i, 2, j) for j in range(N))
                    Ex[row:row + dy] = (hk - T) * mom(i, 2, k)
                    Fx[row:row + dy] = dW2
                    row += dy
            # Bessel-Legendre projections omega_k = int l_k y' over each window
            om1 = [ya - (-1) ** k * yb - sum(cmat[k, j] * mom(i, 1, j) for j in range(min(k, N)))
                   for k in range(N + 1)]
            sig, sig_t = _shift(c.s_sig, nxi), _shift(c.s_del, nxi)
            terms += [_Term(f"S1_{i}", sig, sig), _Term(f"S1_{i}", sig_t, sig_t, -(1 - td)),
                      _Term(f"R{i}", ydot, ydot, hk)]
            terms += [_Term(f"R{i}", o, o, -(2 * k + 1) / hk) for k, o in enumerate(om1)]
            if two:
                om2 = [yb - (-1) ** k * yc - sum(cmat[k, j] * mom(i, 2, j) for j in range(min(k, N)))
                       for k in range(N + 1)]
                sig_h = _shift(c.s_hdel, nxi)
                terms += [_Term(f"S2_{i}", sig_t, sig_t, 1 - td), _Term(f"S2_{i}", sig_h, sig_h, -1.0)]
                terms += [_Term(f"R{i}", o, o, -(2 * k + 1) / hk) for k, o in enumerate(om2)]
                terms.append(_Term(f"X{i}", _stack_blocks(om1, b), _stack_blocks(om2, b), -1 / hk, True))
        terms.insert(0, _Term("P", Ex, Fx, 1.0, True))
        terms += _multiplier_terms(v, variables, b, nxi)
        lmis.append((terms, nxi))
    psd = [([_Term("P", np.eye(nz // b), np.eye(nz // b))], nz // b, True)]
    for name, vv in variables.items():
        if name.startswith("S") or name.startswith("R") or name.startswith("lam"):
            psd.append(([_Term(name, np.eye(vv.m1), np.eye(vv.m1))], vv.m1, False))
    if two:  # reciprocally convex combination: [[Rt, X], [X^T, Rt]] >= 0, Rt = diag((2k+1) R)
        for i, dy in enumerate(dys):
            my = dy // b
            m = (N + 1) * my
            terms = []
            for k in range(N + 1):
                for side in (0, 1):
                    sel = np.zeros((my, 2 * m))
                    sel[:, side * m + k * my: side * m + (k + 1) * my] = np.eye(my)
                    terms.append(_Term(f"R{i}", sel, sel, 2 * k + 1))
            s1 = np.hstack([np.eye(m), np.zeros((m, m))])
            s2 = np.hstack([np.zeros((m, m)), np.eye(m)])
            terms.append(_Term(f"X{i}", s1, s2, 1.0, True))
            psd.append((terms, 2 * m, False))
    trace = [n for n in variables if not n.startswith("X") and not n.startswith("lam")]
    return _Compiled(variables, lmis, psd, trace, fn.name)


def _multiplier_terms(vertex, variables, b, nxi):
    """S-procedure terms of a vertex (LKVertex docstring); declares lam_* variables (scalar x I_b)."""
    out = []
    for name, L, coef in vertex.multipliers:
        key = f"lam_{name}"
        if key not in variables:  # lambda times I_rows (rows = b in the Kronecker case)
            variables[key] = _Var(key, 1, 1, L.shape[0], True)
        Lx = _shift(L, nxi)
        out.append(_Term(key, Lx, Lx, coef))
    return out


def _stack_blocks(maps, b):
    """Stack maps (each dy x nxi, dy = my * b, ordered small-index-major) so that
    kron(X, I_b) acts on the stacked vector with X of size (len(maps) my)^2."""
    return np.vstack(maps)


def _scale_problem(problem: LKProblem, scale):
    """Congruence xi0 = D xi0_tilde (zeta0 = D_zeta zeta0_tilde): returns E, vertices in new coordinates."""
    if scale is None:
        return problem.E, problem.vertices
    d = np.kron(np.asarray(scale, dtype=float), np.ones(problem.block))
    D = np.diag(d)
    zeta_idx = np.argmax(np.abs(problem.E), axis=1)  # E is a selection
    dz_inv = np.diag(1.0 / d[zeta_idx])
    E = dz_inv @ problem.E @ D
    vertices = []
    for v in problem.vertices:
        chans = [ChannelTerms(None if c.s_sig is None else c.s_sig @ D, None if c.s_del is None else c.s_del @ D,
                              c.r_sig @ D, c.r_int @ D, c.tdot,
                              None if c.s_hdel is None else c.s_hdel @ D,
                              None if c.r_int2 is None else c.r_int2 @ D,
                              None if c.y_now is None else c.y_now @ D, c.T, c.rate_free, c.r_len,
                              tuple((m @ D, length) for m, length in c.r_extra)) for c in v.channels]
        mults = [(name, L @ D, coef) for name, L, coef in v.multipliers]
        vertices.append(LKVertex(dz_inv @ v.F @ D, chans, v.label, mults))
    return E, vertices


def compile_problem(problem: LKProblem, scale) -> _Compiled:
    """The LMIs of ``problem`` (and of its ``small`` companion, sharing the decision matrices) in the
    coordinates of the diagonal scaling ``scale`` (docs/theory.md §2.4)."""
    comp = _compile(problem, *_scale_problem(problem, scale))
    if problem.small is not None:
        sc = _compile(problem.small, *_scale_problem(problem.small, scale))
        for name, v in sc.variables.items():
            main = comp.variables.get(name)
            if main is None or (main.m1, main.m2, main.symmetric) != (v.m1, v.m2, v.symmetric):
                raise ConfigError("small", f"decision matrix {name} of the companion problem does not match")
        for terms, dim in sc.lmis:
            comp.lmis.append(([dc.replace(t, block=1) for t in terms], dim))
    return comp
