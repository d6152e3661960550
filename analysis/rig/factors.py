"""One factor at a time in rig mode (docs/rig.md): what makes the emulated rig's motors saturate.

Each row changes one thing from the full rig loop (scenario 2, default gains, seed 0, 10 s) and
reports the periods at tau_max after the ramp (local / remote; in the release window 0.5-1.5 s and
after it), the peak asked torque, and the tracking MSE of the host's estimates and of the true
states.  Writes the rows (JSON) and the traces of the first rows (npz) for analysis/rig/figure.py.

    python analysis/rig/factors.py --duration 10 --out analysis/rig/out/factors --only 0 1 2 3 4 5 6 7 8 9 10 11
    python analysis/rig/factors.py --duration 10 --out analysis/rig/out/factors_extra --only 12 13
    python analysis/rig/factors.py --duration 10 --out analysis/rig/out/factors_gate --only 14
"""

import argparse
import copy
import json
import os
import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from teleop_drake.config import load_config, with_gains_loaded
from teleop_drake.gains import load_gains
from teleop_drake.metrics import time_average
from teleop_drake.station import logged_arrays, make_teleop_station, rig_metrics


def _damping(value):
    def change(config):
        preset = copy.deepcopy(load_gains(config.gains))
        for side in (preset.local, preset.remote):
            side.damping = [float(value)]
        preset.name = f"certified-robust, f22 = {value:g}"
        config.gains = preset
    return change


def _set(path, value):
    def change(config):
        obj = config
        *head, last = path.split(".")
        for name in head:
            obj = getattr(obj, name)
        setattr(obj, last, value)
    return change


def _all(*changes):
    def change(config):
        for c in changes:
            c(config)
    return change


FACTORS = [
    ("full rig (200 Hz, eq. (54), noise, delay 0, masses drawn)", []),
    ("release mid-period (hold + 2.5 ms)", [_set("rig.hold", 0.5025)]),
    ("estimator off (true state at the samples)", [_set("rig.estimator", False)]),
    ("IMU noise off", [_set("rig.imu_noise", False)]),
    ("computation delay 2 ms", [_set("rig.computation_delay", 0.002)]),
    ("computation delay 4 ms", [_set("rig.computation_delay", 0.004)]),
    ("no mass mismatch (nominal masses)", [_set("simulation.true_masses", False)]),
    ("rate 1 kHz (device loop 2 kHz)", [_set("rig.rate", 1000.0), _set("rig.device_rate", 2000.0),
                                        _set("rig.device_phase", 0.00025)]),
    ("sampling + hold alone (true state, ideal motor)", [_set("rig.estimator", False), _set("rig.motor", False)]),
    ("damping f22 = -100", [_damping(-100.0)]),
    ("damping f22 = -50", [_damping(-50.0)]),
    ("damping f22 = -100, estimator off", [_damping(-100.0), _set("rig.estimator", False)]),
    ("host 1 kHz (device loop 500 Hz)", [_set("rig.rate", 1000.0)]),
    ("rate 1 kHz, device 2 kHz, filter time constant kept (alpha 0.995)",
     [_set("rig.rate", 1000.0), _set("rig.device_rate", 2000.0), _set("rig.device_phase", 0.00025),
      _set("rig.alpha", 0.995)]),
    ("eq. (54) gated: no accelerometer angle beyond 1 +- 0.15 g", [_set("rig.accel_gate", 0.15)]),
]


def run(changes, duration):
    """Rig-mode run through Drake's own Simulator on the station's default context."""
    config = with_gains_loaded(load_config("scenario2"))
    config.simulation.duration = duration
    config.rig.enabled = True
    _all(*changes)(config)
    diagram, systems = make_teleop_station(config)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(config.simulation.simulator, simulator)
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    loop = rig_metrics(systems)["loop"]
    logs = {side: path.host.log() for side, path in systems.rig.items()}
    truth = logged_arrays(systems, simulator.get_context())
    tau_max = loop["tau_max"]
    windows = {}
    for side, log in logs.items():
        at = np.any(np.abs(log["sent"]) >= tau_max * (1 - 1e-9), axis=1)
        release = (log["t"] >= 0.5) & (log["t"] < 1.5)
        later = log["t"] >= 1.5
        windows[side] = [float(at[release].mean()), float(at[later].mean())]
    e = truth["q_l"] - truth["q_r"]
    mse_true = [float(x) for x in time_average(truth["t"], e ** 2)]
    n = systems.n
    est_err = {side: float(np.max(np.abs(np.interp(log["t"], truth["t"], truth[f"q_{side[0]}"][:, 0]) - log["x"][:, 0])))
               for side, log in logs.items()}
    return {"loop": loop, "windows": windows, "mse_true": mse_true, "max_estimate_error_j1": est_err,
            "wall_s": wall}, logs, truth


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--out", default=os.path.join("analysis", "rig", "out", "factors"))
    ap.add_argument("--only", type=int, nargs="*", help="row numbers to run (default all)")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rows = []
    traces = {}
    for i, (label, changes) in enumerate(FACTORS):
        if args.only and i not in args.only:
            continue
        figures, logs, truth = run(changes, args.duration)
        loop = figures["loop"]
        row = {"row": i, "factor": label,
               "saturated": [loop[s]["saturated_fraction"] for s in ("local", "remote")],
               "saturated_release_window": [figures["windows"][s][0] for s in ("local", "remote")],
               "saturated_after_1.5s": [figures["windows"][s][1] for s in ("local", "remote")],
               "peak_asked": [loop[s]["peak_asked_torque"] for s in ("local", "remote")],
               "mse_estimates": loop["mse"], "mse_true": figures["mse_true"],
               "max_estimate_error_j1": figures["max_estimate_error_j1"], "wall_s": figures["wall_s"]}
        rows.append(row)
        print(json.dumps(row), flush=True)
        if i in (0, 2, 9):
            r = logs["remote"]
            traces[f"row{i}"] = {"t": r["t"], "x": r["x"], "sent": r["sent"], "raw": r["raw"],
                                 "truth_t": truth["t"], "truth_q_r": truth["q_r"]}
    with open(os.path.join(args.out, "factors.json"), "w") as f:
        json.dump(rows, f, indent=1)
    np.savez(os.path.join(args.out, "traces.npz"),
             **{f"{k}_{name}": v for k, d in traces.items() for name, v in d.items()})


if __name__ == "__main__":
    main()
