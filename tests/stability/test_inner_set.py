"""The certificate's inertia set tested from the inside (docs/theory.md §5.6, stability/inner_set.py):
an unstable member of the sampled set is a "not certified" no enclosure changes."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from teleop_drake.cli import main
from teleop_drake.gains import load_gains
from teleop_drake.stability.inner_set import (UNSTABLE_ABSCISSA, sampled_inverse_inertia, spectral_refutation)
from teleop_drake.stability.model import LoopGains, full_dde
from teleop_drake.stability.spectrum import loop_spectrum
from teleop_drake.stability.uncertainty import DelayBounds, compute_uncertainty

PANDA_GAINS = LoopGains.from_preset(load_gains("panda"), 7)


def _method_of_steps_growth(gains, theta_l, theta_r, T, t_end, dt):
    """Growth rate of |X| of the one-joint loop x' = A0 x + A_l x(t - T) + A_r x(t - T) (eqs. (38)-(39))
    by RK4 on a grid that holds the delay exactly (the delayed values linearly interpolated at the
    half steps): an integration independent of the collocation spectrum."""
    a0, a_l, a_r = full_dde(gains, theta_l, theta_r)
    ad = a_l + a_r
    k = int(round(T / dt))
    steps = int(round(t_end / dt))
    hist = np.zeros((steps + k + 1, a0.shape[0]))
    hist[: k + 1] = np.array([1.0, 0.0, 0.3, 0.2, 0.0, -0.1])  # constant initial function
    for i in range(k, k + steps):
        x = hist[i]
        d0, d1 = hist[i - k], hist[i - k + 1]
        dm = 0.5 * (d0 + d1)
        f = lambda y, d: a0 @ y + ad @ d  # noqa: E731
        k1 = f(x, d0)
        k2 = f(x + 0.5 * dt * k1, dm)
        k3 = f(x + 0.5 * dt * k2, dm)
        k4 = f(x + dt * k3, d1)
        hist[i + 1] = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    norms = np.linalg.norm(hist[k:], axis=1)
    t = np.arange(len(norms)) * dt
    # the envelope's slope over the second half: max |X| per oscillation window, then a line fit
    half = t > t_end / 2
    win = int(round(0.2 / dt))
    idx = np.arange(np.argmax(half), len(norms) - win, win)
    env = np.array([np.log(norms[i:i + win].max()) for i in idx])
    return float(np.polyfit(t[idx], env, 1)[0])


def test_the_refuting_root_grows_as_a_direct_integration_of_the_same_loop_does():
    """The Panda's refuting member (joint 2 at the sampled theta_max, T = 0.05 s): the collocation root's
    real part against the growth rate of a method-of-steps RK4 integration, within 3 %."""
    g = PANDA_GAINS.joint(1)
    theta = 227.0
    sp = loop_spectrum(g, 0.05, 0.05, theta, theta)
    assert sp.abscissa > 5
    growth = _method_of_steps_growth(g, theta, theta, 0.05, 3.0, 0.05 / 100)
    assert growth == pytest.approx(sp.abscissa, rel=0.03)


def test_a_diagonal_member_splits_into_the_joints_loops():
    """The 7-joint loop at diagonal theta with the Panda's diagonal gains has the joints' spectra: its
    rightmost root equals the rightmost of the seven one-joint loops."""
    rng = np.random.default_rng(3)
    th_l, th_r = rng.uniform(0.5, 40.0, 7), rng.uniform(0.5, 40.0, 7)
    full = loop_spectrum(PANDA_GAINS, 0.1, 0.12, np.diag(th_l), np.diag(th_r), n=7)
    parts = [loop_spectrum(PANDA_GAINS.joint(j), 0.1, 0.12, th_l[j], th_r[j]) for j in range(7)]
    assert full.abscissa == pytest.approx(max(p.abscissa for p in parts), abs=1e-6)


@pytest.mark.parametrize("model", ["", "three_link_arm.urdf"])
def test_the_sampled_range_lies_inside_the_rigorous_enclosure(model):
    """The set the refutation tests is inside every enclosure: here, inside the rigorous one."""
    import os

    import teleop_drake
    from teleop_drake.arm import ArmConfig, make_arm_plant

    arm = ArmConfig(model_file=os.path.join(os.path.dirname(teleop_drake.__file__), "models", model)) if model \
        else ArmConfig()
    inner = sampled_inverse_inertia(make_arm_plant(arm), samples=300)
    enc = compute_uncertainty(arm).theta_nominal
    assert enc[0] <= inner.theta[0] < inner.theta[1] <= enc[1]
    # and close to it: the sample reaches the enclosure's range within 5 % at each end
    assert inner.theta[0] <= 1.05 * enc[0] and inner.theta[1] >= 0.95 * enc[1]


@pytest.mark.parametrize("preset", ["certified", "certified-robust"])
def test_a_set_the_certificate_proves_has_no_unstable_member(preset):
    """Sets the global certificate proves (the 2-link arm's range at the paper's delays): the inside
    test finds nothing, as it must."""
    from teleop_drake.stability.certificate import certify

    gains = LoopGains.from_preset(load_gains(preset), 2)
    d = DelayBounds()
    unc = compute_uncertainty()
    assert certify(gains, "global", d, unc=unc).certified
    assert spectral_refutation(gains, d, unc.theta_nominal) is None


def test_a_gain_set_with_an_unstable_corner_is_refuted_at_that_corner():
    """A scalar set whose loop is unstable at theta_max (a stiff coupling through a light inertia) is
    refuted there, with the root the spectrum gives at that corner."""
    gains = LoopGains.symmetric(-1.0, -1.0, -30.0, -6.0)
    d = DelayBounds(0.3, 0.3, 0.5, 0.5)
    ref = spectral_refutation(gains, d, (1.0, 100.0))
    assert ref is not None and ref.root.real > UNSTABLE_ABSCISSA and ref.residual < 1e-8
    worst = max(loop_spectrum(gains, f * 0.3, f * 0.3, a, b).abscissa
                for f in (0.25, 0.5, 0.75, 1.0) for a, b in itertools.product((1.0, 100.0), repeat=2))
    assert ref.root.real == pytest.approx(worst, rel=1e-9)


def test_the_panda_is_not_certified_with_the_failing_member(capsys):
    """`stability check --scenario panda`: exit 1, the unstable member named (joint, theta, delays,
    root), the arm's own start-pose abscissa beside it; `--rig` keeps the one-line reason (exit 2)."""
    code = main(["stability", "check", "--scenario", "panda"])
    out = capsys.readouterr().out
    assert code == 1
    line = next(x for x in out.splitlines() if x.startswith("global certificate: NOT certified"))
    assert "joint 2's loop at constant delays" in line and "whatever its enclosure" in line
    assert "start pose" in out and "scenario: NOT covered" in out
    code = main(["stability", "check", "--scenario", "panda", "--rig"])
    err = [x for x in capsys.readouterr().err.strip().splitlines() if "WARNING:drake" not in x]
    assert code == 2 and len(err) == 1 and "no rigorous enclosure for a 7-joint arm" in err[0]
