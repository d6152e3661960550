"""The shipped presets pass what their certificate text claims (re-run, not trusted), on the box their
``system`` metadata names."""

import pytest

from teleop_drake.config import TeleopConfig
from teleop_drake.gains import load_gains
from teleop_drake.stability.certificate import certify
from teleop_drake.stability.model import LoopGains
from teleop_drake.stability.spectrum import vertex_spectra


@pytest.mark.parametrize("name,system", [("certified", "nominal"), ("certified-uncertain", "uncertain"),
                                         ("damped", "nominal"), ("paper", "nominal"),
                                         ("paper-uncertain", "uncertain"), ("certified-uncertain-rigorous", "uncertain")])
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
    assert any("NOT covered: the gravity mismatch" in a for a in res.assumptions)
    assert vertex_spectra(g, 0.8, 0.79, uncertain=True).abscissa < 0


def test_rigorous_uncertain_preset_globally_certified():
    """certified-uncertain-rigorous: the global 2x2 certificate with the matrix mismatch as norm-bounded
    inputs at +-10 % masses (docs/theory.md §5.2), the speed bound proved on a sublevel set."""
    preset = load_gains("certified-uncertain-rigorous")
    g = LoopGains.from_preset(preset)
    res = certify(g, "global", uncertain=preset.system == "uncertain")
    assert res.certified
    assert res.sublevel["c_star"] > 0
    assert res.sublevel["max_equal_offset_rad"] > 0
    assert vertex_spectra(g, 0.8, 0.79, uncertain=True).abscissa < 0
