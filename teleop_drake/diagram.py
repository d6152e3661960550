"""The teleoperator as one Drake Diagram (paper Fig. 1): arms, controllers, channel, forces, loggers.

    local arm ──state──► forward delay T_l ──► remote controller ──torque──► remote arm
    remote arm ─state──► backward delay T_r ──► local controller ──torque──► local arm
    human force (eq. 13) ──► local arm's applied_generalized_force  (+τ_h, eq. 1)
    environment force (eq. 14) ──► −1 ──► remote arm's applied_generalized_force  (−τ_e, eq. 2)

Every system is named; loggers are VectorLogSinks.  Any System with an ``actuation`` input and a
``state`` output ([q; q̇]) can stand in for an arm (e.g. the hardware SerialArm); the simulated
force sources are then omitted, since the forces are real.
"""

import dataclasses as dc

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, Gain, VectorLogSink

from .arm import draw_masses, make_arm_plant, nominal_masses, set_masses
from .config import TeleopConfig
from .controllers import IdaPbcController, PdController
from .delay import VariableDelay, make_profile
from .forces import interaction_force
from .gains import as_matrix, load_gains
from .nominal import NominalModel

SIDES = ("local", "remote")


@dc.dataclass
class TeleopSystems:
    """Handles to the named systems of a built teleoperation diagram."""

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


def _make_controller(config: TeleopConfig, nominal: NominalModel, side: str, preset):
    n = nominal.n
    if config.controller == "pd":
        return PdController(nominal, as_matrix(config.pd.kp, n, "pd.kp"), as_matrix(config.pd.kd, n, "pd.kd"))
    return IdaPbcController(nominal, getattr(preset, side).matrices(n, prefix=f"gains.{side}"))


def build_teleop_diagram(config: TeleopConfig, local_arm=None, remote_arm=None):
    """Build the closed loop of eqs. (1)-(2) with (27)-(28) or (52)-(53); returns (diagram, TeleopSystems).

    With ``local_arm``/``remote_arm`` given (Systems with ``actuation`` in and ``state`` out),
    they replace the simulated plants and no force sources are added.
    """
    config.validate()
    nominal_plant = make_arm_plant(config.arm)
    n = nominal_plant.num_velocities()
    config.validate(n)
    preset = None
    if config.controller == "ida-pbc":
        preset = load_gains(config.gains)
        preset.validate(n)
    builder = DiagramBuilder()
    simulated = local_arm is None and remote_arm is None
    if not simulated and (local_arm is None or remote_arm is None):
        raise ValueError("give both local_arm and remote_arm, or neither")
    plants, arms = {}, {}
    for side, given in zip(SIDES, (local_arm, remote_arm)):
        arm = given if given is not None else make_arm_plant(config.arm)
        arm.set_name(f"{side}_arm")
        arms[side] = builder.AddSystem(arm)
        if given is None:
            plants[side] = arm
    profiles = delay_profiles(config)
    controllers, delays, forces, loggers = {}, {}, {}, {}
    splitters = {}
    for side in SIDES:
        nominal = NominalModel(nominal_plant)
        controllers[side] = builder.AddNamedSystem(f"{side}_controller",
                                                   _make_controller(config, nominal, side, preset))
        splitters[side] = builder.AddNamedSystem(f"{side}_state_split", Demultiplexer([n, n]))
        builder.Connect(arms[side].GetOutputPort("state"), splitters[side].get_input_port(0))
        builder.Connect(arms[side].GetOutputPort("state"), controllers[side].GetInputPort("state"))
        builder.Connect(controllers[side].GetOutputPort("torque"), arms[side].GetInputPort("actuation"))
    # forward: local -> remote (T_l); backward: remote -> local (T_r)
    for name, src, dst in (("forward", "local", "remote"), ("backward", "remote", "local")):
        delay = builder.AddNamedSystem(f"{name}_delay", VariableDelay(n, profiles[name]))
        builder.Connect(splitters[src].get_output_port(0), delay.GetInputPort("u"))
        builder.Connect(splitters[src].get_output_port(1), delay.GetInputPort("u_dot"))
        builder.Connect(delay.GetOutputPort("delayed"), controllers[dst].GetInputPort("delayed_position"))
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
        log(f"tau_{tag}", controllers[side].GetOutputPort("torque"))
    log("T_l", delays["forward"].GetOutputPort("delay"))
    log("T_r", delays["backward"].GetOutputPort("delay"))
    if simulated:
        log("tau_h", forces["human"].GetOutputPort("force"))
        log("tau_e", forces["environment"].GetOutputPort("force"))
    diagram = builder.Build()
    diagram.set_name("teleoperator")
    masses = draw_true_masses(config, nominal_plant)
    systems = TeleopSystems(n=n, arms=arms, plants=plants, controllers=controllers, delays=delays,
                            forces=forces, loggers=loggers, true_masses=masses,
                            nominal_masses=nominal_masses(nominal_plant), nominal_plant=nominal_plant,
                            gains=preset)
    return diagram, systems


def set_initial_conditions(diagram, context, systems: TeleopSystems, config: TeleopConfig) -> None:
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
