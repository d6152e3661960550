"""Step boundaries at the kinks of the scripted forces, so that no integrator step straddles one.

The τ0 tables of eqs. (13)–(14) are piecewise linear: at each table time the arm's acceleration
has a kink.  An error-controlled step across a kink is inaccurate far beyond its error estimate
(radau3's embedded estimate assumes a smooth right-hand side): with the kinks inside steps, a
scenario-1 run at accuracy 1e-4 and max step 0.2 s was 1.7e-5 rad off the tight reference right
after t = 10 s (τ_e0 switching on), with the kinks as step boundaries 2.3e-6 rad
(docs/numerics.md).  :class:`StepBreaks` declares one timed event per kink; Drake's Simulator
ends a step at every timed event, and the event itself does nothing.  It has no ports and never
runs during a step.
"""

from pydrake.systems.framework import EventStatus, LeafSystem

#: The period of the one-shot events (each fires at its offset only; runs are far shorter).
ONCE = 1e12


class StepBreaks(LeafSystem):
    """A portless system whose timed events (one per time in ``times`` > 0) end integrator steps there."""

    def __init__(self, times):
        super().__init__()
        self.times = sorted({float(t) for t in times if t > 0})
        for t in self.times:
            self.DeclarePeriodicPublishEvent(ONCE, t, self._nothing)

    @staticmethod
    def _nothing(context):
        return EventStatus.DidNothing()


def force_kinks(config) -> list:
    """The times at which the scripted forces' slopes change: the τ0 table times of eqs. (13)–(14)
    and the payload's t_on, t_off (Section 4.2)."""
    times = list(config.human.times) + list(config.environment.times)
    if config.payload.hangs:
        times += [config.payload.t_on, config.payload.t_off]
    return sorted(set(float(t) for t in times))
