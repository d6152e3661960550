"""The delay block: a Drake LeafSystem with history state that outputs u(t − T(t)) (eqs. (9)–(10)).

The delay profiles T(t) and their typed configs live in :mod:`teleop_drake.delay_profiles`.
"""

import bisect

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from .delay_profiles import DelayProfile


class History:
    """Samples (t_k, u_k, u̇_k) of a signal, oldest first; copies only the live window."""

    def __init__(self, size: int):
        self.size = size
        self.t: list = []
        self.u: list = []
        self.du: list = []

    def __deepcopy__(self, memo):
        other = History(self.size)
        other.t, other.u, other.du = list(self.t), list(self.u), list(self.du)
        return other

    def append(self, t: float, u: np.ndarray, du: np.ndarray, keep_after: float) -> None:
        """Add the sample at time t (replacing one at the same time) and drop unreachable ones."""
        if self.t and t <= self.t[-1]:
            self.t.pop(), self.u.pop(), self.du.pop()
        self.t.append(t)
        self.u.append(np.array(u))
        self.du.append(np.array(du))
        # Drop samples no query can reach, keeping one at or before keep_after.
        k = bisect.bisect_right(self.t, keep_after) - 1
        if k > 0:
            del self.t[:k], self.u[:k], self.du[:k]


def hermite(t0, u0, d0, t1, u1, d1, t):
    """Cubic Hermite interpolation on [t0, t1] (error <= Δ⁴ max|u⁗| / 384)."""
    dt = t1 - t0
    if dt <= 0:
        return u1
    s = (t - t0) / dt
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * u0 + (s3 - 2 * s2 + s) * dt * d0
            + (-2 * s3 + 3 * s2) * u1 + (s3 - s2) * dt * d1)


class VariableDelay(LeafSystem):
    """Delay block: output ``delayed`` = u(t − T(t)) (the delayed terms of eqs. (16)–(17), 27-28).

    Ports: input ``u`` (size m) and, if ``with_derivative``, input ``u_dot`` (m, the derivative
    of u, e.g. the velocity when u is a position) which upgrades interpolation from linear
    (error <= Δ² max|ü| / 8) to cubic Hermite (error <= Δ⁴ max|u⁗| / 384), Δ being the spacing of
    stored samples (one per integrator step, so at most the simulator's max step).  Output
    ``delay`` is T(t).  History is abstract state, sampled at initialization and at the start of
    every integrator step; before the first sample the initial value is held.  Between the last
    sample and now, the current input closes the interval, so any T(t) >= 0 is served.
    """

    def __init__(self, size: int, profile: DelayProfile, with_derivative: bool = True):
        super().__init__()
        self.size = int(size)
        self.profile = profile
        self._u = self.DeclareVectorInputPort("u", self.size)
        self._du = self.DeclareVectorInputPort("u_dot", self.size) if with_derivative else None
        self._history = self.DeclareAbstractState(AbstractValue.Make(History(self.size)))
        self.DeclareVectorOutputPort("delayed", self.size, self._calc_delayed)
        self.DeclareVectorOutputPort("delay", 1, self._calc_delay,
                                     prerequisites_of_calc={self.time_ticket()})
        self.DeclareInitializationUnrestrictedUpdateEvent(self._record)
        self.DeclarePerStepUnrestrictedUpdateEvent(self._record)

    def _derivative(self, context):
        return self._du.Eval(context) if self._du is not None else np.zeros(self.size)

    def _record(self, context, state):
        t = context.get_time()
        history = state.get_mutable_abstract_state(self._history).get_mutable_value()
        history.append(t, self._u.Eval(context), self._derivative(context), t - self.profile.h - 1e-9)

    def _calc_delay(self, context, output):
        output.SetAtIndex(0, float(self.profile.delay(context.get_time())))

    def _calc_delayed(self, context, output):
        t = context.get_time()
        tq = t - float(self.profile.delay(t))
        history = context.get_abstract_state(self._history).get_value()
        ts = history.t
        if not ts:
            output.SetFromVector(self._u.Eval(context))
            return
        if tq <= ts[0]:
            output.SetFromVector(history.u[0])
            return
        hermite_mode = self._du is not None
        if tq >= ts[-1]:
            t0, u0, d0 = ts[-1], history.u[-1], history.du[-1]
            t1, u1 = t, self._u.Eval(context)
            d1 = self._derivative(context)
        else:
            k = bisect.bisect_right(ts, tq) - 1
            t0, u0, d0 = ts[k], history.u[k], history.du[k]
            t1, u1, d1 = ts[k + 1], history.u[k + 1], history.du[k + 1]
        if hermite_mode:
            output.SetFromVector(hermite(t0, u0, d0, t1, u1, d1, tq))
        else:
            s = 0.0 if t1 <= t0 else (tq - t0) / (t1 - t0)
            output.SetFromVector((1 - s) * u0 + s * u1)
