"""``calibrate()``: the standalone hand-eye calibration (Strobl & Hirzinger 2006) on top of the factors.

Frame legend (``a_T_b`` = pose of b in a, metres, radians):

    setup         data per station i                         result.hand_eye   result.robot_world
    eye_in_hand   base_T_tcp[i], cam_T_target[i]             tcp_T_cam         base_T_target
    eye_to_hand   base_T_tcp[i], cam_T_target[i]             tcp_T_target      base_T_cam

``base_T_tcp`` is the robot's reading (tool flange in the robot base); ``cam_T_target`` is the pose of
the calibration target in the camera (what PnP / ``cv2.solvePnP`` / camera calibration return).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence, Union

import gtsam
import numpy as np

from . import initialization
from .factors import (
    Robust,
    check_setup,
    mounted_motion,
    motion_pairs,
    motion_term,
    robot_world_term,
    station_term,
    tcp_motion,
    fixed_T_mounted,
)
from .poses import PoseLike, PoseSequence, to_matrix, to_pose3
from .validation import as_pose_stack, check_rotations_determine, check_station_pair
from .weighting import AutoWeighting, WeightingRound

FORMULATIONS = ("AX=ZB", "AX=XB")
HAND_EYE_KEY = gtsam.symbol("x", 0)
ROBOT_WORLD_KEY = gtsam.symbol("z", 0)


@dataclass(frozen=True)
class CalibrationResult:
    """The result of :func:`calibrate`.

    Attributes:
        hand_eye: ``tcp_T_cam`` (eye-in-hand) or ``tcp_T_target`` (eye-to-hand).
        robot_world: ``base_T_target`` (eye-in-hand) or ``base_T_cam`` (eye-to-hand); for AX=XB estimated
            after the hand-eye from every station.
        sigma_rot: estimated (or the given fixed) sigma of the robot's rotation error theta [rad].
        sigma_tra: estimated (or given) sigma of the translation error O_tra [m].
        weighting_history: one :class:`~gtsam_handeye.weighting.WeightingRound` per solve.
        covariance_hand_eye: (6, 6) covariance of ``hand_eye`` in GTSAM's Pose3 tangent (rotation first,
            [rad, m], right perturbation), from ``gtsam.Marginals``.
        covariance_robot_world: (6, 6) likewise for ``robot_world``.
        residuals: (n, 2) ``[theta (rad), O_tra (m)]`` per station (AX=ZB) or motion (AX=XB).
        formulation: "AX=ZB" or "AX=XB".
        setup: "eye_in_hand" or "eye_to_hand".
        initializer: the closed-form method the solver started from ("given" for a caller's start).
        initial_costs: the paper's cost of each closed-form candidate, with the sigmas used to rank them.
        motion_pairs: the station pairs (i, j) of the AX=XB motions (empty for AX=ZB).
        converged: whether the automatic weighting settled within its round limit.
        warnings: messages about weakly determined data.
    """

    hand_eye: gtsam.Pose3
    robot_world: gtsam.Pose3
    sigma_rot: float
    sigma_tra: float
    weighting_history: list[WeightingRound]
    covariance_hand_eye: np.ndarray
    covariance_robot_world: np.ndarray
    residuals: np.ndarray
    formulation: str
    setup: str
    initializer: str
    initial_costs: dict[str, float]
    motion_pairs: list[tuple[int, int]] = field(default_factory=list)
    converged: bool = True
    warnings: list[str] = field(default_factory=list)

    @property
    def hand_eye_std(self) -> np.ndarray:
        """1-sigma uncertainty of ``hand_eye``, (6,): rotation about x, y, z [rad], translation [m]."""
        return np.sqrt(np.diag(self.covariance_hand_eye))

    @property
    def robot_world_std(self) -> np.ndarray:
        """1-sigma uncertainty of ``robot_world``, (6,), as :attr:`hand_eye_std`."""
        return np.sqrt(np.diag(self.covariance_robot_world))


def calibrate(
    base_T_tcp: PoseSequence,
    cam_T_target: PoseSequence,
    formulation: str = "AX=ZB",
    setup: str = "eye_in_hand",
    sigmas: Optional[tuple[float, float]] = None,
    robust: Robust = None,
    pairs: Union[str, Sequence[tuple[int, int]]] = "consecutive",
    initial: Optional[tuple[PoseLike, Optional[PoseLike]]] = None,
    max_rounds: int = 20,
    start_sigmas: Optional[tuple[float, float]] = None,
    progress: Optional[Callable[[WeightingRound], None]] = None,
) -> CalibrationResult:
    """Hand-eye (and robot-world) calibration with the paper's metric and automatic weighting.

    Args:
        base_T_tcp: N robot readings, sequence of ``gtsam.Pose3`` or array (N, 4, 4) [m].
        cam_T_target: N camera poses of the target, same form [m].
        formulation: "AX=ZB" (stations; estimates hand-eye and robot-world jointly; best when the robot's
            pose errors are independent per station) or "AX=XB" (motions; best when the robot's errors
            accumulate over motions).
        setup: "eye_in_hand" (camera on the tcp) or "eye_to_hand" (camera fixed, target on the tcp).
        sigmas: None for the automatic weighting (Sec. III-D), or ``(sigma_rot [rad], sigma_tra [m])`` to
            fix them.
        robust: None, "huber", "cauchy" or a ``gtsam.noiseModel.mEstimator``: a robust kernel per station
            (motion); the sigmas are then re-estimated from medians.
        pairs: AX=XB only: "consecutive", "all" or a list of station pairs (i, j).
        initial: optional start ``(hand_eye, robot_world or None)``; default: the closed-form solution
            with the lowest cost among Tsai-Lenz, Park-Martin, Daniilidis (AX=XB) / Shah, linear (AX=ZB).
        max_rounds: maximum re-weighting rounds.
        start_sigmas: automatic weighting only: ``(sigma_rot, sigma_tra)`` of the first solve (the paper's
            "arbitrary prior weighting", Fig. 2); default: re-estimated from the residuals at the start.
        progress: called with every :class:`WeightingRound` as it completes.

    Returns:
        A :class:`CalibrationResult`.

    Raises:
        ValueError: bad input (shapes, lengths, NaN/inf, non-rotations, fewer than 3 stations, rotations
            all about one axis), with a message saying what to change. Inputs are never modified.
    """
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    check_setup(setup)
    for name, pair in (("sigmas", sigmas), ("start_sigmas", start_sigmas)):
        if pair is not None and (len(pair) != 2 or not all(np.isfinite(s) and s > 0 for s in pair)):
            raise ValueError(f"{name} must be None or (sigma_rot_rad, sigma_tra_m), both > 0, got {pair!r}")
    B = as_pose_stack(base_T_tcp, "base_T_tcp")
    C = as_pose_stack(cam_T_target, "cam_T_target")
    check_station_pair(B, C)
    warnings = check_rotations_determine(B)
    S = fixed_T_mounted(C, setup)  # w_T_h per station: the loop is B[i] @ hand_eye = robot_world @ S[i]

    if formulation == "AX=ZB":
        terms = _split(station_term(HAND_EYE_KEY, ROBOT_WORLD_KEY, B, C, setup), robust)
        ij: list[tuple[int, int]] = []
    else:
        ij = motion_pairs(len(B), pairs)
        i, j = np.array(ij).T
        terms = _split(motion_term(HAND_EYE_KEY, tcp_motion(B[i], B[j]), mounted_motion(C[i], C[j], setup)), robust)

    if initial is not None:
        X0 = to_matrix(initial[0])
        Z0 = to_matrix(initial[1]) if initial[1] is not None else initialization.robot_world_from_stations(X0, B, S)
        name, costs = "given", {}
    else:
        name, X0, Z0, costs = _best_closed_form(formulation, B, S, terms, sigmas)

    owner = AutoWeighting(terms, sigmas=sigmas or start_sigmas or (1e-3, 1e-3), fixed=sigmas is not None,
                           robust=robust)
    graph = gtsam.NonlinearFactorGraph()
    owner.add_to(graph)
    values = gtsam.Values()
    values.insert(HAND_EYE_KEY, to_pose3(X0))
    if formulation == "AX=ZB":
        values.insert(ROBOT_WORLD_KEY, to_pose3(Z0))
    values = owner.optimize(graph, values, max_rounds=max_rounds, sigmas_from_initial=start_sigmas is None,
                            progress=progress)
    marginals = owner.marginals(graph, values)
    X = values.atPose3(HAND_EYE_KEY)

    if formulation == "AX=ZB":
        Z = values.atPose3(ROBOT_WORLD_KEY)
        cov_z = marginals.marginalCovariance(ROBOT_WORLD_KEY)
    else:
        Z, cov_z = _robot_world_after_hand_eye(X.matrix(), B, C, setup, owner.sigmas if sigmas else None, robust)

    return CalibrationResult(
        hand_eye=X,
        robot_world=Z,
        sigma_rot=owner.sigmas[0],
        sigma_tra=owner.sigmas[1],
        weighting_history=list(owner.history),
        covariance_hand_eye=np.array(marginals.marginalCovariance(HAND_EYE_KEY)),
        covariance_robot_world=np.array(cov_z),
        residuals=owner.errors(values),
        formulation=formulation,
        setup=setup,
        initializer=name,
        initial_costs=costs,
        motion_pairs=ij,
        converged=owner.converged,
        warnings=warnings,
    )


def _split(term, robust: Robust) -> list:
    """One batched term (fast), or one term per station when a robust kernel must act on each."""
    return [term] if robust is None else term.split()


def _best_closed_form(
    formulation: str,
    B: np.ndarray,
    S: np.ndarray,
    terms: list,
    sigmas: Optional[tuple[float, float]],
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
                candidates[name] = method(B, S)
            except ValueError as exc:
                failures.append(f"{name}: {exc}")
    else:
        A = np.concatenate([t.measurements[1] for t in terms])
        Bm = np.concatenate([t.measurements[0] for t in terms])
        for name, method in initialization.AXXB_METHODS.items():
            try:
                X = method(A, Bm)
                candidates[name] = (X, initialization.robot_world_from_stations(X, B, S))
            except ValueError as exc:
                failures.append(f"{name}: {exc}")
    if not candidates:
        raise ValueError("no closed-form solution could be computed: " + "; ".join(failures))

    errors = {}
    for name, (X, Z) in candidates.items():
        values = gtsam.Values()
        values.insert(HAND_EYE_KEY, to_pose3(X))
        if formulation == "AX=ZB":
            values.insert(ROBOT_WORLD_KEY, to_pose3(Z))
        errors[name] = np.concatenate([t.errors(values) for t in terms])
    if sigmas is None:
        rms = np.array([np.sqrt(np.mean(e**2, axis=0)) for e in errors.values()])
        scale = np.maximum(np.median(rms, axis=0), 1e-15)
    else:
        scale = np.asarray(sigmas, dtype=float)
    costs = {name: float(np.sum((e / scale) ** 2)) for name, e in errors.items()}
    best = min(costs, key=costs.get)
    return best, candidates[best][0], candidates[best][1], costs


def _robot_world_after_hand_eye(
    X: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    setup: str,
    sigmas: Optional[tuple[float, float]],
    robust: Robust,
) -> tuple[gtsam.Pose3, np.ndarray]:
    """Robot-world pose with the hand-eye held fixed, from every station (AX=ZB factors on Z alone).

    Returns the pose and its (6, 6) covariance (conditional on the hand-eye).
    """
    term = robot_world_term(ROBOT_WORLD_KEY, X, B, C, setup)
    S = term.measurements[1]  # the stations' w_T_h, as the term holds them
    terms = _split(term, robust)
    owner = AutoWeighting(terms, sigmas=sigmas or (1e-3, 1e-3), fixed=sigmas is not None, robust=robust)
    graph = gtsam.NonlinearFactorGraph()
    owner.add_to(graph)
    values = gtsam.Values()
    values.insert(ROBOT_WORLD_KEY, to_pose3(initialization.robot_world_from_stations(X, B, S)))
    values = owner.optimize(graph, values)
    cov = owner.marginals(graph, values).marginalCovariance(ROBOT_WORLD_KEY)
    return values.atPose3(ROBOT_WORLD_KEY), np.array(cov)
