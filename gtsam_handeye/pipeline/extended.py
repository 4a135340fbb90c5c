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

``formulation="auto"`` (docs/streams.md) keeps the AX=ZB model, the drift model or AX=XB by the evidence,
cheaply when one model already explains the data. With a metric camera it first computes the drift's
moment estimates at the AX=ZB closed form's hand-eye (:func:`~gtsam_handeye.pipeline.drift_score.walk_moments`,
O(n)): per step above :data:`WALK_MARGIN` times the stations' noise in rotation and translation, the drift
is evident and AX=XB is kept when the estimates at the AX=XB start's hand-eye confirm it, nothing else
fitted. Otherwise it fits AX=ZB (what ``formulation="AX=ZB"`` gives) and computes the score test of a
drifting world (:mod:`gtsam_handeye.pipeline.drift_score`), first at the isotropic model's fit of every
station (with a scale: held at the closed form's, its Jacobian projected out), then, if that may keep
AX=ZB, at the model the noise choice keeps (with a scale: at the joint AX=ZB solution): a gain of at most
:data:`SCORE_SHARE` of the drift model's BIC penalty keeps AX=ZB, the drift model never fitted; a drift
the first test finds skips the rest of the AX=ZB calibration (the richer noise models of a drifting
world take 10-20 rounds each). A gain above the penalty with the drift's moment estimates per step above
:data:`WALK_MARGIN` times the stations' noise keeps AX=XB, likewise.
Otherwise both models are fitted on the same stations and the one with the higher evidence is kept (the
Laplace approximation of the marginal likelihood of the stations, ``log L - log det(N)/2 + p log(2 pi)/2``
with N the information of all the unknowns, penalised by ``log(6 n)`` per variance component, as BIC);
when the drift model wins and the camera is metric, AX=XB is kept instead if the drift per step exceeds
a station's noise (per axis, in rotation and in translation): only neighbouring stations then share a
world, which is what AX=XB's motions assume. With a scale the drift model is kept (the drift in AX=XB's
motions would bias the scale low, as errors in the variables: measured 1.66 for 2).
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
from gtsam_handeye.factors.terms import StationTerm
from gtsam_handeye.geometry import timing
from gtsam_handeye.geometry.poses import rotation_angles, se3_inv, to_pose3
from gtsam_handeye.geometry.residuals import metric_errors, scale_translations
from gtsam_handeye.pipeline import standard
from gtsam_handeye.pipeline.drift_score import DriftScore, drift_score, walk_moments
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
from gtsam_handeye.weighting import fitting, variance
from gtsam_handeye.weighting.components import VarianceComponents

#: ``formulation="auto"`` keeps AX=ZB without fitting the drift model when the score test's gain is at most
#: this share of the drift model's BIC penalty. The gain over-estimates the fitted models' evidence gain
#: (measured, bench_vo's set-up: a drift of 0.1-0.2 mm per frame gives 31-194 x the penalty where the fitted
#: models' evidence gains 9-36 x it); no-drift recordings of 100-300 frames give 0-0.9 x (one with rotations
#: nearly about one axis 6-12 x: both models are then fitted).
SCORE_SHARE = 1.0
#: The fewest stations the score test decides on (fewer: both models are fitted).
MIN_SCORE_STATIONS = 8
#: ``formulation="auto"`` keeps AX=XB without fitting the drift model when the score test shows a drift and
#: its moment estimates per step exceed this many times the stations' noise, in rotation and translation
#: (the rule after the fit asks for 1 x; the moment estimates are rougher).
WALK_MARGIN = 1.5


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
    """The joint calibration (module docstring): a scale, a drifting world, a robot stream, or "auto".

    Args:
        base_T_tcp: (n, 4, 4) robot readings at the stations [m] (with a stream: at its start offset), checked.
        cam_T_target: (n, 4, 4) the camera's poses of the target (or of the VO map) [m or camera units], checked.
        options: the checked options (``options.pipeline == "joint"``).
        stream: the robot stream for a clock offset, or None.
        warnings: the data's warnings, for the result.
    """
    if options.formulation == "auto":
        return _auto(base_T_tcp, cam_T_target, options, stream, warnings)
    start = first_calibration(base_T_tcp, cam_T_target, options, stream, warnings)
    if options.formulation == "AX=XB":
        return _axxb(start, "")
    joint = solve_joint(start.base_T_tcp[start.kept], start.fixed[start.kept], start.first.hand_eye.matrix(),
                        _common(start), drift=options.formulation == "drift", steps=_steps(start))
    return _result(start, joint, options.formulation, "")


def first_calibration(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions,
                      stream: Stream | None, warnings: list[str], screen: Screen | None = None) -> Start:
    """The closed-form scale (Andreff et al.) and the standard calibration of the scaled sensor poses.

    AX=ZB for ``formulation="AX=ZB"``, else AX=XB on the start's motions (:func:`start_pairs`): motions
    between neighbours do not see a slow drift. ``screen``: ``formulation="auto"``'s first AX=ZB fit of
    these stations (``_screen``, the same options), continued instead of computed again.
    """
    n = len(base_T_tcp)
    pairs, scale0, metric_cam = (screen.pairs, screen.scale0, screen.metric_cam) if screen is not None else \
        _scaled_stations(base_T_tcp, cam_T_target, options)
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
    elif screen is not None:
        first = _screened_axzb(screen, first_options, [])
    else:
        first = standard.solve(base_T_tcp, metric_cam, first_options, []).result
    if first.noise_model not in variance.MODELS:
        raise ValueError(f"scale, drift and clock offset need a Gaussian noise model, got {first.noise_model!r}: "
                         "pass `noise='auto'`")
    return Start(base_T_tcp, cam_T_target, fixed_T_mounted_of(cam_T_target, options.setup), options, stream,
                 warnings, first, _kept(first, n), scale0, stages)


def _scaled_stations(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions,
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


def _steps(start: Start) -> np.ndarray:
    """The random walk's length between neighbouring kept stations: frames (camera periods with a stream)."""
    kept = start.kept
    if start.stream is None:
        return np.diff(kept).astype(float)
    stamps = start.stream.camera_stamps
    period = float(np.median(np.diff(stamps))) if len(stamps) > 1 else 1.0
    return np.maximum(np.diff(stamps[kept]) / period, 1e-3)


def _common(start: Start) -> JointSettings:
    """The settings every joint solve of ``start`` shares (:func:`~gtsam_handeye.pipeline.joint.solve_joint`)."""
    stream = start.stream
    sub = None if stream is None else Stream(stream.robot_stamps, stream.robot_poses,
                                             stream.camera_stamps[start.kept], stream.offset, stream.estimate)
    return JointSettings(start.first.noise_model, start.first.noise_components, start.options.camera_frame,
                         start.scale0, sub, start.options.max_rounds, start.options.progress)


def _axxb(start: Start, reason: str) -> CalibrationResult:
    """The AX=XB result: the first calibration, with the scale a variable of the inliers' motions."""
    first, o = _honest(start), start.options
    if start.scale0 is None:
        return amend(first, reason, start.warnings, start.time_offset)
    settings = JointSettings(first.noise_model, first.noise_components, o.camera_frame, start.scale0, None,
                             o.max_rounds, o.progress)
    joint = solve_axxb_scaled(first, start.base_T_tcp, start.cam_T_target, o.setup, settings)
    return amend(_result_axxb(first, joint, reason, start.warnings), reason, None, start.time_offset)


@dataclass
class _Kept:
    """The AX=ZB model of ``formulation="auto"``: its result (None until needed) and the score test of a drift
    at its solution (None where it does not apply)."""

    result: CalibrationResult | None
    test: DriftScore | None


@dataclass
class Screen:
    """``formulation="auto"``'s first AX=ZB fit: what :func:`first_calibration` starts the standard AX=ZB
    calibration of the (scaled) stations with, and the score test of a drift there.

    Attributes:
        pairs: the start's motion pairs; scale0: the closed-form scale (None: metric); metric_cam: (n, 4, 4) the
            camera poses scaled by it (``_scaled_stations``).
        problem: the standard AX=ZB problem of the scaled stations; start: its closed-form start.
        fit: the first Gaussian fit of every station from the start: the isotropic model's when the noise model
            is chosen (``noise="auto"``, whose richer models wait for ``_plain``), else the plain fit.
        test: the score test at ``fit`` (with the scale projected out), or None where it does not apply.
    """

    pairs: str | Sequence[tuple[int, int]]
    scale0: float | None
    metric_cam: np.ndarray
    problem: standard.Problem
    start: standard.Start
    fit: fitting.Fit
    test: DriftScore | None


def _auto(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions, stream: Stream | None,
          warnings: list[str]) -> CalibrationResult:
    """``formulation="auto"`` (module docstring): the score test at the AX=ZB solution keeps AX=ZB, or with the
    drift's moment estimates AX=XB, without fitting the drift model; else the AX=ZB and the drift model of the
    same stations are fitted and the one of higher evidence kept."""
    start = _evident_drift(base_T_tcp, cam_T_target, options, warnings) if options.scale == "metric" and \
        stream is None else None
    reason = "" if start is None else _axxb_reason(start, None, _penalty(len(base_T_tcp)))
    if start is not None and reason:
        return _axxb(start, reason)
    zb = options.replaced(formulation="AX=ZB")
    kept = (_metric_axzb(base_T_tcp, cam_T_target, zb, warnings) if options.scale == "metric" and stream is None
            else _joint_axzb(base_T_tcp, cam_T_target, zb, stream, warnings))
    penalty = _penalty(len(base_T_tcp))
    reason = "" if kept.test is None or kept.result is None else _axzb_reason(kept.test, penalty)
    if reason:
        assert kept.result is not None
        return dataclasses.replace(kept.result, formulation_reason=reason)
    start = start or first_calibration(base_T_tcp, cam_T_target, options, stream, warnings)
    reason = "" if kept.test is None else _axxb_reason(start, kept.test, penalty)
    if reason:
        return _axxb(start, reason)
    B, F = start.base_T_tcp[start.kept], start.fixed[start.kept]
    X1 = start.first.hand_eye.matrix()
    candidates = {"AX=ZB": solve_joint(B, F, X1, _common(start), drift=False),
                  "drift": solve_joint(B, F, X1, _common(start), drift=True, steps=_steps(start))}
    chosen, reason = _choose(candidates, start.first, len(start.base_T_tcp))
    if chosen == "AX=XB":
        return _axxb(start, reason)
    if chosen == "drift":
        return _result(start, candidates["drift"], "drift", reason)
    result = kept.result or _axzb_result(base_T_tcp, cam_T_target, zb, stream, warnings)
    return dataclasses.replace(result, formulation_reason=reason)  # the stations' own noise and outliers


def _axzb_result(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, zb: CalibrationOptions, stream: Stream | None,
                 warnings: list[str]) -> CalibrationResult:
    """What ``formulation="AX=ZB"`` gives (``zb``: its options): the standard calibration, or the joint AX=ZB
    solve with a scale or a stream."""
    if zb.scale == "metric" and stream is None:
        return standard.solve(base_T_tcp, cam_T_target, zb, warnings).result
    result = _joint_axzb(base_T_tcp, cam_T_target, zb, stream, warnings, screened=False).result
    assert result is not None
    return result


def _penalty(n: int) -> float:
    """The BIC penalty of the drift model's two components for n stations: ``2 log(6 n)``."""
    return 2.0 * float(np.log(6 * n))


def _may_keep(test: DriftScore | None, n: int) -> bool:
    """Whether the score test may keep AX=ZB: it applies and its gain is at most :data:`SCORE_SHARE` of the
    drift model's BIC penalty."""
    return test is not None and test.gain <= SCORE_SHARE * _penalty(n)


def _screen(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, zb: CalibrationOptions) -> Screen:
    """The first AX=ZB fit of every station (``Screen``; ``zb``: the AX=ZB options, with the scale
    option) and the score test of a drift there.

    A drift the isotropic model's test finds is not hidden by a richer model: the score test at the model
    the noise choice keeps is computed (``_plain``) only when this one may keep AX=ZB, so that on a
    drifting world the richer models of the AX=ZB stations (measured: 0.2-0.4 s of 200 stations, 10-20
    rounds each) are never fitted.
    """
    pairs, scale0, metric_cam = _scaled_stations(base_T_tcp, cam_T_target, zb)
    options = zb.replaced(scale="metric", pairs=pairs, time_offset=None)
    p = standard.problem(base_T_tcp, metric_cam, options)
    start = standard.closed_form_start(p, options)
    first = (fitting.fit(p.term, "isotropic", start.values, options) if options.noise == "auto"
             else fitting.solve_plain(p.term, start.values, options))
    nuisance = None if scale0 is None else _scale_jacobian(first.values, options, base_T_tcp, cam_T_target, scale0)
    test = _score(first.weighting, first.values, len(base_T_tcp), None, nuisance)
    return Screen(pairs, scale0, metric_cam, p, start, first, test)


def _scale_jacobian(values: gtsam.Values, options: CalibrationOptions, base_T_tcp: np.ndarray,
                    cam_T_target: np.ndarray, scale: float) -> np.ndarray:
    """(n, 6, 1) the AX=ZB station residuals' Jacobian in the camera's scale at ``values`` and ``scale``."""
    k = options.keys
    term = StationTerm(k.hand_eye, k.robot_world, base_T_tcp, fixed_T_mounted_of(cam_T_target, options.setup),
                       "gaussian", SCALE_KEY)
    poses = [values.atPose3(k.hand_eye).matrix(), values.atPose3(k.robot_world).matrix(), np.array([scale])]
    H = term.residual(poses, True)[1]
    assert H is not None
    return H[2]


def _plain(screen: Screen, options: CalibrationOptions) -> fitting.Fit:
    """The plain fit of every station with the noise model of ``options`` (the robust pipeline's first step),
    continued from the screen's first fit."""
    if options.noise != "auto":
        return screen.fit
    return fitting.fit_auto(screen.problem.term, screen.start.values, options, simple=screen.fit)


def _screened_axzb(screen: Screen, options: CalibrationOptions, warnings: list[str],
                   plain: fitting.Fit | None = None) -> CalibrationResult:
    """The standard AX=ZB calibration of the screen's stations (what ``standard.solve`` gives, to the bit),
    from its first fit (``plain``: the plain fit if the caller has it)."""
    p, start = screen.problem, screen.start
    solved = standard.fit(p, start.values, options, plain or _plain(screen, options), start.candidates)
    return standard.result(p, start, solved, standard.covariances(p, solved, options), options, warnings)


def _metric_axzb(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, zb: CalibrationOptions,
                 warnings: list[str]) -> _Kept:
    """The standard AX=ZB calibration (``zb``: its options) and the score test at its plain fit of every
    station (the robust pipeline's first step); the calibration is finished only when the test may keep it
    (``_screen``: first the isotropic model's test)."""
    n = len(base_T_tcp)
    screen = _screen(base_T_tcp, cam_T_target, zb)
    if not _may_keep(screen.test, n):
        return _Kept(None, screen.test)
    plain = _plain(screen, zb)
    test = screen.test if plain is screen.fit else _score(plain.weighting, plain.values, n, None)
    if not _may_keep(test, n):
        return _Kept(None, test)
    result = _screened_axzb(screen, zb, warnings, plain)
    return _Kept(result, test if result.inliers.all() else None)


def _joint_axzb(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, zb: CalibrationOptions, stream: Stream | None,
                warnings: list[str], screened: bool = True) -> _Kept:
    """What ``formulation="AX=ZB"`` gives with a scale or a stream (the joint AX=ZB solve), and the score test
    at its solution (when every station is an inlier). Without a stream (``screened``) the score test at the
    first fit of the scaled stations (``_screen``) comes first: when it may not keep AX=ZB, neither is
    computed (the result None)."""
    screen = _screen(base_T_tcp, cam_T_target, zb) if screened and stream is None else None
    if screen is not None and not _may_keep(screen.test, len(base_T_tcp)):
        return _Kept(None, screen.test)
    start = first_calibration(base_T_tcp, cam_T_target, zb, stream, warnings, screen)
    joint = solve_joint(start.base_T_tcp[start.kept], start.fixed[start.kept], start.first.hand_eye.matrix(),
                        _common(start), drift=False)
    result = _result(start, joint, "AX=ZB", "")
    test = _score(joint.weighting, joint.values, len(base_T_tcp), stream) if result.inliers.all() else None
    return _Kept(result, test)


def _score(weighting: VarianceComponents, values: gtsam.Values, n: int, stream: Stream | None,
           nuisance: np.ndarray | None = None) -> DriftScore | None:
    """The score test of a drifting world at an AX=ZB solution of all n stations, or None when it does not
    apply (fewer than :data:`MIN_SCORE_STATIONS` stations, or not one batched station term). ``nuisance``:
    as :func:`~gtsam_handeye.pipeline.drift_score.drift_score`."""
    terms, theta = weighting.terms, weighting.variances
    if len(terms) != 1 or terms[0].size != n or n < MIN_SCORE_STATIONS or theta is None:
        return None
    return drift_score(terms[0], values, weighting.groups, theta, weighting.camera_frame, _frame_steps(n, stream),
                       nuisance)


def _frame_steps(n: int, stream: Stream | None) -> np.ndarray:
    """The walk's length between neighbouring stations: 1 frame, or the camera stamps' gaps in camera periods."""
    if stream is None:
        return np.ones(n - 1)
    period = float(np.median(np.diff(stream.camera_stamps)))
    return np.maximum(np.diff(stream.camera_stamps) / period, 1e-3)


def _axzb_reason(test: DriftScore, penalty: float) -> str:
    """Why AX=ZB is kept without fitting the drift model ("" unless the gain is at most :data:`SCORE_SHARE` of
    the penalty)."""
    if test.gain > SCORE_SHARE * penalty:
        return ""
    return (f"AX=ZB: a drifting world does not explain the data better (the score test at the AX=ZB solution: "
            f"2 x log-evidence gain at most {test.gain:.1f} <= BIC penalty {SCORE_SHARE * penalty:.1f}; the "
            "drift model was not fitted)")


def _evident_drift(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions,
                   warnings: list[str]) -> Start | None:
    """The AX=XB start (:func:`first_calibration`) when the drift is evident before any AX=ZB fit, else None:
    the drift's moment estimates per step at the AX=ZB closed form's hand-eye above :data:`WALK_MARGIN` times
    the stations' noise in rotation and in translation (a drift that plain needs no score test: measured,
    such drifts give score gains of hundreds to thousands of times the penalty). AX=XB is kept when the
    estimates at the start's hand-eye confirm it (``_axxb_reason``)."""
    n = len(base_T_tcp)
    if n < MIN_SCORE_STATIONS:
        return None
    zb = options.replaced(formulation="AX=ZB")
    p = standard.problem(base_T_tcp, cam_T_target, zb)
    tcp_T_mounted0 = standard.closed_form_start(p, zb).values.atPose3(zb.keys.hand_eye).matrix()
    step, station = walk_moments(base_T_tcp, tcp_T_mounted0, p.fixed_T_mounted, np.ones(n - 1))
    if not np.all(step > WALK_MARGIN * station):
        return None
    return first_calibration(base_T_tcp, cam_T_target, options, None, warnings)


def _axxb_reason(start: Start, test: DriftScore | None, penalty: float) -> str:
    """Why AX=XB is kept without fitting the drift model ("" unless conclusive): the score test's gain above
    the penalty (``test`` None: not computed, the drift evident from the moments, ``_evident_drift``),
    and the drift's moment estimates per step above :data:`WALK_MARGIN` times the stations' noise in rotation
    and in translation (:func:`~gtsam_handeye.pipeline.drift_score.walk_moments`, at the AX=XB hand-eye) with
    a metric camera."""
    if (test is not None and test.gain <= penalty) or start.scale0 is not None:
        return ""
    step, station = walk_moments(start.base_T_tcp, start.first.hand_eye.matrix(), start.fixed,
                                 _frame_steps(len(start.base_T_tcp), start.stream))
    if not np.all(step > WALK_MARGIN * station):
        return ""
    return (f"AX=XB: the world drifts by more per step than a station's noise (moment estimates at the AX=XB "
            f"hand-eye: drift {np.rad2deg(step[0]):.3g} deg, {step[1] * 1e3:.3g} mm per step and axis, over "
            f"{WALK_MARGIN:g} x the stations' {np.rad2deg(station[0]):.3g} deg, {station[1] * 1e3:.3g} mm; "
            + ("also at the AX=ZB closed form's hand-eye, the score test not needed" if test is None else
               f"the score test's 2 x log-evidence gain {test.gain:.1f} > BIC penalty {penalty:.1f}")
            + "; the drift model was not fitted): only neighbouring stations share a world, which AX=XB's motions "
            "use")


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


def _result(start: Start, joint: Joint, formulation: str, reason: str) -> CalibrationResult:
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
