"""The hardware teleoperator: the simulation's diagram with both plants replaced by SerialArms,
run paced to real time (paper Section 4.2).

``run_hardware`` opens and calibrates both arms, builds
``teleop_drake.station.make_teleop_station(config, hardware=arms)`` (unchanged controllers,
delay blocks and loggers; no simulated force sources, the forces are real), enables the motors and
advances the simulator one control period at a time against the wall clock.  It writes the same
``trajectory.npz`` / ``metrics.json`` as ``simulate`` (via ``teleop_drake.simulate.save_run``), with
loop-timing statistics in ``metrics.json["stats"]["loop"]``.  Every exit path -- end of run,
:class:`HardwareFault`, Ctrl-C, any exception -- sends ENABLE(0) to both arms before closing them.
"""

from __future__ import annotations

import dataclasses as dc
import gc
import logging
import os
import time

import numpy as np

from .estimation import Calibration
from .serial_arm import ArmLink, HardwareError, HardwareFault, SerialArm
from .settings import HardwareConfig

log = logging.getLogger("teleop_drake.hardware")
SIDES = ("local", "remote")


def sleep_until(target: float, spin: float = 0.0004) -> None:
    """Sleep to ``target`` (perf_counter seconds): coarse sleep, then a short spin for precision."""
    while True:
        left = target - time.perf_counter()
        if left <= 0:
            return
        if left > spin:
            time.sleep(left - spin)


def loop_statistics(tick_times: np.ndarray, period: float, costs: np.ndarray | None = None,
                    tolerance: float = 1e-3, cpu: np.ndarray | None = None) -> dict:
    """Control-period statistics: fraction of periods within +-tolerance of nominal, jitter, and
    (if given) per-cycle host compute time, wall clock (``compute_*``) and CPU time (``cpu_*``)."""
    dt = np.diff(np.asarray(tick_times, dtype=float))
    out = {"periods": int(dt.size), "nominal_period": period}
    if dt.size:
        err = dt - period
        out.update({"on_time_fraction": float(np.mean(np.abs(err) <= tolerance)),
                    "period_mean": float(dt.mean()), "period_std": float(dt.std()),
                    "period_min": float(dt.min()), "period_max": float(dt.max()),
                    "period_abs_error_p99": float(np.quantile(np.abs(err), 0.99))})
    if costs is not None and len(costs):
        c = np.asarray(costs, dtype=float)
        out.update({"compute_mean": float(c.mean()), "compute_p50": float(np.median(c)),
                    "compute_p99": float(np.quantile(c, 0.99)), "compute_max": float(c.max()),
                    "compute_over_1ms_fraction": float(np.mean(c > 1e-3))})
    if cpu is not None and len(cpu):
        c = np.asarray(cpu, dtype=float)
        out.update({"cpu_mean": float(c.mean()), "cpu_p50": float(np.median(c)),
                    "cpu_p99": float(np.quantile(c, 0.99)), "cpu_max": float(c.max())})
    return out


def set_realtime_priority(priority: int) -> bool:
    """SCHED_FIFO at ``priority`` for this thread (and threads it starts later); False if refused.
    A real-time host for a control loop; needs root or CAP_SYS_NICE."""
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return True
    except (OSError, AttributeError) as exc:
        log.warning("real-time priority %d refused (%s); running with normal scheduling", priority, exc)
        return False


def restore_normal_priority() -> None:
    """Back to SCHED_OTHER after a real-time run."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


@dc.dataclass
class HardwareRun:
    """Outcome of :func:`run_hardware`: the SimResult-compatible result, stop reason, statistics."""

    result: object
    stop_reason: str
    fault: str
    stats: dict
    paths: dict = dc.field(default_factory=dict)


def run_hardware(config, local_url: str, remote_url: str, settings: HardwareConfig | None = None,
                 duration: float | None = None, out_dir: str | None = None, calibrations: dict | None = None,
                 plot: bool = False, links: dict | None = None, echo=print) -> HardwareRun:
    """Run the teleoperation ``config`` (a TeleopConfig) on two serial arms in real time.

    ``calibrations``: optional {side: Calibration}; sides without one are calibrated at start-up
    at their initial pose ``config.initial.q_l`` / ``q_r`` (arm at rest there, motors off).
    ``links``: prebuilt {side: ArmLink} (tests).  Raises :class:`HardwareError` if an arm cannot
    start; a fault during the run stops it cleanly and is reported in ``HardwareRun.fault``.
    Ctrl-C (``KeyboardInterrupt``) during the run sends ENABLE(0) to both arms, then the logged part
    is saved and returned with ``stop_reason == "interrupted"``; during start-up it propagates
    (after the disable).
    """
    from pydrake.systems.analysis import Simulator

    from teleop_drake.station import logged_arrays, make_teleop_station
    from pydrake.systems.analysis import ResetIntegratorFromFlags

    from teleop_drake.simulate import SimResult, save_run
    from teleop_drake.metrics import tracking_metrics

    settings = settings or HardwareConfig()
    settings.validate()
    duration = config.simulation.duration if duration is None else float(duration)
    config.simulation.duration = duration
    calibrations = calibrations or {}
    poses = {"local": config.initial.q_l, "remote": config.initial.q_r}
    urls = {"local": local_url, "remote": remote_url}
    links = links or {side: ArmLink(urls[side], side, settings, calibrations.get(side)) for side in SIDES}
    period = settings.period
    stop_reason, fault = "completed", ""
    compute, cpu = [], []
    context = systems = arms = None
    realtime = False
    gc_was_enabled = gc.isenabled()
    try:
        for side in SIDES:
            links[side].open()
        for side in SIDES:
            echo(f"{side} arm on {links[side].url}: "
                 + ("calibrating at rest" if side not in calibrations else "using the given calibration")
                 + f" (pose {np.round(poses[side], 3).tolist()})")
            links[side].start(pose_q=poses[side], calibrate=side not in calibrations)
        arms = {side: SerialArm(links[side], period, max_ticks=int(duration / period) + 100) for side in SIDES}
        diagram, systems = make_teleop_station(config, hardware=arms)
        simulator = Simulator(diagram)
        # The arms are discrete here; the only continuous states are the controllers' integrals
        # of e, whose input changes at the control ticks: one fixed RK2 step per period suffices.
        ResetIntegratorFromFlags(simulator, "runge_kutta2", period)
        context = simulator.get_mutable_context()
        simulator.Initialize()
        for side in SIDES:
            links[side].enable()
        steps = int(round(duration / period))
        realtime = set_realtime_priority(settings.realtime_priority)
        gc_was_enabled = gc.isenabled()
        gc.collect()
        gc.disable()      # a cyclic-GC pass mid-loop costs milliseconds; refcounting still frees
        echo(f"running {duration:g} s at {settings.rate:g} Hz ({steps} control periods"
             + (f", SCHED_FIFO {settings.realtime_priority}" if realtime else "") + "); Ctrl-C stops")
        start = time.perf_counter()
        for k in range(steps):
            sleep_until(start + k * period)
            t0, c0 = time.perf_counter(), time.thread_time()
            simulator.AdvanceTo((k + 1) * period)
            compute.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
    except HardwareFault as exc:
        stop_reason, fault = "fault", str(exc)
        log.error("%s", exc)
    except KeyboardInterrupt:
        stop_reason = "interrupted"      # Ctrl-C: disable both arms (finally), keep what was logged
        if context is None:
            raise
    finally:
        for side in SIDES:
            links[side].close()      # ENABLE(0) first, then close
        if realtime:
            restore_normal_priority()
        if gc_was_enabled:
            gc.enable()
        if stop_reason == "interrupted":
            echo("interrupted: both arms disabled")
    if context is None:   # a fault before the loop could start
        raise HardwareError(fault or "the hardware run could not start")
    sim_time = context.get_time()
    data = logged_arrays(systems, context)   # real forces τ_h, τ_e are not measured on this rig: zeros
    metrics = tracking_metrics(data["t"], data["q_l"], data["q_r"], data["v_l"], data["v_r"], "")
    if stop_reason != "completed":       # a stopped run is not judged converged/bounded
        metrics["verdict"] = stop_reason
        metrics["fault"] = fault
    ticks = {side: arms[side].tick_times() for side in SIDES}
    costs = np.asarray(compute)
    stats = {"mode": "hardware", "sim_time": sim_time, "stop_reason": stop_reason, "fault": fault,
             "rate": settings.rate,
             "loop": {side: loop_statistics(ticks[side], period, arms[side].tick_costs()) for side in SIDES},
             "cycle": loop_statistics(ticks["local"], period, costs, cpu=np.asarray(cpu)),
             "realtime_priority": settings.realtime_priority if realtime else 0,
             "integrator": {"steps": simulator.get_integrator().get_num_steps_taken(),
                            "derivative_evaluations": simulator.get_integrator().get_num_derivative_evaluations()},
             "links": {side: links[side].stats() for side in SIDES},
             "calibration": {side: dc.asdict(links[side].estimator.calibration) for side in SIDES}}
    metrics["stop_reason"] = stop_reason
    result = SimResult(config=config, metrics=metrics, true_masses={}, stats=stats, **data)
    paths = {}
    if out_dir:
        paths = save_run(result, out_dir)
        if plot:
            paths["figures"] = plot_hardware(result, out_dir)
    return HardwareRun(result=result, stop_reason=stop_reason, fault=fault, stats=stats, paths=paths)


def plot_hardware(result, out_dir: str) -> list:
    """Figures like Figs. 13-14 (angular positions and velocities of both arms) and the torques."""
    import os

    from teleop_drake.plots import plot_positions, plot_torques, plot_velocities

    label = "hardware"
    paths = plot_positions([result], [label], os.path.join(out_dir, "positions.png"))
    paths += plot_velocities([result], [label], os.path.join(out_dir, "velocities.png"))
    paths += plot_torques([result], [label], os.path.join(out_dir, "torques.png"))
    return paths


def load_calibrations(local: str | None, remote: str | None) -> dict:
    """{side: Calibration} from the JSON files written by ``hardware calibrate``."""
    out = {}
    for side, path in (("local", local), ("remote", remote)):
        if path:
            try:
                out[side] = Calibration.load(path)
            except (OSError, ValueError, TypeError) as exc:
                raise HardwareError(f"{side} calibration file {path}: {exc}") from None
    return out
