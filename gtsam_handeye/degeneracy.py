"""Whether the data determine the calibration: robot, camera and motion rotations about more than one axis.

With every rotation about one axis, the hand-eye translation along that axis (and the rotation about it)
is not determined by the data, whatever the solver. The checks here refuse such data with a
``ValueError`` that says what to add (stations tilted about another axis, pairs between them) and warn
when the spread is small (:data:`ONE_AXIS_WARN_RAD`); repeated poses, a camera pose repeated while the
robot moves and robot and camera poses paired wrongly are named as such. Their input is checked
already (:mod:`gtsam_handeye.validation`).
"""

from __future__ import annotations

import numpy as np

from gtsam_handeye.geometry.poses import so3_log_stack

#: The calibration counts as undetermined when the tcp's rotations, relative to the first station,
#: have an RMS component off their dominant axis below this [rad] (0.5 deg).
ONE_AXIS_ERROR_RAD = np.deg2rad(0.5)
#: AX=XB motions count as spread, below :data:`ONE_AXIS_ERROR_RAD`, when their RMS off-axis rotation is at
#: least this share of their RMS rotation (noise about one axis gives a few percent; spread axes ~0.5).
MOTION_SPREAD_SHARE = 0.3
#: Below this RMS off-axis rotation [rad] (5 deg) the calibration is weakly determined: a warning.
ONE_AXIS_WARN_RAD = np.deg2rad(5.0)
#: Rotations closer than this [rad] count as the same rotation when counting distinct ones.
_SAME_ROTATION_RAD = 1e-6


def _off_axis(w: np.ndarray) -> tuple[float, np.ndarray]:
    """RMS of the rotation vectors ``w`` (m, 3) off their dominant axis, and that axis."""
    if len(w) == 0:
        return 0.0, np.array([0.0, 0.0, 1.0])
    _, s, Vt = np.linalg.svd(w, full_matrices=False)
    return float(np.sqrt(np.sum(s[1:] ** 2) / len(w))), Vt[0]


def rotation_spread(base_T_tcp: np.ndarray) -> tuple[float, np.ndarray]:
    """How far the tcp's rotations leave a single axis.

    Args:
        base_T_tcp: (N, 4, 4) robot poses.

    Returns:
        ``(off_axis_rms [rad], dominant_axis (3,))``: the RMS of the rotation vectors of
        ``R_0^T R_i`` (tcp frame) off their dominant axis, and that axis.
    """
    R = base_T_tcp[:, :3, :3]
    return _off_axis(so3_log_stack(R[0].T @ R[1:]))


def _distinct(T: np.ndarray) -> tuple[int, int]:
    """How many distinct rotations and distinct poses the stack (N, 4, 4) holds."""
    w = so3_log_stack(T[0, :3, :3].T @ T[:, :3, :3])
    rotations = len(np.unique(np.round(w / _SAME_ROTATION_RAD), axis=0))
    poses = len(np.unique(np.round(np.concatenate((w, T[:, :3, 3]), axis=1) / _SAME_ROTATION_RAD), axis=0))
    return rotations, poses


def _axis(a: np.ndarray) -> str:
    return f"[{a[0]:.2f}, {a[1]:.2f}, {a[2]:.2f}]"


def check_rotations_determine(base_T_tcp: np.ndarray, spread: tuple[float, np.ndarray] | None = None) -> list[str]:
    """Raise ValueError when the robot's rotations are all about one axis; return warnings otherwise.

    With every rotation about one axis, the hand-eye translation along that axis (and the rotation about
    it) is not determined by the data, whatever the solver. ``spread``: :func:`rotation_spread` of
    ``base_T_tcp`` if the caller has it.
    """
    off, axis = rotation_spread(base_T_tcp) if spread is None else spread
    hint = (f"add stations that tilt the tool about an axis perpendicular to tcp axis {_axis(axis)} "
            "(by 20 degrees or more)")
    if off < ONE_AXIS_ERROR_RAD:
        rotations, poses = _distinct(base_T_tcp)
        if poses == 1:
            raise ValueError(f"base_T_tcp: all {len(base_T_tcp)} robot poses are the same pose: the calibration is "
                             "not determined; give the robot's reading at each station (the robot must move "
                             "between stations, rotating about different axes)")
        few = f"; only {rotations} distinct rotations among {len(base_T_tcp)} stations" if rotations < 3 else ""
        raise ValueError(
            f"the robot's rotations are all about one axis (RMS {np.rad2deg(off):.3f} deg off it{few}): the "
            f"calibration is not determined; {hint}"
        )
    if off < ONE_AXIS_WARN_RAD:
        return [
            f"the robot's rotations are nearly all about one axis (RMS {np.rad2deg(off):.2f} deg off it): "
            f"the calibration is weakly determined; {hint}"
        ]
    return []


def check_camera_rotations_determine(cam_T_target: np.ndarray, base_T_tcp: np.ndarray,
                                     robot_off: float | None = None) -> list[str]:
    """Raise ValueError when the camera's rotations do not determine the calibration; return warnings.

    The camera's relative rotations are the robot's conjugated by the hand-eye rotation, so with data that
    fit together they spread exactly as the robot's (:func:`check_rotations_determine`). Camera rotations
    all about one axis while the robot's are not (e.g. one camera pose repeated, a stuck detection, or
    robot and camera poses paired wrongly) leave the calibration undetermined: gtsam would stop on an
    "indeterminate linear system".

    Args:
        cam_T_target: (N, 4, 4) the camera's poses of the target.
        base_T_tcp: (N, 4, 4) the robot's poses, already checked by :func:`check_rotations_determine`.
        robot_off: their off-axis RMS (:func:`rotation_spread`) if the caller has it [rad].
    """
    R = cam_T_target[:, :3, :3]
    off, axis = _off_axis(so3_log_stack(R[0] @ np.swapaxes(R[1:], 1, 2)))  # camera frame
    if robot_off is None:
        robot_off = rotation_spread(base_T_tcp)[0]
    pairing = ("the camera poses do not follow the robot's: check that cam_T_target[i] is the camera's pose of "
               "the target at station i (not one pose repeated, not paired with another station's robot pose)")
    n = len(cam_T_target)
    if off < ONE_AXIS_ERROR_RAD:
        rotations, poses = _distinct(cam_T_target)
        if poses == 1:
            raise ValueError(f"cam_T_target: all {n} camera poses are the same pose while the robot moves: the "
                             f"calibration is not determined; {pairing}")
        if rotations == 1:
            raise ValueError(f"cam_T_target: the camera's rotation is the same at all {n} stations (only its "
                             f"translation changes) while the robot turns: the calibration is not determined; "
                             f"{pairing}")
        few = f"; only {rotations} distinct rotations among {n} stations" if rotations < 3 else ""
        raise ValueError(
            f"cam_T_target: the camera's rotations are all about one axis (RMS {np.rad2deg(off):.3f} deg off "
            f"camera axis {_axis(axis)}{few}) while the robot's are not: the calibration is not determined; "
            f"{pairing}, and that the target is seen from directions tilted about different axes"
        )
    if off < ONE_AXIS_WARN_RAD <= robot_off:
        return [f"the camera's rotations are nearly all about one axis (RMS {np.rad2deg(off):.2f} deg off it) "
                f"while the robot's are not: the calibration is weakly determined; {pairing}"]
    return []


def check_motions_determine(tcp_i_T_tcp_j: np.ndarray, mounted_i_T_mounted_j: np.ndarray) -> None:
    """Raise ValueError when the AX=XB motions' rotations (robot or camera) are all about one axis.

    The stations may spread while the chosen ``pairs`` do not (e.g. one pair repeated).
    """
    for who, motions in (("robot", tcp_i_T_tcp_j), ("camera", mounted_i_T_mounted_j)):
        w = so3_log_stack(motions[:, :3, :3]).reshape(-1, 3)
        off, _ = _off_axis(w)
        size = float(np.sqrt(np.mean(np.sum(w**2, axis=1))))
        # Small motions (a 30 Hz stream's neighbours: a degree each) are spread when their off-axis part is
        # a good share of their size, even below the absolute bound that guards large motions from noise.
        if off < ONE_AXIS_ERROR_RAD and off < MOTION_SPREAD_SHARE * size:
            raise ValueError(
                f"pairs: the {len(motions)} motions' {who} rotations are all about one axis (RMS "
                f"{np.rad2deg(off):.3f} deg off it): AX=XB is not determined by these motions; pass "
                "`pairs='consecutive'` or `pairs='all'`, or pairs between stations rotated about different axes"
            )
