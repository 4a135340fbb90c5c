"""The file tool for two stamped streams on different clocks: ``calibrate --time-offset estimate|SECONDS``.

Frames: see docs/frames.md. Both files are streams with stamps (robot ``base_T_tcp``, camera
``cam_T_target``); every camera pose is a station, the robot stream interpolated at its stamp minus the
clock offset (:func:`gtsam_handeye.pipeline.streams.calibrate_streams`). The result payload is that of
:func:`~gtsam_handeye.files.session.calibrate_files`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gtsam_handeye.files import diagnostics
from gtsam_handeye.files.errors import ToolError
from gtsam_handeye.files.stations import FileOptions, Stations, payload_of, read_tables, recorded_options, row_text
from gtsam_handeye.geometry import timing
from gtsam_handeye.geometry.poses import se3_inv
from gtsam_handeye.pipeline.options import CalibrationOptions
from gtsam_handeye.pipeline.streams import calibrate_streams
from gtsam_handeye.results import CalibrationResult
from gtsam_handeye.validation import as_pose_stack


def calibrate_stream_files(robot_path: str, camera_path: str, options: CalibrationOptions, files: FileOptions
                           ) -> tuple[dict[str, Any], CalibrationResult, Stations]:
    """:func:`~gtsam_handeye.files.session.calibrate_files` for two stamped streams on different clocks.

    ``options.time_offset`` is "estimate" or the offset [s]; every ``files.stride``-th camera frame is a
    station (the robot stream is kept whole). The options are checked (the session's front door).
    """
    robot, camera = read_tables(robot_path, camera_path, files.units)
    for table in (robot, camera):
        if table.stamps is None:
            raise ToolError(f"{table.path}: a time offset needs stamps in both files, this one has none: give a "
                            "stamp per pose (e.g. a TUM file or a CSV with a 'stamp' column), or leave out "
                            "`time_offset=...`")
    frames = np.arange(0, len(camera.poses), files.stride)
    robot_t, camera_t = np.asarray(robot.stamps, dtype=float), np.asarray(camera.stamps, dtype=float)[frames]
    try:
        B = as_pose_stack(robot.poses, robot.path, [f"row {row_text(r)}" for r in robot.rows])
        C = as_pose_stack([camera.poses[int(k)] for k in frames], camera.path,
                          [f"row {row_text(camera.rows[int(k)])}" for k in frames])
        B, C = (se3_inv(B) if files.robot_inverse else B), (se3_inv(C) if files.camera_inverse else C)
        check = diagnostics.check_convention(*_nearest_pairs(robot_t, B, camera_t, C), options.formulation
                                             if options.formulation in ("AX=ZB", "AX=XB") else "AX=ZB",
                                             options.setup, files.robot_inverse, files.camera_inverse)
        if check.suspicious and not files.accept_convention:
            raise ToolError(f"{robot.path}, {camera.path}: {check.message}; nothing written: rerun with that "
                            "option if a file holds the inverse poses, or pass `accept_convention=True`")
        result = calibrate_streams(robot_t, B, camera_t, C, options=options)
    except ValueError as exc:
        raise ToolError(f"{robot.path}, {camera.path}: {exc}") from None
    kept = result.station_frames
    d = float(result.time_offset or 0.0)
    query = camera_t[kept] - d
    after = np.clip(np.searchsorted(robot_t, query, side="right"), 1, len(robot_t) - 1)
    robot_rows: list[Any] = [[robot.rows[int(a) - 1], robot.rows[int(a)]] for a in after]
    readings = timing.interpolate(robot_t, B, query, extrapolate=True)[0]
    pairing = {"mode": "time_offset", "paired": len(kept), "offset_s": d}
    st = Stations(readings, C[kept], robot, camera, robot_rows, [camera.rows[int(frames[k])] for k in kept], pairing,
                  None, None)
    conv = [f"{check.message} (kept as given: `accept_convention=True`)"] if check.suspicious else []
    return payload_of(result, st, [*robot.warnings, *camera.warnings, *conv], check.fits,
                      recorded_options(options, files)), result, st


def _nearest_pairs(robot_stamps: np.ndarray, B: np.ndarray, camera_stamps: np.ndarray, C: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Robot and camera poses paired by the nearest stamp (for the convention check; the offset is unknown)."""
    near = np.clip(np.searchsorted(robot_stamps, camera_stamps), 0, len(robot_stamps) - 1)
    return B[near], C
