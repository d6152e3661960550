"""The deceleration a joint can count on when the host brakes it before a soft position limit.

From the arm's rigid-body model, eqs. (1)-(2) with the nominal masses, M(q) qdd + C(q, qdot) qdot
= tau_g(q) + tau: braking joint j alone with torque -sign(qdot_j) share * tau_lim gives

    a_j = share * tau_lim * (M^-1)_jj  -  sign(qdot_j) * (M^-1 (tau_g - C qdot))_j

(the second term: how much gravity and the velocity terms push the joint on; the other joints'
torques are left out, ``share`` < 1 keeps a margin for them and for the model's mass error).
Used by :class:`~teleop_drake.hardware.safety.TorqueLimiter` (docs/hardware.md, "Safety layer").
"""

import numpy as np

BRAKE_SHARE = 0.7      # of the torque limit counted on for braking


class BrakeModel:
    """Braking deceleration of each joint (module doc), from ``teleop_drake.arm.make_arm_plant(arm)``."""

    def __init__(self, arm_config=None, share: float = BRAKE_SHARE):
        from teleop_drake.arm import make_arm_plant

        self.plant = make_arm_plant(arm_config)
        self.context = self.plant.CreateDefaultContext()
        self.n = self.plant.num_velocities()
        self.share = float(share)
        self._key = None
        self._kinv = self._free = None

    def _evaluate(self, q, v) -> None:
        key = (tuple(float(x) for x in q), tuple(float(x) for x in v))
        if key == self._key:
            return
        plant, ctx = self.plant, self.context
        plant.SetPositions(ctx, np.asarray(q, dtype=float)[:self.n])
        plant.SetVelocities(ctx, np.asarray(v, dtype=float)[:self.n])
        m_inv = np.linalg.inv(plant.CalcMassMatrix(ctx))
        self._kinv = np.diag(m_inv).copy()
        self._free = m_inv @ (plant.CalcGravityGeneralizedForces(ctx) - plant.CalcBiasTerm(ctx))
        self._key = key

    def terms(self, j: int, q, v) -> tuple[float, float]:
        """((M^-1)_jj, (M^-1 (tau_g - C qdot))_j) at state [q; v]: joint j's acceleration per unit of its
        own torque, and its acceleration with no torque at all."""
        self._evaluate(q, v)
        return float(self._kinv[j]), float(self._free[j])
