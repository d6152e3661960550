"""The compiled firmware in the loop: ``firmware.elf`` on simavr (ATmega328P, 16 MHz) with its
MPU6050s and H-bridges modelled by ``hardware/simavr/harness.c``, on the simulation's arm plants.

Timing bounds here are in AVR time (simavr counts cycles exactly), never wall-clock time.
"""

import os
import shutil
import subprocess
import time

import numpy as np
import pytest

from teleop_drake.hardware import protocol as p
from teleop_drake.hardware.cli import emulator_stats, read_emulator_ports
from teleop_drake.hardware.emulator import EmulatedArm
from teleop_drake.hardware.serial_arm import ArmLink
from teleop_drake.hardware.settings import HardwareConfig

from .conftest import HARDWARE_DIR, load_vectors

FIRMWARE_DIR = os.path.join(HARDWARE_DIR, "firmware")
FAST = dict(calibration_time=0.3, startup_timeout=5.0, stale_after=0.1, min_on_time=0.0, max_lost_rate=1.0, max_bad_frame_rate=1.0, min_sample_share=0.0)

pytestmark = pytest.mark.skipif(shutil.which("avr-gcc") is None,
                                reason="avr-gcc not installed (apt-get install gcc-avr avr-libc arduino-core-avr)")


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    """firmware.elf and the simavr harness, built from the project's files (make ... sim)."""
    build = tmp_path_factory.mktemp("firmware_build")
    result = subprocess.run(["make", "-C", FIRMWARE_DIR, f"BUILD={build}", "-j2", "sim"],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, "make sim failed (needs gcc-avr, arduino-core-avr, libsimavr-dev, libelf-dev):\n" \
        + result.stdout[-2000:] + result.stderr[-2000:]
    return {"elf": str(build / "firmware.elf"), "harness": str(build / "simavr_harness")}


def firmware_device(built, q0=(0.2, 0.3), **kw):
    from teleop_drake.hardware.firmware_device import FirmwareDevice

    return FirmwareDevice(built["elf"], EmulatedArm(q0=q0), harness=built["harness"], **kw).start()


def wait_for(predicate, timeout=20.0, what="condition"):
    end = time.perf_counter() + timeout
    while not predicate():
        if time.perf_counter() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.002)


def test_protocol_vectors_decoded_by_the_firmware_in_simavr(built):
    """Every frame and stream of hardware/test_vectors.txt fed to the firmware's UART: the
    counters of its own decoder (fc_decoder_t in SRAM, compiled by avr-gcc) match the vectors
    and the host decoder's."""
    import serial

    dev = firmware_device(built, speed=0)       # as fast as simavr runs: only AVR time matters
    port = serial.Serial(dev.path, 250000, timeout=0)
    checked = 0
    try:
        dev.wait_ticks(50)                     # boot
        for kind, tokens in load_vectors():
            if kind == "frame":
                data, expect = bytes.fromhex(tokens[1]), tokens[2:]
            elif kind == "stream":
                data, expect = bytes.fromhex(tokens[1]), tokens[2:]
            else:
                continue
            dev.reset_decoder()
            dev.wait_ticks(2)
            sent = dev.stats["rx_bytes"]
            port.write(data)
            wait_for(lambda: dev.stats["rx_bytes"] >= sent + len(data), what=f"{tokens[0]} delivered")
            dev.wait_ticks(3)                  # > one loop iteration after the last byte
            got = dev.decoder_counters()
            host = p.FrameDecoder()
            frames = host.feed(data)
            assert got == {"pending": host.pending(), "frames": host.frames, "crc_errors": host.crc_errors,
                           "length_errors": host.length_errors, "payload_errors": host.payload_errors,
                           "skipped": host.skipped}, tokens[0]
            if kind == "frame" and expect[0] == "ok":
                assert got["frames"] == 1, tokens[0]
            elif kind == "frame":
                assert got["frames"] == 0, tokens[0]
                reason = expect[1]
                if reason in ("crc", "length", "payload"):
                    assert got[f"{reason}_errors"] >= 1, tokens[0]
                if reason == "truncated":
                    assert got["pending"] == len(data), tokens[0]
            else:
                counts = [int(x) for x in expect[:5]]
                assert [got[k] for k in ("frames", "crc_errors", "length_errors", "payload_errors",
                                         "skipped")] == counts, tokens[0]
                assert len(frames) == counts[0]
            port.read(65536)
            checked += 1
    finally:
        port.close()
        dev.stop()
    assert checked >= 30


def test_firmware_watchdog_cuts_the_motors_within_100_ms_of_host_silence(built):
    dev = firmware_device(built, record=True, tick_us=1000)     # the bridges read back every 1 ms
    link = ArmLink(dev.path, "test", HardwareConfig(**FAST))
    try:
        link.start(pose_q=[0.2, 0.3])
        link.send(p.Enable(True, 1000))
        for _ in range(140):                          # 700 ms of commands at 200 Hz (past the 0.5 s ramp), then silence
            link.send(p.Command((400, -300)))
            link.poll()                               # keep the pty drained (the harness drops old bytes)
            time.sleep(0.005)
        n_ticks = len(dev.ticks)
        wait_for(lambda: (link.poll() or True) and len(dev.ticks) > n_ticks + 400,
                 what="400 ms of AVR time")           # 1 ms ticks
        link.poll()
        ticks = np.array(dev.ticks)
        last_rx = ticks[-1, 5]                        # AVR time of the last host byte
        on = ticks[ticks[:, 0] <= last_rx]
        assert on[-1, 1] == pytest.approx(400 * 255 // 1000 / 255 * 1000, abs=1)   # driving at 40 %
        assert on[-1, 2] == pytest.approx(-(300 * 255 // 1000) / 255 * 1000, abs=1)
        assert on[-1, 3] == 1                         # forward bridge
        assert on[-1, 4] == 2                         # reverse bridge
        after = ticks[ticks[:, 0] > last_rx]
        off = after[(after[:, 1] == 0) & (after[:, 2] == 0) & (after[:, 3] == 0) & (after[:, 4] == 0)]
        silence = off[0, 0] - last_rx
        assert 0.099 <= silence <= 0.1045, silence     # 100 ms watchdog, 1 ms clock, 1 ms ticks
        assert np.all(off[:, 0] == after[after[:, 0] >= off[0, 0], 0])   # and stays off
        assert "watchdog" in [s.name for s in link.statuses]
        assert not dev.enabled
    finally:
        link.close()
        dev.stop()


def test_firmware_over_the_tcp_link_samples_and_obeys_the_host(built):
    """harness --tcp: the firmware's UART on socket://127.0.0.1:PORT, the same frames both ways."""
    dev = firmware_device(built, link="tcp")
    link = ArmLink(dev.path, "test", HardwareConfig(**FAST))
    try:
        assert dev.path.startswith("socket://127.0.0.1:")
        link.start(pose_q=[0.2, 0.3])                 # calibration on the firmware's samples
        link.send(p.Enable(True, 500))
        wait_for(lambda: (link.poll() or True) and any(s.name == "enabled" for s in link.statuses),
                 what="STATUS(enabled)")
        assert [s.detail for s in link.statuses if s.name == "enabled"] == [500]   # the limit it took
        assert link.decoder.crc_errors == 0
    finally:
        link.close()
        dev.stop()


def test_firmware_ignores_a_bad_crc_frame_and_counts_it_in_status(built):
    dev = firmware_device(built, record=True)
    link = ArmLink(dev.path, "test", HardwareConfig(**FAST))
    try:
        link.start(pose_q=[0.2, 0.3])
        link.send(p.Enable(True, 1000))
        link.send(p.Command((300, 300)))
        start = dev.avr_time
        while dev.avr_time < start + 0.6:             # past the firmware's 0.5 s ramp (AVR time)
            link.send(p.Command((300, 300)))
            link.poll()
            time.sleep(0.005)
        n = len(dev.ticks)
        wait_for(lambda: len(dev.ticks) > n + 10, what="20 ms of AVR time")
        bad = bytearray(p.encode(p.Command((900, -900)), 77))
        bad[6] ^= 0x04                                # a flipped payload bit: CRC mismatch
        link.port.write(bytes(bad))
        for _ in range(6):                            # keep the watchdog fed with the good command
            time.sleep(0.01)
            link.send(p.Command((300, 300)))
        n = len(dev.ticks)
        wait_for(lambda: len(dev.ticks) > n + 10, what="20 ms of AVR time")
        wait_for(lambda: (link.poll() or True) and link.device_rx_errors > 0, what="STATUS(rx-errors)")
        ticks = np.array(dev.ticks)
        assert np.abs(ticks[:, 1:3]).max() <= 300 * 255 // 1000 / 255 * 1000 + 1e-3   # never 900
        assert link.device_rx_errors == 1
        assert "rx-errors" in [s.name for s in link.statuses]
        counters = dev.decoder_counters()
        assert counters["crc_errors"] == 1
        assert counters["length_errors"] == 0
    finally:
        link.close()
        dev.stop()


def _firmware_pair(built, config, **kw):
    from teleop_drake.hardware.firmware_device import make_firmware_devices

    devs = make_firmware_devices(built["elf"], config, harness=built["harness"], **kw)
    for d in devs:
        d.truth = []
        d.start()
    return devs


def start_emulator(built, *extra):
    """``teleop-drake hardware emulate --firmware ...`` in its own process (as a user runs it):
    returns (process, {name: port})."""
    import sys

    env = dict(os.environ, TELEOP_SIMAVR_HARNESS=built["harness"])
    proc = subprocess.Popen([sys.executable, "-m", "teleop_drake.hardware.cli", "hardware", "emulate",
                             "--firmware", built["elf"], *extra], stdout=subprocess.PIPE, text=True, env=env)
    ports = read_emulator_ports(proc.stdout)
    if len(ports) < 2:
        proc.kill()
        raise AssertionError("the firmware emulator did not print its ports")
    return proc, ports


def stop_emulator(proc) -> dict:
    """SIGINT: the emulator quits its harnesses and prints each device's final stats (JSON)."""
    import signal

    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    return emulator_stats(out)


def test_firmware_in_the_loop_run_at_200_hz(built, tmp_path):
    """hardware emulate --firmware (the compiled firmware on simavr, in its own process) and
    run_hardware, the same host code as for two Arduinos, 4 s at 200 Hz (in slow motion, --speed 0.5)."""
    from teleop_drake.config import load_config
    from teleop_drake.hardware.diagram import run_hardware

    config = load_config("scenario2")
    truth_dir = tmp_path / "truth"
    # Event order, not wall-clock luck: the host paces its periods on the devices' clocks (pace:
    # device) and each AVR, while enabled, runs at most 8 ms of its time past the host's last byte
    # (--host-gate-ms), so a loaded machine slows the run down instead of tripping a watchdog or
    # a sample timeout (30 s: a hang guard only); --lockstep: the physics never lags the AVR.
    proc, ports = start_emulator(built, "--scenario", "scenario2", "--truth-dir", str(truth_dir), "--speed", "0.5",
                                 "--host-gate-ms", "8", "--lockstep")
    settings = HardwareConfig(rate=200, sample_timeout=30.0, pace="device", **{**FAST, "calibration_time": 1.0})
    arm_links = {side: ArmLink(ports[side], side, settings) for side in ("local", "remote")}
    for link in arm_links.values():
        link.sample_log = []
    try:
        run = run_hardware(config, ports["local"], ports["remote"], settings, duration=4.0, links=arm_links,
                           out_dir=str(tmp_path / "fil"), echo=lambda s: None)
        time.sleep(2.0)                                # let the (slow-motion) firmware take the last frames
    finally:
        stats = stop_emulator(proc)
    assert run.stop_reason == "completed", run.fault
    assert run.stats["cycle"]["periods"] == 799
    for side in ("local", "remote"):
        links, dev = run.stats["links"][side], stats[side]
        assert links["faults"] == []                    # (a BOOT seen while connecting is no fault)
        # frames from the firmware arrive intact (a few may be cut when the loaded machine stalls
        # the host and the pty buffer overflows, like a full USB buffer: counted and skipped)
        assert links["crc_errors"] + links["payload_errors"] <= 0.01 * links["samples"]
        assert links["samples"] > 1000                  # SAMPLE frames of the real firmware (500 Hz of AVR time)
        assert links["commands"] >= 800
        # the firmware's own decoder took the host's frames (a few may be lost when the loaded
        # machine lets the AVR fall behind real time and the backlog overruns its 64-byte ring)
        sent, dec = links["frames_sent"], dev["decoder"]
        bad = dec["crc_errors"] + dec["length_errors"] + dec["payload_errors"]
        assert 0.9 * sent <= dec["frames"] <= sent, (sent, dec)
        assert bad <= 0.03 * sent, (sent, dec)
        assert dev["max_abs_duty"] > 50                 # the controller drove the motors
        assert dev["rearms"] == 1
        assert dev["enabled_at_exit"] is False
    # the host's estimate (eq. (54) on the firmware's MPU6050 registers) against the arm's truth,
    # both on the device clock (the SAMPLE frames' t_us is the AVR's micros())
    for side in ("local", "remote"):
        truth = np.load(truth_dir / f"{side}_truth.npz")
        log = np.array(arm_links[side].sample_log)
        t_dev = log[:, 0] * 1e-6
        sel = (t_dev > truth["t_device"][0] + 0.5) & (t_dev < truth["t_device"][-1])
        assert sel.sum() > 1000
        for j in range(2):
            true = np.interp(t_dev[sel], truth["t_device"], truth["q"][:, j])
            # median: a host starved by a loaded machine makes the arms jerk, and eq. (54)'s
            # accelerometer term is off by up to ~0.4 rad for ~0.1 s in such jerks
            assert np.median(np.abs(log[sel, 1 + j] - true)) < 0.02
            rate = np.interp(t_dev[sel], truth["t_device"], truth["v"][:, j])
            assert np.median(np.abs(log[sel, 3 + j] - rate)) < 0.05
    assert os.path.getsize(tmp_path / "fil" / "log.csv") > 1000
    # the safety layer with its defaults, against the compiled firmware: the torque sent never above
    # tau_max, at most tau_max / 2 in the first half of the ramp, the duty below the limit (< 1) both
    # as the firmware reports it (STATUS(disabled)) and as the harness reads the PWM pins back
    safety = run.result.metrics["safety"]
    assert max(safety["duty_limit"]) < 1.0                           # one per joint
    tau_max = max(safety["tau_max"])                                  # one per joint
    assert safety["max_abs_tau_sent"] <= tau_max
    assert safety["max_abs_tau_sent_first_half_ramp"] <= tau_max / 2
    assert safety["max_abs_duty"] <= max(safety["duty_limit"])
    for side in ("local", "remote"):
        assert stats[side]["max_abs_duty"] <= 1000 * max(safety["duty_limit"]) + 1e-3
    traj = np.load(tmp_path / "fil" / "trajectory.npz")
    assert np.abs(traj["tau_r"]).max() <= tau_max                    # what is logged is what was sent


def test_device_reset_mid_run_stops_the_host_cleanly(built, tmp_path):
    from teleop_drake.config import load_config
    from teleop_drake.hardware.diagram import run_hardware

    config = load_config("scenario2")
    # device-paced host, AVRs gated on the host's bytes (as in the 10 s run): the reset at 1 s of
    # AVR time after the release is the first and only fault, whatever the load
    devs = _firmware_pair(built, config, reset_at=1.0, host_gate_ms=8.0, lockstep=True, record=True)
    try:
        run = run_hardware(config, devs[0].path, devs[1].path,
                           HardwareConfig(sample_timeout=30.0, pace="device", **FAST), duration=6.0,
                           out_dir=str(tmp_path / "reset"), echo=lambda s: None)
        time.sleep(0.2)
        enabled = [d.enabled for d in devs]
    finally:
        for d in devs:
            d.stop()
    assert run.stop_reason == "fault"
    assert "reset" in run.fault
    # Stopped at the reset, never after it: the host (paced on the device clock) is never ahead of the
    # AVR.  The AVR may run ahead of the host's control time: it waits only once it is 8 ms (the gate)
    # past the host's last byte, so a host slower than real time (a loaded machine) gets one period
    # (5 ms at 200 Hz) of control time for at most 8 ms plus one frame (< 1 ms at 250000 baud) of AVR
    # time: control time >= 5/9 of the AVR time since the release at the reset (1 s).
    period = 1.0 / HardwareConfig().rate
    assert 0.5 < run.result.t[-1] <= 1.0 + 2 * period
    assert enabled == [False, False]
    assert os.path.isfile(tmp_path / "reset" / "trajectory.npz")
    assert sum(1 for _ in open(tmp_path / "reset" / "log.csv")) > 50
    # the firmware's own ramp, in AVR time from the PWM pins: <= half the 0.8 cap in its first 0.25 s
    for d in devs:
        ticks = np.array(d.ticks)
        t_on = ticks[ticks[:, 6] == 1, 0][0]
        first = ticks[(ticks[:, 0] > t_on) & (ticks[:, 0] <= t_on + 0.25)]
        assert np.abs(first[:, 1:3]).max() <= 400 + 1e-3
        assert np.abs(ticks[:, 1:3]).max() <= 800 + 1e-3
        # lock-step: every enabled tick's MPU6050 registers are the physics' answer to the tick before
        # (harness.c imu_lag 0); a lag counted off by one would put them all in bin 1
        lag = d.stats["imu_lag_ticks"]
        assert lag[0] > 100 and sum(lag[1:]) == 0


def test_the_firmware_keeps_its_name_in_eeprom_and_across_a_reset(built):
    """NAME / IDENTIFY against the compiled firmware: the name goes to the AVR's EEPROM (simavr's),
    survives a device reset, and is not written while the motors are enabled."""
    from teleop_drake.hardware.serial_arm import ArmLink
    from teleop_drake.hardware.settings import HardwareConfig

    dev = firmware_device(built)
    link = ArmLink(dev.path, "arm", HardwareConfig(startup_timeout=20.0))
    try:
        link.open()
        link.wait_for_samples(5, 20.0)
        assert link.identify(timeout=5.0) == ""                   # a new board: EEPROM erased
        assert link.identify(timeout=5.0, name="fw-left") == "fw-left"
        dev.reset()
        wait_for(lambda: link.poll() is not None and link.resets > 0, what="the reset's STATUS(boot)")
        link.wait_for_samples(5, 20.0)                            # booted again
        assert link.identify(timeout=5.0) == "fw-left"            # kept across the reset
        assert link.identity.n == 2
        link.enable()
        link.command_zero()
        assert link.identify(timeout=5.0, name="other") == "fw-left"     # refused while enabled
    finally:
        link.close()
        dev.stop()
