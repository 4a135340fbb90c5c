"""Tests of the closed-form AX=XB and AX=ZB initialisers on synthetic eye-in-hand data."""

from __future__ import annotations

import numpy as np
import pytest

from gtsam_handeye.geometry.poses import (
    pose_difference,
    random_rotation,
    random_unit_vector,
    se3,
    se3_inv,
    so3_exp,
)
from gtsam_handeye.start.initialization import AXXB_METHODS, AXZB_METHODS

N_STATIONS = 10


def make_truth(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random tcp_T_cam and base_T_target, each with |t| = 0.3 m (as in the paper's simulation)."""
    tcp_T_cam = se3(random_rotation(rng), 0.3 * random_unit_vector(rng))
    base_T_target = se3(random_rotation(rng), 0.3 * random_unit_vector(rng))
    return tcp_T_cam, base_T_target


def make_stations(rng: np.random.Generator, n: int = N_STATIONS) -> np.ndarray:
    """Robot readings base_T_tcp (n, 4, 4): Haar-random rotations (large angles), |t| <= ~0.9 m."""
    return np.array([se3(random_rotation(rng), rng.uniform(-0.5, 0.5, 3)) for _ in range(n)])


def camera_poses(base_T_tcp: np.ndarray, tcp_T_cam: np.ndarray, base_T_target: np.ndarray) -> np.ndarray:
    """Exact target_T_cam[i] = base_T_target^-1 @ base_T_tcp[i] @ tcp_T_cam."""
    return se3_inv(base_T_target) @ base_T_tcp @ tcp_T_cam


def motions(base_T_tcp: np.ndarray, target_T_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive motions (j = i + 1): tcp_i_T_tcp_j = base_T_tcp[i]^-1 base_T_tcp[j] and
    cam_i_T_cam_j = cam_T_target[i] cam_T_target[j]^-1, with cam_T_target = target_T_cam^-1."""
    cam_T_target = se3_inv(target_T_cam)
    tcp_motions = se3_inv(base_T_tcp[:-1]) @ base_T_tcp[1:]
    cam_motions = cam_T_target[:-1] @ se3_inv(cam_T_target[1:])
    return tcp_motions, cam_motions


def perturb(base_T_tcp: np.ndarray, rng: np.random.Generator, sigma_rot: float, sigma_tra: float) -> np.ndarray:
    """base_T_tcp[i] @ noise: angle ~ N(0, sigma_rot) [rad], length ~ N(0, sigma_tra) [m], uniform directions."""
    noise = [
        se3(
            so3_exp(rng.normal(0.0, sigma_rot) * random_unit_vector(rng)),
            rng.normal(0.0, sigma_tra) * random_unit_vector(rng),
        )
        for _ in base_T_tcp
    ]
    return base_T_tcp @ np.array(noise)


def one_axis_stations(rng: np.random.Generator, n: int = N_STATIONS) -> np.ndarray:
    """Stations base_R_tcp[i] = R0 Rz(theta_i): every relative rotation is about the same axis."""
    R0 = random_rotation(rng)
    rotations = [R0 @ so3_exp([0.0, 0.0, rng.uniform(-2.5, 2.5)]) for _ in range(n)]
    return np.array([se3(R, rng.uniform(-0.5, 0.5, 3)) for R in rotations])


def assert_rigid(T: np.ndarray) -> None:
    assert T.shape == (4, 4)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(R) - 1.0) < 1e-12
    np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


def assert_close(estimate: np.ndarray, truth: np.ndarray, rot_tol: float, tra_tol: float) -> None:
    """Rotation angle error [rad] and translation error [m] below the given tolerances."""
    assert_rigid(estimate)
    d_rot, d_tra = pose_difference(estimate, truth)
    assert d_rot < rot_tol and d_tra < tra_tol, (d_rot, d_tra)


@pytest.fixture(params=[1000, 1001, 1002])
def seed(request: pytest.FixtureRequest) -> int:
    return request.param


@pytest.fixture
def scene(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(tcp_T_cam, base_T_target, base_T_tcp, target_T_cam), exact, for a few fixed seeds."""
    rng = np.random.default_rng(seed)
    tcp_T_cam, base_T_target = make_truth(rng)
    base_T_tcp = make_stations(rng)
    return tcp_T_cam, base_T_target, base_T_tcp, camera_poses(base_T_tcp, tcp_T_cam, base_T_target)


def test_synthetic_data_satisfies_both_equations(scene) -> None:
    tcp_T_cam, base_T_target, base_T_tcp, target_T_cam = scene
    np.testing.assert_allclose(base_T_tcp @ tcp_T_cam, base_T_target @ target_T_cam, atol=1e-12)
    A, B = motions(base_T_tcp, target_T_cam)
    np.testing.assert_allclose(A @ tcp_T_cam, tcp_T_cam @ B, atol=1e-12)


# ---------------------------------------------------------------- noise-free: exact recovery


@pytest.mark.parametrize("name", sorted(AXXB_METHODS))
@pytest.mark.parametrize("n_stations", [N_STATIONS, 3])  # 3 stations = 2 motions, the minimum
def test_axxb_exact(scene, name: str, n_stations: int) -> None:
    tcp_T_cam, _, base_T_tcp, target_T_cam = scene
    A, B = motions(base_T_tcp[:n_stations], target_T_cam[:n_stations])
    assert_close(AXXB_METHODS[name](A, B), tcp_T_cam, 1e-9, 1e-9)


@pytest.mark.parametrize("name", sorted(AXZB_METHODS))
@pytest.mark.parametrize("n_stations", [N_STATIONS, 3])  # 3 stations is the minimum
def test_axzb_exact(scene, name: str, n_stations: int) -> None:
    tcp_T_cam, base_T_target, base_T_tcp, target_T_cam = scene
    X, Z = AXZB_METHODS[name](base_T_tcp[:n_stations], target_T_cam[:n_stations])
    assert_close(X, tcp_T_cam, 1e-9, 1e-9)
    assert_close(Z, base_T_target, 1e-9, 1e-9)


# ---------------------------------------------------------------- small noise: bounded error
#
# Noise on base_T_tcp: 0.1 deg (1.7 mrad) rotation and 0.1 mm translation per station. The rotation
# error of a closed-form estimate is then of the order of the per-station noise (it averages over
# 10 stations, and an AX=XB motion carries the noise of two stations), ~0.1 deg, so 1 deg is a 10x
# margin. Translations pick up rotation noise times the lever arms (station |t| <= 0.9 m, |t_X| =
# |t_Z| = 0.3 m): ~1.7 mrad * 1 m ~ 2 mm in the worst single station, less after averaging, so 5 mm.
# Observed over 300 seeds (1000-1299, all methods): at most 0.13 deg and 0.9 mm, so the bounds
# leave margins of about 8x and 5x; they only catch real failures (e.g. a quaternion sign error).

ROT_TOL = np.deg2rad(1.0)
TRA_TOL = 5e-3


@pytest.fixture
def noisy_scene(seed: int, scene) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The scene with noisy robot readings base_T_tcp (the camera poses stay exact)."""
    tcp_T_cam, base_T_target, base_T_tcp, target_T_cam = scene
    rng = np.random.default_rng(seed + 1)
    return tcp_T_cam, base_T_target, perturb(base_T_tcp, rng, np.deg2rad(0.1), 1e-4), target_T_cam


@pytest.mark.parametrize("name", sorted(AXXB_METHODS))
def test_axxb_noisy(noisy_scene, name: str) -> None:
    tcp_T_cam, _, base_T_tcp, target_T_cam = noisy_scene
    assert_close(AXXB_METHODS[name](*motions(base_T_tcp, target_T_cam)), tcp_T_cam, ROT_TOL, TRA_TOL)


@pytest.mark.parametrize("name", sorted(AXZB_METHODS))
def test_axzb_noisy(noisy_scene, name: str) -> None:
    tcp_T_cam, base_T_target, base_T_tcp, target_T_cam = noisy_scene
    X, Z = AXZB_METHODS[name](base_T_tcp, target_T_cam)
    assert_close(X, tcp_T_cam, ROT_TOL, TRA_TOL)
    assert_close(Z, base_T_target, ROT_TOL, TRA_TOL)


@pytest.mark.parametrize("name", sorted(AXZB_METHODS))
@pytest.mark.parametrize("seed", [0, 1])
def test_axzb_fast_is_the_same_estimate(noisy_scene, name: str, seed: int) -> None:
    """``fast=True`` (normal equations, matrix products) gives the published computation's estimate to rounding."""
    _, _, base_T_tcp, target_T_cam = noisy_scene
    for exact, fast in zip(AXZB_METHODS[name](base_T_tcp, target_T_cam),
                           AXZB_METHODS[name](base_T_tcp, target_T_cam, fast=True)):
        np.testing.assert_allclose(fast, exact, rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", sorted(AXZB_METHODS))
def test_axzb_fast_refuses_one_axis_as_the_exact(name: str) -> None:
    """The fast form's rank tests refuse rotations about one axis like the SVD's."""
    rng = np.random.default_rng(3)
    tcp_T_cam, base_T_target = make_truth(rng)
    base_T_tcp = np.array([se3(so3_exp(a * np.array([0.0, 0.0, 1.0])), rng.normal(size=3))
                           for a in np.linspace(0.1, 2.0, 6)])
    target_T_cam = camera_poses(base_T_tcp, tcp_T_cam, base_T_target)
    for fast in (False, True):
        with pytest.raises(ValueError, match="degenerate|rank deficient"):
            AXZB_METHODS[name](base_T_tcp, target_T_cam, fast=fast)


def test_motion_near_180_deg_with_sign_flip() -> None:
    """A motion at 179.99 deg pushed to 180.01 deg by a 0.02 deg error on one robot reading.

    Its canonical (w >= 0) quaternion then flips sign relative to the exact camera motion, and so
    does its rotation vector; quaternion-based AX=XB methods must not take that sign at face value.
    """
    rng = np.random.default_rng(42)
    tcp_T_cam, base_T_target = make_truth(rng)
    base_T_tcp = make_stations(rng)
    axis = random_unit_vector(rng)
    base_T_tcp[1] = base_T_tcp[0] @ se3(so3_exp((np.pi - np.deg2rad(0.01)) * axis), [0.1, 0.0, 0.0])
    target_T_cam = camera_poses(base_T_tcp, tcp_T_cam, base_T_target)
    base_T_tcp[1] = base_T_tcp[1] @ se3(so3_exp(np.deg2rad(0.02) * axis), np.zeros(3))
    A, B = motions(base_T_tcp, target_T_cam)
    for f in AXXB_METHODS.values():
        assert_close(f(A, B), tcp_T_cam, ROT_TOL, TRA_TOL)
    for g in AXZB_METHODS.values():
        X, Z = g(base_T_tcp, target_T_cam)
        assert_close(X, tcp_T_cam, ROT_TOL, TRA_TOL)
        assert_close(Z, base_T_target, ROT_TOL, TRA_TOL)


# ---------------------------------------------------------------- errors and input handling


@pytest.mark.parametrize("camera_noise", [False, True])
def test_one_axis_rotations_raise(camera_noise: bool) -> None:
    """Exact one-axis robot readings (e.g. a SCARA); with camera noise only noise separates the axes."""
    rng = np.random.default_rng(7)
    tcp_T_cam, base_T_target = make_truth(rng)
    base_T_tcp = one_axis_stations(rng)
    target_T_cam = camera_poses(base_T_tcp, tcp_T_cam, base_T_target)
    if camera_noise:
        target_T_cam = perturb(target_T_cam, rng, np.deg2rad(0.1), 1e-4)
    A, B = motions(base_T_tcp, target_T_cam)
    for f in AXXB_METHODS.values():
        with pytest.raises(ValueError, match="about one axis"):
            f(A, B)
    for g in AXZB_METHODS.values():
        with pytest.raises(ValueError, match="about one axis"):
            g(base_T_tcp, target_T_cam)


def test_too_little_data_and_bad_shapes_raise(scene) -> None:
    _, _, base_T_tcp, target_T_cam = scene
    A, B = motions(base_T_tcp, target_T_cam)
    for f in AXXB_METHODS.values():
        with pytest.raises(ValueError, match="at least 2 motions"):
            f(A[:1], B[:1])
        with pytest.raises(ValueError, match="same length"):
            f(A, B[:-1])
        with pytest.raises(ValueError, match=r"shape \(N, 4, 4\)"):
            f(A[:, :3, :3], B[:, :3, :3])
    for g in AXZB_METHODS.values():
        with pytest.raises(ValueError, match="at least 3 stations"):
            g(base_T_tcp[:2], target_T_cam[:2])
        with pytest.raises(ValueError, match=r"shape \(N, 4, 4\)"):
            g(base_T_tcp[0], target_T_cam[0])


def test_inputs_not_modified(noisy_scene) -> None:
    _, _, base_T_tcp, target_T_cam = noisy_scene
    A, B = motions(base_T_tcp, target_T_cam)
    arrays = [base_T_tcp, target_T_cam, A, B]
    copies = [a.copy() for a in arrays]
    for a in arrays:
        a.flags.writeable = False  # any in-place write would raise
    results = [f(A, B) for f in AXXB_METHODS.values()]
    results += [T for g in AXZB_METHODS.values() for T in g(base_T_tcp, target_T_cam)]
    for a, c in zip(arrays, copies):
        np.testing.assert_array_equal(a, c)
    for T in results:  # new, writable arrays that share no memory with the inputs
        assert T.flags.writeable and not any(np.shares_memory(T, a) for a in arrays)
