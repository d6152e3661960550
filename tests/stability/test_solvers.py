"""The second interior-point code (CVXOPT) and the cross-check (docs/theory.md §2.4).

Independent truths: the exact constant-delay limit of the textbook problem (closed form), the Jensen
figure 4.47 found with Clarabel, and the double-precision re-verification of each solver's matrices.
"""

import math

import numpy as np
import pytest

from teleop_drake.errors import ConfigError
from teleop_drake.stability.lmi import NOT_FOUND, _compile, _scale_problem, bisect_h, solve_lk, textbook_problem, verify
from teleop_drake.stability.lmi import cross_check
from teleop_drake.stability.solvers import solve_cvxopt

A = [[-2.0, 0.0], [0.0, -0.9]]
AD = [[-1.0, 0.0], [-1.0, -1.0]]
EXACT = (math.pi - math.atan(math.sqrt(1 - 0.81) / 0.9)) / math.sqrt(1 - 0.81)


def test_cvxopt_answer_reverifies():
    prob = textbook_problem(A, AD, 4.0)
    comp = _compile(prob, *_scale_problem(prob, None))
    status, (t, values) = solve_cvxopt(comp)
    assert status == "optimal"
    assert t > 0
    assert verify(comp, values)[0]


def test_cvxopt_jensen_bound_matches_clarabel_and_stays_below_exact():
    h, res, _ = bisect_h(lambda h: textbook_problem(A, AD, h), 2.0, rel_tol=2e-3, solver="cvxopt")
    assert res.solver == "cvxopt"
    assert h == pytest.approx(4.47, abs=0.03)
    assert h < EXACT


def test_cvxopt_finds_nothing_above_the_exact_limit():
    assert solve_lk(textbook_problem(A, AD, 6.3), solver="cvxopt").verdict == NOT_FOUND


def test_cross_check_keeps_both_figures_and_names_the_larger():
    best, figures = cross_check(textbook_problem(A, AD, 4.0, functional="wirtinger"))
    assert set(figures) == {"clarabel", "cvxopt"}
    assert best.margin == pytest.approx(max(f["margin"] for f in figures.values()), rel=1e-12)
    assert figures[best.solver]["margin"] == best.margin
    assert np.isclose(figures["clarabel"]["margin"], figures["cvxopt"]["margin"], rtol=0.2)


def test_unknown_solver_is_refused():
    with pytest.raises(ConfigError, match="solver"):
        solve_lk(textbook_problem(A, AD, 4.0), solver="scs")
