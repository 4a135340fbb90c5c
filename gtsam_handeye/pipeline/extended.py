"""Calibration beyond a metric camera in a fixed world: unknown scale, a drifting world, another clock.

Frames and the model (a scale, a per-station robot-world pose on a random walk, the robot stream at
the camera stamp minus a clock offset, each a variable of one graph; the drift's walk and the stamps'
jitter variance components re-estimated with the sensors'): :mod:`gtsam_handeye.pipeline.joint`.

The pipeline (:func:`calibrate_extended`): a closed-form start with scale (Andreff et al. 2001,
:func:`~gtsam_handeye.start.initialization_scale.andreff_scaled`, on the motions between neighbouring stations);
the standard robust calibration on the sensor poses scaled by it (AX=ZB, or AX=XB when the world may
drift: motions between neighbours do not see a slow drift), which gives the noise model, the outliers and
the start; then the joint solve of every unknown on the inliers.

``formulation="auto"`` fits the AX=ZB and the drift model and keeps the one with the higher evidence (the
Laplace approximation of the marginal likelihood of the stations, ``log L - log det(N)/2 + p log(2 pi)/2``
with N the information of all the unknowns, penalised by ``log(6 n)`` per variance component, as BIC);
when the drift model wins and the camera is metric, AX=XB is kept instead if the drift per step exceeds
a station's noise (per axis, in rotation and in translation): only neighbouring stations then share a
world, which is what AX=XB's motions assume. With a scale the drift model is kept (the drift in AX=XB's
motions would bias the scale low, as errors in the variables: measured 1.66 for 2).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import gtsam
import numpy as np

from gtsam_handeye.covariance import uncertainty
from gtsam_handeye.factors.factories import fixed_T_mounted as fixed_T_mounted_of
from gtsam_handeye.factors.factories import motion_pairs, mounted_motion, tcp_motion
from gtsam_handeye.geometry import timing
from gtsam_handeye.geometry.poses import rotation_angles, se3_inv
from gtsam_handeye.geometry.residuals import metric_errors, scale_translations
from gtsam_handeye.pipeline.joint import (
    HAND_EYE_KEY,
    OFFSET_KEY,
    SCALE_KEY,
    Joint,
    Stream,
    implied_sigmas,
    joint_covariances,
    solve_axxb_scaled,
    solve_joint,
)
from gtsam_handeye.results import CalibrationResult, WeightingRound
from gtsam_handeye.start import initialization_scale
from gtsam_handeye.weighting import variance


def check_options(noise: str, sigmas: Any, robust: Any, camera_covariances: Any, initial: Any,
                    start_sigmas: Any) -> None:
    """Refuse what a scale, drift or "auto" formulation does not take (it needs the Gaussian noise models)."""
    given = {"sigmas": sigmas, "camera_covariances": camera_covariances, "initial": initial,
             "start_sigmas": start_sigmas}
    if noise == "paper":
        raise ValueError("scale='estimate' and formulation 'drift' / 'auto' need a Gaussian noise model: pass "
                         "noise='auto' (or a model name), not 'paper'")
    if not (robust is None or robust == "auto"):
        raise ValueError("scale='estimate' and formulation 'drift' / 'auto' reject outliers themselves: pass "
                         "robust='auto' or None, not a robust kernel")
    for name, value in given.items():
        if value is not None:
            raise ValueError(f"{name} is not used with scale='estimate' or formulation 'drift' / 'auto': leave it "
                             "out (the start and the noise come from the data)")


def calibrate_extended(
    calibrate: Callable[..., CalibrationResult],
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    formulation: str,
    setup: str,
    robust: Any,
    pairs: Any,
    max_rounds: int,
    progress: Callable[[WeightingRound], None] | None,
    noise: str,
    scale: str,
    stream: Stream | None = None,
    warnings: list[str] | None = None,
) -> CalibrationResult:
    """:func:`gtsam_handeye.calibrate` with a scale, a drifting world or a robot stream (module docstring).

    Args:
        calibrate: the standard calibration (``gtsam_handeye.calibrate``), for the start.
        base_T_tcp: (n, 4, 4) robot readings at the stations [m] (with a stream: at its start offset).
        cam_T_target: (n, 4, 4) the camera's poses of the target (or of the VO map) [m or camera units].
        formulation: "AX=ZB", "AX=XB", "drift" or "auto".
        setup: "eye_in_hand" or "eye_to_hand".
        robust, pairs, max_rounds, progress, noise: as :func:`gtsam_handeye.calibrate`.
        scale: "metric" or "estimate".
        stream: the robot stream for a clock offset.
        warnings: messages to pass on (e.g. the stations left out of a stream).
    """
    estimate_scale = scale == "estimate"
    n = len(base_T_tcp)
    if formulation != "AX=XB" and isinstance(pairs, str) and pairs == "consecutive":
        pairs = start_pairs(base_T_tcp)  # a stream's neighbours barely rotate: longer motions for the start
    ij = motion_pairs(n, pairs)
    fixed = fixed_T_mounted_of(cam_T_target, setup)
    scale0, initializer = None, None
    if estimate_scale:
        i, j = np.array(ij).T
        _, scale0 = initialization_scale.andreff_scaled(tcp_motion(base_T_tcp[i], base_T_tcp[j]),
                                                        mounted_motion(cam_T_target[i], cam_T_target[j], setup))
        initializer = "andreff-scaled"
    metric_cam = cam_T_target if scale0 is None else scale_translations(cam_T_target, scale0)
    first_formulation = "AX=ZB" if formulation == "AX=ZB" else "AX=XB"
    first = calibrate(base_T_tcp, metric_cam, formulation=first_formulation, setup=setup, robust=robust, pairs=pairs,
                      max_rounds=max_rounds, progress=progress, noise=noise)
    model = first.noise_model
    if model not in variance.MODELS:
        raise ValueError(f"scale, drift and clock offset need a Gaussian noise model, got {model!r}: pass noise='auto'")
    camera_frame = "mounted" if setup == "eye_in_hand" else "fixed"
    if first_formulation == "AX=ZB":
        keep = first.inliers.copy()
    else:
        keep = np.zeros(n, dtype=bool)
        for (a, b), ok in zip(first.motion_pairs, first.inliers):
            keep[[a, b]] |= bool(ok)
    kept = np.flatnonzero(keep)
    sub_stream = None
    if stream is not None:
        sub_stream = Stream(stream.robot_stamps, stream.robot_poses, stream.camera_stamps[kept], stream.offset,
                            stream.estimate)
    steps = np.diff(kept).astype(float)
    if stream is not None:
        period = float(np.median(np.diff(stream.camera_stamps))) if n > 1 else 1.0
        steps = np.maximum(np.diff(stream.camera_stamps[kept]) / period, 1e-3)
    X1 = first.hand_eye.matrix()
    common: dict[str, Any] = {"model": model, "start_sigmas": first.noise_components, "camera_frame": camera_frame,
                              "scale0": scale0, "stream": sub_stream, "max_rounds": max_rounds, "progress": progress}
    B, F = base_T_tcp[kept], fixed[kept]
    reason = ""
    candidates: dict[str, Joint] = {}
    if formulation in ("AX=ZB", "auto"):
        candidates["AX=ZB"] = solve_joint(B, F, X1, drift=False, **common)
    if formulation in ("drift", "auto"):
        candidates["drift"] = solve_joint(B, F, X1, drift=True, steps=steps, **common)
    chosen = formulation
    if formulation == "auto":
        chosen, reason = _choose(candidates, first, n)
        if chosen == "AX=ZB":  # the noise model and the outliers of the stations, not of AX=XB's motions
            zb = candidates["AX=ZB"]
            s1 = zb.values.atDouble(SCALE_KEY) if zb.values.exists(SCALE_KEY) else None
            first = calibrate(base_T_tcp, cam_T_target if s1 is None else scale_translations(cam_T_target, s1),
                              formulation="AX=ZB", setup=setup, robust=robust, max_rounds=max_rounds,
                              progress=progress, noise=noise)
            keep = first.inliers.copy()
            kept = np.flatnonzero(keep)
            common.update(model=first.noise_model, start_sigmas=first.noise_components, scale0=s1)
            if stream is not None:
                common["stream"] = Stream(stream.robot_stamps, stream.robot_poses, stream.camera_stamps[kept],
                                          zb.values.atDouble(OFFSET_KEY) if zb.values.exists(OFFSET_KEY)
                                          else stream.offset, stream.estimate)
            candidates["AX=ZB"] = solve_joint(base_T_tcp[kept], fixed[kept], first.hand_eye.matrix(), drift=False,
                                              **common)
    if chosen == "AX=XB":
        joint = solve_axxb_scaled(first, base_T_tcp, cam_T_target, setup, scale0, model, camera_frame, max_rounds,
                                  progress) if scale0 is not None else None
        if joint is None and stream is None:
            return amend(first, reason=reason, warnings=warnings)
        if joint is None:  # AX=XB with a stream: the offset is the one given
            return amend(first, reason=reason, warnings=warnings, time_offset=(stream.offset if stream else None, 0.0))
        return amend(_result_axxb(first, joint, reason, warnings), reason, None,
                     None if stream is None else (stream.offset, 0.0))
    joint = candidates[chosen]
    return _result(first, joint, chosen, setup, reason, initializer, warnings, keep,
                   None if stream is None else (stream.offset, 0.0), base_T_tcp, fixed, stream)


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


def _choose(candidates: dict[str, Joint], first: CalibrationResult, n: int) -> tuple[str, str]:
    """The formulation ``auto`` keeps, and why (the rule: module docstring)."""
    zb, dr = candidates["AX=ZB"], candidates["drift"]
    penalty = np.log(6 * n) * (len(dr.weighting.labels) - len(zb.weighting.labels))
    gain = 2.0 * (dr.log_evidence - zb.log_evidence)
    if gain <= penalty:
        return "AX=ZB", (f"AX=ZB: a drifting world does not explain the data better (2 x log-evidence gain "
                         f"{gain:.1f} <= BIC penalty {penalty:.1f})")
    drift = dr.weighting.sigmas_by_component
    step = np.array([drift["drift.rot"], drift["drift.tra"]])
    if dr.values.exists(SCALE_KEY):
        step[1] *= dr.values.atDouble(SCALE_KEY)  # the walk's translation is in camera units
    station = np.array(implied_sigmas(dr)) / np.sqrt(3.0)  # per axis
    walk = (f"drift {np.rad2deg(step[0]):.3g} deg, {step[1] * 1e3:.3g} mm per step and axis; 2 x log-evidence "
            f"gain {gain:.1f} > BIC penalty {penalty:.1f}")
    if np.all(step > station) and not dr.values.exists(SCALE_KEY):
        return "AX=XB", (f"AX=XB: the world drifts by more per step than a station's noise ({walk}; stations "
                         f"{np.rad2deg(station[0]):.3g} deg, {station[1] * 1e3:.3g} mm): only neighbouring "
                         "stations share a world, which AX=XB's motions use")
    why = ("with a scale, AX=XB's motions would bias it" if dr.values.exists(SCALE_KEY) and np.all(step > station)
           else "neighbouring stations share a world within their noise")
    return "drift", f"drift: the world drifts ({walk}); {why}"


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


def _all_residuals(joint: Joint, keep: np.ndarray, base_T_tcp: np.ndarray, fixed: np.ndarray,
                   stream: Stream | None) -> np.ndarray:
    """The paper's errors ``[theta, O_tra]`` (n, 2) of every station at the joint solution, outliers included.

    A station left out of the drift model takes the robot-world pose of the nearest station kept.
    """
    values = joint.values
    kept = np.flatnonzero(keep)
    nearest = kept[np.clip(np.searchsorted(kept, np.arange(len(keep))), 0, len(kept) - 1)]
    earlier = kept[np.clip(np.searchsorted(kept, np.arange(len(keep))) - 1, 0, len(kept) - 1)]
    nearest = np.where(np.abs(earlier - np.arange(len(keep))) < np.abs(nearest - np.arange(len(keep))), earlier,
                       nearest)
    slot = {int(k): q for q, k in enumerate(kept)}
    keys = joint.robot_world_keys
    Z = np.array([values.atPose3(keys[slot[int(k)]] if len(keys) > 1 else keys[0]).matrix() for k in nearest])
    F = fixed if not values.exists(SCALE_KEY) else scale_translations(fixed, values.atDouble(SCALE_KEY))
    M = base_T_tcp
    if stream is not None and values.exists(OFFSET_KEY):
        M = timing.interpolate(stream.robot_stamps, stream.robot_poses,
                               stream.camera_stamps - values.atDouble(OFFSET_KEY), extrapolate=True)[0]
    X = values.atPose3(HAND_EYE_KEY).matrix()
    return metric_errors(Z @ F @ se3_inv(X), M)


def _result(first: CalibrationResult, joint: Joint, formulation: str, setup: str, reason: str,
            initializer: str | None, warnings: list[str] | None, keep: np.ndarray,
            time_offset: tuple[float, float] | None, base_T_tcp: np.ndarray, fixed: np.ndarray,
            stream: Stream | None) -> CalibrationResult:
    """The result of a joint solve (AX=ZB or drift) on the stations ``keep`` of the ``first`` calibration."""
    values, weighting = joint.values, joint.weighting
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
    residuals = _all_residuals(joint, keep, base_T_tcp, fixed, stream)
    scale = _scalar(values, covs, SCALE_KEY) if SCALE_KEY in scalars else (1.0, None)
    if OFFSET_KEY in scalars:
        time_offset = _scalar(values, covs, OFFSET_KEY)
    return CalibrationResult(
        hand_eye=values.atPose3(HAND_EYE_KEY),
        robot_world=values.atPose3(z0),
        sigma_rot=sigma_rot,
        sigma_tra=sigma_tra,
        weighting_history=list(first.weighting_history) + list(weighting.history),
        covariance_hand_eye=covs[HAND_EYE_KEY],
        covariance_robot_world=covs[z0],
        residuals=residuals,
        formulation=formulation,
        setup=setup,
        initializer=initializer or first.initializer,
        initial_costs=first.initial_costs,
        converged=first.converged and weighting.converged,
        warnings=list(first.warnings) + list(warnings or []),
        sigmas_estimated=True,
        noise_model=first.noise_model,
        noise_components=components,
        model_selection=first.model_selection,
        inliers=keep,
        scale=scale[0],
        scale_std=scale[1],
        time_offset=None if time_offset is None else time_offset[0],
        time_offset_std=None if time_offset is None else time_offset[1],
        formulation_reason=reason,
        robot_world_track=track,
    )
