"""The integrator of a run: ``integration_scheme: auto`` resolved from the loop's stiffness.

The loop is stiff when a velocity damping acts through M⁻¹ (scenario 1's D = I, the certified gains'
f22 M̄ q̇, eq. (27)): :func:`stiffness_estimate` bounds that rate, and above :data:`STIFF_RATE` Drake's
implicit radau3 is used, else the explicit error-controlled runge_kutta3 (docs/numerics.md).  Used
by the station's builder (:func:`resolve_integrator`, so its default context is the configured run),
by ``simulate`` and by the live session; it depends on the config and the built systems only.
"""

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

from . import controllers
from .arm import cached, model_key
from .config import TeleopConfig, simulator_fields
from .gains import as_matrix


STIFF_RATE = 150.0  # 1/s: above it RK3's steps are stability-limited (< 17 ms) and radau3 is usually faster


def stiffness_estimate(config: TeleopConfig, systems) -> float:
    """Fastest velocity-damping rate that the explicit RK3 would have to resolve, max λ(M⁻¹ D_eff) in 1/s.

    D_eff = D (force damping, eqs. (13)–(14)) + the controller's damping (its registry entry's
    ``damping``, e.g. −f22 M̄ for IDA-PBC, eq. (27)), evaluated with the nominal M at the initial
    configurations and 16 seeded random ones.  Cached per process by what it depends on (a Monte
    Carlo sweep redraws masses and delays, not the nominal arm, the gains or the forces).
    """
    if isinstance(config.gains, str):      # a preset name or file: its contents may change, not cached
        return _stiffness(config, systems)
    key = (config.controller, repr(config.gains), repr(config.params), repr(config.human.damping),
           repr(config.environment.damping), model_key(config.arm), repr(list(config.initial.q_l)),
           repr(list(config.initial.q_r)), bool(systems.forces))
    return cached(_STIFFNESS, key, lambda: _stiffness(config, systems), limit=64)


_STIFFNESS: dict = {}


def _stiffness(config: TeleopConfig, systems) -> float:
    n = systems.n
    spec = controllers.get(config.controller)
    nominal = systems.nominal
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


def resolve_integrator(config: TeleopConfig, systems) -> str:
    """Resolve ``integration_scheme: auto`` in ``config`` (in place) to a Drake scheme and say why in
    ``simulation.scheme_reason``: radau3 if the loop is stiff (stiffness estimate above STIFF_RATE,
    :func:`stiffness_estimate`), else runge_kutta3; runge_kutta3 in rig mode (docs/rig.md).  Returns the scheme."""
    simulator = config.simulation.simulator
    if simulator.integration_scheme != "auto":
        return simulator.integration_scheme
    if getattr(systems, "rig", None):
        simulator.integration_scheme = "runge_kutta3"
        config.simulation.scheme_reason = (
            "auto: rig mode, so runge_kutta3: the control law acts through the held command, and the continuous "
            "loop keeps only the motors' back-EMF and the gearbox friction (teleop_drake/rig.py)")
        return simulator.integration_scheme
    rate = stiffness_estimate(config, systems)
    stiff = rate > STIFF_RATE
    simulator.integration_scheme = "radau3" if stiff else "runge_kutta3"
    config.simulation.scheme_reason = (
        f"auto: the loop's fastest damping rate max |eig(M^-1 D)| = {rate:.3g} 1/s is "
        f"{'above' if stiff else 'at most'} {STIFF_RATE:g} 1/s, so {simulator.integration_scheme}"
        f"{' (implicit: the explicit steps would be stability-limited)' if stiff else ' (explicit, error-controlled)'}")
    return simulator.integration_scheme
