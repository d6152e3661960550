"""The data of a Lyapunov-Krasovskii problem (vertices, channels, decision structure) and of its
answer (docs/theory.md §2, §3)."""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from teleop_drake.errors import ConfigError

from .functional import parse_functional

CERTIFIED = "certified"
NOT_FOUND = "no certificate found"
INCONCLUSIVE = "numerically inconclusive"


@dc.dataclass
class ChannelTerms:
    """One delay channel's maps at a vertex (rows act on xi0) and the delay T, rate T' there.

    ``s_sig``, ``s_del``, ``s_hdel``: sigma(t), sigma(t - T), sigma(t - h); ``r_sig``: y'(t);
    ``r_int``: eta1 = y(t) - y(t - T); ``r_int2``: eta2 = y(t - T) - y(t - h); ``y_now``: y(t) when it
    is part of the state (anchored moments, docs/theory.md §2.2), else None.  ``s_hdel``, ``r_int2``
    and ``T`` are needed by the time-varying Bessel-Legendre functionals only.

    ``rate_free`` (Jensen functional only): the delay 0 <= T(t) <= h may vary at any rate (a sawtooth of
    rate 1, a held sample, a lost packet): the channel has no S integral over [t - T, t] (its
    derivative would carry 1 - T'), only the R double integral, whose bound needs no rate; ``tdot`` is
    ignored and ``s_del`` may be None.  With ``r_int2`` (eta2 = y(t - T) - y(t - h)) the two windows are
    combined by the reciprocally convex bound; with ``s_sig`` and ``s_hdel`` an S integral over the
    constant window [t - h, t] is added (its derivative needs no rate either) (docs/theory.md §9).
    ``r_len`` and ``r_extra`` (Jensen, any channel): the R window is [t - h, t]; eta1 spans
    [t - T, t] with T <= ``r_len`` <= h, and each (map, length) of ``r_extra`` is y over a further
    window of at most that length inside [t - h, t - T], so that -int R >= (1/r_len) |eta1|_R^2 +
    sum (1/length) |map|_R^2 (Jensen on disjoint windows).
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
    rate_free: bool = False
    r_len: float | None = None  # Jensen: the bound on T behind eta1 (default the channel's h, the R window)
    r_extra: tuple = ()  # Jensen: (map, length) pieces of the R window disjoint from [t - T, t] (docs/theory.md §9)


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
                if c.rate_free:
                    if self.functional.kind != "jensen":
                        raise ConfigError("functional", "rate-free delay channels are implemented for jensen only")
                    continue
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
    cross: dict | None = None  # both solvers' figures when cross-checked (:func:`.lmi.cross_check`)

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
