"""Theorem 1 as printed (eqs. (40)–(41)): infeasible for every gain, with the docs/errata.md §5 reason."""

import numpy as np
import pytest

from teleop_drake.stability.model import LoopGains
from teleop_drake.stability.theorem1 import block22_lower_bound, check_theorem1, paper_matrices, pi_matrix
from teleop_drake.stability.uncertainty import DelayBounds


@pytest.mark.parametrize("gains,uncertain", [((-1, -12, -1.5, -0.01), False), ((-1.3, -14, -1.5, -0.01), True),
                                             ((-1, -50, -0.5, -0.01), False)])
def test_table2_infeasible_with_reason(gains, uncertain):
    res = check_theorem1(LoopGains.symmetric(*gains), uncertain=uncertain)
    assert res.verdict.startswith("infeasible")
    assert res.n_vertices == 16
    assert not res.margin > 1e-9
    c = 1 / (1 - 0.72) + 0.8
    assert res.c_l == pytest.approx(c)
    assert f"{c:.4g}" in res.reason and "(2,2)" in res.reason


def test_block22_positive_for_random_Q():
    rng = np.random.default_rng(1)
    g = (-1.0, -12.0, -1.5, -0.01)
    a, a_d = paper_matrices(g, 800.0, -12.0, n=2)
    for _ in range(200):
        X = rng.normal(size=(6, 6))
        Q = X @ X.T + 1e-3 * np.eye(6)
        c = 1 / (1 - rng.uniform(0, 0.99)) + rng.uniform(0.001, 2)
        pi = pi_matrix(a, a_d, Q, c)
        lam, bound = block22_lower_bound(Q, c)
        assert np.linalg.eigvalsh(pi[2:4, 2:4])[0] == pytest.approx(lam, abs=1e-9 * np.abs(pi).max())
        assert lam >= bound - 1e-12 and bound > 0
        assert np.linalg.eigvalsh(pi)[-1] > 0  # hence pi is never negative definite


def test_small_delays_still_infeasible():
    res = check_theorem1(LoopGains.symmetric(-1, -12, -1.5, -0.01), delays=DelayBounds(1e-3, 1e-3, 0.0, 0.0))
    assert res.verdict.startswith("infeasible")


def test_bad_gains():
    with pytest.raises(ValueError, match="gains"):
        check_theorem1((-1, -12, -1.5, -0.01))
