"""``teleop-drake stability`` through the project's entry point.

Exit codes (cli module docstring): check 0 = certified, 1 = not certified, 2 = bad input or inconclusive.
"""

import json
import os

import pytest

from teleop_drake.config import TeleopConfig
from teleop_drake.cli import build_parser, main
from teleop_drake.stability.cli import _check_out_dir, default_preset_dir

PRESET_NO_SYSTEM = """name: plain
local: {position: [-1.0], damping: [-50.0], coupling: [-0.5], integral: [-0.01]}
remote: {position: [-1.0], damping: [-50.0], coupling: [-0.5], integral: [-0.01]}
"""


def run(argv, capsys):
    """The command through the project's one entry point (``teleop-drake``'s main)."""
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_check_theorem1_json(capsys):
    code, out, _ = run(["stability", "check", "--gains", "paper", "--method", "theorem1", "--json", "--vertices"],
                       capsys)
    doc = json.loads(out)
    assert len(doc["vertices"]) == 16
    assert code == 1
    assert doc["theorem1"]["verdict"].startswith("infeasible")
    assert doc["system"] == "nominal"
    assert doc["n"] == 2


def test_default_gains_are_what_simulate_runs(capsys):
    """No --gains: the TeleopConfig default, on the box its metadata names (not guessed from the name)."""
    code, out, _ = run(["stability", "check", "--method", "spectrum", "--json"], capsys)
    doc = json.loads(out)
    assert doc["gains"] == TeleopConfig().gains
    assert doc["system"] == "uncertain"
    assert "metadata" in doc["system_from"]
    assert code == 0


def test_system_flag_overrides_metadata(capsys):
    _, out, _ = run(["stability", "check", "--method", "spectrum", "--json", "--system", "nominal"], capsys)
    doc = json.loads(out)
    assert doc["system"] == "nominal"
    assert doc["system_from"] == "--system"


def test_preset_without_metadata_is_nominal_and_says_so(capsys, tmp_path):
    path = tmp_path / "uncertain-looking-name.yaml"
    path.write_text(PRESET_NO_SYSTEM)
    _, out, _ = run(["stability", "check", "--gains", str(path), "--method", "spectrum", "--json"], capsys)
    doc = json.loads(out)
    assert doc["system"] == "nominal"  # the file name says "uncertain": names are not read
    assert "states no system" in doc["system_from"]


def test_check_certificate_not_certified_exit_1(capsys):
    # no cell splitting and one solver: a failing cell is enough for the verdict and the exit code
    code, out, _ = run(["stability", "check", "--gains", "paper-uncertain", "--method", "certificate",
                        "--strength", "frozen", "--max-depth", "0", "--solver", "clarabel", "--json"], capsys)
    doc = json.loads(out)
    assert doc["system"] == "uncertain"
    assert code == 1
    assert doc["certificate"]["frozen"]["verdict"] == "no certificate found"
    assert doc["certificate"]["frozen"]["assumptions"]


def test_check_all_certified_set_exits_0(capsys):
    code, out, _ = run(["stability", "check", "--gains", "damped", "--strength", "frozen"], capsys)
    assert code == 0
    assert "Theorem 1 as printed" in out
    assert "infeasible" in out
    assert "frozen certificate [jensen]" in out
    assert "assumption:" in out


def test_functional_option_reaches_the_certificate(capsys):
    code, out, _ = run(["stability", "check", "--gains", "damped", "--method", "certificate", "--strength", "frozen",
                        "--functional", "wirtinger", "--json"], capsys)
    doc = json.loads(out)
    assert doc["functional"] == "wirtinger"
    assert doc["certificate"]["frozen"]["functional"] == "wirtinger"
    assert code == 0


def test_margin_spectrum(capsys):
    code, out, _ = run(["stability", "margin", "--gains", "paper", "--method", "spectrum", "--tau-max", "0.5"], capsys)
    assert code == 0
    assert "round-trip delay margin" in out


@pytest.mark.parametrize("argv,field", [(["--h", "0"], "--h"), (["--mu", "1.2"], "--mu"),
                                        (["--gains", "no-such-preset"], "gains"),
                                        (["--functional", "bessel-legendre:0"], "functional"),
                                        (["--config", "/no/such/file.yaml"], "--config")])
def test_bad_input_exit_2(capsys, argv, field):
    code, _, err = run(["stability", "check", "--method", "spectrum"] + argv, capsys)
    assert code == 2
    assert field in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_string_gain_names_the_field(capsys, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(PRESET_NO_SYSTEM.replace("position: [-1.0], damping", 'position: ["abc"], damping', 1))
    code, _, err = run(["stability", "check", "--gains", str(path)], capsys)
    assert code == 2
    assert err.startswith("teleop-drake: error: gains.local.position")
    assert "inconclusive" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("content", [b"\x8a\x00\xff binary", b"local: {position: [1"])
def test_unreadable_gains_file_one_line(capsys, tmp_path, content):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    code, _, err = run(["stability", "check", "--gains", str(path)], capsys)
    assert code == 2
    assert err.startswith("teleop-drake: error: gains:")
    assert len(err.strip().splitlines()) == 1


def test_config_file_sets_gains_delays_and_box(capsys, tmp_path):
    cfg = tmp_path / "run.yaml"
    cfg.write_text("gains: damped\nforward_delay: {h: 0.3, mu: 0.2}\nbackward_delay: {h: 0.25, mu: 0.1}\n"
                   "simulation: {true_masses: false}\n")
    # the scenario block (not covered for these gains: exit 1) is not this test's point (test_amplitude_cli.py)
    code, out, _ = run(["stability", "check", "--config", str(cfg), "--method", "spectrum", "--json",
                        "--no-scenario-check"], capsys)
    doc = json.loads(out)
    assert doc["gains"] == "damped"
    assert doc["delays"]["h_l"] == 0.3
    assert doc["delays"]["h_r"] == 0.25
    assert doc["delays"]["mu_r"] == 0.1
    assert doc["system"] == "nominal"
    assert code == 0


def test_synthesize_out_dir_rules(tmp_path, monkeypatch):
    import teleop_drake

    monkeypatch.chdir(tmp_path)
    assert default_preset_dir() == os.path.join(str(tmp_path), "presets", "gains")
    pkg_dir = os.path.join(os.path.dirname(teleop_drake.__file__), "presets", "gains")
    with pytest.raises(ValueError, match="--out"):
        _check_out_dir(pkg_dir)
    with pytest.raises(ValueError, match="--out"):
        _check_out_dir(os.path.join(str(tmp_path), "lib", "site-packages", "x"))
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ValueError, match="--out"):
        _check_out_dir(str(tmp_path / "afile"))
    assert os.path.isdir(_check_out_dir(str(tmp_path / "new" / "dir")))


def test_synthesize_bad_out_exits_2_before_work(capsys, tmp_path):
    (tmp_path / "afile").write_text("x")
    code, _, err = run(["stability", "synthesize", "--out", str(tmp_path / "afile"), "--quick"], capsys)
    assert code == 2
    assert "--out" in err


def test_subcommands_exist():
    parser = build_parser()
    for cmd in ("check", "margin", "synthesize", "benchmark"):
        args = parser.parse_args(["stability", cmd])
        assert callable(args.func)


def test_check_unknown_scenario_is_one_line_error(capsys):
    code, _, err = run(["stability", "check", "--scenario", "nosuch", "--method", "spectrum"], capsys)
    assert code == 2
    assert "--scenario" in err


def test_check_scenario_and_config_exclusive(capsys):
    here = os.path.join(os.path.dirname(__file__), "covered_scenario.yaml")
    code, _, err = run(["stability", "check", "--scenario", "scenario2", "--config", here, "--method", "spectrum"],
                       capsys)
    assert code == 2
    assert "not both" in err


def test_synthesize_unknown_scenario_is_one_line_error(capsys):
    code, _, err = run(["stability", "synthesize", "--scenario", "nosuch"], capsys)
    assert code == 2
    assert "--scenario" in err


def test_check_unknown_solver_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["stability", "check", "--solver", "scs"])
    assert exc.value.code == 2
