"""Numeric evaluation of compiled LMIs (the double-precision re-verification) and their assembly as a
conic program for Clarabel (docs/theory.md §2.4)."""

from __future__ import annotations

import math

import numpy as np

from .lmi_compile import _Compiled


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
