"""The paced emulated rig (``hardware emulate --link tcp`` + ``hardware run``), idle or under busy loops
(docs/rig.md): the run's loop figures (metrics["loop"]), the devices' own timing (late loops, how far
behind, longest loop gap) and the host's mark (metrics["device_behind"]).

    python analysis/rig/paced.py --duration 10 --busy 0 --out analysis/rig/out/paced_idle
    python analysis/rig/paced.py --duration 10 --busy 2 --out analysis/rig/out/paced_busy2
    python analysis/rig/paced.py --duration 10 --busy 2 --device-priority 0 --out analysis/rig/out/paced_busy2_dev0
    python analysis/rig/paced.py --duration 10 --busy 2 --device-priority 0 --pace device --timeout 2 --out analysis/rig/out/paced_busy2_dev0_device
    python analysis/rig/paced.py --duration 10 --firmware hardware/firmware/build/firmware.elf --out analysis/rig/out/paced_firmware
    python analysis/rig/paced.py --duration 10 --busy 2 --device-priority 0 --pace device --timeout 2 --host-gate-ms 12 \
        --out analysis/rig/out/paced_busy2_dev0_device_gate

``--busy N`` starts N ``yes > /dev/null`` processes for the run and kills them (by their pid) after it.
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import time

from teleop_drake.hardware.cli import emulator_stats, read_emulator_ports


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--busy", type=int, default=0)
    ap.add_argument("--gains", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--realtime-priority", type=int, default=50, help="the host's SCHED_FIFO priority")
    ap.add_argument("--timeout", type=float, default=None, help="hardware run --timeout (sample timeout, s)")
    ap.add_argument("--pace", choices=("wall", "device"), default="wall", help="hardware run --pace")
    ap.add_argument("--firmware", default=None, help="hardware emulate --firmware ELF (the firmware in simavr)")
    ap.add_argument("--host-gate-ms", type=float, default=0.0,
                    help="> 0: the Python devices in this process (not hardware emulate), each waiting for the "
                         "host once it runs this far past the latest COMMAND (EmulatedDevice.host_gate)")
    ap.add_argument("--device-priority", type=int, default=40, help="the emulated devices' (0: normal scheduling)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    busy = [subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) for _ in range(args.busy)]
    emu = None
    if args.host_gate_ms > 0:
        return _in_process(args, busy)
    try:
        emu = subprocess.Popen([sys.executable, "-m", "teleop_drake.cli", "hardware", "emulate", "--scenario", "scenario2",
                                "--link", "tcp", "--seed", str(args.seed),
                                "--realtime-priority", str(args.device_priority)]
                               + (["--firmware", args.firmware] if args.firmware else []),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ports = read_emulator_ports(emu.stdout)
        cmd = [sys.executable, "-m", "teleop_drake.cli", "hardware", "run", "--local", ports["local"], "--remote",
               ports["remote"], "--scenario", "scenario2", "--duration", str(args.duration), "--out", args.out,
               "--no-plot", "--no-estop-key", "--realtime-priority", str(args.realtime_priority), "--pace", args.pace]
        if args.gains:
            cmd += ["--gains", args.gains]
        if args.timeout:
            cmd += ["--timeout", str(args.timeout)]
        run = subprocess.run(cmd, capture_output=True, text=True)
    finally:
        if emu is not None:
            emu.send_signal(signal.SIGINT)
            out, _ = emu.communicate(timeout=30)
        for b in busy:
            b.kill()
            b.wait()
    devices = emulator_stats(out)
    with open(os.path.join(args.out, "metrics.json")) as f:
        metrics = json.load(f)
    loop = metrics["loop"]
    keys = ("max_tick_gap_ms", "late_ticks", "max_behind_ms")
    row = {"busy_loops": args.busy, "device_priority": args.device_priority, "firmware": bool(args.firmware), "pace": args.pace, "load_after": os.getloadavg()[0], "exit": run.returncode, "stop_reason": metrics.get("stop_reason"),
           "saturated": [loop[s]["saturated_fraction"] for s in ("local", "remote")],
           "peak_asked": [loop[s]["peak_asked_torque"] for s in ("local", "remote")], "mse": loop["mse"],
           "on_time": metrics["stats"]["cycle"].get("on_time_fraction"),
           "device_behind": metrics.get("device_behind"),
           "host_seen_behind_ms": {s: metrics["stats"]["device_clock"][s]["max_behind_ms"] for s in ("local", "remote")},
           "device": {s: {k: devices[s].get(k) for k in keys} for s in devices}}
    with open(os.path.join(args.out, "paced.json"), "w") as f:
        json.dump(row, f, indent=1)
    print(json.dumps(row))


def _in_process(args, busy):
    """The two Python devices in this process with ``host_gate``, ``hardware run`` as a subprocess."""
    from teleop_drake.config import load_config
    from teleop_drake.hardware.cli import make_emulated_devices
    from teleop_drake.hardware.loop import set_realtime_priority

    config = load_config("scenario2")
    if args.device_priority:
        set_realtime_priority(args.device_priority)     # inherited by the device threads
    devices = make_emulated_devices(config, 2, seed=args.seed, link="tcp")
    try:
        for dev in devices:
            dev.host_gate = args.host_gate_ms * 1e-3
            dev.start()
        cmd = [sys.executable, "-m", "teleop_drake.cli", "hardware", "run", "--local", devices[0].path, "--remote",
               devices[1].path, "--scenario", "scenario2", "--duration", str(args.duration), "--out", args.out,
               "--no-plot", "--no-estop-key", "--realtime-priority", str(args.realtime_priority), "--pace", args.pace]
        if args.timeout:
            cmd += ["--timeout", str(args.timeout)]
        run = subprocess.run(cmd, capture_output=True, text=True)
    finally:
        for dev in devices:
            dev.stop()
        for b in busy:
            b.kill()
            b.wait()
    with open(os.path.join(args.out, "metrics.json")) as f:
        metrics = json.load(f)
    loop = metrics["loop"]
    row = {"busy_loops": args.busy, "device_priority": args.device_priority, "host_gate_ms": args.host_gate_ms,
           "pace": args.pace, "load_after": os.getloadavg()[0], "exit": run.returncode,
           "stop_reason": metrics.get("stop_reason"),
           "saturated": [loop[s]["saturated_fraction"] for s in ("local", "remote")],
           "peak_asked": [loop[s]["peak_asked_torque"] for s in ("local", "remote")], "mse": loop["mse"],
           "device_behind": metrics.get("device_behind"),
           "device": {dev.name: {k: dev.stats.get(k) for k in ("max_tick_gap_ms", "late_ticks", "max_behind_ms",
                                                                "gate_waits")} for dev in devices}}
    with open(os.path.join(args.out, "paced.json"), "w") as f:
        json.dump(row, f, indent=1)
    print(json.dumps(row))


if __name__ == "__main__":
    main()
