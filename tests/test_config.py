"""Scenario files and config validation: one-line errors naming the field."""

import pytest

from teleop_drake.config import dump_config, load_config, scenario_names
from teleop_drake.delay_profiles import Sinusoid
from teleop_drake.station import make_teleop_station
from teleop_drake.errors import ConfigError
from teleop_drake.gains import load_gains, preset_names


def test_shipped_scenarios_load_with_the_paper_defaults():
    assert {"scenario1", "scenario2", "payload"} <= set(scenario_names())
    s1, s2, pl = (load_config(n) for n in ("scenario1", "scenario2", "payload"))
    assert s1.human.stiffness == [1.0]
    assert s1.environment.damping == [1.0]
    assert s2.human.stiffness == [0.0]
    assert s2.environment.damping == [0.0]
    assert pl.payload.enabled
    assert pl.payload.mass == 0.08
    assert pl.simulation.duration == 140
    for c in (s1, s2):
        assert (c.forward_delay.h, c.forward_delay.mu, c.backward_delay.h, c.backward_delay.mu) == (0.8, 0.72, 0.79, 0.75)
        assert c.initial.q_l == [0, 0]
        assert c.initial.q_r == [0.1, 0.1]
        assert c.gains == "certified-robust"


def test_config_round_trips_through_yaml(tmp_path):
    config = load_config("scenario1")
    config.simulation.simulator.accuracy = 7e-5          # non-defaults survive the round trip
    config.forward_delay.profile = Sinusoid(mean=0.4, amplitude=0.2, frequency=0.1, phase=0.5)
    path = tmp_path / "c.yaml"
    path.write_text(dump_config(config))
    loaded = load_config(str(path))
    assert dump_config(loaded) == dump_config(config)
    assert loaded.simulation.simulator.accuracy == 7e-5
    assert loaded.forward_delay.profile == config.forward_delay.profile


def _write(tmp_path, text):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("text,field", [
    ("arm: {m1: -0.11}", "arm.m1"),
    ("forward_delay: {mu: 1.0}", "forward_delay.mu"),
    ("backward_delay: {h: 0.0}", "backward_delay.h"),
    ("controller: lqr", "controller"),
    ("simulation: {duration: -1}", "simulation.duration"),
])
def test_bad_values_name_the_field(tmp_path, text, field):
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, text))
    assert info.value.field == field
    assert "\n" not in str(info.value)


def test_unknown_key_is_named(tmp_path):
    with pytest.raises(ConfigError, match="frobnicate"):
        load_config(_write(tmp_path, "simulation: {frobnicate: 3}"))


def test_wrong_matrix_shape_is_named(tmp_path):
    config = load_config(_write(tmp_path, "human: {stiffness: [1.0, 2.0, 3.0]}"))
    with pytest.raises(ConfigError) as info:
        make_teleop_station(config)
    assert info.value.field == "human.stiffness"
    config = load_config(_write(tmp_path, "initial: {q_r: [0.1]}"))
    with pytest.raises(ConfigError) as info:
        make_teleop_station(config)
    assert info.value.field == "initial.q_r"


def test_gain_presets_of_the_paper_are_table_II_as_printed():
    assert {"paper", "paper-uncertain", "damped"} <= set(preset_names())
    assert load_gains("paper").paper_table() == {"f21": [-1.0], "f22": [-12.0], "f23": [-1.5], "f24": [-0.01],
                                                 "f55": [-1.0], "f56": [-12.0], "f57": [-1.5], "f58": [-0.01]}
    assert load_gains("paper-uncertain").local.position == [-1.3]
    with pytest.raises(ConfigError, match="unknown preset"):
        load_gains("nonesuch")
