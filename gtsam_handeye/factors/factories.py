"""Factories for the paper's hand-eye factors: typed terms and plain ``gtsam.CustomFactor`` objects.

Frames: see docs/frames.md. Both set-ups share one loop, written with the sensor frame the tcp carries
(``mounted``) and the frame fixed in the base (``fixed``):

    base_T_tcp[i] @ tcp_T_mounted = base_T_fixed @ fixed_T_mounted[i]

    setup         mounted   fixed    hand-eye key holds   robot-world key holds   fixed_T_mounted[i]
    eye_in_hand   cam       target   tcp_T_cam            base_T_target           inv(cam_T_target[i])
    eye_to_hand   target    cam      tcp_T_target         base_T_cam              cam_T_target[i]

Every factor's residual is the 9-row vector of :func:`gtsam_handeye.geometry.residuals.metric_residual`; with the
noise model of :func:`gtsam_handeye.factors.noise.metric_noise_model` its whitened squared norm is exactly the
paper's ``theta^2/sigma_rot^2 + O_tra^2/sigma_tra^2``. The ``*_term`` functions return the typed terms
of :mod:`gtsam_handeye.factors.terms` (what :class:`~gtsam_handeye.weighting.auto.AutoWeighting` re-weights); the
``*_factor`` functions build one factor directly. Measurements: robot pose first, then camera.

The keys are yours: pass whatever your graph uses (``X(0)``, ``symbol('c', 0)``, ...); the keys of one
factor must differ. Every factory checks its arguments (:mod:`gtsam_handeye.validation`): poses must be
rigid transforms (finite, rotation blocks orthonormal within 1e-6 with det +1), batches of equal length,
the noise model a gtsam noise model of the factor's rows; a bad argument raises ``ValueError`` (or
:class:`~gtsam_handeye.validation.ArgumentTypeError`, a ``TypeError`` and ``ValueError``) naming it.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np

from gtsam_handeye.factors.motion_terms import MotionCameraTerm, MotionTerm
from gtsam_handeye.factors.sequence_terms import DriftTerm, StreamStationTerm
from gtsam_handeye.factors.terms import (
    RobotWorldTerm,
    StationCameraTerm,
    StationTerm,
    checked_inputs,
    pose_stack,
    read_only,
)
from gtsam_handeye.geometry.poses import PoseLike, se3_inv
from gtsam_handeye.validation import (
    ArgumentTypeError,
    as_count,
    check_choice,
    check_same_count,
)

SETUPS = ("eye_in_hand", "eye_to_hand")
#: One pose (``gtsam.Pose3`` or (4, 4)) or several (a sequence of them, or an (n, 4, 4) array).
Poses = PoseLike | Sequence[PoseLike]


def check_setup(setup: str) -> None:
    """Raise ValueError unless ``setup`` is "eye_in_hand" or "eye_to_hand"."""
    check_choice(setup, "setup", SETUPS)


def fixed_T_mounted(cam_T_target: Poses, setup: str) -> np.ndarray:
    """The mounted sensor frame in the fixed frame, (n, 4, 4), from the camera's view of the target.

    Eye-in-hand ``target_T_cam = inv(cam_T_target)``; eye-to-hand ``cam_T_target`` itself.

    Args:
        cam_T_target: the camera's pose(s) of the target [m] (what PnP returns), one or n.
        setup: "eye_in_hand" or "eye_to_hand".
    """
    check_setup(setup)
    stack = pose_stack(cam_T_target, "cam_T_target")
    return se3_inv(stack) if setup == "eye_in_hand" else np.array(stack)


def _mounted(cam_T_target: Poses, setup: str) -> np.ndarray:
    """:func:`fixed_T_mounted` as a read-only checked stack (a term built in :func:`checked_inputs` takes it)."""
    check_setup(setup)
    stack = pose_stack(cam_T_target, "cam_T_target")
    return read_only(se3_inv(stack)) if setup == "eye_in_hand" else stack


def mounted_motion(cam_T_target_i: Poses, cam_T_target_j: Poses, setup: str) -> np.ndarray:
    """Motion of the mounted sensor frame between stations i and j, ``mounted_i_T_mounted_j`` (n, 4, 4).

    Eye-in-hand: the camera motion ``cam_i_T_cam_j = cam_T_target[i] @ inv(cam_T_target[j])``;
    eye-to-hand: the target motion ``target_i_T_target_j = inv(cam_T_target[i]) @ cam_T_target[j]``.
    """
    check_setup(setup)
    i = pose_stack(cam_T_target_i, "cam_T_target_i")
    j = pose_stack(cam_T_target_j, "cam_T_target_j")
    check_same_count({"cam_T_target_i": i, "cam_T_target_j": j}, "motion")
    return se3_inv(fixed_T_mounted(i, setup)) @ fixed_T_mounted(j, setup)


def tcp_motion(base_T_tcp_i: Poses, base_T_tcp_j: Poses) -> np.ndarray:
    """Robot hand motion ``tcp_i_T_tcp_j = inv(base_T_tcp[i]) @ base_T_tcp[j]`` (n, 4, 4) for n pairs."""
    i, j = pose_stack(base_T_tcp_i, "base_T_tcp_i"), pose_stack(base_T_tcp_j, "base_T_tcp_j")
    check_same_count({"base_T_tcp_i": i, "base_T_tcp_j": j}, "motion")
    return se3_inv(i) @ j


# --------------------------------------------------------------------------------------------------
# Terms and factors.


def station_term(
    hand_eye_key: int,
    robot_world_key: int,
    base_T_tcp: Poses,
    cam_T_target: Poses,
    setup: str = "eye_in_hand",
    metric: str = "paper",
    scale_key: int | None = None,
) -> StationTerm:
    """AX=ZB stations as a term; see :func:`station_factor` for the arguments.

    ``scale_key``: optional key of a float variable, the camera's scale [m per camera unit]: the camera's
    translations (e.g. a monocular visual odometry's, in its own units) are multiplied by it.
    """
    robot, mounted = pose_stack(base_T_tcp, "base_T_tcp"), _mounted(cam_T_target, setup)
    check_same_count({"base_T_tcp": robot, "cam_T_target": mounted})
    with checked_inputs():  # checked above
        return StationTerm(hand_eye_key, robot_world_key, robot, mounted, metric, scale_key)


def station_factor(
    hand_eye_key: int,
    robot_world_key: int,
    base_T_tcp: Poses,
    cam_T_target: Poses,
    noise_model: gtsam.noiseModel.Base,
    setup: str = "eye_in_hand",
    metric: str = "paper",
) -> gtsam.CustomFactor:
    """AX=ZB factor of one station (or a batch) on (hand-eye, robot-world).

    Args:
        hand_eye_key: key of ``tcp_T_cam`` (eye-in-hand) or ``tcp_T_target`` (eye-to-hand), a Pose3.
        robot_world_key: key of ``base_T_target`` (eye-in-hand) or ``base_T_cam`` (eye-to-hand), a Pose3.
        base_T_tcp: the robot's reading (4, 4) or Pose3 [m]; or n of them, (n, 4, 4) or a sequence,
            for one batched factor of n stations.
        cam_T_target: the camera's pose of the target [m] (what PnP returns), shaped as ``base_T_tcp``.
        noise_model: from :func:`~gtsam_handeye.factors.noise.metric_noise_model` (9 rows; ``n=n`` for a batch).
        setup: "eye_in_hand" or "eye_to_hand".
        metric: "paper" (exact O_tra) or "rms".

    Raises:
        ValueError: equal keys, poses that are not rigid transforms, batches of different lengths, a noise
            model of the wrong size (ArgumentTypeError, also a TypeError: arguments of the wrong type).
    """
    return station_term(hand_eye_key, robot_world_key, base_T_tcp, cam_T_target, setup, metric).factor(noise_model)


def station_camera_term(
    hand_eye_key: int, robot_world_key: int, camera_key: int, base_T_tcp: PoseLike, metric: str = "paper"
) -> StationCameraTerm:
    """One AX=ZB station with the sensor pose as a variable, as a term; see :func:`station_camera_factor`."""
    robot = pose_stack(base_T_tcp, "base_T_tcp")
    with checked_inputs():  # checked above
        return StationCameraTerm(hand_eye_key, robot_world_key, camera_key, robot, metric)


def station_camera_factor(
    hand_eye_key: int,
    robot_world_key: int,
    camera_key: int,
    base_T_tcp: PoseLike,
    noise_model: gtsam.noiseModel.Base,
    metric: str = "paper",
) -> gtsam.CustomFactor:
    """AX=ZB factor of one station whose camera pose is a variable (SLAM / visual odometry).

    The camera key holds ``fixed_T_mounted[i]``: eye-in-hand ``world_T_cam[i]`` (the camera in the
    target frame, ``target_T_cam``, or in any fixed world frame such as a visual-odometry map, with the
    robot-world key then holding ``base_T_world``); eye-to-hand ``cam_T_target[i]``.

    Args:
        hand_eye_key: key of ``tcp_T_cam`` (eye-to-hand ``tcp_T_target``).
        robot_world_key: key of ``base_T_world`` (``base_T_target``; eye-to-hand ``base_T_cam``).
        camera_key: key of the camera pose ``world_T_cam[i]`` of this station.
        base_T_tcp: the robot's reading (4, 4) or Pose3 [m].
        noise_model: from :func:`~gtsam_handeye.factors.noise.metric_noise_model`.
        metric: "paper" or "rms".
    """
    return station_camera_term(hand_eye_key, robot_world_key, camera_key, base_T_tcp, metric).factor(noise_model)


def robot_world_term(
    robot_world_key: int,
    tcp_T_mounted: PoseLike,
    base_T_tcp: Poses,
    cam_T_target: Poses,
    setup: str = "eye_in_hand",
    metric: str = "paper",
) -> RobotWorldTerm:
    """AX=ZB stations on the robot-world pose alone, the hand-eye ``tcp_T_mounted`` held fixed.

    Used to estimate ``base_T_target`` after an AX=XB calibration, from every station.
    """
    robot, mounted = pose_stack(base_T_tcp, "base_T_tcp"), _mounted(cam_T_target, setup)
    check_same_count({"base_T_tcp": robot, "cam_T_target": mounted})
    hand_eye = pose_stack(tcp_T_mounted, "tcp_T_mounted")
    with checked_inputs():  # checked above
        return RobotWorldTerm(robot_world_key, hand_eye, robot, mounted, metric)


def motion_term(
    hand_eye_key: int, tcp_i_T_tcp_j: Poses, mounted_i_T_mounted_j: Poses, metric: str = "paper",
    scale_key: int | None = None,
) -> MotionTerm:
    """AX=XB motions as a term; see :func:`motion_factor` (``scale_key``: as :func:`station_term`)."""
    robot = pose_stack(tcp_i_T_tcp_j, "tcp_i_T_tcp_j", "motion")
    sensor = pose_stack(mounted_i_T_mounted_j, "mounted_i_T_mounted_j", "motion")
    with checked_inputs():  # checked above
        return MotionTerm(hand_eye_key, robot, sensor, metric, scale_key)


def drift_term(robot_world_i_key: int, robot_world_j_key: int, steps: float = 1.0,
               scale_key: int | None = None) -> DriftTerm:
    """The random-walk link of a drifting camera world between the robot-world poses of two stations.

    Args:
        robot_world_i_key: key of ``base_T_world`` (eye-in-hand; the VO map in the base) at station i (Pose3).
        robot_world_j_key: the same at station j.
        steps: the walk's length between them (frames or seconds): its covariance is ``steps`` times the
            per-step one (the "drift" group of :class:`~gtsam_handeye.weighting.components.VarianceComponents`).
        scale_key: the camera's scale key when it is estimated (the walk is then in camera units).
    """
    return DriftTerm(robot_world_i_key, robot_world_j_key, steps, scale_key=scale_key)


# A public factory since issue 10: its arguments are the term's keys and measured streams as the math names
# them (three keys, two streams, the set-up, the scale's key, the reference offset); bundling them would break
# users' graphs.
def stream_station_term(  # noqa: PLR0913
    hand_eye_key: int,
    robot_world_key: int,
    offset_key: int | None,
    robot_stamps: np.ndarray,
    base_T_tcp: Poses,
    camera_stamps: np.ndarray,
    cam_T_target: Poses,
    setup: str = "eye_in_hand",
    scale_key: int | None = None,
    reference_offset: float = 0.0,
) -> StreamStationTerm:
    """AX=ZB stations whose robot readings come from a stream on another clock, the offset a variable.

    Args:
        hand_eye_key: key of the hand-eye pose (Pose3).
        robot_world_key: key of the robot-world pose (Pose3).
        offset_key: key of the clock offset d = camera clock minus robot clock [s] (a float), or None for
            a known offset held at ``reference_offset``.
        robot_stamps: (M,) robot stamps [s, robot clock], strictly increasing.
        base_T_tcp: (M, 4, 4) the robot stream [m].
        camera_stamps: (n,) the stations' camera stamps [s, camera clock].
        cam_T_target: (n, 4, 4) the camera's poses of the target at those stamps [m].
        setup: "eye_in_hand" or "eye_to_hand".
        scale_key: optional key of the camera's scale (as :func:`station_term`).
        reference_offset: the offset at which the noise model's robot frames are taken (the start of d; the
            offset itself without ``offset_key``) [s].
    """
    return StreamStationTerm(hand_eye_key, robot_world_key, offset_key, robot_stamps,
                             pose_stack(base_T_tcp, "base_T_tcp", "robot sample"), camera_stamps,
                             _mounted(cam_T_target, setup), "gaussian", scale_key, reference_offset)


def motion_factor(
    hand_eye_key: int,
    tcp_i_T_tcp_j: Poses,
    mounted_i_T_mounted_j: Poses,
    noise_model: gtsam.noiseModel.Base,
    metric: str = "paper",
) -> gtsam.CustomFactor:
    """AX=XB factor of one motion (or a batch) on the hand-eye pose.

    Args:
        hand_eye_key: key of ``tcp_T_cam`` (eye-to-hand: ``tcp_T_target``).
        tcp_i_T_tcp_j: the robot's motion (4, 4) [m], see :func:`tcp_motion`; or n of them (n, 4, 4)
            for one batched factor.
        mounted_i_T_mounted_j: the camera's motion ``cam_i_T_cam_j`` (eye-to-hand: the target's), see
            :func:`mounted_motion`, shaped as ``tcp_i_T_tcp_j``.
        noise_model: from :func:`~gtsam_handeye.factors.noise.metric_noise_model` (``n=n`` for a batch).
        metric: "paper" or "rms".
    """
    return motion_term(hand_eye_key, tcp_i_T_tcp_j, mounted_i_T_mounted_j, metric).factor(noise_model)


def motion_camera_term(
    hand_eye_key: int, camera_i_key: int, camera_j_key: int, tcp_i_T_tcp_j: PoseLike, metric: str = "paper"
) -> MotionCameraTerm:
    """One AX=XB motion with both sensor poses as variables, as a term; see :func:`motion_camera_factor`."""
    tcp_motion = pose_stack(tcp_i_T_tcp_j, "tcp_i_T_tcp_j", "motion")
    with checked_inputs():  # checked above
        return MotionCameraTerm(hand_eye_key, camera_i_key, camera_j_key, tcp_motion, metric)


def motion_camera_factor(
    hand_eye_key: int,
    camera_i_key: int,
    camera_j_key: int,
    tcp_i_T_tcp_j: PoseLike,
    noise_model: gtsam.noiseModel.Base,
    metric: str = "paper",
) -> gtsam.CustomFactor:
    """AX=XB factor with the camera poses ``world_T_cam[i]``, ``world_T_cam[j]`` as variables.

    The world frame is any frame fixed while the robot moves (e.g. a visual-odometry map); the factor
    only uses the relative camera motion ``inv(world_T_cam_i) @ world_T_cam_j``. Eye-to-hand: the keys
    hold ``cam_T_target[i]`` and the motion is the target's.
    """
    return motion_camera_term(hand_eye_key, camera_i_key, camera_j_key, tcp_i_T_tcp_j, metric).factor(noise_model)


def check_pairs(pairs: str | Sequence[tuple[int, int]]) -> str | list[tuple[int, int]]:
    """``pairs`` checked in form: "consecutive", "all", or the list of (i, j) station indices as ints.

    The indices are checked against the stations by :func:`motion_pairs`.

    Raises:
        ValueError: neither of the names nor an (m, 2) list of integers, m >= 1
            (:class:`~gtsam_handeye.validation.ArgumentTypeError` for indices that are not integers).
    """
    message = f"pairs must be 'consecutive', 'all' or a list of (i, j) station indices, got {pairs!r:.80}"
    if isinstance(pairs, str):
        if pairs in ("consecutive", "all"):
            return pairs
        raise ValueError(message)
    try:
        given = np.asarray(pairs)
    except ValueError:
        raise ValueError(f"{message}: the pairs have different lengths") from None
    if given.dtype.kind not in "iu" and not (given.size == 0 and given.dtype.kind == "f"):
        raise ArgumentTypeError(f"{message}: station indices are integers")
    if given.ndim != 2 or given.shape[1] != 2 or len(given) == 0:
        raise ValueError(f"{message}: expected shape (m, 2) with m >= 1, got {given.shape}")
    return [(int(i), int(j)) for i, j in given]


def motion_pairs(n_stations: int, pairs: str | Sequence[tuple[int, int]] = "consecutive") -> list[tuple[int, int]]:
    """Station index pairs (i, j) forming AX=XB motions.

    Args:
        n_stations: number of stations N.
        pairs: "consecutive" ((0,1), (1,2), ...), "all" (every i < j), or an explicit list of pairs.
    """
    n_stations = as_count(n_stations, "n_stations")
    checked = check_pairs(pairs)
    if isinstance(checked, str):
        if checked == "consecutive":
            return [(i, i + 1) for i in range(n_stations - 1)]
        return [(i, j) for i in range(n_stations) for j in range(i + 1, n_stations)]
    for i, j in checked:
        if not (0 <= i < n_stations and 0 <= j < n_stations and i != j):
            raise ValueError(f"motion pair ({i}, {j}) is not a pair of distinct stations in 0..{n_stations - 1}")
    return list(checked)
