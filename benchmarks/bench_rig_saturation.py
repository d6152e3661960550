#!/usr/bin/env python3
"""The default gains on scenario 2 in three loops that should agree (docs/rig.md, docs/hardware_run.md):

  (a) rig-mode ``simulate`` (the rig's control path in the station's Diagram, simulated time);
  (b) the Python emulated devices over TCP (``hardware emulate --link tcp``) + ``hardware run``;
  (c) the firmware in simavr (``hardware emulate --firmware ELF --link tcp``) + ``hardware run``.

Per row: the periods at ``tau_max`` after the ramp (local / remote), the tracking MSE of the host's
estimates (joint 1 / 2) and its ratio to row (a), the host's periods on time, the run's ``device_behind``
mark, and the load average (``uptime``) before and after the row.

The firmware row: before it, simavr's real-time factor is measured here (both harnesses as the run uses
them, AVR as fast as it goes, ``--rt-seconds`` of wall time).  When it is at least ``--rt-margin`` (1.25) the
row runs in real time (``--speed 1``, host paced on the wall clock).  Otherwise the AVR is slowed to
``--rt-share`` (0.6) of the measured factor, at most 1 (``hardware emulate --speed S``), the physics
answers every tick before the AVR goes on (``hardware emulate --lockstep``; ``--no-lockstep``: up to 4
ticks of lag, which an AVR at 1.36 x real time showed in 36 % of its ticks, docs/rig.md), and the host is
paced on the devices' clock (``hardware run --pace device``): the run's time base is the device clock, so
the host's control period, delays and integral stand for the same values in the arms' time;
``--host-gate-ms`` (default 7, >= one control period + one device loop) keeps a descheduled host from
letting the AVR run ahead.  The host's own latency still counts in the arms' time (at the AVR's speed);
the default gains have no margin for it past about 3.3 ms (docs/rig.md, "The computation delay's
cliff").  The row says which mode it used and how stale the IMU registers were.

    python benchmarks/bench_rig_saturation.py [--duration 10] [--busy 2] [--rows a b c] [--json OUT]

``--busy N`` starts N ``yes > /dev/null`` processes for the whole benchmark and kills them (by their pid)
at the end.  Real time needs SCHED_FIFO (``--realtime-priority``, root); without it the devices' own
timing decides the emulated rows (read ``device_behind``).
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, REPO)
ELF = os.path.join(REPO, "hardware", "firmware", "build", "firmware.elf")


def load() -> float:
    """The 1-minute load average (``uptime``'s first figure)."""
    return os.getloadavg()[0]


def rig_mode_row(duration: float) -> dict:
    """Row (a): rig-mode simulate of scenario 2 with the configured (default) gains."""
    from teleop_drake.config import load_config
    from teleop_drake.gains import load_gains
    from teleop_drake.stability.model import LoopGains
    from teleop_drake.stability.rig_synthesis import rig_run

    cfg = load_config("scenario2")
    r = rig_run(cfg, LoopGains.from_preset(load_gains(cfg.gains)), duration)
    return {"saturated": r["saturated_fraction"], "peak_asked": r["peak_asked_torque"], "mse": r["mse"],
            "on_time": None, "device_behind": None, "mode": "simulated time", "failure": r["failure"]}


def simavr_realtime_factor(elf: str, seconds: float) -> float:
    """AVR seconds per wall second of the two firmware devices (harness + physics) as fast as they go
    (``speed`` 0), the smaller of the two, after a 100-tick warm-up."""
    from teleop_drake.config import load_config
    from teleop_drake.hardware.firmware_device import make_firmware_devices

    devs = make_firmware_devices(elf, load_config("scenario2"), count=2, speed=0.0, link="tcp")
    for d in devs:
        d.start()
    try:
        for d in devs:
            d.wait_ticks(100, timeout=120)
        k0 = [d.stats["ticks"] for d in devs]
        t0 = time.perf_counter()
        time.sleep(seconds)
        wall = time.perf_counter() - t0
        return min((d.stats["ticks"] - k) * d.tick_us * 1e-6 / wall for d, k in zip(devs, k0))
    finally:
        for d in devs:
            d.stop()


def emulated_row(args, firmware: bool) -> dict:
    """Rows (b) and (c): ``hardware emulate --link tcp`` (+ ``--firmware``) and ``hardware run`` in their
    own processes; the figures from the run's metrics.json."""
    from teleop_drake.hardware.cli import emulator_stats, read_emulator_ports

    extra, run_extra, mode = [], ["--pace", "wall"], "real time, host paced on the wall clock"
    rtf = None
    if firmware:
        rtf = simavr_realtime_factor(args.firmware, args.rt_seconds)
        if rtf < args.rt_margin:
            speed = min(1.0, round(args.rt_share * rtf, 3))   # never faster than the arms' real time
            extra = ["--speed", repr(speed), "--host-gate-ms", repr(args.host_gate_ms)]
            run_extra = ["--pace", "device", "--timeout", "2"]
            mode = (f"simavr at {rtf:.3g} x real time here: AVR slowed to speed {speed:g}, host paced on the device "
                    f"clock (--pace device), AVR gated {args.host_gate_ms:g} ms past the host's last byte")
        lockstep = args.lockstep and rtf < args.rt_margin      # on the device clock only
        extra = ["--firmware", args.firmware] + extra + (["--lockstep"] if lockstep else [])
        if lockstep:
            mode += "; physics in lock-step with the AVR (--lockstep)"
    out_dir = tempfile.mkdtemp(prefix="bench_rig_sat_")
    emu = None
    try:
        emu = subprocess.Popen([sys.executable, "-m", "teleop_drake.cli", "hardware", "emulate", "--scenario",
                                "scenario2", "--link", "tcp", "--seed", str(args.seed), "--realtime-priority",
                                str(args.device_priority), *extra],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
        ports = read_emulator_ports(emu.stdout)
        cmd = [sys.executable, "-m", "teleop_drake.cli", "hardware", "run", "--local", ports["local"], "--remote",
               ports["remote"], "--scenario", "scenario2", "--duration", str(args.duration), "--out", out_dir,
               "--no-plot", "--no-estop-key", "--realtime-priority", str(args.realtime_priority), *run_extra]
        run = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO,
                             timeout=max(600.0, 40 * args.duration / (rtf if rtf else 1.0)))
    finally:
        out = ""
        if emu is not None:
            emu.send_signal(signal.SIGINT)
            try:
                out, _ = emu.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                emu.kill()
                out, _ = emu.communicate()
    path = os.path.join(out_dir, "metrics.json")
    if not os.path.isfile(path):
        return {"mode": mode, "failure": f"hardware run exit {run.returncode}: {run.stderr.strip()[-300:]}",
                "realtime_factor": rtf}
    with open(path) as f:
        metrics = json.load(f)
    loop = metrics["loop"]
    row = {"saturated": [loop[s]["saturated_fraction"] for s in ("local", "remote")],
           "peak_asked": [loop[s]["peak_asked_torque"] for s in ("local", "remote")], "mse": loop["mse"],
           "on_time": metrics["stats"]["cycle"].get("on_time_fraction"), "device_behind": metrics.get("device_behind"),
           "exit": run.returncode, "stop_reason": metrics.get("stop_reason"), "mode": mode, "realtime_factor": rtf,
           "out": out_dir}
    dev = emulator_stats(out)
    keys = ("imu_lag_ticks",) if firmware else ("max_tick_gap_ms", "late_ticks", "max_behind_ms")
    row["device"] = {s: {k: dev[s].get(k) for k in keys} for s in dev}
    return row


def imu_lag_note(row: dict) -> str:
    """The firmware row's IMU staleness: per arm, the share of enabled ticks whose MPU6050 registers were
    0, 1, 2, ... ticks (2 ms each) old (harness.c ``imu_lag``)."""
    parts = []
    for side, dev in (row.get("device") or {}).items():
        hist = dev.get("imu_lag_ticks")
        if hist and sum(hist):
            total = sum(hist)
            worst = max(k for k, c in enumerate(hist) if c)
            parts.append(f"{side} IMU registers >= 1 tick old in {100 * (total - hist[0]) / total:.1f} % of ticks, "
                         f">= 2 in {100 * sum(hist[2:]) / total:.1f} %, worst {worst} ticks")
    return "; ".join(parts)


def _pct(x):
    return "—" if x is None else f"{100 * x:.2f} %"


def print_row(name: str, row: dict, ref_mse) -> None:
    if "saturated" not in row:
        print(f"| {name} | {row.get('failure')} | | | | | {row['load_before']:.2f} / {row['load_after']:.2f} |")
        return
    ratio = "—" if ref_mse is None else " / ".join(f"{m / r:.2f}" for m, r in zip(row["mse"], ref_mse))
    device_clock = "device clock" in row["mode"]   # on time and behind are judged against the wall clock
    on_time = f"n/a, paced on the device clock (wall: {_pct(row['on_time'])})" if device_clock else _pct(row["on_time"])
    behind = "—" if row["device_behind"] is None else str(row["device_behind"])
    if device_clock:
        behind = f"n/a, AVR slowed on purpose (wall-clock mark: {behind})"
    print(f"| {name} | {_pct(row['saturated'][0])} / {_pct(row['saturated'][1])} | "
          f"{' / '.join(f'{m:.3g}' for m in row['mse'])} | {ratio} | {on_time} | {behind} | "
          f"{row['load_before']:.2f} / {row['load_after']:.2f} |", flush=True)
    lag = imu_lag_note(row)
    print(f"|   ({row['mode']}; peak asked {' / '.join(f'{p:.3g}' for p in row['peak_asked'])} N m"
          + (f"; {lag}" if lag else "") + (f"; {row['failure']}" if row.get("failure") else "") + ") |", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--busy", type=int, default=0, help="busy loops (yes > /dev/null) for the run")
    ap.add_argument("--rows", nargs="+", choices=("a", "b", "c"), default=["a", "b", "c"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--realtime-priority", type=int, default=50, help="hardware run's SCHED_FIFO priority")
    ap.add_argument("--device-priority", type=int, default=40, help="the emulated devices' SCHED_FIFO priority")
    ap.add_argument("--firmware", default=ELF, help="firmware.elf (make -C hardware/firmware sim)")
    ap.add_argument("--rt-seconds", type=float, default=4.0, help="wall time of the real-time-factor measurement")
    ap.add_argument("--rt-margin", type=float, default=1.25, help="real time if simavr runs at least this fast")
    ap.add_argument("--rt-share", type=float, default=0.6, help="else the AVR's speed, as a share of its factor")
    ap.add_argument("--host-gate-ms", type=float, default=7.0)
    ap.add_argument("--no-lockstep", dest="lockstep", action="store_false",
                    help="firmware row on the device clock: let the physics lag up to 4 ticks instead of answering "
                         "every tick before the AVR goes on (hardware emulate --lockstep, the default here)")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    for name, value, lo in (("--duration", args.duration, 0.5), ("--rt-seconds", args.rt_seconds, 0.5)):
        if not value >= lo:
            ap.error(f"{name} must be >= {lo:g}, got {value!r}")
    if not 0 <= args.busy <= 8:
        ap.error(f"--busy must lie in 0..8, got {args.busy!r}")
    if not 0 < args.rt_share < 1:
        ap.error(f"--rt-share must lie in (0, 1), got {args.rt_share!r}")
    if "c" in args.rows and not os.path.isfile(args.firmware):
        ap.error(f"--firmware: no such file {args.firmware} (make -C hardware/firmware sim)")
    busy = [subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) for _ in range(args.busy)]
    rows = {}
    try:
        for key, name, fn in (("a", "rig-mode simulate", lambda: rig_mode_row(args.duration)),
                              ("b", "Python devices over TCP", lambda: emulated_row(args, False)),
                              ("c", "firmware in simavr", lambda: emulated_row(args, True))):
            if key not in args.rows:
                continue
            before = load()
            row = fn()
            row.update(load_before=before, load_after=load(), busy_loops=args.busy)
            rows[name] = row
    finally:
        for b in busy:
            b.kill()
            b.wait()
    print(f"scenario 2, default gains, {args.duration:g} s, seed {args.seed}, {args.busy} busy loops")
    print("| loop | at tau_max after the ramp (local / remote) | tracking MSE (rad², joint 1 / 2) | MSE ratio to "
          "rig mode | host periods on time | device_behind | load before / after |")
    print("|---|---|---|---|---|---|---|")
    ref = rows.get("rig-mode simulate", {}).get("mse")
    for name, row in rows.items():
        print_row(name, row, ref)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"duration": args.duration, "busy": args.busy, "rows": rows}, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
