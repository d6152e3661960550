"""``hardware emulate | run | calibrate`` through argparse (our own parser, and the package's)."""

import argparse
import json
import os
import time

import numpy as np
import pytest

from teleop_drake.hardware import cli
from teleop_drake.hardware.emulator import EmulatedArm, EmulatedDevice, FaultConfig


def parse(argv):
    parser = argparse.ArgumentParser(prog="teleop-drake")
    cli.register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def call(argv):
    args = parse(argv)
    return args.func(args)


@pytest.fixture
def fast_config(tmp_path):
    path = tmp_path / "hw.yaml"
    path.write_text("calibration_time: 0.3\nstartup_timeout: 2.0\nstale_after: 0.1\n")
    return str(path)


def test_register_adds_the_three_subcommands():
    for sub in ("emulate", "run", "calibrate"):
        argv = ["hardware", sub] + {"emulate": [], "run": ["--local", "a", "--remote", "b"],
                                    "calibrate": ["--port", "a"]}[sub]
        assert callable(parse(argv).func)


def test_package_cli_has_hardware():
    from teleop_drake.cli import build_parser

    args = build_parser().parse_args(["hardware", "run", "--local", "x", "--remote", "y", "--rate", "100"])
    assert args.rate == 100 and callable(args.func)


def test_emulate_prints_port_paths(capsys):
    assert call(["hardware", "emulate", "--devices", "2", "--duration", "0.3"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("local: /dev/") and out[1].startswith("remote: /dev/")
    stats = json.loads(out[-1].split(": ", 1)[1])
    assert stats["samples_sent"] > 50


def test_run_missing_port_is_one_line(capsys):
    rc = call(["hardware", "run", "--local", "/dev/ttyACM_missing0", "--remote", "/dev/ttyACM_missing1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "/dev/ttyACM_missing0" in err


def test_calibrate_writes_json(tmp_path, fast_config, capsys):
    dev = EmulatedDevice(EmulatedArm(q0=(0.2, 0.3))).start()
    out = tmp_path / "cal.json"
    try:
        rc = call(["hardware", "calibrate", "--port", dev.path, "--pose", "0.2", "0.3", "--hardware-config",
                   fast_config, "--out", str(out)])
    finally:
        dev.stop()
    assert rc == 0
    cal = json.loads(out.read_text())
    assert cal["gyro_bias"] == pytest.approx(dev.arm.imu.gyro_bias, abs=2e-3)


def test_run_two_emulated_arms_writes_outputs(tmp_path, fast_config, capsys):
    from teleop_drake.config import load_config

    config = load_config("scenario2")
    devs = cli.make_emulated_devices(config)
    for d in devs:
        d.WATCHDOG = 0.5          # robust on a loaded machine; the 100 ms rule is tested elsewhere
        d.start()
    try:
        rc = call(["hardware", "run", "--local", devs[0].path, "--remote", devs[1].path, "--scenario", "scenario2",
                   "--duration", "1.0", "--hardware-config", fast_config, "--out", str(tmp_path / "run")])
    finally:
        for d in devs:
            d.stop()
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "periods within +-1 ms" in text
    traj = np.load(tmp_path / "run" / "trajectory.npz")
    assert traj["q_l"].shape[1] == 2 and traj["t"][-1] == pytest.approx(1.0, abs=0.02)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["stats"]["stop_reason"] == "completed"
    assert metrics["stats"]["cycle"]["periods"] >= 190
    assert os.path.isfile(tmp_path / "run" / "positions.png")
    assert not any(d.enabled for d in devs)


def test_run_fault_exits_3_with_message(tmp_path, fast_config, capsys):
    from teleop_drake.config import load_config

    config = load_config("scenario2")
    devs = cli.make_emulated_devices(config, faults={"remote": FaultConfig(silent_after=0.2)})
    for d in devs:
        d.WATCHDOG = 0.5
        d.start()
    try:
        rc = call(["hardware", "run", "--local", devs[0].path, "--remote", devs[1].path, "--duration", "3",
                   "--timeout", "0.3", "--hardware-config", fast_config, "--no-plot", "--out", str(tmp_path / "f")])
    finally:
        time.sleep(0.02)
        for d in devs:
            d.stop()
    out = capsys.readouterr().out
    assert rc == 3
    assert "stopped: fault" in out and "remote arm" in out and "no sample for" in out
    metrics = json.loads((tmp_path / "f" / "metrics.json").read_text())
    assert metrics["stats"]["stop_reason"] == "fault"
    assert not any(d.enabled for d in devs)


def test_hardware_config_yaml_with_motor_limits(tmp_path):
    from teleop_drake.hardware.settings import load_hardware_config

    path = tmp_path / "hw.yaml"
    path.write_text("rate: 250\nmotor:\n  tau_max: 0.5\n  duty_limit: 0.6\n")
    cfg = load_hardware_config(str(path))
    assert cfg.rate == 250 and cfg.motor.tau_max == 0.5 and cfg.motor.duty_limit == 0.6
    path.write_text("alpha: 1.5\n")
    with pytest.raises(ValueError, match="alpha"):
        load_hardware_config(str(path))
