"""The controllers: IDA-PBC (paper eqs. 27-28) and the rival P+d of Islam et al. (eqs. 52-53).

Pure functions compute the torques; thin LeafSystems wrap them.  Both systems have the ports
``state`` (own arm, [q; q̇]), ``delayed_position`` (the other arm's q(t − T(t))), ``torque``
(τ*, to the arm's actuation) and ``error`` (e = q − q_other(t − T)).
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from .nominal import NominalModel


def ida_pbc_torque(q, v, e, z, M, C, g, f):
    """Eq. (27)/(28): τ* = ḡ − C̄ᵀ q̇ + f21 q + f22 M̄ q̇ + f23 e + f24 ∫e.

    ``f`` maps ``position``/``damping``/``coupling``/``integral`` to the n x n gains
    f21/f22/f23/f24 (local) or f55/f56/f57/f58 (remote); M, C, g are the nominal M̄, C̄, ḡ.
    """
    return (g - C.T @ v + f["position"] @ q + f["damping"] @ (M @ v)
            + f["coupling"] @ e + f["integral"] @ z)


def pd_torque(q, v, e, Cv, g, kp, kd):
    """Eqs. (52)/(53): τ* = ḡ + C̄ q̇ − k_p (q − q_other(t − T)) − k_d q̇, as printed."""
    return g + Cv - kp @ e - kd @ v


class IdaPbcController(LeafSystem):
    """IDA-PBC controller of one side (eq. 27 local, eq. 28 remote), with ∫e as continuous state.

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
        """d/dt ∫e = e: the integral state of eqs. (16)-(17)."""
        derivatives.get_mutable_vector().SetFromVector(self._error(context))  # d/dt ∫e = e

    def _calc_torque(self, context, output):
        x = self._state.Eval(context)
        q, v = x[: self.n], x[self.n:]
        e = q - self._delayed.Eval(context)
        z = context.get_continuous_state_vector().CopyToVector()
        M, C, g = self.nominal.terms(q, v)
        output.SetFromVector(ida_pbc_torque(q, v, e, z, M, C, g, self.gains))


class PdController(LeafSystem):
    """P+d controller of one side (eq. 52 local, eq. 53 remote) with k_p, k_d as n x n matrices."""

    def __init__(self, nominal: NominalModel, kp, kd):
        super().__init__()
        n = self.n = nominal.n
        self.nominal = nominal
        self.kp, self.kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._delayed = self.DeclareVectorInputPort("delayed_position", n)
        self.DeclareVectorOutputPort("torque", n, self._calc_torque)
        self.DeclareVectorOutputPort("error", n, self._calc_error)

    def _calc_error(self, context, output):
        output.SetFromVector(self._state.Eval(context)[: self.n] - self._delayed.Eval(context))

    def _calc_torque(self, context, output):
        x = self._state.Eval(context)
        q, v = x[: self.n], x[self.n:]
        e = q - self._delayed.Eval(context)
        Cv, g = self.nominal.bias_and_gravity(q, v)
        output.SetFromVector(pd_torque(q, v, e, Cv, g, self.kp, self.kd))
