"""The checks of ``hardware run`` before any arm is enabled (docs/hardware.md, "Bring-up"):
the calibration files (every field, and a calibration kept with ``calibrate --force``), and the
measured start pose against the scenario's ``initial.q_l`` / ``q_r``."""

import numpy as np

from .serial_arm import HardwareError

DRY_RUN_WARNING = ("dry run: zero torque: hold both arms at their start poses until it ends (released, a "
                   "gravity-loaded arm falls, and the firmware's soft limits cut in)")
DRY_RUN_MOVED = 0.1      # rad: an arm that moved more than this from its start pose in a dry run was not held


def check_start_pose(links, poses, tolerance: float) -> None:
    """HardwareError (one line, before any enable) unless every arm's measured joint angles lie within
    ``tolerance`` rad of the scenario's start pose (``initial.q_l`` / ``q_r``) the controllers
    start from: an arm elsewhere, or a calibration that reads it elsewhere, would be driven there
    at full torque."""
    for side, link in links.items():
        q = np.asarray(link.state()[:link.n], dtype=float)
        off = np.abs(q - np.asarray(poses[side], dtype=float))
        if not np.all(off <= tolerance):
            field = "initial.q_l" if side == "local" else "initial.q_r"
            raise HardwareError(
                f"{side} arm on {link.url}: not at the start pose: measured {np.round(q, 3).tolist()} rad, "
                f"{field} = {np.round(poses[side], 3).tolist()} (off by {off.max():.3f} rad > "
                f"safety.start_tolerance {tolerance:g}); hold it there, or check its calibration")



def load_calibrations(local: str | None, remote: str | None, n_links: int = 2, force: bool = False,
                      warn=None) -> dict:
    """{side: Calibration} from the JSON files written by ``hardware calibrate``, every field checked
    against an arm of ``n_links`` links (one line naming the file and the field:
    :func:`~teleop_drake.hardware.files.load_calibration`).  A calibration kept with ``calibrate
    --force`` whose recorded pose disagreement exceeds 5 deg is refused unless ``force`` (then
    ``warn`` gets the numbers)."""
    from .files import forced_disagreement, load_calibration

    out = {}
    for side, path in (("local", local), ("remote", remote)):
        if path:
            try:
                cal, device = load_calibration(path, n_links, side)
            except ValueError as exc:
                raise HardwareError(str(exc)) from None
            bad = forced_disagreement(cal)
            if bad and not force:
                raise HardwareError(f"{side} calibration file {path}: residual.pose_disagreement_deg: its gravity "
                                    f"direction disagreed with the stated pose by more than 5 deg ({bad}; kept with "
                                    "calibrate --force): recalibrate at the right pose, or give --force to use it")
            if bad and warn is not None:
                warn(f"{side} calibration file {path}: used although its pose disagreement is {bad} (--force)")
            cal.device = device
            out[side] = cal
    return out


def check_identity(links, calibrations: dict, expected: dict) -> dict:
    """{side: the name its device reports} (IDENTITY; None for a device without identity), checked
    before any enable: against the ``device`` recorded in that side's calibration file, and against
    ``expected`` ({side: name}, ``hardware.local_name`` / ``remote_name``; '' = any).  HardwareError
    (one line) on a mismatch, naming the ports: after a replug /dev/ttyACM0 and 1 can trade places."""
    names = {side: link.identify() for side, link in links.items()}
    for side, link in links.items():
        got = names[side]
        other = next((s for s in names if s != side), None)
        want = expected.get(side) or ""
        if want and got != want:
            swapped = other is not None and names.get(other) == want
            raise HardwareError(
                f"{side} arm on {link.url}: the device is {got!r}, hardware.{side}_name is {want!r}"
                + (f" (it is on the {other} port: ports swapped? give /dev/serial/by-id/... paths, docs/hardware.md)"
                   if swapped else "") + "; name it with hardware name --set")
        cal = calibrations.get(side)
        recorded = getattr(cal, "device", None)
        if recorded and got is not None and got != recorded:
            raise HardwareError(f"{side} arm on {link.url}: the device is {got!r}, its calibration file was made on "
                                f"{recorded!r}: swapped ports or the other arm's calibration")
    return names
