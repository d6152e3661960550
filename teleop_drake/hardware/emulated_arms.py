"""The emulated arms behind emulated devices (Python or the firmware in simavr): the simulation's
arm plant, drawn masses, rest pose and scenario forces (docs/hardware.md, "Bring-up")."""

HANGING = -1.5707963267948966     # joint 1 straight down, the others straight: the arm at rest, hanging
POSES = ("start", "hanging")


def rest_pose(config, name: str, pose: str = "start") -> list:
    """The pose an emulated arm is held at until its enable: the scenario's start (``initial.q_l`` for
    the local arm, ``initial.q_r`` for the others) or ``hanging`` (-pi/2, 0, ...: the bring-up pose of
    docs/hardware.md)."""
    n = len(config.initial.q_l) if config is not None else 2
    if pose == "hanging" or config is None:
        return [HANGING] + [0.0] * (n - 1)
    return list(config.initial.q_l if name == "local" else config.initial.q_r)


def make_emulated_arms(config=None, count: int = 2, seed: int = 0, forces: bool = True,
                       true_masses: bool = True, pose: str = "start") -> dict:
    """{name: EmulatedArm} named local/remote (then arm2, ...), posed and pushed as ``config`` says.

    With a TeleopConfig: the simulation's arm plant (``config.arm``, any URDF/SDF), link masses
    as the simulation draws them (same seed), rest pose :func:`rest_pose` (``start``: the scenario's
    ``initial.q_l``/``q_r``; ``hanging``), and (``forces``) the scenario's human force on the local
    arm and environment force/payload on the remote arm, the simulation's own force systems (eqs.
    (13)–(14)).  Without one: the Table I arm hanging at (-pi/2, 0).
    """
    from .emulator import EmulatedArm, scenario_forces

    if pose not in POSES:
        raise ValueError(f"pose must be one of {POSES}, got {pose!r}")
    names = ["local", "remote"][:count] + [f"arm{i}" for i in range(2, count)]
    masses = true_masses_of(config) if config is not None and true_masses else {}
    arms = {}
    for i, name in enumerate(names):
        q0 = rest_pose(config, name, pose)
        if config is not None:
            external = scenario_forces(config, name) if forces and name in ("local", "remote") else None
            arms[name] = EmulatedArm(config.arm, masses=masses.get(name), q0=q0, external=external,
                                     seed=seed + 17 * i)
        else:
            arms[name] = EmulatedArm(q0=q0, seed=seed + 17 * i)
    return arms


def true_masses_of(config) -> dict:
    """{side: true link masses} exactly as the simulation draws them for ``config`` (Section 4)."""
    from teleop_drake.arm import make_arm_plant
    from teleop_drake.station import draw_true_masses

    return draw_true_masses(config, make_arm_plant(config.arm))
