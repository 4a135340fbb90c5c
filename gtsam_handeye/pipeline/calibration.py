"""``calibrate()``: the standalone hand-eye calibration (Strobl & Hirzinger 2006) on top of the factors.

Frames: see docs/frames.md. Per station i the robot's reading ``base_T_tcp[i]`` and the camera's pose of
the target ``cam_T_target[i]`` (what PnP / ``cv2.solvePnP`` return):

    setup         result.hand_eye   result.robot_world
    eye_in_hand   tcp_T_cam         base_T_target
    eye_to_hand   tcp_T_target      base_T_cam
"""

from __future__ import annotations

import contextlib
import functools
import re
from collections.abc import Callable, Sequence
from typing import Any

import gtsam
import numpy as np
from threadpoolctl import ThreadpoolController  # type: ignore[import-untyped]

from gtsam_handeye.covariance import overlap, uncertainty
from gtsam_handeye.factors.factories import (
    check_setup,
    fixed_T_mounted,
    motion_pairs,
    motion_term,
    mounted_motion,
    robot_world_term,
    station_term,
    tcp_motion,
)
from gtsam_handeye.factors.noise import Robust, check_robust
from gtsam_handeye.factors.terms import HandEyeTerm, MotionTerm
from gtsam_handeye.geometry.poses import PoseLike, PoseSequence, to_pose3
from gtsam_handeye.pipeline.extended import check_options
from gtsam_handeye.results import CalibrationResult, WeightingRound
from gtsam_handeye.start import initialization
from gtsam_handeye.validation import (
    ArgumentTypeError,
    as_count,
    as_pose,
    as_pose_stack,
    as_sigma_pair,
    check_callable,
    check_camera_rotations_determine,
    check_choice,
    check_motions_determine,
    check_rotations_determine,
    check_station_pair,
    key_name,
)
from gtsam_handeye.weighting import fitting, variance
from gtsam_handeye.weighting.auto import AutoWeighting
from gtsam_handeye.weighting.components import VarianceComponents

FORMULATIONS = ("AX=ZB", "AX=XB", "drift", "auto")
SCALES = ("metric", "estimate")
NOISE_MODELS = ("auto", "paper", *variance.MODELS)
# The standalone graph's own keys (a user's graph never sees them).
HAND_EYE_KEY = gtsam.symbol("x", 0)
ROBOT_WORLD_KEY = gtsam.symbol("z", 0)
#: Problems of fewer stations than this run with one BLAS thread (:func:`blas_threads`): their products are
#: small (6x6 blocks, sums over 36 N numbers) and BLAS's threads only cost, most on a busy machine (2 cores,
#: another process burning one, 88 stations: 78-112 ms with BLAS's 2 threads, 48-56 ms with one, the same
#: result to the bit; idle: alike). One thread was never slower up to the 6000 stations measured; larger
#: problems keep BLAS's threads.
SINGLE_THREAD_STATIONS = 10_000


def calibrate(
    base_T_tcp: PoseSequence,
    cam_T_target: PoseSequence,
    formulation: str = "AX=ZB",
    setup: str = "eye_in_hand",
    sigmas: tuple[float, float] | None = None,
    robust: Robust | str = "auto",
    pairs: str | Sequence[tuple[int, int]] = "consecutive",
    initial: tuple[PoseLike, PoseLike | None] | None = None,
    max_rounds: int = 20,
    start_sigmas: tuple[float, float] | None = None,
    progress: Callable[[WeightingRound], None] | None = None,
    noise: str = "auto",
    camera_covariances: np.ndarray | None = None,
    scale: str = "metric",
) -> CalibrationResult:
    """Hand-eye (and robot-world) calibration with automatic weighting.

    Args:
        base_T_tcp: N robot readings, sequence of ``gtsam.Pose3`` or array (N, 4, 4) [m].
        cam_T_target: N camera poses of the target, same form [m].
        formulation: "AX=ZB" (stations; estimates hand-eye and robot-world jointly; best when the robot's
            pose errors are independent per station), "AX=XB" (motions; best when the robot's errors
            accumulate over motions), "drift" (a camera world that drifts against the base, e.g. visual
            odometry: one robot-world pose per station linked by a random walk whose sigmas are
            re-estimated with the others; :mod:`gtsam_handeye.pipeline.extended`) or "auto" (AX=ZB, AX=XB or drift
            chosen from the data; the rule: :mod:`gtsam_handeye.pipeline.extended`; ``result.formulation_reason``
            says why). "drift" and "auto" need a Gaussian noise model and station order in time.
        setup: "eye_in_hand" (camera on the tcp) or "eye_to_hand" (camera fixed, target on the tcp).
        sigmas: None for the automatic weighting (Sec. III-D), or ``(sigma_rot [rad], sigma_tra [m])`` to
            fix them.
        robust: "auto" (default): a sample consensus start that survives up to half the stations being
            gross outliers, outliers rejected at the 99.9 % chi-square level of the fitted noise model and
            a final maximum-likelihood solve on the inliers (:mod:`gtsam_handeye.weighting.fitting`); when the
            consensus finds no outlier this is the plain solve. None: no outlier handling. "huber",
            "cauchy" or a ``gtsam.noiseModel.mEstimator``: a robust kernel per station (motion). With
            ``noise="paper"``, "auto" means None (the paper's estimator as published).
        pairs: AX=XB only: "consecutive", "all" or a list of station pairs (i, j). For "drift", "auto" and
            ``scale="estimate"`` the start's motions: "consecutive" then means pairs (i, i + k), k the
            smallest stride whose median rotation reaches 5 deg (:func:`gtsam_handeye.pipeline.extended.start_pairs`).
        initial: optional start ``(hand_eye, robot_world or None)``; default: the closed-form solution
            with the lowest cost among Tsai-Lenz, Park-Martin, Daniilidis (AX=XB) / Shah, linear (AX=ZB).
        max_rounds: maximum re-weighting rounds, >= 1.
        start_sigmas: automatic weighting only: ``(sigma_rot, sigma_tra)`` of the first solve (the paper's
            "arbitrary prior weighting", Fig. 2); default: re-estimated from the residuals at the start.
        progress: called with every :class:`WeightingRound` as it completes.
        noise: the noise model. "paper": the paper's metric (rotation angle, mean translation in both
            frames) with its two automatically weighted sigmas, exactly as published. "isotropic", "tool",
            "camera", "axial" or "anisotropic" (:data:`gtsam_handeye.weighting.variance.MODELS`): a Gaussian model
            whose variance components (the robot's errors in the tcp and base frames, isotropic, symmetric
            about the tool axis or per axis, and the camera's errors in the camera frame) are re-estimated
            between solves. "auto" (default): the model with the lowest Bayesian information criterion
            ``-2 log L + k log(6 n)`` (:func:`gtsam_handeye.weighting.fitting.fit_auto`). The reported covariances of
            the Gaussian models include the uncertainty of the estimated components (AX=ZB:
            :func:`gtsam_handeye.covariance.uncertainty.kenward_roger`).
        camera_covariances: optional (N, 6, 6) covariances of the camera's poses ``cam_T_target[i]`` in
            the camera frame (GTSAM tangent, rotation first, [rad^2, m^2]), e.g. from PnP; their common
            scale is estimated with the robot's noise (AX=ZB, Gaussian models).
        scale: "metric" (default: the camera's translations are in metres) or "estimate" (a camera known
            up to one scale factor, e.g. monocular visual odometry: the scale [m per camera unit] is a
            variable, started from Andreff et al.'s closed form; ``result.scale``, ``result.scale_std``).

    Returns:
        A :class:`CalibrationResult`.

    Raises:
        ValueError: bad input (shapes, lengths, NaN/inf, non-rotations, fewer than 3 stations, robot or
            camera rotations all about one axis, an ``initial`` that is not a pair of rigid transforms,
            arguments of the wrong type: :class:`~gtsam_handeye.validation.ArgumentTypeError`, also a
            ``TypeError``), with a message naming the argument and saying what to change; also data the
            solver finds undetermined (gtsam's ``RuntimeError`` never escapes: :func:`solver_error`).
            Inputs are never modified.

    Problems of fewer than :data:`SINGLE_THREAD_STATIONS` stations run with one BLAS thread
    (:func:`blas_threads`; the results are the same).
    """
    formulation = check_choice(formulation, "formulation", FORMULATIONS)
    check_setup(setup)
    noise = check_choice(noise, "noise", NOISE_MODELS)
    scale = check_choice(scale, "scale", SCALES)
    extended = scale == "estimate" or formulation in ("drift", "auto")
    if extended:
        check_options(noise, sigmas, robust, camera_covariances, initial, start_sigmas)
    sigmas = as_sigma_pair(sigmas, "sigmas")
    start_sigmas = as_sigma_pair(start_sigmas, "start_sigmas")
    check_robust(robust, extra=("auto",))
    max_rounds = as_count(max_rounds, "max_rounds")
    check_callable(progress, "progress")
    base_T_tcp = as_pose_stack(base_T_tcp, "base_T_tcp")
    cam_T_target = as_pose_stack(cam_T_target, "cam_T_target")
    check_station_pair(base_T_tcp, cam_T_target)
    start = _initial(initial)
    cov_cam = _camera_covariances(camera_covariances, len(base_T_tcp), formulation, noise)
    if noise == "paper" and robust == "auto":
        robust = None
    # Degenerate data are diagnosed here, before gtsam would stop on an "indeterminate linear system".
    warnings = check_rotations_determine(base_T_tcp)
    warnings += check_camera_rotations_determine(cam_T_target, base_T_tcp)
    ij = motion_pairs(len(base_T_tcp), pairs) if formulation == "AX=XB" else []
    if ij:
        i, j = np.array(ij).T
        check_motions_determine(tcp_motion(base_T_tcp[i], base_T_tcp[j]),
                                mounted_motion(cam_T_target[i], cam_T_target[j], setup))

    in_callback = False

    def report(rnd: WeightingRound) -> None:
        nonlocal in_callback
        in_callback = True
        assert progress is not None
        progress(rnd)
        in_callback = False

    with blas_threads(len(base_T_tcp)):
        try:
            if extended:
                from gtsam_handeye.pipeline.extended import calibrate_extended

                return calibrate_extended(calibrate, base_T_tcp, cam_T_target, formulation, setup, robust, pairs,
                                          max_rounds, None if progress is None else report, noise, scale,
                                          warnings=warnings)
            return _calibrate(base_T_tcp, cam_T_target, formulation, setup, sigmas, robust, ij, start, max_rounds,
                              start_sigmas, None if progress is None else report, noise, cov_cam, warnings)
        except RuntimeError as exc:
            if in_callback:  # the caller's own error, from its progress callback
                raise
            raise solver_error(exc) from exc


def _calibrate(
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    formulation: str,
    setup: str,
    sigmas: tuple[float, float] | None,
    robust: Robust | str,
    ij: list[tuple[int, int]],
    initial: tuple[np.ndarray, np.ndarray | None] | None,
    max_rounds: int,
    start_sigmas: tuple[float, float] | None,
    progress: Callable[[WeightingRound], None] | None,
    noise: str,
    cov_cam: np.ndarray | None,
    warnings: list[str],
) -> CalibrationResult:
    """The work of :func:`calibrate` on checked arguments (``ij``: the AX=XB motion pairs)."""
    mounted = fixed_T_mounted(cam_T_target, setup)  # the loop: base_T_tcp[i] @ X = Z @ mounted[i]

    metric = "paper" if noise == "paper" else "gaussian"
    terms: list[HandEyeTerm]
    if formulation == "AX=ZB":
        term: HandEyeTerm = station_term(HAND_EYE_KEY, ROBOT_WORLD_KEY, base_T_tcp, cam_T_target, setup, metric)
    else:
        i, j = np.array(ij).T
        term = motion_term(HAND_EYE_KEY, tcp_motion(base_T_tcp[i], base_T_tcp[j]),
                           mounted_motion(cam_T_target[i], cam_T_target[j], setup), metric)
    terms = _split(term, None if robust == "auto" else robust)

    if initial is not None:
        tcp_T_mounted0 = initial[0]
        base_T_fixed0 = (initial[1] if initial[1] is not None else
                         initialization.robot_world_from_stations(tcp_T_mounted0, base_T_tcp, mounted))
        name, costs = "given", dict[str, float]()
    else:
        name, tcp_T_mounted0, base_T_fixed0, costs = _best_closed_form(formulation, base_T_tcp, mounted, terms, sigmas)
    values = gtsam.Values()
    values.insert(HAND_EYE_KEY, to_pose3(tcp_T_mounted0))
    if formulation == "AX=ZB":
        values.insert(ROBOT_WORLD_KEY, to_pose3(base_T_fixed0))

    selection: dict[str, float] = {}
    inliers = np.zeros(0, dtype=bool)
    all_terms = [term]
    weighting: AutoWeighting | VarianceComponents
    if noise == "paper":
        weighting = AutoWeighting(terms, sigmas=sigmas or start_sigmas or (1e-3, 1e-3), fixed=sigmas is not None,
                                  robust=robust)
        graph = gtsam.NonlinearFactorGraph()
        weighting.add_to(graph)
        values = weighting.optimize(graph, values, max_rounds=max_rounds, sigmas_from_initial=start_sigmas is None,
                                    progress=progress)
        sigma_rot, sigma_tra = weighting.sigmas
        model, components = "paper", {}
    else:
        options = fitting.Options("mounted" if setup == "eye_in_hand" else "fixed", cov_cam, sigmas,
                                  None if robust == "auto" else robust, max_rounds, progress)
        if robust == "auto":
            fitted = fitting.fit_robust(term, noise, values, options, mounted, base_T_tcp, ij,
                                        (HAND_EYE_KEY, ROBOT_WORLD_KEY))
        elif noise == "auto":
            fitted = fitting.fit_auto(term, values, options)
        else:
            fitted = fitting.fit(term, noise, values, options)
        weighting, graph, values, model = fitted.weighting, fitted.graph, fitted.values, fitted.model
        selection, inliers = fitted.selection, fitted.inliers
        sigma_rot, sigma_tra = weighting.implied_sigmas(values)
        components = weighting.sigmas_by_component
    marginals = weighting.marginals(graph, values)
    hand_eye = values.atPose3(HAND_EYE_KEY)
    cov_hand_eye = np.array(marginals.marginalCovariance(HAND_EYE_KEY))

    if formulation == "AX=ZB":
        robot_world = values.atPose3(ROBOT_WORLD_KEY)
        cov_robot_world = np.array(marginals.marginalCovariance(ROBOT_WORLD_KEY))
        if (isinstance(weighting, VarianceComponents) and sigmas is None and (robust is None or robust == "auto")
                and sum(t.size for t in weighting.terms) <= uncertainty.KR_MAX_STATIONS):
            cov_hand_eye, cov_robot_world = _with_component_uncertainty(weighting, values)
    elif noise == "paper":
        robot_world, cov_robot_world = _robot_world_after_hand_eye(
            hand_eye.matrix(), base_T_tcp, cam_T_target, setup, (sigma_rot, sigma_tra) if sigmas else None, robust)
    else:
        assert isinstance(weighting, VarianceComponents)
        used = [p for p, ok in zip(ij, inliers if inliers.size else np.ones(len(ij), dtype=bool)) if ok]
        cov_hand_eye, robot_world, cov_robot_world = overlap.axxb_uncertainty(
            hand_eye, base_T_tcp, cam_T_target, setup, used, np.concatenate(weighting.covariances(values)))

    return CalibrationResult(
        hand_eye=hand_eye,
        robot_world=robot_world,
        sigma_rot=sigma_rot,
        sigma_tra=sigma_tra,
        weighting_history=list(weighting.history),
        covariance_hand_eye=cov_hand_eye,
        covariance_robot_world=cov_robot_world,
        residuals=np.concatenate([t.errors(values) for t in all_terms]),
        formulation=formulation,
        setup=setup,
        initializer=name,
        initial_costs=costs,
        motion_pairs=ij,
        converged=weighting.converged,
        warnings=warnings,
        sigmas_estimated=sigmas is None,
        noise_model=model,
        noise_components=components,
        model_selection=selection,
        inliers=inliers if inliers.size else np.ones(term.size, dtype=bool),
    )


def _initial(initial: Any) -> tuple[np.ndarray, np.ndarray | None] | None:
    """The checked start ``(hand_eye (4, 4), robot_world (4, 4) or None)``, or None."""
    if initial is None:
        return None
    message = "initial must be None or a pair (hand_eye, robot_world or None) of gtsam.Pose3 or (4, 4) arrays"
    if isinstance(initial, np.ndarray) and initial.shape == (2, 4, 4):
        initial = list(initial)
    if isinstance(initial, (str, bytes, gtsam.Pose3, np.ndarray)) or not isinstance(initial, Sequence):
        raise ArgumentTypeError(f"{message}, got {type(initial).__name__}: e.g. initial=(tcp_T_cam, None)")
    if len(initial) != 2:
        raise ValueError(f"{message}, got {len(initial)} items: e.g. initial=(tcp_T_cam, None)")
    hand_eye = as_pose(initial[0], "initial[0] (the hand-eye)")
    return hand_eye, None if initial[1] is None else as_pose(initial[1], "initial[1] (the robot-world)")


@functools.lru_cache(maxsize=1)
def _threadpools() -> ThreadpoolController:
    """The process's thread pools (BLAS), found once: a lookup costs ~0.6 ms, a limit through it ~10 us."""
    return ThreadpoolController()


def blas_threads(n_stations: int) -> contextlib.AbstractContextManager[Any]:
    """A context with one BLAS thread for fewer than :data:`SINGLE_THREAD_STATIONS` stations, else a no-op.

    ``threadpoolctl``'s limit of the BLAS libraries loaded when the package first calibrated (numpy's); the
    previous limits come back on exit. The limit is process-wide: other threads' BLAS calls share it
    while a small calibration runs.
    """
    if n_stations >= SINGLE_THREAD_STATIONS:
        return contextlib.nullcontext()
    return _threadpools().limit(limits=1, user_api="blas")


def solver_error(exc: RuntimeError) -> ValueError:
    """The ``ValueError`` that :func:`calibrate` raises for a ``RuntimeError`` of the solver (gtsam's).

    gtsam stops on an "indeterminate linear system" when the data leave a variable undetermined; the
    message says which variable, the likely causes and what to do.
    """
    text = " ".join(str(exc).split())
    todo = ("add stations rotated about different axes (by 20 degrees or more), check that robot and camera "
            "poses are paired per station and follow the conventions (docs/frames.md: base_T_tcp, cam_T_target, "
            "metres), or pass robust=None to see every station's residual")
    if "ndeterminant" in text or "ndeterminate" in text:
        found = re.search(r"Symbol: (\w+)", text)
        names = {key_name(HAND_EYE_KEY): "the hand-eye pose", key_name(ROBOT_WORLD_KEY): "the robot-world pose"}
        which = names.get(found.group(1) if found else "", "the calibration")
        return ValueError(
            f"the data do not determine {which}: the solver found an indeterminate linear system (the stations' "
            "rotations are nearly all about one axis, the camera poses do not follow the robot's, or too few "
            f"stations were kept as inliers); {todo}"
        )
    return ValueError(f"the solver failed on these data ({type(exc).__name__}: {text[:300]}); {todo}")


def _with_component_uncertainty(weighting: VarianceComponents, values: gtsam.Values) -> tuple[np.ndarray, np.ndarray]:
    """(hand-eye, robot-world) (6, 6) covariances with the estimated components' uncertainty."""
    _, cov = weighting.corrected_covariance(values)
    x, z = weighting.columns()[HAND_EYE_KEY], weighting.columns()[ROBOT_WORLD_KEY]
    return cov[x, x], cov[z, z]


def _camera_covariances(covariances: np.ndarray | None, n: int, formulation: str, noise: str) -> np.ndarray | None:
    """Checked (n, 6, 6) camera covariances (a new array), or None."""
    if covariances is None:
        return None
    if formulation != "AX=ZB" or noise == "paper":
        raise ValueError("camera_covariances are used by the Gaussian noise models in AX=ZB: pass "
                         "formulation='AX=ZB' and a noise other than 'paper', or leave them out")
    given = None if isinstance(covariances, (str, bytes)) else np.asarray(covariances)
    if given is None or given.dtype.kind not in "fiu":
        raise ArgumentTypeError(f"camera_covariances must be a real array of shape ({n}, 6, 6), got "
                                f"{type(covariances).__name__}" + ("" if given is None else f" of dtype {given.dtype}"))
    cov = np.array(given, dtype=float)
    if cov.shape != (n, 6, 6) or not np.all(np.isfinite(cov)):
        raise ValueError(f"camera_covariances must be finite, one 6x6 per station: shape ({n}, 6, 6), got {cov.shape}")
    if np.abs(cov - np.swapaxes(cov, 1, 2)).max() > 1e-9 * max(np.abs(cov).max(), 1e-300):
        raise ValueError("camera_covariances must be symmetric")
    bad = np.flatnonzero(np.linalg.eigvalsh(cov)[:, 0] <= 0)
    if bad.size:
        raise ValueError(f"camera_covariances of station {int(bad[0])} is not positive definite: give a covariance "
                         "(rotation first, rad^2 and m^2) with positive variances")
    return cov


def _split(term: HandEyeTerm, robust: Robust) -> list[HandEyeTerm]:
    """One batched term (fast), or one term per station when a robust kernel must act on each."""
    return [term] if robust is None else list(term.split())


def _best_closed_form(
    formulation: str,
    base_T_tcp: np.ndarray,
    fixed_T_mounted: np.ndarray,
    terms: list[HandEyeTerm],
    sigmas: tuple[float, float] | None,
) -> tuple[str, np.ndarray, np.ndarray, dict[str, float]]:
    """The closed-form candidate with the lowest paper cost: (name, hand_eye, robot_world, costs).

    Candidates are ranked by ``sum theta^2/s_rot^2 + O_tra^2/s_tra^2`` over the terms, with the fixed
    sigmas when given, else with the median over candidates of their RMS errors (a scale-free choice).
    """
    candidates: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    failures: list[str] = []
    if formulation == "AX=ZB":
        for name, method in initialization.AXZB_METHODS.items():
            try:
                candidates[name] = method(base_T_tcp, fixed_T_mounted)
            except ValueError as exc:
                failures.append(f"{name}: {exc}")
    else:
        motions = [t for t in terms if isinstance(t, MotionTerm)]
        tcp_motions = np.concatenate([t.tcp_i_T_tcp_j for t in motions])
        mounted_motions = np.concatenate([t.mounted_i_T_mounted_j for t in motions])
        for name, axxb in initialization.AXXB_METHODS.items():
            try:
                tcp_T_mounted = axxb(tcp_motions, mounted_motions)
                candidates[name] = (tcp_T_mounted, initialization.robot_world_from_stations(
                    tcp_T_mounted, base_T_tcp, fixed_T_mounted))
            except ValueError as exc:
                failures.append(f"{name}: {exc}")
    if not candidates:
        raise ValueError("no closed-form solution could be computed: " + "; ".join(failures))

    errors = {}
    for name, (tcp_T_mounted, base_T_fixed) in candidates.items():
        values = gtsam.Values()
        values.insert(HAND_EYE_KEY, to_pose3(tcp_T_mounted))
        if formulation == "AX=ZB":
            values.insert(ROBOT_WORLD_KEY, to_pose3(base_T_fixed))
        errors[name] = np.concatenate([t.errors(values) for t in terms])
    if sigmas is None:
        rms = np.array([np.sqrt(np.mean(e**2, axis=0)) for e in errors.values()])
        scale = np.maximum(np.median(rms, axis=0), 1e-15)
    else:
        scale = np.asarray(sigmas, dtype=float)
    costs = {name: float(np.sum((e / scale) ** 2)) for name, e in errors.items()}
    best = min(costs, key=lambda k: costs[k])
    return best, candidates[best][0], candidates[best][1], costs


def _robot_world_after_hand_eye(
    tcp_T_mounted: np.ndarray,
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    setup: str,
    sigmas: tuple[float, float] | None,
    robust: Robust,
) -> tuple[gtsam.Pose3, np.ndarray]:
    """Robot-world pose with the hand-eye held fixed, from every station (AX=ZB factors on it alone).

    Returns the pose and its (6, 6) covariance (conditional on the hand-eye).
    """
    term = robot_world_term(ROBOT_WORLD_KEY, tcp_T_mounted, base_T_tcp, cam_T_target, setup)
    weighting = AutoWeighting(_split(term, robust), sigmas=sigmas or (1e-3, 1e-3), fixed=sigmas is not None,
                              robust=robust)
    graph = gtsam.NonlinearFactorGraph()
    weighting.add_to(graph)
    values = gtsam.Values()
    values.insert(ROBOT_WORLD_KEY, to_pose3(initialization.robot_world_from_stations(
        tcp_T_mounted, base_T_tcp, term.fixed_T_mounted)))
    values = weighting.optimize(graph, values)
    cov = weighting.marginals(graph, values).marginalCovariance(ROBOT_WORLD_KEY)
    return values.atPose3(ROBOT_WORLD_KEY), np.array(cov)
