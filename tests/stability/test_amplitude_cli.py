"""``stability check`` / ``synthesize`` with a scenario: the force form, the exit code of a run that is not
covered, one-line errors for bad delay options, and the solver note comparing like with like
(docs/theory.md §8, §8.2)."""

import json
import math
import os

import pytest

from teleop_drake.cli import main
from teleop_drake.stability.scenario import ScenarioVerdict

HERE = os.path.dirname(__file__)
SMALL = os.path.join(HERE, "covered_scenario.yaml")
# spectrally stable, but its dissipation LMI has no solution at the first v_max: the scenario block ends fast
NOT_COVERED = ["stability", "check", "--config", SMALL, "--gains", "certified-uncertain-rigorous", "--method",
               "spectrum", "--json"]


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("form", ["amplitude", "rate"])
def test_check_exits_1_when_the_scenario_is_not_covered(capsys, form):
    code, out, _ = run(NOT_COVERED + ["--force-form", form], capsys)
    doc = json.loads(out)
    assert doc["spectrum"]["abscissa"] < 0  # the other judges pass
    assert doc["scenario"]["covered"] is False
    assert doc["scenario"]["form"] == form
    assert ("rate_energy" in doc["scenario"]) == (form == "rate")
    assert (doc["ok"], doc["exit_code"], code) == (False, 1, 1)


def test_same_check_without_the_scenario_block_exits_0(capsys):
    code, out, _ = run(NOT_COVERED + ["--no-scenario-check"], capsys)
    assert "scenario" not in json.loads(out)
    assert code == 0


def test_amplitude_is_the_default_form(capsys):
    code, out, _ = run(NOT_COVERED, capsys)
    assert json.loads(out)["scenario"]["form"] == "amplitude"


@pytest.mark.parametrize("option,value", [("--h", "nan"), ("--mu", "5"), ("--h", "-1"), ("--mu", "nan")])
def test_synthesize_scenario_refuses_bad_delay_options(capsys, option, value):
    code, out, err = run(["stability", "synthesize", "--scenario", "scenario2", option, value], capsys)
    assert code == 2
    assert out == ""
    assert err.startswith(f"teleop-drake: error: {option}")
    assert len(err.strip().splitlines()) == 1


def test_bad_force_form_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        main(NOT_COVERED + ["--force-form", "energy"])
    assert exc.value.code == 2
    assert "--force-form" in capsys.readouterr().err


def _verdict(by_solver, solver="cvxopt"):
    return ScenarioVerdict(True, 1.4e-4, 2.1e-4, 22.8, 0.653, 0.632, 0.53, 22.6, 2.03e-4, (1.0, 1.0), (0.1, 0.1),
                           "rate", [], [], solver=solver, by_solver=by_solver, delta_C=0.0263)


def test_solver_note_compares_tightened_with_tightened():
    """The reported run level is CVXOPT's after the error-bound solve; the note gives both solvers' levels
    before it and both after it -- never Clarabel's before against CVXOPT's after."""
    line = _verdict({"clarabel": {"run_level": 1.3e-4, "tightened_run_level": 2.0e-4},
                     "cvxopt": {"run_level": 1.31e-4, "tightened_run_level": 2.03e-4}}).line()
    assert "clarabel run level 0.00013 (0.0002 after the error-bound solve)" in line
    assert "cvxopt run level 0.000131 (0.000203 after the error-bound solve)" in line


def test_solver_note_says_when_a_solver_has_no_answer():
    line = _verdict({"cvxopt": {"run_level": 1.31e-4}, "clarabel": {"verdict": "failed"}}).line()
    assert "clarabel: no verified answer" in line
    assert "after the error-bound solve" not in line


def test_line_prints_delta_C_and_the_form():
    v = _verdict({})
    assert "delta_C = 0.0263" in v.line()
    assert "forces by rate" in v.line()
    assert v.as_dict()["delta_C"] == 0.0263
    assert math.isfinite(v.as_dict()["force_bound"])
