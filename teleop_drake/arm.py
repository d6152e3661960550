"""The arms as Drake MultibodyPlants (paper eqs. (1)–(2), Table I).

The default arm is the paper's planar 2-link arm with point masses m1 at the end of link 1 and m2
at the end of link 2 (docs/errata.md §2), rendered from ``models/two_link_arm.sdf`` with the numbers of
:class:`ArmConfig` (Table I).  Any other URDF/SDF arm loads through the same function by setting
``model_file``; every revolute/prismatic joint without an actuator gets one.
"""


import dataclasses as dc
import math
import os
from importlib import resources
from string import Template

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JointIndex

from .errors import ConfigError

MODELS_DIR = resources.files("teleop_drake") / "models"


#: Physical ranges of the built-in arm's masses (kg) and lengths (m), by first letter of the field.
ARM_RANGE = {"m": (1e-6, 1e4, "kg"), "l": (1e-4, 1e2, "m")}


@dc.dataclass
class ArmConfig:
    """Arm model.  Defaults are Table I of the paper (m1 = 0.11 kg, m2 = 0.14 kg, l1 = 0.2 m, l2 = 0.18 m).

    ``model_file``: empty for the built-in 2-link arm, else a URDF/SDF path (relative paths are taken
    from the working directory).  ``tip_frame``: frame at which a payload hangs (Section 4.2).
    ``mass_uncertainty``: the true masses are drawn uniformly within +-this fraction of the nominal
    ones (Section 4: 10 %).
    """

    model_file: str = ""
    m1: float = 0.11
    m2: float = 0.14
    l1: float = 0.2
    l2: float = 0.18
    tip_frame: str = "tip"
    mass_uncertainty: float = 0.10

    def validate(self, prefix: str = "arm") -> None:
        """Raise :class:`ConfigError` naming the first bad field."""
        for name in ("m1", "m2", "l1", "l2"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{prefix}.{name}", f"must be a positive finite number, got {value!r}")
            low, high, unit = ARM_RANGE[name[0]]
            if not low <= value <= high:      # beyond, the dynamics overflow or lose every digit
                raise ConfigError(f"{prefix}.{name}", f"must lie in [{low:g}, {high:g}] {unit}, got {value!r}")
        if not (0.0 <= self.mass_uncertainty < 1.0):
            raise ConfigError(f"{prefix}.mass_uncertainty",
                              f"must lie in [0, 1), got {self.mass_uncertainty!r}")
        if self.model_file and not os.path.isfile(self.model_file):
            raise ConfigError(f"{prefix}.model_file", f"no such file: {self.model_file}")


def render_two_link_sdf(arm: ArmConfig) -> str:
    """The built-in 2-link SDF with ArmConfig's masses and lengths filled in (Table I)."""
    text = (MODELS_DIR / "two_link_arm.sdf").read_text()
    return Template(text).substitute(m1=repr(float(arm.m1)), m2=repr(float(arm.m2)),
                                     l1=repr(float(arm.l1)), l2=repr(float(arm.l2)),
                                     half_l1=repr(float(arm.l1) / 2), half_l2=repr(float(arm.l2) / 2))


def add_arm_model(plant: MultibodyPlant, arm: ArmConfig, prefix: str = "") -> list:
    """Parse the arm's model into a (not yet finalized) plant, actuating every 1-DOF joint (eqs. (1)–(2)).

    If the plant is registered with a SceneGraph, the model's visual and collision geometry is
    registered too.  ``prefix`` scopes the model instance names (e.g. ``local::two_link_arm``).
    Returns the added model instances.
    """
    parser = Parser(plant, prefix) if prefix else Parser(plant)
    if arm.model_file:
        try:
            instances = parser.AddModels(os.path.abspath(arm.model_file))
        except RuntimeError as exc:     # not XML, truncated, not URDF/SDF, ...: Drake's parser says which
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ConfigError("arm.model_file", f"{arm.model_file}: not a loadable URDF/SDF model ({first})") from None
    else:
        instances = parser.AddModelsFromString(render_two_link_sdf(arm), "sdf")
    for i in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(i))
        if joint.num_velocities() == 1 and not _has_actuator(plant, joint):
            plant.AddJointActuator(f"{joint.name()}_motor", joint)
    return instances


def make_arm_plant(arm: ArmConfig | None = None, scene_graph=None, prefix: str = "",
                   before_finalize=None) -> MultibodyPlant:
    """A finalized continuous-time MultibodyPlant of the arm (eqs. (1)–(2)): ports ``actuation``, ``state``.

    Joints without actuators get one each, so the actuation vector equals the generalized force.
    ``scene_graph``: register the plant (and the model's visual/collision geometry) with this
    SceneGraph (for contact or a 3-D view); None keeps it standalone, the fast default.
    ``before_finalize(plant)``: adds more to the plant (e.g. the environment's table) before Finalize.
    """
    arm = arm or ArmConfig()
    arm.validate()
    plant = MultibodyPlant(time_step=0.0)
    if scene_graph is not None:
        plant.RegisterAsSourceForSceneGraph(scene_graph)
    add_arm_model(plant, arm, prefix)
    if before_finalize is not None:
        before_finalize(plant)
    plant.Finalize()
    if plant.num_velocities() == 0:
        raise ConfigError("arm.model_file", "the model has no moving joint (every link is welded)")
    if plant.num_actuated_dofs() != plant.num_velocities() or plant.num_positions() != plant.num_velocities():
        raise ConfigError("arm.model_file",
                          "every degree of freedom must be a 1-DOF revolute/prismatic joint "
                          f"(got {plant.num_positions()} positions, {plant.num_velocities()} velocities, "
                          f"{plant.num_actuated_dofs()} actuated)")
    if not plant.HasFrameNamed(arm.tip_frame):
        raise ConfigError("arm.tip_frame", f"the model has no frame named {arm.tip_frame!r}")
    return plant


def _has_actuator(plant: MultibodyPlant, joint) -> bool:
    for index in plant.GetJointActuatorIndices():
        if plant.get_joint_actuator(index).joint().index() == joint.index():
            return True
    return False


def massive_bodies(plant: MultibodyPlant) -> list:
    """Moving bodies with nonzero default mass (the uncertain parameters of Section 4), in index order."""
    welded = {b.index() for b in plant.GetBodiesWeldedTo(plant.world_body())}
    bodies = []
    for index in range(1, plant.num_bodies()):
        body = plant.get_body(BodyIndex(index))
        if body.index() not in welded and body.default_mass() > 0:
            bodies.append(body)
    return bodies


def nominal_masses(plant: MultibodyPlant) -> np.ndarray:
    """Default (nominal) masses of :func:`massive_bodies`."""
    return np.array([b.default_mass() for b in massive_bodies(plant)])


def draw_masses(plant: MultibodyPlant, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """True masses drawn uniformly within +-fraction of the nominal ones (Section 4, 10 %)."""
    nominal = nominal_masses(plant)
    return nominal * (1.0 + rng.uniform(-fraction, fraction, size=nominal.shape))


def set_masses(plant: MultibodyPlant, context, masses) -> None:
    """Write body masses into a plant context (Drake parameters; centre of mass kept)."""
    bodies = massive_bodies(plant)
    if len(masses) != len(bodies):
        raise ConfigError("masses", f"expected {len(bodies)} values, got {len(masses)}")
    for body, mass in zip(bodies, masses):
        body.SetMass(context, float(mass))
