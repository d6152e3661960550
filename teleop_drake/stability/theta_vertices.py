"""The vertex sets of the inverse inertias: scalar corners, the polygon around the rank-one extreme
points of the 2x2 pair, and its diagonal-gain variant (docs/theory.md §3, §3.1)."""

from __future__ import annotations

import itertools
import math

import numpy as np

from teleop_drake.errors import ConfigError


def _rank_one(a: float, b: float, c: float, s: float) -> np.ndarray:
    """a I + (b - a) (I + R(c, s)) / 2 with R = [[c, s], [s, -c]]: for c^2 + s^2 = 1 the extreme point
    a I + (b - a) v v^T of {a I <= theta <= b I} (docs/theory.md §3)."""
    return a * np.eye(2) + (b - a) * 0.5 * (np.eye(2) + np.array([[c, s], [s, -c]]))


def polygon_size(theta_min: float, theta_max: float, n_poly: int = 16) -> int:
    """Smallest even number of polygon vertices >= ``n_poly`` whose vertex matrices stay positive
    semidefinite (docs/theory.md §3): a vertex of the circumscribing polygon is a I + (b - a)(I + r R)/2
    with r = 1/cos(pi/N) > 1, eigenvalue a - (b - a)(r - 1)/2; it is kept >= a/2 so that theta^(1/2) of
    the norm-bounded multipliers (docs/theory.md §5.2) is the exact square root at every vertex."""
    a, b = theta_min, theta_max
    N = n_poly
    while N < 4096 and (b - a) * (1.0 / math.cos(math.pi / N) - 1.0) > a:
        N += 2
    return N


def theta_pairs(theta_min: float, theta_max: float, matrix: bool, n_poly: int = 16) -> list:
    """The (theta_l, theta_r) vertex pairs of the global certificate (docs/theory.md §3).

    Scalar: the 4 corners.  Matrix (2 x 2 blocks; by the two-subspace reduction of docs/theory.md §3
    the same pairs certify any n >= 2): both scalar extremes a I, b I and the rank-one extreme points;
    after a common rotation theta_l's rank-one direction is e1 and the other's direction is any point
    (c, s) of the unit circle, covered by the vertices of a circumscribing polygon of
    :func:`polygon_size` (>= ``n_poly``, even) vertices (only those with s > 0 are kept, the others
    being mirror images).
    """
    if n_poly < 4 or n_poly % 2:
        raise ConfigError("n_poly", f"must be an even number >= 4, got {n_poly!r}")
    a, b = theta_min, theta_max
    if not matrix:
        return list(itertools.product((a, b), (a, b)))
    n_poly = polygon_size(a, b, n_poly)
    scal = [a * np.eye(2), b * np.eye(2)]
    e1 = _rank_one(a, b, 1.0, 0.0)
    pairs = [(x, y) for x in scal for y in scal]
    pairs += [(x, e1) for x in scal] + [(e1, y) for y in scal]
    radius = 1.0 / math.cos(math.pi / n_poly)
    for k in range(n_poly):
        ang = 2 * math.pi * (k + 0.5) / n_poly
        if ang > math.pi:
            # the mirror image (c, -s) is congruent to (c, s) by the common reflection diag(1, -1), which
            # fixes e1 and every P (x) I_2: its LMI holds iff the upper one does
            continue
        pairs.append((e1, _rank_one(a, b, radius * math.cos(ang), radius * math.sin(ang))))
    return pairs


N_POLY_DIAGONAL = 16


def theta_pairs_diagonal(theta_min: float, theta_max: float, n_poly: int = N_POLY_DIAGONAL) -> list:
    """The (theta_l, theta_r) vertex pairs of the global certificate for diagonal (per-joint) gains, n = 2
    (docs/theory.md §3.1).  Without the common-rotation reduction theta_l and theta_r each range over
    {a I, b I} and the ``n_poly`` vertices of a polygon circumscribing the circle of rank-one extreme
    points a I + (b - a) v v^T (affine in (cos 2phi, sin 2phi)), independently.  The common reflection
    J = diag(1, -1) commutes with diagonal gains and maps the polygon onto itself; with J-invariant
    decision matrices (``LKProblem.joint_pattern``) one pair of each mirror orbit is kept."""
    if n_poly < 4 or n_poly % 2:
        raise ConfigError("n_poly", f"must be an even number >= 4, got {n_poly!r}")
    a, b = theta_min, theta_max
    radius = 1.0 / math.cos(math.pi / n_poly)
    pts = [a * np.eye(2), b * np.eye(2)]
    for k in range(n_poly):
        ang = 2 * math.pi * (k + 0.5) / n_poly
        pts.append(_rank_one(a, b, radius * math.cos(ang), radius * math.sin(ang)))
    if min(np.linalg.eigvalsh(x)[0] for x in pts) <= 0:
        raise ConfigError("n_poly", f"a {n_poly}-gon reaches theta with a nonpositive eigenvalue for "
                          f"[{a:.4g}, {b:.4g}]: use more vertices")

    def mirror(i):  # index of J x J: scalars fixed, polygon vertex k (angle psi) -> n_poly - 1 - k (angle -psi)
        return i if i < 2 else 2 + (n_poly - 1 - (i - 2))

    pairs = []
    for i in range(len(pts)):
        for j in range(len(pts)):
            if (i, j) <= (mirror(i), mirror(j)):
                pairs.append((pts[i], pts[j]))
    return pairs
