"""Calibration beyond a metric camera in a fixed world: unknown scale, a drifting world, another clock.

Frames and the model (a scale, a per-station robot-world pose on a random walk, the robot stream at
the camera stamp minus a clock offset, each a variable of one graph; the drift's walk and the stamps'
jitter variance components re-estimated with the sensors'): :mod:`gtsam_handeye.pipeline.joint`.

The pipeline (:func:`solve`, on the checked inputs and options of a front door,
:func:`gtsam_handeye.pipeline.calibration.run`): a closed-form start with scale (Andreff et al. 2001,
:func:`~gtsam_handeye.start.initialization_scale.andreff_scaled`, on the motions between neighbouring stations);
the standard robust calibration on the sensor poses scaled by it (:mod:`gtsam_handeye.pipeline.standard`;
AX=ZB, or AX=XB when the world may drift: motions between neighbours do not see a slow drift), which gives
the noise model, the outliers and the start (:func:`first_calibration`); then the joint solve of every
unknown on the inliers.

``formulation="auto"`` (the choice among AX=ZB, the drift model and AX=XB by the evidence) is
:mod:`gtsam_handeye.pipeline.choice`, built on this module's stages.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

from gtsam_handeye.covariance import uncertainty
from gtsam_handeye.degeneracy import check_motions_determine
from gtsam_handeye.factors.factories import fixed_T_mounted as fixed_T_mounted_of
from gtsam_handeye.factors.factories import motion_pairs, mounted_motion, tcp_motion
from gtsam_handeye.factors.keys import HAND_EYE_KEY, OFFSET_KEY, SCALE_KEY
from gtsam_handeye.geometry import timing
from gtsam_handeye.geometry.poses import rotation_angles, se3_inv, to_pose3
from gtsam_handeye.geometry.residuals import metric_errors, scale_translations
from gtsam_handeye.pipeline import standard
from gtsam_handeye.pipeline.joint import (
    Joint,
    JointSettings,
    Stream,
    implied_sigmas,
    joint_covariances,
    solve_axxb_scaled,
    solve_joint,
)
from gtsam_handeye.pipeline.options import DEFAULT_PAIRS, CalibrationOptions
from gtsam_handeye.results import CalibrationResult
from gtsam_handeye.start import initialization, initialization_scale
from gtsam_handeye.weighting import variance


@dataclass
class Start:
    """A joint calibration's data and its start: the standard calibration of the scaled sensor poses.

    Attributes:
        base_T_tcp: (n, 4, 4) robot readings at the stations [m] (with a stream: at its start offset).
        cam_T_target: (n, 4, 4) the camera's poses [m, or camera units with a scale].
        fixed: (n, 4, 4) the sensor frame in the fixed frame, as measured (``fixed_T_mounted``).
        options: the calibration's checked options.
        stream: the robot stream (stamped streams), or None.
        warnings: the data's warnings, for the result.
        first: the standard calibration (AX=ZB, or AX=XB when the world may drift) it starts from.
        keep: (n,) bool, the stations the first calibration kept (an AX=XB inlier's two stations).
        scale0: the closed form's scale [m per camera unit], or None for a metric camera.
    """

    base_T_tcp: np.ndarray
    cam_T_target: np.ndarray
    fixed: np.ndarray
    options: CalibrationOptions
    stream: Stream | None
    warnings: list[str]
    first: CalibrationResult
    keep: np.ndarray
    scale0: float | None
    #: The first calibration's stages while its AX=XB covariance is still to be computed (``_honest``).
    stages: tuple[standard.Problem, standard.Solved, CalibrationOptions] | None = None

    @property
    def kept(self) -> np.ndarray:
        """The indices of the stations kept."""
        return np.flatnonzero(self.keep)

    @property
    def time_offset(self) -> tuple[float, float] | None:
        """A stream's clock offset as given (its 1-sigma 0), or None."""
        return None if self.stream is None else (self.stream.offset, 0.0)


def solve(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions, stream: Stream | None,
          warnings: list[str]) -> CalibrationResult:
    """The joint calibration (module docstring): a scale, a drifting world or a robot stream.

    Args:
        base_T_tcp: (n, 4, 4) robot readings at the stations [m] (with a stream: at its start offset), checked.
        cam_T_target: (n, 4, 4) the camera's poses of the target (or of the VO map) [m or camera units], checked.
        options: the checked options (``options.pipeline == "joint"``, ``options.formulation`` not "auto":
            that is :func:`gtsam_handeye.pipeline.choice.solve`).
        stream: the robot stream for a clock offset, or None.
        warnings: the data's warnings, for the result.
    """
    if options.formulation == "auto":
        raise ValueError('formulation="auto" is chosen by gtsam_handeye.pipeline.choice.solve, not solved here')
    start = first_calibration(base_T_tcp, cam_T_target, options, stream, warnings)
    if options.formulation == "AX=XB":
        return axxb(start, "")
    joint = solve_joint(start.base_T_tcp[start.kept], start.fixed[start.kept], start.first.hand_eye.matrix(),
                        joint_settings(start), drift=options.formulation == "drift", steps=walk_steps(start))
    return joint_result(start, joint, options.formulation, "")


def first_calibration(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions,
                      stream: Stream | None, warnings: list[str]) -> Start:
    """The closed-form scale (Andreff et al.) and the standard calibration of the scaled sensor poses.

    AX=ZB for ``formulation="AX=ZB"``, else AX=XB on the start's motions (:func:`start_pairs`): motions
    between neighbours do not see a slow drift.
    """
    n = len(base_T_tcp)
    pairs, scale0, metric_cam = scaled_stations(base_T_tcp, cam_T_target, options)
    formulation = "AX=ZB" if options.formulation == "AX=ZB" else "AX=XB"
    first_options = options.replaced(formulation=formulation, scale="metric", pairs=pairs, time_offset=None)
    stages = None
    if formulation == "AX=XB" and options.formulation != "AX=XB":
        # AX=XB's own pairs are checked by the front door; these by the start's motions.
        i, j = np.array(motion_pairs(n, pairs)).T
        check_motions_determine(tcp_motion(base_T_tcp[i], base_T_tcp[j]),
                                mounted_motion(metric_cam[i], metric_cam[j], options.setup))
        # Only the start of a joint solve: the overlapping motions' covariance waits for _honest().
        p = standard.problem(base_T_tcp, metric_cam, first_options)
        begin = standard.closed_form_start(p, first_options)
        solved = standard.fit(p, begin.values, first_options)
        first = standard.result(p, begin, solved, _start_covariances(p, solved, first_options), first_options, [])
        stages = (p, solved, first_options)
    else:
        first = standard.solve(base_T_tcp, metric_cam, first_options, []).result
    return started(base_T_tcp, cam_T_target, options, stream, warnings, first, scale0, stages)


def started(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions, stream: Stream | None,
            warnings: list[str], first: CalibrationResult, scale0: float | None,
            stages: tuple[standard.Problem, standard.Solved, CalibrationOptions] | None = None) -> Start:
    """The joint calibration's :class:`Start` from its first calibration ``first`` (:func:`first_calibration`,
    or one computed by the caller from the same stations scaled by ``scale0``: ``choice``'s screen).

    Raises:
        ValueError: ``first`` has no Gaussian noise model (a scale, a drift and a clock offset need one).
    """
    if first.noise_model not in variance.MODELS:
        raise ValueError(f"scale, drift and clock offset need a Gaussian noise model, got {first.noise_model!r}: "
                         "pass `noise='auto'`")
    return Start(base_T_tcp, cam_T_target, fixed_T_mounted_of(cam_T_target, options.setup), options, stream,
                 warnings, first, _kept(first, len(base_T_tcp)), scale0, stages)


def scaled_stations(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions,
                     ) -> tuple[str | Sequence[tuple[int, int]], float | None, np.ndarray]:
    """The start's motion pairs, the closed-form scale (None for a metric camera) and the camera poses scaled
    by it (:func:`first_calibration`)."""
    pairs = options.pairs
    if options.formulation != "AX=XB" and isinstance(pairs, str) and pairs == DEFAULT_PAIRS:
        pairs = start_pairs(base_T_tcp)  # a stream's neighbours barely rotate: longer motions for the start
    if options.scale != "estimate":
        return pairs, None, cam_T_target
    i, j = np.array(motion_pairs(len(base_T_tcp), pairs)).T
    _, scale0 = initialization_scale.andreff_scaled(tcp_motion(base_T_tcp[i], base_T_tcp[j]),
                                                    mounted_motion(cam_T_target[i], cam_T_target[j],
                                                                   options.setup))
    return pairs, scale0, scale_translations(cam_T_target, scale0)


def _start_covariances(p: standard.Problem, solved: standard.Solved,
                       options: CalibrationOptions) -> standard.Covariances:
    """An AX=XB start's poses without its covariances (NaN): the robot-world from the stations."""
    X = solved.values.atPose3(options.keys.hand_eye)
    Z = initialization.robot_world_from_stations(X.matrix(), p.base_T_tcp, p.fixed_T_mounted)
    nan = np.full((6, 6), np.nan)
    return standard.Covariances(X, to_pose3(Z), nan, nan)


def _honest(start: Start) -> CalibrationResult:
    """The first calibration with its AX=XB covariances (computed now if :func:`first_calibration` left them)."""
    if start.stages is None:
        return start.first
    p, solved, options = start.stages
    cov = standard.covariances(p, solved, options)
    return dataclasses.replace(start.first, robot_world=cov.robot_world, covariance_hand_eye=cov.hand_eye_cov,
                               covariance_robot_world=cov.robot_world_cov)


def _kept(first: CalibrationResult, n: int) -> np.ndarray:
    """(n,) bool: the stations of the first calibration's inliers (both stations of an AX=XB motion)."""
    if first.formulation == "AX=ZB":
        return first.inliers.copy()
    keep = np.zeros(n, dtype=bool)
    for (a, b), ok in zip(first.motion_pairs, first.inliers):
        keep[[a, b]] |= bool(ok)
    return keep


def walk_steps(start: Start) -> np.ndarray:
    """The random walk's length between neighbouring kept stations: frames (camera periods with a stream)."""
    kept = start.kept
    if start.stream is None:
        return np.diff(kept).astype(float)
    stamps = start.stream.camera_stamps
    period = float(np.median(np.diff(stamps))) if len(stamps) > 1 else 1.0
    return np.maximum(np.diff(stamps[kept]) / period, 1e-3)


def joint_settings(start: Start) -> JointSettings:
    """The settings every joint solve of ``start`` shares (:func:`~gtsam_handeye.pipeline.joint.solve_joint`)."""
    stream = start.stream
    sub = None if stream is None else Stream(stream.robot_stamps, stream.robot_poses,
                                             stream.camera_stamps[start.kept], stream.offset, stream.estimate)
    return JointSettings(start.first.noise_model, start.first.noise_components, start.options.camera_frame,
                         start.scale0, sub, start.options.max_rounds, start.options.progress)


def axxb(start: Start, reason: str) -> CalibrationResult:
    """The AX=XB result: the first calibration, with the scale a variable of the inliers' motions."""
    first, o = _honest(start), start.options
    if start.scale0 is None:
        return amend(first, reason, start.warnings, start.time_offset)
    settings = JointSettings(first.noise_model, first.noise_components, o.camera_frame, start.scale0, None,
                             o.max_rounds, o.progress)
    joint = solve_axxb_scaled(first, start.base_T_tcp, start.cam_T_target, o.setup, settings)
    return amend(_result_axxb(first, joint, reason, start.warnings), reason, None, start.time_offset)


#: The start's motions (the closed form with scale, the first AX=XB solve) rotate by about this much [deg]:
#: at 30 Hz neighbouring frames rotate by a degree or less, too little to determine the rotation axes.
START_MOTION_DEG = 5.0


def start_pairs(base_T_tcp: np.ndarray) -> list[tuple[int, int]]:
    """Motion pairs ``(i, i + k)`` for the start: the smallest stride k whose median rotation reaches
    :data:`START_MOTION_DEG` (at most a quarter of the stations; 1 for stations far apart)."""
    n = len(base_T_tcp)
    k = 1
    for k in range(1, max(1, n // 4) + 1):
        angles = rotation_angles(np.swapaxes(base_T_tcp[:-k, :3, :3], 1, 2) @ base_T_tcp[k:, :3, :3])
        if np.degrees(np.median(angles)) >= START_MOTION_DEG:
            break
    return [(i, i + k) for i in range(n - k)]


def amend(first: CalibrationResult, reason: str, warnings: list[str] | None,
          time_offset: tuple[float | None, float] | None = None) -> CalibrationResult:
    """``first`` with the formulation's reason, more warnings and a clock offset ``(d [s], 1-sigma)``."""

    changes: dict[str, Any] = {"formulation_reason": reason, "warnings": list(first.warnings) + list(warnings or [])}
    if time_offset is not None and time_offset[0] is not None:
        changes.update(time_offset=time_offset[0], time_offset_std=time_offset[1])
    return dataclasses.replace(first, **changes)


def _scalar(values: gtsam.Values, covs: dict[int, np.ndarray], key: int) -> tuple[float, float]:
    return float(values.atDouble(key)), float(np.sqrt(max(covs[key][0, 0], 0.0)))


def _result_axxb(first: CalibrationResult, joint: Joint, reason: str, warnings: list[str] | None) -> CalibrationResult:
    """The AX=XB result with a scale: the hand-eye and scale of the joint solve, the rest re-derived."""

    covs = joint_covariances(joint, [HAND_EYE_KEY, SCALE_KEY], corrected=False)
    scale, scale_std = _scalar(joint.values, covs, SCALE_KEY)
    sigma_rot, sigma_tra = joint.weighting.implied_sigmas(joint.values)
    return dataclasses.replace(
        first, hand_eye=joint.values.atPose3(HAND_EYE_KEY), covariance_hand_eye=covs[HAND_EYE_KEY],
        weighting_history=list(first.weighting_history) + list(joint.weighting.history),
        sigma_rot=sigma_rot, sigma_tra=sigma_tra, noise_components=joint.weighting.sigmas_by_component,
        scale=scale, scale_std=scale_std, formulation_reason=reason, initializer="andreff-scaled",
        warnings=list(first.warnings) + list(warnings or []),
        converged=first.converged and joint.weighting.converged,
    )


def _all_residuals(start: Start, joint: Joint) -> np.ndarray:
    """The paper's errors ``[theta, O_tra]`` (n, 2) of every station at the joint solution, outliers included.

    A station left out of the drift model takes the robot-world pose of the nearest station kept.
    """
    values, keep, stream = joint.values, start.keep, start.stream
    kept = np.flatnonzero(keep)
    nearest = kept[np.clip(np.searchsorted(kept, np.arange(len(keep))), 0, len(kept) - 1)]
    earlier = kept[np.clip(np.searchsorted(kept, np.arange(len(keep))) - 1, 0, len(kept) - 1)]
    nearest = np.where(np.abs(earlier - np.arange(len(keep))) < np.abs(nearest - np.arange(len(keep))), earlier,
                       nearest)
    slot = {int(k): q for q, k in enumerate(kept)}
    keys = joint.robot_world_keys
    Z = np.array([values.atPose3(keys[slot[int(k)]] if len(keys) > 1 else keys[0]).matrix() for k in nearest])
    F = start.fixed if not values.exists(SCALE_KEY) else scale_translations(start.fixed, values.atDouble(SCALE_KEY))
    M = start.base_T_tcp
    if stream is not None and values.exists(OFFSET_KEY):
        M = timing.interpolate(stream.robot_stamps, stream.robot_poses,
                               stream.camera_stamps - values.atDouble(OFFSET_KEY), extrapolate=True)[0]
    X = values.atPose3(HAND_EYE_KEY).matrix()
    return metric_errors(Z @ F @ se3_inv(X), M)


def joint_result(start: Start, joint: Joint, formulation: str, reason: str) -> CalibrationResult:
    """The result of a joint solve (AX=ZB or drift) on the stations ``start.keep`` of ``start.first``."""
    values, weighting, first = joint.values, joint.weighting, start.first
    drift = formulation == "drift"
    z0 = joint.robot_world_keys[0]
    scalars = [k for k in (SCALE_KEY, OFFSET_KEY) if values.exists(k)]
    corrected = not drift and sum(t.size for t in weighting.terms) <= uncertainty.KR_MAX_STATIONS
    covs = joint_covariances(joint, [HAND_EYE_KEY, z0, *scalars], corrected)
    sigma_rot, sigma_tra = implied_sigmas(joint)
    components = dict(weighting.sigmas_by_component)
    if drift and SCALE_KEY in scalars:  # the walk's translation was in camera units
        components["drift.tra"] *= values.atDouble(SCALE_KEY)
    track = np.array([values.atPose3(k).matrix() for k in joint.robot_world_keys]) if drift else np.zeros((0, 4, 4))
    scale = _scalar(values, covs, SCALE_KEY) if SCALE_KEY in scalars else (1.0, None)
    time_offset = _scalar(values, covs, OFFSET_KEY) if OFFSET_KEY in scalars else start.time_offset
    return CalibrationResult(
        hand_eye=values.atPose3(HAND_EYE_KEY),
        robot_world=values.atPose3(z0),
        sigma_rot=sigma_rot,
        sigma_tra=sigma_tra,
        weighting_history=list(first.weighting_history) + list(weighting.history),
        covariance_hand_eye=covs[HAND_EYE_KEY],
        covariance_robot_world=covs[z0],
        residuals=_all_residuals(start, joint),
        formulation=formulation,
        setup=start.options.setup,
        initializer="andreff-scaled" if start.options.scale == "estimate" else first.initializer,
        initial_costs=first.initial_costs,
        converged=first.converged and weighting.converged,
        warnings=list(first.warnings) + list(start.warnings),
        sigmas_estimated=True,
        noise_model=first.noise_model,
        noise_components=components,
        model_selection=first.model_selection,
        inliers=start.keep,
        scale=scale[0],
        scale_std=scale[1],
        time_offset=None if time_offset is None else time_offset[0],
        time_offset_std=None if time_offset is None else time_offset[1],
        formulation_reason=reason,
        robot_world_track=track,
    )
