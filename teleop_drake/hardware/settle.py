"""The pre-enable check of the safety layer (docs/hardware.md): every arm still and its filter (54)
converged, judged on the device clock (:meth:`teleop_drake.hardware.serial_arm.ArmLink.settle_begin`)."""

from __future__ import annotations

import time


def _error(message: str):
    from .serial_arm import HardwareError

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


