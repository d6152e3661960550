"""Scenario files and config validation: one-line errors naming the field."""

import os
import shutil

import pytest

import teleop_drake
from teleop_drake.arm import ArmConfig
from teleop_drake.config import TeleopConfig, dump_config, load_config, scenario_names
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
    config.simulation.simulator.accuracy = 6e-5          # non-defaults survive the round trip
    config.forward_delay.profile = Sinusoid(mean=0.4, amplitude=0.2, frequency=0.1, phase=0.5)
    path = tmp_path / "c.yaml"
    path.write_text(dump_config(config))
    loaded = load_config(str(path))
    assert dump_config(loaded) == dump_config(config)
    assert loaded.simulation.simulator.accuracy == 6e-5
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


# --- another arm is one edit --------------------------------------------------------------------

THREE_LINK = os.path.join(os.path.dirname(teleop_drake.__file__), "models", "three_link_arm.urdf")


def _arm_dir(tmp_path):
    """A config directory with its own copy of the 3-link URDF beside it."""
    folder = tmp_path / "rig"
    (folder / "models").mkdir(parents=True)
    shutil.copy(THREE_LINK, folder / "models" / "arm.urdf")
    return folder


def test_model_file_is_relative_to_the_config_file(tmp_path, monkeypatch):
    folder = _arm_dir(tmp_path)
    (folder / "c.yaml").write_text("arm: {model_file: models/arm.urdf}\n")
    monkeypatch.chdir(tmp_path)                       # the working directory has no models/arm.urdf
    config = load_config(str(folder / "c.yaml"))
    assert config.arm.model_file == str(folder / "models" / "arm.urdf")


def test_model_file_relative_to_the_working_directory_only_is_an_error_naming_it(tmp_path, monkeypatch):
    folder = _arm_dir(tmp_path)
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "c.yaml").write_text("arm: {model_file: rig/models/arm.urdf}\n")
    monkeypatch.chdir(tmp_path)                       # rig/models/arm.urdf exists relative to the cwd
    with pytest.raises(ConfigError) as info:
        load_config(str(tmp_path / "elsewhere" / "c.yaml"))
    assert info.value.field == "arm.model_file"
    assert folder.exists()


def test_absolute_and_package_model_files_keep_working(tmp_path):
    for model in (THREE_LINK, "package://teleop_drake/models/three_link_arm.urdf"):
        (tmp_path / "c.yaml").write_text(f"arm: {{model_file: '{model}'}}\n")
        _, station = make_teleop_station(load_config(str(tmp_path / "c.yaml")))
        assert station.n == 3


def test_unknown_package_is_named(tmp_path):
    (tmp_path / "c.yaml").write_text("arm: {model_file: 'package://no_such_pkg_xyz/arm.urdf'}\n")
    with pytest.raises(ConfigError) as info:
        load_config(str(tmp_path / "c.yaml"))
    assert info.value.field == "arm.model_file"


def test_a_three_joint_arm_is_one_edit(tmp_path):
    """Only arm.model_file set: the initial state and both force tables take 3 entries."""
    folder = _arm_dir(tmp_path)
    (folder / "c.yaml").write_text("arm: {model_file: models/arm.urdf}\n")
    config = load_config(str(folder / "c.yaml"))
    _, station = make_teleop_station(config)
    assert station.n == 3
    assert config.initial.q_r == [0.1, 0.1, 0.1]
    assert config.initial.v_l == [0.0, 0.0, 0.0]
    assert {len(row) for row in config.human.values + config.environment.values} == {3}


def test_sized_force_tables_keep_the_papers_first_two_joints():
    config = TeleopConfig(arm=ArmConfig(model_file=THREE_LINK))       # in code: sized at the build
    make_teleop_station(config)
    assert config.human.values[2] == [0.4, 0.2, 0.0]
    assert config.environment.values[-1] == [0.1, 0.05, 0.0]


def test_sized_config_round_trips(tmp_path):
    folder = _arm_dir(tmp_path)
    (folder / "c.yaml").write_text("arm: {model_file: models/arm.urdf}\n")
    config = load_config(str(folder / "c.yaml"))
    (tmp_path / "dump.yaml").write_text(dump_config(config))
    assert dump_config(load_config(str(tmp_path / "dump.yaml"))) == dump_config(config)


@pytest.mark.parametrize("text,field", [
    ("initial: {q_r: [0.2, 0.1]}", "initial.q_r"),
    ("initial: {q_l: [0.0, 0.3]}", "initial.q_l"),
    ("human: {times: [0.0], values: [[0.2, 0.1]]}", "human.values[0]"),
    ("environment: {times: [0.0, 1.0], values: [[0.0, 0.0, 0.0], [0.1, 0.0]]}", "environment.values[1]"),
])
def test_a_set_value_of_the_wrong_size_names_the_field(tmp_path, text, field):
    folder = _arm_dir(tmp_path)
    (folder / "c.yaml").write_text(f"arm: {{model_file: models/arm.urdf}}\n{text}\n")
    with pytest.raises(ConfigError) as info:
        make_teleop_station(load_config(str(folder / "c.yaml")))
    assert info.value.field == field
    assert "3" in str(info.value)


def test_the_default_max_step_is_sized_to_a_short_delay_bound():
    """Left at its default (0.1 s), the max step becomes half the smaller delay bound h: a config with
    h = 0.15 s is valid without touching the integrator (the delay history is sampled at the steps)."""
    config = TeleopConfig()
    config.backward_delay.h, config.backward_delay.mu = 0.15, 0.1
    config.backward_delay.profile.t_min = 0.05
    config.validate()
    assert config.simulation.simulator.max_step_size == 0.075


def test_a_set_max_step_above_half_the_delay_bound_is_refused():
    config = TeleopConfig()
    config.backward_delay.h, config.backward_delay.mu = 0.15, 0.1
    config.backward_delay.profile.t_min = 0.05
    config.simulation.simulator.max_step_size = 0.09
    with pytest.raises(ConfigError, match="simulation.simulator.max_step_size"):
        config.validate()


def test_simulator_fields_are_the_installed_drakes(tmp_path):
    """The config layer takes SimulatorConfig's fields from the installed Drake's own schema (1.58 has
    no publish_every_time_step): every field round-trips through dump/load and pickle, and a key the
    installed Drake lacks is one line naming simulation.simulator.KEY, before any work."""
    import pickle

    from pydrake.systems.analysis import SimulatorConfig

    from teleop_drake.config import SIMULATOR_FIELDS, dump_config, load_config, simulator_fields
    from teleop_drake.errors import ConfigError

    assert set(SIMULATOR_FIELDS) == {k for k in dir(SimulatorConfig()) if not k.startswith("_")}
    config = load_config("scenario2")
    config.simulation.simulator.accuracy = 3e-5
    path = tmp_path / "c.yaml"
    path.write_text(dump_config(config))
    again = load_config(str(path))
    assert simulator_fields(again.simulation.simulator) == simulator_fields(config.simulation.simulator)
    assert simulator_fields(pickle.loads(pickle.dumps(config)).simulation.simulator) == \
        simulator_fields(config.simulation.simulator)
    bad = tmp_path / "bad.yaml"
    bad.write_text("simulation:\n  simulator:\n    accuracy: 1e-4\n    not_in_this_drake: false\n")
    with pytest.raises(ConfigError, match=r"^simulation\.simulator\.not_in_this_drake: not a field of this Drake"):
        load_config(str(bad))
