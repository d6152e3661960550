"""The shipped presets pass what their certificate text claims (re-run, not trusted), on the box their
``system`` metadata names."""

import dataclasses as dc

import pytest

from teleop_drake.config import TeleopConfig
from teleop_drake.gains import load_gains
from teleop_drake.stability.certificate import certify
from teleop_drake.stability.model import LoopGains
from teleop_drake.stability.spectrum import vertex_spectra
from teleop_drake.stability.uncertainty import default_uncertainty


@pytest.mark.parametrize("name,system", [("certified", "nominal"), ("certified-uncertain", "uncertain"),
                                         ("damped", "nominal"), ("paper", "nominal"),
                                         ("paper-uncertain", "uncertain"), ("certified-uncertain-rigorous", "uncertain"),
                                         ("certified-robust", "uncertain"), ("scenario2-covered", "uncertain")])
def test_presets_state_their_system(name, system):
    assert load_gains(name).system == system


def test_certified_nominal_preset():
    preset = load_gains("certified")
    g = LoopGains.from_preset(preset)
    strength = preset.certificate.split()[0]
    assert strength in ("global", "frozen")
    assert certify(g, strength).certified
    assert vertex_spectra(g, 0.8, 0.79).abscissa < 0


def test_default_preset_frozen_certified_and_spectrum():
    """The gains simulate runs: frozen certificate on the uncertain box with the norm-bounded model."""
    preset = load_gains(TeleopConfig().gains)
    g = LoopGains.from_preset(preset)
    uncertain = preset.system == "uncertain"
    assert uncertain
    res = certify(g, "frozen", uncertain=uncertain)
    assert res.certified
    assert any("norm-bounded" in a for a in res.assumptions)
    assert any("gravity mismatch" in a and "norm-bounded input" in a for a in res.assumptions)
    assert vertex_spectra(g, 0.8, 0.79, uncertain=True).abscissa < 0


def test_robust_preset_globally_certified():
    """certified-robust: the global 2x2 certificate with the matrix mismatch and the gravity-mismatch
    gradient as norm-bounded inputs at +-10 % masses (docs/theory.md §5.2, §5.4), the speed bound
    proved on a sublevel set."""
    preset = load_gains("certified-robust")
    g = LoopGains.from_preset(preset)
    res = certify(g, "global", uncertain=preset.system == "uncertain")
    assert res.certified
    assert res.sublevel["c_star"] > 0
    assert res.sublevel["max_equal_offset_rad"] > 0
    assert vertex_spectra(g, 0.8, 0.79, uncertain=True).abscissa < 0


def test_rigorous_preset_certified_only_without_gravity():
    """certified-uncertain-rigorous keeps what its text claims (global, gravity mismatch not covered)
    and loses it once the gravity gradient is included (docs/theory.md §5.4)."""
    g = LoopGains.from_preset(load_gains("certified-uncertain-rigorous"))
    unc = default_uncertainty()
    assert certify(g, "global", uncertain=True, unc=dc.replace(unc, gravity_gradient=0.0)).certified
    assert not certify(g, "global", uncertain=True, unc=unc).certified


def test_certified_uncertain_preset_is_frozen_only_as_its_text_says():
    """certified-uncertain (the 192-set synthesis' uncertain pick) claims the frozen certificate and no
    global one on the uncertain box with the gravity input; both halves are re-run."""
    preset = load_gains("certified-uncertain")
    assert preset.certificate.startswith("frozen certificate")
    assert "no global" in preset.certificate
    g = LoopGains.from_preset(preset)
    assert certify(g, "frozen", uncertain=True).certified
    assert not certify(g, "global", uncertain=True).certified


def test_scenario2_covered_preset_abscissa_as_its_text_says():
    """scenario2-covered: converges at the delay bounds, but slower than a default may (abscissa > -0.15 1/s);
    its scenario certificate is checked in tests/stability/test_scenario.py."""
    g = LoopGains.from_preset(load_gains("scenario2-covered"))
    abscissa = vertex_spectra(g, 0.8, 0.79, uncertain=True).abscissa
    assert -0.15 < abscissa < 0
    assert f"{abscissa:.3f}" in load_gains("scenario2-covered").description
