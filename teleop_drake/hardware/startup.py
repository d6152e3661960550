"""The blocking start-up steps of an arm link (docs/hardware.md, "Bring-up"): wait for samples,
collect them at rest, calibrate (eq. (54)'s inputs), ask the device who it is (IDENTIFY / NAME,
hardware/PROTOCOL.md) -- a mixin of :class:`~teleop_drake.hardware.serial_arm.ArmLink` -- and the
errors of the hardware path."""

import time

import numpy as np

from . import protocol as p
from .estimation import Calibration, CalibrationError, calibrate_static, check_pose


class HardwareError(RuntimeError):
    """The hardware path cannot start or continue; the message is one line naming the port."""


class HardwareFault(HardwareError):
    """A fault during a run (sample timeout, device reset, device watchdog); motors were disabled."""


class Startup:
    """ArmLink's start-up helpers (it provides poll, disable, send, samples, decoder, settings, ...)."""

    def wait_for_samples(self, count: int, timeout: float) -> None:
        """Block until ``count`` more samples arrived, else :class:`HardwareError`."""
        start, target = time.perf_counter(), self.samples + count
        while self.samples < target:
            self.poll()
            if self.device_imus is not None:
                raise HardwareError(f"{self.name} arm: joint-count mismatch: the device on {self.url} reports "
                                    f"{self.device_imus} IMUs (joints), the arm has {self.n}")
            if time.perf_counter() - start > timeout:
                raise HardwareError(f"{self.name} arm: no data from {self.url} within {timeout:g} s "
                                    f"({self.samples} samples, {self.decoder.errors} bad frames): "
                                    "is the device running, on this port, at the right baud rate?")
            time.sleep(0.002)

    def collect_at_rest(self, duration: float | None = None) -> np.ndarray:
        """Raw IMU counts (samples, links, 3) over ``duration`` s of device time, motors disabled."""
        duration = self.settings.calibration_time if duration is None else duration
        self.disable()
        self.wait_for_samples(1, self.settings.startup_timeout)
        self._collect = []
        self._collect_t = []
        try:
            # `duration` of device time (the samples' clock), so a slow device gives as many samples;
            # the wall clock only guards against a device that stops sending
            guard = time.perf_counter() + self.settings.startup_timeout + 10 * duration
            while not (self._collect_t and (self._collect_t[-1] - self._collect_t[0]) % 2**32 >= duration * 1e6):
                self.poll()
                if time.perf_counter() > guard:
                    break
                time.sleep(0.002)
            return np.asarray(self._collect, dtype=float)
        finally:
            self._collect = None
            self._collect_t = None

    def calibrate(self, pose_q, duration: float | None = None, refuse_pose: bool = True) -> Calibration:
        """Startup calibration (eq. (54)'s inputs): gyro bias and accelerometer offsets with the arm at
        rest in the known joint pose ``pose_q``, motors disabled.  Refused (:class:`HardwareError`,
        with the numbers) when the arm moved or, with ``refuse_pose``, when the measured gravity
        direction disagrees with the pose by more than 5 deg (:func:`~.estimation.check_pose`); else
        installs and returns it (``residual`` holds the fit's numbers)."""
        samples = self.collect_at_rest(duration)
        try:
            cal = calibrate_static(samples, pose_q, mount_sign=self.settings.mount_sign)
        except CalibrationError as exc:
            raise HardwareError(f"{self.name} arm on {self.url}: calibration failed: {exc}") from None
        complaint = check_pose(cal.theta0)
        if complaint and refuse_pose:
            raise HardwareError(f"{self.name} arm on {self.url}: calibration refused at pose "
                                f"{np.round(pose_q, 4).tolist()}: {complaint}")
        self.estimator.calibration = cal
        self.estimator.reset()
        return cal

    def start(self, pose_q=None, calibrate: bool = True) -> None:
        """Open, wait for samples, calibrate at ``pose_q`` (if asked), prime the filter."""
        self.open()
        self.disable()
        self.wait_for_samples(1, self.settings.startup_timeout)
        if calibrate:
            if pose_q is None:
                raise ValueError("calibration needs the arm's rest pose")
            self.calibrate(pose_q)
        self.wait_for_samples(20, self.settings.startup_timeout)
        self.send_limits()

    def identify(self, timeout: float = 0.5, name: str | None = None) -> str | None:
        """IDENTIFY (or NAME ``name``, stored by the device while disabled): the name the device
        answers with its IDENTITY ('' if never named), or None if it does not answer within
        ``timeout`` s (a firmware without identity)."""
        self.identity = None
        self.send(p.Identify() if name is None else p.Name(name))
        end = time.perf_counter() + timeout
        while self.identity is None and time.perf_counter() < end:
            self.poll()
            time.sleep(0.002)
        return None if self.identity is None else self.identity.name
