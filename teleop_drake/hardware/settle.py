"""The pre-enable check of the safety layer (docs/hardware.md): every arm still and its filter (54)
converged, judged on the device clock (:meth:`teleop_drake.hardware.serial_arm.ArmLink.settle_begin`)."""

from __future__ import annotations

import time

from .estimation import wrap_angle


def _error(message: str):
    from .startup import HardwareError

    return HardwareError(message)


def wait_until_settled(links) -> None:
    """:meth:`ArmLink.wait_until_settled` for several arms at once (their checks run in parallel)."""
    for link in links:
        link.settle_begin()
    start = time.perf_counter()
    first = {id(link): None for link in links}
    try:
        while not all(link.settled() for link in links):
            for link in links:
                link.poll()
                if link.fault is not None:
                    raise _error(f"{link.name} arm on {link.url}: {link.fault}")
                if first[id(link)] is None:
                    first[id(link)] = link.device_time_us
            for link in links:
                timeout = link.settings.safety.settle_timeout
                t0, t = first[id(link)], link.device_time_us
                # settle_timeout of device time; the wall clock only guards against a silent device
                late = (t0 is not None and t is not None and (t - t0) % 2**32 > timeout * 1e6) \
                    or time.perf_counter() - start > link.settings.startup_timeout + 10 * timeout
                if not link.settled() and late:
                    raise link.settle_error()
            time.sleep(0.002)
    finally:
        for link in links:
            link._settling = False          # the numbers stay readable in settle_report()


class SettleCheck:
    """The stillness / convergence check of an :class:`~teleop_drake.hardware.serial_arm.ArmLink`
    (its ``estimator``, ``settings``, ``name``, ``url``; fed by its samples)."""

    def _settle_sample(self, t_us: int) -> None:
        """One sample of the stillness / convergence check (see :meth:`wait_until_settled`)."""
        est, st, cfg = self.estimator, self._settle, self.settings.safety
        rate = max(abs(float(w)) for w in est.omega)
        gap = max(abs(float(wrap_angle(a - b))) for a, b in zip(est.theta, est.theta_a))
        st["rate"], st["gap"] = max(st["rate"], rate), max(st["gap"], gap)
        if rate <= cfg.settle_rate and gap <= cfg.settle_angle:
            if st["since"] is None:
                st["since"] = t_us
            elif (t_us - st["since"]) % 2**32 >= cfg.settle_window * 1e6:
                st["done"] = True
        else:
            st["since"] = None
            st["bad_rate"], st["bad_gap"] = max(st["bad_rate"], rate), max(st["bad_gap"], gap)

    def settle_begin(self) -> None:
        """Start the stillness / convergence check on the samples that follow."""
        self._settle = {"since": None, "done": False, "rate": 0.0, "gap": 0.0, "bad_rate": 0.0, "bad_gap": 0.0}
        self._settling = True

    def settled(self) -> bool:
        """True once the check begun by :meth:`settle_begin` passed."""
        return self._settle is not None and self._settle["done"]

    def settle_report(self) -> dict:
        """The check's numbers: largest link rate (rad/s) and filter-accelerometer gap (rad) seen,
        and those of the samples that broke a still streak."""
        st = self._settle or {}
        return {k: st.get(k) for k in ("done", "rate", "gap", "bad_rate", "bad_gap")}

    def settle_error(self) -> RuntimeError:
        """The one-line error of a check that did not pass in time."""
        st, cfg = self._settle or {}, self.settings.safety
        return _error(
            f"{self.name} arm on {self.url}: not settled within {cfg.settle_timeout:g} s (need "
            f"{cfg.settle_window:g} s with every link rate <= {cfg.settle_rate:g} rad/s and the filter within "
            f"{cfg.settle_angle:g} rad of the accelerometer; worst seen {st.get('bad_rate', 0):.3f} rad/s, "
            f"{st.get('bad_gap', 0):.3f} rad): keep the arm still; motors not enabled")

    def wait_until_settled(self) -> dict:
        """Before an enable: poll until the arm has been still and the filter (54) converged for
        ``safety.settle_window`` (every link's rate <= ``settle_rate``, filtered angle within
        ``settle_angle`` of the accelerometer angle), else :class:`HardwareError` after
        ``settle_timeout``.  Returns :meth:`settle_report`."""
        wait_until_settled([self])
        return self.settle_report()
