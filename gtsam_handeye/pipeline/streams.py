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
import sys
from typing import TYPE_CHECKING

import numpy as np

from gtsam_handeye.geometry import timing
from gtsam_handeye.geometry.poses import PoseSequence
from gtsam_handeye.pipeline.calibration import blas_threads, run
from gtsam_handeye.pipeline.joint import Stream
from gtsam_handeye.pipeline.options import MAX_OFFSET_S, CalibrationOptions, StreamSettings, build
from gtsam_handeye.results import CalibrationResult
from gtsam_handeye.validation import MIN_STATIONS, as_pose_stack

if sys.version_info >= (3, 11):
    from typing import Unpack
elif TYPE_CHECKING:  # Python 3.10: for the type checker only (the annotations are strings)
    from typing_extensions import Unpack

__all__ = ["EDGE_S", "MAX_OFFSET_S", "calibrate_streams"]

#: Camera frames closer than this to either end of the robot stream (at the coarse offset) are left out:
#: the refined offset must not move them outside it [s].
EDGE_S = 0.02
#: The keyword options of :func:`calibrate_streams` (its ``**settings``).
OPTIONS = tuple(StreamSettings.__annotations__)


def calibrate_streams(
    robot_stamps: np.ndarray,
    base_T_tcp: PoseSequence,
    camera_stamps: np.ndarray,
    cam_T_target: PoseSequence,
    time_offset: str | float | None = None,
    *,
    options: CalibrationOptions | None = None,
    **settings: Unpack[StreamSettings],
) -> CalibrationResult:
    """Hand-eye calibration from two stamped streams, with their clock offset estimated (or given).

    Args:
        robot_stamps: (M,) robot stamps, strictly increasing [s, robot clock].
        base_T_tcp: (M, 4, 4) robot readings at those stamps (or a sequence of ``gtsam.Pose3``) [m].
        camera_stamps: (n,) camera stamps [s, camera clock], increasing; frames may be missing.
        cam_T_target: (n, 4, 4) the camera's poses of the target (or of a VO map) at those stamps [m, or
            camera units with ``scale="estimate"``].
        time_offset: "estimate" (the default: coarse, then refined as a variable) or the known offset d
            [s], camera clock minus robot clock.
        options: a :class:`~gtsam_handeye.pipeline.options.CalibrationOptions` holding the options (its
            ``time_offset`` unless given here); the keyword options replace its own.
        **settings: the keyword options: ``max_offset`` (the largest |d| searched by the coarse estimate
            [s], default :data:`~gtsam_handeye.pipeline.options.MAX_OFFSET_S`; ``time_offset="estimate"``
            only), ``formulation`` ("AX=ZB", "drift" or "auto"; AX=XB too when the offset is given),
            ``setup``, ``scale``, ``noise``, ``robust``, ``pairs``, ``max_rounds``, ``progress``, ``sigmas``,
            ``start_sigmas``, ``initial``: as :func:`gtsam_handeye.calibrate` (the combinations refused:
            docs/options.md).

    Returns:
        A :class:`CalibrationResult` whose ``time_offset`` is d [s] and ``time_offset_std`` its 1-sigma
        (0 when given); its stations are the camera frames kept, in order.

    Raises:
        ValueError: bad input (stamps not increasing, shapes, too few frames inside the robot stream, a
            motion too uniform to fix the offset, ...), with a message saying what to change.
    """
    if time_offset is None and (options is None or options.time_offset is None):
        time_offset = "estimate"
    given = {} if time_offset is None else {"time_offset": time_offset}
    opts = build("calibrate_streams", ("time_offset", *OPTIONS), options, {**given, **settings})
    robot_t = timing.check_stamps(robot_stamps, "robot_stamps")
    camera_t = timing.check_stamps(camera_stamps, "camera_stamps")
    robot = as_pose_stack(base_T_tcp, "base_T_tcp")
    camera = as_pose_stack(cam_T_target, "cam_T_target")
    for name, poses, stamps in (("base_T_tcp", robot, robot_t), ("cam_T_target", camera, camera_t)):
        if len(poses) != len(stamps):
            raise ValueError(f"{name} has {len(poses)} poses for {len(stamps)} stamps: give one pose per stamp")
    with blas_threads(len(camera_t)):
        offset = (timing.coarse_offset(robot_t, robot, camera_t, camera, max_offset=opts.max_offset or MAX_OFFSET_S)
                  if opts.estimate_offset else float(opts.time_offset))  # type: ignore[arg-type]
        kept = _inside(robot_t, camera_t, offset)
        warnings = []
        if len(kept) < len(camera_t):
            warnings.append(f"{len(camera_t) - len(kept)} camera frames outside the robot stream (at the offset "
                            f"{offset * 1e3:.1f} ms) were left out")
        stamps = camera_t[kept]
        readings = timing.interpolate(robot_t, robot, stamps - offset)[0]
        # A given offset with the Gaussian AX=ZB model still takes the stream: the stamps' jitter is a
        # variance component there (its map is each station's rate); AX=XB and "paper" pair the stations.
        result = run(readings, camera[kept], opts, Stream(robot_t, robot, stamps, offset, opts.estimate_offset),
                     warnings)
    return dataclasses.replace(result, station_frames=kept)


def _inside(robot_stamps: np.ndarray, camera_stamps: np.ndarray, offset: float) -> np.ndarray:
    """The camera frames whose robot time ``t - offset`` lies inside the robot stream (:data:`EDGE_S` from its
    ends); raise ``ValueError`` for fewer than 3."""
    inside = ((camera_stamps - offset >= robot_stamps[0] + EDGE_S)
              & (camera_stamps - offset <= robot_stamps[-1] - EDGE_S))
    kept = np.flatnonzero(inside)
    if len(kept) < MIN_STATIONS:
        raise ValueError(f"only {len(kept)} camera frames fall inside the robot stream at the offset "
                         f"{offset * 1e3:.1f} ms: record the robot over the whole camera recording")
    return kept
