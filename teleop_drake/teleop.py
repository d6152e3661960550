"""A live teleoperation session: a person drives the local arm from the browser, paced to real time.

The operator moves a target q* — Meshcat joint sliders (:class:`pydrake.multibody.meshcat.JointSliders`),
their keyboard keys, or the browser gamepad's sticks — and the local arm is pulled towards it by the
operator's hand, a spring-damper whose torque is τ_h (eq. (13)'s form, :func:`teleop_drake.forces.hand_force`).
The remote arm follows through the delay blocks (eqs. (9)–(10)) with the configured controller
(eqs. (27)–(28) or the P+d law) and meets the scenario's environment (by default the table of
scenario ``wall``, a Drake contact).  ``operator_file`` replays a recorded target trace instead
(CSV: a header row, then time and one joint target per joint).

The session ends at its duration, on the browser's "Stop and save" button, when the browser tab
closes, when the state diverges, or on Ctrl-C; whatever ends it, what was logged is saved
(``trajectory.npz``, ``metrics.json``, ``config.yaml`` as :func:`teleop_drake.simulate.save_run`),
with the session's timing in ``metrics.json["session"]``.
"""

import csv
import dataclasses as dc
import math
import time

import numpy as np
from pydrake.multibody.meshcat import JointSliders
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from .config import TeleopConfig
from .errors import ConfigError
from .metrics import diverged_reason, tracking_metrics
from .simulate import Interrupt, SimResult, configure_integrator, choose_integrator
from .station import contact_metrics, logged_arrays, make_teleop_station, set_initial_conditions

PERIOD = 0.01            # s: the session's clock tick (on-time statistics)
CHUNK = 0.05             # s of simulated time between checks of the buttons and the connection
DEFAULT_HAND = (2.0, 0.1)  # S_l (N·m/rad), D_l (N·m·s/rad) when the scenario's human has no spring
INCREMENT_KEYS = ("KeyQ", "KeyW", "KeyE", "KeyR", "KeyT", "KeyY")
DECREMENT_KEYS = ("KeyA", "KeyS", "KeyD", "KeyF", "KeyG", "KeyH")
STOP_BUTTON = "Stop and save"
SAVE_BUTTON = "Save now"


def joint_range(plant, q_bound: float = math.pi) -> tuple:
    """(lower, upper) of the operator's targets: the model's joint limits within ±min(π, q_bound)."""
    bound = min(math.pi, q_bound)
    lower = np.maximum(plant.GetPositionLowerLimits(), -bound)
    upper = np.minimum(plant.GetPositionUpperLimits(), bound)
    return lower, upper


def read_operator_file(path: str, n: int, lower, upper, option: str = "--operator") -> tuple:
    """(times, targets (k, n)) of a recorded operator target q*(t) (the hand's target, eq. (13)'s form);
    ConfigError naming the file's first bad row.

    Format: CSV with a header row, then rows ``time, q1*, ..., qn*`` (s, rad), times >= 0 and
    strictly increasing, every target inside the joint range [lower, upper].
    """
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except OSError as exc:
        raise ConfigError(option, f"cannot read {path}: {exc.strerror}") from None
    except (UnicodeDecodeError, csv.Error):
        raise ConfigError(option, f"{path}: not a CSV text file") from None
    if len(rows) < 2:
        raise ConfigError(option, f"{path}: needs a header row and at least one data row")
    header, data = rows[0], rows[1:]
    if all(_is_number(c) for c in header):
        raise ConfigError(option, f"{path}: the first row must be a header (time, then one name per joint)")
    times, targets = [], []
    for k, row in enumerate(data, start=2):
        if len(row) != n + 1:
            raise ConfigError(option, f"{path} line {k}: needs {n + 1} fields (time and {n} joint targets), got {len(row)}")
        try:
            values = [float(c) for c in row]
        except ValueError:
            raise ConfigError(option, f"{path} line {k}: not a number in {row!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(option, f"{path} line {k}: values must be finite")
        t, q = values[0], np.array(values[1:])
        if t < 0 or (times and t <= times[-1]):
            raise ConfigError(option, f"{path} line {k}: time {t:g} must be >= 0 and after the previous row's")
        outside = [j for j in range(n) if not lower[j] <= q[j] <= upper[j]]
        if outside:
            j = outside[0]
            raise ConfigError(option, f"{path} line {k}: joint {j + 1} target {q[j]:g} rad is outside the "
                                      f"joint range [{lower[j]:g}, {upper[j]:g}]")
        times.append(t)
        targets.append(q)
    return np.array(times), np.array(targets)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def target_trajectory(times, targets) -> PiecewisePolynomial:
    """The operator's trace as a first-order hold (held before the first and after the last row)."""
    times = np.asarray(times, dtype=float)
    values = np.asarray(targets, dtype=float).T
    if len(times) == 1:
        return PiecewisePolynomial(values[:, :1])
    return PiecewisePolynomial.FirstOrderHold(times, values)


class SessionClock(LeafSystem):
    """Records (simulated time, wall time) every PERIOD = 10 ms of simulated time (real-time statistics)."""

    def __init__(self, period: float = PERIOD):
        super().__init__()
        self.period = period
        self.samples = []
        self.DeclarePeriodicPublishEvent(period, 0.0, self._tick)

    def _tick(self, context):
        self.samples.append((context.get_time(), time.perf_counter()))

    def statistics(self) -> dict:
        """Achieved real-time ratio and the fraction of 10 ms periods reached no later than one
        period after their real-time deadline (lag <= 10 ms)."""
        if len(self.samples) < 2:
            return {"realtime_ratio": float("nan"), "periods": len(self.samples), "on_time_fraction": float("nan"),
                    "max_lag_s": float("nan"), "median_lag_s": float("nan"), "p95_lag_s": float("nan")}
        t, w = np.array(self.samples).T
        lag = (w - w[0]) - (t - t[0])
        return {"realtime_ratio": float((t[-1] - t[0]) / (w[-1] - w[0])), "periods": int(len(t) - 1),
                "on_time_fraction": float(np.mean(lag[1:] <= self.period)), "max_lag_s": float(np.max(lag)),
                "median_lag_s": float(np.median(lag[1:])), "p95_lag_s": float(np.percentile(lag[1:], 95))}


@dc.dataclass
class SessionOptions:
    """How a session runs: ``duration`` (s), ``operator_file`` (CSV, None: the browser),
    ``headless`` (do not wait for a browser), ``connect_timeout`` (s to wait for one),
    ``realtime_rate`` (1.0: real time; 0: as fast as possible, for tests of a scripted trace);
    ``integrator``: the scheme for the session; ``auto`` (default) picks by the loop's stiffness
    estimate (:func:`teleop_drake.simulate.choose_integrator`) even where the scenario names one,
    because for a live session short explicit runge_kutta3 steps pace more evenly than radau3's long
    ones with Jacobian updates unless the loop is stiff; "" keeps the scenario's."""

    duration: float = 120.0
    operator_file: str | None = None
    headless: bool = False
    connect_timeout: float = 30.0
    realtime_rate: float = 1.0
    integrator: str = "auto"


def prepare_config(config: TeleopConfig, duration: float) -> TeleopConfig:
    """The scenario for a live session: no scripted τ_h0 (the person is the operator), a hand spring
    (DEFAULT_HAND if the scenario's human has none), the session's duration."""
    config.human.times = [0.0]
    n_values = len(config.initial.q_l)
    config.human.values = [[0.0] * n_values]
    if not np.any(config.human.stiffness):
        config.human.stiffness = [DEFAULT_HAND[0]]
        config.human.damping = [DEFAULT_HAND[1]]
    config.simulation.duration = duration
    config.validate()
    return config


class TeleopSession:
    """One live session: the station with the operator's hand, its target source and the clock.

    Build it, then :meth:`run` (or :meth:`advance_to` step by step, e.g. from a test that moves
    the sliders through Meshcat's Python API), then :meth:`result` / :meth:`save`.
    """

    def __init__(self, config: TeleopConfig, meshcat, options: SessionOptions, interrupt: Interrupt | None = None):
        self.config = config
        self.meshcat = meshcat
        self.options = options
        self._interrupt = interrupt or Interrupt()   # a caller's: a stop asked before the session counts
        builder = DiagramBuilder()
        station, systems = make_teleop_station(config, meshcat=meshcat, operator=True)
        self.systems = systems
        builder.AddSystem(station)
        n = systems.n
        display = systems.view.plants["local"] if systems.view is not None else systems.plants["local"]
        self.lower, self.upper = joint_range(systems.plants["local"], config.simulation.q_bound)
        q0 = np.asarray(config.initial.q_l, dtype=float)
        if np.any(q0 < self.lower) or np.any(q0 > self.upper):
            raise ConfigError("initial.q_l", f"{q0.tolist()} is outside the joint range")
        self.sliders = None
        if options.operator_file:
            times, targets = read_operator_file(options.operator_file, n, self.lower, self.upper)
            self.trace = (times, targets)
            source = builder.AddNamedSystem("operator_trace", TrajectorySource(target_trajectory(times, targets)))
        else:
            if meshcat is None:
                raise ConfigError("--operator", "without a Meshcat view a session needs a recorded operator file")
            self.trace = None
            source = builder.AddNamedSystem("operator_sliders", JointSliders(
                meshcat, display, initial_value=q0, lower_limit=self.lower, upper_limit=self.upper, step=0.005,
                decrement_keycodes=list(DECREMENT_KEYS[:n]), increment_keycodes=list(INCREMENT_KEYS[:n])))
            self.sliders = source
        builder.Connect(source.get_output_port(), station.GetInputPort("operator_target"))
        self.clock = builder.AddNamedSystem("session_clock", SessionClock())
        self.diagram = builder.Build()
        self.diagram.set_name("teleop_session")
        self.station = station
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        set_initial_conditions(station, self.context, systems, config)
        if options.integrator:
            config.simulation.simulator.integration_scheme = options.integrator
        self.scheme = choose_integrator(config, systems)
        configure_integrator(self.simulator, self.scheme, config.simulation)
        self.simulator.set_target_realtime_rate(options.realtime_rate)
        self.end_reason = ""
        self._diverged = ""
        self._plant_contexts = {s: p.GetMyContextFromRoot(self.context) for s, p in systems.plants.items()}
        self.simulator.set_monitor(self._monitor)
        self.slider_names = self._slider_names()
        if meshcat is not None:
            meshcat.AddButton(STOP_BUTTON, "Escape")
            meshcat.AddButton(SAVE_BUTTON)
        self._started = False
        self._had_browser = False
        self._wall_start = None
        self._saves = 0
        self._out = None

    def _slider_names(self) -> list:
        if self.sliders is None:
            return []
        display = self.systems.view.plants["local"]
        return [display.get_joint(index).name() for index in display.GetJointIndices()
                if display.get_joint(index).num_positions() == 1]

    def _monitor(self, root_context):
        sim = self.config.simulation
        n = self.systems.n
        xl = self.systems.plants["local"].GetPositionsAndVelocities(self._plant_contexts["local"])
        xr = self.systems.plants["remote"].GetPositionsAndVelocities(self._plant_contexts["remote"])
        reason = diverged_reason(xl[:n], xr[:n], xl[n:], xr[n:], sim.q_bound, sim.v_bound)
        if reason:
            self._diverged = f"{reason} at t = {root_context.get_time():.3f} s"
            return EventStatus.ReachedTermination(self.diagram, self._diverged)
        return EventStatus.DidNothing()

    def wait_for_browser(self) -> None:
        """Wait up to ``connect_timeout`` for a browser (not in headless mode); ConfigError if none comes."""
        if self.options.headless or self.meshcat is None:
            return
        deadline = time.monotonic() + self.options.connect_timeout
        while self.meshcat.GetNumActiveConnections() == 0:
            if self._interrupt.requested:
                return
            if time.monotonic() > deadline:
                raise ConfigError("--connect-timeout", f"no browser opened {self.meshcat.web_url()} within "
                                                       f"{self.options.connect_timeout:g} s (open it, or run with --headless)")
            time.sleep(0.05)
        self._had_browser = True

    def start(self) -> None:
        """Initialize the simulator (t = 0)."""
        if not self._started:
            self.simulator.Initialize()
            self._wall_start = time.perf_counter()
            self._started = True

    def check(self) -> str:
        """Why the session must end now ('' to go on): buttons, a closed tab, divergence, duration."""
        if self._diverged:
            return f"diverged: {self._diverged}"
        if self._interrupt.requested:
            return f"interrupted at t = {self.context.get_time():.2f} s"
        if self.context.get_time() >= self.options.duration - 1e-9:
            return "duration reached"
        if self.meshcat is not None:
            if self.meshcat.GetButtonClicks(STOP_BUTTON) > 0:
                return "stopped from the browser"
            connections = self.meshcat.GetNumActiveConnections()
            if connections > 0:
                self._had_browser = True
            elif self._had_browser and not self.options.headless:
                return f"the browser tab closed at t = {self.context.get_time():.2f} s"
        return ""

    def poll_gamepad(self, dt: float) -> None:
        """Browser gamepad: left stick x/y and right stick y nudge the first joints' targets (1 rad/s at full tilt)."""
        if self.sliders is None:
            return
        pad = self.meshcat.GetGamepad()
        if pad.index is None or not pad.axes:
            return
        axes = [pad.axes[0], -pad.axes[1]] + ([-pad.axes[3]] if len(pad.axes) > 3 else [])
        for name, axis, lo, hi in zip(self.slider_names, axes, self.lower, self.upper):
            if abs(axis) > 0.1:
                value = self.meshcat.GetSliderValue(name) + axis * dt
                self.meshcat.SetSliderValue(name, float(np.clip(value, lo, hi)))

    def advance_to(self, t: float) -> str:
        """Advance to simulated time t in CHUNK steps, handling the browser; returns the end reason ('' if none)."""
        self.start()
        while self.context.get_time() < t - 1e-12:
            reason = self.check()
            if reason:
                self.end_reason = reason
                return reason
            if self.meshcat is not None and self.meshcat.GetButtonClicks(SAVE_BUTTON) > self._saves:
                self._saves = self.meshcat.GetButtonClicks(SAVE_BUTTON)
                if self._out:
                    self.save(self._out)
            target = min(t, self.context.get_time() + CHUNK, self.options.duration)
            try:
                self.simulator.AdvanceTo(target)
            except RuntimeError as exc:
                self.end_reason = f"integrator failure at t = {self.context.get_time():.3f} s: {exc}"
                return self.end_reason
            if self.meshcat is not None:
                self.poll_gamepad(CHUNK)
        reason = self.check()
        if reason:
            self.end_reason = reason
        return reason

    def run(self, out: str | None = None) -> str:
        """Run until the session ends (see :meth:`check`); Ctrl-C ends it too.  Saves to ``out`` at the end.

        The first Ctrl-C only sets a flag that the loop honours between chunks: a KeyboardInterrupt raised
        inside a Drake callback can surface as an unrelated error (pybind11 drops it while converting an
        argument), so it is never raised there.  A second Ctrl-C raises at once."""
        self._out = out
        try:
            with self._interrupt:
                self.start()  # draws the initial pose, so a browser that connects sees both arms at once
                self.wait_for_browser()
                self.simulator.ResetStatistics()  # real-time pacing counts from now, not from the wait
                self.clock.samples.clear()
                self._wall_start = time.perf_counter()
                self.advance_to(self.options.duration)
            if not self.end_reason:
                self.end_reason = "duration reached"
        except KeyboardInterrupt:
            self.end_reason = f"interrupted at t = {self.context.get_time():.2f} s"
        finally:
            if out and self._started:
                self.save(out)
        return self.end_reason

    def result(self) -> SimResult:
        """The logged session as a :class:`SimResult` (same arrays and metrics as a simulation)."""
        data = logged_arrays(self.systems, self.context)
        metrics = tracking_metrics(data["t"], data["q_l"], data["q_r"], data["v_l"], data["v_r"], self._diverged)
        metrics.update(contact_metrics(self.systems, self.context))
        wall = time.perf_counter() - self._wall_start if self._wall_start else 0.0
        session = {"end_reason": self.end_reason or "running", "operator": self.options.operator_file or "browser",
                   "hand_stiffness": list(self.config.human.stiffness), "hand_damping": list(self.config.human.damping),
                   **self.clock.statistics()}
        metrics["session"] = session
        metrics["wall_time"] = wall
        metrics["status"] = ("interrupted" if self.end_reason.startswith("interrupted") else
                             "complete" if self.end_reason else "partial")
        sim_time = self.context.get_time()
        stats = {"wall_time": wall, "sim_time": sim_time, "realtime_factor": sim_time / wall if wall > 0 else float("inf"),
                 "steps": self.simulator.get_integrator().get_num_steps_taken(), "integrator": self.scheme}
        return SimResult(config=self.config, metrics=metrics,
                         true_masses={k: v.tolist() for k, v in self.systems.true_masses.items()}, stats=stats, **data)

    def save(self, out: str) -> dict:
        """Write trajectory.npz, metrics.json and config.yaml of what was logged so far."""
        from .simulate import save_run

        return save_run(self.result(), out)
