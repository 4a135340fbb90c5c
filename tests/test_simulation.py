"""Tests of gtsam_handeye.paper.simulation (the paper's Sec. IV synthetic data). All seeds are fixed."""

from __future__ import annotations

from itertools import product

import numpy as np
import pytest

from gtsam_handeye.geometry.poses import rotation_angles, se3, se3_inv, so3_exp, so3_log_stack
from gtsam_handeye.paper.simulation import (
    DEFAULT_ROLL_RANGE_RAD,
    PAPER_SIGMA_ROT_RAD,
    PAPER_SIGMA_TRA_M,
    SimulatedCalibration,
    camera_looking_at_origin,
    paper_camera_stations,
    perturb_pose,
    random_hand_eye,
    random_perturbation_vector,
    simulate,
    simulate_stations,
    verification_stations,
)

N_SAMPLES = 20000  # relative std of an RMS estimate ~ 1/sqrt(2 N) = 0.5 %: a 3 % margin is ~6 sigma


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def assert_rotations(T: np.ndarray) -> None:
    R = T[..., :3, :3]
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_array_equal(T[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], T[..., 3, :].shape))


def assert_look_at_origin(target_T_cam: np.ndarray) -> None:
    p = target_T_cam[:, :3, 3]
    np.testing.assert_allclose(target_T_cam[:, :3, 2], -p / np.linalg.norm(p, axis=1, keepdims=True), atol=1e-12)


# --- geometry ---------------------------------------------------------------------------------------


def test_paper_stations_grid_and_look_at() -> None:
    T = paper_camera_stations(np.random.default_rng(0))
    assert T.shape == (18, 4, 4)
    assert_rotations(T)
    assert_look_at_origin(T)
    expected = [(x, y, h) for h, x, y in product((0.25, 0.45), (-0.30, 0.0, 0.30), (-0.30, 0.0, 0.30))]
    np.testing.assert_allclose(T[:, :3, 3], expected, atol=0)  # documented order: height, x, y


def test_centre_cameras_look_straight_down() -> None:
    T = paper_camera_stations(np.random.default_rng(1))
    for i in (4, 13):  # x = y = 0 at both heights
        np.testing.assert_allclose(T[i, :3, 2], [0.0, 0.0, -1.0], atol=1e-15)


def test_roll_zero_reference_and_roll_range() -> None:
    np.testing.assert_allclose(
        camera_looking_at_origin(np.array([0.0, 0.0, 0.3]), 0.0)[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-15
    )
    # Rolls of the straight-down cameras are the angle of camera x in the target xy plane.
    rolls = []
    for seed in range(200):
        T = paper_camera_stations(np.random.default_rng(seed))
        rolls += [np.arctan2(T[i, 1, 0], T[i, 0, 0]) for i in (4, 13)]
    lo, hi = DEFAULT_ROLL_RANGE_RAD
    assert lo <= min(rolls) and max(rolls) < hi
    assert min(rolls) < lo + 0.05 and max(rolls) > hi - 0.05  # 400 uniform draws reach both ends


def test_look_at_along_target_x_axis() -> None:
    # Fallback reference axis when the optical axis is (nearly) the target x axis.
    T = camera_looking_at_origin(np.array([0.5, 0.0, 1e-3]), 0.3)
    assert_rotations(T)
    assert_look_at_origin(T[None])


def test_verification_stations_in_working_volume() -> None:
    T = verification_stations(np.random.default_rng(2), 500)
    assert T.shape == (500, 4, 4)
    assert_rotations(T)
    assert_look_at_origin(T)
    p = T[:, :3, 3]
    assert np.all(np.abs(p[:, :2]) <= 0.35)
    assert np.all((p[:, 2] >= 0.20) & (p[:, 2] <= 0.50))


def test_random_hand_eye_norm() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        T = random_hand_eye(rng)
        assert_rotations(T)
        assert np.linalg.norm(T[:3, 3]) == pytest.approx(0.30, abs=1e-15)
    assert np.linalg.norm(random_hand_eye(rng, 0.1)[:3, 3]) == pytest.approx(0.1, abs=1e-15)


# --- simulate() ------------------------------------------------------------------------------------------


def test_noise_free_loop_closes() -> None:
    sim = simulate(4, noise_model=0)
    assert isinstance(sim, SimulatedCalibration)
    assert sim.n == 18 and sim.noise_model == "none" and sim.seed == 4
    assert sim.sigma_rot_rad == 0.0 and sim.sigma_tra_m == 0.0
    np.testing.assert_array_equal(sim.base_T_tcp, sim.base_T_tcp_true)
    lhs = sim.base_T_tcp @ sim.tcp_T_cam
    rhs = sim.base_T_target @ sim.target_T_cam
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)  # pure float round-off (~1e-16 relative)
    np.testing.assert_allclose(sim.cam_T_target @ sim.target_T_cam, np.broadcast_to(np.eye(4), (18, 4, 4)), atol=1e-12)
    assert np.linalg.norm(sim.tcp_T_cam[:3, 3]) == pytest.approx(0.30, abs=1e-15)
    assert np.linalg.norm(sim.base_T_target[:3, 3]) == pytest.approx(0.30, abs=1e-15)
    assert_rotations(sim.base_T_tcp)
    assert_look_at_origin(sim.target_T_cam)


@pytest.mark.parametrize("noise_model", [0, 1, 2])
def test_seeds_reproduce(noise_model: int) -> None:
    a, b = simulate(11, noise_model), simulate(np.random.default_rng(11), noise_model)
    c = simulate(12, noise_model)
    for name in ("tcp_T_cam", "base_T_target", "target_T_cam", "cam_T_target", "base_T_tcp_true", "base_T_tcp"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert not np.array_equal(getattr(a, name), getattr(c, name))
    assert b.seed is None


def test_noisy_readings_metadata_and_truth() -> None:
    sim = simulate(5, noise_model=2)
    assert sim.noise_model == "motion"
    assert sim.sigma_rot_rad == PAPER_SIGMA_ROT_RAD == pytest.approx(np.deg2rad(0.15))
    assert sim.sigma_tra_m == PAPER_SIGMA_TRA_M == pytest.approx(0.35e-3)
    np.testing.assert_allclose(sim.base_T_tcp_true @ sim.tcp_T_cam, sim.base_T_target @ sim.target_T_cam, atol=1e-12)
    assert not np.allclose(sim.base_T_tcp, sim.base_T_tcp_true, atol=1e-6, rtol=0)
    assert_rotations(sim.base_T_tcp)


def test_given_stations_are_used() -> None:
    stations = verification_stations(np.random.default_rng(6), 7)
    sim = simulate(6, noise_model=1, target_T_cam=stations)
    np.testing.assert_array_equal(sim.target_T_cam, stations)
    assert sim.base_T_tcp.shape == (7, 4, 4)


def test_unknown_noise_model() -> None:
    with pytest.raises(ValueError):
        simulate(0, noise_model=3)
    with pytest.raises(ValueError):
        simulate_stations(np.random.default_rng(0), np.eye(4), np.eye(4), np.eye(4)[None], 5)


# --- noise model #1 --------------------------------------------------------------------------------------


def test_perturbation_vector_statistics() -> None:
    rng = np.random.default_rng(7)
    sigma = PAPER_SIGMA_ROT_RAD
    v = np.array([random_perturbation_vector(rng, sigma) for _ in range(N_SAMPLES)])
    norms = np.linalg.norm(v, axis=1)
    assert rms(norms) == pytest.approx(sigma, rel=0.03)  # angle of one Exp factor: RMS sigma_rot
    axes = v / norms[:, None]
    assert np.all(np.abs(axes.mean(axis=0)) < 0.03)  # uniform axis: mean 0 (std per component ~0.004)
    np.testing.assert_allclose(axes.T @ axes / N_SAMPLES, np.eye(3) / 3, atol=0.03)  # isotropic 2nd moment


def test_perturb_pose_structure() -> None:
    # perturb_pose is E_B @ T @ E_T, E = (Exp(w), d), with the documented draw order w_B, d_B, w_T, d_T.
    T = random_hand_eye(np.random.default_rng(8), 0.8)
    noisy = perturb_pose(T, np.random.default_rng(9), 0.01, 0.002)
    rng = np.random.default_rng(9)
    w_b, d_b, w_t, d_t = (random_perturbation_vector(rng, s) for s in (0.01, 0.002, 0.01, 0.002))
    expected = se3(so3_exp(w_b), d_b) @ T @ se3(so3_exp(w_t), d_t)
    np.testing.assert_allclose(noisy, expected, atol=1e-15)


def test_perturb_pose_statistics() -> None:
    rng = np.random.default_rng(10)
    T = random_hand_eye(rng, 0.8)
    noisy = np.array([perturb_pose(T, rng, PAPER_SIGMA_ROT_RAD, PAPER_SIGMA_TRA_M) for _ in range(N_SAMPLES)])
    # The error pose in each frame: left error E_B = noisy @ inv(T) @ inv(E_T) is not observable alone,
    # but the model is symmetric: inv(noisy) has the same statistics around inv(T) (lever 0.8 m each way).
    err_b = noisy @ se3_inv(T)  # base-frame error incl. the tcp-frame rotation swung by the lever arm
    err_t = se3_inv(T) @ noisy  # tcp-frame error incl. the base-frame rotation swung by the lever arm
    for err in (err_b, err_t):
        angles = rotation_angles(err[:, :3, :3])
        # Two independent isotropic rotation errors: E|w|^2 = 2 sigma^2 in either frame.
        assert rms(angles) == pytest.approx(np.sqrt(2) * PAPER_SIGMA_ROT_RAD, rel=0.03)
        mean_w = np.mean(so3_log_stack(err[:, :3, :3]), axis=0)
        assert np.all(np.abs(mean_w) < 0.03 * PAPER_SIGMA_ROT_RAD)  # unbiased (std of the mean ~0.006 sigma)
    # Translation: d (RMS sigma_t) plus the other frame's rotation times the 0.8 m lever arm:
    # E|.|^2 = sigma_t^2 + (0.8 sigma_rot)^2 * (2/3) (rotation about a uniform axis, lever fixed).
    expected = np.sqrt(PAPER_SIGMA_TRA_M**2 + (0.8 * PAPER_SIGMA_ROT_RAD) ** 2 * 2.0 / 3.0)
    for err in (err_b, err_t):
        assert rms(np.linalg.norm(err[:, :3, 3], axis=1)) == pytest.approx(expected, rel=0.03)


def test_perturbation_in_each_frame_has_the_stated_spread() -> None:
    """With sigma_rot = 0 the two translations d_B, d_T add: E|dt|^2 = 2 sigma_t^2 (no lever arm)."""
    rng = np.random.default_rng(12)
    T = random_hand_eye(rng, 0.8)
    noisy = np.array([perturb_pose(T, rng, 0.0, PAPER_SIGMA_TRA_M) for _ in range(N_SAMPLES)])
    assert rms(np.linalg.norm(noisy[:, :3, 3] - T[:3, 3], axis=1)) == pytest.approx(
        np.sqrt(2) * PAPER_SIGMA_TRA_M, rel=0.03)
    np.testing.assert_allclose(noisy[:, :3, :3], np.broadcast_to(T[:3, :3], (N_SAMPLES, 3, 3)), atol=1e-15)


# --- error growth: model #1 stationary, model #2 a random walk ----------------------------------------------


def _station_errors(noise_model: int, n_runs: int = 300) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RMS over runs of the rotation [rad] and translation [m] reading errors, per station, shape (18,),
    and the mean over the runs of each true station's squared distance to the base origin [m^2] (18,)."""
    rot, tra, lever2 = [], [], []
    for seed in range(n_runs):
        sim = simulate(seed, noise_model)
        err = se3_inv(sim.base_T_tcp_true) @ sim.base_T_tcp
        rot.append(rotation_angles(err[:, :3, :3]))
        tra.append(np.linalg.norm(sim.base_T_tcp[:, :3, 3] - sim.base_T_tcp_true[:, :3, 3], axis=1))
        lever2.append(np.sum(sim.base_T_tcp_true[:, :3, 3] ** 2, axis=1))
    return (np.sqrt(np.mean(np.square(rot), axis=0)), np.sqrt(np.mean(np.square(tra), axis=0)),
            np.mean(lever2, axis=0))


def test_noise_model_1_does_not_grow() -> None:
    rot, tra, lever2 = _station_errors(1)
    # Every station: RMS sqrt(2) sigma_rot and sigma_tra; 300 runs give ~4 % std per station estimate
    # (seeds 0-299: worst deviation 8 %, margin 15 %).
    np.testing.assert_allclose(rot, np.sqrt(2) * PAPER_SIGMA_ROT_RAD, rtol=0.15)
    # Translation: d_B + R d_T (2 sigma_tra^2) plus the base-frame rotation swung by the station's lever arm
    # |t_i| (2/3 sigma_rot^2 |t_i|^2): the level follows each station's distance to the base origin and
    # nothing else (15 % per station, as for the rotation). The true stations do not depend on the noise.
    expected = np.sqrt(2 * PAPER_SIGMA_TRA_M**2 + 2.0 / 3.0 * PAPER_SIGMA_ROT_RAD**2 * lever2)
    np.testing.assert_allclose(tra, expected, rtol=0.15)


def test_noise_model_2_grows() -> None:
    rot, tra, _ = _station_errors(2)
    # Rotation: 2 factors at station 0, 2 + 2*17 at station 17 -> ratio ~ sqrt(18) = 4.2 (seeds 0-299:
    # 4.3); require > 3.
    assert rot[-1] > 3.0 * rot[0]
    # Translation: sqrt(18) * sigma_tra plus lever-arm terms of the accumulated rotation error (observed
    # ratio ~24); require > 3.
    assert tra[-1] > 3.0 * tra[0]
    assert rot[0] == pytest.approx(np.sqrt(2) * PAPER_SIGMA_ROT_RAD, rel=0.15)  # start: one model-#1 error
    # Growth along the station order: second half clearly above the first half.
    assert rot[9:].mean() > 1.5 * rot[:9].mean() and tra[9:].mean() > 1.5 * tra[:9].mean()
