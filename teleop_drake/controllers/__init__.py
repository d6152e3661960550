"""The controller registry: one module per controller law, found here by name.

A controller module in this package defines its parameter dataclass (or none), its pure law, its
System and one :class:`ControllerSpec` registered with :func:`register`; nothing else in the
project changes.  Every System built by ``spec.make_system(config, nominal, side)`` has the
ports ``state`` (own arm, [q; q̇]) and ``delayed_position`` (the other arm's q(t − T(t))) in, and
``torque`` (τ*, to the arm's actuation) and ``error`` (e = q − q_other(t − T)) out, so the
station, simulation, hardware run, study and command line take any registered controller.  A
controller that sends its own signals over the network (wave variables, TDPA) declares them with
``ControllerSpec.network`` and reads ``incoming`` instead (:mod:`teleop_drake.channel`).

Registered: ``ida-pbc`` (eqs. (27)–(28)), ``pd`` (the rival P+d, eqs. (52)–(53)) and every other
module of this package (see :func:`names`).
"""

from __future__ import annotations

import dataclasses as dc
import importlib
import pkgutil
import typing

import numpy as np

from ..errors import ConfigError

_REGISTRY: dict = {}


@dc.dataclass(frozen=True)
class ControllerSpec:
    """What the rest of the project needs to know about one controller law.

    ``name``: the config/CLI name.  ``summary``: one line naming the paper equations.
    ``params``: the dataclass of its parameters, read from ``TeleopConfig.params.<key>``
    (None: none).  ``make_system(config, nominal, side)``: the System of one side.
    ``uses_gain_preset``: it reads ``TeleopConfig.gains`` (IDA-PBC presets).
    ``damping(config, side, M)``: the velocity damping matrix that acts through M⁻¹ (for the
    integrator's stiffness estimate); None: no damping worth counting.
    ``certificate_gains(config)``: the IDA-PBC gain preset that the stability toolchain judges
    for this controller, or None when the certificate does not apply to the law.
    ``label(config)``: a short label for plots and reports.
    ``validate(config, n)``: ConfigError naming a bad parameter for an n-DOF arm (None: nothing to check).
    ``network(config, n) -> (w, Ts)``: what crosses the network when it is not the arm states
    (:mod:`teleop_drake.channel`): the System then has ``outgoing`` (w) out and ``incoming`` (w + 1:
    the held packet and its send time) in instead of ``delayed_position``, and samples every Ts
    seconds.  None: the arms' [q; q̇] cross and the System reads ``delayed_position``.
    ``study``: the law is one of the paper study's comparison sets (``reproduce``); False for the
    sampled-data laws, which are compared over channels instead (:mod:`teleop_drake.study.channels`).
    """

    name: str
    summary: str
    make_system: typing.Callable
    params: type | None = None
    uses_gain_preset: bool = False
    damping: typing.Callable | None = None
    certificate_gains: typing.Callable | None = None
    label: typing.Callable | None = None
    validate: typing.Callable | None = None
    network: typing.Callable | None = None
    study: bool = True

    @property
    def key(self) -> str:
        """The field name of its parameters in ``TeleopConfig.params`` (``-`` becomes ``_``)."""
        return self.name.replace("-", "_")

    def params_of(self, config):
        """This controller's parameters from a TeleopConfig (None if it has none)."""
        return getattr(config.params, self.key) if self.params is not None else None

    def describe(self, config) -> str:
        """The label for plots and reports (default: the name)."""
        return self.label(config) if self.label is not None else self.name


def register(spec: ControllerSpec) -> ControllerSpec:
    """Add a controller to the registry (its name must be new)."""
    if spec.name in _REGISTRY and _REGISTRY[spec.name] is not spec:
        raise ValueError(f"controller {spec.name!r} registered twice")
    _REGISTRY[spec.name] = spec
    return spec


def _discover() -> None:
    for info in pkgutil.iter_modules(__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"{__name__}.{info.name}")


def names() -> list[str]:
    """The registered controller names, IDA-PBC first."""
    return sorted(_REGISTRY, key=lambda n: (n != "ida-pbc", n != "pd", n))


def get(name: str, field: str = "controller") -> ControllerSpec:
    """The spec of a registered controller; ConfigError naming ``field`` if unknown."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ConfigError(field, f"must be one of {names()}, got {name!r}") from None


def specs() -> list[ControllerSpec]:
    """All registered specs, in :func:`names` order."""
    return [_REGISTRY[n] for n in names()]


def params_dataclass():
    """The ``TeleopConfig.params`` dataclass: one field per controller that has parameters."""
    fields = [(s.key, s.params, dc.field(default_factory=s.params)) for s in specs() if s.params is not None]
    cls = dc.make_dataclass("ControllerParams", fields)
    cls.__doc__ = "Parameters of each registered controller, by name (``-`` as ``_``)."
    return cls


def zero_damping(config, side, M) -> np.ndarray:
    """No velocity damping through M⁻¹ (the default of :attr:`ControllerSpec.damping`)."""
    return np.zeros_like(M)


_discover()
