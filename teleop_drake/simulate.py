"""Run a teleoperation config through Drake's Simulator and collect logs and metrics.

config -> :func:`teleop_drake.station.make_teleop_station` -> Simulator (``SimulatorConfig``
with an error-controlled integrator, divergence monitor) -> VectorLogSink logs ->
:class:`SimResult` (trajectories + Table III metrics).
"""

import dataclasses as dc
import json
import os
import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import EventStatus

from . import controllers
from .config import TeleopConfig, dump_config, simulator_fields
from .gains import as_matrix, gains_name
from .divergence import DivergenceMonitor
from .metrics import tracking_metrics
from .nominal import NominalModel
from .station import logged_arrays, make_teleop_station, set_initial_conditions

TRAJECTORY_KEYS = ("t", "q_l", "q_r", "v_l", "v_r", "tau_l", "tau_r", "tau_h", "tau_e", "T_l", "T_r")


@dc.dataclass
class SimResult:
    """Trajectories (arrays shaped (samples, n) or (samples,)), metrics and run statistics."""

    config: TeleopConfig
    t: np.ndarray
    q_l: np.ndarray
    q_r: np.ndarray
    v_l: np.ndarray
    v_r: np.ndarray
    tau_l: np.ndarray
    tau_r: np.ndarray
    tau_h: np.ndarray
    tau_e: np.ndarray
    T_l: np.ndarray
    T_r: np.ndarray
    metrics: dict
    true_masses: dict
    stats: dict

    def arrays(self) -> dict:
        """The trajectory arrays by their ``trajectory.npz`` key."""
        return {k: getattr(self, k) for k in TRAJECTORY_KEYS}


STIFF_RATE = 150.0  # 1/s: above it RK3's steps are stability-limited (< 17 ms) and radau3 is usually faster


def stiffness_estimate(config: TeleopConfig, systems) -> float:
    """Fastest velocity-damping rate that the explicit RK3 would have to resolve, max λ(M⁻¹ D_eff) in 1/s.

    D_eff = D (force damping, eqs. (13)–(14)) + the controller's damping (its registry entry's
    ``damping``, e.g. −f22 M̄ for IDA-PBC, eq. (27)), evaluated with the nominal M at the initial
    configurations and 16 seeded random ones.
    """
    n = systems.n
    spec = controllers.get(config.controller)
    nominal = NominalModel(systems.nominal_plant)
    rng = np.random.default_rng(12345)
    configurations = [np.asarray(config.initial.q_l), np.asarray(config.initial.q_r)]
    configurations += list(rng.uniform(-np.pi, np.pi, size=(16, n)))
    rate = 0.0
    for side, force in (("local", config.human), ("remote", config.environment)):
        damping = as_matrix(force.damping, n, "damping") if systems.forces else np.zeros((n, n))
        for q in configurations:
            M = nominal.mass_matrix(q)
            D = damping.copy()
            if spec.damping is not None:
                D += spec.damping(config, side, M)
            rate = max(rate, float(np.max(np.abs(np.linalg.eigvals(np.linalg.solve(M, D))))))
    return rate


def choose_integrator(config: TeleopConfig, systems) -> str:
    """The configured scheme, or for ``auto`` radau3 if stiff (rate > STIFF_RATE) else runge_kutta3."""
    scheme = config.simulation.simulator.integration_scheme
    if scheme != "auto":
        return scheme
    return "radau3" if stiffness_estimate(config, systems) > STIFF_RATE else "runge_kutta3"


def configure_integrator(simulator: Simulator, scheme: str, sim_cfg) -> None:
    """Apply ``sim_cfg.simulator`` (Drake's SimulatorConfig) with ``auto`` resolved to ``scheme``."""
    applied = SimulatorConfig(**{**simulator_fields(sim_cfg.simulator), "integration_scheme": scheme})
    ApplySimulatorConfig(applied, simulator)


def simulate(config: TeleopConfig, progress: bool = False) -> SimResult:
    """Simulate one run; stops early (flagged diverged) when the state leaves the bounds.

    ``progress``: show a tqdm bar (it appears only if the run lasts more than 2 s of wall time).
    """
    diagram, systems = make_teleop_station(config)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    set_initial_conditions(diagram, context, systems, config)
    scheme = choose_integrator(config, systems)
    configure_integrator(simulator, scheme, config.simulation)
    sim_cfg = config.simulation
    plant_contexts = {s: p.GetMyContextFromRoot(context) for s, p in systems.plants.items()}
    n = systems.n
    failure = {"reason": ""}

    watch = DivergenceMonitor(n, sim_cfg.q_bound, sim_cfg.v_bound)  # bounds, growth, step collapse

    def monitor(root_context):
        xl = systems.plants["local"].GetPositionsAndVelocities(plant_contexts["local"])
        xr = systems.plants["remote"].GetPositionsAndVelocities(plant_contexts["remote"])
        reason = watch.check(root_context.get_time(), xl, xr)
        if reason:
            failure["reason"] = f"{reason} at t = {root_context.get_time():.3f} s"
            return EventStatus.ReachedTermination(diagram, failure["reason"])
        return EventStatus.DidNothing()

    simulator.set_monitor(monitor)
    start = time.perf_counter()
    simulator.Initialize()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sim_cfg.duration, unit="sim s", delay=2.0, desc=config.name,
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")
    chunk = sim_cfg.duration / 100.0
    try:
        while context.get_time() < sim_cfg.duration and not failure["reason"]:
            target = min(sim_cfg.duration, context.get_time() + chunk)
            before = context.get_time()
            try:
                simulator.AdvanceTo(target)
            except RuntimeError as exc:  # e.g. the integrator's step size collapsed
                failure["reason"] = f"integrator failure at t = {context.get_time():.3f} s: {exc}"
            if bar is not None:
                bar.update(context.get_time() - before)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    data = logged_arrays(systems, context)
    metrics = tracking_metrics(data["t"], data["q_l"], data["q_r"], data["v_l"], data["v_r"],
                               failure["reason"])
    integrator = simulator.get_integrator()
    sim_time = context.get_time()
    stats = {"wall_time": wall, "sim_time": sim_time, "realtime_factor": sim_time / wall if wall > 0 else float("inf"),
             "steps": integrator.get_num_steps_taken(),
             "derivative_evaluations": integrator.get_num_derivative_evaluations(),
             "integrator": scheme, "accuracy": sim_cfg.simulator.accuracy,
             "max_step": sim_cfg.simulator.max_step_size}
    metrics["wall_time"] = wall
    return SimResult(config=config, metrics=metrics, true_masses={k: v.tolist() for k, v in systems.true_masses.items()},
                     stats=stats, **data)


def _gains_label(config: TeleopConfig) -> str:
    spec = controllers.get(config.controller)
    return gains_name(config.gains) if spec.uses_gain_preset else config.controller


def save_run(result: SimResult, out_dir: str) -> dict:
    """Write ``trajectory.npz``, ``metrics.json`` and ``config.yaml`` into out_dir; returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = {"trajectory": os.path.join(out_dir, "trajectory.npz"),
             "metrics": os.path.join(out_dir, "metrics.json"),
             "config": os.path.join(out_dir, "config.yaml")}
    np.savez(paths["trajectory"], **result.arrays())
    with open(paths["metrics"], "w") as f:
        json.dump({**result.metrics, "true_masses": result.true_masses, "stats": result.stats,
                   "scenario": result.config.name, "controller": result.config.controller,
                   "gains": _gains_label(result.config)}, f, indent=2)
    with open(paths["config"], "w") as f:
        f.write(dump_config(result.config))
    return paths
