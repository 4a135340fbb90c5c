"""``formulation="auto"``: AX=ZB, the drift model or AX=XB, kept by the evidence of the stations.

The models and their solves: :mod:`gtsam_handeye.pipeline.extended` (the joint pipeline) and
:mod:`gtsam_handeye.pipeline.joint`; the score test of a drifting world: :mod:`gtsam_handeye.pipeline.drift_score`;
the rule's reasons, for users: docs/streams.md.

The rule (:func:`solve`) keeps a model cheaply when one already explains the data. With a metric camera it
first computes the drift's moment estimates at the AX=ZB closed form's hand-eye
(:func:`~gtsam_handeye.pipeline.drift_score.walk_moments`, O(n)): per step above :data:`WALK_MARGIN` times the
stations' noise in rotation and translation, the drift is evident and AX=XB is kept when the estimates at the
AX=XB start's hand-eye confirm it, nothing else fitted. Otherwise it fits AX=ZB (what ``formulation="AX=ZB"``
gives) and computes the score test of a drifting world, first at the isotropic model's fit of every station
(the screen, :class:`Screen`; with a scale: held at the closed form's, its Jacobian projected out), then, if that
may keep AX=ZB, at the model the noise choice keeps (with a scale: at the joint AX=ZB solution): a gain of at
most :data:`SCORE_SHARE` of the drift model's BIC penalty keeps AX=ZB, the drift model never fitted; a drift
the first test finds skips the rest of the AX=ZB calibration (the richer noise models of a drifting world take
10-20 rounds each). A gain above the penalty with the drift's moment estimates per step above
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

import gtsam
import numpy as np

from gtsam_handeye.factors.factories import fixed_T_mounted as fixed_T_mounted_of
from gtsam_handeye.factors.keys import SCALE_KEY
from gtsam_handeye.factors.terms import StationTerm
from gtsam_handeye.pipeline import extended, standard
from gtsam_handeye.pipeline.drift_score import DriftScore, drift_score, walk_moments
from gtsam_handeye.pipeline.joint import Joint, Stream, implied_sigmas, solve_joint
from gtsam_handeye.pipeline.options import CalibrationOptions
from gtsam_handeye.results import CalibrationResult
from gtsam_handeye.weighting import fitting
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
class _Kept:
    """The AX=ZB model of ``formulation="auto"``: its result (None until needed) and the score test of a drift
    at its solution (None where it does not apply)."""

    result: CalibrationResult | None
    test: DriftScore | None


@dataclass
class Screen:
    """``formulation="auto"``'s first AX=ZB fit: what the standard AX=ZB calibration of the (scaled) stations
    (:func:`~gtsam_handeye.pipeline.extended.first_calibration`'s) continues from, and the score test of a
    drift there.

    Attributes:
        pairs: the start's motion pairs; scale0: the closed-form scale (None: metric); metric_cam: (n, 4, 4) the
            camera poses scaled by it (``extended.scaled_stations``).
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


def solve(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions, stream: Stream | None,
          warnings: list[str]) -> CalibrationResult:
    """``formulation="auto"`` (module docstring): the score test at the AX=ZB solution keeps AX=ZB, or with the
    drift's moment estimates AX=XB, without fitting the drift model; else the AX=ZB and the drift model of the
    same stations are fitted and the one of higher evidence kept."""
    start = _evident_drift(base_T_tcp, cam_T_target, options, warnings) if options.scale == "metric" and \
        stream is None else None
    reason = "" if start is None else _axxb_reason(start, None, _penalty(len(base_T_tcp)))
    if start is not None and reason:
        return extended.axxb(start, reason)
    zb = options.replaced(formulation="AX=ZB")
    kept = (_metric_axzb(base_T_tcp, cam_T_target, zb, warnings) if options.scale == "metric" and stream is None
            else _joint_axzb(base_T_tcp, cam_T_target, zb, stream, warnings))
    penalty = _penalty(len(base_T_tcp))
    reason = "" if kept.test is None or kept.result is None else _axzb_reason(kept.test, penalty)
    if reason:
        assert kept.result is not None
        return dataclasses.replace(kept.result, formulation_reason=reason)
    start = start or extended.first_calibration(base_T_tcp, cam_T_target, options, stream, warnings)
    reason = "" if kept.test is None else _axxb_reason(start, kept.test, penalty)
    if reason:
        return extended.axxb(start, reason)
    B, F = start.base_T_tcp[start.kept], start.fixed[start.kept]
    X1 = start.first.hand_eye.matrix()
    settings = extended.joint_settings(start)
    candidates = {"AX=ZB": solve_joint(B, F, X1, settings, drift=False),
                  "drift": solve_joint(B, F, X1, settings, drift=True, steps=extended.walk_steps(start))}
    chosen, reason = _choose(candidates, start.first, len(start.base_T_tcp))
    if chosen == "AX=XB":
        return extended.axxb(start, reason)
    if chosen == "drift":
        return extended.joint_result(start, candidates["drift"], "drift", reason)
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
    pairs, scale0, metric_cam = extended.scaled_stations(base_T_tcp, cam_T_target, zb)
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
    if screen is None:
        start = extended.first_calibration(base_T_tcp, cam_T_target, zb, stream, warnings)
    else:  # what first_calibration computes, continued from the screen's first fit
        first = _screened_axzb(screen, zb.replaced(scale="metric", pairs=screen.pairs, time_offset=None), [])
        start = extended.started(base_T_tcp, cam_T_target, zb, stream, warnings, first, screen.scale0)
    joint = solve_joint(start.base_T_tcp[start.kept], start.fixed[start.kept], start.first.hand_eye.matrix(),
                        extended.joint_settings(start), drift=False)
    result = extended.joint_result(start, joint, "AX=ZB", "")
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
                   warnings: list[str]) -> extended.Start | None:
    """The AX=XB start (:func:`~gtsam_handeye.pipeline.extended.first_calibration`) when the drift is evident
    before any AX=ZB fit, else None: the drift's moment estimates per step at the AX=ZB closed form's hand-eye
    above :data:`WALK_MARGIN` times the stations' noise in rotation and in translation (a drift that plain
    needs no score test: measured, such drifts give score gains of hundreds to thousands of times the
    penalty). AX=XB is kept when the estimates at the start's hand-eye confirm it (``_axxb_reason``)."""
    n = len(base_T_tcp)
    if n < MIN_SCORE_STATIONS:
        return None
    zb = options.replaced(formulation="AX=ZB")
    p = standard.problem(base_T_tcp, cam_T_target, zb)
    tcp_T_mounted0 = standard.closed_form_start(p, zb).values.atPose3(zb.keys.hand_eye).matrix()
    step, station = walk_moments(base_T_tcp, tcp_T_mounted0, p.fixed_T_mounted, np.ones(n - 1))
    if not np.all(step > WALK_MARGIN * station):
        return None
    return extended.first_calibration(base_T_tcp, cam_T_target, options, None, warnings)


def _axxb_reason(start: extended.Start, test: DriftScore | None, penalty: float) -> str:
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
