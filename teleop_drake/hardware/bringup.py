"""Bring-up tools of one arm (docs/hardware.md, "Bring-up"): ``hardware monitor`` and ``hardware jog``.

* ``monitor --port P``: motors off; prints the live link angles and joint rates of eq. (54) (the
  IMUs, calibrated at rest or from ``--calibration``) and the link counters, every ``--every`` s,
  until Ctrl-C (or ``--duration``).
* ``calibrate --port P --pose Q... [--pose Q...]``: one pose (gyro bias, theta0) or several (also
  the accelerometer bias), self-checked (stillness, the 5 deg pose check, the residual).
* ``name --port P [--set NAME]``: the device's identity (stored in its EEPROM), so that the arms and
  their calibration files cannot be swapped.
* ``jog --port P --joint J --torque T --duration S``: one bounded torque pulse on joint J through
  the safety layer (ramp, tau_max, soft limits; |T| <= tau_max, S <= 2 s, ended early once the
  joint moved 0.5 rad), then motors off.  The joint's measured motion is compared with the arm
  model's prediction with gravity, as wired and with the leads swapped (:mod:`.jog_check`), so
  the check holds at any pose, also where gravity outweighs T: exit 0 "direction OK", exit 3 with
  the numbers when the swapped prediction fits better ("wrong sign") or the two cannot be told
  apart ("no clear motion").

Both open the port with the same checks as ``hardware run`` (one-line error, exit 2) and always
leave the motors disabled (ENABLE(0) on every exit, signals included).
"""

from __future__ import annotations

import dataclasses as dc
import json
import math
import time

import numpy as np

from teleop_drake.signals import Deferred

from .jog_check import JogModel, angle_words, gravity_verdict

EXIT_FAULT = 3
JOG_MAX_S = 2.0
JOG_MIN_MOTION = 0.02      # rad: less than this is "no clear motion"
JOG_MAX_MOTION = 0.5       # rad: the pulse ends once the joint moved this far (either way)


def _link(args, hardware_settings):
    from .files import load_calibration
    from .serial_arm import ArmLink, HardwareError

    settings = hardware_settings(args)
    cal = None
    if getattr(args, "calibration", None):
        try:
            cal = load_calibration(args.calibration, settings.n_links, args.name)[0]
        except ValueError as exc:
            raise HardwareError(str(exc)) from None
    return ArmLink(args.port, args.name, settings, cal), settings, cal


def _arm_config(args):
    """The arm of ``--scenario`` / ``--config`` (default scenario2's, the Table I arm)."""
    from teleop_drake.config import load_config

    return load_config(getattr(args, "config", None) or getattr(args, "scenario", None) or "scenario2").arm


def _start(link, args, cal, echo=print) -> None:
    link.open()
    if cal is None:
        echo(f"calibrating {link.url} at rest at pose {args.pose} (motors off)")
    link.start(pose_q=args.pose, calibrate=cal is None)


def monitor(args, hardware_settings, error, echo=print) -> int:
    """``hardware monitor``: live angles, rates and link counters, motors off (see the module doc)."""
    from teleop_drake.errors import ConfigError

    from .serial_arm import HardwareError

    for name in ("duration", "every"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(f"--{name}", f"must be a positive number, got {value!r}")
    try:
        link, settings, cal = _link(args, hardware_settings)
        _start(link, args, cal, echo)
    except (HardwareError, OSError, ValueError, TypeError) as exc:
        return error(str(exc))
    n = link.n
    echo("t [s]  " + "  ".join(f"q{j + 1} [deg]" for j in range(n)) + "  "
         + "  ".join(f"v{j + 1} [deg/s]" for j in range(n)) + "  samples lost bad flags")
    start = time.perf_counter()
    lines = 0
    try:
        with Deferred(escalate=False) as stop:
            next_print = start
            while not stop.requested and (args.duration is None or time.perf_counter() - start < args.duration):
                link.poll()
                link.check()
                now = time.perf_counter()
                if now >= next_print:
                    next_print += args.every
                    x = link.state()
                    flags = link.statuses[-1].name if link.statuses else "-"
                    echo(f"{now - start:6.2f} " + " ".join(f"{math.degrees(v):8.2f}" for v in x[:n]) + " "
                         + " ".join(f"{math.degrees(v):9.2f}" for v in x[n:])
                         + f"  {link.samples} {link.dropped} {link.decoder.errors} {flags}")
                    lines += 1
                time.sleep(0.002)
    except HardwareError as exc:
        return error(str(exc))
    finally:
        link.close()
    echo("monitor: " + json.dumps({k: v for k, v in link.stats().items() if k != "statuses"}))
    return 0


def jog(args, hardware_settings, error, echo=print) -> int:
    """``hardware jog``: one bounded torque pulse, direction checked from the IMUs (module doc)."""
    from teleop_drake.errors import ConfigError

    from .serial_arm import HardwareError, HardwareFault

    for name in ("torque", "duration"):
        if not math.isfinite(getattr(args, name)):
            raise ConfigError(f"--{name}", f"must be a finite number, got {getattr(args, name)!r}")
    if not 0 < args.duration <= JOG_MAX_S:
        raise ConfigError("--duration", f"must lie in (0, {JOG_MAX_S:g}] s, got {args.duration!r}")
    try:
        link, settings, cal = _link(args, hardware_settings)
    except (HardwareError, OSError, ValueError, TypeError) as exc:
        return error(str(exc))
    if not 1 <= args.joint <= link.n:
        raise ConfigError("--joint", f"must lie in 1..{link.n}, got {args.joint}")
    j = args.joint - 1
    tau_max = settings.motor.joint_tau_max(link.n)[j]
    if args.torque == 0 or abs(args.torque) > tau_max:
        raise ConfigError("--torque", f"must be nonzero with |T| <= tau_max = {tau_max:g} N m (joint {args.joint}), "
                                      f"got {args.torque!r}")
    period = settings.period
    model = JogModel(_arm_config(args))      # no braking curve: a pulse is bounded (<= T, <= 2 s, <= 0.5 rad)
    if model.n != link.n:
        raise ConfigError("--config", f"the arm model has {model.n} joints, the hardware {link.n} (hardware.n_links)")
    try:
        _start(link, args, cal, echo)
        link.wait_until_settled()
    except HardwareError as exc:
        link.close()
        return error(str(exc))
    tau = np.zeros(link.n)
    tau[j] = args.torque
    trace = []
    try:
        with Deferred(on_request=link.disable, escalate=False) as stop:
            echo(f"jog: joint {args.joint}, {args.torque:+g} N m for {args.duration:g} s "
                 f"(ramp {settings.safety.ramp_s:g} s) from {angle_words(link.state()[:link.n])}; Ctrl-C stops")
            link.enable()
            link.command_zero()
            t0 = link.device_time_us
            k = 0
            moved = 0.0
            while not stop.requested and k * period < args.duration and abs(moved) < JOG_MAX_MOTION:
                # periods on the device's clock (its SAMPLE t_us): the pulse lasts its duration for the
                # arm even if the device runs behind the wall clock (an emulated one on a loaded machine)
                while (link.device_time_us - t0) % 2**32 < k * period * 1e6:
                    link.poll()
                    link.check()
                    time.sleep(0.0005)
                link.poll()
                link.check()
                x = link.state().copy()
                _, sent = link.command(tau, k * period)
                trace.append((x[:link.n], x[link.n:], np.array(sent, dtype=float), moved))
                moved += float(x[link.n + j]) * period     # the joint's rate integrated: no angle wrap
                k += 1
            link.poll()
            x = link.state().copy()
            trace.append((x[:link.n], x[link.n:], np.zeros(link.n), moved + float(x[link.n + j]) * period))
    except HardwareFault as exc:
        link.close()
        return error(str(exc))
    finally:
        link.close()
    ok, message = gravity_verdict(model, j, args.torque, trace, period, JOG_MIN_MOTION)
    sent_max = max((abs(entry[2][j]) for entry in trace), default=0.0)
    echo(message + f" (max |tau| sent {sent_max:.3f} N m; firmware max duty "
         + (f"{link.device_max_duty / 1000:.3f}" if link.device_max_duty is not None else "not reported") + ")")
    if stop.requested:
        echo("jog: interrupted: motors disabled")
        return 130
    return 0 if ok else EXIT_FAULT


def calibrate(args, hardware_settings, error, echo=print) -> int:
    """``hardware calibrate``: one pose (gyro bias, theta0) or several (theta0 and accelerometer bias,
    :func:`~teleop_drake.hardware.estimation.calibrate_poses`); refused when the arm moves, or when
    the measured gravity direction disagrees with a stated pose by more than 5 deg (``--force``:
    warn and keep it); the residual is printed and saved."""
    import sys

    from .estimation import CalibrationError, calibrate_poses, calibrate_static, check_pose
    from .serial_arm import ArmLink, HardwareError

    try:
        settings = hardware_settings(args)
    except HardwareError as exc:
        return error(str(exc))
    if args.duration is not None:
        settings.calibration_time = args.duration
    poses = args.pose or [[-1.5707963267948966, 0.0]]
    link = ArmLink(args.port, args.name, settings)
    samples = []
    try:
        link.open()
        link.wait_for_samples(1, settings.startup_timeout)
        device = link.identify()
        if device:
            echo(f"{args.port}: device {device!r}")
        for k, pose in enumerate(poses):
            if k:
                echo(f"move the arm to pose {k + 1} of {len(poses)}: {pose}, let go, and press Enter")
                input()
            echo(f"calibrating {args.port}: keep the arm still at pose {pose} for {settings.calibration_time:g} s")
            samples.append(link.collect_at_rest())
        if len(poses) == 1:
            cal = calibrate_static(samples[0], poses[0], mount_sign=settings.mount_sign)
        else:
            cal = calibrate_poses(samples, poses, mount_sign=settings.mount_sign)
    except CalibrationError as exc:
        return error(f"calibration failed: {exc}")
    except (HardwareError, EOFError) as exc:
        return error(str(exc) or "no answer on stdin")
    finally:
        link.close()
    complaint = check_pose(cal.theta0)
    if complaint and not args.force:
        return error(f"--pose: calibration refused: {complaint} (--force keeps it)")
    if complaint:
        print(f"teleop-drake: warning: {complaint}", file=sys.stderr)
    data = dc.asdict(cal)
    if device:
        data["device"] = device        # hardware run checks it against the device on the port
    echo(json.dumps(data, indent=2))
    echo("residual: " + json.dumps(cal.residual))
    if args.out:
        from teleop_drake.outputs import write_text

        write_text(args.out, json.dumps(data, indent=2) + "\n")
        echo(f"wrote {args.out}")
    return 0


def name(args, hardware_settings, error, echo=print) -> int:
    """``hardware name --port P [--set NAME]``: the device's identity (IDENTITY), or store NAME in its
    EEPROM first (motors off); hardware/PROTOCOL.md.  Exit 2 if the device does not answer."""
    from teleop_drake.errors import ConfigError

    from .serial_arm import ArmLink, HardwareError

    if args.set is not None and not (0 < len(args.set) <= 16 and args.set.isascii() and args.set.isprintable()):
        raise ConfigError("--set", f"a device name is 1-16 printable ASCII characters, got {args.set!r}")
    try:
        settings = hardware_settings(args)
        link = ArmLink(args.port, "arm", settings)
        link.open()
        try:
            link.wait_for_samples(1, settings.startup_timeout)
            got = link.identify(name=args.set)
        finally:
            link.close()
    except HardwareError as exc:
        return error(str(exc))
    if got is None:
        return error(f"{args.port}: the device does not answer IDENTIFY: firmware without identity? "
                     "flash hardware/firmware (make -C hardware/firmware flash)")
    n = link.identity.n
    echo(f"{args.port}: device {got!r} ({n} joints)" + (" -- stored in its EEPROM" if args.set else "")
         + ("" if got else "; unnamed: give it a name with --set"))
    return 0


def register_bringup(sub, hardware_settings, error) -> None:
    """Add ``monitor``, ``jog`` and ``name`` to the ``hardware`` subparsers."""


    def common(p):
        p.add_argument("--port", required=True)
        p.add_argument("--name", default="arm")
        p.add_argument("--baud", type=int, default=None)
        p.add_argument("--hardware-config", help="YAML file with HardwareConfig fields")
        p.add_argument("--calibration", help="calibration JSON from 'hardware calibrate' (else calibrate at rest)")
        p.add_argument("--pose", type=float, nargs="+", default=[-1.5707963267948966, 0.0],
                       help="joint pose at rest for the start-up calibration (default: hanging, -pi/2 0)")

    mon = sub.add_parser("monitor", help="live IMU angles, rates and link counters of one arm (motors off)")
    common(mon)
    mon.add_argument("--duration", type=float, default=None, help="stop after S seconds (default: Ctrl-C)")
    mon.add_argument("--every", type=float, default=0.2, help="print every S seconds (default 0.2)")
    mon.set_defaults(func=lambda args: monitor(args, hardware_settings, error))

    jg = sub.add_parser("jog", help="one bounded torque pulse on a joint; checks its direction from the IMUs")
    common(jg)
    jg.add_argument("--joint", type=int, required=True, help="joint number, 1 = base")
    jg.add_argument("--torque", type=float, required=True, help="N m, |T| <= tau_max (through the 0.5 s ramp)")
    jg.add_argument("--duration", type=float, default=1.0, help=f"seconds, at most {JOG_MAX_S:g} (default 1)")
    source = jg.add_mutually_exclusive_group()
    source.add_argument("--scenario", default=None, help="the arm model of this scenario for the gravity-aware "
                                                         "direction check (default scenario2: Table I's arm)")
    source.add_argument("--config", help="a scenario YAML file whose arm model to use")
    jg.set_defaults(func=lambda args: jog(args, hardware_settings, error))

    nm = sub.add_parser("name", help="show the device's name (identity), or store one in its EEPROM")
    nm.add_argument("--port", required=True)
    nm.add_argument("--set", default=None, help="store this name (1-16 ASCII characters) in the device's EEPROM")
    nm.add_argument("--baud", type=int, default=None)
    nm.add_argument("--hardware-config", help="YAML file with HardwareConfig fields")
    nm.set_defaults(func=lambda args: name(args, hardware_settings, error))
