"""gtsam_handeye.camera.pnp: the projection (against OpenCV), its Jacobian (against finite differences), the
covariance (against the Monte-Carlo spread of cv2.solvePnP) and its convention (through calibrate(), against
the pixel-level oracle)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye.camera import pnp_covariance, pnp_covariances, pnp_pose_and_covariance, project_points
from gtsam_handeye.geometry.poses import adjoint, se3, se3_inv, so3_exp
from gtsam_handeye.paper import oracles as orc
from gtsam_handeye.paper import protocols as pr

K_SKEW = np.array([[900.0, 0.7, 630.0], [0.0, 920.0, 470.0], [0.0, 0.0, 1.0]])
#: OpenCV's projectPoints and solvePnP ignore the skew K[0, 1]: the comparisons with OpenCV use none.
K_CV = np.array([[900.0, 0.0, 630.0], [0.0, 920.0, 470.0], [0.0, 0.0, 1.0]])
PLUMB_BOB = np.array([-0.21, 0.06, 0.0012, -0.0021, 0.011])
RATIONAL = np.array([-0.21, 0.06, 0.0012, -0.0021, 0.011, 0.02, -0.01, 0.004])
BOARD = pr.chessboard()


def _pose(rvec: tuple[float, float, float] = (0.3, -0.25, 0.1), t: tuple[float, float, float] = (0.03, -0.02, 0.45)
          ) -> np.ndarray:
    return se3(so3_exp(np.array(rvec)), np.array(t))


def _numerical_jacobian(T: np.ndarray, K: np.ndarray, distortion: np.ndarray | None, step: float = 1e-6) -> np.ndarray:
    P = gtsam.Pose3(T)

    def f(xi: np.ndarray) -> np.ndarray:
        return project_points(BOARD, K, P.compose(gtsam.Pose3.Expmap(xi)).matrix(), distortion)[0].reshape(-1)

    return np.column_stack([(f(step * e) - f(-step * e)) / (2 * step) for e in np.eye(6)])


@pytest.mark.parametrize("distortion", [None, PLUMB_BOB[:4], PLUMB_BOB, RATIONAL])
def test_projection_matches_opencv(distortion: np.ndarray | None) -> None:
    cv2 = pytest.importorskip("cv2")
    T = _pose()
    uv, _ = project_points(BOARD, K_CV, T, distortion)
    rvec = cv2.Rodrigues(T[:3, :3])[0]
    expected = cv2.projectPoints(BOARD, rvec, T[:3, 3], K_CV, distortion)[0][:, 0]
    assert np.abs(uv - expected).max() < 1e-9


@pytest.mark.parametrize("distortion", [None, PLUMB_BOB, RATIONAL])
def test_jacobian_matches_finite_differences(distortion: np.ndarray | None) -> None:
    T = _pose()
    _, J = project_points(BOARD, K_SKEW, T, distortion)
    numerical = _numerical_jacobian(T, K_SKEW, distortion)
    assert np.abs(J - numerical).max() < 1e-5 * np.abs(numerical).max()


def test_jacobian_matches_the_oracles_pinhole_jacobian() -> None:
    T = _pose()
    u = project_points(BOARD, pr.PNP_K, T)[0] + 0.1
    _, J_oracle = orc.pixel_residual_of_pose(gtsam.Pose3(T), u, BOARD, pr.PNP_K)  # of r = u - proj
    assert np.allclose(project_points(BOARD, pr.PNP_K, T)[1], -J_oracle, rtol=1e-12, atol=1e-9)


def _monte_carlo(cv2: object, T: np.ndarray, draws: int, rng: np.random.Generator, distortion: np.ndarray | None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Left errors Log(T_pnp inv(T)) of solvePnP on noisy corners (draws, 6) and the predicted covariances."""
    clean = project_points(BOARD, K_CV, T, distortion)[0]
    errors, predicted = [], []
    for _ in range(draws):
        u = clean + pr.PNP_PIXEL_STD * rng.standard_normal(clean.shape)
        ok, rvec, tvec = cv2.solvePnP(BOARD, u, K_CV, distortion, flags=cv2.SOLVEPNP_ITERATIVE)  # type: ignore[attr-defined]
        assert ok
        T_pnp = se3(so3_exp(rvec.reshape(3)), tvec.reshape(3))
        errors.append(gtsam.Pose3.Logmap(gtsam.Pose3(T_pnp).compose(gtsam.Pose3(se3_inv(T)))))
        if len(predicted) < 50:
            predicted.append(pnp_covariance(BOARD, u, K_CV, T_pnp, distortion=distortion))
    return np.array(errors), np.mean(predicted, axis=0)


@pytest.mark.parametrize(("distortion", "rvec"), [(None, (0.1, 0.05, 0.0)), (PLUMB_BOB, (0.6, -0.4, 0.2))])
def test_covariance_matches_the_spread_of_solvepnp(distortion: np.ndarray | None, rvec: tuple[float, ...]) -> None:
    """2000 draws of 0.3 px noise: every eigenvalue of the whitened Monte-Carlo covariance within [0.85, 1.15]
    (sampling alone: about 1 +- 2 sqrt(6 / 2000) = 1 +- 0.11); the right tangent (the wrong convention) is far off."""
    cv2 = pytest.importorskip("cv2")
    T = _pose(rvec)
    errors, predicted = _monte_carlo(cv2, T, 2000, np.random.default_rng(3), distortion)
    sample = np.cov(errors.T)
    L = np.linalg.cholesky(predicted)
    w = np.linalg.eigvalsh(np.linalg.solve(L, np.linalg.solve(L, sample).T))
    assert w.min() >= 0.85 and w.max() <= 1.15, w
    A = adjoint(se3_inv(T))
    L_wrong = np.linalg.cholesky(A @ predicted @ A.T)
    w_wrong = np.linalg.eigvalsh(np.linalg.solve(L_wrong, np.linalg.solve(L_wrong, sample).T))
    assert w_wrong.max() > 3 or w_wrong.min() < 1 / 3


def test_estimated_sigma_is_unbiased() -> None:
    """sigma_px=None: the mean of sigma^2 (2M - 6 dof) over 400 draws within 4 % of 0.3^2 (its standard error 0.7 %)."""
    cv2 = pytest.importorskip("cv2")
    T, rng = _pose(), np.random.default_rng(5)
    clean = project_points(BOARD, K_CV, T)[0]
    ratio = []
    for _ in range(400):
        u = clean + pr.PNP_PIXEL_STD * rng.standard_normal(clean.shape)
        ok, rvec, tvec = cv2.solvePnP(BOARD, u, K_CV, None, flags=cv2.SOLVEPNP_ITERATIVE)
        T_pnp = se3(so3_exp(rvec.reshape(3)), tvec.reshape(3))
        ratio.append(pnp_covariance(BOARD, u, K_CV, T_pnp)[0, 0]
                     / pnp_covariance(BOARD, u, K_CV, T_pnp, sigma_px=pr.PNP_PIXEL_STD)[0, 0])
    assert abs(np.mean(ratio) - 1.0) < 0.04


def test_gauss_newton_reaches_the_least_squares_pose() -> None:
    rng = np.random.default_rng(11)
    T = _pose()
    u = project_points(BOARD, K_CV, T, PLUMB_BOB)[0] + 0.3 * rng.standard_normal((len(BOARD), 2))
    start = gtsam.Pose3(T).compose(gtsam.Pose3.Expmap(np.array([0.02, -0.03, 0.01, 0.005, -0.004, 0.01]))).matrix()
    est = pnp_pose_and_covariance(BOARD, u, K_CV, start, distortion=PLUMB_BOB)
    uv, J = project_points(BOARD, K_CV, est.cam_T_target, PLUMB_BOB)
    r = (u - uv).reshape(-1)
    assert np.abs(J.T @ r).max() < 1e-8 * np.abs(J).max()  # the normal equations hold
    assert est.iterations < 10
    assert np.isclose(est.rms_px, np.sqrt(np.mean(r**2)))
    assert np.isclose(est.sigma_px**2, r @ r / (2 * len(BOARD) - 6))
    assert np.allclose(est.covariance, pnp_covariance(BOARD, u, K_CV, est.cam_T_target, distortion=PLUMB_BOB))
    cv2 = pytest.importorskip("cv2")
    ok, rvec, tvec = cv2.solvePnP(BOARD, u, K_CV, PLUMB_BOB, flags=cv2.SOLVEPNP_ITERATIVE)
    assert np.abs(se3(so3_exp(rvec.reshape(3)), tvec.reshape(3)) - est.cam_T_target).max() < 1e-6


def test_batched_equals_one_by_one_and_pools_sigma() -> None:
    rng = np.random.default_rng(2)
    poses = np.array([_pose((0.1 * k, -0.2, 0.05 * k), (0.01 * k, 0.0, 0.4 + 0.05 * k)) for k in range(4)])
    corners = [project_points(BOARD, K_SKEW, T)[0] + 0.2 * rng.standard_normal((len(BOARD), 2)) for T in poses]
    poses = np.array([pnp_pose_and_covariance(BOARD, u, K_SKEW, T).cam_T_target for u, T in zip(corners, poses)])
    single = np.array([pnp_covariance(BOARD, u, K_SKEW, T) for u, T in zip(corners, poses)])
    assert np.allclose(pnp_covariances(BOARD, corners, K_SKEW, poses, pooled=False), single)
    given = pnp_covariances(BOARD, np.array(corners), K_SKEW, poses, sigma_px=0.2)
    assert np.allclose(given, [pnp_covariance(BOARD, u, K_SKEW, T, sigma_px=0.2) for u, T in zip(corners, poses)])
    squares = sum(float(np.sum((u - project_points(BOARD, K_SKEW, T)[0]) ** 2)) for u, T in zip(corners, poses))
    pooled = np.sqrt(squares / (4 * (2 * len(BOARD) - 6)))
    assert np.allclose(pnp_covariances(BOARD, corners, K_SKEW, poses), given * (pooled / 0.2) ** 2)
    opencv_layout = pnp_covariances(BOARD[:, None].tolist(), [u[:, None] for u in corners], K_SKEW, poses, sigma_px=0.2)
    assert np.allclose(opencv_layout, given)  # OpenCV's (M, 1, k) point vectors, and nested lists
    subsets = [BOARD[: 20 + k] for k in range(4)]  # different corners per station
    partial = pnp_covariances(subsets, [u[: 20 + k] for k, u in enumerate(corners)], K_SKEW, poses, sigma_px=0.2)
    assert np.allclose(partial[2], pnp_covariance(subsets[2], corners[2][:22], K_SKEW, poses[2], sigma_px=0.2))


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"K": np.eye(3) * 2}, "K must be"),
    ({"K": np.ones((2, 3))}, "K must be a finite"),
    ({"cam_T_target": se3_inv(_pose())}, "behind the camera"),
    ({"image_points": np.zeros((5, 2))}, "image_points must be"),
    ({"distortion": np.zeros(6)}, "distortion must be"),
    ({"sigma_px": -1.0}, "sigma_px must be"),
    ({"object_points": BOARD[:3], "image_points": np.zeros((3, 2))}, "at least 4 corners"),
    ({"object_points": BOARD[:9], "image_points": np.zeros((9, 2))}, "do not determine the pose"),
])
def test_bad_input_is_named(kwargs: dict, message: str) -> None:
    args = {"object_points": BOARD, "image_points": np.zeros((len(BOARD), 2)), "K": K_SKEW, "cam_T_target": _pose()}
    with pytest.raises(ValueError, match=message):
        pnp_covariance(**{**args, **kwargs})


def test_batched_errors_name_the_station_or_the_count() -> None:
    poses = np.array([_pose(), se3_inv(_pose())])
    with pytest.raises(ValueError, match="station 1: .*behind the camera"):
        pnp_covariances(BOARD, np.zeros((2, len(BOARD), 2)), K_SKEW, poses, sigma_px=0.3)
    with pytest.raises(ValueError, match="image_points: one"):
        pnp_covariances(BOARD, np.zeros((3, len(BOARD), 2)), K_SKEW, poses)
    with pytest.raises(ValueError, match="object_points: one"):
        pnp_covariances([BOARD] * 3, np.zeros((2, len(BOARD), 2)), K_SKEW, poses)
    with pytest.raises(ValueError, match="no poses"):
        pnp_covariances(BOARD, [], K_SKEW, [])


def _whitened_distance(X: np.ndarray, oracle: orc.OracleEstimate) -> float:
    xi = gtsam.Pose3.Logmap(gtsam.Pose3(oracle.tcp_T_mounted).between(gtsam.Pose3(X)))
    return float(xi @ np.linalg.solve(oracle.covariance[:6, :6], xi))


def test_calibrate_with_the_covariances_reaches_the_pixel_oracle() -> None:
    """The convention through calibrate(): on 4 PnP data sets (robot exact, sigma estimated) the hand-eye lies
    within d^2 < 1.5 of the pixel-level oracle (d^2 = xi^T inv(C_oracle) xi; an estimator at 1.05x the oracle's
    error has E d^2 of about 0.6), the mean below 1; the same covariances in the right tangent (the wrong
    convention) give d^2 > 10 (measured 23-420 on 8 sets)."""
    good, wrong = [], []
    for seed in range(4):
        d = pr.pnp_dataset(np.random.default_rng([seed, 7]), robot_noise=False)
        cov = pnp_covariances(pr.PNP_CAMERA.corners, d.corners_px, pr.PNP_K, d.cam_T_target)
        A = adjoint(se3_inv(d.cam_T_target))
        start = orc.closed_form_start(d.base_T_tcp, d.cam_T_target, "eye_in_hand")
        oracle = orc.oracle(orc.pixel_graph(d.base_T_tcp, d.corners_px, "eye_in_hand", pr.PNP_CAMERA), d.base_T_tcp,
                            start)
        for out, covariances in ((good, cov), (wrong, A @ cov @ np.swapaxes(A, 1, 2))):
            result = ghe.calibrate(d.base_T_tcp, d.cam_T_target, camera_covariances=covariances)
            out.append(_whitened_distance(result.hand_eye.matrix(), oracle))
    assert max(good) < 1.5 and np.mean(good) < 1.0, good
    assert min(wrong) > 10, wrong
