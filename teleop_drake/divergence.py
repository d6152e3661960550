"""Early divergence detection: a run of the closed loop (eqs. (1)–(2)) that is blowing up ends at once.

The definition of *diverged* stays :func:`teleop_drake.metrics.diverged_reason` (non-finite state,
|q| > q_bound, |q̇| > v_bound).  An unstable loop, such as Table II's gains without passive forces
(docs/errata.md §7: a ≈ 57–60 rad/s oscillation growing at +1.2 … +4.1 s⁻¹), needs a few simulated
seconds to reach v_bound, and those seconds are the most expensive of the run (the integrator
must resolve a fast, large oscillation).  :class:`DivergenceMonitor` therefore also stops a run

* **growing**: the peak |q̇| over each of the last ``windows`` windows of ``window`` s rose strictly
  from window to window, at a fitted exponential rate of at least ``min_rate`` s⁻¹, and the last
  peak exceeds ``floor_fraction`` · v_bound (default 5 rad/s; stable runs of the shipped scenarios
  stay below 1.5 rad/s, measured);
* **step size collapsed**: ``collapse_steps`` consecutive integrator steps advanced time by less
  than ``collapse_steps`` · ``min_step`` (the integrator can no longer make progress).

Either gives a one-line reason; the run is then *diverged* (:func:`teleop_drake.metrics.tracking_metrics`).
"""

from __future__ import annotations

import math

import numpy as np

from .metrics import diverged_reason


class DivergenceMonitor:
    """Per-step check of one run: the hard bounds of :func:`teleop_drake.metrics.diverged_reason`,
    then envelope growth and step collapse (module docstring).  ``check`` returns "" or the reason."""

    def __init__(self, n: int, q_bound: float, v_bound: float, window: float = 0.25, windows: int = 3,
                 min_rate: float = 0.5, floor_fraction: float = 0.1, collapse_steps: int = 2000,
                 min_step: float = 1e-6):
        self.n = n
        self.q_bound, self.v_bound = float(q_bound), float(v_bound)
        self.window, self.windows, self.min_rate = float(window), int(windows), float(min_rate)
        self.floor = floor_fraction * self.v_bound
        self.collapse_steps, self.min_step = int(collapse_steps), float(min_step)
        self.peaks: list = []
        self._peak = 0.0
        self._edge = self.window
        self._steps = 0
        self._checkpoint = None

    def check(self, t: float, x_l, x_r) -> str:
        """The reason to stop at time t with arm states x_l, x_r ([q; q̇] each), or ""."""
        n = self.n
        xl = x_l.tolist() if hasattr(x_l, "tolist") else [float(x) for x in x_l]
        xr = x_r.tolist() if hasattr(x_r, "tolist") else [float(x) for x in x_r]
        return self.check_lists(t, xl[:n] + xr[:n], xl[n:] + xr[n:])

    def check_lists(self, t: float, q: list, v: list) -> str:
        """:meth:`check` on both arms' positions ``q`` and velocities ``v`` of eqs. (1)–(2) as lists of floats.

        Plain Python floats (it runs after every integrator step): a NaN or an infinity anywhere
        makes the sum non-finite, which the bounds check alone would not see."""
        total = sum(q) + sum(v)
        q_max, v_max = max(max(q), -min(q)), max(max(v), -min(v))
        if total - total != 0.0 or q_max > self.q_bound or v_max > self.v_bound:
            n = self.n
            q, v = np.asarray(q), np.asarray(v)
            return diverged_reason(q[:n], q[n:], v[:n], v[n:], self.q_bound, self.v_bound)
        if t <= self._edge:             # inside the current window: only the step count moves
            if v_max > self._peak:
                self._peak = v_max
            self._steps += 1
            if self._checkpoint is not None and self._steps < self.collapse_steps:
                return ""
            return self._collapse(t)
        reason = self._growth(t, v_max)
        self._steps += 1
        return reason or self._collapse(t)

    def _growth(self, t: float, v_max: float) -> str:
        while t > self._edge:  # close the window(s) that t has left
            self.peaks.append(self._peak)
            self._peak = 0.0
            self._edge += self.window
        self._peak = v_max
        last = self.peaks[-self.windows:]
        if len(last) < self.windows or last[-1] < self.floor or min(last) <= 0:
            return ""
        if any(b <= a for a, b in zip(last, last[1:])):
            return ""
        logs = [math.log(p) for p in last]
        xs = [k * self.window for k in range(len(last))]
        mx, my = sum(xs) / len(xs), sum(logs) / len(logs)
        rate = (sum((x - mx) * (y - my) for x, y in zip(xs, logs))
                / sum((x - mx) ** 2 for x in xs))
        if rate < self.min_rate:
            return ""
        return (f"|q̇| growing as exp({rate:.2g} t) over the last {len(last) * self.window:g} s, "
                f"peak {last[-1]:.3g} rad/s (stopped early; v_bound = {self.v_bound:g})")

    def _collapse(self, t: float) -> str:
        """Step collapse (module docstring); the caller has counted this step in ``_steps``."""
        if self._checkpoint is None:
            self._checkpoint = t
            return ""
        if self._steps < self.collapse_steps:
            return ""
        advanced = t - self._checkpoint
        self._steps, self._checkpoint = 0, t
        if advanced < self.collapse_steps * self.min_step:
            return (f"step size collapsed: {self.collapse_steps} steps advanced {advanced:.3g} s "
                    f"(mean step < {self.min_step:g} s)")
        return ""
