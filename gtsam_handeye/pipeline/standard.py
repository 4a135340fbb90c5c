"""The standard pipeline: AX=ZB stations or AX=XB motions, a metric camera in a fixed world.

Frames: see docs/frames.md. On checked inputs and :class:`~gtsam_handeye.pipeline.options.CalibrationOptions`
(the front doors check both, once), in stages:

1. the terms (:func:`problem`): the stations (AX=ZB) or the motions of ``pairs`` (AX=XB), batched;
2. the start (:func:`closed_form_start`): ``initial``, or the closed form of lowest cost;
3. the noise model, the outliers and the solve (:func:`fit`): the paper's automatic weighting
   (:class:`~gtsam_handeye.weighting.auto.AutoWeighting`, ``noise="paper"``), or a Gaussian model fitted
   with its outliers (:mod:`gtsam_handeye.weighting.fitting`);
4. the covariances (:func:`covariances`): ``gtsam.Marginals``, with the estimated components' uncertainty
   (AX=ZB) or the overlap of AX=XB's motions (:mod:`gtsam_handeye.covariance.overlap`);
5. the result (:func:`result`).

The joint model (scale, drift, clock offset, "auto") starts from this pipeline's solution:
:mod:`gtsam_handeye.pipeline.extended`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from gtsam_handeye.covariance import overlap, sandwich, uncertainty
from gtsam_handeye.factors.factories import (
    fixed_T_mounted,
    motion_term,
    mounted_motion,
    robot_world_term,
    tcp_motion,
)
from gtsam_handeye.factors.motion_terms import MotionTerm
from gtsam_handeye.factors.noise import Robust
from gtsam_handeye.factors.terms import HandEyeTerm, StationTerm, read_only
from gtsam_handeye.geometry.poses import to_pose3
from gtsam_handeye.pipeline.options import CalibrationOptions
from gtsam_handeye.results import CalibrationResult
from gtsam_handeye.start import initialization
from gtsam_handeye.weighting import fitting
from gtsam_handeye.weighting.auto import AutoWeighting
from gtsam_handeye.weighting.components import VarianceComponents


@dataclass
class Problem:
    """The checked data of one standard calibration and its terms.

    Attributes:
        base_T_tcp: (n, 4, 4) robot readings [m].
        cam_T_target: (n, 4, 4) the camera's poses of the target [m].
        fixed_T_mounted: (n, 4, 4) the sensor frame in the fixed frame (eye-in-hand ``target_T_cam``).
        pairs: the AX=XB motions' station pairs (empty for AX=ZB).
        term: every station (AX=ZB) or motion (AX=XB), one batched term.
        terms: the term, or one per station (motion) when a robust kernel acts on each.
    """

    base_T_tcp: np.ndarray
    cam_T_target: np.ndarray
    fixed_T_mounted: np.ndarray
    pairs: list[tuple[int, int]]
    term: HandEyeTerm
    terms: list[HandEyeTerm]


@dataclass
class Start:
    """The start of the solve: which (``"given"`` or a closed form), its values and every candidate's cost.

    ``candidates``: every closed form's ``(hand_eye, robot_world)`` (4, 4) each [m] (none for a given start),
    e.g. Shah's on every station, which the sample consensus's refit on all stations need not repeat.
    """

    name: str
    values: gtsam.Values
    costs: dict[str, float]
    candidates: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


@dataclass
class Solved:
    """The fitted weighting, its graph and solution, the noise model and the inliers of the full data."""

    weighting: AutoWeighting | VarianceComponents
    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    model: str
    selection: dict[str, float] = field(default_factory=dict)
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


@dataclass
class Covariances:
    """The solution's poses and their (6, 6) covariances (GTSAM tangent, rotation first)."""

    hand_eye: gtsam.Pose3
    robot_world: gtsam.Pose3
    hand_eye_cov: np.ndarray
    robot_world_cov: np.ndarray
    check: dict[str, object] = field(default_factory=dict)  # the station sandwich's check (sandwich.station_check)


@dataclass
class Standard:
    """A standard calibration: its result and the stages' products (for the joint model's start)."""

    result: CalibrationResult
    problem: Problem
    solved: Solved


def solve(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions,
          warnings: list[str]) -> Standard:
    """The standard calibration (module docstring) of checked inputs.

    Args:
        base_T_tcp: (n, 4, 4) robot readings [m], checked.
        cam_T_target: (n, 4, 4) the camera's poses of the target [m], checked.
        options: the checked options (``formulation`` "AX=ZB" or "AX=XB", ``scale`` metric).
        warnings: the data's warnings, passed on to the result.
    """
    p = problem(base_T_tcp, cam_T_target, options)
    start = closed_form_start(p, options)
    solved = fit(p, start.values, options, closed_forms=start.candidates)
    return Standard(result(p, start, solved, covariances(p, solved, options), options, warnings), p, solved)


def problem(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions) -> Problem:
    """The terms of the stations (AX=ZB) or of the motions of ``options.pairs`` (AX=XB)."""
    mounted = read_only(fixed_T_mounted(cam_T_target, options.setup))  # base_T_tcp[i] @ X = Z @ mounted[i]
    k = options.keys
    term: HandEyeTerm
    pairs: list[tuple[int, int]] = []
    if options.formulation == "AX=ZB":
        term = StationTerm(k.hand_eye, k.robot_world, base_T_tcp, mounted, options.metric)
    else:
        pairs = options.motion_pairs(len(base_T_tcp))
        i, j = np.array(pairs).T
        term = motion_term(k.hand_eye, tcp_motion(base_T_tcp[i], base_T_tcp[j]),
                           mounted_motion(cam_T_target[i], cam_T_target[j], options.setup), options.metric)
    return Problem(base_T_tcp, cam_T_target, mounted, pairs, term, _split(term, options.kernel))


def _split(term: HandEyeTerm, robust: Robust) -> list[HandEyeTerm]:
    """One batched term (fast), or one term per station when a robust kernel must act on each."""
    return [term] if robust is None else list(term.split())


def closed_form_start(p: Problem, options: CalibrationOptions) -> Start:
    """``options.initial`` (the robot-world from the stations when not given), else the closed form with the
    lowest paper cost (:func:`best_closed_form`)."""
    k = options.keys
    candidates: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if options.initial is not None:
        tcp_T_mounted0 = options.initial[0]
        base_T_fixed0 = (options.initial[1] if options.initial[1] is not None else
                         initialization.robot_world_from_stations(tcp_T_mounted0, p.base_T_tcp, p.fixed_T_mounted))
        name, costs = "given", dict[str, float]()
    else:
        found = _candidates(p, options.formulation)
        candidates = found[0]
        name, tcp_T_mounted0, base_T_fixed0, costs = best_closed_form(p, options, found)
    values = gtsam.Values()
    values.insert(k.hand_eye, to_pose3(tcp_T_mounted0))
    if options.formulation == "AX=ZB":
        values.insert(k.robot_world, to_pose3(base_T_fixed0))
    return Start(name, values, costs, candidates)


def _candidates(p: Problem, formulation: str) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], list[str]]:
    """Every closed form's ``(hand_eye, robot_world)``, and the failures' messages."""
    candidates: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    failures: list[str] = []
    if formulation == "AX=ZB":
        fast = p.term.metric != "paper"  # the paper's estimator: the closed forms as published, to the bit
        for name, method in initialization.AXZB_METHODS.items():
            try:
                candidates[name] = method(p.base_T_tcp, p.fixed_T_mounted, fast=fast)
            except ValueError as exc:
                failures.append(f"{name}: {exc}")
        return candidates, failures
    motions = [t for t in p.terms if isinstance(t, MotionTerm)]
    tcp_motions = np.concatenate([t.tcp_i_T_tcp_j for t in motions])
    mounted_motions = np.concatenate([t.mounted_i_T_mounted_j for t in motions])
    for name, axxb in initialization.AXXB_METHODS.items():
        try:
            tcp_T_mounted = axxb(tcp_motions, mounted_motions)
            candidates[name] = (tcp_T_mounted, initialization.robot_world_from_stations(
                tcp_T_mounted, p.base_T_tcp, p.fixed_T_mounted))
        except ValueError as exc:
            failures.append(f"{name}: {exc}")
    return candidates, failures


def best_closed_form(p: Problem, options: CalibrationOptions,
                     found: tuple[dict[str, tuple[np.ndarray, np.ndarray]], list[str]] | None = None,
                     ) -> tuple[str, np.ndarray, np.ndarray, dict[str, float]]:
    """The closed-form candidate with the lowest paper cost: (name, hand_eye, robot_world, costs).

    Candidates are ranked by ``sum theta^2/s_rot^2 + O_tra^2/s_tra^2`` over the terms, with the fixed
    sigmas when given, else with the median over candidates of their RMS errors (a scale-free choice).
    ``found``: the candidates and the failures' messages (``_candidates``) if the caller has them.
    """
    candidates, failures = _candidates(p, options.formulation) if found is None else found
    if not candidates:
        raise ValueError("no closed-form solution could be computed: " + "; ".join(failures))
    k = options.keys
    errors = {}
    for name, (tcp_T_mounted, base_T_fixed) in candidates.items():
        values = gtsam.Values()
        values.insert(k.hand_eye, to_pose3(tcp_T_mounted))
        if options.formulation == "AX=ZB":
            values.insert(k.robot_world, to_pose3(base_T_fixed))
        errors[name] = np.concatenate([t.errors(values) for t in p.terms])
    if options.sigmas is None:
        rms = np.array([np.sqrt(np.mean(e**2, axis=0)) for e in errors.values()])
        scale = np.maximum(np.median(rms, axis=0), 1e-15)
    else:
        scale = np.asarray(options.sigmas, dtype=float)
    costs = {name: float(np.sum((e / scale) ** 2)) for name, e in errors.items()}
    best = min(costs, key=lambda name: costs[name])
    return best, candidates[best][0], candidates[best][1], costs


def fit(p: Problem, initial: gtsam.Values, options: CalibrationOptions, plain: fitting.Fit | None = None,
        closed_forms: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> Solved:
    """The noise model, the outliers and the solve, from ``initial``.

    ``plain``: a Gaussian model's plain fit of every station from ``initial``
    (:func:`gtsam_handeye.weighting.fitting.solve_plain`), when the caller has it already. ``closed_forms``:
    the closed forms on every station (:attr:`Start.candidates`), for the sample consensus.
    """
    if options.noise == "paper":
        sigmas, start_sigmas = options.sigmas, options.start_sigmas
        weighting = AutoWeighting(p.terms, sigmas=sigmas or start_sigmas or (1e-3, 1e-3), fixed=sigmas is not None,
                                  robust=options.kernel)
        graph = gtsam.NonlinearFactorGraph()
        weighting.add_to(graph)
        values = weighting.optimize(graph, initial, max_rounds=options.max_rounds,
                                    sigmas_from_initial=start_sigmas is None, progress=options.progress)
        return Solved(weighting, graph, values, "paper")
    if options.rejects_outliers:
        shah = (closed_forms or {}).get("shah") if options.formulation == "AX=ZB" else None
        fitted = fitting.fit_robust(p.term, initial, options, p.fixed_T_mounted, p.base_T_tcp, p.pairs, plain, shah)
    else:
        fitted = plain or fitting.solve_plain(p.term, initial, options)
    return Solved(fitted.weighting, fitted.graph, fitted.values, fitted.model, fitted.selection, fitted.inliers)


def covariances(p: Problem, solved: Solved, options: CalibrationOptions) -> Covariances:
    """The hand-eye and robot-world poses and covariances of the solution.

    AX=ZB: ``gtsam.Marginals``, with the estimated components' uncertainty (Kenward-Roger, each pose's block
    with its small-sample Wald scale) for an estimated Gaussian model of at most
    :data:`~gtsam_handeye.covariance.uncertainty.KR_MAX_STATIONS` stations. AX=XB: the robot-world pose
    after the hand-eye, from every station; with a Gaussian model the covariance of the overlapping motions
    (:func:`gtsam_handeye.covariance.overlap.axxb_uncertainty`).
    """
    k, weighting, values = options.keys, solved.weighting, solved.values
    hand_eye = values.atPose3(k.hand_eye)
    if options.formulation == "AX=ZB":
        robot_world = values.atPose3(k.robot_world)
        if (isinstance(weighting, VarianceComponents) and options.sigmas is None and options.kernel is None
                and sum(t.size for t in weighting.terms) <= uncertainty.KR_MAX_STATIONS
                and _determined(weighting.information(values))):
            # The weighting's own information and its components' uncertainty (no gtsam.Marginals of the graph:
            # it holds only these factors, whose marginals those of the correction replace).
            _, cov = weighting.corrected_covariance(values, blocks=(k.hand_eye, k.robot_world))
            x, z = weighting.columns()[k.hand_eye], weighting.columns()[k.robot_world]
            grown, check = sandwich.station_check(weighting.station_moments(values), {"hand_eye": x, "robot_world": z},
                                                  {"hand_eye": cov[x, x], "robot_world": cov[z, z]})
            return Covariances(hand_eye, robot_world, grown["hand_eye"], grown["robot_world"], check)
    marginals = weighting.marginals(solved.graph, values)
    cov_hand_eye = np.array(marginals.marginalCovariance(k.hand_eye))
    if options.formulation == "AX=ZB":
        cov_robot_world = np.array(marginals.marginalCovariance(k.robot_world))
    elif not isinstance(weighting, VarianceComponents):  # the paper's weighting
        robot_world, cov_robot_world = robot_world_after_hand_eye(
            p, hand_eye.matrix(), weighting.sigmas if options.sigmas else None, options)
    else:
        used = [pair for pair, ok in zip(p.pairs, solved.inliers if solved.inliers.size else
                                         np.ones(len(p.pairs), dtype=bool)) if ok]
        cov_hand_eye, robot_world, cov_robot_world = overlap.axxb_uncertainty(
            hand_eye, p.base_T_tcp, p.cam_T_target, options.setup, used, np.concatenate(weighting.covariances(values)))
    return Covariances(hand_eye, robot_world, cov_hand_eye, cov_robot_world)


def _determined(information: np.ndarray) -> bool:
    """Whether the (p, p) information is positive definite.

    If not, ``gtsam.Marginals`` of the graph names the undetermined variable (its "indeterminate linear system",
    :func:`~gtsam_handeye.pipeline.calibration.solver_error`).
    """
    try:
        np.linalg.cholesky(information)
    except np.linalg.LinAlgError:
        return False
    return bool(np.all(np.isfinite(information)))


def robot_world_after_hand_eye(p: Problem, tcp_T_mounted: np.ndarray, sigmas: tuple[float, float] | None,
                               options: CalibrationOptions) -> tuple[gtsam.Pose3, np.ndarray]:
    """Robot-world pose with the hand-eye held fixed, from every station (AX=ZB factors on it alone).

    Returns the pose and its (6, 6) covariance (conditional on the hand-eye).
    """
    key, robust = options.keys.robot_world, options.kernel
    term = robot_world_term(key, tcp_T_mounted, p.base_T_tcp, p.cam_T_target, options.setup)
    weighting = AutoWeighting(_split(term, robust), sigmas=sigmas or (1e-3, 1e-3), fixed=sigmas is not None,
                              robust=robust)
    graph = gtsam.NonlinearFactorGraph()
    weighting.add_to(graph)
    values = gtsam.Values()
    values.insert(key, to_pose3(initialization.robot_world_from_stations(
        tcp_T_mounted, p.base_T_tcp, term.fixed_T_mounted)))
    values = weighting.optimize(graph, values)
    cov = weighting.marginals(graph, values).marginalCovariance(key)
    return values.atPose3(key), np.array(cov)


def result(p: Problem, start: Start, solved: Solved, cov: Covariances, options: CalibrationOptions,
           warnings: list[str]) -> CalibrationResult:
    """The :class:`~gtsam_handeye.results.CalibrationResult` of the stages' products."""
    weighting, values = solved.weighting, solved.values
    if isinstance(weighting, VarianceComponents):
        (sigma_rot, sigma_tra), components = weighting.implied_sigmas(values), weighting.sigmas_by_component
    else:  # the paper's weighting
        (sigma_rot, sigma_tra), components = weighting.sigmas, {}
    return CalibrationResult(
        hand_eye=cov.hand_eye,
        robot_world=cov.robot_world,
        sigma_rot=sigma_rot,
        sigma_tra=sigma_tra,
        weighting_history=list(weighting.history),
        covariance_hand_eye=cov.hand_eye_cov,
        covariance_robot_world=cov.robot_world_cov,
        covariance_check=dict(cov.check),
        residuals=p.term.errors(values),
        formulation=options.formulation,
        setup=options.setup,
        initializer=start.name,
        initial_costs=start.costs,
        motion_pairs=p.pairs,
        converged=weighting.converged,
        warnings=list(warnings),
        sigmas_estimated=options.sigmas is None,
        noise_model=solved.model,
        noise_components=components,
        model_selection=solved.selection,
        inliers=solved.inliers if solved.inliers.size else np.ones(p.term.size, dtype=bool),
    )
