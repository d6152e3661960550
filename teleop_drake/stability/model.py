"""Linear closed-loop models of the teleoperator used by the three judges.

* :func:`full_dde` -- the delayed loop (38)-(39) in the paper's coordinates x = [q_l, z_l, p_l],
  y = [q_r, z_r, p_r] (z = integral of e), linearised at rest with constant inverse inertias; it has
  the structural zero root of docs/errata.md §6.
* :func:`reduced_system` -- docs/theory.md §1: w = [d, s_l, s_r, p_l, p_r], delay integrals
  eta_l, eta_r, delayed velocities v_l, v_r, written as zeta_dot = F xi (zeta = [w, eta], xi = [zeta, v]).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from teleop_drake.errors import ConfigError

SIDE_FIELDS = ("position", "damping", "coupling", "integral")


def _gain_value(value, field: str):
    """A gain entry: a finite number (scalar times I) or a 1-d sequence of finite numbers (diagonal); a
    diagonal with equal entries is stored as the scalar."""
    try:
        arr = None if isinstance(value, (str, bytes, bool)) else np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim > 1 or arr.size == 0:
        raise ConfigError(field, f"must be a finite number or a list of per-joint numbers, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(field, f"must be a finite number, got {value!r}")
    if arr.ndim == 0:
        return float(arr)
    if np.all(arr == arr[0]):
        return float(arr[0])
    return tuple(float(x) for x in arr)


@dc.dataclass(frozen=True)
class LoopGains:
    """IDA-PBC gains of both sides: local (f21, f22, f23, f24), remote (f55..f58).

    Each entry is a scalar (times identity) or a tuple of n per-joint values (a diagonal matrix,
    docs/theory.md §3.1); all diagonal entries have the same length n.
    """

    local: tuple
    remote: tuple

    def __post_init__(self):
        lengths = set()
        for side in ("local", "remote"):
            values = getattr(self, side)
            if isinstance(values, (str, bytes)) or not hasattr(values, "__len__") or len(values) != 4:
                got = len(values) if hasattr(values, "__len__") else values
                raise ConfigError(f"gains.{side}", f"needs 4 gains (position, damping, coupling, integral), got {got!r}")
            out = []
            for name, value in zip(SIDE_FIELDS, values):
                v = _gain_value(value, f"gains.{side}.{name}")
                if isinstance(v, tuple):
                    lengths.add(len(v))
                out.append(v)
            if np.any(np.asarray(out[3]) == 0):
                raise ConfigError(f"gains.{side}.integral", "must be nonzero (reduced coordinates, docs/theory.md §1)")
            object.__setattr__(self, side, tuple(out))
        if len(lengths) > 1:
            raise ConfigError("gains", f"per-joint gains must all have the same length, got {sorted(lengths)}")

    @classmethod
    def symmetric(cls, f21, f22, f23, f24) -> "LoopGains":
        """The same four gains on both sides (as in Table II)."""
        return cls((f21, f22, f23, f24), (f21, f22, f23, f24))

    @property
    def is_scalar(self) -> bool:
        """True iff every gain is a scalar times identity (the Kronecker case of docs/theory.md §3)."""
        return all(not isinstance(v, tuple) for v in self.local + self.remote)

    @property
    def n_joints(self):
        """Length of the per-joint (diagonal) gains, or None if every gain is scalar."""
        for v in self.local + self.remote:
            if isinstance(v, tuple):
                return len(v)
        return None

    def diagonal(self, side: str, k: int, n: int) -> np.ndarray:
        """Per-joint values (length n) of gain ``k`` (0..3) of ``side`` ("local" or "remote")."""
        v = getattr(self, side)[k]
        if isinstance(v, tuple):
            if len(v) != n:
                raise ConfigError(f"gains.{side}.{SIDE_FIELDS[k]}", f"has {len(v)} per-joint values for n = {n} joints")
            return np.array(v)
        return np.full(n, v)

    def matrix(self, side: str, k: int, n: int) -> np.ndarray:
        """Gain ``k`` of ``side`` as an n x n (diagonal) matrix."""
        return np.diag(self.diagonal(side, k, n))

    def joint(self, j: int) -> "LoopGains":
        """The scalar gains of joint ``j`` (the j-th diagonal entries)."""
        pick = [v[j] if isinstance(v, tuple) else v for v in self.local + self.remote]
        return LoopGains(tuple(pick[:4]), tuple(pick[4:]))

    def vector(self, n: int = 1) -> np.ndarray:
        """All gains as one vector: local f21..f24 then remote f55..f58, each of n per-joint values
        (gain-major: [f21_1..f21_n, f22_1, ...])."""
        return np.concatenate([self.diagonal(side, k, n) for side in ("local", "remote") for k in range(4)])

    @classmethod
    def from_vector(cls, x, n: int = 1) -> "LoopGains":
        """Inverse of :meth:`vector`."""
        x = [float(v) for v in np.asarray(x, dtype=float).ravel()]
        if len(x) != 8 * n:
            raise ConfigError("gains", f"needs 8 x {n} values, got {len(x)}")
        vals = [tuple(x[k * n:(k + 1) * n]) if n > 1 else x[k] for k in range(8)]
        return cls(tuple(vals[:4]), tuple(vals[4:]))

    @classmethod
    def from_preset(cls, preset, n: int = 2) -> "LoopGains":
        """From a :class:`teleop_drake.gains.GainPreset`; every gain must be scalar times identity or
        diagonal (per joint)."""
        sides = {}
        for side in ("local", "remote"):
            values = []
            for field in SIDE_FIELDS:
                mat = getattr(preset, side).matrix(field, n, prefix=f"gains.{side}")
                if not np.allclose(mat, np.diag(np.diag(mat))):
                    raise ConfigError(f"gains.{side}.{field}",
                                      "the stability analysis supports scalar or diagonal (per-joint) gains only")
                diag = np.diag(mat)
                values.append(float(diag[0]) if np.allclose(diag, diag[0]) else tuple(float(x) for x in diag))
            sides[side] = tuple(values)
        return cls(sides["local"], sides["remote"])

    def label(self) -> str:
        """Compact text form, e.g. (-1, -50, -0.5, -0.01); per-joint gains as [a b]."""
        def one(x):
            return "[" + " ".join(f"{v:g}" for v in x) + "]" if isinstance(x, tuple) else f"{x:g}"

        def fmt(t):
            return "(" + ", ".join(one(x) for x in t) + ")"
        if self.local == self.remote:
            return fmt(self.local)
        return f"local {fmt(self.local)} remote {fmt(self.remote)}"


def _as_block(value, n: int, field: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return float(arr) * np.eye(n)
    if arr.shape != (n, n):
        raise ConfigError(field, f"must be a scalar or a {n}x{n} matrix, got shape {arr.shape}")
    return arr


def full_dde(gains: LoopGains, theta_l, theta_r, beta_l=None, beta_r=None, n: int = 1):
    """Eqs. (38)–(39) linearised at rest: X' = A0 X + A_Tl X(t - T_l) + A_Tr X(t - T_r).

    State X = [q_l, z_l, p_l, q_r, z_r, p_r] (blocks of n); theta_i = M_i^-1 and beta_i (default
    f22 / f56, Remark 1) are scalars or n x n matrices; the gains scalar or diagonal (docs/theory.md §3.1).
    Returns (A0, A_Tl, A_Tr).
    """
    f21, f22, f23, f24 = (gains.matrix("local", k, n) for k in range(4))
    f55, f56, f57, f58 = (gains.matrix("remote", k, n) for k in range(4))
    tl = _as_block(theta_l, n, "theta_l")
    tr = _as_block(theta_r, n, "theta_r")
    bl = _as_block(f22 if beta_l is None else beta_l, n, "beta_l")
    br = _as_block(f56 if beta_r is None else beta_r, n, "beta_r")
    eye = np.eye(n)
    d = 6 * n
    a0 = np.zeros((d, d))
    a_tl = np.zeros((d, d))
    a_tr = np.zeros((d, d))

    def blk(mat, i, j, value):
        mat[i * n:(i + 1) * n, j * n:(j + 1) * n] += value

    # local: q_l' = theta_l p_l, z_l' = q_l - q_r(t - T_r), p_l' = (f21 + f23) q_l - f23 q_r(t-T_r) + f24 z_l + beta_l p_l
    blk(a0, 0, 2, tl)
    blk(a0, 1, 0, eye)
    blk(a_tr, 1, 3, -eye)
    blk(a0, 2, 0, f21 + f23)
    blk(a_tr, 2, 3, -f23)
    blk(a0, 2, 1, f24)
    blk(a0, 2, 2, bl)
    # remote
    blk(a0, 3, 5, tr)
    blk(a0, 4, 3, eye)
    blk(a_tl, 4, 0, -eye)
    blk(a0, 5, 3, f55 + f57)
    blk(a_tl, 5, 0, -f57)
    blk(a0, 5, 4, f58)
    blk(a0, 5, 5, br)
    return a0, a_tl, a_tr


def structural_zero_vectors(gains: LoopGains, n: int = 1) -> np.ndarray:
    """Columns spanning the equilibrium set of docs/errata.md §6 (the structural zero root, one per joint):
    q_l = q_r = q0, z_l = -f24^-1 f21 q0, z_r = -f58^-1 f55 q0, p = 0 (per joint for diagonal gains)."""
    f21, f24 = gains.diagonal("local", 0, n), gains.diagonal("local", 3, n)
    f55, f58 = gains.diagonal("remote", 0, n), gains.diagonal("remote", 3, n)
    eye = np.eye(n)
    return np.vstack([eye, -np.diag(f21 / f24), 0 * eye, eye, -np.diag(f55 / f58), 0 * eye])


# reduced coordinates (docs/theory.md §1)
ZETA = ("d", "s_l", "s_r", "p_l", "p_r", "eta_l", "eta_r")
XI = ZETA + ("v_l", "v_r")
IDX = {name: k for k, name in enumerate(XI)}


def reduced_system(gains: LoopGains, theta_l, theta_r, beta_l, beta_r, tdot_l, tdot_r, n: int = 1):
    """docs/theory.md §1: zeta' = F xi with zeta = [d, s_l, s_r, p_l, p_r, eta_l, eta_r] and
    xi = [zeta, v_l, v_r], v_i = q_dot_i(t - T_i).  Also returns the velocity rows q_dot_l = G_l xi,
    q_dot_r = G_r xi.

    eta_l = q_r - q_r(t - T_r) (so e_l = d + eta_l), eta_r = q_l - q_l(t - T_l) (e_r = -d + eta_r);
    eta_l' = q_dot_r - (1 - T_r') v_r, eta_r' = q_dot_l - (1 - T_l') v_l.  theta_i and beta_i are scalars
    or n x n matrices (the matrix case of docs/theory.md §3: the scalar state names are blocks of n), the
    gains scalar or diagonal (docs/theory.md §3.1: s_l = F21 q_l + F24 z_l still removes the zero mode).
    Returns (F, G_l, G_r), F of shape (7n, 9n).
    """
    f21, _, f23, f24 = (gains.matrix("local", k, n) for k in range(4))
    f55, _, f57, f58 = (gains.matrix("remote", k, n) for k in range(4))
    tl = _as_block(theta_l, n, "theta_l")
    tr = _as_block(theta_r, n, "theta_r")
    bl = _as_block(beta_l, n, "beta_l")
    br = _as_block(beta_r, n, "beta_r")
    eye = np.eye(n)
    F = np.zeros((7 * n, 9 * n))
    g_l = np.zeros((n, 9 * n))
    g_r = np.zeros((n, 9 * n))

    def blk(row, col, value):
        i, j = IDX[row], IDX[col]
        F[i * n:(i + 1) * n, j * n:(j + 1) * n] += value

    blk("d", "p_l", tl)
    blk("d", "p_r", -tr)
    blk("s_l", "p_l", f21 @ tl)
    blk("s_l", "d", f24)
    blk("s_l", "eta_l", f24)
    blk("s_r", "p_r", f55 @ tr)
    blk("s_r", "d", -f58)
    blk("s_r", "eta_r", f58)
    blk("p_l", "s_l", eye)
    blk("p_l", "d", f23)
    blk("p_l", "eta_l", f23)
    blk("p_l", "p_l", bl)
    blk("p_r", "s_r", eye)
    blk("p_r", "d", -f57)
    blk("p_r", "eta_r", f57)
    blk("p_r", "p_r", br)
    blk("eta_l", "p_r", tr)
    blk("eta_l", "v_r", -(1 - tdot_r) * eye)
    blk("eta_r", "p_l", tl)
    blk("eta_r", "v_l", -(1 - tdot_l) * eye)
    j = IDX["p_l"]
    g_l[:, j * n:(j + 1) * n] = tl
    j = IDX["p_r"]
    g_r[:, j * n:(j + 1) * n] = tr
    return F, g_l, g_r


def selector(names, n: int = 1, basis=XI) -> np.ndarray:
    """Rows selecting the named blocks from a vector ordered as ``basis``."""
    rows = np.zeros((len(names) * n, len(basis) * n))
    for r, name in enumerate(names):
        c = basis.index(name)
        rows[r * n:(r + 1) * n, c * n:(c + 1) * n] = np.eye(n)
    return rows


def gravity_mismatch_dde(gains: LoopGains, theta_l, theta_r, K_l, K_r, beta_l=None, beta_r=None, n: int = 1):
    """docs/theory.md §5.4: :func:`full_dde` with the linearised gravity mismatch of each arm,
    p_i' += -K_i (q_i - q0), K_i = d(g_true - gbar)/dq at the equilibrium q0 (n x n, any matrix; the
    constant -dg(q0) only shifts the integral state).  In full coordinates this is F21 -> F21 - K_l,
    F55 -> F55 - K_r exactly.  Returns (A0, A_Tl, A_Tr)."""
    a0, a_tl, a_tr = full_dde(gains, theta_l, theta_r, beta_l, beta_r, n=n)
    a0[2 * n:3 * n, 0:n] -= _as_block(K_l, n, "K_l")
    a0[5 * n:6 * n, 3 * n:4 * n] -= _as_block(K_r, n, "K_r")
    return a0, a_tl, a_tr


def gravity_equilibria(gains: LoopGains, K_l, K_r, n: int = 1) -> np.ndarray:
    """docs/theory.md §5.4: columns spanning the kernel of A0 + A_Tl + A_Tr of :func:`gravity_mismatch_dde`:
    q_l = q_r = q0, z_l = F24^-1 (K_l - F21) q0, z_r = F58^-1 (K_r - F55) q0, p = 0 -- the equilibrium line
    persists for every K (the integral states absorb the gravity stiffness), so the structural zero root
    stays at s = 0."""
    eye = np.eye(n)
    f21, f24 = gains.matrix("local", 0, n), gains.matrix("local", 3, n)
    f55, f58 = gains.matrix("remote", 0, n), gains.matrix("remote", 3, n)
    z_l = np.linalg.solve(f24, _as_block(K_l, n, "K_l") - f21)
    z_r = np.linalg.solve(f58, _as_block(K_r, n, "K_r") - f55)
    return np.vstack([eye, z_l, 0 * eye, eye, z_r, 0 * eye])


def root_shift_estimate(A0, delayed, s0: complex, B) -> complex:
    """First-order shift of a simple characteristic root s0 of Delta(s) = s I - A0 - sum A_k e^{-s tau_k}
    when A0 -> A0 + B (docs/theory.md §5.4): ds = w^H B v / (w^H Delta'(s0) v), v, w the right and left
    null vectors of Delta(s0), Delta'(s) = I + sum tau_k A_k e^{-s tau_k}."""
    d = A0.shape[0]
    delta = s0 * np.eye(d) - A0 - sum(A * np.exp(-s0 * tau) for A, tau in delayed)
    ddelta = np.eye(d) + sum(tau * A * np.exp(-s0 * tau) for A, tau in delayed)
    u, _, vh = np.linalg.svd(delta)
    v = vh.conj()[-1]
    w = u[:, -1]
    return complex((w.conj() @ B @ v) / (w.conj() @ ddelta @ v))
