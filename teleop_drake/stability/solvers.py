"""Interior-point back ends of the LMI engine and their cross-check (docs/theory.md §2.4).

The margin problem (:func:`.lmi.assemble_margin`: max t s.t. s = b - A x in nonnegative and PSD cones)
is solved by Clarabel (:func:`.lmi._solve_direct`) or by CVXOPT's ``solvers.sdp``
(:func:`solve_cvxopt`), two independent interior-point codes.  Whichever answers, the returned matrices
are re-verified in double precision (:func:`.lmi.verify`) before a verdict says "certified": a solver's
"optimal" is never taken on trust.  :func:`.lmi.cross_check` runs both on one problem and keeps both
figures; the verdict's margin is the larger re-verified one, named by its solver.
"""

from __future__ import annotations

import numpy as np

from .conic import _svec_index, assemble_margin

SOLVERS = ("clarabel", "cvxopt")
SOLVER_CHOICES = SOLVERS + ("both",)


def _smat(v: np.ndarray, dim: int) -> np.ndarray:
    """Inverse of Clarabel's svec (upper triangle by columns, off-diagonals x sqrt 2)."""
    rows, cols, w = _svec_index(dim)
    M = np.zeros((dim, dim))
    M[rows, cols] = v / w
    M[cols, rows] = v / w
    return M


def _svec_to_vec_map(dim: int):
    """Sparse (dim^2 x svec) map taking an svec to the column-major full vec of its matrix."""
    rows, cols, w = _svec_index(dim)
    r, c, val = [], [], []
    for k, (i, j, wk) in enumerate(zip(rows, cols, w)):
        r.append(i + j * dim)
        c.append(k)
        val.append(1.0 / wk)
        if i != j:
            r.append(j + i * dim)
            c.append(k)
            val.append(1.0 / wk)
    return r, c, val


def solve_cone_cvxopt(A, b, cones, c, solver_opts: dict | None = None):
    """min c^T x s.t. s = b - A x in the product of ``cones`` (("nn", k) and ("psd", dim) in Clarabel's svec
    order, :func:`.lmi.assemble_margin`) by CVXOPT's primal-dual interior-point SDP solver.  Returns (status,
    x or None); status "optimal", "optimal_inaccurate" (CVXOPT's "unknown": its last iterate) or CVXOPT's word."""
    import cvxopt
    import scipy.sparse as sp

    A = sp.csr_matrix(A)
    nvar = A.shape[1]
    lin_rows, lin_b, psd_blocks = [], [], []
    row = 0
    for kind, k in cones:
        size = k if kind == "nn" else k * (k + 1) // 2
        if kind == "nn":
            lin_rows.append(A[row:row + size])
            lin_b.append(b[row:row + size])
        else:
            psd_blocks.append((k, A[row:row + size], b[row:row + size]))
        row += size

    def to_sp(M):
        M = sp.coo_matrix(M)
        return cvxopt.spmatrix(M.data.tolist(), M.row.tolist(), M.col.tolist(), M.shape)

    Gl = sp.vstack(lin_rows) if lin_rows else sp.csr_matrix((0, nvar))
    hl = np.concatenate(lin_b) if lin_b else np.zeros(0)
    Gs, hs = [], []
    for dim, Ab, bb in psd_blocks:
        r, cc, val = _svec_to_vec_map(dim)
        T = sp.csr_matrix((val, (r, cc)), shape=(dim * dim, dim * (dim + 1) // 2))
        Gs.append(to_sp(T @ Ab))
        hs.append(cvxopt.matrix(_smat(bb, dim)))
    opts = {"show_progress": False, "maxiters": 200, "abstol": 1e-9, "reltol": 1e-8, "feastol": 1e-9}
    opts.update(solver_opts or {})
    old = dict(cvxopt.solvers.options)
    try:
        cvxopt.solvers.options.clear()
        cvxopt.solvers.options.update(opts)
        sol = cvxopt.solvers.sdp(cvxopt.matrix(np.asarray(c, dtype=float)), Gl=to_sp(Gl), hl=cvxopt.matrix(hl),
                                 Gs=Gs, hs=hs)
    finally:
        cvxopt.solvers.options.clear()
        cvxopt.solvers.options.update(old)
    status = str(sol.get("status", "unknown"))
    if sol.get("x") is None:
        return status, None
    x = np.array(sol["x"]).ravel()
    if not np.all(np.isfinite(x)):
        return status, None
    # CVXOPT returns its last iterate with status "unknown" when it stops early: usable, re-verified anyway
    word = "optimal" if status == "optimal" else "optimal_inaccurate" if status == "unknown" else status
    return word, x


def solve_cvxopt(comp, solver_opts: dict | None = None):
    """The margin problem of ``comp`` by CVXOPT's primal-dual interior-point SDP solver
    (docs/theory.md §2.4).  Same contract as :func:`.lmi._solve_direct`: (status, (t, values) or None),
    status "optimal" or CVXOPT's own word."""
    A, b, cones, nvar, it = assemble_margin(comp)
    c = np.zeros(nvar)
    c[it] = -1.0
    status, x = solve_cone_cvxopt(A, b, cones, c, solver_opts)
    if x is None:
        return status, None
    return status, (float(x[it]), {name: v.unpack(x) for name, v in comp.variables.items()})


def relative_gap(figures: dict) -> float:
    """|t_clarabel - t_cvxopt| / max of the two, when both certified, else nan."""
    m = [f["margin"] for f in figures.values() if f["verdict"] == "certified"]
    if len(m) != 2 or max(m) <= 0:
        return float("nan")
    return abs(m[0] - m[1]) / max(m)
