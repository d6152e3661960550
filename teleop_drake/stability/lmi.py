"""Generic delay-dependent Lyapunov-Krasovskii LMI engine (docs/theory.md §2 and §3).

A problem is a set of vertices, each giving zeta0' = F xi0 (zeta0 = E xi0, the base Lyapunov state)
and, per delay channel k (0 <= T_k(t) <= h_k, |T_k'| <= mu_k), linear maps of xi0: the signal
sigma_k under the S integrals and its delayed values, the derivative y_k' of the delayed quantity y_k
(the integrand of the R double integral) and the delay differences eta1 = y(t) - y(t - T),
eta2 = y(t - T) - y(t - h).  The functional is chosen by name (:func:`parse_functional`):

``jensen``
    V = zeta0' P zeta0 + sum_k int_{t-T}^t sigma' S sigma + sum_k int_{-h}^0 int_{t+a}^t y'' R y' with
    Jensen's bound int_{t-T}^t y'' R y' >= (1/h) eta1' R eta1 (docs/theory.md §2.1).
``bessel-legendre:N`` (``wirtinger`` = order 1)
    The P-state is augmented with Legendre moments of y over the delay window(s) and the double
    integral is bounded by the Bessel-Legendre inequality of order N (docs/theory.md §2.2).  For a
    constant delay (``constant=True``: T = h) one window [t - h, t]; for a time-varying delay two
    windows [t - T, t] and [t - h, t - T], S1 and S2 integrals, and the reciprocally convex
    combination (slack X) that removes the 1/alpha, 1/(1 - alpha) factors (docs/theory.md §2.3).

Every vertex quadratic form is multi-affine in (T, parameters) plus convex terms, so Phi < 0 at the
vertices (T_k in {0, h_k} for the time-varying two-window case) implies Phi < 0 on the polytope, for
parameters that vary arbitrarily in time (one common P, S, R, X).  Strict feasibility is posed as
margin maximisation: max t s.t. Phi_v <= -t I, P >= t I, S, R >= 0, RCC >= 0,
tr P + sum tr S + sum tr R <= 1, assembled directly for Clarabel (one back end).  A positive answer
is re-verified in double precision from the returned matrices before it is called certified
(:func:`verify`).  Solver failures give the verdict "numerically inconclusive", never an exception.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time

import numpy as np

from teleop_drake.errors import ConfigError

CERTIFIED = "certified"
NOT_FOUND = "no certificate found"
INCONCLUSIVE = "numerically inconclusive"
FUNCTIONAL_NAMES = ("jensen", "wirtinger", "bessel-legendre:N")
MAX_ORDER = 6


@dc.dataclass(frozen=True)
class Functional:
    """A Lyapunov-Krasovskii functional by name: ``kind`` "jensen" or "bessel-legendre", ``order`` N."""

    kind: str = "jensen"
    order: int = 0

    @property
    def name(self) -> str:
        """The name accepted by :func:`parse_functional`."""
        if self.kind == "jensen":
            return "jensen"
        return "wirtinger" if self.order == 1 else f"bessel-legendre:{self.order}"


def parse_functional(name) -> Functional:
    """``jensen``, ``wirtinger`` (= ``bessel-legendre:1``) or ``bessel-legendre:N``, N = 1..6
    (docs/theory.md §2); a :class:`Functional` passes through."""
    if isinstance(name, Functional):
        return name
    if not isinstance(name, str):
        raise ConfigError("functional", f"must be one of {', '.join(FUNCTIONAL_NAMES)}, got {name!r}")
    key = name.strip().lower()
    if key == "jensen":
        return Functional("jensen", 0)
    if key == "wirtinger":
        return Functional("bessel-legendre", 1)
    if key.startswith("bessel-legendre:"):
        tail = key.split(":", 1)[1]
        if tail.isdigit() and 1 <= int(tail) <= MAX_ORDER:
            return Functional("bessel-legendre", int(tail))
        raise ConfigError("functional", f"order N of bessel-legendre:N must be an integer 1..{MAX_ORDER}, got {tail!r}")
    raise ConfigError("functional", f"must be one of {', '.join(FUNCTIONAL_NAMES)}, got {name!r}")


def legendre_coefficients(N: int):
    """Shifted Legendre polynomials l_k(u) = P_k(2u - 1) on [0, 1], k = 0..N: matrices c, d with
    l_k' = sum_j c[k, j] l_j and u l_k' = sum_j d[k, j] l_j (exact, by Gauss quadrature)."""
    from numpy.polynomial import legendre as L

    x, w = L.leggauss(N + 3)
    u, w = 0.5 * (x + 1), 0.5 * w
    c = np.zeros((N + 1, N + 1))
    d = np.zeros((N + 1, N + 1))
    for k in range(N + 1):
        ck = np.zeros(k + 1)
        ck[k] = 1.0
        dk = 2.0 * L.legval(2 * u - 1, L.legder(ck))  # d/du P_k(2u - 1)
        for j in range(N + 1):
            cj = np.zeros(j + 1)
            cj[j] = 1.0
            lj = L.legval(2 * u - 1, cj)
            c[k, j] = (2 * j + 1) * np.sum(w * dk * lj)
            d[k, j] = (2 * j + 1) * np.sum(w * u * dk * lj)
    c[np.abs(c) < 1e-12] = 0.0
    d[np.abs(d) < 1e-12] = 0.0
    return c, d


@dc.dataclass
class ChannelTerms:
    """One delay channel's maps at a vertex (rows act on xi0) and the delay T, rate T' there.

    ``s_sig``, ``s_del``, ``s_hdel``: sigma(t), sigma(t - T), sigma(t - h); ``r_sig``: y'(t);
    ``r_int``: eta1 = y(t) - y(t - T); ``r_int2``: eta2 = y(t - T) - y(t - h); ``y_now``: y(t) when it
    is part of the state (anchored moments, docs/theory.md §2.2), else None.  ``s_hdel``, ``r_int2``
    and ``T`` are needed by the time-varying Bessel-Legendre functionals only.
    """

    s_sig: np.ndarray
    s_del: np.ndarray
    r_sig: np.ndarray
    r_int: np.ndarray
    tdot: float
    s_hdel: np.ndarray | None = None
    r_int2: np.ndarray | None = None
    y_now: np.ndarray | None = None
    T: float | None = None


@dc.dataclass
class LKVertex:
    """One vertex of the parameter polytope: zeta0' = F xi0 and the channel terms.

    ``multipliers``: S-procedure terms (name, L, coef) adding lambda_name * coef * (L xi0)^T (L xi0)
    to Phi, lambda_name >= 0 a scalar (times I_block) decision variable shared by all vertices
    (norm-bounded uncertainty, docs/theory.md §5).
    """

    F: np.ndarray
    channels: list
    label: str = ""
    multipliers: list = dc.field(default_factory=list)


@dc.dataclass
class LKProblem:
    """A Lyapunov-Krasovskii feasibility problem (docs/theory.md §2).

    ``E`` selects zeta0 from xi0; ``h``: delay bound per channel; ``block``: if > 1, every decision
    matrix is P_small (x) I_block (the Kronecker structure of docs/theory.md §3, state blocks of size
    ``block``); ``scalings``: candidate diagonal congruence scalings of xi0 (vectors of length
    dim xi0 / block), tried in order until one verifies; ``functional``: a name or
    :class:`Functional`; ``constant``: the delays are constant, T_k = h_k (one window);
    ``joint_pattern`` k > 1 (with block = 1, state blocks of k joints): every decision matrix is restricted
    to the entries (a, c) with a = c mod k, i.e. invariant under the per-joint sign change
    I (x) diag(1, -1) (the common reflection of docs/theory.md §3.1, which lets half the vertices go);
    ``small``: a companion problem with block = 1 whose vertex LMIs use the same decision matrices
    unexpanded (P_small instead of P_small (x) I_block): the per-joint LMIs into which a vertex with
    diagonal parameters decouples in the Kronecker case (docs/theory.md §3), solved together with these.
    """

    E: np.ndarray
    vertices: list
    h: list
    block: int = 1
    scalings: list = dc.field(default_factory=lambda: [None])
    name: str = ""
    functional: object = "jensen"
    constant: bool = False
    joint_pattern: int = 0
    small: "LKProblem | None" = None
    alpha: float = 0.0  # decay rate of the exponentially weighted Jensen functional (docs/theory.md §8)

    def __post_init__(self):
        self.functional = parse_functional(self.functional)
        if not (math.isfinite(self.alpha) and self.alpha >= 0):
            raise ConfigError("alpha", f"must be a finite number >= 0, got {self.alpha!r}")
        if self.alpha > 0 and self.functional.kind != "jensen":
            raise ConfigError("alpha", "the exponentially weighted functional is implemented for jensen only")
        if self.joint_pattern > 1 and self.block != 1:
            raise ConfigError("joint_pattern", "the reflection-invariant structure needs block = 1")
        for k, hk in enumerate(self.h):
            if not (math.isfinite(hk) and hk > 0):
                raise ConfigError(f"h[{k}]", f"delay bound must be positive and finite, got {hk!r}")
        two_windows = self.functional.kind != "jensen" and not self.constant
        for v in self.vertices:
            if v.F.shape != self.E.shape:
                raise ConfigError("F", f"shape {v.F.shape} does not match E {self.E.shape}")
            if len(v.channels) != len(self.h):
                raise ConfigError("channels", f"{len(v.channels)} channel terms for {len(self.h)} channels")
            for c, hk in zip(v.channels, self.h):
                if not (-1 < c.tdot < 1):
                    raise ConfigError("mu", f"delay rate must lie in (-1, 1), got {c.tdot!r}")
                if self.constant and c.tdot != 0:
                    raise ConfigError("mu", "a constant-delay problem has T' = 0 at every vertex")
                if two_windows and (c.s_hdel is None or c.r_int2 is None or c.T is None):
                    raise ConfigError("functional", f"{self.functional.name} for a time-varying delay needs "
                                      "sigma(t - h), eta2 and T at each vertex")
                if two_windows and not (0 <= c.T <= hk):
                    raise ConfigError("T", f"vertex delay must lie in [0, h], got {c.T!r}")


@dc.dataclass
class LKResult:
    """Outcome of :func:`solve_lk`: verdict, margin t*, double-precision re-verification figures."""

    verdict: str
    margin: float = float("nan")
    max_rel_eig: float = float("nan")
    cond_P: float = float("nan")
    status: str = ""
    scaling: int = -1
    seconds: float = 0.0
    n_lmis: int = 0
    detail: str = ""
    P: np.ndarray | None = None
    functional: str = "jensen"
    size: int = 0
    scale: np.ndarray | None = None
    values: dict | None = None
    block: int = 1  # the problem's Kronecker block (1: full decision matrices)
    solver: str = "clarabel"  # the interior-point code whose answer this is (docs/theory.md §2.4)
    cross: dict | None = None  # both solvers' figures when cross-checked (:func:`.solvers.cross_check`)

    @property
    def certified(self) -> bool:
        """True iff the verdict is ``certified`` (re-verified in double precision)."""
        return self.verdict == CERTIFIED

    def as_dict(self) -> dict:
        """JSON-ready dictionary of the result."""
        return {"verdict": self.verdict, "margin": self.margin, "max_rel_eig": self.max_rel_eig,
                "cond_P": self.cond_P, "status": self.status, "scaling": self.scaling,
                "seconds": self.seconds, "n_lmis": self.n_lmis, "lmi_size": self.size,
                "functional": self.functional, "detail": self.detail, "solver": self.solver,
                "solvers": self.cross}


# ---------------------------------------------------------------------------------------------
# compiled form: decision variables and LMIs as lists of terms
# ---------------------------------------------------------------------------------------------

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
                my = c.s_sig.shape[0] // b
                if f"S{k}" not in variables:
                    var(f"S{k}", my)
                    var(f"R{k}", c.r_sig.shape[0] // b)
                w = math.exp(-2 * al * hk)
                terms += [_Term(f"S{k}", c.s_sig, c.s_sig), _Term(f"S{k}", c.s_del, c.s_del, -(1 - c.tdot) * w),
                          _Term(f"R{k}", c.r_sig, c.r_sig, hk), _Term(f"R{k}", c.r_int, c.r_int, -w / hk)]
            terms += _multiplier_terms(v, variables, b, nxi0)
            lmis.append((terms, nxi0))
        psd = [([_Term(n, np.eye(variables[n].m1), np.eye(variables[n].m1))], variables[n].m1, n == "P")
               for n in variables]
        return _Compiled(variables, lmis, psd, [n for n in variables if not n.startswith("lam")], fn.name)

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


# ---------------------------------------------------------------------------------------------
# numeric evaluation (re-verification) and direct Clarabel assembly
# ---------------------------------------------------------------------------------------------

def _term_block(term, variables, psd_small):
    """Block size used by a term: small PSD constraints act on unexpanded variables."""
    if psd_small:
        return 1
    return variables[term.var].block if term.block is None else term.block


def _eval_terms(terms, values, variables, psd_small=False):
    """Dense value of sum(terms) for numeric variable values (double precision)."""
    out = None
    kron = {}
    for t in terms:
        V = values[t.var]
        b = _term_block(t, variables, psd_small)
        if b == 1:
            K = V
        else:
            if (t.var, b) not in kron:
                kron[(t.var, b)] = np.kron(V, np.eye(b))
            K = kron[(t.var, b)]
        M = t.coef * (t.L.T @ K @ t.R)
        M = M + M.T if t.he else 0.5 * (M + M.T)
        out = M if out is None else out + M
    return out


_SVEC_IDX: dict = {}


def _svec_index(m):
    if m not in _SVEC_IDX:
        iu = np.triu_indices(m)
        order = np.lexsort((iu[0], iu[1]))  # column-major upper triangle: Clarabel's PSD-triangle order
        rows, cols = iu[0][order], iu[1][order]
        _SVEC_IDX[m] = (rows, cols, np.where(rows == cols, 1.0, math.sqrt(2.0)))
    return _SVEC_IDX[m]


def _svec(M):
    """Clarabel's PSD-triangle vector of a symmetric matrix: upper triangle by columns, off-diagonals x sqrt 2."""
    rows, cols, w = _svec_index(M.shape[0])
    return M[rows, cols] * w


def _term_columns(term, var, b, dim):
    """svec of the term's contribution for each basis element of its variable: (svec dim, var.size)."""
    L3 = term.L.reshape(var.m1, b, dim)
    R3 = term.R.reshape(var.m2, b, dim)
    T = np.einsum("aix,ciy->acxy", L3, R3)
    basis = var.basis()
    cols = np.empty((len(basis), dim, dim))
    for j, (a, c) in enumerate(basis):
        M = T[a, c] if (not var.symmetric or a == c) else T[a, c] + T[c, a]
        cols[j] = M
    if term.he:
        cols = cols + cols.transpose(0, 2, 1)
    else:
        cols = 0.5 * (cols + cols.transpose(0, 2, 1))
    rows, cidx, w = _svec_index(dim)
    return term.coef * (cols[:, rows, cidx] * w).T


def assemble_margin(comp: _Compiled):
    """The margin problem of docs/theory.md §2.4 as s = b - A x in a product of cones: returns
    (A csc, b, cones, nvar, index of t), cones a list of ("nn", k) and ("psd", dim) (PSD blocks as
    Clarabel's svec: upper triangle by columns, off-diagonals x sqrt 2); the objective is max t."""
    import scipy.sparse as sp

    off = 0
    for v in comp.variables.values():
        v.offset = off
        off += v.size
    nvar = off + 1
    it = nvar - 1
    blocks, cones, bvec = [], [], []
    # trace normalisation: 1 - sum of traces >= 0
    row = np.zeros(nvar)
    for name in comp.trace:
        v = comp.variables[name]
        for j, (a, c) in enumerate(v.basis()):
            if a == c:
                row[v.offset + j] = v.block  # trace of V (x) I_block
    blocks.append(sp.csr_matrix(row[None, :]))
    bvec.append(np.array([comp.trace_rhs]))
    cones.append(("nn", 1))
    for name, lo, hi in comp.bounds:  # lo <= x <= hi for scalar variables: x - lo >= 0, hi - x >= 0
        j = comp.variables[name].offset
        rows = np.zeros((2, nvar))
        rows[0, j], rows[1, j] = -1.0, 1.0
        blocks.append(sp.csr_matrix(rows))
        bvec.append(np.array([-lo, hi]))
        cones.append(("nn", 2))

    def assemble(terms, dim, psd_small):
        nsv = dim * (dim + 1) // 2
        A = np.zeros((nsv, nvar))
        for t in terms:
            v = comp.variables[t.var]
            b = _term_block(t, comp.variables, psd_small)
            A[:, v.offset:v.offset + v.size] += _term_columns(t, v, b, dim)
        return A

    for terms, dim, margin in comp.psd:
        A = -assemble(terms, dim, True)
        if margin:
            A[:, it] = _svec(np.eye(dim))
        blocks.append(sp.csr_matrix(A))
        bvec.append(np.zeros(A.shape[0]))
        cones.append(("psd", dim) if dim > 1 else ("nn", 1))
    for terms, dim in comp.lmis:
        A = assemble(terms, dim, False)
        A[:, it] = _svec(np.eye(dim))
        blocks.append(sp.csr_matrix(A))
        bvec.append(np.zeros(A.shape[0]))
        cones.append(("psd", dim))
    return sp.vstack(blocks).tocsc(), np.concatenate(bvec), cones, nvar, it


def _solve_direct(comp: _Compiled, solver_opts):
    """The margin problem (:func:`assemble_margin`) solved by Clarabel; returns (status, (t, values) or None)."""
    import clarabel
    import scipy.sparse as sp

    A, b, cone_spec, nvar, it = assemble_margin(comp)
    cones = [clarabel.NonnegativeConeT(k) if kind == "nn" else clarabel.PSDTriangleConeT(k) for kind, k in cone_spec]
    q = np.zeros(nvar)
    q[it] = -1.0
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in solver_opts.items():  # e.g. max_iter, tol_gap_rel, equilibrate_enable
        setattr(settings, key, value)
    solver = clarabel.DefaultSolver(sp.csc_matrix((nvar, nvar)), q, A, b, cones, settings)
    sol = solver.solve()
    status = str(sol.status).split(".")[-1]
    status = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate"}.get(status, status)
    x = np.asarray(sol.x)
    if not np.all(np.isfinite(x)) or status not in ("optimal", "optimal_inaccurate"):
        return status, None
    return status, (float(x[it]), {name: v.unpack(x) for name, v in comp.variables.items()})


def _psd(x):
    x = 0.5 * (x + x.T)
    w, v = np.linalg.eigh(x)
    return (v * np.maximum(w, 0.0)) @ v.T


def verify(comp: _Compiled, values: dict, tol: float = 1e-11, cond_max: float = 1e12):
    """Double-precision re-verification of a solver answer (docs/theory.md §2.4).

    S and R are projected onto the PSD cone, P symmetrised; each reciprocally-convex slack X is
    shrunk (X -> s X, s <= 1) until [[Rt, sX], [sX^T, Rt]] is PSD in double precision, which keeps the
    bound it stands for valid; then every vertex Phi is evaluated densely.
    Returns (ok, worst max-eigenvalue/norm ratio, cond(P)).
    """
    vals = {}
    for name, V in values.items():
        if name == "P":
            vals[name] = 0.5 * (V + V.T)
        elif name.startswith("S") or name.startswith("R") or name.startswith("lam"):
            vals[name] = _psd(V)
        else:
            vals[name] = np.array(V, dtype=float)
    for terms, dim, margin in comp.psd:
        xs = [t.var for t in terms if t.var.startswith("X")]
        if not xs:
            continue
        name = xs[0]
        for _ in range(60):
            M = _eval_terms(terms, vals, comp.variables, psd_small=True)
            ev = np.linalg.eigvalsh(M)
            if ev[0] >= 0:
                break
            vals[name] = vals[name] * (1 - max(1e-9, -ev[0] / max(ev[-1], 1e-300)))
        else:
            vals[name] = 0.0 * vals[name]
    ev_p = np.linalg.eigvalsh(vals["P"])
    cond = float(ev_p[-1] / ev_p[0]) if ev_p[0] > 0 else float("inf")
    worst = -float("inf")
    for terms, dim in comp.lmis:
        phi = _eval_terms(terms, vals, comp.variables)
        norm = np.linalg.norm(phi, 2)
        worst = max(worst, float(np.linalg.eigvalsh(phi)[-1] / norm) if norm > 0 else 0.0)
    ok = bool(ev_p[0] > 0 and cond < cond_max and worst < -tol)
    return ok, worst, cond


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
        chans = [ChannelTerms(c.s_sig @ D, c.s_del @ D, c.r_sig @ D, c.r_int @ D, c.tdot,
                              None if c.s_hdel is None else c.s_hdel @ D,
                              None if c.r_int2 is None else c.r_int2 @ D,
                              None if c.y_now is None else c.y_now @ D, c.T) for c in v.channels]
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


def solve_lk(problem: LKProblem, tol: float = 1e-11, solver_opts: dict | None = None,
             t_floor: float = 1e-9, solver: str = "clarabel") -> LKResult:
    """See :func:`_solve_lk`; runs with single-threaded BLAS (the matrices are small).  ``solver``:
    "clarabel" (default) or "cvxopt" (:mod:`.solvers`); "both" runs :func:`.solvers.cross_check`."""
    from ._blas import single_thread_blas

    if solver == "both":
        from .solvers import cross_check

        with single_thread_blas():
            return cross_check(problem, tol=tol)[0]
    with single_thread_blas():
        return _solve_lk(problem, tol, solver_opts, t_floor, solver)


def _solve_lk(problem: LKProblem, tol: float = 1e-11, solver_opts: dict | None = None,
              t_floor: float = 1e-9, solver: str = "clarabel") -> LKResult:
    """Margin maximisation + double-precision re-verification over the problem's scalings
    (docs/theory.md §2.4).

    Verdict ``certified`` iff some scaling yields t* > 0 whose matrices pass :func:`verify`;
    ``no certificate found`` if the solver reports an optimal t* <= ``t_floor`` (zero within the
    solver's accuracy, under the trace normalisation); otherwise ``numerically inconclusive``
    (solver errors, or positive t* that fails re-verification).  A second pass without Clarabel's
    equilibration follows the scalings (it helps on numerical errors).  ``solver="cvxopt"``: the same
    problem by CVXOPT (:func:`.solvers.solve_cvxopt`), over the scalings; the result names its solver.
    """
    from .solvers import SOLVERS, solve_cvxopt

    if solver not in SOLVERS:
        raise ConfigError("solver", f"must be one of {', '.join(SOLVERS)} or both, got {solver!r}")
    start = time.perf_counter()
    opts = {"max_iter": 400} if solver == "clarabel" else {}
    opts.update(solver_opts or {})
    statuses = []
    best_bad = None
    fname = problem.functional.name
    attempts = [(k, s, opts) for k, s in enumerate(problem.scalings)]
    if solver == "clarabel":
        attempts += [(k, s, {**opts, "equilibrate_enable": False}) for k, s in enumerate(problem.scalings)]
    backend = _solve_direct if solver == "clarabel" else solve_cvxopt
    size = 0
    n_lmis = 0
    for k, scale, run_opts in attempts:
        comp = compile_problem(problem, scale)
        size = comp.lmis[0][1]
        n_lmis = len(comp.lmis)
        try:
            status, sol = backend(comp, run_opts)
        except Exception as exc:  # solver failure: a verdict, never a traceback
            statuses.append(f"scaling {k}: solver error {type(exc).__name__}: {str(exc)[:120]}")
            continue
        statuses.append(f"scaling {k}{'' if run_opts is opts else ' (no equilibration)'}: {status}")
        if sol is None:
            continue
        t_star, values = sol
        if status == "optimal" and t_star <= t_floor:
            return LKResult(NOT_FOUND, margin=t_star, status="; ".join(statuses), scaling=k,
                            seconds=time.perf_counter() - start, n_lmis=n_lmis,
                            detail=f"optimal margin t* = {t_star:.3g} <= {t_floor:g} (solver accuracy)",
                            functional=fname, size=size, solver=solver)
        if t_star > 0:
            ok, worst, cond = verify(comp, values, tol=tol)
            if ok:
                return LKResult(CERTIFIED, margin=t_star, max_rel_eig=worst, cond_P=cond,
                                status="; ".join(statuses), scaling=k,
                                seconds=time.perf_counter() - start, n_lmis=n_lmis,
                                detail="re-verified in double precision", P=values["P"],
                                functional=fname, size=size, values=values,
                                scale=None if scale is None else np.asarray(scale, dtype=float),
                                block=problem.block, solver=solver)
            best_bad = (t_star, worst, cond)
    res = LKResult(INCONCLUSIVE, status="; ".join(statuses), seconds=time.perf_counter() - start,
                   n_lmis=len(problem.vertices), functional=fname, size=size, solver=solver)
    if best_bad is not None:
        res.margin, res.max_rel_eig, res.cond_P = best_bad
        res.detail = "solver margin > 0 but the double-precision re-verification failed"
    else:
        res.detail = "no scaling gave a usable solver answer"
    return res


def bisect_h(make_problem, guess: float, rel_tol: float = 0.01, h_min: float = 1e-4, max_solves: int = 40,
             **kw):
    """Largest certified value of a scalar delay parameter by bisection (docs/theory.md §2.4).

    ``make_problem(h)`` builds the LKProblem for that value.  Starting from ``guess`` the bracket is
    grown (x2) or shrunk (/4, down to ``h_min``) until it holds a certified and a failed value, then
    bisected to relative width ``rel_tol``.  Returns (h_certified or 0.0, result there or None, solves).
    """
    if not (math.isfinite(guess) and guess > 0):
        raise ConfigError("h", f"initial guess must be positive, got {guess!r}")
    solves = 0

    def run(h):
        nonlocal solves
        solves += 1
        return solve_lk(make_problem(h), **kw)

    res = run(guess)
    if res.certified:
        lo, lo_res, hi = guess, res, None
        while solves < max_solves:
            cand = 2 * lo
            r = run(cand)
            if r.certified:
                lo, lo_res = cand, r
            else:
                hi = cand
                break
        if hi is None:
            return lo, lo_res, solves
    else:
        hi, lo, lo_res = guess, None, None
        while solves < max_solves:
            cand = hi / 4
            if cand < h_min:
                return 0.0, None, solves
            r = run(cand)
            if r.certified:
                lo, lo_res = cand, r
                break
            hi = cand
        if lo is None:
            return 0.0, None, solves
    while hi / lo - 1 > rel_tol and solves < max_solves:
        mid = math.sqrt(lo * hi) if hi / lo > 1.5 else 0.5 * (lo + hi)
        r = run(mid)
        if r.certified:
            lo, lo_res = mid, r
        else:
            hi = mid
    return lo, lo_res, solves


def textbook_problem(A, Ad, h: float, mu: float = 0.0, functional="jensen", constant: bool | None = None) -> LKProblem:
    """x' = A x + Ad x(t - T), 0 <= T <= h, |T'| <= mu (docs/theory.md §6), with the named functional.

    ``constant`` (default: mu == 0 for the Bessel-Legendre functionals) certifies the constant delay
    T = h with one window; otherwise T(t) ranges over [0, h] with two windows (vertices T in {0, h}).
    xi0 = [x, x(t - T)] (+ x(t - h) for two windows); sigma = y = x, anchored moments.
    """
    A = np.asarray(A, dtype=float)
    Ad = np.asarray(Ad, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ConfigError("A", f"must be square, got shape {A.shape}")
    if Ad.shape != A.shape:
        raise ConfigError("Ad", f"must have the shape of A {A.shape}, got {Ad.shape}")
    if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
        raise ConfigError("h", f"must be positive, got {h!r}")
    if not (isinstance(mu, (int, float)) and 0 <= mu < 1):
        raise ConfigError("mu", f"must lie in [0, 1), got {mu!r}")
    fn = parse_functional(functional)
    if constant is None:
        constant = fn.kind != "jensen" and mu == 0
    if constant and mu != 0:
        raise ConfigError("mu", "a constant delay has mu = 0")
    two = fn.kind != "jensen" and not constant
    n = A.shape[0]
    eye = np.eye(n)
    blocks = 3 if two else 2

    def sel(j):
        s = np.zeros((n, blocks * n))
        s[:, j * n:(j + 1) * n] = eye
        return s

    x, xd = sel(0), sel(1)
    E = x
    F = A @ x + Ad @ xd
    rates = [0.0] if mu == 0 else [-mu, mu]
    Ts = [0.0, float(h)] if two else [None]
    vertices = []
    for r in rates:
        for T in Ts:
            ch = ChannelTerms(x, xd, F, x - xd, r, s_hdel=sel(2) if two else None,
                              r_int2=(xd - sel(2)) if two else None, y_now=x, T=T)
            vertices.append(LKVertex(F, [ch], f"T'={r:g}" + ("" if T is None else f", T={T:g}")))
    return LKProblem(E=E, vertices=vertices, h=[float(h)], name="textbook", functional=fn,
                     constant=bool(constant))


def gain_step(problem: LKProblem, scale, values: dict, gain_maps: list, bounds: list,
              solver_opts: dict | None = None):
    """The gain half of an alternating (P-K) iteration (docs/theory.md §7): with P fixed at the value of
    a previous certificate, the Jensen LMIs are affine in the gains, F(g) = F_const + sum_k g_k F_k, so
    max t over (g, S, R, multipliers) s.t. Phi_v(g) <= -t I, tr S + tr R <= 1 - tr P, g in its box, is
    an SDP.  ``gain_maps``: per vertex (F_const, [F_k]) in the problem's original coordinates;
    ``bounds``: (lo, hi) per gain.  Returns (t, gains) or (None, None).  The previous certificate's
    (S, R, multipliers, gains) is feasible here, so t does not decrease."""
    from ._blas import single_thread_blas

    if problem.functional.kind != "jensen":
        raise ConfigError("functional", "the alternating gain step is implemented for the Jensen functional")
    if problem.small is not None:
        raise ConfigError("small", "the gain step takes a problem without a decoupled companion (split_diagonal=False)")
    E, vertices = _scale_problem(problem, scale)
    d = None if scale is None else np.kron(np.asarray(scale, dtype=float), np.ones(problem.block))
    comp = _compile(problem, E, vertices)
    P = np.kron(values["P"], np.eye(problem.block)) if problem.block > 1 else values["P"]
    nz = P.shape[0]
    PE = P @ E
    comp.variables.pop("P")
    comp.variables["one"] = _Var("one", 1, 1, nz, True)
    ng = len(bounds)
    for k in range(ng):
        comp.variables[f"g{k}"] = _Var(f"g{k}", 1, 1, nz, True)
    zeta_idx = np.argmax(np.abs(problem.E), axis=1)
    D = None if d is None else np.diag(d)
    dz_inv = None if d is None else np.diag(1.0 / d[zeta_idx])

    def tr(Fm):
        return Fm if d is None else dz_inv @ Fm @ D

    new_lmis = []
    for (terms, dim), (F_const, F_ks) in zip(comp.lmis, gain_maps):
        rest = [t for t in terms if t.var != "P"]
        gterms = [_Term("one", PE, tr(F_const), 1.0, True)]
        gterms += [_Term(f"g{k}", PE, tr(Fk), 1.0, True) for k, Fk in enumerate(F_ks)]
        new_lmis.append((gterms + rest, dim))
    comp.lmis = new_lmis
    comp.psd = [c for c in comp.psd if c[0][0].var != "P"]
    comp.trace = [n for n in comp.trace if n != "P"]
    comp.trace_rhs = max(1.0 - float(np.trace(values["P"])), 1e-6)
    comp.bounds = [("one", 1.0, 1.0)] + [(f"g{k}", lo, hi) for k, (lo, hi) in enumerate(bounds)]
    opts = {"max_iter": 400}
    opts.update(solver_opts or {})
    with single_thread_blas():
        status, sol = _solve_direct(comp, opts)
    if sol is None:
        return None, None
    t, vals = sol
    return t, [float(vals[f"g{k}"][0, 0]) for k in range(ng)]
