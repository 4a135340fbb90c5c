"""The ML oracles and CRLBs of paper.oracles on the data of paper.protocols (OpenCV's protocol, PnP)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import (
    numericalDerivative11,
    numericalDerivative31,
    numericalDerivative32,
    numericalDerivative33,
)

from gtsam_handeye.geometry.poses import se3_inv
from gtsam_handeye.paper import oracles as orc
from gtsam_handeye.paper import protocols as pr
from gtsam_handeye.paper.crb import tangent_error
from gtsam_handeye.paper.geometries import se3_exp

SETUPS = ("eye_in_hand", "eye_to_hand")


def _poses(seed: int) -> tuple[gtsam.Pose3, gtsam.Pose3, gtsam.Pose3]:
    rng = np.random.default_rng(seed)
    deg = np.pi / 180
    X, Z, B = (pr.opencv_pose(rng, (10 * deg, 80 * deg), (0.1, 1.0)) for _ in range(3))
    return gtsam.Pose3(X), gtsam.Pose3(B), gtsam.Pose3(Z)


def _check_jacobians(residual, X: gtsam.Pose3, B: gtsam.Pose3, Z: gtsam.Pose3, atol: float) -> None:
    _, d_X, d_B, d_Z = residual(X, B, Z)

    def value(x: gtsam.Pose3, b: gtsam.Pose3, z: gtsam.Pose3) -> np.ndarray:
        return residual(x, b, z)[0]

    np.testing.assert_allclose(d_X, numericalDerivative31(value, X, B, Z), atol=atol)
    np.testing.assert_allclose(d_B, numericalDerivative32(value, X, B, Z), atol=atol)
    np.testing.assert_allclose(d_Z, numericalDerivative33(value, X, B, Z), atol=atol)


@pytest.mark.parametrize("setup", SETUPS)
def test_rvec_residual_jacobians_match_numerical_derivatives(setup: str) -> None:
    X, B, Z = _poses(1)
    P = orc.camera_prediction(X, B, Z, setup)[0]
    measured = orc.rvec_t(P.retract(np.array([0.01, -0.02, 0.005, 0.003, 0.001, -0.002])))
    _check_jacobians(lambda x, b, z: orc.camera_rvec_residual(x, b, z, measured, setup), X, B, Z, 1e-7)


@pytest.mark.parametrize("inverse", [False, True])
def test_robot_rvec_residual_jacobian_matches_numerical_derivative(inverse: bool) -> None:
    _, B, _ = _poses(2)
    measured = orc.rvec_t((B.inverse() if inverse else B).retract(np.full(6, 1e-3)))
    _, d_B = orc.robot_rvec_residual(B, measured, inverse)
    numerical = numericalDerivative11(lambda b: orc.robot_rvec_residual(b, measured, inverse)[0], B)
    np.testing.assert_allclose(d_B, numerical, atol=1e-7)


@pytest.mark.parametrize("setup", SETUPS)
def test_pixel_residual_jacobians_match_numerical_derivatives(setup: str) -> None:
    d = pr.pnp_dataset(np.random.default_rng(3), robot_noise=False, n=1)
    X, B, Z = gtsam.Pose3(d.tcp_T_mounted), gtsam.Pose3(d.base_T_tcp[0]), gtsam.Pose3(d.base_T_fixed)
    if setup == "eye_to_hand":  # the same camera pose: Z' = base_T_cam, X' = tcp_T_target
        C = d.cam_T_target_true[0]
        X, Z = gtsam.Pose3(se3_inv(d.base_T_tcp[0]) @ d.base_T_fixed), gtsam.Pose3(d.base_T_tcp[0] @ d.tcp_T_mounted)
        assert np.allclose(orc.camera_prediction(X, B, Z, setup)[0].matrix(), C, atol=1e-12)
    camera = pr.PNP_CAMERA
    assert d.corners_px is not None
    _check_jacobians(lambda x, b, z: orc.camera_pixel_residual(x, b, z, d.corners_px[0], camera.corners, camera.K,
                                                               setup), X, B, Z, 1e-5)


def test_unwrap_rvec_picks_the_representation_near_the_prediction() -> None:
    axis = np.array([0.0, 0.6, 0.8])
    beyond = (np.pi + 0.01) * axis  # a true rvec near pi plus noise
    canonical = gtsam.Rot3.Logmap(gtsam.Rot3.Expmap(beyond))
    assert np.linalg.norm(canonical) < np.pi
    np.testing.assert_allclose(orc.unwrap_rvec(canonical, (np.pi - 0.01) * axis), beyond, atol=1e-9)
    np.testing.assert_allclose(orc.unwrap_rvec(canonical, canonical), canonical)


def _problem(case: str, d: pr.Dataset, truth: bool = False) -> tuple[gtsam.NonlinearFactorGraph, orc.RobotNoise]:
    B = d.base_T_tcp_true if truth else d.base_T_tcp
    if case == "pnp":
        robot = orc.RobotNoise(covariances=pr.robot_noise_covariances(d.base_T_tcp_true))
        px = np.array([orc.project(pr.PNP_K, C, pr.PNP_CAMERA.corners) for C in d.cam_T_target_true]) if truth \
            else d.corners_px
        return orc.pixel_graph(B, px, d.setup, pr.PNP_CAMERA, robot), robot
    robot = orc.RobotNoise(rvec=pr.ROBOT_RVEC_NOISE, inverse=True) if d.setup == "eye_to_hand" else orc.EXACT_ROBOT
    C = d.cam_T_target_true if truth else d.cam_T_target
    return orc.rvec_graph(B, C, d.setup, pr.CAMERA_RVEC_NOISE, robot), robot


def _dataset(case: str, seed: int, noise: bool = True) -> pr.Dataset:
    rng = np.random.default_rng(seed)
    if case == "pnp":
        d = pr.pnp_dataset(rng, robot_noise=noise, n=6)
        if not noise:  # exact corners, exact robot
            px = np.array([orc.project(pr.PNP_K, C, pr.PNP_CAMERA.corners) for C in d.cam_T_target_true])
            return pr.Dataset(d.setup, d.tcp_T_mounted, d.base_T_fixed, d.base_T_tcp_true, d.cam_T_target_true,
                              d.base_T_tcp_true, d.cam_T_target_true, px)
        return d
    return pr.opencv_dataset(rng, case, noise=noise)


@pytest.mark.parametrize("case", ["eye_in_hand", "eye_to_hand", "pnp"])
def test_oracle_returns_the_truth_on_noise_free_data(case: str) -> None:
    d = _dataset(case, 4, noise=False)
    graph, robot = _problem(case, d)
    start = (d.tcp_T_mounted @ se3_exp(np.array([0.02, -0.01, 0.03, 0.01, 0.02, -0.01])),
             d.base_T_fixed @ se3_exp(np.array([-0.01, 0.02, 0.01, -0.02, 0.01, 0.03])))
    estimate = orc.oracle(graph, d.base_T_tcp, start, robot)
    np.testing.assert_allclose(tangent_error(estimate.tcp_T_mounted, d.tcp_T_mounted), 0.0, atol=1e-9)
    np.testing.assert_allclose(tangent_error(estimate.base_T_fixed, d.base_T_fixed), 0.0, atol=1e-9)
    assert estimate.cost < 1e-12


def _retracted(d: pr.Dataset, robot: orc.RobotNoise, delta: np.ndarray) -> gtsam.Values:
    X = d.tcp_T_mounted @ se3_exp(delta[:6])
    Z = d.base_T_fixed @ se3_exp(delta[6:12])
    B = None if robot.exact else np.array([Bi @ se3_exp(delta[12 + 6 * i:18 + 6 * i])
                                           for i, Bi in enumerate(d.base_T_tcp_true)])
    return orc.values_of(X, Z, B)


@pytest.mark.parametrize("case", ["eye_in_hand", "eye_to_hand", "pnp"])
def test_crlb_is_the_inverse_fisher_information_of_the_whitened_residuals(case: str) -> None:
    d = _dataset(case, 5)
    graph, robot = _problem(case, d, truth=True)
    dim = 12 + (0 if robot.exact else 6 * d.n)
    step = 1e-6
    J = np.column_stack([
        (orc.whitened_stack(graph, _retracted(d, robot, step * e))
         - orc.whitened_stack(graph, _retracted(d, robot, -step * e))) / (2 * step) for e in np.eye(dim)])
    crlb = np.linalg.inv(J.T @ J)[:12, :12]  # the (X, Z) block of the inverse: the nuisance poses eliminated
    bound = orc.bound(graph, d.tcp_T_mounted, d.base_T_fixed, None if robot.exact else d.base_T_tcp_true)
    np.testing.assert_allclose(bound.covariance, crlb, rtol=1e-5, atol=1e-5 * np.abs(crlb).max())


def test_oracle_reaches_the_crlb_on_opencv_protocol() -> None:
    """30 fixed-seed tests of OpenCV's eye-in-hand protocol: the oracle's RMS errors are the CRLB's within 25 %.

    The margin: a 3-dof squared error has a relative standard deviation of about 0.8, so the RMS of 30
    trials about 0.8 / sqrt(30) / 2 = 7 %; 25 % is over 3 standard errors. The joint normalised error
    ``xi^T inv(CRLB) xi`` of (X, Z) (12 dof, mean 12) has a standard error of sqrt(24 / 30) = 0.9 over 30
    trials: it must lie in [9, 15].
    """
    rot, tra, crb_rot, crb_tra, nees = [], [], [], [], []
    for k in range(30):
        d = pr.opencv_dataset(np.random.default_rng([7, k]), "eye_in_hand")
        graph, robot = _problem("eye_in_hand", d)
        estimate = orc.oracle(graph, d.base_T_tcp, orc.closed_form_start(d.base_T_tcp, d.cam_T_target, d.setup), robot)
        bound = orc.bound(_problem("eye_in_hand", d, truth=True)[0], d.tcp_T_mounted, d.base_T_fixed)
        xi = np.concatenate([tangent_error(d.tcp_T_mounted, estimate.tcp_T_mounted),
                             tangent_error(d.base_T_fixed, estimate.base_T_fixed)])
        rot.append(np.sum(xi[:3] ** 2))
        tra.append(np.sum(xi[3:6] ** 2))
        crb_rot.append(np.trace(bound.covariance[:3, :3]))
        crb_tra.append(np.trace(bound.covariance[3:6, 3:6]))
        nees.append(xi @ np.linalg.solve(bound.covariance, xi))
    assert 0.75 <= np.sqrt(np.sum(rot) / np.sum(crb_rot)) <= 1.25
    assert 0.75 <= np.sqrt(np.sum(tra) / np.sum(crb_tra)) <= 1.25
    assert 9.0 <= np.mean(nees) <= 15.0


def test_opencv_dataset_closes_the_loop_and_keeps_the_robot_exact_eye_in_hand() -> None:
    d = pr.opencv_dataset(np.random.default_rng(8), "eye_in_hand")
    np.testing.assert_array_equal(d.base_T_tcp, d.base_T_tcp_true)
    loop = d.base_T_tcp_true @ d.tcp_T_mounted @ d.cam_T_target_true
    np.testing.assert_allclose(loop, np.broadcast_to(d.base_T_fixed, loop.shape), atol=1e-12)
    e = pr.opencv_dataset(np.random.default_rng(8), "eye_to_hand")
    assert not np.allclose(e.base_T_tcp, e.base_T_tcp_true)
    loop = se3_inv(e.base_T_fixed) @ e.base_T_tcp_true @ e.tcp_T_mounted
    np.testing.assert_allclose(loop, e.cam_T_target_true, atol=1e-12)


def test_pnp_dataset_sees_the_board_and_solvepnp_is_close() -> None:
    d = pr.pnp_dataset(np.random.default_rng(9), robot_noise=False, n=4)
    assert d.corners_px is not None and d.corners_px.shape == (4, 54, 2)
    for C, C_true in zip(d.cam_T_target, d.cam_T_target_true):
        rot, tra = np.abs(tangent_error(C, C_true)[:3]).max(), np.linalg.norm(C[:3, 3] - C_true[:3, 3])
        assert rot < 0.01 and tra < 0.005


def test_rvec_noise_in_the_camera_frame_is_a_rotation_about_the_target_origin() -> None:
    """Camera axes: ``[[A, A [t]x^T], [[t]x A, s_t^2 I + [t]x A [t]x^T]]``, ``A = s_r^2 Jl Jl^T``; target: uncoupled."""
    d = pr.opencv_dataset(np.random.default_rng(10), "eye_in_hand", n=2)
    C = d.cam_T_target_true[0]
    noise = pr.CAMERA_RVEC_NOISE
    Jl = gtsam.Rot3.ExpmapDerivative(orc.rvec_t(C)[:3]).T
    A = noise.rot_std_rad**2 * Jl @ Jl.T
    t = C[:3, 3]
    K = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    expected = np.block([[A, A @ K.T], [K @ A, noise.tra_std_m**2 * np.eye(3) + K @ A @ K.T]])
    left = pr.rvec_tangent_covariance(C, noise)
    np.testing.assert_allclose(left, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
    right = pr.rvec_tangent_covariance(C, noise, side="right")
    np.testing.assert_allclose(right[:3, 3:], 0.0, atol=1e-6 * np.abs(right).max())
    np.testing.assert_allclose(right[3:, 3:], noise.tra_std_m**2 * np.eye(3), rtol=1e-6, atol=1e-12)
