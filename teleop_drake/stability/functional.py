"""Lyapunov-Krasovskii functionals by name and the Legendre algebra of the Bessel-Legendre ones
(docs/theory.md §2.1, §2.2)."""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from teleop_drake.errors import ConfigError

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
