"""Forward and inverse kinematics of the arm's tip, for the session record and the tip target mode.

*Forward*: the tip frame's position in the arm's base (world) frame, from Drake's
``CalcPointsPositions`` on a plant of the configured arm (kinematics does not depend on the masses).
:func:`record_arrays` adds ``tip_l``, ``tip_r`` (samples × 3, metres) and, where the run has one, the
operator's target ``q_target`` (samples × n, rad) to a run's ``trajectory.npz``.

*Inverse*: :class:`TipSolver` turns a tip target into joint targets with Drake's
``InverseKinematics`` (pydrake.multibody.inverse_kinematics): it minimises the squared distance of
the tip to the target plus a small pull towards the previous solution, inside the joint range, so
an unreachable target gives the nearest reachable tip instead of a failure.  For the planar arms
the target is (x, z) in the vertical plane of motion (y = 0).
"""

import numpy as np
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve

from .arm import make_arm_plant

#: Weight of the pull towards the previous joint solution (rad⁻² per m² of tip error): it picks one
#: branch (elbow up or down) and keeps successive solutions continuous, at ≲ 1e-4 m of tip error.
REGULARIZATION = 1e-6
#: Tip error (m) above which a solution is retried from other starting points (a local minimum, e.g.
#: the folded arm after an unreachable target, where the gradient vanishes).
RETRY_ERROR = 1e-4


def tip_positions(plant, tip_frame: str, q) -> np.ndarray:
    """World positions (k × 3, m) of ``tip_frame`` at each row of q (k × n), by Drake's forward kinematics."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    context = plant.CreateDefaultContext()
    frame = plant.GetFrameByName(tip_frame)
    world = plant.world_frame()
    out = np.empty((len(q), 3))
    for k, row in enumerate(q):
        plant.SetPositions(context, row)
        out[k] = plant.CalcPointsPositions(context, frame, np.zeros(3), world)[:, 0]
    return out


def scripted_target(config, t) -> np.ndarray | None:
    """The operator target q*(t) (k × n) that a scripted hand spring implies, or None.

    A passive hand τ_h = τ_h0(t) − S_l q_l − D_l q̇_l (eq. (13)) with an invertible S_l is a spring
    towards q* = S_l⁻¹ τ_h0(t); with S_l = 0 (scenarios 1, 2) or an active hand there is no target.
    """
    from .forces import tau0_trajectory
    from .gains import as_matrix

    human = config.human
    n = len(config.initial.q_l)
    if human.active or not np.any(human.stiffness):
        return None
    S = as_matrix(human.stiffness, n, "human.stiffness")
    if abs(np.linalg.det(S)) < 1e-12:
        return None
    tau0 = tau0_trajectory(human, 1.0)
    t = np.asarray(t, dtype=float)
    values = np.array([tau0.value(x)[:, 0] for x in t]).reshape(len(t), n)
    return np.linalg.solve(S, values.T).T


def record_arrays(result) -> dict:
    """``tip_l``, ``tip_r`` of a run (forward kinematics of q_l, q_r) and its ``q_target``: the one the
    run logged (``result.extra``, a live session), else :func:`scripted_target` when the run had a
    simulated hand (τ_h logged, not zeros: a hardware run has a real operator and no target)."""
    config = result.config
    plant = make_arm_plant(config.arm)
    frame = config.arm.tip_frame
    out = {"tip_l": tip_positions(plant, frame, result.q_l), "tip_r": tip_positions(plant, frame, result.q_r)}
    extra = getattr(result, "extra", None) or {}
    if "q_target" in extra:
        out["q_target"] = extra["q_target"]
    elif np.any(result.tau_h):
        target = scripted_target(config, result.t)
        if target is not None:
            out["q_target"] = target
    return out


class TipSolver:
    """Joint targets for a tip target, by Drake's InverseKinematics (see the module docstring).

    ``lower``/``upper``: the joint range the solution must stay in.  :meth:`solve` warm-starts from the
    previous solution (initially ``q0``), so a stream of nearby targets gives a continuous joint path.
    """

    def __init__(self, arm, lower, upper, q0):
        self.plant = make_arm_plant(arm)
        self.frame = self.plant.GetFrameByName(arm.tip_frame)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.q = np.clip(np.asarray(q0, dtype=float), self.lower, self.upper)
        self._context = self.plant.CreateDefaultContext()

    def tip(self, q) -> np.ndarray:
        """The tip's world position (m) at q."""
        self.plant.SetPositions(self._context, q)
        return self.plant.CalcPointsPositions(self._context, self.frame, np.zeros(3),
                                              self.plant.world_frame())[:, 0]

    def solve(self, target_xz) -> np.ndarray:
        """Joint targets q* putting the tip nearest to (x, 0, z); also remembered for the next call.

        Warm-started from the previous solution; if that ends farther than RETRY_ERROR from the target,
        retried from the previous solution with each joint bent ±1 rad, keeping the nearest tip."""
        target = np.array([float(target_xz[0]), 0.0, float(target_xz[1])])
        best, best_error = self.q, np.linalg.norm(self.tip(self.q) - target)
        starts = [self.q] + [np.clip(self.q + sign * np.eye(len(self.q))[j], self.lower, self.upper)
                             for j in range(len(self.q)) for sign in (1.0, -1.0)]
        for k, start in enumerate(starts):
            q = self._solve_from(target, start)
            error = np.linalg.norm(self.tip(q) - target)
            if error < best_error - 1e-9 or k == 0:
                best, best_error = q, error
            if best_error <= RETRY_ERROR:
                break
        self.q = best
        return self.q.copy()

    def _solve_from(self, target, start) -> np.ndarray:
        ik = InverseKinematics(self.plant, with_joint_limits=False)
        q = ik.q()
        prog = ik.get_mutable_prog()
        ik.AddPositionCost(self.plant.world_frame(), target, self.frame, np.zeros(3), np.eye(3))
        prog.AddQuadraticErrorCost(REGULARIZATION * np.eye(len(self.q)), self.q, q)
        prog.AddBoundingBoxConstraint(self.lower, self.upper, q)
        prog.SetInitialGuess(q, start)
        result = Solve(prog)
        if not result.is_success():
            return start
        return np.clip(result.GetSolution(q), self.lower, self.upper)


def solve_tip_trace(arm, lower, upper, q0, targets_xz) -> np.ndarray:
    """Joint targets (k × n) for a sequence of tip targets (k × 2), each warm-started from the last."""
    solver = TipSolver(arm, lower, upper, q0)
    return np.array([solver.solve(p) for p in np.atleast_2d(targets_xz)])
