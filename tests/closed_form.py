"""Closed-form 2-link arm (paper Section 4, with docs/errata.md §1-2): the independent oracle for Drake.

Point masses m1 at the end of link 1 and m2 at the end of link 2, q1 from the horizontal, q2 relative.
``trig`` is the module whose ``sin``/``cos`` are used: numpy (default) for numbers, symengine for
the symbolic loop that JiTCDDE compiles (``tests/test_dde_crosscheck.py``, ``benchmarks/bench_simulate.py``).
"""

import numpy as np

G = 9.81


def mass_matrix(q, m1, m2, l1, l2, trig=np):
    """M(q) of the point-mass arm."""
    c2 = trig.cos(q[1])
    m11 = l2**2 * m2 + l1**2 * (m1 + m2) + 2 * l1 * l2 * m2 * c2
    m12 = l2**2 * m2 + l1 * l2 * m2 * c2
    return np.array([[m11, m12], [m12, l2**2 * m2]])


def coriolis_christoffel(q, v, m1, m2, l1, l2, trig=np):
    """Errata item 1: C = [[h q̇2, h (q̇1 + q̇2)], [−h q̇1, 0]], h = −m2 l1 l2 sin q2."""
    h = -m2 * l1 * l2 * trig.sin(q[1])
    return np.array([[h * v[1], h * (v[0] + v[1])], [-h * v[0], 0.0]])


def coriolis_as_printed(q, v, m1, m2, l1, l2):
    """The paper's printed C (violates Property 2, same C q̇)."""
    s = l1 * l2 * m2 * np.sin(q[1])
    return np.array([[-2 * s * v[1], -s * v[1]], [s * v[0], 0.0]])


def gravity(q, m1, m2, l1, l2, trig=np):
    """Errata item 2: g1 = g[(m1 + m2) l1 cos q1 + m2 l2 cos(q1 + q2)], g2 = g m2 l2 cos(q1 + q2)."""
    c12 = trig.cos(q[0] + q[1])
    return G * np.array([(m1 + m2) * l1 * trig.cos(q[0]) + m2 * l2 * c12, m2 * l2 * c12])


def arm_terms(q, v, m1, m2, l1, l2, trig=np):
    """(M, Christoffel C, g) in one call."""
    return (mass_matrix(q, m1, m2, l1, l2, trig), coriolis_christoffel(q, v, m1, m2, l1, l2, trig),
            gravity(q, m1, m2, l1, l2, trig))


def tip_jacobian_z(q, l1, l2):
    """∂z_tip/∂q for the tip at the end of link 2 (z up)."""
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    return np.array([l1 * c1 + l2 * c12, l2 * c12])
