"""The hardware teleoperator: the simulation's diagram with both plants replaced by SerialArms,
run paced to real time (paper Section 4.2).

``run_hardware`` checks the output directory, opens and calibrates both arms, builds
``teleop_drake.station.make_teleop_station(config, hardware=arms)`` (unchanged controllers,
delay blocks and loggers; no simulated force sources, the forces are real), enables the motors
(each ENABLE followed at once by a zero COMMAND) and advances the simulator one control period at
a time against the wall clock, streaming every period to ``log.csv``.  It writes the same
``trajectory.npz`` / ``metrics.json`` as ``simulate`` (via ``teleop_drake.simulate.save_run``), with
loop-timing statistics in ``metrics.json["stats"]["loop"]`` and a ``degraded`` flag when too few
periods were on time.  Every exit path -- end of run, :class:`HardwareFault`, Ctrl-C, any
exception -- sends ENABLE(0) to both arms before closing them, and saves what was logged.
"""

from __future__ import annotations

import collections
import dataclasses as dc
import gc
import logging
import os
import tempfile
import threading
import time

import numpy as np

from ..signals import Deferred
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


REALTIME_ADVICE = ("for real-time scheduling run as root with --realtime-priority 50 (SCHED_FIFO), or give the "
                   "interpreter CAP_SYS_NICE (setcap cap_sys_nice+ep <python>) or an rtprio limit "
                   "(/etc/security/limits.conf), and keep other load off the machine")


@dc.dataclass
class HardwareRun:
    """Outcome of :func:`run_hardware`: the SimResult-compatible result, stop reason, statistics.

    ``degraded``: the run kept fewer than ``HardwareConfig.min_on_time`` of its control periods
    on time, so it does not show the controller of Section 4.2 at its design period.
    """

    result: object
    stop_reason: str
    fault: str
    stats: dict
    paths: dict = dc.field(default_factory=dict)
    degraded: bool = False
    message: str = ""


class StreamLog:
    """The run's trajectory (the signals of Figs. 13-14) streamed to ``log.csv`` while it runs:
    time, [q; qdot] and torque of both arms, one row per control period.  The control loop only
    appends the row's numbers to a queue; a writer thread formats and writes them every ``every``
    rows (a write to a busy disk can block for tens of milliseconds, which the 100 ms device
    watchdog must never see), so a crash, Ctrl-C or a device fault keeps what was logged up to
    then (at most ``every`` periods are lost on a hard kill)."""

    def __init__(self, path: str, n: int, every: int = 20):
        self.path = path
        self.every = max(1, int(every))
        self._fh = open(path, "w")
        cols = ["t"] + [f"{k}_{s}{j}" for s in ("l", "r") for k in ("q", "v") for j in range(n)]
        cols += [f"tau_{s}{j}" for s in ("l", "r") for j in range(n)]
        self._fh.write(",".join(cols) + "\n")
        self._fh.flush()
        self.rows = 0
        self._queue: collections.deque = collections.deque()
        self._wake = threading.Event()
        self._closing = False
        self.error: str = ""
        self._thread = threading.Thread(target=self._writer, name="stream-log", daemon=True)
        self._thread.start()

    def write(self, t: float, x_l, x_r, tau_l, tau_r) -> None:
        """Queue one row (no I/O here); wake the writer every ``every`` rows."""
        self._queue.append((t, *x_l, *x_r, *tau_l, *tau_r))
        self.rows += 1
        if self.rows % self.every == 0:
            self._wake.set()

    def _drain(self) -> None:
        lines = []
        while self._queue:
            lines.append(",".join(f"{float(v):.9g}" for v in self._queue.popleft()))
        if lines:
            self._fh.write("\n".join(lines) + "\n")
            self._fh.flush()

    def _writer(self) -> None:
        try:
            while not self._closing:
                self._wake.wait(0.5)
                self._wake.clear()
                self._drain()
        except (OSError, ValueError) as exc:
            self.error = str(exc)
            log.error("log.csv: %s", exc)

    def close(self) -> None:
        """Write what is queued, flush, fsync and close (idempotent)."""
        if self._fh.closed:
            return
        self._closing = True
        self._wake.set()
        self._thread.join(timeout=10.0)
        self._drain()
        os.fsync(self._fh.fileno())
        self._fh.close()


def deferred_sigint():
    """While in the control loop or cleaning up (disable the arms, restore scheduling, save the logs), a
    termination signal (Ctrl-C, SIGTERM, SIGHUP: :mod:`teleop_drake.signals`) is noted instead of
    raised, so it cannot cut a step or the cleanup short.  Main thread only."""
    return Deferred(escalate=False)


def _best_effort(action, what: str) -> None:
    try:
        action()
    except BaseException as exc:  # noqa: BLE001 - cleanup goes on whatever happens
        log.error("%s failed during cleanup: %s", what, exc)


def run_hardware(config, local_url: str, remote_url: str, settings: HardwareConfig | None = None,
                 duration: float | None = None, out_dir: str | None = None, calibrations: dict | None = None,
                 plot: bool = False, links: dict | None = None, echo=print) -> HardwareRun:
    """Run the teleoperation ``config`` (a TeleopConfig) on two serial arms in real time (Section 4.2).

    ``calibrations``: optional {side: Calibration}; sides without one are calibrated at start-up
    at their initial pose ``config.initial.q_l`` / ``q_r`` (arm at rest there, motors off).
    ``links``: prebuilt {side: ArmLink} (tests).  Raises :class:`HardwareError` if an arm cannot
    start or ``out_dir`` is not writable (checked before any port is opened).  Every control
    period is streamed to ``out_dir/log.csv``; a fault during the run stops it cleanly and is
    reported in ``HardwareRun.fault``.  Ctrl-C during the run sends ENABLE(0) to both arms, then
    the logged part is saved and returned with ``stop_reason == "interrupted"``; during start-up
    it propagates (after the disable).  Any other exception is re-raised after the disable and
    after the logged part was saved.  Both arms are enabled only after the diagram is built and
    initialised, the collector disabled and the scheduling set, each ENABLE followed at once by a
    zero COMMAND, so the device watchdog (100 ms) sees no gap before the first control period.
    """
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    from teleop_drake.metrics import tracking_metrics
    from teleop_drake.station import make_teleop_station
    from teleop_drake.simulate import SimResult, save_run

    settings = settings or HardwareConfig()
    settings.validate()
    duration = config.simulation.duration if duration is None else float(duration)
    if not (np.isfinite(duration) and duration > 0):
        raise HardwareError(f"run duration must be positive, got {duration!r}")
    config.simulation.duration = duration
    if out_dir:
        try:
            os.makedirs(out_dir, exist_ok=True)
            with tempfile.TemporaryFile(dir=out_dir):
                pass
        except OSError as exc:
            raise HardwareError(f"output directory {out_dir} is not writable: {exc.strerror or exc}") from None
    calibrations = calibrations or {}
    poses = {"local": config.initial.q_l, "remote": config.initial.q_r}
    urls = {"local": local_url, "remote": remote_url}
    links = links or {side: ArmLink(urls[side], side, settings, calibrations.get(side)) for side in SIDES}
    period = settings.period
    steps = int(round(duration / period))
    stop_reason, fault = "completed", ""
    compute, cpu = np.zeros(steps), np.zeros(steps)
    done = 0
    context = systems = arms = simulator = stream = None
    realtime = False
    gc_was_enabled = gc.isenabled()
    crash: BaseException | None = None
    startup_interrupt = False
    try:
        for side in SIDES:
            links[side].open()
        for side in SIDES:
            echo(f"{side} arm on {links[side].url}: "
                 + ("calibrating at rest" if side not in calibrations else "using the given calibration")
                 + f" (pose {np.round(poses[side], 3).tolist()})")
            links[side].start(pose_q=poses[side], calibrate=side not in calibrations)
        arms = {side: SerialArm(links[side], period, max_ticks=steps + 100) for side in SIDES}
        diagram, systems = make_teleop_station(config, hardware=arms)
        simulator = Simulator(diagram)
        # The arms are discrete here; the only continuous states are the controllers' integrals
        # of e, whose input changes at the control ticks: one fixed RK2 step per period suffices.
        ResetIntegratorFromFlags(simulator, "runge_kutta2", period)
        context = simulator.get_mutable_context()
        simulator.Initialize()
        realtime = set_realtime_priority(settings.realtime_priority)
        if out_dir:   # after the priority: its writer thread must not hold the GIL at a lower one
            stream = StreamLog(os.path.join(out_dir, "log.csv"), systems.n, settings.stream_every)
        echo(f"running {duration:g} s at {settings.rate:g} Hz ({steps} control periods"
             + (f", SCHED_FIFO {settings.realtime_priority}" if realtime else "") + "); Ctrl-C stops")
        gc.collect()      # before the enable: a collection costs 50-100 ms, the device watchdog is 100 ms
        gc.disable()      # a cyclic-GC pass mid-loop costs milliseconds; refcounting still frees
        for side in SIDES:
            links[side].enable()
            links[side].command_zero()
        start = time.perf_counter()
        local, remote = arms["local"], arms["remote"]
        # Ctrl-C in the loop is noted and honoured at the next period: raised inside a Drake callback,
        # a KeyboardInterrupt can surface as an unrelated error (pybind11 drops it in argument conversion).
        with deferred_sigint() as pressed:
            for k in range(steps):
                if pressed:
                    raise KeyboardInterrupt
                sleep_until(start + k * period)
                t0, c0 = time.perf_counter(), time.thread_time()
                simulator.AdvanceTo((k + 1) * period)
                compute[k] = time.perf_counter() - t0
                cpu[k] = time.thread_time() - c0
                done = k + 1
                if stream is not None:
                    stream.write(local.last_time, local.link.state(), remote.link.state(), local.last_tau,
                                 remote.last_tau)
    except HardwareFault as exc:
        stop_reason, fault = "fault", str(exc)
        log.error("%s", exc)
    except KeyboardInterrupt as exc:
        stop_reason = "interrupted"      # Ctrl-C: disable both arms (finally), keep what was logged
        if context is None:
            startup_interrupt = True
            crash = exc
    except BaseException as exc:  # noqa: BLE001 - a crash: disable, save what was logged, re-raise
        stop_reason, fault = "error", f"{type(exc).__name__}: {exc}"
        crash = exc
    finally:
        with deferred_sigint() as pressed:
            for side in SIDES:
                _best_effort(links[side].close, f"{side} arm close")      # ENABLE(0) first, then close
            if realtime:
                _best_effort(restore_normal_priority, "restoring normal scheduling")
            if gc_was_enabled:
                gc.enable()
            if stream is not None:
                _best_effort(stream.close, "closing the streamed log")
            if stop_reason == "interrupted":
                echo("interrupted: both arms disabled")
            if pressed:
                echo("Ctrl-C again during cleanup: ignored until the log is saved")
    if context is None:   # the loop never started
        if crash is not None:
            raise crash
        raise HardwareError(fault or "the hardware run could not start")
    with deferred_sigint():
        run = _finish(config, settings, systems, context, simulator, arms, links, stop_reason, fault,
                      compute[:done], cpu[:done], realtime, out_dir, plot, stream, SimResult, save_run,
                      tracking_metrics)
    if crash is not None and not startup_interrupt:
        raise crash
    return run


def _finish(config, settings, systems, context, simulator, arms, links, stop_reason, fault, compute, cpu,
            realtime, out_dir, plot, stream, SimResult, save_run, tracking_metrics) -> HardwareRun:
    """Metrics, loop statistics, the degraded verdict, and the files of a run (also a stopped one)."""
    from teleop_drake.station import logged_arrays

    period = settings.period
    data = logged_arrays(systems, context)   # real forces tau_h, tau_e are not measured on this rig: zeros
    metrics = tracking_metrics(data["t"], data["q_l"], data["q_r"], data["v_l"], data["v_r"], "")
    ticks = {side: arms[side].tick_times() for side in SIDES}
    cycle = loop_statistics(ticks["local"], period, compute, cpu=cpu)
    on_time = cycle.get("on_time_fraction")
    degraded = on_time is not None and on_time < settings.min_on_time
    message = ""
    if degraded:
        message = (f"degraded: only {on_time * 100:.1f} % of {cycle['periods']} control periods were within "
                   f"+-1 ms of {period * 1e3:g} ms (floor {settings.min_on_time * 100:g} %, --min-on-time); "
                   + REALTIME_ADVICE)
    if stop_reason != "completed":       # a stopped run is not judged converged/bounded
        metrics["verdict"] = stop_reason
        metrics["fault"] = fault
    elif degraded:
        metrics["verdict"] = "degraded"
    stats = {"mode": "hardware", "sim_time": context.get_time(), "stop_reason": stop_reason, "fault": fault,
             "degraded": degraded, "min_on_time": settings.min_on_time, "rate": settings.rate,
             "loop": {side: loop_statistics(ticks[side], period, arms[side].tick_costs()) for side in SIDES},
             "cycle": cycle,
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
        if stream is not None:
            paths["log"] = stream.path
        if plot and len(result.t) > 1:
            try:
                paths["figures"] = plot_hardware(result, out_dir)
            except Exception as exc:  # noqa: BLE001 - the data files are written; a figure is optional
                log.error("figures not written: %s", exc)
    return HardwareRun(result=result, stop_reason=stop_reason, fault=fault, stats=stats, paths=paths,
                       degraded=degraded, message=message)


def plot_hardware(result, out_dir: str) -> list:
    """Figures like Figs. 13-14 (angular positions and velocities of both arms) and the torques, titled
    with the scenario, seed and controller; a device fault that stopped the run is marked where the
    log ends (a dotted line labelled with the fault, from ``metrics["fault"]``)."""
    import os

    from teleop_drake.plots import Marks, plot_positions, plot_torques, plot_velocities, run_title

    marks = Marks()
    fault = str(result.metrics.get("fault") or "")
    if fault and len(result.t):
        marks.events.append((float(result.t[-1]), "fault: " + (fault if len(fault) <= 48 else fault[:45] + "...")))
    label = f"hardware, {result.config.controller}"
    title = run_title(result.config, label)
    paths = []
    for name, plot, what in (("positions", plot_positions, "joint positions and errors"),
                             ("velocities", plot_velocities, "joint velocities"),
                             ("torques", plot_torques, "control torques")):
        paths += plot([result], [label], os.path.join(out_dir, f"{name}.png"), title=f"{title}: {what}",
                      marks=[marks])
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
