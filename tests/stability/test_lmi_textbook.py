"""The LK engine on the textbook single-delay problem (theory.md section 6)."""

import numpy as np
import pytest

from teleop_drake.stability.lmi import NOT_FOUND, bisect_h, solve_lk, textbook_problem, verify, _scale_problem

A = [[-2.0, 0.0], [0.0, -0.9]]
AD = [[-1.0, 0.0], [-1.0, -1.0]]
EXACT = 6.1726  # constant-delay margin, j w + 0.9 + exp(-j w h) = 0


def test_jensen_functional_certifies_about_447():
    h, res, solves = bisect_h(lambda h: textbook_problem(A, AD, h), 1.0, rel_tol=2e-3)
    assert res is not None and res.certified
    assert 4.40 < h < 4.50
    assert h < EXACT
    assert solves < 30


def test_verdicts_and_reverification():
    ok = solve_lk(textbook_problem(A, AD, 4.0))
    assert ok.certified and ok.margin > 0 and ok.max_rel_eig < -1e-11
    assert solve_lk(textbook_problem(A, AD, 6.3)).verdict == NOT_FOUND
    # a certificate for h = 4 must not verify for a larger h (relation that could fail)
    prob = textbook_problem(A, AD, 4.0)
    E, V = _scale_problem(prob, None)
    from teleop_drake.stability.lmi import _solve_once
    _, sol = _solve_once(E, V, prob.h, 1, {})
    t, P, S, R = sol
    assert verify(E, V, P, S, R, [4.0])[0]
    prob2 = textbook_problem(A, AD, 8.0)
    assert not verify(prob2.E, prob2.vertices, P, S, R, [8.0])[0]


def test_time_varying_delay_is_harder():
    h0, _, _ = bisect_h(lambda h: textbook_problem(A, AD, h), 1.0, rel_tol=0.02)
    h1, _, _ = bisect_h(lambda h: textbook_problem(A, AD, h, mu=0.5), 1.0, rel_tol=0.02)
    assert 0 < h1 <= h0 * 1.02


@pytest.mark.parametrize("kw,field", [({"h": 0.0}, "h"), ({"h": 1.0, "mu": 1.0}, "mu")])
def test_bad_input(kw, field):
    with pytest.raises(ValueError, match=field):
        textbook_problem(A, AD, **kw)


def test_bad_shapes():
    with pytest.raises(ValueError, match="Ad"):
        textbook_problem(A, np.eye(3), 1.0)
    with pytest.raises(ValueError, match="A"):
        textbook_problem(np.ones((2, 3)), AD, 1.0)


def test_direct_clarabel_matches_cvxpy():
    """The directly assembled Clarabel problem and the cvxpy + Clarabel reference agree on t*."""
    for h in (2.0, 4.3, 5.0):
        a = solve_lk(textbook_problem(A, AD, h, mu=0.3), backend="clarabel")
        b = solve_lk(textbook_problem(A, AD, h, mu=0.3), backend="cvxpy")
        assert a.verdict == b.verdict
        assert a.margin == pytest.approx(b.margin, rel=1e-5, abs=1e-9)
