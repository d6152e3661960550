"""The textbook delay system x' = A x + Ad x(t - T) as a Lyapunov-Krasovskii problem (docs/theory.md §6)."""

from __future__ import annotations

import math

import numpy as np

from teleop_drake.errors import ConfigError

from .functional import parse_functional
from .lkproblem import ChannelTerms, LKProblem, LKVertex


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
