"""The gravity mismatch in the uncertain certificate (docs/theory.md §5.4).

The default certificate of the uncertain system carries the mismatch as a norm-bounded input in the s
rows (the coordinate change itself is tested in test_certificate.py).  Here: what a certificate with it
promises, checked on the delay spectrum of the linearised full loop with the mismatch as a position
stiffness, and that the input can break a certificate.
"""

import dataclasses as dc

import numpy as np

from teleop_drake.gains import load_gains
from teleop_drake.stability.certificate import certify
from teleop_drake.stability.model import LoopGains, gravity_mismatch_dde
from teleop_drake.stability.spectrum import dde_spectrum
from teleop_drake.stability.uncertainty import default_uncertainty


def test_certified_with_gravity_means_stable_for_sampled_stiffness():
    """The default gains carry a global uncertain certificate with ||K_g|| <= gamma_g; the linearised
    full loop with random K_g of norm <= gamma_g, random non-commuting inverse inertias in the box and
    random constant delays keeps exactly n zero roots (the equilibrium set survives) and all others
    in Re s < 0.  Tolerance: zero roots |s| < 1e-7 (1 + ||A||), collocation N = 40."""
    unc = default_uncertainty()
    res = certify(GAINS_DEFAULT, "global", uncertain=True, unc=unc)
    assert res.certified, res.summary()
    assert any("gravity mismatch" in a and "norm-bounded" in a for a in res.assumptions)
    gamma = unc.gravity_gradient
    a, b = unc.theta_range(True)
    rng = np.random.default_rng(11)
    n = 2
    for _ in range(6):
        thetas, ks = [], []
        for _side in range(2):
            Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
            thetas.append(Q @ np.diag(rng.uniform(a, b, n)) @ Q.T)
            K = rng.normal(size=(n, n))
            ks.append(gamma * rng.uniform(0.2, 1.0) * K / np.linalg.norm(K, 2))
        T_l, T_r = rng.uniform(0.0, 0.8, 2)
        a0, a_tl, a_tr = gravity_mismatch_dde(GAINS_DEFAULT, thetas[0], thetas[1], ks[0], ks[1], n=n)
        scale = np.ones(6 * n)
        scale[2 * n:3 * n] = scale[5 * n:6 * n] = 1.0 / np.sqrt(b)
        sp = dde_spectrum(a0, [(a_tl, T_l), (a_tr, T_r)], N=40, balance_scale=scale)
        assert len(sp.structural) == n, sp.structural
        assert sp.abscissa < 0, (sp.abscissa, T_l, T_r)


def test_gravity_bound_can_break_a_certificate():
    """The channel bites: a set certified (per joint) with gamma_g = 0 loses it at a large gamma_g."""
    unc = default_uncertainty()
    g = LoopGains.symmetric(-3, -200, -0.05, -0.3)
    assert certify(g, "global-scalar", uncertain=True, unc=dc.replace(unc, gravity_gradient=0.0)).certified
    assert not certify(g, "global-scalar", uncertain=True, unc=dc.replace(unc, gravity_gradient=0.5)).certified


GAINS_DEFAULT = LoopGains.from_preset(load_gains("certified-robust"))
