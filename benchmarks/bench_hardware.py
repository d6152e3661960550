#!/usr/bin/env python3
"""Benchmark of the hardware path (paper Section 4.2): emulated devices, 200 Hz, 20 s.

Three measurements, each printed and written to ``OUT/report*.json``:

* ``run`` (default): the devices in their own process (``teleop-drake hardware emulate``, on
  pseudo-terminals) -- with ``--firmware`` the compiled firmware.elf on simavr
  (firmware in the loop), else the Python device -- and ``run_hardware`` in this process, as
  with two Arduinos on USB.  Measured: the fraction of control periods within +-1 ms of nominal,
  the host's compute time per cycle (one ``Simulator.AdvanceTo`` of one period: both SerialArm
  updates with serial I/O, estimator and motor model, the controllers, the delay blocks, the
  loggers), the tracking error (Table III metrics, e = q_l - q_r) against the pure simulation of
  the same scenario (same config, forces, initial state, true masses, delay profiles), the RMS
  difference between hardware and simulated trajectories, the estimation error against the
  emulator's truth, and, with ``--firmware``, the firmware's cycles per sample loop at 16 MHz
  (simavr counts them) against the 2 ms budget, and its flash / static RAM (avr-size).
* ``--trials N``: N consecutive trials of ``teleop-drake hardware emulate`` +
  ``teleop-drake hardware run --duration D`` (fresh processes each, as a user would), counting
  runs completed, degraded, ended ``starved`` (degraded: the host found itself starved and
  disabled both arms), stopped by a fault, and aborted at start; per trial the device watchdog
  trips and who was late (the host's longest silence towards an arm, the emulated device loop's
  longest gap, the longest gap between commands as the device received them).  ``--link tcp``:
  the Python devices on TCP sockets instead of pseudo-terminals (docs/hardware.md, "Load").

Usage:
  python benchmarks/bench_hardware.py [--firmware hardware/firmware/build/firmware.elf]
      [--scenario scenario2] [--duration 20] [--rate 200] [--realtime-priority 50] [--out DIR]
  python benchmarks/bench_hardware.py --trials 20 --trial-duration 10 --realtime-priority 50 --busy-loops 2
      [--link tcp] [--device-priority 40] [--firmware ELF]
Targets (issue 11): >= 99 % of periods on time with real-time priority; no run lost or aborted
at start in 20 consecutive runs under load.
"""

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, REPO)
FIRMWARE_DIR = os.path.join(REPO, "hardware", "firmware")

from teleop_drake.hardware.cli import emulator_stats, read_emulator_ports  # noqa: E402


def build_firmware(build_dir: str) -> str:
    """firmware.elf and simavr_harness into build_dir (make sim); returns the ELF path."""
    subprocess.run(["make", "-C", FIRMWARE_DIR, f"BUILD={build_dir}", "-j2", "sim"], check=True,
                   capture_output=True, text=True)
    return os.path.join(build_dir, "firmware.elf")


def firmware_size(elf: str) -> dict:
    """Flash (.text + .data) and static RAM (.data + .bss) of the ELF, avr-size -A."""
    out = subprocess.run(["avr-size", "-A", elf], capture_output=True, text=True, check=True).stdout
    sec = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\w+)\s+(\d+)", out, re.M)}
    return {"flash": sec.get(".text", 0) + sec.get(".data", 0), "flash_max": 32256,
            "static_ram": sec.get(".data", 0) + sec.get(".bss", 0), "ram_max": 2048}


def start_emulator(scenario: str, extra=(), env=None, nice: int = 0):
    """``hardware emulate`` in its own process (at niceness ``nice``); returns (process, {name: port})."""
    cmd = [sys.executable, "-m", "teleop_drake.hardware.cli", "hardware", "emulate", "--scenario", scenario, *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, env=env,
                            preexec_fn=(lambda: os.nice(nice)) if nice else None)
    paths = read_emulator_ports(proc.stdout)
    if len(paths) < 2:
        proc.kill()
        raise RuntimeError("the emulator did not print its ports: " + proc.stderr.read()[-500:])
    return proc, paths


def stop_emulator(proc) -> dict:
    """SIGINT; returns each device's final stats (the JSON lines it prints)."""
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return emulator_stats(out)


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
    emulated IMUs.  The emulator's clock starts at its release (the run's first ENABLE), within
    ~1 ms of the run's t = 0; with the firmware, in AVR time (equal to wall time unless the AVR
    slipped, see ``firmware.loop.slips``)."""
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


def device_priority_of(args) -> int:
    """SCHED_FIFO priority of the emulator: --device-priority, else realtime-priority - 10 (or 0)."""
    if args.device_priority is not None:
        return args.device_priority
    return max(1, args.realtime_priority - 10) if args.realtime_priority else 0


def estimation_error_device_clock(links, truth_dir: str) -> dict:
    """Estimate minus truth per SAMPLE, on the device clock (the frames' t_us against the
    emulator's ``t_device``): exact even when an emulated AVR fell behind the wall clock."""
    out = {}
    for side, link in links.items():
        path = os.path.join(truth_dir, f"{side}_truth.npz")
        if not os.path.isfile(path) or not link.sample_log:
            continue
        truth = np.load(path)
        if "t_device" not in truth.files or truth["t"].size < 2:
            continue
        log = np.asarray(link.sample_log)
        t = log[:, 0] * 1e-6
        sel = (t > truth["t_device"][0] + 0.05) & (t < truth["t_device"][-1])
        res = {}
        for key, col in (("q", 1), ("v", 3)):
            d = np.stack([log[sel, col + j] - np.interp(t[sel], truth["t_device"], truth[key][:, j])
                          for j in range(2)], axis=1)
            res[key] = {"rms": np.sqrt(np.mean(d ** 2, axis=0)).tolist(), "max": np.max(np.abs(d), axis=0).tolist(),
                        "median_abs": np.median(np.abs(d), axis=0).tolist()}
        out[side] = res
    return out


def bench_run(args, elf) -> dict:
    """One emulate + run_hardware session, against the pure simulation."""
    from teleop_drake.config import load_config
    from teleop_drake.hardware.diagram import run_hardware
    from teleop_drake.hardware.serial_arm import ArmLink
    from teleop_drake.hardware.settings import HardwareConfig
    from teleop_drake.simulate import save_run, simulate

    config = load_config(args.scenario)
    if args.gains:
        config.gains = args.gains
    config.simulation.duration = args.duration
    truth_dir = os.path.join(args.out, "emulator_truth")
    extra = ["--truth-dir", truth_dir]
    env = dict(os.environ)
    if elf:
        extra += ["--firmware", elf, "--speed", str(args.speed)]
        env["TELEOP_SIMAVR_HARNESS"] = os.path.join(os.path.dirname(elf), "simavr_harness")
    else:
        extra += ["--latency-ms", str(args.latency_ms)]
    if args.link != "pty":
        extra += ["--link", args.link]
    device_priority = device_priority_of(args)
    if device_priority:
        extra += ["--realtime-priority", str(device_priority)]
    proc, paths = start_emulator(args.scenario, extra, env, args.device_nice)
    time.sleep(0.5)
    try:
        settings = HardwareConfig(rate=args.rate, realtime_priority=args.realtime_priority, min_on_time=0.0,
                                  sample_timeout=args.timeout)
        links = {side: ArmLink(paths[side], side, settings) for side in ("local", "remote")}
        for link in links.values():
            link.sample_log = []
        t0 = time.perf_counter()
        hw = run_hardware(config, paths["local"], paths["remote"], settings, duration=args.duration, links=links,
                          out_dir=os.path.join(args.out, "hardware"), plot=True, echo=lambda s: None)
        hw_wall = time.perf_counter() - t0
        time.sleep(0.5)
    finally:
        emu = stop_emulator(proc)
    sim_config = load_config(args.scenario)
    if args.gains:
        sim_config.gains = args.gains
    sim_config.simulation.duration = args.duration
    sim = simulate(sim_config)
    save_run(sim, os.path.join(args.out, "simulation"))
    cycle = hw.stats["cycle"]
    report = {
        "device": "firmware in simavr" if elf else "python emulator",
        "scenario": args.scenario, "gains": config.gains, "controller": config.controller,
        "duration": args.duration, "rate": args.rate, "speed": args.speed if elf else 1.0,
        "sample_timeout": args.timeout, "stop_reason": hw.stop_reason, "fault": hw.fault,
        "wall_time_incl_calibration": hw_wall, "periods": cycle.get("periods"),
        "on_time_fraction": cycle.get("on_time_fraction"),
        "period_std_ms": cycle.get("period_std", float("nan")) * 1e3,
        "period_abs_error_p99_ms": cycle.get("period_abs_error_p99", float("nan")) * 1e3,
        "host_compute_ms": {k: cycle[k] * 1e3 for k in ("compute_mean", "compute_p50", "compute_p99", "compute_max",
                                                        "cpu_mean", "cpu_p50", "cpu_p99", "cpu_max")},
        "load_average_at_end": os.getloadavg(),
        "realtime_priority": hw.stats.get("realtime_priority", 0), "device_priority": device_priority, "device_nice": args.device_nice,
        "links": hw.stats["links"],
        "tracking": {
            "hardware": {k: hw.result.metrics[k] for k in ("mse", "max_abs_error", "final_abs_error", "verdict")},
            "simulation": {k: sim.metrics[k] for k in ("mse", "max_abs_error", "final_abs_error", "verdict")},
        },
        "hardware_minus_simulation": trajectory_difference(hw.result, sim),
        "estimation_error": estimation_error(hw.result, truth_dir),
        "estimation_error_device_clock": estimation_error_device_clock(links, truth_dir),
        "emulator": emu,
    }
    if elf:
        report["firmware"] = {"size": firmware_size(elf)}
        for side in ("local", "remote"):
            loop = emu.get(side, {}).get("loop")
            if loop:
                budget = 0.002 * loop["f_cpu"]
                report["firmware"][side] = {**loop, "sample_budget_cycles": budget,
                                            "sample_mean_fraction_of_budget": loop["sample_cycles_mean"] / budget,
                                            "sample_p99_fraction_of_budget": loop["sample_cycles_p99"] / budget,
                                            "sample_max_fraction_of_budget": loop["sample_cycles_max"] / budget}
    return report


def bench_trials(args, elf) -> dict:
    """``--trials`` consecutive emulate + ``hardware run`` CLI sessions."""
    outcomes = []
    env = dict(os.environ)
    extra = []
    if elf:
        extra = ["--firmware", elf]
        env["TELEOP_SIMAVR_HARNESS"] = os.path.join(os.path.dirname(elf), "simavr_harness")
    if args.link != "pty":
        extra += ["--link", args.link]
    device_priority = device_priority_of(args)
    if device_priority:
        extra += ["--realtime-priority", str(device_priority)]
    load_at_start = os.getloadavg()
    for k in range(args.trials):
        proc, paths = start_emulator(args.scenario, extra, env, args.device_nice)
        out_dir = os.path.join(args.out, f"trial{k}")
        cmd = [sys.executable, "-m", "teleop_drake.hardware.cli", "hardware", "run", "--local", paths["local"],
               "--remote", paths["remote"], "--scenario", args.scenario, "--duration", str(args.trial_duration),
               "--rate", str(args.rate), "--no-plot", "--out", out_dir]
        if args.realtime_priority:
            cmd += ["--realtime-priority", str(args.realtime_priority)]
        try:
            run = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=120, env=env)
        finally:
            device_stats = stop_emulator(proc)
        metrics = {}
        if os.path.isfile(os.path.join(out_dir, "metrics.json")):
            with open(os.path.join(out_dir, "metrics.json")) as fh:
                metrics = json.load(fh)
        stats = metrics.get("stats", {})
        t_end = stats.get("sim_time", 0.0)
        kind = {0: "completed", 3: "fault", 4: "degraded", 130: "interrupted"}.get(run.returncode, "error")
        if kind == "degraded" and stats.get("stop_reason") == "starved":
            kind = "starved"      # degraded: the host found itself starved and disabled both arms
        aborted_at_start = run.returncode != 0 and run.returncode != 4 and t_end < 0.1
        outcomes.append({"trial": k, "exit": run.returncode, "outcome": kind, "aborted_at_start": aborted_at_start,
                         "sim_time": t_end, "on_time_fraction": stats.get("cycle", {}).get("on_time_fraction"),
                         "fault": stats.get("fault", ""), "stderr": run.stderr.strip().splitlines()[-1:],
                         "watchdog_trips": sum(int(d.get("watchdog_trips", 0)) for d in device_stats.values()),
                         # who was late: the host's longest silence towards an arm, the device loop's own
                         # longest gap, and the longest gap between commands as the device received them
                         "host_max_command_gap_ms": max((lk.get("max_command_gap_ms", 0.0) for lk in
                                                         stats.get("links", {}).values()), default=None),
                         "device_max_tick_gap_ms": max((d.get("max_tick_gap_ms", 0.0) for d in device_stats.values()),
                                                       default=None),
                         "device_max_command_gap_ms": max((d.get("max_command_gap_ms", 0.0)
                                                           for d in device_stats.values()), default=None),
                         "enabled_at_exit": [d.get("enabled_at_exit") for d in device_stats.values()],
                         "latency_ms": {k: v for k, v in stats.get("cycle", {}).get("latency", {}).items()
                                        if k in ("p50", "p99", "max")},
                         "max_abs_tau_sent": metrics.get("safety", {}).get("max_abs_tau_sent"),
                         "max_abs_duty": metrics.get("safety", {}).get("max_abs_duty")})
        print(json.dumps(outcomes[-1]), flush=True)
    counts = {kind: sum(1 for o in outcomes if o["outcome"] == kind) for kind in
              ("completed", "degraded", "starved", "fault", "interrupted", "error")}
    return {"device": "firmware in simavr" if elf else "python emulator", "trials": args.trials,
            "trial_duration": args.trial_duration, "realtime_priority": args.realtime_priority,
            "link": args.link,
            "device_priority": device_priority, "device_nice": args.device_nice,
            "counts": counts, "aborted_at_start": sum(o["aborted_at_start"] for o in outcomes),
            "lost": sum(1 for o in outcomes if o["outcome"] in ("fault", "error")),
            "watchdog_trips": sum(o["watchdog_trips"] for o in outcomes),
            "busy_loops": args.busy_loops, "load_average_at_start": load_at_start,
            "load_average_at_end": os.getloadavg(), "outcomes": outcomes}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="scenario2")
    ap.add_argument("--gains", default=None)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--out", default=os.path.join(REPO, "out", "bench_hardware"))
    ap.add_argument("--latency-ms", type=float, default=0.0, help="emulated one-way USB latency (Python device)")
    ap.add_argument("--realtime-priority", type=int, default=0,
                    help="SCHED_FIFO priority for host loop and emulator (root; 0 = normal scheduling)")
    ap.add_argument("--device-priority", type=int, default=None,
                    help="SCHED_FIFO priority of the emulated devices (default: realtime-priority - 10, or 0)")
    ap.add_argument("--device-nice", type=int, default=0,
                    help="niceness of the emulator process (e.g. -10 as root: the devices, which stand for "
                         "microcontrollers with their own CPU, keep up on a loaded machine without SCHED_FIFO)")
    ap.add_argument("--firmware", nargs="?", const="build", default=None,
                    help="firmware in the loop: this firmware.elf (next to its simavr_harness); without a "
                         "value, build both into OUT/build")
    ap.add_argument("--speed", type=float, default=1.0, help="firmware in the loop: AVR time per wall second")
    ap.add_argument("--timeout", type=float, default=0.2,
                    help="host sample timeout (s); an emulated AVR can stall on a loaded machine")
    ap.add_argument("--trials", type=int, default=0, help="consecutive emulate + run trials instead of one run")
    ap.add_argument("--trial-duration", type=float, default=3.0)
    ap.add_argument("--link", choices=("pty", "tcp"), default="pty",
                    help="the devices on pseudo-terminals (default) or TCP sockets on 127.0.0.1")
    ap.add_argument("--busy-loops", type=int, default=0,
                    help="run this many busy-loop processes (sh 'while :; do :; done') during the trials, as load")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    elf = None
    if args.firmware == "build":
        elf = build_firmware(os.path.join(args.out, "build"))
    elif args.firmware:
        elf = os.path.abspath(args.firmware)
    if args.trials:
        busy = [subprocess.Popen(["sh", "-c", "while :; do :; done"]) for _ in range(args.busy_loops)]
        try:
            report = bench_trials(args, elf)
        finally:
            for proc in busy:
                proc.kill()
                proc.wait()
        name = "report_trials.json"
    else:
        report = bench_run(args, elf)
        name = "report.json"
    with open(os.path.join(args.out, name), "w") as fh:
        json.dump(report, fh, indent=2)
    print(json.dumps(report, indent=2))
    if args.trials:
        print(f"trials ({report['link']} link): {report['counts']}, aborted at start: {report['aborted_at_start']}, "
              f"lost: {report['lost']}, device watchdog trips: {report['watchdog_trips']} (busy loops {args.busy_loops}, load "
              f"{report['load_average_at_start'][0]:.1f} at start, {report['load_average_at_end'][0]:.1f} at end)")
    else:
        fw = report.get("firmware", {})
        for side in ("local", "remote"):
            if side in fw:
                f = fw[side]
                print(f"firmware {side}: sample loop {f['sample_cycles_mean']:.0f} cycles mean, p99 <= "
                      f"{f['sample_cycles_p99']}, max {f['sample_cycles_max']} of {f['sample_budget_cycles']:.0f} "
                      f"({f['sample_mean_fraction_of_budget'] * 100:.1f} % / {f['sample_p99_fraction_of_budget'] * 100:.1f} % "
                      f"/ {f['sample_max_fraction_of_budget'] * 100:.1f} % of 2 ms); AVR slips {f['slips']}")
        if "size" in fw:
            print(f"firmware size: flash {fw['size']['flash']} / 32256 B, static RAM {fw['size']['static_ram']} / 2048 B")
        c = report["host_compute_ms"]
        print(f"on time: {report['on_time_fraction'] * 100:.2f} % of {report['periods']} periods; host compute "
              f"mean {c['compute_mean']:.3f} ms, p99 {c['compute_p99']:.3f} ms; MSE(e) hardware "
              f"{report['tracking']['hardware']['mse']} vs simulation {report['tracking']['simulation']['mse']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
