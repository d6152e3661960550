"""The gravity-aware direction check of ``hardware jog`` (docs/hardware.md, bring-up step 4).

A jog pulse of torque T on joint j moves the joint by what the motor adds *and* what gravity does:
away from the hanging pose gravity can outweigh a small T, so "the joint moved the way T pushes"
is no test of the wiring there.  Instead the measured motion is compared with two predictions of
the arm's model, eqs. (1)-(2) with the nominal masses,

    M(q) qdd + C(q, qdot) qdot = tau_g(q) + s tau_sent,        s = +1 (as wired) or -1 (leads swapped)

integrated from the measured state at the moment the arm starts to move (the operator or the
emulator may hold it through the ramp) with the torques the host sent, period by period.  The
wiring is the hypothesis whose predicted displacement of joint j is nearer the measured one; when
the two predictions differ by less than ``2 * min_motion`` the pulse cannot tell them apart.
"""

import math

import numpy as np

MOVING = 0.1       # rad/s: the arm counts as moving (released) from the first period above this
SUBSTEPS = 5       # model steps per control period (semi-implicit Euler)


class JogModel:
    """The arm's rigid-body model (``teleop_drake.arm.make_arm_plant``, nominal masses) for the check."""

    def __init__(self, arm_config=None):
        from teleop_drake.arm import make_arm_plant

        self.plant = make_arm_plant(arm_config)
        self.context = self.plant.CreateDefaultContext()
        self.n = self.plant.num_velocities()

    def acceleration(self, q, v, tau) -> np.ndarray:
        """qdd of eqs. (1)-(2): M(q)^-1 (tau_g(q) + tau - C(q, v) v)."""
        plant, ctx = self.plant, self.context
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        rhs = plant.CalcGravityGeneralizedForces(ctx) + np.asarray(tau, dtype=float) - plant.CalcBiasTerm(ctx)
        return np.linalg.solve(plant.CalcMassMatrix(ctx), rhs)

    def predict(self, q0, v0, torques, period: float) -> np.ndarray:
        """Joint positions after applying each row of ``torques`` for one ``period`` from (q0, v0)."""
        q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
        h = period / SUBSTEPS
        for tau in torques:
            for _ in range(SUBSTEPS):
                v = v + h * self.acceleration(q, v, tau)
                q = q + h * v
        return q


def gravity_verdict(model: JogModel, joint: int, torque: float, trace, period: float,
                    min_motion: float = 0.02) -> tuple[bool, str]:
    """(ok, message) of a jog from its ``trace``: per control period (q, v, tau_sent[, moved]) measured
    before the period's command, the torques sent in it, and optionally the joint's rate integrated
    so far (the measured displacement; else the q difference) (see the module doc)."""
    j = joint + 1
    moving = next((k for k, entry in enumerate(trace) if np.max(np.abs(entry[1])) > MOVING), None)
    if moving is None or len(trace) < 2:
        return False, (f"joint {j}: no clear motion for {torque:+.3g} N m: raise --torque, check the motor "
                       "wiring and supply")
    start = min(max(0, moving - 1), len(trace) - 2)     # the last period still at rest (or held)
    q0, v0 = trace[start][0], trace[start][1]
    sent = np.array([entry[2] for entry in trace[start:-1]])
    if len(trace[-1]) > 3:      # the joint's rate integrated (gyro: no lag of the filter (54), no wrap)
        moved = float(trace[-1][3] - trace[start][3])
    else:
        moved = float(trace[-1][0][joint] - q0[joint])
    predicted = {}
    for sign in (1.0, -1.0):
        torques = sent.copy()
        torques[:, joint] *= sign
        predicted[sign] = float(model.predict(q0, v0, torques, period)[joint] - q0[joint])
    numbers = (f"moved {moved:+.4f} rad for {torque:+.3g} N m; with gravity the model predicts "
               f"{predicted[1.0]:+.4f} as wired, {predicted[-1.0]:+.4f} with the leads swapped")
    if abs(predicted[1.0] - predicted[-1.0]) < 2 * min_motion:
        return False, f"joint {j}: no clear motion: {numbers}: raise --torque or --duration"
    if abs(moved - predicted[1.0]) <= abs(moved - predicted[-1.0]):
        return True, f"joint {j}: direction OK: {numbers}"
    return False, (f"joint {j}: WRONG SIGN: {numbers}: swap the motor leads (or the IMU's mount_sign if the "
                   "IMU is the one mirrored)")


def gravity_torque(model: JogModel, q) -> np.ndarray:
    """tau_g(q) of eqs. (1)-(2) (N m per joint): what holds the arm at q against gravity, negated."""
    model.plant.SetPositions(model.context, np.asarray(q, dtype=float))
    model.plant.SetVelocities(model.context, np.zeros(model.n))
    return model.plant.CalcGravityGeneralizedForces(model.context)


def angle_words(q) -> str:
    """Joint angles in degrees, for messages."""
    return "[" + ", ".join(f"{math.degrees(x):+.1f}" for x in q) + "] deg"
