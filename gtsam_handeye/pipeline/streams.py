"""``calibrate_streams()``: hand-eye calibration from a robot stream and a camera stream on different clocks.

Frames: see docs/frames.md. The robot stream gives ``base_T_tcp`` at its stamps (robot clock, e.g. 100-1000
Hz), the camera ``cam_T_target`` (a target by PnP, or a visual odometry's map) at its stamps (camera clock,
e.g. 30 Hz, with jitter and dropped frames). The clock offset

    d = camera clock - robot clock [s]:  a camera frame stamped t was taken at robot time t - d

is found coarsely by cross-correlating the two streams' angular speeds (the same in every frame rigidly
attached to the tcp; :func:`gtsam_handeye.geometry.timing.coarse_offset`), then refined jointly with the calibration:
every station's robot reading is the robot stream interpolated at ``t_i - d`` (rotation on the geodesic,
translation linearly) and d is a variable of the graph
(:class:`~gtsam_handeye.factors.sequence_terms.StreamStationTerm`). Camera frames whose time ``t - d`` falls
outside the robot stream (less :data:`EDGE_S` from its ends) are left out, with a warning.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gtsam_handeye.factors.factories import check_setup
from gtsam_handeye.factors.noise import Robust
from gtsam_handeye.geometry import timing
from gtsam_handeye.geometry.poses import PoseSequence
from gtsam_handeye.pipeline.calibration import (
    FORMULATIONS,
    SCALES,
    blas_threads,
    calibrate,
    solver_error,
)
from gtsam_handeye.pipeline.extended import amend, calibrate_extended
from gtsam_handeye.pipeline.joint import Stream
from gtsam_handeye.results import CalibrationResult, WeightingRound
from gtsam_handeye.validation import MIN_STATIONS, as_pose_stack, check_choice

#: Camera frames closer than this to either end of the robot stream (at the coarse offset) are left out:
#: the refined offset must not move them outside it [s].
EDGE_S = 0.02
#: The widest offset searched by default [s].
MAX_OFFSET_S = 0.5


def calibrate_streams(
    robot_stamps: np.ndarray,
    base_T_tcp: PoseSequence,
    camera_stamps: np.ndarray,
    cam_T_target: PoseSequence,
    time_offset: str | float = "estimate",
    max_offset: float = MAX_OFFSET_S,
    formulation: str = "AX=ZB",
    setup: str = "eye_in_hand",
    scale: str = "metric",
    noise: str = "auto",
    robust: Robust | str = "auto",
    pairs: str | Sequence[tuple[int, int]] = "consecutive",
    max_rounds: int = 20,
    progress: Callable[[WeightingRound], None] | None = None,
) -> CalibrationResult:
    """Hand-eye calibration from two stamped streams, with their clock offset estimated (or given).

    Args:
        robot_stamps: (M,) robot stamps, strictly increasing [s, robot clock].
        base_T_tcp: (M, 4, 4) robot readings at those stamps (or a sequence of ``gtsam.Pose3``) [m].
        camera_stamps: (n,) camera stamps [s, camera clock], increasing; frames may be missing.
        cam_T_target: (n, 4, 4) the camera's poses of the target (or of a VO map) at those stamps [m, or
            camera units with ``scale="estimate"``].
        time_offset: "estimate" (coarse, then refined as a variable) or the known offset d [s], camera
            clock minus robot clock.
        max_offset: the largest |d| searched by the coarse estimate [s].
        formulation: "AX=ZB", "drift" or "auto" (AX=XB too when the offset is given):
            see :func:`gtsam_handeye.calibrate`.
        setup: "eye_in_hand" or "eye_to_hand".
        scale, noise, robust, pairs, max_rounds, progress: as :func:`gtsam_handeye.calibrate`.

    Returns:
        A :class:`CalibrationResult` whose ``time_offset`` is d [s] and ``time_offset_std`` its 1-sigma
        (0 when given); its stations are the camera frames kept, in order.

    Raises:
        ValueError: bad input (stamps not increasing, shapes, too few frames inside the robot stream, a
            motion too uniform to fix the offset, ...), with a message saying what to change.
    """
    formulation = check_choice(formulation, "formulation", FORMULATIONS)
    check_setup(setup)
    scale = check_choice(scale, "scale", SCALES)
    robot_t = timing.check_stamps(robot_stamps, "robot_stamps")
    camera_t = timing.check_stamps(camera_stamps, "camera_stamps")
    robot = as_pose_stack(base_T_tcp, "base_T_tcp")
    camera = as_pose_stack(cam_T_target, "cam_T_target")
    for name, poses, stamps in (("base_T_tcp", robot, robot_t), ("cam_T_target", camera, camera_t)):
        if len(poses) != len(stamps):
            raise ValueError(f"{name} has {len(poses)} poses for {len(stamps)} stamps: give one pose per stamp")
    estimate = _check_offset(time_offset)
    if estimate and formulation == "AX=XB":
        raise ValueError("time_offset='estimate' refines the offset with the stations: pass formulation 'AX=ZB', "
                         "'drift' or 'auto', or give the offset (time_offset=0.05)")
    if not (isinstance(max_offset, (int, float)) and np.isfinite(max_offset) and max_offset > 0):
        raise ValueError(f"max_offset must be a positive number of seconds, got {max_offset!r}")
    with blas_threads(len(camera_t)):
        offset = (timing.coarse_offset(robot_t, robot, camera_t, camera, max_offset=float(max_offset))
                  if estimate else float(time_offset))
        inside = (camera_t - offset >= robot_t[0] + EDGE_S) & (camera_t - offset <= robot_t[-1] - EDGE_S)
        kept = np.flatnonzero(inside)
        if len(kept) < MIN_STATIONS:
            raise ValueError(f"only {len(kept)} camera frames fall inside the robot stream at the offset "
                             f"{offset * 1e3:.1f} ms: record the robot over the whole camera recording")
        warnings = []
        if len(kept) < len(camera_t):
            warnings.append(f"{len(camera_t) - len(kept)} camera frames outside the robot stream (at the offset "
                            f"{offset * 1e3:.1f} ms) were left out")
        stamps = camera_t[kept]
        readings = timing.interpolate(robot_t, robot, stamps - offset)[0]
        stream = Stream(robot_t, robot, stamps, offset, estimate)
        # A given offset with the Gaussian AX=ZB model still takes the stream: the stamps' jitter is a
        # variance component there (its map is each station's rate); AX=XB and "paper" pair the stations.
        plain = formulation == "AX=ZB" and (noise == "paper" or not (robust is None or robust == "auto"))
        extended = estimate or scale == "estimate" or formulation in ("drift", "auto") or not (
            plain or formulation == "AX=XB")
        try:
            if extended:
                result = calibrate_extended(calibrate, readings, camera[kept], formulation, setup, robust, pairs,
                                            max_rounds, progress, noise, scale, stream=stream, warnings=warnings)
            else:  # a given offset, AX=XB or the paper's noise: the standard calibration of the pairs
                result = amend(calibrate(readings, camera[kept], formulation=formulation, setup=setup, noise=noise,
                                         robust=robust, pairs=pairs, max_rounds=max_rounds, progress=progress),
                               "", warnings, (offset, 0.0))
        except RuntimeError as exc:
            raise solver_error(exc) from exc
    return dataclasses.replace(result, station_frames=kept)


def _check_offset(time_offset: Any) -> bool:
    """Whether the offset is to be estimated; raise ValueError for anything but "estimate" or seconds."""
    if isinstance(time_offset, str):
        if time_offset != "estimate":
            raise ValueError(f"time_offset must be 'estimate' or the offset in seconds, got {time_offset!r}")
        return True
    if isinstance(time_offset, bool) or not isinstance(time_offset, (int, float, np.floating, np.integer)):
        raise ValueError(f"time_offset must be 'estimate' or the offset in seconds, got {type(time_offset).__name__}")
    if not np.isfinite(time_offset):
        raise ValueError(f"time_offset must be finite, got {time_offset!r}")
    return False
