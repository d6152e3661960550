"""The synthesised presets pass what their certificate text claims (re-run, not trusted)."""

import pytest

from teleop_drake.gains import load_gains, preset_names
from teleop_drake.stability.certificate import certify
from teleop_drake.stability.model import LoopGains
from teleop_drake.stability.spectrum import vertex_spectra


def _gains(name):
    if name not in preset_names():
        pytest.skip(f"preset {name} not synthesised")
    preset = load_gains(name)
    return preset, LoopGains.from_preset(preset)


def test_certified_nominal_preset():
    preset, g = _gains("certified")
    strength = preset.certificate.split()[0]
    assert strength in ("global", "frozen")
    assert certify(g, strength).certified
    assert vertex_spectra(g, 0.8, 0.79).abscissa < 0


@pytest.mark.slow
def test_certified_uncertain_preset():
    preset, g = _gains("certified-uncertain")
    strength = preset.certificate.split()[0]
    assert certify(g, strength, uncertain=True).certified
    assert vertex_spectra(g, 0.8, 0.79, uncertain=True).abscissa < 0


def test_certified_uncertain_preset_frozen_and_spectrum():
    _, g = _gains("certified-uncertain")
    assert certify(g, "frozen", uncertain=True).certified
    assert vertex_spectra(g, 0.8, 0.79, uncertain=True).abscissa < 0
