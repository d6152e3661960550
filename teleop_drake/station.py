"""The teleop station: the teleoperator as one Drake Diagram (paper Fig. 1), simulated or real.

:func:`make_teleop_station` is the one builder that simulation, the hardware run and the study
use.  It exports the same ports whether the arms are simulated plants or hardware Systems:

    local_state, remote_state      [q; q̇] of each arm
    local_torque, remote_torque    the controllers' τ* (eqs. (27)–(28), or the chosen law)
    forward_delay, backward_delay  T_l(t), T_r(t)

    local arm ──state──► forward delay T_l ──► remote controller ──torque──► remote arm
    remote arm ─state──► backward delay T_r ──► local controller ──torque──► local arm
    human force (eq. 13) ──► local arm's applied_generalized_force  (+τ_h, eq. 1)
    environment force (eq. 14) ──► −1 ──► remote arm's applied_generalized_force  (−τ_e, eq. 2)

Every system is named; loggers are VectorLogSinks.  Any System with an ``actuation`` input and a
``state`` output ([q; q̇]) can stand in for an arm (``hardware={"local": ..., "remote": ...}``,
e.g. the SerialArm); the simulated force sources are then omitted, since the forces are real.
The controller is looked up in the registry (:mod:`teleop_drake.controllers`) by
``config.controller``.
"""

import dataclasses as dc

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, Gain, VectorLogSink

from .arm import draw_masses, make_arm_plant, nominal_masses, set_masses
from . import controllers
from .config import TeleopConfig
from .delay import VariableDelay
from .delay_profiles import make_profile
from .errors import ConfigError
from .forces import interaction_force
from .gains import resolve_gains
from .nominal import NominalModel

SIDES = ("local", "remote")


@dc.dataclass
class TeleopStation:
    """Handles to the named systems of a built station (``plants`` is empty for hardware arms)."""

    n: int
    arms: dict
    plants: dict
    controllers: dict
    delays: dict
    forces: dict
    loggers: dict
    true_masses: dict
    nominal_masses: np.ndarray
    nominal_plant: object = None
    gains: object = None


def run_seeds(config: TeleopConfig) -> list:
    """The four independent seed streams of a run: local masses, remote masses, forward and backward delay."""
    return np.random.SeedSequence(config.simulation.seed).spawn(4)


def draw_true_masses(config: TeleopConfig, plant) -> dict:
    """True link masses per side, uniform within ±mass_uncertainty of nominal (Section 4), seeded."""
    nominal = nominal_masses(plant)
    if not config.simulation.true_masses or config.arm.mass_uncertainty == 0:
        return {side: nominal.copy() for side in SIDES}
    seeds = run_seeds(config)
    return {side: draw_masses(plant, config.arm.mass_uncertainty, np.random.default_rng(seeds[i]))
            for i, side in enumerate(SIDES)}


def delay_profiles(config: TeleopConfig) -> dict:
    """The forward (T_l) and backward (T_r) delay profiles, seeded by simulation.seed."""
    seeds = run_seeds(config)
    duration = config.simulation.duration
    return {
        "forward": make_profile(config.forward_delay, duration, int(seeds[2].generate_state(1)[0]), "forward_delay"),
        "backward": make_profile(config.backward_delay, duration, int(seeds[3].generate_state(1)[0]), "backward_delay"),
    }


#: Memory the logs may take at most, as a fraction of the memory available at start.
LOG_MEMORY_FRACTION = 0.5


def log_memory_estimate(config: TeleopConfig, n: int) -> float:
    """A lower bound on the bytes the run's logs (and random delay profiles) take: at least one sample per ``max_step_size``
    (or per ``log_period``), eight loggers of [q; q̇] x 2, τ x 4 and T x 2 plus their times, with
    the loggers' doubling growth."""
    sim = config.simulation
    spacing = sim.log_period if sim.log_period > 0 else sim.simulator.max_step_size
    samples = sim.duration / spacing + 1
    columns = 2 * (2 * n) + 4 * n + 2 + 8
    knots = 0.0
    for delay in (config.forward_delay, config.backward_delay):
        segment = getattr(delay.profile, "segment", None)   # a random profile stores a knot per segment
        if segment:
            knots += (sim.duration + delay.h) / segment
    return 2.0 * samples * columns * 8 + 100.0 * knots


def available_memory() -> float:
    """Bytes of memory available now (MemAvailable), or +inf if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return float("inf")


def check_resources(config: TeleopConfig, n: int) -> None:
    """ConfigError on ``simulation.duration`` if the logs could not fit in memory (checked before the run)."""
    need, have = log_memory_estimate(config, n), available_memory()
    if need > LOG_MEMORY_FRACTION * have:
        raise ConfigError("simulation.duration",
                          f"{config.simulation.duration:g} s needs at least {need / 2**30:.3g} GiB of logs "
                          f"({have / 2**30:.3g} GiB available); shorten the run or set simulation.log_period")


def make_teleop_station(config: TeleopConfig, hardware: dict | None = None, meshcat=None):
    """Build the closed loop of eqs. (1)–(2) with the configured controller; returns (diagram, TeleopStation).

    ``hardware``: {"local": System, "remote": System} (``actuation`` in, ``state`` out) replacing
    the simulated plants; no force sources are added then.  ``meshcat``: a ``pydrake.geometry.Meshcat``
    to draw the arms in (3-D view).
    """
    config.validate()
    spec = controllers.get(config.controller)
    nominal_plant = make_arm_plant(config.arm)
    n = nominal_plant.num_velocities()
    config.validate(n)
    check_resources(config, n)
    preset = resolve_gains(config.gains) if spec.uses_gain_preset else None
    if meshcat is not None:
        raise ConfigError("meshcat", "the 3-D view is not part of this build")
    builder = DiagramBuilder()
    hardware = hardware or {}
    simulated = not hardware
    if not simulated and set(hardware) != set(SIDES):
        raise ConfigError("hardware", f"give a System for both sides {SIDES}, got {sorted(hardware)}")
    plants, arms = {}, {}
    for side in SIDES:
        given = hardware.get(side)
        arm = given if given is not None else make_arm_plant(config.arm)
        arm.set_name(f"{side}_arm")
        arms[side] = builder.AddSystem(arm)
        if given is None:
            plants[side] = arm
    profiles = delay_profiles(config)
    controllers_, delays, forces, loggers = {}, {}, {}, {}
    splitters = {}
    for side in SIDES:
        nominal = NominalModel(nominal_plant)
        controllers_[side] = builder.AddNamedSystem(f"{side}_controller",
                                                   spec.make_system(config, nominal, side))
        splitters[side] = builder.AddNamedSystem(f"{side}_state_split", Demultiplexer([n, n]))
        builder.Connect(arms[side].GetOutputPort("state"), splitters[side].get_input_port(0))
        builder.Connect(arms[side].GetOutputPort("state"), controllers_[side].GetInputPort("state"))
        builder.Connect(controllers_[side].GetOutputPort("torque"), arms[side].GetInputPort("actuation"))
    # forward: local -> remote (T_l); backward: remote -> local (T_r)
    for name, src, dst in (("forward", "local", "remote"), ("backward", "remote", "local")):
        delay = builder.AddNamedSystem(f"{name}_delay", VariableDelay(n, profiles[name]))
        builder.Connect(splitters[src].get_output_port(0), delay.GetInputPort("u"))
        builder.Connect(splitters[src].get_output_port(1), delay.GetInputPort("u_dot"))
        builder.Connect(delay.GetOutputPort("delayed"), controllers_[dst].GetInputPort("delayed_position"))
        delays[name] = delay
    if simulated:
        human = builder.AddNamedSystem("human", interaction_force(n, config.human, "human"))
        env = builder.AddNamedSystem("environment", interaction_force(
            n, config.environment, "environment", config.payload, plants["remote"], config.arm.tip_frame))
        minus = builder.AddNamedSystem("environment_reaction", Gain(-1.0, n))
        builder.Connect(plants["local"].get_state_output_port(), human.GetInputPort("state"))
        builder.Connect(plants["remote"].get_state_output_port(), env.GetInputPort("state"))
        builder.Connect(human.GetOutputPort("force"), plants["local"].get_applied_generalized_force_input_port())
        builder.Connect(env.GetOutputPort("force"), minus.get_input_port())
        builder.Connect(minus.get_output_port(), plants["remote"].get_applied_generalized_force_input_port())
        forces = {"human": human, "environment": env}
    period = config.simulation.log_period

    def log(name, port):
        sink = builder.AddNamedSystem(f"log_{name}", VectorLogSink(port.size(), period))
        builder.Connect(port, sink.get_input_port())
        loggers[name] = sink

    for side, tag in zip(SIDES, ("l", "r")):
        log(f"x_{tag}", arms[side].GetOutputPort("state"))
        log(f"tau_{tag}", controllers_[side].GetOutputPort("torque"))
    log("T_l", delays["forward"].GetOutputPort("delay"))
    log("T_r", delays["backward"].GetOutputPort("delay"))
    if simulated:
        log("tau_h", forces["human"].GetOutputPort("force"))
        log("tau_e", forces["environment"].GetOutputPort("force"))
    for side in SIDES:
        builder.ExportOutput(arms[side].GetOutputPort("state"), f"{side}_state")
        builder.ExportOutput(controllers_[side].GetOutputPort("torque"), f"{side}_torque")
    builder.ExportOutput(delays["forward"].GetOutputPort("delay"), "forward_delay")
    builder.ExportOutput(delays["backward"].GetOutputPort("delay"), "backward_delay")
    diagram = builder.Build()
    diagram.set_name("teleop_station")
    masses = draw_true_masses(config, nominal_plant)
    systems = TeleopStation(n=n, arms=arms, plants=plants, controllers=controllers_, delays=delays,
                            forces=forces, loggers=loggers, true_masses=masses,
                            nominal_masses=nominal_masses(nominal_plant), nominal_plant=nominal_plant,
                            gains=preset)
    return diagram, systems


def set_initial_conditions(diagram, context, systems: TeleopStation, config: TeleopConfig) -> None:
    """True masses into the plants' parameters, and the initial state of Section 4.1.1."""
    init = config.initial
    for side, (q, v) in zip(SIDES, ((init.q_l, init.v_l), (init.q_r, init.v_r))):
        plant = systems.plants.get(side)
        if plant is None:
            continue
        plant_context = plant.GetMyMutableContextFromRoot(context)
        set_masses(plant, plant_context, systems.true_masses[side])
        plant.SetPositions(plant_context, q)
        plant.SetVelocities(plant_context, v)


def logged_arrays(systems: TeleopStation, context) -> dict:
    """The station's logs as the arrays of ``trajectory.npz`` (t, q_l, v_l, q_r, v_r, tau_*, T_l, T_r).

    Forces that a station does not log (hardware: the real τ_h, τ_e are not measured) are zeros.
    """
    n = systems.n

    def log(name):
        sink = systems.loggers.get(name)
        if sink is None:
            return None
        found = sink.FindLog(context)
        return found.sample_times(), found.data().T

    t, xl = log("x_l")
    _, xr = log("x_r")
    data = {"t": t, "q_l": xl[:, :n], "v_l": xl[:, n:], "q_r": xr[:, :n], "v_r": xr[:, n:]}
    for name in ("tau_l", "tau_r", "tau_h", "tau_e"):
        logged = log(name)
        data[name] = logged[1] if logged is not None else np.zeros((len(t), n))
    for name in ("T_l", "T_r"):
        data[name] = log(name)[1][:, 0]
    return data
