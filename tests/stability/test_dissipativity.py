"""The exponentially weighted Jensen functional and the dissipation problem's structure
(docs/theory.md §8).

Independent truth: the rightmost root of s + 2 + exp(-s h) = 0 in closed form (Lambert W):
x' = -2 x - x(t - h) decays like exp(Re(s*) t), so no functional can prove a decay rate alpha > -Re(s*).
"""

import numpy as np
import pytest
from scipy.special import lambertw

from teleop_drake.errors import ConfigError
from teleop_drake.stability.dissipativity import Forces, amplitude, dissipation_problem, rate_energy
from teleop_drake.stability.lmi import NOT_FOUND, solve_lk, textbook_problem
from teleop_drake.stability.model import IDX, LoopGains
from teleop_drake.stability.uncertainty import DelayBounds, default_uncertainty

H = 0.5
DECAY = -(-2 + lambertw(-H * np.exp(2 * H), 0) / H).real  # about 2.205 1/s


def _problem(alpha):
    p = textbook_problem([[-2.0]], [[-1.0]], H)
    p.alpha = alpha
    return p


def test_exponential_functional_proves_half_the_decay_rate():
    assert solve_lk(_problem(0.5 * DECAY)).certified


def test_exponential_functional_refuses_a_rate_above_the_true_decay():
    assert solve_lk(_problem(1.05 * DECAY)).verdict == NOT_FOUND


def test_alpha_needs_jensen():
    with pytest.raises(ConfigError, match="alpha"):
        p = textbook_problem([[-2.0]], [[-1.0]], H, functional="wirtinger")
        type(p)(E=p.E, vertices=p.vertices, h=p.h, functional="wirtinger", constant=True, alpha=0.1)


def test_inputs_enter_the_s_rows_and_dampers_the_p_rows():
    """Rate form: tau_h0' into s_l with +1, tau_e0' into s_r with -1; D adds -D theta to the p-rows."""
    unc = default_uncertainty()
    gains = LoopGains.symmetric(-10, -200, -0.03, -1)
    f0 = Forces((0.0,), ((0.0, 0.0),), (0.0,), ((0.0, 0.0),))
    f1 = Forces((0.0,), ((0.0, 0.0),), (0.0,), ((0.0, 0.0),), D_l=1.0, D_r=2.0)
    p0 = dissipation_problem(gains, DelayBounds(), unc, f0, uncertain=False)
    p1 = dissipation_problem(gains, DelayBounds(), unc, f1, uncertain=False)
    v0, v1 = p0.vertices[0], p1.vertices[0]
    n = 2
    nx = v0.F.shape[1] - 2 * n
    sl, sr = IDX["s_l"] * n, IDX["s_r"] * n
    assert np.array_equal(v0.F[sl:sl + n, nx:nx + n], np.eye(n))
    assert np.array_equal(v0.F[sr:sr + n, nx + n:], -np.eye(n))
    pl = IDX["p_l"] * n
    theta_l = v0.channels[0].s_sig[:, pl:pl + n]
    assert np.allclose(v1.F[pl:pl + n, pl:pl + n] - v0.F[pl:pl + n, pl:pl + n], -1.0 * theta_l)


def test_springs_replace_the_position_gain_in_the_s_rows():
    unc = default_uncertainty()
    gains = LoopGains.symmetric(-10, -200, -0.03, -1)
    f0 = Forces((0.0,), ((0.0, 0.0),), (0.0,), ((0.0, 0.0),))
    fs = Forces((0.0,), ((0.0, 0.0),), (0.0,), ((0.0, 0.0),), S_l=1.0)
    shifted = LoopGains((-11.0, -200.0, -0.03, -1.0), (-10.0, -200.0, -0.03, -1.0))
    a = dissipation_problem(gains, DelayBounds(), unc, fs, uncertain=False)
    b = dissipation_problem(shifted, DelayBounds(), unc, f0, uncertain=False)
    assert np.array_equal(a.vertices[3].F, b.vertices[3].F)


def test_piecewise_linear_amplitude_is_the_largest_row():
    assert amplitude([[0, 0], [0.4, 0.2], [0.6, 0.2]]) == pytest.approx(np.hypot(0.6, 0.2))


def test_rate_energy_of_a_held_table_is_zero():
    assert rate_energy([0.0], [[0.5, 0.5]]) == 0.0


def _keep(problem, pred):
    """``problem`` with only the vertices (and companion vertices) whose channel rates satisfy ``pred``."""
    import copy

    out = copy.copy(problem)
    out.vertices = [v for v in problem.vertices if pred([c.tdot for c in v.channels])]
    if problem.small is not None:
        out.small = _keep(problem.small, pred)
    return out


@pytest.fixture(scope="module")
def falling_only():
    """A certificate solved on the vertices T' = -mu only (docs/theory.md §8.1)."""
    unc = default_uncertainty()
    gains = LoopGains.symmetric(-10, -200, -0.03, -1)
    f0 = Forces((0.0,), ((0.0, 0.0),), (0.0,), ((0.0, 0.0),))
    prob = dissipation_problem(gains, DelayBounds(), unc, f0, uncertain=True)
    res = solve_lk(prob)
    assert res.certified
    return gains, unc, f0, prob, res


def _verified_at(falling_only, mu, pred):
    from teleop_drake.stability.lmi import compile_problem, verify

    gains, unc, f0, prob, res = falling_only
    d = DelayBounds()
    mu_l, mu_r = mu if isinstance(mu, tuple) else (mu, mu)
    wide = dissipation_problem(gains, DelayBounds(d.h_l, d.h_r, mu_l, mu_r), unc, f0, uncertain=True,
                               falling_rate_only=False)
    part = _keep(wide, pred)
    assert part.vertices
    return verify(compile_problem(part, prob.scalings[res.scaling]), res.values)[0]


def test_falling_rate_vertex_keeps_a_quarter_of_the_vertices(falling_only):
    gains, unc, f0, prob, _ = falling_only
    full = dissipation_problem(gains, DelayBounds(), unc, f0, uncertain=True, falling_rate_only=False)
    assert len(prob.vertices) * 4 == len(full.vertices)


def test_falling_rate_certificate_holds_at_rising_rates(falling_only):
    """The same matrices pass the re-verification at T_l' = T_r' = +0.95 (> mu, not among the solved vertices)."""
    assert _verified_at(falling_only, 0.95, lambda r: min(r) > 0)


def test_falling_rate_certificate_holds_at_constant_delays(falling_only):
    assert _verified_at(falling_only, 0.0, lambda r: True)


def test_falling_rate_certificate_holds_at_every_rising_rate_vertex_of_mu(falling_only):
    """The vertices dropped by the reduction (one or both rates +mu) are implied."""
    d = DelayBounds()
    assert _verified_at(falling_only, (d.mu_l, d.mu_r), lambda r: max(r) > 0)

