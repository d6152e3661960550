"""Arms that cannot be swapped (issue item 6): a device name in the protocol (NAME / IDENTIFY /
IDENTITY, kept by the device like the firmware's EEPROM), ``hardware name``, and the checks of
``hardware run`` against the calibration files and the ``--local`` / ``--remote`` roles."""

import json

from teleop_drake.hardware import cli

from .test_cli import call, parse

QUICK = ("calibration_time: 0.3\nstartup_timeout: 2.0\nstale_after: 0.1\nmin_on_time: 0.0\nmax_lost_rate: 1.0\nmax_bad_frame_rate: 1.0\nmin_sample_share: 0.0\nsample_timeout: 2.0\n"
         "starved_after: 1.5\n")


def _devices(pose="start"):
    args = parse(["hardware", "emulate", "--pose", pose])
    devices = cli.emulated_devices(args, cli._load_teleop_config(args))
    for dev in devices:
        dev.WATCHDOG = 2.0
        dev.start()
    return devices


def test_hardware_name_stores_and_reads_the_identity(capsys):
    devices = _devices()
    try:
        assert call(["hardware", "name", "--port", devices[0].path]) == 0
        unnamed = capsys.readouterr().out
        assert call(["hardware", "name", "--port", devices[0].path, "--set", "left-arm"]) == 0
        assert call(["hardware", "name", "--port", devices[0].path]) == 0
        named = capsys.readouterr().out
    finally:
        for dev in devices:
            dev.stop()
    assert "device '' (2 joints); unnamed" in unnamed
    assert named.splitlines()[-1].endswith("device 'left-arm' (2 joints)")
    assert devices[0].device_name == "left-arm"


def test_swapped_ports_are_refused_by_name_and_by_calibration(tmp_path, capsys):
    hw = tmp_path / "hw.yaml"
    hw.write_text(QUICK)
    devices = _devices()
    try:
        for dev, label in zip(devices, ("left-arm", "right-arm")):
            assert call(["hardware", "name", "--port", dev.path, "--set", label]) == 0
        cals = []
        for dev in devices:           # each arm calibrated at its start pose, on its own port
            out = tmp_path / f"{dev.name}.json"
            pose = [str(x) for x in dev.arm.q0]
            assert call(["hardware", "calibrate", "--port", dev.path, "--pose", *pose, "--hardware-config", str(hw),
                         "--out", str(out)]) == 0
            cals.append(str(out))
        assert json.loads(open(cals[0]).read())["device"] == "left-arm"
        capsys.readouterr()
        swapped = ["hardware", "run", "--local", devices[1].path, "--remote", devices[0].path, "--duration", "0.5",
                   "--no-plot", "--out", str(tmp_path / "run")]
        rc_cal = call(swapped + ["--calibration-local", cals[0], "--calibration-remote", cals[1],
                                 "--hardware-config", str(hw)])
        err_cal = capsys.readouterr().err.strip().splitlines()[-1]
        named = tmp_path / "named.yaml"
        named.write_text(QUICK + "local_name: left-arm\nremote_name: right-arm\n")
        rc_role = call(swapped + ["--hardware-config", str(named)])
        err_role = capsys.readouterr().err.strip().splitlines()[-1]
        rc_ok = call(["hardware", "run", "--local", devices[0].path, "--remote", devices[1].path, "--duration", "0.5",
                      "--no-plot", "--out", str(tmp_path / "ok"), "--hardware-config", str(named)])
    finally:
        for dev in devices:
            dev.stop()
    assert rc_cal == 2 and "its calibration file was made on 'left-arm'" in err_cal
    assert rc_role == 2 and "ports swapped?" in err_role and "hardware.local_name is 'left-arm'" in err_role
    assert rc_ok == 0
    assert [dev.stats["enables"] for dev in devices] == [1, 1]        # only the good run enabled them
    metrics = json.loads((tmp_path / "ok" / "metrics.json").read_text())
    assert metrics["stats"]["devices"] == {"local": "left-arm", "remote": "right-arm"}
