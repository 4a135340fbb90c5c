"""Warnings about data that calibrate but may be wrong: units, conventions, too little data.

Each check returns messages (plain sentences saying what looks wrong and what to do); nothing here changes
the data. The convention check calibrates the alternative readings and says which fits much better; the
file tool refuses such data unless the user accepts the reading as given
(:func:`~gtsam_handeye.files.session.calibrate_files`).

Cost: every check is O(N) in the number of stations N (the convention check calibrates at most
:data:`CONVENTION_STATIONS` stations; the rotation spread is exact, O(N) unless all rotations lie within
:data:`SMALL_ROTATION_DEG` of each other, and then pruned by the triangle inequality).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtsam_handeye.conventions import MM
from gtsam_handeye.geometry.poses import se3_inv, so3_log
from gtsam_handeye.pipeline.calibration import calibrate

#: A translation longer than this [m] is unusual for a robot reading or a camera-to-target distance:
#: the file is probably in millimetres.
SUSPICIOUS_LENGTH_M = 5.0
#: Fewer stations than this calibrate, but poorly (the paper's real experiment used 10).
FEW_STATIONS = 10
#: Largest rotation between stations below this [deg]: the rotation about the optical axis / the
#: hand-eye translation are weakly determined.
SMALL_ROTATION_DEG = 15.0
#: An alternative reading (robot and / or camera poses inverted) is reported when it fits this many times
#: better than the poses as given in RMS theta OR in RMS O_tra.
CONVENTION_FACTOR = 5.0
#: The convention check calibrates every reading on at most this many stations, evenly spread over the
#: file order (all stations when there are no more).
CONVENTION_STATIONS = 200
#: The estimator of the convention check: the paper's (two weighted sigmas, no outlier rejection), the
#: same for every reading. It is fast on data read in a wrong convention, where the default pipeline's
#: model choice and outlier rejection take seconds.
CONVENTION_NOISE = "paper"
#: Rows of rotations compared at once by :func:`largest_rotation_below`.
_BLOCK = 256
#: Slack of the triangle-inequality pruning [rad] (the cosine-based angles are exact to ~1e-8 rad).
_SLACK_RAD = 1e-7


def unit_warnings(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, robot: str, camera: str) -> list[str]:
    """Suspected millimetres given as metres, per input (median translation length over 5 m).

    Args:
        base_T_tcp: (N, 4, 4) robot poses as read [m].
        cam_T_target: (N, 4, 4) camera poses as read [m].
        robot: name of the robot input for the messages (file name).
        camera: name of the camera input for the messages (file name).

    Returns:
        One message per suspicious input.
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
    """Few stations, small rotations between them.

    Args:
        base_T_tcp: (N, 4, 4) robot poses [m].

    Returns:
        The messages (none for a good data set).
    """
    out = []
    n = len(base_T_tcp)
    if n < FEW_STATIONS:
        out.append(f"only {n} stations: the calibration will be imprecise; {FEW_STATIONS} or more are recommended")
    largest = largest_rotation_below(base_T_tcp[:, :3, :3], SMALL_ROTATION_DEG)
    if largest is not None:
        out.append(
            f"the largest rotation between any two stations is {largest:.1f} deg: the calibration is weakly "
            f"determined; tilt the tool by {SMALL_ROTATION_DEG:.0f} deg or more between stations"
        )
    return out


def largest_rotation_below(rotations: np.ndarray, limit_deg: float) -> float | None:
    """The largest rotation angle between any two of ``rotations`` [deg] if it is below ``limit_deg``, else None.

    Exact (the angle of the farthest pair, ``|so3_log(R_i^T R_j)|``), without comparing every pair: the
    angle from the mean rotation bounds every pair's (``d(i, j) <= d(i) + d(j)``), a pair found by two
    sweeps gives a lower bound, and only the pairs that can beat it are compared (blockwise, by the cosine
    ``(tr(R_i^T R_j) - 1) / 2``). A pair at or over the limit ends the search. O(N) when the rotations
    spread over ``limit_deg`` or fill a ball evenly; at worst (all on the shell of a small ball) O(N^2)
    vectorised.

    Args:
        rotations: (N, 3, 3) rotation matrices.
        limit_deg: the limit [deg].

    Returns:
        The largest angle [deg], 0 for fewer than two rotations; None when some pair reaches ``limit_deg``.
    """
    R = np.asarray(rotations, dtype=float)
    n = len(R)
    if n < 2:
        return 0.0 if limit_deg > 0 else None
    limit = float(np.deg2rad(limit_deg))
    flat = R.reshape(n, 9)

    def angles(rows: np.ndarray, to: np.ndarray) -> np.ndarray:
        """Angles [rad] between the rotations ``rows`` (k, 9) and ``to`` (9,) or (9, m)."""
        return np.arccos(np.clip((rows @ to - 1.0) / 2.0, -1.0, 1.0))

    def exact(i: int, j: int) -> float:
        return float(np.linalg.norm(so3_log(R[i].T @ R[j])))

    U, _, Vt = np.linalg.svd(R.mean(axis=0))
    mean = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt  # the chordal mean rotation
    radius = angles(flat, mean.ravel())
    best, pair = -1.0, (0, 1)
    start = int(np.argmax(radius))
    for _ in range(2):  # two sweeps: the farthest from the farthest
        d = angles(flat, flat[start])
        far = int(np.argmax(d))
        if d[far] > best:
            best, pair = float(d[far]), (start, far)
        start = far
    if best >= limit - _SLACK_RAD and exact(*pair) >= limit:
        return None
    order = np.argsort(-radius, kind="stable")
    r_sorted = radius[order]
    for lo in range(0, n, _BLOCK):
        if 2.0 * r_sorted[lo] + _SLACK_RAD < best:
            break  # no pair of the remaining rotations can beat the best (earlier partners were compared)
        rows = order[lo:lo + _BLOCK]
        reach = int(np.searchsorted(-r_sorted, -(best - r_sorted[lo] - _SLACK_RAD), side="right"))
        cols = order[:max(reach, 1)]
        d = angles(flat[rows], flat[cols].T)
        k = int(np.argmax(d))
        if d.flat[k] > best:
            best, pair = float(d.flat[k]), (int(rows[k // d.shape[1]]), int(cols[k % d.shape[1]]))
            if best >= limit - _SLACK_RAD and exact(*pair) >= limit:
                return None
    largest = exact(*pair)
    return None if largest >= limit else float(np.rad2deg(largest))


@dataclass(frozen=True)
class ConventionCheck:
    """The outcome of :func:`check_convention`.

    Attributes:
        fits: RMS ``[theta deg, O_tra mm]`` of each reading tried ("as given", "robot inverted", "camera
            inverted", "both inverted"), None where it could not be calibrated; the payload's
            ``convention_check``.
        better: the readings that fit :data:`CONVENTION_FACTOR` times better than as given, best first.
        message: one sentence naming the better readings (the options to change, relative to the
            user's), their fits and the fit as given; "" when none fits better.
        stations: how many stations were calibrated per reading.
    """

    fits: dict[str, list[float] | None]
    better: tuple[str, ...]
    message: str
    stations: int

    @property
    def suspicious(self) -> bool:
        """True when another reading fits much better."""
        return bool(self.better)


def check_convention(
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    formulation: str,
    setup: str,
    robot_inverse: bool = False,
    camera_inverse: bool = False,
) -> ConventionCheck:
    """Calibrate with the robot and / or camera poses inverted and find a reading that fits much better.

    Every reading is calibrated the same way (:data:`CONVENTION_NOISE`) on the same stations (at most
    :data:`CONVENTION_STATIONS`, evenly spread). A reading is *better* when it fits
    :data:`CONVENTION_FACTOR` times better in RMS theta or in RMS O_tra.

    Inverting the camera poses is the same as swapping eye-in-hand and eye-to-hand, so a better fit there
    means "camera poses inverted, or the other set-up". In AX=ZB, inverting the robot poses fits exactly as
    well as inverting the camera poses, and inverting both fits exactly as well as the data as given (the
    loop is the same with hand-eye and robot-world swapped): a fit can tell that one convention is wrong,
    not which.

    Args:
        base_T_tcp: (N, 4, 4) robot poses as used, i.e. after the user's ``robot_inverse`` [m].
        cam_T_target: (N, 4, 4) camera poses as used, after ``camera_inverse`` [m].
        formulation: as for :func:`~gtsam_handeye.pipeline.calibration.calibrate`.
        setup: as for :func:`~gtsam_handeye.pipeline.calibration.calibrate`.
        robot_inverse: whether the user inverted the robot file (the message says "drop" that option).
        camera_inverse: whether the user inverted the camera file.

    Returns:
        The fits, the better readings and the message.
    """
    n = len(base_T_tcp)
    idx = np.unique(np.linspace(0, n - 1, min(n, CONVENTION_STATIONS)).round().astype(int))
    B, C = np.asarray(base_T_tcp, float)[idx], np.asarray(cam_T_target, float)[idx]

    def fit(robot: np.ndarray, camera: np.ndarray) -> np.ndarray | None:
        try:
            r = calibrate(robot, camera, formulation=formulation, setup=setup, noise=CONVENTION_NOISE)
        except ValueError:
            return None
        return np.sqrt(np.mean(r.residuals**2, axis=0))

    def option(name: str, given: bool) -> str:
        return f"drop `{name}=True`" if given else f"pass `{name}=True`"

    other_setup = "eye_to_hand" if setup == "eye_in_hand" else "eye_in_hand"
    robot_flag, camera_flag = option("robot_inverse", robot_inverse), option("camera_inverse", camera_inverse)
    variants = (  # (key in fits, what the message says, undoes only the user's options, the poses)
        ("robot inverted", f"the robot poses inverted ({robot_flag})", robot_inverse, se3_inv(B), C),
        ("camera inverted", f"the camera poses inverted ({camera_flag}; or the other set-up, "
         f"`setup='{other_setup}'`)", camera_inverse, B, se3_inv(C)),
        ("both inverted", f"both inverted ({robot_flag} and {camera_flag})", robot_inverse and camera_inverse,
         se3_inv(B), se3_inv(C)),
    )
    given = fit(B, C)
    fits: dict[str, list[float] | None] = {"as given": _deg_mm(given)}
    better = []
    for key, label, undo, robot, camera in variants:
        e = fit(robot, camera)
        fits[key] = _deg_mm(e)
        if e is not None and given is not None and _fits_better(e, given):
            better.append((not undo, float(np.sum(e / np.maximum(given, 1e-300))), key, label, e))
    if not better or given is None:
        return ConventionCheck(fits, (), "", len(idx))
    low = min(b[1] for b in better)
    # Undoing the user's own options first, then the best fit; fits alike (1 %) keep the order above.
    better.sort(key=lambda b: (b[0], round(b[1] / low, 2)))
    options = ", or with ".join(f"{b[3]}: RMS {_fmt(b[4])}" for b in better)
    note = (" (these fit alike: the data cannot tell them apart, check how each file was written)"
            if len(better) > 1 else "")
    subset = f" (calibrated on {len(idx)} of {n} stations)" if len(idx) < n else ""
    message = f"the data fit much better with {options}, instead of {_fmt(given)} as given{note}{subset}"
    return ConventionCheck(fits, tuple(b[2] for b in better), message, len(idx))


def _fits_better(e: np.ndarray, given: np.ndarray) -> bool:
    """``CONVENTION_FACTOR`` times better in rotation or in translation."""
    return bool(np.any(e * CONVENTION_FACTOR < given))


def _deg_mm(e: np.ndarray | None) -> list[float] | None:
    """RMS ``(theta rad, O_tra m)`` as ``[deg, mm]``."""
    return None if e is None else [float(np.rad2deg(e[0])), float(e[1] * MM)]


def _fmt(e: np.ndarray) -> str:
    """RMS ``(theta rad, O_tra m)`` as text."""
    return f"{np.rad2deg(e[0]):.3f} deg / {e[1] * MM:.3f} mm"
