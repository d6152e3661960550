"""The LK engine on the textbook single-delay problem (docs/theory.md §6).

Independent truths: the exact constant-delay margin from the closed form of j w + 0.9 + exp(-j w h) = 0
and from the project's spectrum; Legendre identities checked at random points; the moment
derivatives of docs/theory.md §2.2 checked by finite differences along a trajectory.
"""

import math

import numpy as np
import pytest

from teleop_drake.stability.lmi import (NOT_FOUND, ChannelTerms, LKProblem, LKVertex, _compile, _scale_problem,
                                        _solve_direct, bisect_h, legendre_coefficients, parse_functional,
                                        solve_lk, textbook_problem, verify)
from teleop_drake.stability.spectrum import single_delay_margin

A = [[-2.0, 0.0], [0.0, -0.9]]
AD = [[-1.0, 0.0], [-1.0, -1.0]]


def closed_form_margin():
    """Root j w of s + 0.9 + exp(-s h) (the (2,2) entry; the (1,1) entry s + 2 + exp(-s h) never crosses)."""
    w = math.sqrt(1 - 0.9 ** 2)
    return (math.pi - math.atan(w / 0.9)) / w


EXACT = closed_form_margin()


def certified_h(functional, mu=0.0, rel_tol=2e-3):
    h, res, _ = bisect_h(lambda h: textbook_problem(A, AD, h, mu=mu, functional=functional), 2.0, rel_tol=rel_tol)
    assert res is not None
    assert res.certified
    return h


def test_spectrum_margin_matches_closed_form():
    assert single_delay_margin(A, AD) == pytest.approx(EXACT, rel=1e-5)


def test_jensen_functional_certifies_about_447():
    h = certified_h("jensen")
    assert h == pytest.approx(4.47, abs=0.03)  # the Jensen-based textbook figure


@pytest.mark.parametrize("functional", ["wirtinger", "bessel-legendre:2"])
def test_constant_delay_reaches_98_percent_of_exact(functional):
    h = certified_h(functional)
    assert h >= 0.98 * EXACT
    assert h <= EXACT  # above the exact limit would be a bug


def test_order_improves_time_varying_bound():
    """mu = 0.5, time-varying delay: Jensen < Wirtinger < Bessel-Legendre 2, all below the constant limit."""
    hj = certified_h("jensen", mu=0.5, rel_tol=5e-3)
    hw = certified_h("wirtinger", mu=0.5, rel_tol=5e-3)
    hb = certified_h("bessel-legendre:2", mu=0.5, rel_tol=5e-3)
    assert hj < hw
    assert hw < hb
    assert hb < EXACT


def test_verdicts_and_reverification():
    ok = solve_lk(textbook_problem(A, AD, 4.0))
    assert ok.certified
    assert ok.max_rel_eig < -1e-11
    assert solve_lk(textbook_problem(A, AD, 6.3)).verdict == NOT_FOUND
    assert solve_lk(textbook_problem(A, AD, 6.3, functional="bessel-legendre:3")).verdict == NOT_FOUND


def test_certificate_for_h_does_not_verify_for_larger_h():
    prob = textbook_problem(A, AD, 5.5, functional="wirtinger")
    comp = _compile(prob, *_scale_problem(prob, None))
    _, (t, values) = _solve_direct(comp, {})
    assert t > 0
    assert verify(comp, values)[0]
    big = textbook_problem(A, AD, 8.0, functional="wirtinger")
    assert not verify(_compile(big, *_scale_problem(big, None)), values)[0]


def test_legendre_coefficients_identities():
    from numpy.polynomial import legendre as L

    N = 5
    c, d = legendre_coefficients(N)
    u = np.random.default_rng(0).random(7)

    def ell(k, x):
        return L.legval(2 * x - 1, np.eye(N + 1)[k])

    for k in range(N + 1):
        deriv = 2 * L.legval(2 * u - 1, L.legder(np.eye(N + 1)[k]))
        assert np.allclose(deriv, sum(c[k, j] * ell(j, u) for j in range(N + 1)), atol=1e-10)
        assert np.allclose(u * deriv, sum(d[k, j] * ell(j, u) for j in range(N + 1)), atol=1e-10)
    assert c[1, 0] == pytest.approx(2.0)


def _moments(f, a, b, N, anchor):
    """(1/(b - a)) int_a^b l_k((s - a)/(b - a)) (f(s) - anchor) ds, k < N, by Gauss quadrature."""
    from numpy.polynomial import legendre as L

    x, w = L.leggauss(40)
    s = a + (b - a) * 0.5 * (x + 1)
    vals = np.array([f(si) for si in s]) - anchor
    out = []
    for k in range(N):
        lk = L.legval(x, np.eye(N)[k])
        out.append(0.5 * np.sum((w * lk)[:, None] * vals, axis=0))
    return out


@pytest.mark.parametrize("anchored", [True, False])
def test_moment_derivatives_by_finite_differences(anchored):
    """d/dt of the P-state moment rows equals F xi along y(s), with T(t) time-varying (docs/theory.md §2.2)."""
    N, h = 3, 1.2

    def y(s):
        return np.array([math.sin(1.3 * s), math.cos(0.7 * s) + 0.1 * s * s])

    def ydot(s):
        return np.array([1.3 * math.cos(1.3 * s), -0.7 * math.sin(0.7 * s) + 0.2 * s])

    def T(t):
        return 0.5 + 0.3 * math.sin(t)

    def xi(t):
        Tt = T(t)
        anchor = np.zeros(2) if anchored else y(t)
        m1 = _moments(y, t - Tt, t, N, anchor)
        m2 = _moments(y, t - h, t - Tt, N, anchor)
        base = np.concatenate([y(t), y(t - Tt), y(t - h), ydot(t)])
        return np.concatenate([base] + m1 + m2)

    def build(t):
        eye, z = np.eye(2), np.zeros((2, 2))
        sel = [np.hstack([eye if j == i else z for j in range(4)]) for i in range(4)]
        x, xd, xh, yd = sel
        ch = ChannelTerms(x, xd, yd, x - xd, math.cos(t) * 0.3, s_hdel=xh, r_int2=xd - xh,
                          y_now=x if anchored else None, T=T(t))
        prob = LKProblem(E=x, vertices=[LKVertex(np.zeros((2, 8)), [ch])], h=[h],
                         functional=f"bessel-legendre:{N}")
        comp = _compile(prob, prob.E, prob.vertices)
        P_term = comp.lmis[0][0][0]
        return P_term.L, P_term.R

    t0, dt = 0.4, 1e-5
    E0, F0 = build(t0)
    fd = (build(t0 + dt)[0] @ xi(t0 + dt) - build(t0 - dt)[0] @ xi(t0 - dt)) / (2 * dt)
    exact = F0 @ xi(t0)
    rows = slice(2, None)  # the moment rows (rows 0-1 are zeta0 = x with the dummy F)
    assert np.allclose(fd[rows], exact[rows], rtol=1e-5, atol=1e-6)
    assert np.linalg.norm(exact[rows]) > 1e-2  # the check is not vacuous


@pytest.mark.parametrize("name", ["jensen2", "bessel-legendre:0", "bessel-legendre:x", "bessel-legendre:9", 3])
def test_bad_functional_names_field(name):
    with pytest.raises(ValueError, match="functional"):
        parse_functional(name)


@pytest.mark.parametrize("kw,field", [({"h": 0.0}, "h"), ({"h": 1.0, "mu": 1.0}, "mu")])
def test_bad_input(kw, field):
    with pytest.raises(ValueError, match=field):
        textbook_problem(A, AD, **kw)


def test_bad_shapes():
    with pytest.raises(ValueError, match="Ad"):
        textbook_problem(A, np.eye(3), 1.0)
    with pytest.raises(ValueError, match="A"):
        textbook_problem(np.ones((2, 3)), AD, 1.0)
