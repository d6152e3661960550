"""The files the hardware commands read (issue items 4 and 10): a calibration kept with ``--force``
at a wrong pose is refused by ``run`` unless ``--force`` again; the measured start pose is checked
before the enable; every malformed hardware config or calibration file is one line naming the file
and the field, exit 2, before any port is opened."""

import json
import math

import pytest

from teleop_drake.hardware import cli

from .test_cli import call, parse

GOOD_CAL = {"gyro_bias": [0.001, -0.002], "theta0": [1.5708, 1.5708], "accel_bias": [[0.0, 0.0], [0.0, 0.0]],
            "mount_sign": [1, 1], "residual": {"pose_disagreement_deg": [0.4, -0.3]}}


def _cal(tmp_path, name="cal.json", **changes):
    data = json.loads(json.dumps(GOOD_CAL))
    data.update(changes)
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return str(path)


def _run(argv, capsys):
    rc = call(["hardware", "run", "--local", "/dev/null_a", "--remote", "/dev/null_b", "--no-plot", *argv])
    err = capsys.readouterr().err.strip()
    return rc, err


def test_run_refuses_a_forced_calibration_unless_forced_again(tmp_path, capsys):
    bad = _cal(tmp_path, residual={"pose_disagreement_deg": [88.5, 90.8]})
    rc, err = _run(["--calibration-local", bad, "--out", str(tmp_path / "o")], capsys)
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert bad in err and "pose_disagreement_deg" in err and "link 1 +88.5 deg" in err and "--force" in err
    rc, err = _run(["--calibration-local", bad, "--force", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2                                        # now it goes on, to the (missing) port
    assert "warning" in err and "cannot open serial port /dev/null_a" in err


def test_run_checks_the_measured_start_pose_before_enabling(tmp_path, capsys):
    """Arms hanging, calibrations that read them right: the scenario starts at (0, 0) / (0.1, 0.1),
    so the run is refused before any enable (before: driven there at full torque)."""
    args = parse(["hardware", "emulate", "--pose", "hanging"])
    devices = cli.emulated_devices(args, cli._load_teleop_config(args))
    cfg = tmp_path / "hw.yaml"
    cfg.write_text("calibration_time: 0.3\nstartup_timeout: 2.0\nstale_after: 0.1\nsample_timeout: 2.0\n")
    for dev in devices:
        dev.WATCHDOG = 2.0
        dev.start()
    try:
        cals = []
        for dev in devices:
            out = tmp_path / f"{dev.name}.json"
            assert call(["hardware", "calibrate", "--port", dev.path, "--hardware-config", str(cfg),
                         "--out", str(out)]) == 0
            cals.append(str(out))
        capsys.readouterr()
        rc = call(["hardware", "run", "--local", devices[0].path, "--remote", devices[1].path, "--duration", "0.5",
                   "--calibration-local", cals[0], "--calibration-remote", cals[1], "--hardware-config", str(cfg),
                   "--no-plot", "--out", str(tmp_path / "run")])
    finally:
        for dev in devices:
            dev.stop()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert "not at the start pose" in err[-1] and "initial.q_l" in err[-1]
    assert [dev.stats["enables"] for dev in devices] == [0, 0]


MALFORMED = {
    "binary": b"\x00\x01\xff\xfe binary",
    "not utf-8": b"rate: \xff\xfe\n",
    "empty": b"",
    "truncated": b"safety: {v_max: 5.0, q_min: [-1.0,",
    "unknown field": b"rate: 200\nsafty: {v_max: 5.0}\n",
    "wrong type": b"rate: fast\n",
    "wrong size": b"mount_sign: [1, 1, 1]\n",
    "wrong size (safety)": b"safety: {q_max: [1.0, 1.0, 1.0]}\n",
    "wrong size (tau_max)": b"motor: {tau_max: [1.0, 0.5, 0.2]}\n",
    "non-finite": b"rate: .nan\n",
    "non-finite (safety)": b"safety: {v_max: .inf}\n",
    "a list": b"- 1\n- 2\n",
}
FIELD = {"wrong type": "hardware.rate", "unknown field": "hardware.safty", "wrong size": "mount_sign",
         "wrong size (safety)": "safety.q_max", "wrong size (tau_max)": "motor.tau_max",
         "non-finite": "hardware.rate", "non-finite (safety)": "safety.v_max"}


@pytest.mark.parametrize("form", sorted(MALFORMED))
@pytest.mark.parametrize("command", ["run", "monitor", "calibrate"])
def test_every_malformed_hardware_config_is_one_line(tmp_path, capsys, form, command):
    path = tmp_path / "hw.yaml"
    path.write_bytes(MALFORMED[form])
    argv = {"run": ["run", "--local", "/dev/null_a", "--remote", "/dev/null_b", "--out", str(tmp_path / "o")],
            "monitor": ["monitor", "--port", "/dev/null_a"],
            "calibrate": ["calibrate", "--port", "/dev/null_a", "--out", str(tmp_path / "c.json")]}[command]
    from teleop_drake.cli import main

    rc = main(["hardware", *argv, "--hardware-config", str(path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    assert str(path) in err and "Traceback" not in err
    assert FIELD.get(form, "") in err
    assert "null_a" not in err                  # refused before any port was opened


CAL_MALFORMED = {
    "binary": b"\x89PNG\r\n\x1a\n\x00\x00",
    "empty": b"   \n",
    "truncated": json.dumps(GOOD_CAL).encode()[:40],
    "not an object": b"[1, 2]",
    "3 links for a 2-link arm": json.dumps({**GOOD_CAL, "gyro_bias": [0, 0, 0], "theta0": [1.57, 1.57, 1.57]}).encode(),
    "accel_bias wrong size": json.dumps({**GOOD_CAL, "accel_bias": [[0.0], [0.0, 0.0]]}).encode(),
    "non-finite": json.dumps({**GOOD_CAL, "theta0": [float("nan"), 1.57]}).encode(),
    "missing field": json.dumps({"theta0": [1.57, 1.57]}).encode(),
    "wrong type": json.dumps({**GOOD_CAL, "gyro_bias": "zero"}).encode(),
    "unknown field": json.dumps({**GOOD_CAL, "gyro_bais": [0, 0]}).encode(),
    "bad mount sign": json.dumps({**GOOD_CAL, "mount_sign": [1, 2]}).encode(),
}
CAL_FIELD = {"3 links for a 2-link arm": "calibration.gyro_bias: 3 entries, the arm has 2 links",
             "accel_bias wrong size": "accel_bias[0]", "non-finite": "theta0[0]: must be finite",
             "missing field": "gyro_bias: missing", "wrong type": "gyro_bias", "unknown field": "gyro_bais",
             "bad mount sign": "mount_sign"}


@pytest.mark.parametrize("form", sorted(CAL_MALFORMED))
@pytest.mark.parametrize("command", ["run", "monitor"])
def test_every_malformed_calibration_file_is_one_line(tmp_path, capsys, form, command):
    path = tmp_path / "cal.json"
    path.write_bytes(CAL_MALFORMED[form])
    argv = {"run": ["run", "--local", "/dev/null_a", "--remote", "/dev/null_b", "--out", str(tmp_path / "o"),
                    "--calibration-remote", str(path)],
            "monitor": ["monitor", "--port", "/dev/null_a", "--calibration", str(path)]}[command]
    from teleop_drake.cli import main

    rc = main(["hardware", *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    assert str(path) in err and "Traceback" not in err
    assert CAL_FIELD.get(form, "") in err
    assert "null_a" not in err


def test_a_good_calibration_file_loads_with_its_device_name(tmp_path):
    from teleop_drake.hardware.files import load_calibration

    cal, device = load_calibration(_cal(tmp_path, device="left-arm"), 2)
    assert device == "left-arm"
    assert cal.theta0 == [1.5708, 1.5708] and math.isclose(cal.gyro_bias[1], -0.002)


def test_a_partial_rerun_never_replaces_a_complete_run(tmp_path, capsys):
    """The output rule of the other commands (teleop_drake/outputs.py): before, a stopped rerun into
    the directory of a complete run replaced it."""
    from teleop_drake.config import load_config
    from teleop_drake.hardware.emulator import FaultConfig

    cfg = tmp_path / "hw.yaml"
    cfg.write_text("calibration_time: 0.3\nstartup_timeout: 2.0\nstale_after: 0.1\nmin_on_time: 0.0\nmax_lost_rate: 1.0\nmax_bad_frame_rate: 1.0\nmin_sample_share: 0.0\n"
                   "sample_timeout: 2.0\nstarved_after: 1.5\n")
    out = tmp_path / "run"
    for k, faults in enumerate((None, FaultConfig(reset_at=0.3))):
        devices = cli.make_emulated_devices(load_config("scenario2"), faults=faults)
        for dev in devices:
            dev.WATCHDOG = 2.0
            dev.start()
        try:
            rc = call(["hardware", "run", "--local", devices[0].path, "--remote", devices[1].path,
                       "--duration", "1.0", "--hardware-config", str(cfg), "--no-plot", "--out", str(out)])
        finally:
            for dev in devices:
                dev.stop()
        captured = capsys.readouterr()
        assert rc == (0 if k == 0 else 3), captured.out
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "complete" and metrics["stop_reason"] == "completed"
    partial = json.loads((out / "partial" / "metrics.json").read_text())
    assert partial["stop_reason"] == "fault"
    assert (out / "partial" / "log.csv").is_file()
    assert "kept as it was" in captured.err
    assert f"wrote {out / 'partial' / 'trajectory.npz'}" in captured.out
