"""Checks of user input, with errors that say what is wrong and what to do.

Nothing here modifies or "fixes" the caller's data: every function returns new arrays or raises
``ValueError``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import gtsam
import numpy as np

from .poses import PoseSequence, so3_log

#: Largest accepted deviation of a rotation block from orthonormality, max |R^T R - I|.
ORTHONORMAL_TOL = 1e-6
#: The calibration counts as undetermined when the tcp's rotations, relative to the first station,
#: have an RMS component off their dominant axis below this [rad] (0.5 deg).
ONE_AXIS_ERROR_RAD = np.deg2rad(0.5)
#: Below this RMS off-axis rotation [rad] (5 deg) the calibration is weakly determined: a warning.
ONE_AXIS_WARN_RAD = np.deg2rad(5.0)
MIN_STATIONS = 3


def as_pose_stack(
    poses: PoseSequence | Iterable, name: str, labels: Sequence[str] | None = None
) -> np.ndarray:
    """A checked (N, 4, 4) float copy of a sequence of ``gtsam.Pose3`` or of an (N, 4, 4) array.

    Args:
        poses: N poses [m], ``gtsam.Pose3`` objects or (4, 4) homogeneous matrices.
        name: what the poses are (e.g. "base_T_tcp", or a file name), used in error messages.
        labels: how to name pose i in messages (e.g. "row 7"); default "station i".

    Raises:
        ValueError: wrong type or shape, NaN/inf, bottom row not [0, 0, 0, 1], or a rotation block that
            is not orthonormal with determinant +1 (the message names the first bad station).
    """
    try:
        if isinstance(poses, np.ndarray):
            T = np.array(poses, dtype=float)
        else:
            T = np.array([p.matrix() if isinstance(p, gtsam.Pose3) else np.asarray(p, dtype=float) for p in poses])
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"{name}: expected a sequence of gtsam.Pose3 or an array of shape (N, 4, 4), could not convert ({exc})"
        ) from None
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"{name}: expected shape (N, 4, 4) (N homogeneous 4x4 poses), got shape {T.shape}")
    label = (lambda i: labels[i]) if labels is not None else (lambda i: f"station {i}")
    bad = ~np.all(np.isfinite(T), axis=(1, 2))
    if bad.any():
        raise ValueError(f"{name}: {label(int(np.argmax(bad)))} contains NaN or inf; remove or re-measure it")
    bottom = np.abs(T[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    if (bottom > 1e-9).any():
        i = int(np.argmax(bottom))
        raise ValueError(
            f"{name}: {label(i)} has bottom row {T[i, 3].tolist()}, expected [0, 0, 0, 1]: pass homogeneous "
            "4x4 poses (maybe the matrix is transposed?)"
        )
    R = T[:, :3, :3]
    dev = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = (dev > ORTHONORMAL_TOL) | (det <= 0)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"{name}: the rotation of {label(i)} is not a rotation (max |R^T R - I| = {dev[i]:.2e}, "
            f"det = {det[i]:.6f}); pass orthonormal rotations with det +1 (check the units, the quaternion "
            "normalisation or a transposed matrix)"
        )
    return T


def check_station_pair(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> None:
    """Raise ValueError unless both stacks have the same length N >= 3."""
    if len(base_T_tcp) != len(cam_T_target):
        raise ValueError(
            f"base_T_tcp has {len(base_T_tcp)} stations but cam_T_target has {len(cam_T_target)}: "
            "give one robot pose and one camera pose per station, in the same order"
        )
    if len(base_T_tcp) < MIN_STATIONS:
        raise ValueError(
            f"{len(base_T_tcp)} stations given, at least {MIN_STATIONS} are needed (two motions with "
            "non-parallel rotation axes); 10 or more are recommended"
        )


def rotation_spread(base_T_tcp: np.ndarray) -> tuple[float, np.ndarray]:
    """How far the tcp's rotations leave a single axis.

    Args:
        base_T_tcp: (N, 4, 4) robot poses.

    Returns:
        ``(off_axis_rms [rad], dominant_axis (3,))``: the RMS of the rotation vectors of
        ``R_0^T R_i`` (tcp frame) off their dominant axis, and that axis.
    """
    R = base_T_tcp[:, :3, :3]
    w = np.array([so3_log(R[0].T @ Ri) for Ri in R[1:]])
    _, s, Vt = np.linalg.svd(w, full_matrices=False)
    off = float(np.sqrt(np.sum(s[1:] ** 2) / len(w)))
    return off, Vt[0]


def check_rotations_determine(base_T_tcp: np.ndarray) -> list[str]:
    """Raise ValueError when the robot's rotations are all about one axis; return warnings otherwise.

    With every rotation about one axis, the hand-eye translation along that axis (and the rotation about
    it) is not determined by the data, whatever the solver.
    """
    off, axis = rotation_spread(base_T_tcp)
    hint = (
        f"add stations that tilt the tool about an axis perpendicular to tcp axis "
        f"[{axis[0]:.2f}, {axis[1]:.2f}, {axis[2]:.2f}] (by 20 degrees or more)"
    )
    if off < ONE_AXIS_ERROR_RAD:
        raise ValueError(
            f"the robot's rotations are all about one axis (RMS {np.rad2deg(off):.3f} deg off it): the "
            f"calibration is not determined; {hint}"
        )
    if off < ONE_AXIS_WARN_RAD:
        return [
            f"the robot's rotations are nearly all about one axis (RMS {np.rad2deg(off):.2f} deg off it): "
            f"the calibration is weakly determined; {hint}"
        ]
    return []
