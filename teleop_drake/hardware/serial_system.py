"""The Drake System of a serial arm (paper Section 4.2): :class:`SerialArm` wraps an
:class:`~teleop_drake.hardware.serial_arm.ArmLink` with the MultibodyPlant's ports, so the
teleoperation diagram runs unchanged on real (or emulated) arms."""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.framework import LeafSystem


class SerialArm(LeafSystem):
    """Drake System for an arm on a serial port: ``actuation`` (n torques) in, ``state`` ([q; qdot]) out.

    Two periodic events at the control rate, both at offset 0:

    * a discrete update polls every sample that arrived (eq. (54) estimator, docs/errata.md §13 joint
      coordinates), checks for faults/timeouts (raising :class:`HardwareFault`), and writes the
      ``state`` output (a discrete state, so no direct feedthrough, like the plant's);
    * a publish sends the ``actuation`` input through the motor model.

    The simulator handles the update of tick k at the start of a step and the publish at the end
    of it, so with :func:`~teleop_drake.hardware.diagram.run_hardware` advancing one period per
    wall-clock tick, the command computed from the fresh estimate leaves within the same tick
    (a fraction of a millisecond after the samples were read), not one period later.  Wall-clock
    timing of every update and the cost of update + publish are recorded for the loop statistics.
    """

    def __init__(self, link: ArmLink, period: float | None = None, max_ticks: int = 1_000_000):
        super().__init__()
        self.link = link
        n = link.n
        self.period = link.settings.period if period is None else float(period)
        self._actuation = self.DeclareVectorInputPort("actuation", n)
        self._x = self.DeclareDiscreteState(2 * n)
        self.DeclareStateOutputPort("state", self._x)
        self.DeclareInitializationDiscreteUpdateEvent(self._on_init)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._on_tick)
        self.DeclarePeriodicPublishEvent(self.period, 0.0, self._on_command)
        self._tick_wall = np.zeros(max_ticks)
        self._tick_cost = np.zeros(max_ticks)
        self._tick_t = np.zeros(max_ticks)            # control time of each command
        self._tau_sent = np.zeros((max_ticks, n))     # the torque sent (after the safety layer)
        self._tau_cmd = np.zeros((max_ticks, n))      # the controller's raw command
        self._commands = 0
        self._ticks = 0
        self._armed = False
        self.dry_run = False                 # True: every command is zero torque (motors enabled, no drive)
        self.last_time = 0.0                 # simulator time of the latest update
        self.last_tau = np.zeros(n)          # torque of the latest command (after the safety layer)
        self.last_tau_cmd = np.zeros(n)      # the controller's torque of the latest command

    def _on_init(self, context, discrete_state):
        self.link.poll()
        discrete_state.get_mutable_vector(self._x).SetFromVector(self.link.state())

    def _on_tick(self, context, discrete_state):
        start = time.perf_counter()
        link = self.link
        link.poll()
        link.check()
        discrete_state.get_mutable_vector(self._x).SetFromVector(link.state())
        self.last_time = context.get_time()
        k = self._ticks
        if k < self._tick_wall.size:
            self._tick_wall[k] = start
            self._tick_cost[k] = time.perf_counter() - start
            self._ticks += 1
        self._armed = True

    def _on_command(self, context):
        if not self._armed:          # nothing estimated yet in this run (e.g. at Initialize)
            return
        start = time.perf_counter()
        t = context.get_time()
        raw = self._actuation.Eval(context)
        self.last_tau_cmd = raw
        self.last_tau = self.link.command(raw * 0.0 if self.dry_run else raw, t)[1]
        c = self._commands
        if c < self._tick_t.size:
            self._tick_t[c] = t
            self._tau_sent[c] = self.last_tau
            self._tau_cmd[c] = raw
            self._commands += 1
        k = self._ticks - 1
        if 0 <= k < self._tick_cost.size:
            self._tick_cost[k] += time.perf_counter() - start

    def sent(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(control times, torques sent, controller torques) of every command so far."""
        c = self._commands
        return self._tick_t[:c].copy(), self._tau_sent[:c].copy(), self._tau_cmd[:c].copy()

    def tick_times(self) -> np.ndarray:
        """Wall-clock start time (perf_counter, s) of every periodic update so far."""
        return self._tick_wall[:self._ticks].copy()

    def tick_costs(self) -> np.ndarray:
        """Wall-clock duration (s) of every update + command (serial I/O, estimator, motor model,
        and the evaluation of the actuation input, i.e. the controller)."""
        return self._tick_cost[:self._ticks].copy()
