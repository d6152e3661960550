"""The rival P+d of Islam et al. (eqs. (52)–(53)): τ* = ḡ + C̄ q̇ − k_p e − k_d q̇, as printed."""

import dataclasses as dc

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..gains import as_matrix
from ..nominal import NominalModel
from . import ControllerSpec, register


@dc.dataclass
class PdParams:
    """Gains of the P+d controller (eqs. (52)–(53)); the paper's k_p = 1.5 I, k_d = 0.5 I.

    Each is a list: one entry = scalar times identity, n = diagonal, n·n = row-major matrix.
    """

    kp: list[float] = dc.field(default_factory=lambda: [1.5])
    kd: list[float] = dc.field(default_factory=lambda: [0.5])


def pd_torque(q, v, e, Cv, g, kp, kd):
    """Eqs. (52)/(53): τ* = ḡ + C̄ q̇ − k_p (q − q_other(t − T)) − k_d q̇, as printed."""
    return g + Cv - kp @ e - kd @ v


class PdController(LeafSystem):
    """P+d controller of one side (eq. (52) local, eq. (53) remote) with k_p, k_d as n x n matrices."""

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


def _gains(config, n):
    p = config.params.pd
    return as_matrix(p.kp, n, "params.pd.kp"), as_matrix(p.kd, n, "params.pd.kd")


def _make(config, nominal, side):
    return PdController(nominal, *_gains(config, nominal.n))


SPEC = register(ControllerSpec(
    name="pd",
    summary="the rival P+d of Islam et al., eqs. (52)–(53), k_p and k_d from TeleopConfig.params.pd",
    make_system=_make,
    params=PdParams,
    # k_d is left out of the stiffness estimate on purpose: measured on scenario 2, RK3 runs this
    # loop 1.7x faster than radau3, whose Newton iterations converge poorly on it.
    damping=None,
    label=lambda config: "P+d",
    validate=_gains,
))
