#!/usr/bin/env python3
"""Benchmark of the hardware path (issue 5): two emulated devices, 200 Hz, 20 s.

The emulators run in their own process (``teleop-drake hardware emulate``, pseudo-terminals), so
the host process sees what it would see with two Arduinos on USB.  Measured:

* the fraction of control periods within +-1 ms of nominal (wall-clock spacing of the SerialArm
  updates), and the host's compute time per cycle (one ``Simulator.AdvanceTo`` of one period:
  both SerialArm updates with serial I/O, estimator and motor model, the controllers, the delay
  blocks, the integrator and the loggers);
* the tracking error (Table III metrics, e = q_l - q_r) against the pure simulation of the same
  scenario (same config, forces, initial state, true masses and delay profiles), and the RMS
  difference between the hardware and simulated trajectories.

Usage: python benchmarks/bench_hardware.py [--scenario scenario2] [--duration 20] [--rate 200]
           [--out out/bench_hardware]
Targets (issue 5): >= 99 % of periods on time, host time per cycle < 1 ms.
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, REPO)


def start_emulator(scenario: str, duration: float, extra=()):
    cmd = [sys.executable, "-m", "teleop_drake.hardware.cli", "hardware", "emulate", "--scenario", scenario,
           "--duration", str(duration), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=REPO)
    paths = {}
    deadline = time.time() + 60
    while len(paths) < 2 and time.time() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        if ":" in line and line.split(":", 1)[0] in ("local", "remote"):
            name, path = line.split(":", 1)
            paths[name] = path.strip()
    if len(paths) < 2:
        proc.kill()
        raise RuntimeError("the emulator did not print its ports")
    return proc, paths


def trajectory_difference(hw, sim) -> dict:
    """RMS and max of the hardware-minus-simulation positions, on the hardware's time grid."""
    out = {}
    for key in ("q_l", "q_r"):
        h = getattr(hw, key)
        s = np.stack([np.interp(hw.t, sim.t, getattr(sim, key)[:, j]) for j in range(h.shape[1])], axis=1)
        d = h - s
        out[key] = {"rms": np.sqrt(np.mean(d ** 2, axis=0)).tolist(), "max": np.max(np.abs(d), axis=0).tolist()}
    return out


def estimation_error(hw, truth_dir: str) -> dict:
    """Estimated (logged SerialArm output) minus true (emulator) joint state, eq. (54) on the
    emulated IMUs.  The emulator's clock starts at its first ENABLE, within ~1 ms of the run's t = 0."""
    out = {}
    for side, tag in (("local", "l"), ("remote", "r")):
        path = os.path.join(truth_dir, f"{side}_truth.npz")
        if not os.path.isfile(path):
            continue
        truth = np.load(path)
        if truth["t"].size < 2:
            continue
        t = hw.t[(hw.t > 0.05) & (hw.t < truth["t"][-1])]
        res = {}
        for key, arr in (("q", getattr(hw, f"q_{tag}")), ("v", getattr(hw, f"v_{tag}"))):
            est = np.stack([np.interp(t, hw.t, arr[:, j]) for j in range(2)], axis=1)
            true = np.stack([np.interp(t, truth["t"], truth[key][:, j]) for j in range(2)], axis=1)
            d = est - true
            res[key] = {"rms": np.sqrt(np.mean(d ** 2, axis=0)).tolist(), "max": np.max(np.abs(d), axis=0).tolist()}
        out[side] = res
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="scenario2")
    ap.add_argument("--gains", default=None)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--out", default=os.path.join(REPO, "out", "bench_hardware"))
    ap.add_argument("--latency-ms", type=float, default=0.0, help="emulated one-way USB latency")
    ap.add_argument("--realtime-priority", type=int, default=0,
                    help="SCHED_FIFO priority for host loop and emulator (root; 0 = normal scheduling)")
    args = ap.parse_args(argv)

    from teleop_drake.config import load_config
    from teleop_drake.hardware.diagram import run_hardware
    from teleop_drake.hardware.settings import HardwareConfig
    from teleop_drake.simulate import save_run, simulate

    config = load_config(args.scenario)
    if args.gains:
        config.gains = args.gains
    config.simulation.duration = args.duration
    truth_dir = os.path.join(args.out, "emulator_truth")
    extra = ["--truth-dir", truth_dir, "--latency-ms", str(args.latency_ms)]
    if args.realtime_priority:
        extra += ["--realtime-priority", str(max(1, args.realtime_priority - 10))]
    proc, paths = start_emulator(args.scenario, args.duration + 30.0, extra)
    time.sleep(0.5)
    try:
        settings = HardwareConfig(rate=args.rate, realtime_priority=args.realtime_priority)
        t0 = time.perf_counter()
        hw = run_hardware(config, paths["local"], paths["remote"], settings, duration=args.duration,
                          out_dir=os.path.join(args.out, "hardware"), plot=True)
        hw_wall = time.perf_counter() - t0
    finally:
        proc.send_signal(2)          # SIGINT: the emulator stops and writes its true trajectories
        try:
            emu_out, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            emu_out = ""
    sim_config = load_config(args.scenario)
    if args.gains:
        sim_config.gains = args.gains
    sim_config.simulation.duration = args.duration
    sim = simulate(sim_config)
    save_run(sim, os.path.join(args.out, "simulation"))

    cycle = hw.stats["cycle"]
    report = {
        "scenario": args.scenario, "gains": config.gains, "controller": config.controller,
        "duration": args.duration, "rate": args.rate, "latency_ms": args.latency_ms, "stop_reason": hw.stop_reason, "fault": hw.fault,
        "wall_time_incl_calibration": hw_wall,
        "periods": cycle.get("periods"),
        "on_time_fraction": cycle.get("on_time_fraction"),
        "period_std_ms": cycle.get("period_std", float("nan")) * 1e3,
        "period_abs_error_p99_ms": cycle.get("period_abs_error_p99", float("nan")) * 1e3,
        "host_compute_ms": {k: cycle[k] * 1e3 for k in ("compute_mean", "compute_p50", "compute_p99", "compute_max",
                                                        "cpu_mean", "cpu_p50", "cpu_p99", "cpu_max")},
        "load_average_at_end": os.getloadavg(),
        "realtime_priority": hw.stats.get("realtime_priority", 0),
        "integrator": hw.stats.get("integrator"),
        "host_compute_over_1ms_fraction": cycle.get("compute_over_1ms_fraction"),
        "serial_arm_update_ms": {side: {k: hw.stats["loop"][side][k] * 1e3 for k in ("compute_mean", "compute_p99")}
                                 for side in ("local", "remote")},
        "links": hw.stats["links"],
        "tracking": {
            "hardware": {k: hw.result.metrics[k] for k in ("mse", "max_abs_error", "final_abs_error", "verdict")},
            "simulation": {k: sim.metrics[k] for k in ("mse", "max_abs_error", "final_abs_error", "verdict")},
        },
        "hardware_minus_simulation": trajectory_difference(hw.result, sim),
        "estimation_error": estimation_error(hw.result, truth_dir),
        "emulator": emu_out.strip().splitlines()[-2:] if emu_out else [],
    }
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "report.json"), "w") as fh:
        json.dump(report, fh, indent=2)
    print(json.dumps(report, indent=2))
    ok = (report["on_time_fraction"] or 0) >= 0.99 and report["host_compute_ms"]["compute_mean"] < 1.0
    print(f"targets (>= 99 % on time, < 1 ms per cycle): {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
