"""The joint model of a calibration with a scale, a drifting world or a clock offset, and its solve.

Frames: see docs/frames.md (``mounted`` / ``fixed``: the sensor frames the tcp carries / the base holds;
eye-in-hand: the camera / the target or a visual odometry's map). What the model adds to the station loop
``base_T_tcp[i] @ tcp_T_mounted = base_T_fixed @ fixed_T_mounted[i]``:

    scale        S(fixed_T_mounted[i]): the sensor's translations times s [m per sensor unit] (monocular VO)
    drift        base_T_fixed[i] per station, a random walk (:class:`~gtsam_handeye.factors.sequence_terms.DriftTerm`)
    clock        base_T_tcp(t_i - d): the robot's stream interpolated at the camera stamp minus the offset d

Every added unknown is a variable of one graph beside the hand-eye (keys of the standalone graph:
:mod:`gtsam_handeye.factors.keys`), and every added noise
(the drift's random walk, the camera stamps' jitter) is a variance component re-estimated between solves with
the sensors' (the paper's automatic weighting, generalised:
:class:`~gtsam_handeye.weighting.components.VarianceComponents`).
The pipeline around it: :mod:`gtsam_handeye.pipeline.extended`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np

from gtsam_handeye.factors.drift_batches import DriftChainTerm, DriftStationTerm, drift_terms
from gtsam_handeye.factors.factories import mounted_motion, tcp_motion
from gtsam_handeye.factors.keys import HAND_EYE_KEY, OFFSET_KEY, SCALE_KEY, robot_world_key
from gtsam_handeye.factors.motion_terms import MotionTerm
from gtsam_handeye.factors.sequence_terms import DriftTerm, StreamStationTerm
from gtsam_handeye.factors.terms import HandEyeTerm, StationTerm
from gtsam_handeye.geometry.poses import se3_inv, to_pose3
from gtsam_handeye.geometry.residuals import scale_translations
from gtsam_handeye.results import CalibrationResult, WeightingRound
from gtsam_handeye.start import initialization
from gtsam_handeye.weighting import variance
from gtsam_handeye.weighting.components import VarianceComponents

#: Lower bound of a drift component, as a fraction of the station noise's variance of its block: a drift
#: estimated at zero would otherwise whiten its links by ~1e12 and spoil the solver's conditioning (the
#: bound's sigma is 1e-3 of the station noise: tighter than any effect on the estimate).
DRIFT_FLOOR = 1e-6
#: The joint solve's round limit and tolerance (the start is the standard calibration's solution).
JOINT_RTOL = 1e-2


@dataclass(frozen=True)
class Stream:
    """A robot stream and the camera stamps of the stations: the clock offset d as a variable.

    Attributes:
        robot_stamps: (M,) robot stamps, strictly increasing [s, robot clock].
        robot_poses: (M, 4, 4) robot readings ``base_T_tcp`` [m].
        camera_stamps: (n,) the stations' camera stamps [s, camera clock].
        offset: the start value of d = camera clock minus robot clock [s].
        estimate: whether d is a variable (else it is held at ``offset``).
    """

    robot_stamps: np.ndarray
    robot_poses: np.ndarray
    camera_stamps: np.ndarray
    offset: float
    estimate: bool = True


@dataclass
class Joint:
    """One joint solve: its weighting, graph and solution, and what the result needs from them."""

    weighting: VarianceComponents
    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    stations: list[HandEyeTerm]
    robot_world_keys: list[int]
    log_evidence: float = 0.0
    covariances: dict[int, np.ndarray] = field(default_factory=dict)


def joint_terms(
    base_T_tcp: np.ndarray,
    fixed_T_mounted: np.ndarray,
    drift: bool,
    scale: bool,
    stream: Stream | None,
    steps: np.ndarray | None = None,
) -> tuple[list[HandEyeTerm], list[HandEyeTerm], list[int]]:
    """The station terms, the drift links and the robot-world keys of a joint solve.

    Args:
        base_T_tcp: (n, 4, 4) robot readings at the stations [m] (unused with a ``stream`` whose offset is
            estimated: the readings are then interpolated in it).
        fixed_T_mounted: (n, 4, 4) the sensor's poses [m, or sensor units with ``scale``].
        drift: one robot-world pose per station, linked by random-walk terms (else one pose).
        scale: the sensor's translations times a scale variable.
        stream: the robot stream and camera stamps (the clock offset a variable, or held: ``stream.estimate``).
        steps: (n - 1,) the random walk's length between neighbouring stations (default 1 each).

    Returns:
        ``(stations, links, robot_world_keys)``.
    """
    n = len(fixed_T_mounted)
    s_key = SCALE_KEY if scale else None
    z_keys = [robot_world_key(i) for i in range(n)] if drift else [robot_world_key(0)]
    if stream is not None:  # the offset a variable, or held (the stream still gives the clock's noise map)
        batch: HandEyeTerm = StreamStationTerm(HAND_EYE_KEY, z_keys[0], OFFSET_KEY if stream.estimate else None,
                                               stream.robot_stamps,
                                               stream.robot_poses, stream.camera_stamps, fixed_T_mounted,
                                               "gaussian", s_key, stream.offset)
    else:
        batch = StationTerm(HAND_EYE_KEY, z_keys[0], base_T_tcp, fixed_T_mounted, "gaussian", s_key)
    if not drift:
        return [batch], [], z_keys
    steps = np.ones(n - 1) if steps is None else np.asarray(steps, dtype=float)
    assert isinstance(batch, (StationTerm, StreamStationTerm))
    station_terms, link_terms = drift_terms(batch, z_keys, steps, s_key)
    return list(station_terms), list(link_terms), z_keys


@dataclass(frozen=True)
class JointSettings:
    """What every joint solve of one calibration shares.

    Attributes:
        model: the noise model (a name of :data:`gtsam_handeye.weighting.variance.MODELS`).
        start_sigmas: sigmas per component label to start from (e.g. the standard calibration's).
        camera_frame: "mounted" (eye-in-hand) or "fixed" (eye-to-hand).
        scale0: the start scale [m per sensor unit], or None for a metric sensor.
        stream: the robot stream when the clock offset is a variable (or held: ``stream.estimate``), or None.
        max_rounds: the weighting's round limit.
        progress: called with every round, or None.
    """

    model: str
    start_sigmas: dict[str, float]
    camera_frame: str
    scale0: float | None
    stream: Stream | None
    max_rounds: int
    progress: Callable[[WeightingRound], None] | None


def solve_joint(
    base_T_tcp: np.ndarray,
    fixed_T_mounted: np.ndarray,
    tcp_T_mounted0: np.ndarray,
    settings: JointSettings,
    drift: bool = False,
    steps: np.ndarray | None = None,
    base_T_fixed0: np.ndarray | None = None,
) -> Joint:
    """Solve the joint model (hand-eye, robot-world pose(s), scale, clock offset) from a start.

    Args:
        base_T_tcp: (n, 4, 4) robot readings at the stations [m] (at the start offset with a stream).
        fixed_T_mounted: (n, 4, 4) the sensor's poses as measured [m, or sensor units].
        tcp_T_mounted0: (4, 4) the start hand-eye [m].
        settings: the model, start, frames, scale, stream and rounds (:class:`JointSettings`).
        drift: the drift model (one robot-world pose per station) instead of one robot-world pose.
        steps: (n - 1,) the drift's random-walk length between neighbouring stations.
        base_T_fixed0: (4, 4) start robot-world pose without drift (default: from the stations).
    """
    scale0, stream, model, camera_frame = settings.scale0, settings.stream, settings.model, settings.camera_frame
    start_sigmas, max_rounds, progress = settings.start_sigmas, settings.max_rounds, settings.progress
    stations, links, z_keys = joint_terms(base_T_tcp, fixed_T_mounted, drift, scale0 is not None, stream, steps)
    metric_sensor = fixed_T_mounted if scale0 is None else scale_translations(fixed_T_mounted, scale0)
    values = gtsam.Values()
    values.insert(HAND_EYE_KEY, to_pose3(tcp_T_mounted0))
    if drift:  # every station's own robot-world pose: the loop closed exactly at the start hand-eye
        per_station = base_T_tcp @ tcp_T_mounted0 @ se3_inv(metric_sensor)
        for z, pose in zip(z_keys, per_station):
            values.insert(z, to_pose3(pose))
    else:
        start = base_T_fixed0 if base_T_fixed0 is not None else initialization.robot_world_from_stations(
            tcp_T_mounted0, base_T_tcp, metric_sensor)
        values.insert(z_keys[0], to_pose3(start))
    if scale0 is not None:
        values.insert(SCALE_KEY, float(scale0))
    if stream is not None and stream.estimate:
        values.insert(OFFSET_KEY, float(stream.offset))

    groups = variance.MODELS[model] + ((variance.DRIFT,) if drift else ())
    if stream is not None:  # the camera stamps' jitter: along each station's motion
        groups += (variance.CLOCK,)
    start = variance.refine(start_sigmas, groups)
    minimum = None
    if drift:
        labels = variance.component_labels(groups)
        station = {"r": max(v for lab, v in zip(labels, start) if ".r" in lab and not lab.startswith("drift")),
                   "t": max(v for lab, v in zip(labels, start) if ".t" in lab and not lab.startswith("drift"))}
        minimum = np.array([DRIFT_FLOOR * station[lab.split(".")[1][0]] if lab.startswith("drift") else 0.0
                            for lab in labels])
        if links:
            start = _drift_start(stations, links, values, groups, start, minimum, camera_frame)
        # The per-station poses close every loop exactly: re-estimated there, the stations' noise would be
        # zero and stay there (a multiplicative fixed point). One solve at the start components first.
        held = VarianceComponents(stations + links, groups=groups, camera_frame=camera_frame, variances=start,
                                  fixed=True)
        graph = gtsam.NonlinearFactorGraph()
        held.add_to(graph)
        values = held.optimize(graph, values)
    weighting = VarianceComponents(stations + links, groups=groups, camera_frame=camera_frame, variances=start,
                                   minimum=minimum)
    graph = gtsam.NonlinearFactorGraph()
    weighting.add_to(graph)
    values = weighting.optimize(graph, values, max_rounds=max_rounds, rtol=JOINT_RTOL, progress=progress)
    joint = Joint(weighting, graph, values, stations, z_keys)
    joint.log_evidence = log_evidence(weighting, values)
    return joint


def _drift_start(stations: list[HandEyeTerm], links: list[HandEyeTerm], values: gtsam.Values,
                 groups: tuple[variance.NoiseGroup, ...], start: np.ndarray, minimum: np.ndarray,
                 camera_frame: str) -> np.ndarray:
    """``start`` with the drift's components from the spread of the per-station robot-world poses.

    Each per-station pose carries its station's noise, ``Cov(Z_i) = J_i^-1 Cov_i J_i^-T`` (J_i the
    residual's Jacobian in Z_i); a link's spread is the walk's step plus both stations' share. The walk's
    start is the spread less that share, per block (at least a twentieth of the spread).
    """
    labels = variance.component_labels(groups)
    own = [g for g in groups if g.name not in ("drift", "clock")]
    station_theta = np.array([v for lab, v in zip(labels, start) if not lab.startswith(("drift", "clock"))])
    covs = np.concatenate(VarianceComponents(stations, groups=tuple(own), camera_frame=camera_frame,
                                             variances=station_theta, fixed=True).covariances(values))
    assert all(isinstance(t, DriftStationTerm) for t in stations)
    J = np.concatenate([t.evaluate_compact(t.poses_at(values))[1][1]  # type: ignore[attr-defined]
                        for t in stations])  # (n, 6, 6): each residual's Jacobian in its own robot-world pose
    J_inv = np.linalg.inv(J)
    z_cov = J_inv @ covs @ np.swapaxes(J_inv, -1, -2)
    diffs = np.concatenate([t.residual(t.poses_at(values), False)[0] for t in links])
    units = np.ones(6)
    if values.exists(SCALE_KEY):  # the links' translation is in camera units
        units[3:] = 1.0 / values.atDouble(SCALE_KEY) ** 2
    share = np.mean(np.diagonal(z_cov[:-1] + z_cov[1:], axis1=1, axis2=2), axis=0) * units
    spread = np.mean(diffs**2, axis=0)
    walk = {"r": max(spread[:3].mean() - share[:3].mean(), 0.05 * spread[:3].mean()),
            "t": max(spread[3:].mean() - share[3:].mean(), 0.05 * spread[3:].mean())}
    return np.array([max(walk["r" if ".r" in lab else "t"], m) if lab.startswith("drift") else v
                     for lab, v, m in zip(labels, start, minimum)])


def log_evidence(weighting: VarianceComponents, values: gtsam.Values) -> float:
    """The Laplace approximation of the log marginal likelihood of the data of ``weighting``'s terms.

    ``log L - log det(N) / 2 + p log(2 pi) / 2`` with N (p x p) the information of all the unknowns: the
    likelihood with every unknown integrated out under a flat prior (exact for a linear Gaussian model).
    A drift model's links are the random walk's prior of its robot-world poses, so the evidence of the
    AX=ZB and of the drift model of the same stations compare; a walk in camera units (with a scale s)
    is a density of the poses in metres times ``s^-3`` per link (its translation rows are divided by s).
    """
    logdet, p = weighting.information_logdet(values)
    if not np.isfinite(logdet):
        return -np.inf
    scaled_links = sum(t.size for t in weighting.terms
                       if isinstance(t, (DriftTerm, DriftChainTerm)) and t.scale_key is not None)
    units = 3.0 * scaled_links * np.log(values.atDouble(SCALE_KEY)) if scaled_links else 0.0
    return float(weighting.log_likelihood(values) - 0.5 * logdet + 0.5 * p * np.log(2 * np.pi) - units)


def joint_covariances(joint: Joint, keys: list[int], corrected: bool) -> dict[int, np.ndarray]:
    """The covariance of each of ``keys`` ((6, 6) per pose, (1, 1) per float) at the joint solution.

    ``corrected``: include the estimated components' uncertainty (Kenward-Roger), else ``gtsam.Marginals``.
    """
    if corrected:
        _, cov = joint.weighting.corrected_covariance(joint.values)
        cols = joint.weighting.columns()
        return {k: cov[cols[k], cols[k]] for k in keys}
    marginals = gtsam.Marginals(joint.graph, joint.values)
    return {k: np.atleast_2d(np.array(marginals.marginalCovariance(k))) for k in keys}


def solve_axxb_scaled(first: CalibrationResult, base_T_tcp: np.ndarray, cam_T_target: np.ndarray, setup: str,
                      settings: JointSettings) -> Joint:
    """AX=XB motions of the inliers with the scale as a variable, from the standard AX=XB solution."""
    used = [p for p, ok in zip(first.motion_pairs, first.inliers) if ok]
    i, j = np.array(used).T
    term = MotionTerm(HAND_EYE_KEY, tcp_motion(base_T_tcp[i], base_T_tcp[j]),
                      mounted_motion(cam_T_target[i], cam_T_target[j], setup), "gaussian", SCALE_KEY)
    values = gtsam.Values()
    values.insert(HAND_EYE_KEY, first.hand_eye)
    assert settings.scale0 is not None  # the scaled AX=XB solve: a sensor known up to scale
    values.insert(SCALE_KEY, float(settings.scale0))
    groups = variance.MODELS[settings.model]
    weighting = VarianceComponents([term], groups=groups, camera_frame=settings.camera_frame,
                                   variances=variance.refine(settings.start_sigmas, groups))
    graph = gtsam.NonlinearFactorGraph()
    weighting.add_to(graph)
    values = weighting.optimize(graph, values, max_rounds=settings.max_rounds, rtol=JOINT_RTOL,
                                progress=settings.progress)
    return Joint(weighting, graph, values, [term], [])


def implied_sigmas(joint: Joint) -> tuple[float, float]:
    """The RMS rotation [rad] and translation [m] per station the stations' covariances imply (links left out)."""
    covs = np.concatenate(joint.weighting.covariances(joint.values)[:len(joint.stations)])
    return (float(np.sqrt(np.mean(np.trace(covs[:, :3, :3], axis1=1, axis2=2)))),
            float(np.sqrt(np.mean(np.trace(covs[:, 3:, 3:], axis1=1, axis2=2)))))
