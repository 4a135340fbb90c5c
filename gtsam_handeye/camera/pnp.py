"""The covariance of a PnP pose from its corners: what ``calibrate(..., camera_covariances=...)`` needs.

Frames (docs/frames.md): ``cam_T_target`` (4, 4) maps the target's points [m] into the camera frame;
``object_points`` (M, 3) are the target's corners in the target frame [m], ``image_points`` (M, 2) their
detections [px] in the same order. A pinhole camera ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` [px],
optionally with OpenCV's distortion (``distortion``: ``(k1, k2, p1, p2[, k3])``, the plumb-bob model, or the
8 coefficients of OpenCV's rational model ``(k1, k2, p1, p2, k3, k4, k5, k6)``)::

    p = R X + t,   x = p_x / p_z,   y = p_y / p_z,   r^2 = x^2 + y^2
    d = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
    x' = x d + 2 p1 x y + p2 (r^2 + 2 x^2),   y' = y d + p1 (r^2 + 2 y^2) + 2 p2 x y
    u = fx x' + s y' + cx,   v = fy y' + cy

(``cv2.projectPoints``'s model, which ignores the skew ``s = K[0, 1]``, as ``cv2.solvePnP`` does: give
OpenCV's K, whose skew is 0; tests/test_camera_pnp.py checks the projection against OpenCV.) The Jacobian is
analytic, with respect to GTSAM's right tangent of the pose, ``cam_T_target Exp(xi)``, ``xi = [omega; v]``
(rotation first, [rad, m]): ``d p / d xi = [-R [X]x, R]``.

**The covariance.** With corners whose image coordinates err independently by ``sigma_px``, the
Gauss-Newton (Fisher) information of the pose in the right tangent is ``J^T J / sigma_px^2`` (``J`` (2M, 6),
the projections' Jacobian at the pose). ``calibrate()``'s ``camera_covariances`` are in the camera frame, the
left tangent ``Exp(c) cam_T_target`` (:mod:`gtsam_handeye.weighting.variance`'s ``camera`` group); since
``T Exp(xi) = Exp(Ad(T) xi) T``::

    Cov(c) = Ad(cam_T_target) sigma_px^2 (J^T J)^-1 Ad(cam_T_target)^T      (6, 6), [rad^2, m^2]

``sigma_px=None`` estimates it from the reprojection residuals ``r`` at the pose with the redundancy
correction, ``sigma_px^2 = |r|^2 / (2M - 6)`` (unbiased at the least-squares pose; :func:`pnp_covariances`
pools all stations' residuals, ``sum |r_i|^2 / sum (2 M_i - 6)``, one camera and one detector). The pose
must be the least-squares pose of the corners (``cv2.solvePnP``'s iterative refinement, or
:func:`pnp_pose_and_covariance`, which refines it by Gauss-Newton): elsewhere the residuals overstate the
noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_handeye.geometry.poses import adjoint
from gtsam_handeye.validation import as_pose, as_positive

#: Distortion vectors accepted: OpenCV's plumb-bob (4 or 5 coefficients) and rational (8) models.
DISTORTION_LENGTHS: tuple[int, ...] = (4, 5, 8)
#: Gauss-Newton stops when the step's largest component is below this [rad, m].
STEP_TOLERANCE: float = 1e-12
#: The most Gauss-Newton iterations of :func:`pnp_pose_and_covariance`.
MAX_ITERATIONS: int = 50
#: ``J^T J`` whose reciprocal condition number is below this does not determine the pose.
RCOND_MIN: float = 1e-12


@dataclass(frozen=True)
class PnpEstimate:
    """A PnP pose refined on its corners, with its covariance (:func:`pnp_pose_and_covariance`).

    Attributes:
        cam_T_target: (4, 4) the least-squares pose [m].
        covariance: (6, 6) the covariance of its error in the camera frame, ``Exp(c) cam_T_target``
            (rotation first) [rad^2, m^2]: what ``calibrate(..., camera_covariances=...)`` takes.
        sigma_px: the corners' noise used [px] (given, or estimated from the residuals).
        rms_px: the reprojection RMS per image coordinate at the pose [px].
        iterations: Gauss-Newton iterations.
    """

    cam_T_target: np.ndarray
    covariance: np.ndarray
    sigma_px: float
    rms_px: float
    iterations: int


def _camera_matrix(K: np.ndarray) -> np.ndarray:
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise ValueError(f"K must be a finite (3, 3) camera matrix [px], got shape {K.shape}")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[1, 0] != 0 or np.any(K[2] != (0.0, 0.0, 1.0)):
        raise ValueError("K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 [px] (OpenCV's "
                         f"cameraMatrix), got {K.tolist()}")
    return K


def _distortion(distortion: Sequence[float] | np.ndarray | None) -> np.ndarray:
    """The 8 coefficients ``(k1, k2, p1, p2, k3, k4, k5, k6)`` (zeros where not given)."""
    out = np.zeros(8)
    if distortion is None:
        return out
    d = np.asarray(distortion, dtype=float).reshape(-1)
    if len(d) not in DISTORTION_LENGTHS or not np.isfinite(d).all():
        raise ValueError(f"distortion must be OpenCV's distCoeffs with {DISTORTION_LENGTHS} finite coefficients "
                         f"(k1, k2, p1, p2[, k3[, k4, k5, k6]]), got {len(d)}: thin-prism and tilt models are not "
                         "supported")
    out[: len(d)] = d
    return out


def _opencv_layout(a: np.ndarray) -> np.ndarray:
    """(M, 1, k) or (1, M, k) (OpenCV's point vectors) as (M, k); other shapes unchanged."""
    return a.reshape(-1, a.shape[2]) if a.ndim == 3 and 1 in a.shape[:2] else a


def _points(object_points: np.ndarray, image_points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    X = _opencv_layout(np.asarray(object_points, dtype=float))
    if X.ndim != 2 or X.shape[1] != 3 or not np.isfinite(X).all():
        raise ValueError(f"object_points must be finite (M, 3) corners in the target frame [m], got shape {X.shape}")
    if image_points is None:
        return X, np.zeros((len(X), 2))
    u = _opencv_layout(np.asarray(image_points, dtype=float))
    if u.shape != (len(X), 2) or not np.isfinite(u).all():
        raise ValueError(f"image_points must be finite (M, 2) detections [px], one per object point: expected "
                         f"({len(X)}, 2), got shape {u.shape}")
    return X, u


def _distort(x: np.ndarray, y: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distorted normalised coordinates (M,), (M,) and their Jacobian d(x', y') / d(x, y) (M, 2, 2)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = k
    r2 = x * x + y * y
    a = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    b = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    d = a / b
    dd = ((k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)) * b - a * (k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2))) / (b * b)
    xd = x * d + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * d + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    D = np.empty((len(x), 2, 2))
    D[:, 0, 0] = d + 2.0 * x * x * dd + 2.0 * p1 * y + 6.0 * p2 * x
    D[:, 0, 1] = 2.0 * x * y * dd + 2.0 * p1 * x + 2.0 * p2 * y
    D[:, 1, 0] = 2.0 * x * y * dd + 2.0 * p1 * x + 2.0 * p2 * y
    D[:, 1, 1] = d + 2.0 * y * y * dd + 6.0 * p1 * y + 2.0 * p2 * x
    return xd, yd, D


def _project(X: np.ndarray, T: np.ndarray, K: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Projections (M, 2) [px] and their Jacobian (2M, 6) in the right tangent of ``T`` (checked inputs)."""
    R = T[:3, :3]
    p = X @ R.T + T[:3, 3]
    z = p[:, 2]
    if np.any(z <= 0):
        raise ValueError(f"{int(np.sum(z <= 0))} of the {len(X)} object points lie behind the camera (depth <= 0) "
                         "at cam_T_target: check the pose (cam_T_target, not target_T_cam) and the point order")
    x, y = p[:, 0] / z, p[:, 1] / z
    xd, yd, D = _distort(x, y, k)
    uv = np.column_stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]])
    d_norm = np.zeros((len(X), 2, 3))  # d(x, y) / d p
    d_norm[:, 0, 0] = d_norm[:, 1, 1] = 1.0 / z
    d_norm[:, 0, 2], d_norm[:, 1, 2] = -x / z, -y / z
    d_p = np.empty((len(X), 3, 6))  # d p / d xi = [-R [X]x, R]
    d_p[:, :, :3] = -np.einsum("ij,mjk->mik", R, _skew(X))
    d_p[:, :, 3:] = R
    J = np.einsum("ij,mjk,mkl,mlq->miq", K[:2, :2], D, d_norm, d_p)
    return uv, J.reshape(2 * len(X), 6)


def _skew(X: np.ndarray) -> np.ndarray:
    S = np.zeros((len(X), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -X[:, 2], X[:, 1], -X[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = X[:, 2], -X[:, 1], X[:, 0]
    return S


def project_points(object_points: np.ndarray, K: np.ndarray, cam_T_target: np.ndarray | gtsam.Pose3,
                   distortion: Sequence[float] | np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The corners' projections and their Jacobian in the pose's right tangent (module docstring).

    Args:
        object_points: (M, 3) corners in the target frame [m].
        K: (3, 3) camera matrix [px].
        cam_T_target: (4, 4) or ``gtsam.Pose3``, the target's pose in the camera frame [m].
        distortion: OpenCV's ``distCoeffs`` (4, 5 or 8 coefficients), or None (a pinhole).

    Returns:
        ``(uv (M, 2) [px], J (2M, 6))``; ``J`` rows ``(u_0, v_0, u_1, ...)``, columns ``d / d xi`` with
        ``cam_T_target Exp(xi)``, ``xi = [omega; v]`` [px/rad, px/m].

    Raises:
        ValueError: bad shapes, a camera matrix that is not upper triangular with fx, fy > 0, a point behind
            the camera.
    """
    X, _ = _points(object_points)
    return _project(X, as_pose(cam_T_target, "cam_T_target"), _camera_matrix(K), _distortion(distortion))


def _right_information(J: np.ndarray) -> np.ndarray:
    """``(J^T J)^-1`` (6, 6), refusing corners that do not determine the pose."""
    N = J.T @ J
    w = np.linalg.eigvalsh(N)
    if w[0] <= RCOND_MIN * w[-1]:
        raise ValueError("the corners do not determine the pose (J^T J singular: fewer than 4 points, or all on "
                         "one line): use a target with corners spread over a plane")
    C = np.linalg.inv(N)
    return 0.5 * (C + C.T)


def _sigma_squared(r: np.ndarray, sigma_px: float | None) -> float:
    """The pixel variance [px^2]: given, or ``|r|^2 / (len(r) - 6)``."""
    if sigma_px is not None:
        return as_positive(sigma_px, "sigma_px", "px") ** 2
    dof = len(r) - 6
    if dof <= 0:
        raise ValueError(f"sigma_px=None estimates the pixel noise from the residuals, which needs at least 4 corners "
                         f"(2M - 6 > 0), got {len(r) // 2}: give sigma_px")
    return float(r @ r) / dof


def _camera_frame(cam_T_target: np.ndarray, right: np.ndarray) -> np.ndarray:
    A = adjoint(cam_T_target)
    C = A @ right @ A.T
    return 0.5 * (C + C.T)


def pnp_covariance(object_points: np.ndarray, image_points: np.ndarray, K: np.ndarray,
                   cam_T_target: np.ndarray | gtsam.Pose3, sigma_px: float | None = None,
                   distortion: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """The covariance (6, 6) of a PnP pose in the camera frame, from its corners (module docstring).

    ``Cov(c) = Ad(T) sigma_px^2 (J^T J)^-1 Ad(T)^T`` for the error ``c`` of ``T = cam_T_target`` written
    ``Exp(c) T`` (the camera frame, rotation first: the convention of ``calibrate(..., camera_covariances=...)``),
    ``J`` (2M, 6) the projections' Jacobian in the right tangent of ``T``.

    Args:
        object_points: (M, 3) corners in the target frame [m].
        image_points: (M, 2) their detections [px], in the same order.
        K: (3, 3) camera matrix [px].
        cam_T_target: (4, 4) or ``gtsam.Pose3``, the least-squares pose of the corners (e.g.
            ``cv2.solvePnP``'s, or :func:`pnp_pose_and_covariance`'s) [m].
        sigma_px: the noise of each image coordinate [px], or None: estimated from the reprojection residuals,
            ``|r|^2 / (2M - 6)``.
        distortion: OpenCV's ``distCoeffs`` (4, 5 or 8 coefficients), or None.

    Returns:
        (6, 6) symmetric covariance [rad^2, rad m; m^2].

    Raises:
        ValueError: bad shapes or values, a point behind the camera, corners that do not determine the pose,
            fewer than 4 corners with ``sigma_px=None``.
    """
    X, u = _points(object_points, image_points)
    T = as_pose(cam_T_target, "cam_T_target")
    uv, J = _project(X, T, _camera_matrix(K), _distortion(distortion))
    return _sigma_squared((u - uv).reshape(-1), sigma_px) * _camera_frame(T, _right_information(J))


def _station_points(object_points: np.ndarray | Sequence[np.ndarray], n: int) -> list[np.ndarray]:
    """One (M_i, 3) array per station: the same for all if ``object_points`` is one array of points."""
    try:
        shared = _opencv_layout(np.asarray(object_points, dtype=float))
    except ValueError:  # ragged: one array per station
        shared = None
    if shared is not None and shared.ndim == 2:
        return [shared] * n
    points = list(object_points)
    if len(points) != n:
        raise ValueError(f"object_points: one (M, 3) array for all stations or one per station ({n}), got "
                         f"{len(points)}")
    return points


def pnp_covariances(object_points: np.ndarray | Sequence[np.ndarray], image_points: np.ndarray | Sequence[np.ndarray],
                    K: np.ndarray, cam_T_target: np.ndarray | Sequence[np.ndarray], sigma_px: float | None = None,
                    distortion: Sequence[float] | np.ndarray | None = None, pooled: bool = True) -> np.ndarray:
    """:func:`pnp_covariance` of N stations: the (N, 6, 6) ``camera_covariances`` of ``calibrate()``.

    Args:
        object_points: (M, 3) corners [m] seen at every station, or one (M_i, 3) array per station (e.g. the
            ChArUco corners detected there).
        image_points: N (M_i, 2) detections [px] (an (N, M, 2) array, or a list).
        K: (3, 3) camera matrix [px].
        cam_T_target: N least-squares poses (N, 4, 4) [m].
        sigma_px: the noise of each image coordinate [px], or None: estimated from the residuals.
        distortion: OpenCV's ``distCoeffs`` (4, 5 or 8 coefficients), or None.
        pooled: with ``sigma_px=None``, one sigma from all stations' residuals, ``sum |r_i|^2 / sum (2 M_i - 6)``
            (one camera, one detector; default), else one per station.

    Returns:
        (N, 6, 6) covariances in the camera frame (``Exp(c_i) cam_T_target[i]``, rotation first) [rad^2, m^2].

    Raises:
        ValueError: as :func:`pnp_covariance`, naming the station; counts that differ.
    """
    poses = [as_pose(T, f"cam_T_target[{i}]") for i, T in enumerate(cam_T_target)]
    if not poses:
        raise ValueError("cam_T_target: no poses given: pass one (4, 4) pose per station, (N, 4, 4)")
    images = list(image_points)
    if len(images) != len(poses):
        raise ValueError(f"image_points: one (M_i, 2) array per pose of cam_T_target ({len(poses)}), got {len(images)}")
    Kc, k = _camera_matrix(K), _distortion(distortion)
    unit, sums = [], [0.0, 0]
    for i, (X, u, T) in enumerate(zip(_station_points(object_points, len(poses)), images, poses)):
        try:
            X, u = _points(X, u)
            uv, J = _project(X, T, Kc, k)
            r = (u - uv).reshape(-1)
            s2 = 1.0 if sigma_px is None and pooled else _sigma_squared(r, sigma_px)
            unit.append(s2 * _camera_frame(T, _right_information(J)))
        except ValueError as exc:
            raise ValueError(f"station {i}: {exc}") from None
        sums[0] += float(r @ r)
        sums[1] += len(r) - 6
    out = np.array(unit).reshape(-1, 6, 6)
    if sigma_px is None and pooled:
        if sums[1] <= 0:
            raise ValueError("sigma_px=None needs more than 3 corners per station on average: give sigma_px")
        out *= sums[0] / sums[1]
    return out


def _gauss_newton(X: np.ndarray, u: np.ndarray, T: np.ndarray, K: np.ndarray, k: np.ndarray,
                  max_iterations: int) -> tuple[gtsam.Pose3, int]:
    """The least-squares pose from ``T``: Gauss-Newton steps ``T Exp(xi)``, halved while the cost grows."""
    P = gtsam.Pose3(T)
    uv, J = _project(X, T, K, k)
    r = (u - uv).reshape(-1)
    for it in range(1, max_iterations + 1):
        xi = np.linalg.lstsq(J, r, rcond=None)[0]
        for _ in range(30):
            Q = P.compose(gtsam.Pose3.Expmap(xi))
            uv_q, J_q = _project(X, Q.matrix(), K, k)
            r_q = (u - uv_q).reshape(-1)
            if r_q @ r_q <= r @ r:
                break
            xi = 0.5 * xi
        P, J, r = Q, J_q, r_q
        if np.abs(xi).max() < STEP_TOLERANCE:
            return P, it
    return P, max_iterations


def pnp_pose_and_covariance(object_points: np.ndarray, image_points: np.ndarray, K: np.ndarray,
                            cam_T_target: np.ndarray | gtsam.Pose3, sigma_px: float | None = None,
                            distortion: Sequence[float] | np.ndarray | None = None,
                            max_iterations: int = MAX_ITERATIONS) -> PnpEstimate:
    """Refine a PnP pose on its corners by Gauss-Newton, and give its covariance (:func:`pnp_covariance`).

    Minimises ``sum_j |u_j - proj(K, cam_T_target X_j)|^2`` over the pose, from ``cam_T_target`` (e.g.
    ``cv2.solvePnP``'s result: its own stopping rule is then irrelevant); steps ``T Exp(xi)``, halved while the
    cost grows; stops when the step is below :data:`STEP_TOLERANCE`.

    Args:
        object_points: (M, 3) corners in the target frame [m].
        image_points: (M, 2) their detections [px].
        K: (3, 3) camera matrix [px].
        cam_T_target: (4, 4) or ``gtsam.Pose3``, the start [m] (near the solution: a PnP solver's).
        sigma_px: the noise of each image coordinate [px], or None: estimated, ``|r|^2 / (2M - 6)``.
        distortion: OpenCV's ``distCoeffs`` (4, 5 or 8 coefficients), or None.
        max_iterations: the most Gauss-Newton iterations.

    Returns:
        The refined pose, its covariance in the camera frame, the sigma used, the reprojection RMS.

    Raises:
        ValueError: as :func:`pnp_covariance`.
    """
    X, u = _points(object_points, image_points)
    Kc, k = _camera_matrix(K), _distortion(distortion)
    P, iterations = _gauss_newton(X, u, as_pose(cam_T_target, "cam_T_target"), Kc, k, max_iterations)
    T = P.matrix()
    uv, J = _project(X, T, Kc, k)
    r = (u - uv).reshape(-1)
    s2 = _sigma_squared(r, sigma_px)
    return PnpEstimate(T, s2 * _camera_frame(T, _right_information(J)), float(np.sqrt(s2)),
                       float(np.sqrt(np.mean(r**2))), iterations)


__all__ = [
    "DISTORTION_LENGTHS",
    "MAX_ITERATIONS",
    "RCOND_MIN",
    "STEP_TOLERANCE",
    "PnpEstimate",
    "pnp_covariance",
    "pnp_covariances",
    "pnp_pose_and_covariance",
    "project_points",
]
