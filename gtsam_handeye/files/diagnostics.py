"""Warnings about data that calibrate but may be wrong: units, conventions, too little data.

Each check returns a list of messages (plain sentences saying what looks wrong and what to do); nothing
here changes the data. The convention check calibrates the alternatives and says which fits.
"""

from __future__ import annotations

import numpy as np

from ..calibration import calibrate
from ..conventions import MM
from ..poses import se3_inv, so3_log

#: A translation longer than this [m] is unusual for a robot reading or a camera-to-target distance:
#: the file is probably in millimetres.
SUSPICIOUS_LENGTH_M = 5.0
#: Fewer stations than this calibrate, but poorly (the paper's real experiment used 10).
FEW_STATIONS = 10
#: Largest rotation between stations below this [deg]: the rotation about the optical axis / the
#: hand-eye translation are weakly determined.
SMALL_ROTATION_DEG = 15.0
#: An alternative convention must fit this many times better (RMS theta and RMS O_tra) to be reported.
CONVENTION_FACTOR = 3.0


def unit_warnings(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, robot: str, camera: str) -> list[str]:
    """Suspected millimetres given as metres, per input (median translation length over 5 m).

    Args:
        base_T_tcp: (N, 4, 4) robot poses as read [m].
        cam_T_target: (N, 4, 4) camera poses as read [m].
        robot, camera: names of the inputs for the messages (file names).
    """
    out = []
    for T, name in ((base_T_tcp, robot), (cam_T_target, camera)):
        median = float(np.median(np.linalg.norm(T[:, :3, 3], axis=1)))
        if median > SUSPICIOUS_LENGTH_M:
            out.append(
                f"{name}: median translation {median:.1f} m is implausibly long: are the values in millimetres? "
                "If so pass `units='mm'` (both files must use the same unit)"
            )
    return out


def data_warnings(base_T_tcp: np.ndarray) -> list[str]:
    """Few stations, small rotations between them."""
    out = []
    n = len(base_T_tcp)
    if n < FEW_STATIONS:
        out.append(f"only {n} stations: the calibration will be imprecise; {FEW_STATIONS} or more are recommended")
    R = base_T_tcp[:, :3, :3]
    largest = max(float(np.rad2deg(np.linalg.norm(so3_log(R[i].T @ R[j])))) for i in range(n) for j in range(i + 1, n))
    if largest < SMALL_ROTATION_DEG:
        out.append(
            f"the largest rotation between any two stations is {largest:.1f} deg: the calibration is weakly "
            f"determined; tilt the tool by {SMALL_ROTATION_DEG:.0f} deg or more between stations"
        )
    return out


def convention_warnings(
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    formulation: str,
    setup: str,
    rms: tuple[float, float] | None = None,
) -> tuple[list[str], dict]:
    """Calibrate with the robot and / or camera poses inverted and report a convention that fits better.

    Inverting the camera poses is the same as swapping eye-in-hand and eye-to-hand, so a better fit there
    means "camera poses inverted, or the other setup". In AX=ZB, inverting the robot poses fits exactly as
    well as inverting the camera poses, and inverting both fits exactly as well as the data as given (the
    loop is the same with hand-eye and robot-world swapped): a fit can tell that one convention is wrong,
    not which.

    Args:
        base_T_tcp, cam_T_target: (N, 4, 4) the poses as given [m].
        formulation, setup: as for :func:`calibrate`.
        rms: RMS ``(theta rad, O_tra m)`` of the given convention's calibration, if already known.

    Returns:
        ``(warnings, fits)``: ``fits`` maps each convention tried ("as given", "robot inverted", "camera
        inverted", "both inverted") to its RMS ``[theta deg, O_tra mm]`` (or None where it could not be
        calibrated).
    """

    def fit(B: np.ndarray, C: np.ndarray) -> np.ndarray | None:
        try:
            r = calibrate(B, C, formulation=formulation, setup=setup)
        except ValueError:
            return None
        return np.sqrt(np.mean(r.residuals**2, axis=0))

    given = np.asarray(rms) if rms is not None else fit(base_T_tcp, cam_T_target)
    other_setup = "eye_to_hand" if setup == "eye_in_hand" else "eye_in_hand"
    variants = (  # (key in fits, what the message says, the poses)
        ("robot inverted", "robot poses inverted (the file holds tcp_T_base: `robot_inverse=True`)",
         se3_inv(base_T_tcp), cam_T_target),
        ("camera inverted", "camera poses inverted (the file holds target_T_cam: `camera_inverse=True`) or the "
         f"other set-up (`setup='{other_setup}'`)", base_T_tcp, se3_inv(cam_T_target)),
        ("both inverted", "both inverted (`robot_inverse=True`, `camera_inverse=True`)",
         se3_inv(base_T_tcp), se3_inv(cam_T_target)),
    )
    fits: dict = {"as given": None if given is None else [float(np.rad2deg(given[0])), float(given[1] * MM)]}
    better = []
    for key, label, B, C in variants:
        e = fit(B, C)
        fits[key] = None if e is None else [float(np.rad2deg(e[0])), float(e[1] * MM)]
        if e is not None and given is not None and np.all(e * CONVENTION_FACTOR < given):
            better.append((label, e))
    if not better or given is None:
        return [], fits
    e = min((b[1] for b in better), key=lambda v: v[1])
    options = ", or with the ".join(b[0] for b in better)
    note = (" (these fit equally: the data cannot tell them apart, check how each file was written)"
            if len(better) > 1 else "")
    return [
        f"the data fit much better with the {options}: RMS {np.rad2deg(e[0]):.3f} deg / {e[1] * MM:.3f} mm instead of "
        f"{np.rad2deg(given[0]):.3f} deg / {given[1] * MM:.3f} mm as given{note}"
    ], fits
