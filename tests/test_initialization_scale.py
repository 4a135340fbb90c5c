"""Tests of the closed-form hand-eye start with unknown camera scale (Andreff et al. 2001)."""

from __future__ import annotations

import numpy as np
import pytest

from gtsam_handeye.geometry.poses import pose_difference, random_rotation, random_unit_vector, se3, se3_inv, so3_exp
from gtsam_handeye.start.initialization_scale import (
    _scaled_system,
    andreff_scaled,
    robot_world_scaled,
    scale_translations,
)

N_STATIONS = 10


def make_scene(seed: int, n: int = N_STATIONS) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(tcp_T_cam, base_T_target, base_T_tcp, cam_T_target): random truth (|t| = 0.1 / 0.3 m), Haar-random
    station rotations (so the motions rotate about all axes), exact eye-in-hand loop, metres."""
    rng = np.random.default_rng(seed)
    tcp_T_cam = se3(random_rotation(rng), 0.1 * random_unit_vector(rng))
    base_T_target = se3(random_rotation(rng), 0.3 * random_unit_vector(rng))
    base_T_tcp = np.array([se3(random_rotation(rng), rng.uniform(-0.5, 0.5, 3)) for _ in range(n)])
    cam_T_target = se3_inv(base_T_tcp @ tcp_T_cam) @ base_T_target
    return tcp_T_cam, base_T_target, base_T_tcp, cam_T_target


def motions(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive eye-in-hand motions: inv(base_T_tcp[i]) base_T_tcp[i+1], cam_T_target[i] inv(cam_T_target[i+1])."""
    return se3_inv(base_T_tcp[:-1]) @ base_T_tcp[1:], cam_T_target[:-1] @ se3_inv(cam_T_target[1:])


def perturb(T: np.ndarray, rng: np.random.Generator, sigma_rot: float, sigma_tra: float) -> np.ndarray:
    """T[i] @ (Exp(w), d): w ~ N(0, sigma_rot^2 I) [rad], d ~ N(0, sigma_tra^2 I) [m]."""
    noise = [se3(so3_exp(rng.normal(0.0, sigma_rot, 3)), rng.normal(0.0, sigma_tra, 3)) for _ in T]
    return T @ np.array(noise)


def assert_rigid(T: np.ndarray) -> None:
    assert T.shape == (4, 4)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(T[:3, :3]) - 1.0) < 1e-12
    np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


@pytest.fixture(params=[2.0, 0.37])
def scale(request: pytest.FixtureRequest) -> float:
    """True metres per camera unit: the camera translations are the metric ones divided by it."""
    return float(request.param)


# ---------------------------------------------------------------- the linear system's conventions


def test_vec_and_kronecker_conventions() -> None:
    """Row-major vec (numpy reshape): vec(A M B^T) = (A (x) B) vec(M), M t = (I3 (x) t^T) vec(M); column-major the
    other forms (R_B (x) R_A and t^T (x) I3, as the brief writes them)."""
    rng = np.random.default_rng(3)
    A, B, M, t = random_rotation(rng), random_rotation(rng), rng.normal(size=(3, 3)), rng.normal(size=3)
    np.testing.assert_allclose((A @ M @ B.T).reshape(9), np.kron(A, B) @ M.reshape(9), atol=1e-14)
    np.testing.assert_allclose(M @ t, np.kron(np.eye(3), t) @ M.reshape(9), atol=1e-14)
    np.testing.assert_allclose((A @ M @ B.T).reshape(9, order="F"), np.kron(B, A) @ M.reshape(9, order="F"), atol=1e-14)
    np.testing.assert_allclose(M @ t, np.kron(t, np.eye(3)) @ M.reshape(9, order="F"), atol=1e-14)


def test_true_solution_is_the_null_vector(scale: float) -> None:
    tcp_T_cam, _, base_T_tcp, cam_T_target = make_scene(10)
    A, B = motions(base_T_tcp, scale_translations(cam_T_target, 1.0 / scale))
    y = np.concatenate([tcp_T_cam[:3, :3].reshape(9), tcp_T_cam[:3, 3] / scale, [1.0 / scale]])
    K = _scaled_system(A, B)
    assert K.shape == (12 * len(A), 13)
    np.testing.assert_allclose(K @ y, 0.0, atol=1e-13)


# ---------------------------------------------------------------- noise-free: exact recovery


@pytest.mark.parametrize("seed", [1000, 1001, 1002])
@pytest.mark.parametrize("n_stations", [N_STATIONS, 3])  # 3 stations = 2 motions, the minimum
def test_exact_recovery(seed: int, n_stations: int, scale: float) -> None:
    tcp_T_cam, base_T_target, base_T_tcp, cam_T_target = make_scene(seed, n_stations)
    cam_T_target_units = scale_translations(cam_T_target, 1.0 / scale)  # camera units = metres / scale
    X, s = andreff_scaled(*motions(base_T_tcp, cam_T_target_units))
    assert_rigid(X)
    d_rot, d_tra = pose_difference(X, tcp_T_cam)
    assert d_rot < 1e-9 and d_tra < 1e-9, (d_rot, d_tra)
    assert abs(s - scale) < 1e-9 * scale
    Z = robot_world_scaled(X, s, base_T_tcp, se3_inv(cam_T_target_units))
    d_rot, d_tra = pose_difference(Z, base_T_target)
    assert d_rot < 1e-9 and d_tra < 1e-9, (d_rot, d_tra)


def test_eye_to_hand_is_the_same_function() -> None:
    """Camera fixed, target on the tcp: base_T_tcp[i] tcp_T_target = base_T_cam cam_T_target[i]; the mounted
    motions are inv(cam_T_target[i]) cam_T_target[j], in camera units."""
    tcp_T_target, base_T_cam, base_T_tcp, _ = make_scene(2024)
    cam_T_target = se3_inv(base_T_cam) @ base_T_tcp @ tcp_T_target
    units = scale_translations(cam_T_target, 1.0 / 0.37)
    A = se3_inv(base_T_tcp[:-1]) @ base_T_tcp[1:]
    B = se3_inv(units[:-1]) @ units[1:]
    X, s = andreff_scaled(A, B)
    d_rot, d_tra = pose_difference(X, tcp_T_target)
    assert d_rot < 1e-9 and d_tra < 1e-9 and abs(s - 0.37) < 1e-9
    d_rot, d_tra = pose_difference(robot_world_scaled(X, s, base_T_tcp, units), base_T_cam)
    assert d_rot < 1e-9 and d_tra < 1e-9


# ---------------------------------------------------------------- small noise: bounded error
#
# Robot noise 0.1 deg (1.7 mrad) per axis and 0.1 mm per axis on every station, exact camera. Over seeds
# 0-199 (both scales) the errors stayed below 0.18 deg, 1.3 mm and 0.08 % of the scale (seeds 1000-1002:
# 0.06 deg, 0.4 mm, 0.03 %); the bounds (1 deg, 5 mm, 1 %) leave margins of about 4x or more.


@pytest.mark.parametrize("seed", [1000, 1001, 1002])
def test_noisy_recovery(seed: int, scale: float) -> None:
    tcp_T_cam, _, base_T_tcp, cam_T_target = make_scene(seed)
    noisy = perturb(base_T_tcp, np.random.default_rng(seed + 1), np.deg2rad(0.1), 1e-4)
    X, s = andreff_scaled(*motions(noisy, scale_translations(cam_T_target, 1.0 / scale)))
    assert_rigid(X)
    d_rot, d_tra = pose_difference(X, tcp_T_cam)
    assert d_rot < np.deg2rad(1.0) and d_tra < 5e-3, (d_rot, d_tra)
    assert abs(s / scale - 1.0) < 0.01, s


# ---------------------------------------------------------------- errors and input handling


@pytest.mark.parametrize("camera_noise", [False, True])
def test_rotations_about_one_axis_raise(camera_noise: bool) -> None:
    rng = np.random.default_rng(7)
    tcp_T_cam, base_T_target, _, _ = make_scene(7)
    R0 = random_rotation(rng)
    base_T_tcp = np.array([se3(R0 @ so3_exp([0.0, 0.0, rng.uniform(-2.5, 2.5)]), rng.uniform(-0.5, 0.5, 3))
                           for _ in range(N_STATIONS)])
    cam_T_target = se3_inv(base_T_tcp @ tcp_T_cam) @ base_T_target
    if camera_noise:
        cam_T_target = perturb(cam_T_target, rng, np.deg2rad(0.1), 1e-4)
    with pytest.raises(ValueError, match="about one axis"):
        andreff_scaled(*motions(base_T_tcp, scale_translations(cam_T_target, 0.5)))


def test_too_few_motions_and_bad_shapes_raise() -> None:
    _, _, base_T_tcp, cam_T_target = make_scene(1)
    A, B = motions(base_T_tcp[:2], cam_T_target[:2])
    with pytest.raises(ValueError, match="at least 2 motions"):
        andreff_scaled(A, B)
    with pytest.raises(ValueError, match="same length"):
        andreff_scaled(*motions(base_T_tcp, cam_T_target[:5]))
    with pytest.raises(ValueError, match="shape"):
        andreff_scaled(A[0], B[0])


def test_non_positive_scale_raises() -> None:
    """Camera translations pointing the wrong way (e.g. a motion taken in the wrong direction) give scale < 0."""
    _, _, base_T_tcp, cam_T_target = make_scene(5)
    A, B = motions(base_T_tcp, cam_T_target)
    B[:, :3, 3] *= -1.0
    with pytest.raises(ValueError, match="non-positive scale"):
        andreff_scaled(A, B)


def test_camera_without_translation_raises() -> None:
    """Camera motions without translation (camera rotating about its centre) leave the scale undetermined."""
    _, _, base_T_tcp, cam_T_target = make_scene(6)
    A, B = motions(base_T_tcp, cam_T_target)
    B[:, :3, 3] = 0.0
    with pytest.raises(ValueError, match="scale"):
        andreff_scaled(A, B)


def test_scale_translations_and_robot_world_inputs() -> None:
    _, _, base_T_tcp, cam_T_target = make_scene(8)
    before = cam_T_target.copy()
    out = scale_translations(cam_T_target, 2.5)
    np.testing.assert_array_equal(cam_T_target, before)  # input untouched
    assert out is not cam_T_target
    np.testing.assert_allclose(out[:, :3, 3], 2.5 * before[:, :3, 3])
    np.testing.assert_array_equal(out[:, :3, :3], before[:, :3, :3])
    np.testing.assert_array_equal(out[:, 3], before[:, 3])
    with pytest.raises(ValueError, match="scale must be > 0"):
        robot_world_scaled(np.eye(4), 0.0, base_T_tcp, se3_inv(cam_T_target))
