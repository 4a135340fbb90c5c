"""Simulated hand-eye data whose errors arise where they do: OpenCV's own test protocol, and PnP of a chessboard.

Their maximum-likelihood oracles and Cramer-Rao bounds: :mod:`.oracles`. Frames: ``docs/frames.md``
(``a_T_b`` maps points from b to a, metres, (4, 4)); the neutral names ``tcp_T_mounted`` (hand-eye X) and
``base_T_fixed`` (robot-world Z) of :mod:`.geometries`.

**OpenCV's protocol** (``modules/calib3d/test/test_calibration_hand_eye.cpp``, the tests
``Calib3d_CalibrateHandEye.regression_eye_in_hand`` / ``regression_eye_to_hand``; 100 tests of 10 stations
each). A random pose (OpenCV's ``generatePose``) has ``rvec = theta * a`` with ``a`` uniform in [-1, 1]^3
(*not* normalised, so the angle is ``theta |a|``), ``theta`` uniform in a range with a random sign, and each
translation component uniform in a range with a random sign::

    eye_in_hand   tcp_T_cam      (cam2gripper)   10-50 deg, 0.05-0.5 m
                  base_T_target  (target2base)    5-85 deg, 0.5-3.5 m
                  base_T_tcp[i]  (gripper2base)   5-45 deg, 0.5-1.5 m;   cam_T_target[i] = inv(X) inv(B_i) Z
    eye_to_hand   base_T_cam     (cam2base)      10-50 deg, 0.5-3.5 m
                  tcp_T_target   (target2gripper) 5-85 deg, 0.05-0.5 m
                  base_T_tcp[i]  (gripper2base)   5-45 deg, 0.5-1.5 m;   cam_T_target[i] = inv(Z) B_i X

Noise: the camera's ``cam_T_target`` gets ``rvec += N(0, 0.002^2)`` and ``t += N(0, 0.005^2)`` per component
(rad, m; :data:`CAMERA_RVEC_NOISE`). Eye-to-hand the robot's ``tcp_T_base`` (OpenCV's base2gripper, what it
passes to ``calibrateHandEye``) gets ``rvec += N(0, 0.001^2)``, ``t += N(0, 0.001^2)``
(:data:`ROBOT_RVEC_NOISE`). Eye-in-hand the test draws the same robot noise but writes it into a copy of the
robot pose it never uses: its robot readings are exact, and so are they here. The random numbers are
numpy's (``default_rng``), not OpenCV's ``cv::RNG``: the same distributions, not the same draws.
Pass thresholds (OpenCV's ``eps_rvec_noise``/``eps_tvec_noise``) on ``|rvec_true - rvec_est|`` (the norm of
the difference of the Rodrigues vectors, rad) and ``|t_true - t_est|`` (m) of cam2gripper (``tcp_T_cam``)
eye-in-hand and of cam2base (``base_T_cam``) eye-to-hand: :data:`OPENCV_THRESHOLDS`.

**PnP** (:func:`pnp_dataset`): a 9 x 6 chessboard of 30 mm squares (inner corners) centred on the target
origin in its z = 0 plane, a 1280 x 960 pinhole camera with f = 1000 px (:data:`PNP_K`), corners with
0.3 px Gaussian noise, the camera pose from ``cv2.solvePnP`` (iterative, from no guess), eye-in-hand on
stations of :func:`.geometries.cap_stations` (0.3-0.7 m, tilts up to 65 deg), redrawn until every corner
is in the image. The robot is exact or noisy as in :data:`.noise_cases.CASES` ``robot_isotropic``
(``Exp(e_B) base_T_tcp Exp(e_T)``, 0.1 deg / 0.2 mm per axis in each of the base and the tcp frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_handeye.geometry.poses import adjoint, se3, se3_inv, so3_exp
from gtsam_handeye.paper import geometries, simulation
from gtsam_handeye.paper.noise_cases import CASES, perturb_robot, sample_noise
from gtsam_handeye.paper.oracles import PixelCamera, RvecNoise, project, rvec_t

OPENCV_TESTS: int = 100
"""Tests per set-up in OpenCV's protocol."""
OPENCV_STATIONS: int = 10
"""Stations per test in OpenCV's protocol."""
CAMERA_RVEC_NOISE = RvecNoise(rot_std_rad=0.002, tra_std_m=0.005)
"""OpenCV's camera noise: per rvec component 2 mrad, per translation component 5 mm."""
ROBOT_RVEC_NOISE = RvecNoise(rot_std_rad=0.001, tra_std_m=0.001)
"""OpenCV's robot noise (applied eye-to-hand only): per component 1 mrad, 1 mm, on ``tcp_T_base``."""

#: OpenCV's pass thresholds with noise, per method: (rvec difference [rad], translation [m]) and set-up.
OPENCV_THRESHOLDS: dict[str, dict[str, tuple[float, float]]] = {
    "eye_in_hand": {"cv_TSAI": (2e-2, 5e-2), "cv_PARK": (2e-2, 5e-2), "cv_HORAUD": (2e-2, 5e-2),
                    "cv_ANDREFF": (1e-2, 5e-2), "cv_DANIILIDIS": (1e-2, 5e-2)},
    "eye_to_hand": {"cv_TSAI": (2e-2, 5e-2), "cv_PARK": (2e-2, 5e-2), "cv_HORAUD": (2e-2, 5e-2),
                    "cv_ANDREFF": (1e-2, 7e-2), "cv_DANIILIDIS": (1e-2, 5e-2)},
}
STRICTEST_THRESHOLD: tuple[float, float] = (1e-2, 5e-2)
"""The strictest of OpenCV's thresholds (rvec difference [rad], translation [m]): the one other methods must meet."""


@dataclass(frozen=True, eq=False)
class Dataset:
    """Stations with their truth.

    Attributes:
        setup: "eye_in_hand" or "eye_to_hand".
        tcp_T_mounted: (4, 4) true hand-eye X [m].
        base_T_fixed: (4, 4) true robot-world Z [m].
        base_T_tcp_true: (N, 4, 4) true robot poses [m].
        cam_T_target_true: (N, 4, 4) true camera poses of the target [m].
        base_T_tcp: (N, 4, 4) robot readings [m].
        cam_T_target: (N, 4, 4) camera readings [m] (PnP: from ``cv2.solvePnP``).
        corners_px: PnP only: (N, M, 2) measured corners [px], else None.
    """

    setup: str
    tcp_T_mounted: np.ndarray
    base_T_fixed: np.ndarray
    base_T_tcp_true: np.ndarray
    cam_T_target_true: np.ndarray
    base_T_tcp: np.ndarray
    cam_T_target: np.ndarray
    corners_px: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of stations."""
        return len(self.base_T_tcp)


def opencv_pose(rng: np.random.Generator, theta_rad: tuple[float, float], t_m: tuple[float, float]) -> np.ndarray:
    """OpenCV's ``generatePose`` with ``random_sign``: (4, 4) (module docstring).

    Args:
        rng: source of randomness.
        theta_rad: [low, high) of ``theta`` [rad] (the angle is ``theta |a|``, ``a`` uniform in [-1, 1]^3).
        t_m: [low, high) of each translation component's magnitude [m].
    """
    axis = rng.uniform(-1.0, 1.0, 3)
    theta = rng.uniform(*theta_rad) * np.copysign(1.0, rng.uniform(-1.0, 1.0))
    t = rng.uniform(*t_m, 3)
    t = t * np.copysign(1.0, rng.uniform(-1.0, 1.0, 3))
    return se3(so3_exp(theta * axis), t)


def perturb_rvec(T: np.ndarray, noise: RvecNoise, rng: np.random.Generator) -> np.ndarray:
    """``T`` (4, 4) with ``N(0, s_r^2)`` added to each rvec component and ``N(0, s_t^2)`` to each of t."""
    z = rvec_t(T) + noise.sigmas * rng.standard_normal(6)
    return se3(so3_exp(z[:3]), z[3:])


def opencv_dataset(rng: np.random.Generator, setup: str, n: int = OPENCV_STATIONS, noise: bool = True) -> Dataset:
    """One test of OpenCV's protocol (module docstring).

    Args:
        rng: source of randomness (advanced in place).
        setup: "eye_in_hand" or "eye_to_hand".
        n: stations.
        noise: add the noise (False: OpenCV's noise-free sub-test).

    Returns:
        The stations and their truth.
    """
    deg = np.pi / 180.0
    if setup == "eye_in_hand":
        X = opencv_pose(rng, (10 * deg, 50 * deg), (0.05, 0.5))
        Z = opencv_pose(rng, (5 * deg, 85 * deg), (0.5, 3.5))
    elif setup == "eye_to_hand":
        Z = opencv_pose(rng, (10 * deg, 50 * deg), (0.5, 3.5))
        X = opencv_pose(rng, (5 * deg, 85 * deg), (0.05, 0.5))
    else:
        raise ValueError(f"setup must be 'eye_in_hand' or 'eye_to_hand', got {setup!r}")
    B = np.array([opencv_pose(rng, (5 * deg, 45 * deg), (0.5, 1.5)) for _ in range(n)])
    C = se3_inv(X) @ se3_inv(B) @ Z if setup == "eye_in_hand" else se3_inv(Z) @ B @ X
    B_meas, C_meas = B.copy(), C.copy()
    if noise:
        for i in range(n):
            C_meas[i] = perturb_rvec(C[i], CAMERA_RVEC_NOISE, rng)
            if setup == "eye_to_hand":
                B_meas[i] = se3_inv(perturb_rvec(se3_inv(B[i]), ROBOT_RVEC_NOISE, rng))
    return Dataset(setup, X, Z, B, C, B_meas, C_meas)


def rvec_tangent_covariance(T: np.ndarray, noise: RvecNoise, side: str = "left", inverse: bool = False,
                            step: float = 1e-7) -> np.ndarray:
    """The first-order covariance (6, 6) of rvec-space noise on a pose, in a GTSAM tangent [rad^2, m^2].

    The reading ``T'`` is ``T`` with ``n ~ N(0, diag(sigmas^2))`` added to ``[rvec; t]`` (``inverse``: added to
    those of ``inv(T)``, the reading inverted back). ``side="left"``: the error ``e`` of ``T' = Exp(e) T``
    (e.g. a camera reading's error in the camera axes); ``"right"``: of ``T' = T Exp(e)``. Central differences
    of ``e(n)`` at n = 0 give ``J``; the covariance is ``J diag(sigmas^2) J^T``. For a camera reading
    ``cam_T_target = (R, t)`` it is, to first order, ``[[A, A [t]x^T], [[t]x A, s_t^2 I + [t]x A [t]x^T]]``
    with ``A = s_r^2 Jl Jl^T`` (Jl: SO(3)'s left Jacobian at ``rvec(R)``): a rotation about the target's origin.

    Args:
        T: (4, 4) the true pose [m].
        noise: the rvec-space noise.
        side: "left" or "right".
        inverse: the noise is on ``inv(T)``.
        step: difference step [rad, m].

    Returns:
        (6, 6) symmetric covariance, ``[omega; v]``.
    """
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    P = gtsam.Pose3(np.asarray(T, dtype=float))
    base = rvec_t(P.inverse() if inverse else P)

    def error(n: np.ndarray) -> np.ndarray:
        z = base + n
        Q = gtsam.Pose3(gtsam.Rot3.Expmap(z[:3]), z[3:])
        Q = Q.inverse() if inverse else Q
        return gtsam.Pose3.Logmap(Q.compose(P.inverse()) if side == "left" else P.between(Q))

    J = np.column_stack([(error(step * e) - error(-step * e)) / (2 * step) for e in np.eye(6)])
    cov = J @ np.diag(noise.sigmas**2) @ J.T
    return 0.5 * (cov + cov.T)


def rvec_difference(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """OpenCV's accuracy metric: ``|rvec(R_true) - rvec(R_est)|`` [rad] and ``|t_true - t_est|`` [m]."""
    a, b = rvec_t(estimate), rvec_t(truth)
    return float(np.linalg.norm(a[:3] - b[:3])), float(np.linalg.norm(a[3:] - b[3:]))


# ----------------------------------------------------------------------------------------------
# PnP of a chessboard
# ----------------------------------------------------------------------------------------------

PNP_IMAGE_SIZE: tuple[int, int] = (1280, 960)
"""Image width and height [px]."""
PNP_K: np.ndarray = np.array([[1000.0, 0.0, 640.0], [0.0, 1000.0, 480.0], [0.0, 0.0, 1.0]])
"""Camera matrix [px]: f = 1000 px, principal point at the image centre, no distortion."""
PNP_PIXEL_STD: float = 0.3
"""Corner noise per image coordinate [px]."""
PNP_STATIONS: int = 15
"""Stations per PnP trial."""
BOARD_COLUMNS, BOARD_ROWS, BOARD_SQUARE_M = 9, 6, 0.030


def chessboard(columns: int = BOARD_COLUMNS, rows: int = BOARD_ROWS, square_m: float = BOARD_SQUARE_M) -> np.ndarray:
    """Inner corners (columns * rows, 3) of a chessboard centred on the target origin, z = 0 [m]."""
    i, j = np.meshgrid(np.arange(columns), np.arange(rows), indexing="xy")
    x = (i.reshape(-1) - (columns - 1) / 2.0) * square_m
    y = (j.reshape(-1) - (rows - 1) / 2.0) * square_m
    return np.column_stack([x, y, np.zeros_like(x)])


PNP_CAMERA = PixelCamera(PNP_K, chessboard(), PNP_PIXEL_STD)
"""The PnP case's camera, target and pixel noise."""


def _visible(K: np.ndarray, cam_T_target: np.ndarray, corners: np.ndarray, size: tuple[int, int]) -> bool:
    try:
        uv = project(K, cam_T_target, corners)
    except ValueError:
        return False
    return bool(np.all((uv >= 0) & (uv <= np.array(size, dtype=float) - 1)))


def solve_pnp(corners: np.ndarray, corners_px: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``cv2.solvePnP`` (iterative, no guess, no distortion): ``cam_T_target`` (4, 4) [m].

    Raises:
        ImportError: OpenCV is not installed.
        RuntimeError: solvePnP fails.
    """
    import cv2

    ok, rvec, tvec = cv2.solvePnP(np.asarray(corners, dtype=np.float64), np.asarray(corners_px, dtype=np.float64),
                                  np.asarray(K, dtype=np.float64), None, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise RuntimeError("cv2.solvePnP failed")
    return se3(so3_exp(np.asarray(rvec, dtype=float).reshape(3)), np.asarray(tvec, dtype=float).reshape(3))


def robot_noise_covariances(base_T_tcp_true: np.ndarray) -> np.ndarray:
    """(N, 6, 6) covariance of ``Log(inv(B_meas) B_true)`` for robot_isotropic noise, to first order.

    ``inv(B_meas) B = Exp(-e_T) Exp(-Ad(inv(B)) e_B)``: ``C_T + Ad(inv(B)) C_B Ad(inv(B))^T``.
    """
    case = CASES["robot_isotropic"]
    A = adjoint(se3_inv(np.asarray(base_T_tcp_true, dtype=float)))
    return case.cov_tcp + np.einsum("nij,jk,nlk->nil", A, case.cov_base, A)


def pnp_dataset(rng: np.random.Generator, robot_noise: bool, n: int = PNP_STATIONS,
                camera: PixelCamera = PNP_CAMERA) -> Dataset:
    """One PnP trial (module docstring), eye-in-hand.

    Args:
        rng: source of randomness (advanced in place).
        robot_noise: robot_isotropic noise on the readings (False: exact).
        n: stations.
        camera: camera matrix, target corners and pixel noise.

    Returns:
        The stations (camera readings from ``cv2.solvePnP``), the truth and the measured corners.
    """
    X = simulation.random_hand_eye(rng, geometries.CAP_HAND_EYE_NORM_M)
    Z = simulation.random_hand_eye(rng, geometries.CAP_ROBOT_WORLD_NORM_M)
    C = np.empty((n, 4, 4))
    for i in range(n):
        while True:
            C[i] = se3_inv(geometries.cap_stations(rng, 1)[0])
            if _visible(camera.K, C[i], camera.corners, PNP_IMAGE_SIZE):
                break
    B = Z @ se3_inv(C) @ se3_inv(X)
    px = np.array([project(camera.K, Ci, camera.corners) for Ci in C])
    px = px + camera.pixel_std * rng.standard_normal(px.shape)
    C_meas = np.array([solve_pnp(camera.corners, u, camera.K) for u in px])
    B_meas = B.copy()
    if robot_noise:
        case = CASES["robot_isotropic"]
        e_B = sample_noise(rng, np.broadcast_to(case.cov_base, (n, 6, 6)))
        e_T = sample_noise(rng, np.broadcast_to(case.cov_tcp, (n, 6, 6)))
        B_meas = perturb_robot(B, e_B, e_T)
    return Dataset("eye_in_hand", X, Z, B, C, B_meas, C_meas, px)


__all__ = [
    "BOARD_COLUMNS",
    "BOARD_ROWS",
    "BOARD_SQUARE_M",
    "CAMERA_RVEC_NOISE",
    "OPENCV_STATIONS",
    "OPENCV_TESTS",
    "OPENCV_THRESHOLDS",
    "PNP_CAMERA",
    "PNP_IMAGE_SIZE",
    "PNP_K",
    "PNP_PIXEL_STD",
    "PNP_STATIONS",
    "ROBOT_RVEC_NOISE",
    "STRICTEST_THRESHOLD",
    "Dataset",
    "chessboard",
    "opencv_dataset",
    "opencv_pose",
    "perturb_rvec",
    "pnp_dataset",
    "robot_noise_covariances",
    "rvec_difference",
    "rvec_tangent_covariance",
    "solve_pnp",
]
