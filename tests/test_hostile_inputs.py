"""Hostile inputs by class, generated (Hypothesis): every file input (binary, empty, truncated, of
another kind, of the wrong size for the arm) and every numeric option or field (nan, ±inf, negative,
zero, tiny, huge) gets a one-line ``teleop-drake: error:`` naming the option or field it came from
(exit 2; 3 for an output directory), never a traceback, an abort or a silent default.

Fast by design: nothing simulates.  ``simulate --dry-run`` loads, validates and builds the station;
the commands without a dry run get an ``--out`` that is a file, so a valid input reaches the output
check (exit 3) and stops there; the other inputs go through their load functions.
"""

import argparse
import os

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from teleop_drake.cli import main
from teleop_drake.errors import ConfigError
from teleop_drake.gains import GAINS_DIR
from teleop_drake.teleop import read_operator_file

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
SDF = (GAINS_DIR.parent.parent / "models" / "two_link_arm.sdf").read_text()   # a template: not a valid model as is
VALID = {
    "config": "simulation: {duration: 5.0}\nforward_delay: {h: 0.8, mu: 0.5}\n",
    "gains": (GAINS_DIR / "damped.yaml").read_text(),
    "operator": "time,q1,q2\n0,0,0\n1,0.1,0.2\n2,0.2,0.1\n",
    "delay": "time,delay\n0,0.3\n1,0.35\n2,0.3\n",
    "model": ('<?xml version="1.0"?>\n<robot name="one"><link name="world"/><link name="a"><inertial><mass value="0.1"/>'
              '<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>'
              '<joint name="j" type="revolute"><parent link="world"/><child link="a"/><axis xyz="0 0 1"/>'
              '<limit lower="-3" upper="3" effort="1" velocity="10"/></joint><link name="tip"/>'
              '<joint name="t" type="fixed"><parent link="a"/><child link="tip"/></joint></robot>\n'),
}
#: A file of the wrong size for the 2-DOF arm, per input.
WRONG_SIZE = {
    "config": "initial: {q_l: [0.0, 0.0, 0.0]}\n",
    "gains": "local: {position: [-1, -1, -1]}\nremote: {position: [-1, -1, -1]}\n",
    "operator": "time,q1,q2,q3\n0,0,0,0\n1,0.1,0.1,0.1\n",
    "delay": "time,delay\n0,0.3,0.1\n1,0.35,0.1\n",
    "model": None,      # a model has its own size (n is read from it)
}


def _file_class(kind):
    """(class, bytes) of a hostile file for input ``kind``."""
    valid = VALID[kind].encode()
    others = [v.encode() for k, v in VALID.items() if k != kind]
    classes = [st.tuples(st.just("binary"), st.binary(min_size=1, max_size=64).map(lambda b: b"\xff\xfe" + b)),
               st.tuples(st.just("empty"), st.sampled_from([b"", b"\n", b"   \n", b"# a comment\n"])),
               st.tuples(st.just("truncated"), st.integers(1, len(valid) - 1).map(lambda k: valid[:k])),
               st.tuples(st.just("wrong format"), st.sampled_from(others + [SDF.encode()]))]
    if WRONG_SIZE[kind]:
        classes.append(st.tuples(st.just("wrong size"), st.just(WRONG_SIZE[kind].encode())))
    return st.one_of(classes)


def _cli(argv, capsys):
    """Exit code and stderr lines of the CLI, in process (argparse's own errors included)."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err.strip().splitlines()


def _assert_one_line_error(code, err, name, allowed=(2,)):
    assert code in allowed, err
    assert not any("Traceback" in line for line in err)
    assert err[-1].startswith("teleop-drake: error: ") or err[-1].startswith("teleop-drake") and "error:" in err[-1]
    assert name in err[-1], err[-1]


# --------------------------------------------------------------------------- file inputs

@SETTINGS
@given(case=_file_class("config"))
def test_hostile_config_file(tmp_path, capsys, case):
    kind, data = case
    path = tmp_path / "c.yaml"
    path.write_bytes(data)
    code, err = _cli(["simulate", "--dry-run", "--config", str(path), "--out", str(tmp_path / "o")], capsys)
    if kind == "empty":
        assert code == 0                                   # an empty config is every default
    elif code != 0:                                        # a truncated file may still be a valid config
        _assert_one_line_error(code, err, "")
        assert kind != "binary" or "config" in err[-1]


@SETTINGS
@given(case=_file_class("gains"))
def test_hostile_gains_file(tmp_path, capsys, case):
    kind, data = case
    path = tmp_path / "g.yaml"
    path.write_bytes(data)
    code, err = _cli(["simulate", "--dry-run", "--gains", str(path), "--out", str(tmp_path / "o")], capsys)
    if kind in ("empty", "binary", "wrong size", "wrong format"):
        _assert_one_line_error(code, err, "gains")         # never a silent default gain set
    elif code != 0:
        _assert_one_line_error(code, err, "gains")


@SETTINGS
@given(case=_file_class("model"))
def test_hostile_model_file(tmp_path, capsys, case):
    kind, data = case
    model = tmp_path / "arm.urdf"
    model.write_bytes(data)
    config = tmp_path / "c.yaml"
    config.write_text(f"arm: {{model_file: {model}}}\n")
    code, err = _cli(["simulate", "--dry-run", "--config", str(config), "--out", str(tmp_path / "o")], capsys)
    _assert_one_line_error(code, err, "arm.")             # every hostile model: not even a truncated one loads


@SETTINGS
@given(case=_file_class("model"))
def test_hostile_model_file_in_stability_config(tmp_path, case):
    from teleop_drake.stability.cli import resolve_inputs

    kind, data = case
    model = tmp_path / "arm.urdf"
    model.write_bytes(data)
    config = tmp_path / "c.yaml"
    config.write_text(f"arm: {{model_file: {model}}}\n")
    args = argparse.Namespace(config=str(config), gains="damped", h=None, mu=None, constant_delay=False, system=None)
    with pytest.raises(ConfigError) as info:               # a field error, not "numerically inconclusive"
        resolve_inputs(args)
    assert info.value.field.startswith("arm.")


@SETTINGS
@given(case=_file_class("operator"))
def test_hostile_operator_file(tmp_path, case):
    kind, data = case
    path = tmp_path / "trace.csv"
    path.write_bytes(data)
    try:
        times, targets = read_operator_file(str(path), 2, [-3.0, -3.0], [3.0, 3.0])
    except ConfigError as exc:
        assert exc.field == "--operator"
        assert "\n" not in str(exc)
    else:
        assert kind == "truncated"                         # a cut after a whole row is still a trace
        assert targets.shape == (len(times), 2)


@SETTINGS
@given(case=_file_class("gains"))
def test_hostile_gains_file_in_reproduce_is_refused_before_any_run(tmp_path, capsys, case):
    kind, data = case
    path = tmp_path / "g.yaml"
    path.write_bytes(data)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, err = _cli(["reproduce", "--quick", "--quiet", "--gains", str(path), "--out", str(blocker)], capsys)
    if code == 3:                                           # valid: it reached the output check, no run started
        assert kind == "truncated"
    else:
        _assert_one_line_error(code, err, "--gains")


# --------------------------------------------------------------------------- numbers

HOSTILE_NUMBERS = st.sampled_from([float("nan"), float("inf"), float("-inf"), -1.5, 0.0, 1e-300, 1e300])
CONFIG_NUMBERS = [
    ("simulation.duration",), ("simulation.q_bound",), ("simulation.v_bound",), ("simulation.log_period",),
    ("simulation.wall_time_limit",), ("simulation.min_realtime_factor",), ("simulation.simulator.accuracy",),
    ("simulation.simulator.max_step_size",), ("simulation.simulator.target_realtime_rate",),
    ("arm.m1",), ("arm.m2",), ("arm.l1",), ("arm.l2",), ("arm.mass_uncertainty",),
    ("forward_delay.h",), ("forward_delay.mu",), ("backward_delay.h",), ("backward_delay.mu",),
    ("payload.mass",), ("payload.t_on",), ("human.stiffness", "list"), ("human.damping", "list"),
    ("environment.stiffness", "list"), ("environment.damping", "list"), ("initial.q_r", "pair"),
    ("human.times", "times"),
]


def _nested(field: str, value) -> dict:
    doc = value
    for key in reversed(field.split(".")):
        doc = {key: doc}
    return doc


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(entry=st.sampled_from(CONFIG_NUMBERS), value=HOSTILE_NUMBERS)
def test_hostile_number_in_a_config_names_its_field(tmp_path, capsys, entry, value):
    field, *shape = entry
    shaped = {"list": [value], "pair": [value, 0.1], "times": [0.0, value, 3.0]}.get(shape[0] if shape else "", value)
    doc = _nested(field, shaped)
    if field == "human.times":
        doc["human"]["values"] = [[0.0, 0.0]] * 3
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(doc))
    code, err = _cli(["simulate", "--dry-run", "--config", str(path), "--out", str(tmp_path / "o")], capsys)
    if value != value or abs(value) == float("inf"):
        assert code == 2                                   # a non-finite number is never a valid setting
    if code != 0:
        _assert_one_line_error(code, err, "")
        parent, leaf = field.rsplit(".", 1)
        named = err[-1].split("error: ", 1)[1].split(":", 1)[0]
        # the field itself, or a constraint between siblings that names it (e.g. t_min <= h = ...)
        assert named == field or named.startswith(parent + ".") and f"{leaf} = " in err[-1], err[-1]


TELEOP_NUMBERS = ["--duration", "--connect-timeout", "--hand-stiffness", "--hand-damping"]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(TELEOP_NUMBERS), value=HOSTILE_NUMBERS)
def test_hostile_number_in_a_teleop_option_names_it(tmp_path, capsys, option, value):
    trace = tmp_path / "trace.csv"
    trace.write_text(VALID["operator"])
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, err = _cli(["teleop", "--headless", "--operator", str(trace), option, repr(value), "--out", str(blocker)],
                     capsys)
    if code == 3:                                           # accepted: it reached the output check, no session
        assert value == value and abs(value) != float("inf") and value >= 0
    else:
        _assert_one_line_error(code, err, option)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(["--duration", "--seed"]), value=HOSTILE_NUMBERS)
def test_hostile_number_in_a_simulate_option_names_it(tmp_path, capsys, option, value):
    text = repr(value) if option == "--duration" else repr(int(value)) if value == value and abs(value) < 1e20 else repr(value)
    code, err = _cli(["simulate", "--dry-run", option, text, "--out", str(tmp_path / "o")], capsys)
    if code != 0:
        _assert_one_line_error(code, err, option)


@pytest.mark.parametrize("option,value", [("--runs", "-1"), ("--workers", "0"), ("--runs", "nan"), ("--workers", "inf")])
def test_hostile_number_in_a_reproduce_option_names_it(tmp_path, capsys, option, value):
    code, err = _cli(["reproduce", "--quick", option, value, "--out", str(tmp_path)], capsys)
    _assert_one_line_error(code, err, option)


@SETTINGS
@given(case=_file_class("gains"))
def test_hostile_gains_file_in_stability(tmp_path, case):
    from teleop_drake.stability.cli import _load_preset

    kind, data = case
    path = tmp_path / "g.yaml"
    path.write_bytes(data)
    try:
        _load_preset(str(path))
    except ConfigError as exc:
        assert exc.field.startswith("gains")
        assert "\n" not in str(exc)
    else:
        assert kind in ("truncated", "wrong size")          # sizes are checked against the arm later


@SETTINGS
@given(data=st.one_of(st.binary(max_size=64), st.sampled_from([b"", b"\x80\x04N.", b"\x80\x04]\x94."])))
def test_hostile_saved_runs_file(tmp_path, data):
    from teleop_drake.outputs import OutputError
    from teleop_drake.study.pipeline import RUNS_FILE, load_runs

    (tmp_path / RUNS_FILE).write_bytes(data)
    with pytest.raises(OutputError) as info:
        load_runs(str(tmp_path))
    assert "\n" not in str(info.value)


def test_an_integrator_that_fails_with_the_state_bounded_is_not_divergence(monkeypatch):
    """An accuracy beyond double precision collapses the steps at once with the arms at rest: that is
    the integrator's failure (status stalled, naming the accuracy), not the controller diverging."""
    import teleop_drake.config as config_module
    from teleop_drake.config import load_config
    from teleop_drake.simulate import simulate

    monkeypatch.setattr(config_module, "MIN_ACCURACY", 0.0)    # past the load-time check, to the run's own
    config = load_config("scenario2")
    config.simulation.duration = 1.0
    config.simulation.simulator.accuracy = 1e-12
    config.simulation.min_realtime_factor = 0.0       # only the step collapse may stop it, however loaded
    metrics = simulate(config).metrics
    assert metrics["status"] == "stalled"
    assert not metrics["diverged"]
    assert "simulation.simulator.accuracy" in metrics["stop_reason"]


def test_accuracy_beyond_double_precision_is_refused_on_its_field():
    from teleop_drake.config import load_config

    config = load_config("scenario2")
    config.simulation.simulator.accuracy = 1e-12
    with pytest.raises(ConfigError) as info:
        config.validate()
    assert info.value.field == "simulation.simulator.accuracy"


@SETTINGS
@given(case=_file_class("delay"))
def test_hostile_recorded_delay_file(tmp_path, capsys, case):
    kind, data = case
    trace = tmp_path / "delay.csv"
    trace.write_bytes(data)
    config = tmp_path / "c.yaml"
    config.write_text(f"forward_delay: {{h: 0.8, mu: 0.5, profile: !Recorded {{csv: {trace}}}}}\n")
    code, err = _cli(["simulate", "--dry-run", "--config", str(config), "--out", str(tmp_path / "o")], capsys)
    if code != 0 or kind != "truncated":                  # a cut after a whole row is still a trace
        _assert_one_line_error(code, err, "forward_delay.profile.csv")
