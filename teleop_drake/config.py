"""Run configuration: dataclasses loadable with ``pydrake.common.yaml.yaml_load_typed``.

Scenarios ship as YAML files in ``presets/scenarios/`` (``scenario1``, ``scenario2``,
``payload``); any YAML file with the same schema works.  Unset fields keep the defaults below,
which are the paper's (Section 4): Table I arm, h = 0.8/0.79 s, μ = 0.72/0.75, initial state
q_l = q̇_l = q̇_r = 0, q_r = [0.1, 0.1].
"""

import dataclasses as dc
import math
import os
from importlib import resources

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from .arm import ArmConfig
from .delay import DelayConfig
from .errors import ConfigError
from .forces import ForceConfig, PayloadConfig
from .gains import as_matrix

SCENARIOS_DIR = resources.files("teleop_drake") / "presets" / "scenarios"
CONTROLLERS = ("ida-pbc", "pd")
INTEGRATORS = ("auto", "runge_kutta3", "runge_kutta5", "radau3", "implicit_euler", "bogacki_shampine3")


@dc.dataclass
class PdGainsConfig:
    """Gains of the rival P+d controller (eqs. 52-53); the paper's k_p = 1.5 I, k_d = 0.5 I."""

    kp: list[float] = dc.field(default_factory=lambda: [1.5])
    kd: list[float] = dc.field(default_factory=lambda: [0.5])


@dc.dataclass
class InitialConfig:
    """Initial joint positions/velocities (Section 4.1.1: q_l = q̇_l = q̇_r = 0, q_r = [0.1, 0.1])."""

    q_l: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    v_l: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    q_r: list[float] = dc.field(default_factory=lambda: [0.1, 0.1])
    v_r: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])


@dc.dataclass
class SimulationConfig:
    """Integrator and stopping rules.

    The loop can be stiff: a velocity damping D acting through M⁻¹ (up to ≈ 1600 for Table I)
    puts a real root near −D/λ_min(M), e.g. −1440 s⁻¹ with scenario 1's D = I, −200 s⁻¹ with the
    certified gains' f22 M̄ q̇.  ``auto`` (default) estimates that rate (see :func:`teleop_drake.simulate.stiffness_estimate`) and picks Drake's
    implicit ``radau3`` above STIFF_RATE = 150 s⁻¹, else the explicit error-controlled
    ``runge_kutta3``; both run with relative ``accuracy`` and a ``max_step`` that also bounds the
    spacing of the delay-history samples.
    ``log_period`` 0 logs every integrator step (no extra step boundaries); > 0 logs periodically.
    A run is *diverged* when the state is non-finite or
    |q| > q_bound (default 2π rad, the rig's physical limit) or |q̇| > v_bound on any joint; it then
    stops at once.  ``seed`` draws the true masses and the random delay profiles.
    """

    duration: float = 60.0
    integrator: str = "auto"
    accuracy: float = 1e-4
    max_step: float = 0.05
    log_period: float = 0.0
    q_bound: float = 2 * math.pi
    v_bound: float = 50.0
    seed: int = 0
    true_masses: bool = True


def _default_human() -> ForceConfig:
    # τ_h0: the operator pushes from t = 2 s on (1 s ramp), harder between 20 s and 40 s.
    return ForceConfig(times=[0.0, 2.0, 3.0, 20.0, 21.0, 40.0, 41.0],
                       values=[[0.0, 0.0], [0.0, 0.0], [0.4, 0.2], [0.4, 0.2], [0.6, 0.2], [0.6, 0.2], [0.4, 0.2]])


def _default_environment() -> ForceConfig:
    # τ_e0: the environment pushes back, but less, from t = 10 s on: the two never balance.
    return ForceConfig(times=[0.0, 10.0, 11.0],
                       values=[[0.0, 0.0], [0.0, 0.0], [0.1, 0.05]])


@dc.dataclass
class TeleopConfig:
    """Everything one run needs: arm, controller and gains, delays, forces, initial state, simulation.

    ``forward_delay`` is T_l (local -> remote, seen in e_r = q_r − q_l(t − T_l)); ``backward_delay``
    is T_r (remote -> local, seen in e_l = q_l − q_r(t − T_r)).  ``gains`` is a preset name or YAML
    path; the default ``certified-uncertain`` is the synthesised set whose global certificate covers
    the ±10 % mass uncertainty that the simulation draws (``teleop-drake stability check``).
    """

    name: str = "custom"
    description: str = ""
    controller: str = "ida-pbc"
    gains: str = "certified-uncertain"
    pd: PdGainsConfig = dc.field(default_factory=PdGainsConfig)
    arm: ArmConfig = dc.field(default_factory=ArmConfig)
    forward_delay: DelayConfig = dc.field(default_factory=lambda: DelayConfig(h=0.8, mu=0.72))
    backward_delay: DelayConfig = dc.field(default_factory=lambda: DelayConfig(h=0.79, mu=0.75))
    human: ForceConfig = dc.field(default_factory=_default_human)
    environment: ForceConfig = dc.field(default_factory=_default_environment)
    payload: PayloadConfig = dc.field(default_factory=PayloadConfig)
    initial: InitialConfig = dc.field(default_factory=InitialConfig)
    simulation: SimulationConfig = dc.field(default_factory=SimulationConfig)

    def validate(self, n: int | None = None) -> None:
        """Raise ConfigError naming the first bad field; ``n`` (DOF) enables the shape checks."""
        if self.controller not in CONTROLLERS:
            raise ConfigError("controller", f"must be one of {CONTROLLERS}, got {self.controller!r}")
        self.arm.validate("arm")
        self.forward_delay.validate("forward_delay")
        self.backward_delay.validate("backward_delay")
        self.payload.validate("payload")
        sim = self.simulation
        if not (math.isfinite(sim.log_period) and sim.log_period >= 0):
            raise ConfigError("simulation.log_period", f"must be >= 0 (0: every step), got {sim.log_period!r}")
        for name in ("duration", "accuracy", "max_step", "q_bound", "v_bound"):
            value = getattr(sim, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"simulation.{name}", f"must be a positive finite number, got {value!r}")
        if sim.integrator not in INTEGRATORS:
            raise ConfigError("simulation.integrator", f"must be one of {INTEGRATORS}, got {sim.integrator!r}")
        if n is None:
            return
        self.human.validate(n, "human")
        self.environment.validate(n, "environment")
        for name in ("q_l", "v_l", "q_r", "v_r"):
            value = getattr(self.initial, name)
            if len(value) != n or not all(math.isfinite(x) for x in value):
                raise ConfigError(f"initial.{name}", f"needs {n} finite entries, got {value!r}")
        as_matrix(self.pd.kp, n, "pd.kp")
        as_matrix(self.pd.kd, n, "pd.kd")


def scenario_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return sorted(p.name[:-5] for p in SCENARIOS_DIR.iterdir() if p.name.endswith(".yaml"))


def load_config(name_or_path: str) -> TeleopConfig:
    """Load a scenario by name (``scenario1``, ``scenario2``, ``payload``) or from a YAML file."""
    if os.path.isfile(name_or_path):
        path = name_or_path
    elif (SCENARIOS_DIR / f"{name_or_path}.yaml").is_file():
        path = str(SCENARIOS_DIR / f"{name_or_path}.yaml")
    else:
        raise ConfigError("scenario", f"unknown scenario or file {name_or_path!r}; scenarios: {', '.join(scenario_names())}")
    try:
        config = yaml_load_typed(schema=TeleopConfig, filename=path)
    except RuntimeError as exc:
        raise ConfigError("config", f"{path}: {exc}") from None
    config.validate()
    return config


def dump_config(config: TeleopConfig) -> str:
    """The config as YAML (round-trips through :func:`load_config`)."""
    return yaml_dump_typed(config)
