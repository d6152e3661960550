"""A sampled-data controller that sends its own packets (the System of wave variables and TDPA).

:class:`SampledLaw` wraps a pure law object with ``step(q, v, incoming, memory) -> (torque, outgoing,
error, memory)``: every Ts seconds it reads its arm's state [q; q̇] and the channel's ``incoming`` =
[held packet (w); its send time], and holds the torque, the outgoing packet and the error until the
next tick (zero-order hold, docs/network.md §3).  All of it is discrete state, so the outputs have no
direct feedthrough and a loop through a packet channel is never algebraic.  Ports: ``state``,
``incoming`` in; ``torque``, ``error``, ``outgoing`` out (:mod:`teleop_drake.controllers`).
"""

import numpy as np
from pydrake.systems.framework import LeafSystem


class SampledLaw(LeafSystem):
    """Ports ``state`` (2n), ``incoming`` (w + 1) → ``torque`` (n), ``error`` (n), ``outgoing`` (w), updated
    every ``period``; discrete state = [torque | outgoing | error | the law's memory].  ``initial``: the
    outgoing packet and memory before the first tick (:meth:`law.initial`)."""

    def __init__(self, law, n: int, period: float, q0):
        super().__init__()
        self.law, self.n, self.period = law, int(n), float(period)
        self.width, self.memory = int(law.width), int(law.memory_size)
        n, w = self.n, self.width
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._incoming = self.DeclareVectorInputPort("incoming", w + 1)
        outgoing, memory = law.initial(np.asarray(q0, dtype=float))
        x0 = np.concatenate([np.zeros(n), outgoing, np.zeros(n), memory])
        self._xd = self.DeclareDiscreteState(x0)
        self._slices = {"torque": slice(0, n), "outgoing": slice(n, n + w), "error": slice(n + w, 2 * n + w),
                        "memory": slice(2 * n + w, 2 * n + w + self.memory)}
        for name in ("torque", "error", "outgoing"):
            part = self._slices[name]
            self.DeclareVectorOutputPort(name, part.stop - part.start,
                                         lambda c, o, part=part: o.SetFromVector(
                                             c.get_discrete_state(self._xd).get_value()[part]),
                                         prerequisites_of_calc={self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._tick)

    def _tick(self, context, state):
        """One sample of the law: read [q; q̇] and the held packet, hold τ, the packet and e until the next tick."""
        n = self.n
        x = state.get_mutable_vector(self._xd).get_mutable_value()
        arm = self._state.Eval(context)
        torque, outgoing, error, memory = self.law.step(arm[:n], arm[n:], self._incoming.Eval(context),
                                                        x[self._slices["memory"]].copy())
        s = self._slices
        x[s["torque"]], x[s["outgoing"]], x[s["error"]], x[s["memory"]] = torque, outgoing, error, memory

    def part(self, context, name: str) -> np.ndarray:
        """``torque``, ``outgoing``, ``error`` or ``memory`` of this System's ``context`` (a copy)."""
        return np.array(context.get_discrete_state(self._xd).get_value()[self._slices[name]])


def held_damping_ratio(nominal, q0, damping: float, period: float) -> float:
    """damping·Ts / λ_min(M̄(q0)): a velocity damping held over Ts, m v̇ = −d v_k, maps v_{k+1} = (1 − d Ts/m) v_k,
    stable only below 2 when nothing else damps the arm (docs/network.md §3, the sampling limit)."""
    return float(damping) * period / float(np.linalg.eigvalsh(nominal.mass_matrix(np.asarray(q0, dtype=float)))[0])
