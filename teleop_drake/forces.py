"""Human and environment interaction forces (paper eqs. (13)–(14), Remark 4, Section 4.2 payload).

Sign conventions are the paper's: the local arm feels +τ_h (eq. (1)), the remote arm −τ_e (eq. (2)),
so a passive operator/environment satisfies eqs. (11)–(12).

    τ_h = τ_h0(t) − S_l q_l − D_l q̇_l      (eq. (13); passive for τ_h0 = 0)
    τ_e = τ_e0(t) + S_r q_r + D_r q̇_r      (eq. (14))

``active: true`` flips the spring-damper signs (Remark 4's active forces).  τ0 profiles are
piecewise-linear tables.  The payload is a point mass at the remote tip frame whose gravity
enters τ_e through the tip Jacobian, τ_e,payload = J_vᵀ (m g ẑ).

A physical environment (``environment.contact``, scenario ``wall``): a rigid table welded to the
world in the remote arm's plant, touched through Drake's compliant point contact; the plant
computes the contact torque τ_c on the arm, which enters eq. (2) as −τ_e, so τ_e,contact = −τ_c
(see docs/environment.md for what this passive wall means for eq. (14)).
"""

import bisect
import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import AddContactMaterial, Box, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults, CoulombFriction
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, Gain, MatrixGain, PassThrough, TrajectoryAffineSystem, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from .errors import ConfigError
from .gains import as_matrix

GRAVITY = 9.81


@dc.dataclass
class ContactConfig:
    """A rigid table under the remote arm, touched through Drake point contact (τ_e of eq. (2)).

    ``top``: height of the table's top face relative to the arm's base (shoulder) frame, metres
    (scenario ``wall``: −0.25).  ``center``/``size``: the box's centre in x, y and its extent
    (x, y, thickness) in metres.  ``stiffness`` (N/m) and ``dissipation`` (Hunt–Crossley, s/m) of
    the table's surface combine in series with the arm's collision geometry (model file);
    ``friction``: Coulomb μ (static = dynamic); ``stiction_tolerance``: the continuous plant's
    regularized-friction speed (m/s).
    """

    enabled: bool = False
    top: float = -0.25
    center: list[float] = dc.field(default_factory=lambda: [0.15, 0.0])
    size: list[float] = dc.field(default_factory=lambda: [0.8, 0.3, 0.05])
    stiffness: float = 2e4
    dissipation: float = 1.0
    friction: float = 0.3
    stiction_tolerance: float = 0.01

    def validate(self, prefix: str) -> None:
        """ConfigError naming the first bad field."""
        if not self.enabled:
            return
        if not (isinstance(self.top, (int, float)) and math.isfinite(self.top)):
            raise ConfigError(f"{prefix}.top", f"must be a finite height in metres, got {self.top!r}")
        if len(self.center) != 2 or not all(math.isfinite(x) for x in self.center):
            raise ConfigError(f"{prefix}.center", f"needs 2 finite entries (x, y), got {self.center!r}")
        if len(self.size) != 3 or not all(math.isfinite(x) and x > 0 for x in self.size):
            raise ConfigError(f"{prefix}.size", f"needs 3 positive entries (x, y, thickness), got {self.size!r}")
        for name in ("stiffness", "stiction_tolerance"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{prefix}.{name}", f"must be a positive finite number, got {value!r}")
        for name in ("dissipation", "friction"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"{prefix}.{name}", f"must be >= 0, got {value!r}")


@dc.dataclass
class ForceConfig:
    """One termination.  ``times``/``values``: the τ0 table (values[k] is τ0 at times[k], one
    entry per joint; linear in between, held outside).  ``stiffness``/``damping``: S, D in the gain
    list convention (1 entry = scalar·I, n = diagonal, n² = full).  ``contact`` (environment
    only): a physical table that the remote arm touches (:class:`ContactConfig`); its contact
    torque adds to eq. (14)'s τ_e."""

    times: list[float] = dc.field(default_factory=lambda: [0.0])
    values: list[list[float]] = dc.field(default_factory=lambda: [[0.0, 0.0]])
    stiffness: list[float] = dc.field(default_factory=lambda: [0.0])
    damping: list[float] = dc.field(default_factory=lambda: [0.0])
    active: bool = False
    contact: ContactConfig = dc.field(default_factory=ContactConfig)

    def validate(self, n: int, prefix: str) -> None:
        """ConfigError naming the first bad field."""
        if self.contact.enabled and prefix == "human":
            raise ConfigError("human.contact", "a contact environment belongs to the remote side (environment.contact)")
        self.contact.validate(f"{prefix}.contact")
        if len(self.times) != len(self.values) or not self.times:
            raise ConfigError(f"{prefix}.values", f"needs one row per entry of times ({len(self.times)}), got {len(self.values)}")
        if not all(isinstance(t, (int, float)) and math.isfinite(t) for t in self.times):
            raise ConfigError(f"{prefix}.times", f"entries must be finite numbers, got {self.times!r}")
        if any(b - a < 1e-9 for a, b in zip(self.times, self.times[1:])):
            raise ConfigError(f"{prefix}.times", "must be strictly increasing (entries at least 1e-9 s apart)")
        for k, row in enumerate(self.values):
            if len(row) != n:
                raise ConfigError(f"{prefix}.values[{k}]", f"needs {n} entries (one per joint), got {len(row)}")
            if not all(math.isfinite(x) for x in row):
                raise ConfigError(f"{prefix}.values[{k}]", "entries must be finite")
        for name in ("stiffness", "damping"):
            matrix = as_matrix(getattr(self, name), n, f"{prefix}.{name}")
            if np.min(np.linalg.eigvalsh((matrix + matrix.T) / 2)) < -1e-12:
                raise ConfigError(f"{prefix}.{name}", f"must be positive semidefinite (a passive termination, "
                                  f"eqs. (13)-(14)), got {getattr(self, name)!r}")


@dc.dataclass
class PayloadConfig:
    """A point mass hung at the remote arm's tip frame between t_on and t_off (Section 4.2: 80 g, 60-140 s)."""

    enabled: bool = False
    mass: float = 0.08
    t_on: float = 60.0
    t_off: float = 140.0

    @property
    def hangs(self) -> bool:
        """True if a payload of nonzero mass is configured (it then acts between t_on and t_off)."""
        return bool(self.enabled and self.mass > 0)

    def validate(self, prefix: str = "payload") -> None:
        """ConfigError naming the first bad field."""
        if not (self.mass >= 0 and math.isfinite(self.mass)):
            raise ConfigError(f"{prefix}.mass", f"must be >= 0, got {self.mass!r}")
        for name in ("t_on", "t_off"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"{prefix}.{name}", f"must be a finite time >= 0 s, got {value!r}")
        if not self.t_off > self.t_on:
            raise ConfigError(f"{prefix}.t_off", f"must be after t_on = {self.t_on}, got {self.t_off!r}")


def profile_values(times, values, t) -> np.ndarray:
    """τ0(t) from a piecewise-linear table (per joint), held outside; t scalar -> (n,), array -> (len(t), n)."""
    times = np.asarray(times, dtype=float)
    values = np.asarray(values, dtype=float)
    if np.ndim(t) == 0:
        k = bisect.bisect_right(times, t)
        if k == 0:
            return values[0].copy()
        if k == len(times):
            return values[-1].copy()
        s = (t - times[k - 1]) / (times[k] - times[k - 1])
        return (1.0 - s) * values[k - 1] + s * values[k]
    return np.stack([np.interp(t, times, values[:, j]) for j in range(values.shape[1])], axis=-1)


class PayloadForce(LeafSystem):
    """τ_e of a point mass hung at the arm's tip frame: J_vᵀ (m g ẑ) for t_on <= t < t_off (Section 4.2).

    Input ``state`` ([q; q̇]); output ``force`` (environment convention, eq. (14)).
    """

    def __init__(self, plant, payload: PayloadConfig, tip_frame: str = "tip"):
        super().__init__()
        self.n = plant.num_velocities()
        self.payload = payload
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._tip = plant.GetFrameByName(tip_frame)
        self._state = self.DeclareVectorInputPort("state", 2 * self.n)
        self.DeclareVectorOutputPort("force", self.n, self._calc_force)

    def force(self, q, t) -> np.ndarray:
        """J_vᵀ (m g ẑ) while the payload hangs, else 0."""
        if not (self.payload.t_on <= t < self.payload.t_off):
            return np.zeros(self.n)
        self._plant.SetPositions(self._plant_context, q)
        world = self._plant.world_frame()
        J = self._plant.CalcJacobianTranslationalVelocity(
            self._plant_context, JacobianWrtVariable.kV, self._tip, np.zeros(3), world, world)
        return J.T @ np.array([0.0, 0.0, self.payload.mass * GRAVITY])

    def _calc_force(self, context, output):
        output.SetFromVector(self.force(self._state.Eval(context)[: self.n], context.get_time()))


def tau0_trajectory(cfg: ForceConfig, scale: float = 1.0) -> PiecewisePolynomial:
    """The τ0 table (times ``scale``) as a first-order-hold PiecewisePolynomial (held constant outside its times)."""
    times = np.asarray(cfg.times, dtype=float)
    values = scale * np.asarray(cfg.values, dtype=float).T
    if len(times) == 1:
        times = np.array([times[0], times[0] + 1.0])
        values = np.column_stack([values[:, 0], values[:, 0]])
    return PiecewisePolynomial.FirstOrderHold(times, values)


def force_law(n: int, cfg: ForceConfig, side: str, negate: bool = False) -> TrajectoryAffineSystem:
    """τ_h (side ``human``, eq. (13)) or τ_e (side ``environment``, eq. (14)) without a payload, or
    its negative with ``negate`` (the −τ_e of eq. (2)), as one stateless Drake C++ system, a
    TrajectoryAffineSystem: force = sign·[S D] [q; q̇] + τ0(t) (τ0 the first-order-hold table, held
    outside its times).  Input port 0 is [q; q̇] of the arm it touches, output port 0 the force
    (Drake names them ``u0``, ``y0``; :func:`interaction_force` wraps it with the names ``state``,
    ``force``).  The station puts it on the derivative path bare: a wrapping Diagram costs ≈ 1 %
    of a run per force (docs/numerics.md)."""
    K, scale = _spring_damper_gain(n, cfg, side, negate)
    return spring_damper_system(K, tau0_trajectory(cfg, scale))


def _spring_damper_gain(n: int, cfg: ForceConfig, side: str, negate: bool) -> tuple:
    """(K, scale): the force's gain K = scale·sign·[S D] on [q; q̇] (sign −1 for the human, eq. (13),
    +1 for the environment, eq. (14); flipped for an active force) and scale = −1 if ``negate``."""
    if side not in ("human", "environment"):
        raise ValueError(f"side must be 'human' or 'environment', got {side!r}")
    S = as_matrix(cfg.stiffness, n, f"{side}.stiffness")
    D = as_matrix(cfg.damping, n, f"{side}.damping")
    sign = (-1.0 if side == "human" else 1.0) * (-1.0 if cfg.active else 1.0)
    scale = -1.0 if negate else 1.0
    return scale * sign * np.hstack([S, D]), scale


def interaction_force(n: int, cfg: ForceConfig, side: str, payload: PayloadConfig | None = None,
                      plant=None, tip_frame: str = "tip", negate: bool = False) -> Diagram:
    """τ_h (side ``human``, eq. (13)) or τ_e (side ``environment``, eq. (14)) as a small Diagram.

    Input ``state`` ([q; q̇] of the arm it touches); output ``force`` in the paper's convention,
    or its negative with ``negate`` (the −τ_e that eq. (2) applies to the remote arm).  Without a
    payload it is :func:`force_law` ("spring_damper") with named ports.  With ``payload.enabled``
    (environment only; needs the arm ``plant`` and its ``tip_frame``): τ0(t) a TrajectorySource,
    the spring-damper a MatrixGain, and a :class:`PayloadForce`, summed by an Adder.
    """
    K, scale = _spring_damper_gain(n, cfg, side, negate)
    hanging = payload is not None and payload.hangs
    if hanging and (side != "environment" or plant is None):
        raise ValueError("a payload needs the environment side and the arm plant")
    builder = DiagramBuilder()
    if not hanging:
        law = builder.AddNamedSystem("spring_damper", spring_damper_system(K, tau0_trajectory(cfg, scale)))
        builder.ExportInput(law.get_input_port(), "state")
        builder.ExportOutput(law.get_output_port(), "force")
        diagram = builder.Build()
        diagram.set_name(side)
        return diagram
    split = builder.AddNamedSystem("state", PassThrough(2 * n))
    builder.ExportInput(split.get_input_port(), "state")
    terms = [builder.AddNamedSystem("tau0", TrajectorySource(tau0_trajectory(cfg, scale))).get_output_port()]
    if np.any(K):
        gain = builder.AddNamedSystem("spring_damper", MatrixGain(K))
        builder.Connect(split.get_output_port(), gain.get_input_port())
        terms.append(gain.get_output_port())
    hanging = builder.AddNamedSystem("payload", PayloadForce(plant, payload, tip_frame))
    builder.Connect(split.get_output_port(), hanging.get_input_port())
    if negate:
        minus = builder.AddNamedSystem("payload_reaction", Gain(-1.0, n))
        builder.Connect(hanging.get_output_port(), minus.get_input_port())
        hanging = minus
    terms.append(hanging.get_output_port())
    adder = builder.AddNamedSystem("sum", Adder(len(terms), n))
    for k, port in enumerate(terms):
        builder.Connect(port, adder.get_input_port(k))
    builder.ExportOutput(adder.get_output_port(), "force")
    diagram = builder.Build()
    diagram.set_name(side)
    return diagram


def spring_damper_system(K: np.ndarray, tau0: PiecewisePolynomial) -> TrajectoryAffineSystem:
    """y = K x + τ0(t) as one stateless Drake TrajectoryAffineSystem (input x, output y), eqs. (13)–(14)."""
    m, k = K.shape

    def constant(matrix):
        return PiecewisePolynomial(np.asarray(matrix, dtype=float).reshape(np.shape(matrix)))

    return TrajectoryAffineSystem(constant(np.zeros((0, 0))), constant(np.zeros((0, k))),
                                  constant(np.zeros((0, 1))), constant(np.zeros((m, 0))), constant(K), tau0)


TABLE_COLOUR = (0.55, 0.42, 0.3, 1.0)


def table_pose(cfg: ContactConfig, offset=None) -> RigidTransform:
    """Pose of the table box's centre in the world (arm base at the origin, or at ``offset``)."""
    p = np.array([cfg.center[0], cfg.center[1], cfg.top - cfg.size[2] / 2])
    if offset is not None:
        p = p + np.asarray(offset, dtype=float)
    return RigidTransform(p)


def add_table(plant, cfg: ContactConfig, collision: bool = True, offset=None) -> None:
    """Weld the table of ``cfg`` to the world of a plant registered with a SceneGraph (before Finalize).

    ``collision``: also register its proximity geometry (point-contact stiffness, Hunt–Crossley
    dissipation, Coulomb friction), so the plant computes the contact force on the arm (τ_e, eq. (2)).
    """
    X = table_pose(cfg, offset)
    box = Box(*cfg.size)
    plant.RegisterVisualGeometry(plant.world_body(), X, box, "table_visual", np.array(TABLE_COLOUR))
    if collision:
        props = ProximityProperties()
        AddContactMaterial(dissipation=cfg.dissipation, point_stiffness=cfg.stiffness,
                           friction=CoulombFriction(cfg.friction, cfg.friction), properties=props)
        plant.RegisterCollisionGeometry(plant.world_body(), X, box, "table_collision", props)
        plant.set_stiction_tolerance(cfg.stiction_tolerance)


class ContactMonitor(LeafSystem):
    """Largest normal contact force (N) and deepest penetration (m) at this instant, from the
    plant's ContactResults (the physical τ_e of eq. (2)); output ``contact`` = [force, depth]."""

    def __init__(self):
        super().__init__()
        self._results = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self.DeclareVectorOutputPort("contact", 2, self._calc)

    @staticmethod
    def measure(results) -> tuple:
        """(max |f_c|, max penetration depth) over the point contacts of one ContactResults."""
        force, depth = 0.0, 0.0
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            force = max(force, float(np.linalg.norm(info.contact_force())))
            depth = max(depth, float(info.point_pair().depth))
        return force, depth

    def _calc(self, context, output):
        output.SetFromVector(self.measure(self._results.Eval(context)))


def hand_force(n: int, cfg: ForceConfig) -> Diagram:
    """The operator's hand (eq. (13)'s form): a spring-damper from the operator's target q* to the arm,

        τ_h = τ_h0(t) + S_l q*(t) − S_l q_l − D_l q̇_l,

    i.e. eq. (13) with the bounded exogenous term τ_h0 + S_l q* (q* stays in the joint range), so
    the certificate's assumption on τ_h is met as stated.  Inputs ``state`` ([q; q̇]) and
    ``target`` (q*); output ``force``.  S_l, D_l are ``cfg.stiffness``/``cfg.damping``.
    """
    S = as_matrix(cfg.stiffness, n, "human.stiffness")
    builder = DiagramBuilder()
    passive = builder.AddNamedSystem("passive", interaction_force(n, cfg, "human"))
    pull = builder.AddNamedSystem("target_spring", MatrixGain(S))
    adder = builder.AddNamedSystem("sum", Adder(2, n))
    builder.ExportInput(passive.GetInputPort("state"), "state")
    builder.ExportInput(pull.get_input_port(), "target")
    builder.Connect(passive.GetOutputPort("force"), adder.get_input_port(0))
    builder.Connect(pull.get_output_port(), adder.get_input_port(1))
    builder.ExportOutput(adder.get_output_port(), "force")
    diagram = builder.Build()
    diagram.set_name("hand")
    return diagram
