"""Maximum-likelihood oracles and Cramer-Rao bounds for measurement models where the errors arise.

:mod:`.crb` covers errors that are Gaussian in the SE(3) tangent of each reading. This module covers two
models whose errors arise elsewhere, each solved exactly by maximum likelihood (ML) with GTSAM and bounded
by the Cramer-Rao lower bound (CRLB) of the same likelihood:

* **rvec space** (OpenCV's hand-eye test): a pose ``T = (R, t)`` is measured as ``z = [rvec(R); t] + n``
  with ``rvec`` the Rodrigues vector (``Rot3.Logmap``) and ``n ~ N(0, diag(s_r^2 I_3, s_t^2 I_3))``
  (:class:`RvecNoise`): the camera's ``cam_T_target`` and, where the robot is noisy, the robot's reading
  (OpenCV perturbs ``tcp_T_base`` eye-to-hand). Seen in the camera frame, a rotation error of the target's
  pose turns the target about its own origin, not about the camera.
* **pixels** (PnP): the corners ``p_j`` (M, 3) of a planar target, in the target frame [m], seen by a
  pinhole camera ``K`` (3, 3) as ``u_ij = proj(K, cam_T_target[i] p_j) + n``, ``n ~ N(0, s_px^2 I_2)``;
  the camera poses are not measured at all: the oracle fits the corners and the hand-eye jointly.

Unknowns (the neutral names of :mod:`.geometries`): the hand-eye ``X = tcp_T_mounted`` and the robot-world
``Z = base_T_fixed``; the predicted camera reading of station i with robot pose ``B_i = base_T_tcp[i]``::

    eye_in_hand   cam_T_target[i] = inv(X) @ inv(B_i) @ Z      (X = tcp_T_cam, Z = base_T_target)
    eye_to_hand   cam_T_target[i] = inv(Z) @ B_i @ X           (X = tcp_T_target, Z = base_T_cam)

An exact robot enters as a constant ``B_i``; a noisy one makes every ``B_i`` a nuisance variable with its
own measurement factor (rvec space, or a tangent-Gaussian ``PriorFactorPose3`` with a given covariance).
Tangents are GTSAM's: right perturbations ``T Exp([omega; v])``, rotation first; every Jacobian below is
with respect to them. The CRLB is the inverse Fisher information ``(J^T J)^-1`` of the whitened residuals
at the truth (the measurement Jacobians do not depend on the noise, so this is exact for the Gaussian
models here), with the nuisance robot poses eliminated (``gtsam.Marginals``, a Schur complement); in the
tangent of the true X and Z, its blocks' ``sqrt(trace)`` are the RMS rotation angle [rad] and translation
[m] an efficient estimator reaches.

The ML problems are solved by ``gtsam.LevenbergMarquardtOptimizer`` on ``gtsam.CustomFactor`` residuals
(:func:`solve`), started from a truth-free closed form (Shah's, on the measured poses, by default).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_handeye.paper.geometries import SETUPS, fixed_T_mounted_of
from gtsam_handeye.start import initialization

#: Key of the hand-eye X (``tcp_T_mounted``).
HAND_EYE_KEY: int = gtsam.symbol("x", 0)
#: Key of the robot-world Z (``base_T_fixed``).
ROBOT_WORLD_KEY: int = gtsam.symbol("z", 0)
#: Key of the nuisance robot pose ``base_T_tcp`` of station 0; station i has ``ROBOT_KEYS + i``.
ROBOT_KEYS: int = gtsam.symbol("b", 0)

#: A residual and its Jacobians with respect to (X, B, Z): ``(r (m,), d_X (m, 6), d_B (m, 6), d_Z (m, 6))``.
Residual = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class RvecNoise:
    """Gaussian noise of a pose measured as ``[rvec; t]``: independent per component.

    Attributes:
        rot_std_rad: standard deviation of each rvec component [rad].
        tra_std_m: standard deviation of each translation component [m].
    """

    rot_std_rad: float
    tra_std_m: float

    @property
    def sigmas(self) -> np.ndarray:
        """(6,) ``[s_r, s_r, s_r, s_t, s_t, s_t]`` [rad, m]."""
        return np.array([self.rot_std_rad] * 3 + [self.tra_std_m] * 3, dtype=float)


def _check_setup(setup: str) -> None:
    if setup not in SETUPS:
        raise ValueError(f"setup must be one of {SETUPS}, got {setup!r}")


def _pose(T: np.ndarray | gtsam.Pose3) -> gtsam.Pose3:
    return T if isinstance(T, gtsam.Pose3) else gtsam.Pose3(np.asarray(T, dtype=float))


# ----------------------------------------------------------------------------------------------
# rvec space
# ----------------------------------------------------------------------------------------------


def rvec_t(T: np.ndarray | gtsam.Pose3) -> np.ndarray:
    """``[rvec(R); t]`` (6,) of a pose [rad, m]: OpenCV's ``cv2.Rodrigues`` vector (angle in [0, pi]), translation."""
    P = _pose(T)
    return np.concatenate([gtsam.Rot3.Logmap(P.rotation()), P.translation()])


def unwrap_rvec(rvec: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The rotation vector of the same rotation as ``rvec`` (3,) closest to ``near`` (3,) [rad].

    ``rvec`` and ``rvec + 2 pi k rvec / |rvec|`` (k = -1, 1) describe one rotation; a measurement
    ``rvec_true + n`` whose angle passed pi comes back from ``cv2.Rodrigues`` as the other one.
    """
    r = np.asarray(rvec, dtype=float)
    angle = float(np.linalg.norm(r))
    if angle < 1e-12:
        return r.copy()
    axis = r / angle
    candidates = [r, r + 2 * np.pi * axis, r - 2 * np.pi * axis]
    return min(candidates, key=lambda c: float(np.linalg.norm(c - near)))


def rvec_residual(measured: np.ndarray, predicted: gtsam.Pose3) -> tuple[np.ndarray, np.ndarray]:
    """``r = [unwrap(rvec_m) - rvec(P); t_m - t(P)]`` (6,) and ``d r / d xi_P`` (6, 6), xi_P right on ``P``.

    Args:
        measured: (6,) ``[rvec; t]`` of the measured pose [rad, m] (:func:`rvec_t`).
        predicted: the predicted pose ``P``.

    Returns:
        The residual [rad, m] and its Jacobian ``-[[Jr^-1(rvec(P)), 0], [0, R_P]]``.
    """
    H_rot, H_log, H_tra = np.zeros((3, 6)), np.zeros((3, 3)), np.zeros((3, 6))
    rvec_p = gtsam.Rot3.Logmap(predicted.rotation(H_rot), H_log)
    t_p = predicted.translation(H_tra)
    m = np.asarray(measured, dtype=float)
    r = np.concatenate([unwrap_rvec(m[:3], rvec_p) - rvec_p, m[3:] - t_p])
    return r, -np.vstack([H_log @ H_rot, H_tra])


def camera_prediction(
    X: gtsam.Pose3, B: gtsam.Pose3, Z: gtsam.Pose3, setup: str
) -> tuple[gtsam.Pose3, np.ndarray, np.ndarray, np.ndarray]:
    """The predicted ``cam_T_target`` (module docstring) and its Jacobians (6, 6) w.r.t. X, B, Z.

    Args:
        X: hand-eye ``tcp_T_mounted``.
        B: robot pose ``base_T_tcp``.
        Z: robot-world ``base_T_fixed``.
        setup: "eye_in_hand" or "eye_to_hand".

    Returns:
        ``(P, dP/dX, dP/dB, dP/dZ)`` in right tangents.
    """
    _check_setup(setup)
    H_a, H_b, H_c, H_d = (np.zeros((6, 6)) for _ in range(4))
    if setup == "eye_in_hand":
        BZ = B.between(Z, H_a, H_b)  # inv(B) Z
        P = X.between(BZ, H_c, H_d)  # inv(X) inv(B) Z
        return P, H_c, H_d @ H_a, H_d @ H_b
    BX = B.compose(X, H_a, H_b)  # B X
    P = Z.between(BX, H_c, H_d)  # inv(Z) B X
    return P, H_d @ H_b, H_d @ H_a, H_c


def camera_rvec_residual(X: gtsam.Pose3, B: gtsam.Pose3, Z: gtsam.Pose3, measured: np.ndarray, setup: str) -> Residual:
    """The rvec-space residual of one camera reading (:func:`rvec_residual` of :func:`camera_prediction`).

    Args:
        X: hand-eye.
        B: robot pose ``base_T_tcp``.
        Z: robot-world.
        measured: (6,) ``[rvec; t]`` of the measured ``cam_T_target`` [rad, m].
        setup: "eye_in_hand" or "eye_to_hand".

    Returns:
        ``(r (6,), d_X, d_B, d_Z)``.
    """
    P, dX, dB, dZ = camera_prediction(X, B, Z, setup)
    r, dP = rvec_residual(measured, P)
    return r, dP @ dX, dP @ dB, dP @ dZ


def robot_rvec_residual(B: gtsam.Pose3, measured: np.ndarray, inverse: bool) -> tuple[np.ndarray, np.ndarray]:
    """The rvec-space residual of a reading of ``B`` (``inverse``: of ``tcp_T_base = inv(B)``) and ``d r / d xi_B``."""
    if not inverse:
        return rvec_residual(measured, B)
    H_inv = np.zeros((6, 6))
    r, dP = rvec_residual(measured, B.inverse(H_inv))
    return r, dP @ H_inv


# ----------------------------------------------------------------------------------------------
# pixels
# ----------------------------------------------------------------------------------------------


def project(K: np.ndarray, cam_T_target: np.ndarray | gtsam.Pose3, corners: np.ndarray) -> np.ndarray:
    """Pinhole projections (M, 2) [px] of the target's corners (M, 3) [m] seen from the camera pose.

    Raises:
        ValueError: a corner is not in front of the camera (depth <= 0).
    """
    P = _pose(cam_T_target)
    p = (P.rotation().matrix() @ np.asarray(corners, dtype=float).T).T + P.translation()
    if np.any(p[:, 2] <= 0):
        raise ValueError("a target corner lies behind the camera: choose stations that see the target")
    uv = (np.asarray(K, dtype=float) @ (p / p[:, 2:3]).T).T
    return uv[:, :2]


def pixel_residual_of_pose(
    P: gtsam.Pose3, measured_px: np.ndarray, corners: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``r = u_meas - proj(K, P p_j)`` stacked (2M,) [px] and ``d r / d xi_P`` (2M, 6)."""
    corners = np.asarray(corners, dtype=float)
    M = len(corners)
    R, t = P.rotation().matrix(), P.translation()
    p = corners @ R.T + t  # (M, 3) in the camera
    fx, fy, s = K[0, 0], K[1, 1], K[0, 1]
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    u = np.column_stack([fx * x / z + s * y / z + K[0, 2], fy * y / z + K[1, 2]])
    # d(u, v) / d p_cam (M, 2, 3).
    d_proj = np.zeros((M, 2, 3))
    d_proj[:, 0, 0], d_proj[:, 0, 1], d_proj[:, 0, 2] = fx / z, s / z, -(fx * x + s * y) / z**2
    d_proj[:, 1, 1], d_proj[:, 1, 2] = fy / z, -fy * y / z**2
    # d p_cam / d xi_P (right): [-R [p_j]x, R] per corner.
    skew = np.zeros((M, 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -corners[:, 2], corners[:, 1], -corners[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = corners[:, 2], -corners[:, 1], corners[:, 0]
    d_point = np.concatenate([-np.einsum("ij,mjk->mik", R, skew), np.broadcast_to(R, (M, 3, 3))], axis=2)
    J = -np.einsum("mij,mjk->mik", d_proj, d_point).reshape(2 * M, 6)
    return (np.asarray(measured_px, dtype=float) - u).reshape(-1), J


def camera_pixel_residual(
    X: gtsam.Pose3, B: gtsam.Pose3, Z: gtsam.Pose3, measured_px: np.ndarray, corners: np.ndarray, K: np.ndarray,
    setup: str,
) -> Residual:
    """The pixel residual of one station's corners (M, 2) [px]: ``(r (2M,), d_X, d_B, d_Z)``."""
    P, dX, dB, dZ = camera_prediction(X, B, Z, setup)
    r, dP = pixel_residual_of_pose(P, measured_px, corners, K)
    return r, dP @ dX, dP @ dB, dP @ dZ


# ----------------------------------------------------------------------------------------------
# Graphs, the solve and the bound
# ----------------------------------------------------------------------------------------------


CameraResidual = Callable[[gtsam.Pose3, gtsam.Pose3, gtsam.Pose3], Residual]


def _camera_factor(noise: gtsam.noiseModel.Base, residual: CameraResidual, robot_key: int | None,
                   robot_pose: gtsam.Pose3) -> gtsam.CustomFactor:
    """A CustomFactor on (X, Z[, B_i]) from a camera residual; ``robot_key`` None: ``B_i = robot_pose``, constant."""
    keys = [HAND_EYE_KEY, ROBOT_WORLD_KEY] + ([robot_key] if robot_key is not None else [])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        B = values.atPose3(robot_key) if robot_key is not None else robot_pose
        r, d_X, d_B, d_Z = residual(values.atPose3(HAND_EYE_KEY), B, values.atPose3(ROBOT_WORLD_KEY))
        if H is not None:
            H[0], H[1] = np.ascontiguousarray(d_X), np.ascontiguousarray(d_Z)
            if robot_key is not None:
                H[2] = np.ascontiguousarray(d_B)
        return r

    return gtsam.CustomFactor(noise, keys, error)


def _robot_rvec_factor(key: int, measured: np.ndarray, noise: RvecNoise, inverse: bool) -> gtsam.CustomFactor:
    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        r, d_B = robot_rvec_residual(values.atPose3(key), measured, inverse)
        if H is not None:
            H[0] = np.ascontiguousarray(d_B)
        return r

    return gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(noise.sigmas), [key], error)


@dataclass(frozen=True)
class RobotNoise:
    """How the robot readings enter a problem: exact (``None`` fields) or as nuisance variables.

    Attributes:
        rvec: rvec-space noise of the robot reading (OpenCV's model), or None.
        inverse: with ``rvec``: the reading is ``tcp_T_base = inv(base_T_tcp)`` (OpenCV's eye-to-hand test).
        covariances: (N, 6, 6) tangent covariances of ``Log(inv(B_meas) B_true)`` per station (a
            ``PriorFactorPose3`` each) [rad^2, m^2], or None.
    """

    rvec: RvecNoise | None = None
    inverse: bool = False
    covariances: np.ndarray | None = None

    @property
    def exact(self) -> bool:
        """Whether the robot readings are exact (no nuisance variables)."""
        return self.rvec is None and self.covariances is None


EXACT_ROBOT = RobotNoise()


def _robot_factors(graph: gtsam.NonlinearFactorGraph, base_T_tcp: np.ndarray, robot: RobotNoise) -> None:
    for i, B in enumerate(base_T_tcp):
        if robot.rvec is not None:
            measured = rvec_t(np.linalg.inv(B) if robot.inverse else B)
            graph.add(_robot_rvec_factor(ROBOT_KEYS + i, measured, robot.rvec, robot.inverse))
        elif robot.covariances is not None:
            cov = np.asarray(robot.covariances[i], dtype=float)
            graph.add(gtsam.PriorFactorPose3(ROBOT_KEYS + i, _pose(B), gtsam.noiseModel.Gaussian.Covariance(cov)))


def rvec_graph(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, setup: str, camera: RvecNoise,
               robot: RobotNoise = EXACT_ROBOT) -> gtsam.NonlinearFactorGraph:
    """The ML graph of OpenCV's model: one rvec-space camera factor per station, robot factors if noisy.

    Args:
        base_T_tcp: (N, 4, 4) robot readings [m].
        cam_T_target: (N, 4, 4) camera readings [m].
        setup: "eye_in_hand" or "eye_to_hand".
        camera: the camera reading's noise.
        robot: the robot readings' noise (default exact).

    Returns:
        The graph on :data:`HAND_EYE_KEY`, :data:`ROBOT_WORLD_KEY` (and ``ROBOT_KEYS + i`` if noisy).
    """
    _check_setup(setup)
    graph = gtsam.NonlinearFactorGraph()
    noise = gtsam.noiseModel.Diagonal.Sigmas(camera.sigmas)
    for i, (B, C) in enumerate(zip(base_T_tcp, cam_T_target)):
        measured = rvec_t(C)

        def residual(X: gtsam.Pose3, Bv: gtsam.Pose3, Z: gtsam.Pose3, m: np.ndarray = measured) -> Residual:
            return camera_rvec_residual(X, Bv, Z, m, setup)

        graph.add(_camera_factor(noise, residual, None if robot.exact else ROBOT_KEYS + i, _pose(B)))
    _robot_factors(graph, base_T_tcp, robot)
    return graph


@dataclass(frozen=True)
class PixelCamera:
    """A pinhole camera and a planar target: what a pixel-level problem needs besides the stations.

    Attributes:
        K: (3, 3) camera matrix [px].
        corners: (M, 3) target corners in the target frame [m].
        pixel_std: standard deviation of each image coordinate [px].
    """

    K: np.ndarray
    corners: np.ndarray
    pixel_std: float


def pixel_graph(base_T_tcp: np.ndarray, corners_px: np.ndarray, setup: str, camera: PixelCamera,
                robot: RobotNoise = EXACT_ROBOT) -> gtsam.NonlinearFactorGraph:
    """The pixel-level ML graph: one factor per station on all its corners (bundle adjustment of X and Z).

    Args:
        base_T_tcp: (N, 4, 4) robot readings [m].
        corners_px: (N, M, 2) measured corners [px], in the order of ``camera.corners``.
        setup: "eye_in_hand" or "eye_to_hand".
        camera: camera matrix, target and pixel noise.
        robot: the robot readings' noise (default exact).

    Returns:
        The graph on :data:`HAND_EYE_KEY`, :data:`ROBOT_WORLD_KEY` (and ``ROBOT_KEYS + i`` if noisy).
    """
    _check_setup(setup)
    graph = gtsam.NonlinearFactorGraph()
    noise = gtsam.noiseModel.Isotropic.Sigma(2 * len(camera.corners), camera.pixel_std)
    K, corners = np.asarray(camera.K, dtype=float), np.asarray(camera.corners, dtype=float)
    for i, (B, u) in enumerate(zip(base_T_tcp, np.asarray(corners_px, dtype=float))):

        def residual(X: gtsam.Pose3, Bv: gtsam.Pose3, Z: gtsam.Pose3, m: np.ndarray = u) -> Residual:
            return camera_pixel_residual(X, Bv, Z, m, corners, K, setup)

        graph.add(_camera_factor(noise, residual, None if robot.exact else ROBOT_KEYS + i, _pose(B)))
    _robot_factors(graph, base_T_tcp, robot)
    return graph


def values_of(tcp_T_mounted: np.ndarray, base_T_fixed: np.ndarray,
              base_T_tcp: np.ndarray | None = None) -> gtsam.Values:
    """Values holding X, Z (and the robot poses (N, 4, 4) as ``ROBOT_KEYS + i`` if given) [m]."""
    values = gtsam.Values()
    values.insert(HAND_EYE_KEY, _pose(tcp_T_mounted))
    values.insert(ROBOT_WORLD_KEY, _pose(base_T_fixed))
    for i, B in enumerate(base_T_tcp if base_T_tcp is not None else ()):
        values.insert(ROBOT_KEYS + i, _pose(B))
    return values


@dataclass(frozen=True)
class OracleEstimate:
    """An ML estimate.

    Attributes:
        tcp_T_mounted: (4, 4) hand-eye X [m].
        base_T_fixed: (4, 4) robot-world Z [m].
        covariance: (12, 12) joint covariance of (X, Z) at the estimate, inverse Gauss-Newton information
            with the nuisance poses eliminated, tangents of the estimate [rad^2, m^2].
        cost: ``|whitened residual|^2`` at the estimate.
        iterations: LM iterations.
        dof: degrees of freedom, residual rows minus unknowns (the expected cost of a correct model).
    """

    tcp_T_mounted: np.ndarray
    base_T_fixed: np.ndarray
    covariance: np.ndarray
    cost: float
    iterations: int
    dof: int


def joint_covariance(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> np.ndarray:
    """(12, 12) inverse information of (X, Z) at ``values`` (nuisance variables eliminated), ``[xi_X; xi_Z]``."""
    marginals = gtsam.Marginals(graph, values)
    keys = gtsam.KeyVector([HAND_EYE_KEY, ROBOT_WORLD_KEY])
    cov = np.asarray(marginals.jointMarginalCovariance(keys).fullMatrix(), dtype=float)
    return 0.5 * (cov + cov.T)


def solve(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, max_iterations: int = 200) -> OracleEstimate:
    """Minimise the graph's cost by Levenberg-Marquardt from ``initial`` (tight tolerances), with the covariance."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-16)
    params.setlambdaUpperBound(1e20)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    result = optimizer.optimize()
    rows = sum(graph.at(k).dim() for k in range(graph.size()))
    return OracleEstimate(result.atPose3(HAND_EYE_KEY).matrix(), result.atPose3(ROBOT_WORLD_KEY).matrix(),
                          joint_covariance(graph, result), 2.0 * graph.error(result), optimizer.iterations(),
                          rows - 6 * result.size())


def closed_form_start(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, setup: str) -> tuple[np.ndarray, np.ndarray]:
    """Shah's closed form on the measured poses (truth-free): ``(tcp_T_mounted, base_T_fixed)`` (4, 4) each."""
    return initialization.shah(np.asarray(base_T_tcp, dtype=float), fixed_T_mounted_of(cam_T_target, setup))


def oracle(graph: gtsam.NonlinearFactorGraph, base_T_tcp: np.ndarray, start: tuple[np.ndarray, np.ndarray],
           robot: RobotNoise = EXACT_ROBOT) -> OracleEstimate:
    """:func:`solve` of an ML graph (:func:`rvec_graph`, :func:`pixel_graph`) from ``start = (X, Z)``.

    The nuisance robot poses (if ``robot`` is not exact) start at the readings ``base_T_tcp`` (N, 4, 4).
    """
    return solve(graph, values_of(start[0], start[1], None if robot.exact else base_T_tcp))


@dataclass(frozen=True)
class Bound:
    """The CRLB of (X, Z): (12, 12) ``covariance`` in the tangents of the truth, ``[xi_X; xi_Z]`` [rad^2, m^2]."""

    covariance: np.ndarray

    def rms(self, block: int = 0) -> tuple[float, float]:
        """``sqrt(trace)`` of the rotation and translation blocks of X (``block`` 0) or Z (1): [rad], [m]."""
        o = 6 * block
        return (float(np.sqrt(np.trace(self.covariance[o:o + 3, o:o + 3]))),
                float(np.sqrt(np.trace(self.covariance[o + 3:o + 6, o + 3:o + 6]))))


def bound(graph: gtsam.NonlinearFactorGraph, tcp_T_mounted: np.ndarray, base_T_fixed: np.ndarray,
          base_T_tcp_true: np.ndarray | None = None) -> Bound:
    """The CRLB: :func:`joint_covariance` of a graph at the true X, Z (and true robot poses, if nuisance)."""
    return Bound(joint_covariance(graph, values_of(tcp_T_mounted, base_T_fixed, base_T_tcp_true)))


def whitened_stack(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> np.ndarray:
    """All whitened residuals of ``graph`` at ``values``, stacked (for numerical checks)."""
    out: list[np.ndarray] = []
    for k in range(graph.size()):
        factor = graph.at(k)
        out.append(np.asarray(factor.whitenedError(values), dtype=float))  # type: ignore[attr-defined]
    return np.concatenate(out)


__all__ = [
    "EXACT_ROBOT",
    "HAND_EYE_KEY",
    "ROBOT_KEYS",
    "ROBOT_WORLD_KEY",
    "Bound",
    "OracleEstimate",
    "PixelCamera",
    "RobotNoise",
    "RvecNoise",
    "bound",
    "camera_pixel_residual",
    "camera_prediction",
    "camera_rvec_residual",
    "closed_form_start",
    "joint_covariance",
    "oracle",
    "pixel_graph",
    "pixel_residual_of_pose",
    "project",
    "robot_rvec_residual",
    "rvec_graph",
    "rvec_residual",
    "rvec_t",
    "solve",
    "unwrap_rvec",
    "values_of",
    "whitened_stack",
]
