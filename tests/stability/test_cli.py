"""``teleop-drake stability`` registered on our own ArgumentParser (the lead's CLI calls register)."""

import argparse
import json

import pytest

from teleop_drake.stability.cli import register


def run(argv, capsys):
    parser = argparse.ArgumentParser(prog="teleop-drake")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    code = args.func(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_check_theorem1_json(capsys):
    code, out, _ = run(["stability", "check", "--gains", "paper", "--method", "theorem1", "--json", "--vertices"],
                       capsys)
    doc = json.loads(out)
    assert len(doc["vertices"]) == 16
    assert code == 1 and doc["theorem1"]["verdict"].startswith("infeasible")
    assert doc["system"] == "nominal"


def test_check_spectrum_damped(capsys):
    code, out, _ = run(["stability", "check", "--gains", "damped", "--method", "spectrum"], capsys)
    assert code == 0 and "abscissa" in out


def test_check_certificate_uncertain_auto(capsys):
    code, out, _ = run(["stability", "check", "--gains", "paper-uncertain", "--method", "certificate",
                        "--strength", "frozen", "--json"], capsys)
    doc = json.loads(out)
    assert doc["system"] == "uncertain" and code == 1
    assert doc["certificate"]["frozen"]["verdict"] == "no certificate found"


def test_margin_spectrum(capsys):
    code, out, _ = run(["stability", "margin", "--gains", "paper", "--method", "spectrum", "--tau-max", "0.5"], capsys)
    assert code == 0 and "round-trip delay margin" in out


@pytest.mark.parametrize("argv,field", [(["--h", "0"], "h_l"), (["--mu", "1.2"], "mu_l"),
                                        (["--gains", "no-such-preset"], "gains")])
def test_bad_input_exit_2(capsys, argv, field):
    code, _, err = run(["stability", "check", "--method", "spectrum"] + argv, capsys)
    assert code == 2 and field in err and "Traceback" not in err


def test_subcommands_exist():
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command"))
    for cmd in ("check", "margin", "synthesize"):
        args = parser.parse_args(["stability", cmd])
        assert callable(args.func)


def test_check_all_certified_set_exits_0(capsys):
    code, out, _ = run(["stability", "check", "--gains", "damped", "--strength", "frozen"], capsys)
    assert code == 0
    assert "Theorem 1 as printed" in out and "infeasible" in out and "frozen certificate" in out
