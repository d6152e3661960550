"""The nominal arm model used by the controllers: M̄(q), C̄(q, q̇), ḡ(q) (paper eqs. (3)–(5), Property 2).

Drake's MultibodyPlant gives the bias term C(q, v) v only.  Because that term is quadratic in v,
the Christoffel-form matrix C = ½ ∂(C v)/∂v (docs/errata.md §1) is recovered exactly by polarization:
C(q, v) w = [b(v + w) − b(v − w)] / 4 with b(v) = C(q, v) v, one pair of bias evaluations per
column.  This C satisfies Property 2, Ṁ = C + Cᵀ, for any arm.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from .arm import set_masses


class NominalModel:
    """Evaluate M̄, C̄ (Christoffel), ḡ of a plant at given (q, v), optionally with other masses.

    ``masses``: body masses (see :func:`teleop_drake.arm.massive_bodies`); default: the plant's
    nominal ones.  The model owns a private context, so it is cheap to call repeatedly.
    """

    def __init__(self, plant: MultibodyPlant, masses=None):
        self.plant = plant
        self.n = plant.num_velocities()
        self._context = plant.CreateDefaultContext()
        if masses is not None:
            set_masses(plant, self._context, masses)
        self._eye = np.eye(self.n)

    def _set(self, q, v=None):
        self.plant.SetPositions(self._context, q)
        if v is not None:
            self.plant.SetVelocities(self._context, v)

    def mass_matrix(self, q) -> np.ndarray:
        """M̄(q) (Property 1: symmetric positive definite)."""
        self._set(q)
        return self.plant.CalcMassMatrix(self._context)

    def bias(self, q, v) -> np.ndarray:
        """C̄(q, v) v, the Coriolis/centrifugal generalized force (gravity excluded)."""
        self._set(q, v)
        return self.plant.CalcBiasTerm(self._context)

    def coriolis_matrix(self, q, v) -> np.ndarray:
        """C̄(q, v) in Christoffel form, C = ½ ∂(C v)/∂v, by exact polarization (docs/errata.md §1)."""
        v = np.asarray(v, dtype=float)
        self._set(q)
        plant, context = self.plant, self._context
        C = np.empty((self.n, self.n))
        for k, e in enumerate(self._eye):
            plant.SetVelocities(context, v + e)
            plus = plant.CalcBiasTerm(context)
            plant.SetVelocities(context, v - e)
            C[:, k] = 0.25 * (plus - plant.CalcBiasTerm(context))
        return C

    def gravity(self, q) -> np.ndarray:
        """ḡ(q) = ∂V/∂q as on the left-hand side of eq. (1) (Drake returns −ḡ)."""
        self._set(q)
        return -self.plant.CalcGravityGeneralizedForces(self._context)

    def bias_and_gravity(self, q, v):
        """(C̄(q, v) v, ḡ(q)) in one call, for the P+d controller (eqs. (52)–(53))."""
        self._set(q, v)
        return self.plant.CalcBiasTerm(self._context), -self.plant.CalcGravityGeneralizedForces(self._context)

    def terms(self, q, v):
        """(M̄(q), C̄(q, v), ḡ(q)) in one call, for the controllers (eqs. (27)–(28), 52-53)."""
        C = self.coriolis_matrix(q, v)  # leaves q set in the private context
        return (self.plant.CalcMassMatrix(self._context), C,
                -self.plant.CalcGravityGeneralizedForces(self._context))
