"""Bad input answered with the project's one-line error, never a traceback (property-based).

Random YAML documents and field values go through the config loader and through the CLI's
``simulate --dry-run`` (which loads, validates and builds the station, then stops).  The only
exception allowed is ConfigError; the CLI returns 0 or 2 and prints at most one error line.
"""

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from teleop_drake.cli import main
from teleop_drake.config import TeleopConfig, load_config
from teleop_drake.errors import ConfigError
from teleop_drake.station import make_teleop_station

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=8)
FIELDS = {
    "controller": values, "gains": values, "name": values,
    "arm": st.dictionaries(st.sampled_from(["m1", "m2", "l1", "l2", "mass_uncertainty", "model_file", "g"]), values, max_size=3),
    "forward_delay": st.dictionaries(st.sampled_from(["h", "mu", "profile"]), values, max_size=3),
    "human": st.dictionaries(st.sampled_from(["times", "values", "stiffness", "damping"]), values, max_size=3),
    "initial": st.dictionaries(st.sampled_from(["q_l", "v_l", "q_r", "v_r"]), values, max_size=3),
    "simulation": st.dictionaries(st.sampled_from(["duration", "seed", "q_bound", "v_bound", "log_period",
                                                   "wall_time_limit", "simulator"]), values, max_size=3),
    "params": st.dictionaries(st.sampled_from(["pd", "pd_gravity"]), values, max_size=2),
}
documents = st.fixed_dictionaries({}, optional=FIELDS)


def _yaml(value) -> str:
    """A YAML flow rendering that keeps NaN/inf and odd strings as YAML sees them."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return ".nan" if math.isnan(value) else (".inf" if value > 0 else "-.inf") if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_yaml(v) for v in value) + "]"
    return "{" + ", ".join(f"{_yaml(str(k))}: {_yaml(v)}" for k, v in value.items()) + "}"


def _load_and_build(path):
    config = load_config(path)
    config.simulation.duration = min(config.simulation.duration, 1.0)
    make_teleop_station(config)


@SETTINGS
@given(doc=documents)
def test_random_documents_give_a_config_or_a_config_error(tmp_path, doc):
    path = tmp_path / "random.yaml"
    path.write_text("\n".join(f"{k}: {_yaml(v)}" for k, v in doc.items()) + "\n")
    try:
        _load_and_build(str(path))
    except ConfigError as exc:
        assert "\n" not in str(exc)


@SETTINGS
@given(data=st.binary(max_size=64))
def test_random_bytes_give_a_config_error(tmp_path, data):
    path = tmp_path / "bytes.yaml"
    path.write_bytes(data)
    try:
        load_config(str(path))
    except ConfigError as exc:
        assert "\n" not in str(exc)


@SETTINGS
@given(duration=st.text(max_size=6) | st.floats().map(repr), seed=st.text(max_size=6) | st.integers().map(str),
       controller=st.text(max_size=6) | st.sampled_from(["ida-pbc", "pd", "pd-gravity"]))
def test_cli_options_answer_in_one_line(tmp_path, capsys, duration, seed, controller):
    argv = ["simulate", "--dry-run", "--quiet", "--out", str(tmp_path / "o"), "--duration", duration,
            "--seed", seed, "--controller", controller]
    try:
        code = main(argv)
    except SystemExit as exc:          # argparse's own type/choice errors: usage + one error line, exit 2
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code in (0, 2)
    assert not any("Traceback" in line for line in err)
    if code == 2:
        assert err[-1].startswith("teleop-drake")


@pytest.mark.parametrize("text,field", [
    ('simulation: {duration: "abc"}', "config"),
    ("gains: !GainPreset {local: {damping: [abc]}}", "config"),
    ("forward_delay: {profile: !Gaussian {}}", "config"),
    ("simulation: {simulator: {max_step_size: 100}}", "simulation.simulator.max_step_size"),
    ("simulation: {seed: -1}", "simulation.seed"),
    ("simulation: {duration: 1.0e9}", "simulation.duration"),
    ("controller: lqr", "controller"),
    ("- a\n- b", "config"),
    ("a: [", "config"),
])
def test_reported_bad_inputs_name_the_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        _load_and_build(str(path)) if field != "simulation.duration" else make_teleop_station(load_config(str(path)))
    assert info.value.field == field
    assert "\n" not in str(info.value)


def test_string_gain_value_is_a_field_error(tmp_path):
    path = tmp_path / "g.yaml"
    path.write_text('local: {damping: ["x"]}\n')
    config = TeleopConfig(gains=str(path))
    with pytest.raises(ConfigError) as info:
        make_teleop_station(config)
    assert "gains" in info.value.field


def test_unwritable_or_file_out_is_refused_before_simulating(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert main(["simulate", "--duration", "0.5", "--quiet", "--out", str(blocker)]) == 3
    assert "not a directory" in capsys.readouterr().err


def test_two_runs_cannot_share_an_output_directory(tmp_path):
    from teleop_drake.outputs import OutputError, open_output_dir

    with open_output_dir(str(tmp_path)):
        with pytest.raises(OutputError, match="in use"):
            open_output_dir(str(tmp_path))
    open_output_dir(str(tmp_path)).close()        # released: usable again


def test_a_null_tagged_union_names_its_first_null_field(tmp_path):
    """``profile: null`` fills the tagged union with None fields (found by the random documents
    above): one line naming the field, not a TypeError in validation."""
    path = tmp_path / "null.yaml"
    path.write_text("forward_delay:\n  profile: null\n")
    with pytest.raises(ConfigError, match=r"forward_delay\.profile\.t_min: needs a value, got null"):
        load_config(str(path))
