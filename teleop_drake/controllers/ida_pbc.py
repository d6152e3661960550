"""IDA-PBC (eqs. (27)–(28)): τ* = ḡ − C̄ᵀ q̇ + f21 q + f22 M̄ q̇ + f23 e + f24 ∫e, with ∫e as state.

The gains are a :class:`teleop_drake.gains.GainPreset` (``TeleopConfig.gains``: a preset name,
a YAML path, or the preset itself).
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..gains import load_gains, gains_name
from ..nominal import NominalModel
from . import ControllerSpec, register


def ida_pbc_torque(q, v, e, z, M, C, g, f):
    """Eq. (27)/(28): τ* = ḡ − C̄ᵀ q̇ + f21 q + f22 M̄ q̇ + f23 e + f24 ∫e.

    ``f`` maps ``position``/``damping``/``coupling``/``integral`` to the n x n gains
    f21/f22/f23/f24 (local) or f55/f56/f57/f58 (remote); M, C, g are the nominal M̄, C̄, ḡ.
    """
    return (g - C.T @ v + f["position"] @ q + f["damping"] @ (M @ v)
            + f["coupling"] @ e + f["integral"] @ z)


class IdaPbcController(LeafSystem):
    """IDA-PBC controller of one side (eq. (27) local, eq. (28) remote), with ∫e as continuous state.

    ``gains``: dict of n x n matrices (see :func:`ida_pbc_torque`); ``nominal``: the
    :class:`NominalModel` of that side (nominal masses, Section 4).
    """

    def __init__(self, nominal: NominalModel, gains: dict):
        super().__init__()
        n = self.n = nominal.n
        self.nominal = nominal
        self.gains = {k: np.asarray(v, dtype=float) for k, v in gains.items()}
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._delayed = self.DeclareVectorInputPort("delayed_position", n)
        self.DeclareContinuousState(n)  # z = ∫₀ᵗ e ds
        self.DeclareVectorOutputPort("torque", n, self._calc_torque)
        self.DeclareVectorOutputPort("error", n, self._calc_error)

    def set_integral(self, context, z) -> None:
        """Set ∫e (zero by default) in this system's context."""
        context.SetContinuousState(np.asarray(z, dtype=float))

    def _error(self, context):
        x = self._state.Eval(context)
        return x[: self.n] - self._delayed.Eval(context)

    def _calc_error(self, context, output):
        output.SetFromVector(self._error(context))

    def DoCalcTimeDerivatives(self, context, derivatives):
        """d/dt ∫e = e: the integral state of eqs. (16)–(17)."""
        derivatives.get_mutable_vector().SetFromVector(self._error(context))

    def _calc_torque(self, context, output):
        x = self._state.Eval(context)
        q, v = x[: self.n], x[self.n:]
        e = q - self._delayed.Eval(context)
        z = context.get_continuous_state_vector().CopyToVector()
        M, C, g = self.nominal.terms(q, v)
        output.SetFromVector(ida_pbc_torque(q, v, e, z, M, C, g, self.gains))


def _make(config, nominal, side):
    preset = load_gains(config.gains)
    return IdaPbcController(nominal, getattr(preset, side).matrices(nominal.n, prefix=f"gains.{side}"))


def _damping(config, side, M):
    # f22 M̄ q̇ (f56 remote) acts through M⁻¹ as the velocity damping −f22 M̄.
    return -getattr(load_gains(config.gains), side).matrix("damping", M.shape[0]) @ M


SPEC = register(ControllerSpec(
    name="ida-pbc",
    summary="IDA-PBC, eqs. (27)–(28), gains from the preset in TeleopConfig.gains",
    make_system=_make,
    uses_gain_preset=True,
    damping=_damping,
    certificate_gains=lambda config: load_gains(config.gains),
    label=lambda config: f"IDA-PBC ({gains_name(config.gains)})",
    validate=lambda config, n: load_gains(config.gains).validate(n),
))
