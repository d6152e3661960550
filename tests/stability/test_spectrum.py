"""Delay spectrum: Chebyshev collocation + Newton, against closed forms (Lambert W, the textbook crossing)."""

import math

import numpy as np
import pytest
from scipy.special import lambertw

from teleop_drake.stability.model import LoopGains, full_dde, structural_zero_vectors
from teleop_drake.stability.spectrum import (arm_spectrum, char_matrix, dde_spectrum, delay_margin,
                                             loop_spectrum, vertex_spectra)


def test_scalar_dde_rightmost_roots_lambert_w():
    sp = dde_spectrum(np.zeros((1, 1)), [(-np.ones((1, 1)), 1.0)], N=32, structural_zero=False)
    exact = complex(lambertw(-1.0, 0))  # s exp(s) = -1
    assert exact.real == pytest.approx(-0.3181, abs=1e-4)
    assert abs(exact.imag) == pytest.approx(1.3372, abs=1e-4)
    top = sorted(sp.roots[:2], key=lambda z: z.imag)
    assert top[1] == pytest.approx(exact, abs=1e-10)
    assert top[0] == pytest.approx(exact.conjugate(), abs=1e-10)
    # the next branch too
    assert any(abs(r - complex(lambertw(-1.0, 1))) < 1e-8 for r in sp.roots)


def _textbook_crossing():
    w = math.sqrt(1 - 0.81)
    # exp(-j w h) = -(0.9 + j w)
    phase = math.atan2(-w, -0.9)  # angle of -(0.9 + j w)
    h = (-phase) % (2 * math.pi) / w
    return w, h


def test_textbook_crossing_6_1726():
    A = np.array([[-2.0, 0.0], [0.0, -0.9]])
    Ad = np.array([[-1.0, 0.0], [-1.0, -1.0]])
    w, h = _textbook_crossing()
    assert h == pytest.approx(6.1726, abs=1e-4)
    at = dde_spectrum(A, [(Ad, h)], structural_zero=False)
    assert abs(at.abscissa) < 1e-7
    assert abs(abs(at.roots[0].imag) - w) < 1e-7
    assert dde_spectrum(A, [(Ad, h - 0.05)], structural_zero=False).abscissa < 0
    assert dde_spectrum(A, [(Ad, h + 0.05)], structural_zero=False).abscissa > 0


def test_structural_zero_root_per_joint():
    g = LoopGains.symmetric(-1, -50, -0.5, -0.01)
    a0, a_tl, a_tr = full_dde(g, 500.0, 500.0, n=1)
    z = structural_zero_vectors(g, n=1)
    assert np.allclose((a0 + a_tl + a_tr) @ z, 0)
    sp = loop_spectrum(g, 0.3, 0.5, 500.0, 500.0)
    assert len(sp.structural) == 1
    assert sp.nullity0 == 1
    assert abs(sp.structural[0]) < 1e-9
    sp2 = arm_spectrum(g, 0.3, 0.5, q2=0.7)
    assert len(sp2.structural) == 2
    assert sp2.nullity0 == 2
    # every reported root satisfies the characteristic equation
    for s in sp.roots[:4]:
        delta, _ = char_matrix(a0, [(a_tl, 0.3), (a_tr, 0.5)], s)
        assert np.linalg.svd(delta, compute_uv=False)[-1] < 1e-8 * np.linalg.norm(delta, 2)


def test_round_trip_only_matters():
    g = LoopGains.symmetric(-1, -12, -1.5, -0.01)
    vals = [loop_spectrum(g, tl, 0.8 - tl, 1000.0, 1000.0).abscissa for tl in (0.1, 0.4, 0.7)]
    assert max(vals) - min(vals) < 1e-8


def test_table2_unstable_damped_stable():
    paper = vertex_spectra(LoopGains.symmetric(-1, -12, -1.5, -0.01), 0.8, 0.79)
    assert paper.abscissa > 0.5
    assert paper.structural_ok
    damped = vertex_spectra(LoopGains.symmetric(-1, -50, -0.5, -0.01), 0.8, 0.79)
    assert damped.abscissa < 0
    assert damped.structural_ok


def test_table2_delay_margin_is_milliseconds():
    tau = delay_margin(LoopGains.symmetric(-1, -12, -1.5, -0.01), tau_max=1.0, n_grid=12, rel_tol=1e-2)
    assert 0.001 < tau < 0.05  # the paper claims 0.8 + 0.79 s


def test_bad_input():
    g = LoopGains.symmetric(-1, -12, -1.5, -0.01)
    with pytest.raises(ValueError, match="T_l"):
        loop_spectrum(g, -0.1, 0.2, 100.0, 100.0)
    with pytest.raises(ValueError, match="A0"):
        dde_spectrum(np.ones((2, 3)), [])
    with pytest.raises(ValueError, match="tau"):
        dde_spectrum(np.eye(2), [(np.eye(2), -1.0)])


def test_mirror_vertices_share_spectrum():
    g = LoopGains.symmetric(-1, -50, -0.5, -0.01)
    a = loop_spectrum(g, 0.2, 0.5, 40.0, 900.0, -48.0, -53.0).abscissa
    b = loop_spectrum(g, 0.2, 0.5, 900.0, 40.0, -53.0, -48.0).abscissa
    assert a == pytest.approx(b, abs=1e-9)


def test_abscissa_grid_depends_on_round_trip():
    from teleop_drake.stability.spectrum import abscissa_grid

    grid = abscissa_grid(LoopGains.symmetric(-1, -50, -0.5, -0.01), [0.0, 0.4, 0.8], N=32)
    assert grid.shape == (3, 3)
    assert np.all(grid < 0)
    assert grid[0, 2] == pytest.approx(grid[1, 1], abs=1e-8) == grid[2, 0]


def test_collocation_converged_at_paper_and_long_delays():
    g = LoopGains.symmetric(-1, -50, -0.5, -0.01)
    for T in (0.8, 5.0):
        a = loop_spectrum(g, T, T, 1425.0, 1425.0, N=40).roots[:3]
        b = loop_spectrum(g, T, T, 1425.0, 1425.0, N=160).roots[:3]
        assert np.allclose(sorted(a, key=lambda z: (z.real, z.imag)), sorted(b, key=lambda z: (z.real, z.imag)),
                           atol=1e-8)
