"""Factories for the paper's hand-eye factors: plain ``gtsam.CustomFactor`` objects.

Frame legend: see :mod:`gtsam_handeye.residuals`. ``a_T_b`` is the pose of b in a (metres).

Two set-ups share one loop, written with a "hand-side" sensor frame h carried by the tcp and a
"world-side" frame w fixed to the base:

    base_T_tcp[i] @ tcp_T_h = base_T_w @ w_T_h[i]

    setup         h (hand-eye key holds tcp_T_h)   w (robot-world key holds base_T_w)   w_T_h[i]
    eye_in_hand   cam    -> tcp_T_cam               target -> base_T_target             inv(cam_T_target[i])
    eye_to_hand   target -> tcp_T_target            cam    -> base_T_cam                cam_T_target[i]

Every factor's residual is the 9-row vector of :func:`gtsam_handeye.residuals.metric_residual`; with the
noise model of :func:`metric_noise_model` its whitened squared norm is exactly the paper's
``theta^2/sigma_rot^2 + O_tra^2/sigma_tra^2``. Factors are built from closures over immutable numpy
copies of the measurements (GTSAM_NOTES: never subclass CustomFactor).

The keys are yours: pass whatever your graph uses (``X(0)``, ``symbol('c', 0)``, ...).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence, Union

import gtsam
import numpy as np

from . import residuals
from .poses import PoseLike, se3_inv, to_matrices, to_matrix

SETUPS = ("eye_in_hand", "eye_to_hand")
ROBUST_KERNELS = ("huber", "cauchy")
#: Default thresholds of the robust kernels, on the whitened residual norm of one factor. The norm of an
#: inlier is sqrt(theta^2/s_rot^2 + O_tra^2/s_tra^2), about sqrt(2) on average with the estimated sigmas.
#: Huber: the textbook 1.345; measured on the paper's set-up with 20 % gross outliers (8 seeds) it keeps
#: the hand-eye error at 1.55x the clean one (2.0: 1.9x), with no loss on clean data. Cauchy: 2.0 (1.1x).
ROBUST_DEFAULT_K = {"huber": 1.345, "cauchy": 2.0}

Robust = Union[None, str, gtsam.noiseModel.mEstimator.Base]


def metric_noise_model(
    sigma_rot: float, sigma_tra: float, robust: Robust = None, n: int = 1
) -> gtsam.noiseModel.Base:
    """Noise model of the paper's metric for a 9-row hand-eye residual (or a batch of n of them).

    Args:
        sigma_rot: sigma of the rotation error theta [rad] (the paper's *sigma_rot).
        sigma_tra: sigma of the translation error O_tra [m] (the paper's *sigma_tra).
        robust: None, "huber", "cauchy" (default thresholds :data:`ROBUST_DEFAULT_K`), or any
            ``gtsam.noiseModel.mEstimator`` instance, wrapped around the diagonal model. A robust kernel
            acts on a whole factor, so it needs n = 1 (one factor per station).
        n: number of stations or motions in the factor.

    Returns:
        ``Diagonal.Sigmas(([sigma_rot]*3 + [sigma_tra]*6) * n)``, optionally inside ``noiseModel.Robust``.
    """
    for name, value in (("sigma_rot", sigma_rot), ("sigma_tra", sigma_tra)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    base = gtsam.noiseModel.Diagonal.Sigmas(np.tile(np.array([sigma_rot] * 3 + [sigma_tra] * 6, dtype=float), n))
    if robust is None:
        return base
    if n != 1:
        raise ValueError("a robust kernel acts on a whole factor: use one factor per station (n = 1)")
    return gtsam.noiseModel.Robust.Create(robust_estimator(robust), base)


def robust_estimator(robust: Union[str, gtsam.noiseModel.mEstimator.Base]) -> gtsam.noiseModel.mEstimator.Base:
    """An m-estimator from a name ("huber", "cauchy") or an existing ``mEstimator`` instance."""
    if isinstance(robust, gtsam.noiseModel.mEstimator.Base):
        return robust
    if robust == "huber":
        return gtsam.noiseModel.mEstimator.Huber.Create(ROBUST_DEFAULT_K["huber"])
    if robust == "cauchy":
        return gtsam.noiseModel.mEstimator.Cauchy.Create(ROBUST_DEFAULT_K["cauchy"])
    raise ValueError(f"robust must be None, one of {ROBUST_KERNELS} or a gtsam mEstimator, got {robust!r}")


def fixed_T_mounted(cam_T_target: Union[PoseLike, Sequence[PoseLike]], setup: str) -> np.ndarray:
    """The loop's ``w_T_h`` (n, 4, 4) from the camera's view of the target (see legend), one or many stations."""
    check_setup(setup)
    C = _stack(cam_T_target)
    return se3_inv(C) if setup == "eye_in_hand" else C


def mounted_motion(cam_T_target_i: PoseLike, cam_T_target_j: PoseLike, setup: str) -> np.ndarray:
    """Motion of the hand-side frame h between stations i and j, ``h_i_T_h_j`` (n, 4, 4) for n pairs.

    Eye-in-hand: the camera motion ``cam_i_T_cam_j = cam_T_target[i] @ inv(cam_T_target[j])``;
    eye-to-hand: the target motion ``target_i_T_target_j = inv(cam_T_target[i]) @ cam_T_target[j]``.
    """
    return se3_inv(fixed_T_mounted(cam_T_target_i, setup)) @ fixed_T_mounted(cam_T_target_j, setup)


def tcp_motion(base_T_tcp_i: PoseLike, base_T_tcp_j: PoseLike) -> np.ndarray:
    """Robot hand motion ``tcp_i_T_tcp_j = inv(base_T_tcp[i]) @ base_T_tcp[j]`` (n, 4, 4) for n pairs."""
    return se3_inv(_stack(base_T_tcp_i)) @ _stack(base_T_tcp_j)


def check_setup(setup: str) -> None:
    """Raise ValueError unless ``setup`` is "eye_in_hand" or "eye_to_hand"."""
    if setup not in SETUPS:
        raise ValueError(f"setup must be one of {SETUPS}, got {setup!r}")


# --------------------------------------------------------------------------------------------------
# One description per factor: plain picklable data that can (re)build the factor and evaluate the metric.


@dataclass(frozen=True)
class HandEyeTerm:
    """One hand-eye factor as data: its kind, keys and measurements (read-only numpy stacks).

    A term of kind "station", "station_fixed_hand_eye" or "motion" may hold a batch of n stations or
    motions in one factor (9n rows, one numpy evaluation per linearisation: fast); its whitened squared
    norm is then the sum of the paper's cost over the batch. Use one term per station when each needs
    its own robust kernel.

    Kinds and their keys / measurements (each measurement an (n, 4, 4) stack):
        "station":                keys (hand_eye, robot_world);          (w_T_h, base_T_tcp)
        "station_camera":         keys (hand_eye, robot_world, camera);  (base_T_tcp,)          n = 1
        "station_fixed_hand_eye": keys (robot_world,);                   (tcp_T_h, w_T_h, base_T_tcp)
        "motion":                 keys (hand_eye,);                      (h_i_T_h_j, tcp_i_T_tcp_j)
        "motion_camera":          keys (hand_eye, camera_i, camera_j);   (tcp_i_T_tcp_j,)       n = 1
    """

    kind: str
    keys: tuple[int, ...]
    measurements: tuple[np.ndarray, ...]
    metric: str = "paper"

    @property
    def size(self) -> int:
        """Number of stations or motions n in this term."""
        return len(self.measurements[-1])

    def split(self) -> list["HandEyeTerm"]:
        """One term per station or motion (e.g. for a robust kernel on each), same keys."""
        n = self.size
        return [
            HandEyeTerm(self.kind, self.keys, tuple(m[k : k + 1] if len(m) == n else m for m in self.measurements),
                        self.metric)
            for k in range(n)
        ]

    def factor(self, noise_model: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
        """A new ``gtsam.CustomFactor`` for this term; ``noise_model`` must have ``9 * size`` rows."""
        if noise_model.dim() != residuals.RESIDUAL_DIM * self.size:
            raise ValueError(
                f"noise model has {noise_model.dim()} rows, the {self.kind} term needs "
                f"{residuals.RESIDUAL_DIM * self.size}: use metric_noise_model(..., n={self.size})"
            )
        return gtsam.CustomFactor(noise_model, list(self.keys), _error_function(self))

    def predicted_and_measured(self, values: gtsam.Values) -> tuple[np.ndarray, np.ndarray]:
        """The model's predictions and the measurements, (n, 4, 4) each, at ``values``."""
        return _PREDICT[self.kind](self, [values.atPose3(k).matrix() for k in self.keys])

    def errors(self, values: gtsam.Values) -> np.ndarray:
        """The paper's metrics at ``values``: (n, 2) array of ``[theta (rad), O_tra (m)]``."""
        return residuals.metric_errors(*self.predicted_and_measured(values))


def _residual_station(term: HandEyeTerm, poses: list[np.ndarray], jac: bool):
    X, Z = poses
    S, M = term.measurements
    r, H = residuals.station_residual(X, Z, S, M, jac, term.metric)
    return r, (H[:2] if jac else None)


def _residual_station_camera(term: HandEyeTerm, poses: list[np.ndarray], jac: bool):
    X, Z, S = poses
    return residuals.station_residual(X, Z, S[None], term.measurements[0], jac, term.metric)


def _residual_station_fixed(term: HandEyeTerm, poses: list[np.ndarray], jac: bool):
    X, S, M = term.measurements
    r, H = residuals.station_residual(X[0], poses[0], S, M, jac, term.metric)
    return r, ([H[1]] if jac else None)


def _residual_motion(term: HandEyeTerm, poses: list[np.ndarray], jac: bool):
    B, A = term.measurements
    return residuals.motion_residual(poses[0], B, A, jac, term.metric)


def _residual_motion_camera(term: HandEyeTerm, poses: list[np.ndarray], jac: bool):
    X, Si, Sj = poses
    return residuals.motion_residual_with_cameras(X, Si[None], Sj[None], term.measurements[0], jac, term.metric)


_RESIDUAL: dict[str, Callable] = {
    "station": _residual_station,
    "station_camera": _residual_station_camera,
    "station_fixed_hand_eye": _residual_station_fixed,
    "motion": _residual_motion,
    "motion_camera": _residual_motion_camera,
}

_PREDICT: dict[str, Callable] = {
    "station": lambda t, p: (residuals.predict_base_T_tcp(p[0], p[1], t.measurements[0]), t.measurements[1]),
    "station_camera": lambda t, p: (residuals.predict_base_T_tcp(p[0], p[1], p[2][None]), t.measurements[0]),
    "station_fixed_hand_eye": lambda t, p: (
        residuals.predict_base_T_tcp(t.measurements[0][0], p[0], t.measurements[1]),
        t.measurements[2],
    ),
    "motion": lambda t, p: (residuals.predict_tcp_motion(p[0], t.measurements[0]), t.measurements[1]),
    "motion_camera": lambda t, p: (
        residuals.predict_tcp_motion(p[0], (se3_inv(p[1]) @ p[2])[None]),
        t.measurements[0],
    ),
}


def _error_function(term: HandEyeTerm) -> Callable:
    """The CustomFactor callback for ``term``: a closure over immutable data only."""
    residual = _RESIDUAL[term.kind]
    n_keys = len(term.keys)
    rows = residuals.RESIDUAL_DIM * term.size

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: Optional[list]) -> np.ndarray:
        poses = [values.atPose3(k).matrix() for k in this.keys()]
        r, J = residual(term, poses, H is not None)
        r = r.reshape(rows)
        if not np.all(np.isfinite(r)):
            raise ValueError(f"hand-eye factor on keys {list(term.keys)}: non-finite residual")
        if H is not None:
            # GTSAM segfaults on a wrong-shaped or unassigned Jacobian: check everything before assigning.
            if len(H) != n_keys or len(J) != n_keys:
                raise RuntimeError(f"hand-eye factor: {len(J)} Jacobians for {len(H)} keys")
            for i, Ji in enumerate(J):
                Ji = np.asarray(Ji)
                if Ji.shape[-1:] != (6,) or Ji.size != rows * 6 or Ji.dtype != np.float64:
                    raise RuntimeError(
                        f"hand-eye factor: Jacobian {i} has shape {Ji.shape} ({Ji.dtype}), expected {(rows, 6)}"
                    )
                H[i] = np.ascontiguousarray(Ji.reshape(rows, 6))
        return r

    return error


# --------------------------------------------------------------------------------------------------
# Public factories.


def _term(kind: str, keys: Sequence[int], measurements: Sequence[np.ndarray], metric: str) -> HandEyeTerm:
    """A term with read-only (n, 4, 4) copies of the measurements."""
    if metric not in residuals.METRICS:
        raise ValueError(f"metric must be one of {residuals.METRICS}, got {metric!r}")
    arrays = []
    for m in measurements:
        a = _stack(m)
        a.setflags(write=False)
        arrays.append(a)
    return HandEyeTerm(kind, tuple(int(k) for k in keys), tuple(arrays), metric)


def _stack(poses: Union[PoseLike, Sequence[PoseLike]]) -> np.ndarray:
    """(n, 4, 4) copy of one pose or of a sequence / stack of poses."""
    if isinstance(poses, gtsam.Pose3):
        return to_matrix(poses)[None]
    if isinstance(poses, np.ndarray):
        return np.array(poses, dtype=float).reshape(-1, 4, 4)
    return to_matrices(poses).reshape(-1, 4, 4)


def station_term(
    hand_eye_key: int,
    robot_world_key: int,
    base_T_tcp: PoseLike,
    cam_T_target: PoseLike,
    setup: str = "eye_in_hand",
    metric: str = "paper",
) -> HandEyeTerm:
    """Data of one AX=ZB station factor; see :func:`station_factor`."""
    return _term("station", (hand_eye_key, robot_world_key), (fixed_T_mounted(cam_T_target, setup), base_T_tcp), metric)


def station_factor(
    hand_eye_key: int,
    robot_world_key: int,
    base_T_tcp: PoseLike,
    cam_T_target: PoseLike,
    noise_model: gtsam.noiseModel.Base,
    setup: str = "eye_in_hand",
    metric: str = "paper",
) -> gtsam.CustomFactor:
    """AX=ZB factor of one station on (hand-eye, robot-world).

    Args:
        hand_eye_key: key of ``tcp_T_cam`` (eye-in-hand) or ``tcp_T_target`` (eye-to-hand), a Pose3.
        robot_world_key: key of ``base_T_target`` (eye-in-hand) or ``base_T_cam`` (eye-to-hand), a Pose3.
        base_T_tcp: the robot's reading (4, 4) or Pose3 [m]; or n of them, (n, 4, 4) or a sequence,
            for one batched factor of n stations.
        cam_T_target: the camera's pose of the target [m] (what PnP returns), shaped as ``base_T_tcp``.
        noise_model: from :func:`metric_noise_model` (9 rows; ``n=n`` for a batch).
        setup: "eye_in_hand" or "eye_to_hand".
        metric: "paper" (exact O_tra) or "rms".
    """
    return station_term(hand_eye_key, robot_world_key, base_T_tcp, cam_T_target, setup, metric).factor(noise_model)


def station_camera_term(
    hand_eye_key: int, robot_world_key: int, camera_key: int, base_T_tcp: PoseLike, metric: str = "paper"
) -> HandEyeTerm:
    """Data of one AX=ZB station factor with the camera pose as a variable; see :func:`station_camera_factor`."""
    return _term("station_camera", (hand_eye_key, robot_world_key, camera_key), (base_T_tcp,), metric)


def station_camera_factor(
    hand_eye_key: int,
    robot_world_key: int,
    camera_key: int,
    base_T_tcp: PoseLike,
    noise_model: gtsam.noiseModel.Base,
    metric: str = "paper",
) -> gtsam.CustomFactor:
    """AX=ZB factor of one station whose camera pose is a variable (SLAM / visual odometry).

    The camera key holds ``w_T_h[i]``: eye-in-hand ``world_T_cam[i]`` (the camera in the target frame,
    ``target_T_cam``, or in any fixed world frame such as a visual-odometry map, with the robot-world
    key then holding ``base_T_world``); eye-to-hand ``cam_T_target[i]``.

    Args:
        hand_eye_key: key of ``tcp_T_cam`` (eye-to-hand ``tcp_T_target``).
        robot_world_key: key of ``base_T_world`` (``base_T_target``; eye-to-hand ``base_T_cam``).
        camera_key: key of the camera pose ``world_T_cam[i]`` of this station.
        base_T_tcp: the robot's reading (4, 4) or Pose3 [m].
        noise_model: from :func:`metric_noise_model`.
        metric: "paper" or "rms".
    """
    return station_camera_term(hand_eye_key, robot_world_key, camera_key, base_T_tcp, metric).factor(noise_model)


def robot_world_term(
    robot_world_key: int,
    tcp_T_cam: PoseLike,
    base_T_tcp: PoseLike,
    cam_T_target: PoseLike,
    setup: str = "eye_in_hand",
    metric: str = "paper",
) -> HandEyeTerm:
    """Data of an AX=ZB station factor on the robot-world pose alone, the hand-eye held fixed.

    Used to estimate ``base_T_target`` after an AX=XB calibration, from every station.
    """
    S = fixed_T_mounted(cam_T_target, setup)
    return _term("station_fixed_hand_eye", (robot_world_key,), (tcp_T_cam, S, base_T_tcp), metric)


def motion_term(
    hand_eye_key: int, tcp_i_T_tcp_j: PoseLike, mounted_i_T_mounted_j: PoseLike, metric: str = "paper"
) -> HandEyeTerm:
    """Data of one AX=XB motion factor; see :func:`motion_factor`."""
    return _term("motion", (hand_eye_key,), (mounted_i_T_mounted_j, tcp_i_T_tcp_j), metric)


def motion_factor(
    hand_eye_key: int,
    tcp_i_T_tcp_j: PoseLike,
    mounted_i_T_mounted_j: PoseLike,
    noise_model: gtsam.noiseModel.Base,
    metric: str = "paper",
) -> gtsam.CustomFactor:
    """AX=XB factor of one motion on the hand-eye pose.

    Args:
        hand_eye_key: key of ``tcp_T_cam`` (eye-to-hand: ``tcp_T_target``).
        tcp_i_T_tcp_j: the robot's motion (4, 4) [m], see :func:`tcp_motion`; or n of them (n, 4, 4)
            for one batched factor.
        mounted_i_T_mounted_j: the camera's motion ``cam_i_T_cam_j`` (eye-to-hand: the target's), see
            :func:`mounted_motion`, shaped as ``tcp_i_T_tcp_j``.
        noise_model: from :func:`metric_noise_model` (``n=n`` for a batch).
        metric: "paper" or "rms".
    """
    return motion_term(hand_eye_key, tcp_i_T_tcp_j, mounted_i_T_mounted_j, metric).factor(noise_model)


def motion_camera_term(
    hand_eye_key: int, camera_i_key: int, camera_j_key: int, tcp_i_T_tcp_j: PoseLike, metric: str = "paper"
) -> HandEyeTerm:
    """Data of one AX=XB factor with both camera poses as variables; see :func:`motion_camera_factor`."""
    return _term("motion_camera", (hand_eye_key, camera_i_key, camera_j_key), (tcp_i_T_tcp_j,), metric)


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


def motion_pairs(n_stations: int, pairs: Union[str, Sequence[tuple[int, int]]] = "consecutive") -> list[tuple[int, int]]:
    """Station index pairs (i, j) forming AX=XB motions.

    Args:
        n_stations: number of stations N.
        pairs: "consecutive" ((0,1), (1,2), ...), "all" (every i < j), or an explicit list of pairs.
    """
    if pairs == "consecutive":
        return [(i, i + 1) for i in range(n_stations - 1)]
    if pairs == "all":
        return [(i, j) for i in range(n_stations) for j in range(i + 1, n_stations)]
    if isinstance(pairs, str):
        raise ValueError(f"pairs must be 'consecutive', 'all' or a list of (i, j), got {pairs!r}")
    out = [(int(i), int(j)) for i, j in pairs]
    for i, j in out:
        if not (0 <= i < n_stations and 0 <= j < n_stations and i != j):
            raise ValueError(f"motion pair ({i}, {j}) is not a pair of distinct stations in 0..{n_stations - 1}")
    return out
