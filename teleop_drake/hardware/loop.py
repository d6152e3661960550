"""The real-time loop's helpers (paper Section 4.2): pacing, scheduling, timing statistics, and
the streamed log.

``sleep_until`` paces a period; ``set_realtime_priority`` / ``lock_memory`` keep the host from
being descheduled or paging; ``loop_statistics`` and ``latency_histogram`` summarise the periods;
:class:`StreamLog` writes ``log.csv`` from a writer thread, off the control loop.
"""

from __future__ import annotations

import collections
import ctypes
import ctypes.util
import logging
import os
import threading
import time

import numpy as np

log = logging.getLogger("teleop_drake.hardware")

def sleep_until(target: float, spin: float = 0.0004) -> None:
    """Sleep to ``target`` (perf_counter seconds): coarse sleep, then a short spin for precision."""
    while True:
        left = target - time.perf_counter()
        if left <= 0:
            return
        if left > spin:
            time.sleep(left - spin)


def loop_statistics(tick_times: np.ndarray, period: float, costs: np.ndarray | None = None,
                    tolerance: float = 1e-3, cpu: np.ndarray | None = None) -> dict:
    """Control-period statistics: fraction of periods within +-tolerance of nominal, jitter, and
    (if given) per-cycle host compute time, wall clock (``compute_*``) and CPU time (``cpu_*``)."""
    dt = np.diff(np.asarray(tick_times, dtype=float))
    out = {"periods": int(dt.size), "nominal_period": period}
    if dt.size:
        err = dt - period
        out.update({"on_time_fraction": float(np.mean(np.abs(err) <= tolerance)),
                    "period_mean": float(dt.mean()), "period_std": float(dt.std()),
                    "period_min": float(dt.min()), "period_max": float(dt.max()),
                    "period_abs_error_p99": float(np.quantile(np.abs(err), 0.99))})
    if costs is not None and len(costs):
        c = np.asarray(costs, dtype=float)
        out.update({"compute_mean": float(c.mean()), "compute_p50": float(np.median(c)),
                    "compute_p99": float(np.quantile(c, 0.99)), "compute_max": float(c.max()),
                    "compute_over_1ms_fraction": float(np.mean(c > 1e-3))})
    if cpu is not None and len(cpu):
        c = np.asarray(cpu, dtype=float)
        out.update({"cpu_mean": float(c.mean()), "cpu_p50": float(np.median(c)),
                    "cpu_p99": float(np.quantile(c, 0.99)), "cpu_max": float(c.max())})
    return out


def set_realtime_priority(priority: int) -> bool:
    """SCHED_FIFO at ``priority`` for this thread (and threads it starts later); False if refused.
    A real-time host for a control loop; needs root or CAP_SYS_NICE."""
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return True
    except (OSError, AttributeError) as exc:
        log.warning("real-time priority %d refused (%s); running with normal scheduling", priority, exc)
        return False


def restore_normal_priority() -> None:
    """Back to SCHED_OTHER after a real-time run."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


REALTIME_ADVICE = ("for real-time scheduling run as root with --realtime-priority 50 (SCHED_FIFO), or give the "
                   "interpreter CAP_SYS_NICE (setcap cap_sys_nice+ep <python>) or an rtprio limit "
                   "(/etc/security/limits.conf), and keep other load off the machine")



LATENCY_EDGES_MS = (0.0, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)


def latency_histogram(late: np.ndarray) -> dict:
    """Per-period start latency (s after the scheduled start) as counts in ms bins
    ``[0, 0.25), [0.25, 0.5), ... [100, inf)``, with its p50 / p99 / max (ms)."""
    late_ms = np.maximum(np.asarray(late, dtype=float), 0.0) * 1e3
    edges = list(LATENCY_EDGES_MS) + [float("inf")]
    counts = np.histogram(late_ms, bins=edges)[0] if late_ms.size else np.zeros(len(edges) - 1, int)
    labels = [f"{lo:g}-{hi:g}" if np.isfinite(hi) else f">={lo:g}" for lo, hi in zip(edges[:-1], edges[1:])]
    out = {"unit": "ms", "bins": dict(zip(labels, (int(c) for c in counts)))}
    if late_ms.size:
        out.update(p50=float(np.median(late_ms)), p99=float(np.quantile(late_ms, 0.99)), max=float(late_ms.max()))
    return out


def lock_memory() -> bool:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page fault can stall a real-time loop; False if refused."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.mlockall(1 | 2) == 0
    except (OSError, AttributeError):
        return False


def unlock_memory() -> None:
    """munlockall after a real-time run."""
    try:
        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").munlockall()
    except (OSError, AttributeError):
        pass


class StreamLog:
    """The run's trajectory (the signals of Figs. 13-14) streamed to ``log.csv`` while it runs:
    time, [q; qdot], the torque sent (after the safety layer) and the controller's raw torque of
    both arms, the duty counts sent (per mille), the flags byte of each arm's latest SAMPLE
    (``flags_l``; PROTOCOL.md: bit 3 saturated, bit 4 a firmware limit), ``sat_l`` (1: the device
    clipped the last command) and ``limited_l`` (1: the host's safety layer changed the
    controller's torque), and the delays T_l(t), T_r(t) of eq. (9) the delay blocks applied; one row
    per control period.  The control loop only
    appends the row's numbers to a queue; a writer thread formats and writes them every ``every``
    rows (a write to a busy disk can block for tens of milliseconds, which the 100 ms device
    watchdog must never see), so a crash, Ctrl-C or a device fault keeps what was logged up to
    then (at most ``every`` periods are lost on a hard kill)."""

    def __init__(self, path: str, n: int, every: int = 20):
        self.path = path
        self.every = max(1, int(every))
        self._fh = open(path, "w")
        cols = ["t"] + [f"{k}_{s}{j}" for s in ("l", "r") for k in ("q", "v") for j in range(n)]
        cols += [f"tau_{s}{j}" for s in ("l", "r") for j in range(n)]
        cols += [f"tau_cmd_{s}{j}" for s in ("l", "r") for j in range(n)]
        cols += [f"duty_{s}{j}" for s in ("l", "r") for j in range(n)]
        cols += [f"{k}_{s}" for s in ("l", "r") for k in ("flags", "sat", "limited")]
        cols += ["T_l", "T_r"]
        self.columns = cols
        self._fh.write(",".join(cols) + "\n")
        self._fh.flush()
        self.rows = 0
        self._queue: collections.deque = collections.deque()
        self._wake = threading.Event()
        self._closing = False
        self.error: str = ""
        self._thread = threading.Thread(target=self._writer, name="stream-log", daemon=True)
        self._thread.start()

    def write(self, t: float, x_l, x_r, tau_l, tau_r, cmd_l, cmd_r, duty_l=(), duty_r=(), flags=(0, 0),
              delays=(0.0, 0.0)) -> None:
        """Queue one row (no I/O here); wake the writer every ``every`` rows.  ``flags``: each arm's
        latest SAMPLE flags byte."""
        limited = [int(any(abs(a - b) > 1e-12 for a, b in zip(tau, cmd))) for tau, cmd in ((tau_l, cmd_l),
                                                                                          (tau_r, cmd_r))]
        self._queue.append((t, *x_l, *x_r, *tau_l, *tau_r, *cmd_l, *cmd_r, *duty_l, *duty_r,
                            flags[0], (flags[0] >> 3) & 1, limited[0], flags[1], (flags[1] >> 3) & 1, limited[1],
                            *delays))
        self.rows += 1
        if self.rows % self.every == 0:
            self._wake.set()

    def _drain(self) -> None:
        lines = []
        while self._queue:
            lines.append(",".join(f"{float(v):.9g}" for v in self._queue.popleft()))
        if lines:
            self._fh.write("\n".join(lines) + "\n")
            self._fh.flush()

    def _writer(self) -> None:
        try:
            while not self._closing:
                self._wake.wait(0.5)
                self._wake.clear()
                self._drain()
        except (OSError, ValueError) as exc:
            self.error = str(exc)
            log.error("log.csv: %s", exc)

    def close(self) -> None:
        """Write what is queued, flush, fsync and close (idempotent)."""
        if self._fh.closed:
            return
        self._closing = True
        self._wake.set()
        self._thread.join(timeout=10.0)
        self._drain()
        os.fsync(self._fh.fileno())
        self._fh.close()


