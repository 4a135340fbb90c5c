"""Pairing the robot's and the camera's poses of the same stations: by stamp (nearest or interpolated) or by index.

Frames: see docs/frames.md. The robot table holds ``base_T_tcp``, the camera table ``cam_T_target``.
"""

from __future__ import annotations

import math

import numpy as np

from gtsam_handeye.files.errors import InputError
from gtsam_handeye.files.table import PoseTable
from gtsam_handeye.geometry.poses import se3, so3_exp, so3_log
from gtsam_handeye.validation import MIN_STATIONS

__all__ = ["interpolate_pose", "pair_by_index", "pair_by_stamp"]

#: Slack added to the pairing tolerance so that a stamp difference equal to it survives rounding [s].
_STAMP_SLACK_S = 1e-9


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, a: float) -> np.ndarray:
    """The pose a fraction ``a`` of the way from T0 (a = 0) to T1 (a = 1), both (4, 4).

    Rotation by SLERP (along the geodesic), translation linearly.
    """
    R0, R1 = T0[:3, :3], T1[:3, :3]
    return se3(R0 @ so3_exp(a * so3_log(R0.T @ R1)), (1.0 - a) * T0[:3, 3] + a * T1[:3, 3])


def _fraction(s: float, lo: float, hi: float) -> float:
    """``(s - lo) / (hi - lo)`` in [0, 1] for stamps ``lo <= s < hi`` [s], also where ``hi - lo`` overflows."""
    d = hi - lo
    a = (s - lo) / d if math.isfinite(d) else (0.5 * s - 0.5 * lo) / (0.5 * hi - 0.5 * lo)
    return min(max(a, 0.0), 1.0)


def pair_by_stamp(
    robot: PoseTable, camera: PoseTable, tolerance_s: float = 0.01, interpolate: bool = False
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Pair the robot and the camera poses of the same stations.

    With stamps in both tables, each camera pose (in file order) gets the robot pose nearest in time if
    within ``tolerance_s`` (``interpolate=False``), or the robot pose interpolated at the camera stamp
    (SLERP rotation, linear translation between the two bracketing robot poses; only for camera stamps
    strictly inside the robot stamp range, no tolerance) (``interpolate=True``). Camera poses without a
    partner are left out and listed in the report. Otherwise (one or no table with stamps) the poses are
    paired by index (:func:`pair_by_index`).

    Args:
        robot: the robot's ``base_T_tcp`` table.
        camera: the camera's ``cam_T_target`` table.
        tolerance_s: largest robot/camera stamp difference of a nearest pair [s].
        interpolate: interpolate the robot pose at the camera stamp instead of taking the nearest.

    Returns:
        ``(base_T_tcp (M, 4, 4), cam_T_target (M, 4, 4), report)``; report keys: ``mode`` ("nearest",
        "interpolated" or "index"), ``paired`` (M), ``unpaired_camera`` (source rows of the camera poses
        left out), ``max_dt_s`` (largest |stamp difference| of a pair, for "interpolated" to the nearer
        bracketing robot stamp; None for "index"), ``camera_rows`` and ``robot_rows`` (source rows of each
        pair; for "interpolated" a [before, after] pair of robot rows), ``note`` (or None).

    Raises:
        InputError: different lengths when pairing by index, or fewer than 3 pairs.
        ValueError: a negative tolerance.
    """
    if tolerance_s < 0:
        raise ValueError(f"tolerance_s must be >= 0, got {tolerance_s}")
    if robot.stamps is None or camera.stamps is None:
        return pair_by_index(robot, camera)
    rs, cs = np.asarray(robot.stamps, float), np.asarray(camera.stamps, float)
    order = np.argsort(rs, kind="stable")
    rs_sorted = rs[order]
    base: list[np.ndarray] = []
    cam: list[np.ndarray] = []
    cam_rows: list[int] = []
    rob_rows: list[int | list[int]] = []  # a [before, after] pair when interpolated
    unpaired: list[int] = []
    dts: list[float] = []
    for k, s in enumerate(cs):
        if interpolate:
            if not rs_sorted[0] < s < rs_sorted[-1]:
                unpaired.append(camera.rows[k])
                continue
            j = int(np.searchsorted(rs_sorted, s, side="right"))  # rs_sorted[j-1] <= s < rs_sorted[j]
            i0, i1 = int(order[j - 1]), int(order[j])
            lo, hi = float(rs_sorted[j - 1]), float(rs_sorted[j])
            a = _fraction(float(s), lo, hi)
            base.append(interpolate_pose(robot.poses[i0], robot.poses[i1], a))
            rob_rows.append([robot.rows[i0], robot.rows[i1]])
            dts.append(min(float(s) - lo, hi - float(s)))
        else:
            j = int(np.searchsorted(rs_sorted, s))
            cands = [i for i in (j - 1, j) if 0 <= i < len(rs_sorted)]
            best = min(cands, key=lambda i: abs(rs_sorted[i] - s))
            dt = float(abs(rs_sorted[best] - s))
            if dt > tolerance_s + _STAMP_SLACK_S:
                unpaired.append(camera.rows[k])
                continue
            base.append(np.array(robot.poses[int(order[best])]))
            rob_rows.append(robot.rows[int(order[best])])
            dts.append(dt)
        cam.append(np.array(camera.poses[k]))
        cam_rows.append(camera.rows[k])
    mode = "interpolated" if interpolate else "nearest"
    if len(base) < MIN_STATIONS:
        how = ("camera stamps must lie strictly inside the robot stamp range" if interpolate else
               f"a pair needs stamps at most {tolerance_s:g} s apart")
        remedy = ("record robot poses around every camera frame" if interpolate else
                  "pass a larger tolerance (`tolerance_s=...`)")
        raise InputError(
            camera.path, None,
            f"only {len(base)} of {len(camera)} camera poses have a robot pose ({mode} pairing with {robot.path}; "
            f"{how}; robot stamps span [{rs.min():.10g}, {rs.max():.10g}] s, camera stamps [{cs.min():.10g}, "
            f"{cs.max():.10g}] s); at least {MIN_STATIONS} pairs are needed: check that both files use the same clock "
            f"and seconds, or {remedy}",
        )
    report = {"mode": mode, "paired": len(base), "unpaired_camera": unpaired, "max_dt_s": max(dts),
              "camera_rows": cam_rows, "robot_rows": rob_rows, "note": None}
    return np.array(base), np.array(cam), report


def pair_by_index(robot: PoseTable, camera: PoseTable) -> tuple[np.ndarray, np.ndarray, dict]:
    """Pair the i-th robot pose with the i-th camera pose (stamps, if any, are ignored).

    Needs equal lengths and, for two ViSP series, the same station numbers.

    Returns:
        As :func:`pair_by_stamp`, with ``mode`` "index" and ``max_dt_s`` None; ``note`` says when only one
        table had stamps.

    Raises:
        InputError: different lengths, different ViSP station numbers, or fewer than 3 stations.
    """
    n, m = len(robot), len(camera)
    if n != m:
        raise InputError(
            robot.path, None,
            f"robot file has {n} poses, camera file ({camera.path}) {m}: give one pose per station in the same "
            "order, or add a stamp column to both",
        )
    if robot.format == "visp" and camera.format == "visp" and robot.rows != camera.rows:
        k = next(i for i, (a, b) in enumerate(zip(robot.rows, camera.rows)) if a != b)
        raise InputError(
            robot.path, robot.rows[k],
            f"robot station {robot.rows[k]} meets camera station {camera.rows[k]} ({camera.path}): the station numbers "
            "of the two series differ; give both the same stations (delete the files without a partner)",
        )
    if n < MIN_STATIONS:
        raise InputError(robot.path, None, f"robot and camera files ({camera.path}) have {n} poses each: at least "
                         f"{MIN_STATIONS} stations are needed (10 or more recommended)")
    note = None
    if (robot.stamps is None) != (camera.stamps is None):
        which = "robot" if robot.stamps is not None else "camera"
        note = f"only the {which} file has stamps: paired by index"
    report = {"mode": "index", "paired": n, "unpaired_camera": [], "max_dt_s": None,
              "camera_rows": list(camera.rows), "robot_rows": list(robot.rows), "note": note}
    return np.array(robot.poses, dtype=float), np.array(camera.poses, dtype=float), report
