"""Tests of gtsam_handeye.paper.noise_cases: the noise models, the residual covariance, the CRB and its oracle.

Frames: ``a_T_b`` is the pose of b in a (metres, radians); tangents ``[omega; v]``, right perturbation. All
random tests use fixed seeds, so they are deterministic; each states its margin and why it is enough.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from scipy import optimize, stats

from gtsam_handeye.geometry.poses import pose_difference, random_rotation, random_unit_vector, se3, se3_inv
from gtsam_handeye.paper import crb as cramer_rao
from gtsam_handeye.paper import geometries as geo
from gtsam_handeye.paper import noise_cases as nc


def _random_spd(rng: np.random.Generator, rot_std: float, tra_std: float) -> np.ndarray:
    """A random, fully correlated (6, 6) covariance with per-axis stds around rot_std [rad] and tra_std [m]."""
    S = np.diag([rot_std] * 3 + [tra_std] * 3)
    A = np.eye(6) + 0.5 * rng.normal(size=(6, 6))
    return S @ A @ A.T @ S / 2.0


def _adjoint(T: np.ndarray) -> np.ndarray:
    return np.asarray(gtsam.Pose3(T).AdjointMap())


def _truth(setup: str, seed: int) -> geo.Truth:
    rng = np.random.default_rng(seed)
    return geo.paper_geometry(rng) if setup == "eye_in_hand" else geo.paper_geometry_eye_to_hand(rng)


# ------------------------------------------------------------------------------------------------
# The cases


def test_case_magnitudes() -> None:
    std = {name: (np.sqrt(np.diag(c.cov_base)), np.sqrt(np.diag(c.cov_tcp))) for name, c in nc.CASES.items()}
    robot = np.array([np.deg2rad(0.1)] * 3 + [0.2e-3] * 3)
    np.testing.assert_allclose(std["robot_isotropic"][0], robot)
    np.testing.assert_allclose(std["robot_isotropic"][1], robot)
    np.testing.assert_allclose(std["robot_anisotropic"][1], robot * [1, 1, 4, 1, 1, 4])
    np.testing.assert_allclose(std["camera_dominant"][0], robot / 10)
    cam = np.sqrt(np.diag(np.asarray(nc.CASES["robot_camera"].cov_cam)))
    np.testing.assert_allclose(cam, [np.deg2rad(0.05)] * 3 + [0.2e-3, 0.2e-3, 0.8e-3])
    assert not np.any(nc.CASES["robot_isotropic"].camera_covariances(np.tile(np.eye(4), (2, 1, 1))))
    assert tuple(nc.CASES)[:4] == nc.GAUSSIAN_CASES
    assert all(nc.CASES[name].distribution == "gaussian" for name in nc.GAUSSIAN_CASES)


def test_camera_covariance_forms() -> None:
    C = np.array([se3(np.eye(3), np.array([0.0, 0.0, d])) for d in (0.2, 0.4, 0.8)])
    base = np.diag([1.0, 2, 3, 4, 5, 6])
    scaled = nc.CASES["robot_isotropic"].__class__("s", "", base, base, nc.DistanceScaledCovariance(base, 0.4))
    np.testing.assert_allclose(scaled.camera_covariances(C), [base / 4, base, 4 * base])
    stack = np.array([base, 2 * base, 3 * base])
    per_station = nc.NoiseCase("p", "", base, base, stack)
    np.testing.assert_array_equal(per_station.camera_covariances(C), stack)
    with pytest.raises(ValueError, match="cov_cam"):
        per_station.camera_covariances(C[:2])


# ------------------------------------------------------------------------------------------------
# Noise samples


def test_student_t_has_the_stated_covariance_and_tails() -> None:
    """nu = 3 (the benchmark's): the covariance follows from the direction and the radius, checked separately.

    With nu = 3 the fourth moment is infinite and a sample covariance converges slowly (a few huge mixing
    weights dominate every element), so the covariance is checked through its two independent factors in
    whitened coordinates ``u = L^-1 e``: the directions ``u / |u|`` are uniform (second moment I / 6 within
    0.01, bounded samples, Monte-Carlo std ~0.001) and the radius follows ``|u|^2 nu / ((nu - 2) 6) ~
    F(6, nu)`` (Kolmogorov-Smirnov), whose mean gives ``E|u|^2 = 6``; together ``Cov(u) = I``. The raw
    sample covariance's scale is also within 10 % (4e5 samples). At nu = 10 (finite fourth moment) the
    whitened sample covariance is within 0.03 of I (Monte-Carlo std ~0.004).
    """
    rng = np.random.default_rng(7)
    cov = _random_spd(rng, 1e-3, 2e-3)
    L = np.linalg.cholesky(cov)
    n, nu = 400_000, 3.0
    white = np.linalg.solve(L, nc.sample_noise(rng, np.broadcast_to(cov, (n, 6, 6)), "student_t", nu).T).T
    radius2 = np.sum(white**2, axis=1)
    directions = white / np.sqrt(radius2)[:, None]
    assert np.abs(directions.T @ directions / n - np.eye(6) / 6).max() < 0.01
    assert stats.kstest(radius2[:20_000] * nu / ((nu - 2) * 6), stats.f(6, nu).cdf).pvalue > 1e-3
    assert abs(np.trace(white.T @ white / n) / 6 - 1) < 0.10
    # not a Gaussian: the same test rejects chi^2_6, which a Gaussian draw passes
    assert stats.kstest(radius2[:20_000], stats.chi2(6).cdf).pvalue < 1e-6
    gauss = np.linalg.solve(L, nc.sample_noise(rng, np.broadcast_to(cov, (20_000, 6, 6))).T).T
    assert stats.kstest(np.sum(gauss**2, axis=1), stats.chi2(6).cdf).pvalue > 1e-3
    white10 = np.linalg.solve(L, nc.sample_noise(rng, np.broadcast_to(cov, (n, 6, 6)), "student_t", 10.0).T).T
    assert np.abs(white10.T @ white10 / n - np.eye(6)).max() < 0.03


def test_zero_covariance_gives_zero_noise() -> None:
    e = nc.sample_noise(np.random.default_rng(0), np.zeros((5, 6, 6)), "student_t")
    assert not np.any(e)
    with pytest.raises(ValueError, match="nu"):
        nc.heavy_tailed(nc.CASES["robot_camera"], nu=2.0)
    t = nc.heavy_tailed(nc.CASES["robot_camera"])
    assert (t.distribution, t.nu, t.name) == ("student_t", 3.0, "robot_camera_t3")
    assert t.cov_base is nc.CASES["robot_camera"].cov_base


# ------------------------------------------------------------------------------------------------
# Outliers


@pytest.mark.parametrize("seed", range(5))
def test_planar_flip_keeps_the_position_and_mirrors_the_normal(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam_T_target = se3(random_rotation(rng), rng.normal(size=3) * 0.2 + np.array([0, 0, 0.5]))
    flipped = nc.planar_flip(cam_T_target)
    R, t, R2 = cam_T_target[:3, :3], cam_T_target[:3, 3], flipped[:3, :3]
    u = t / np.linalg.norm(t)
    np.testing.assert_array_equal(flipped[:3, 3], t)  # same position
    np.testing.assert_allclose(R2.T @ R2, np.eye(3), atol=1e-12)
    assert np.linalg.det(R2) == pytest.approx(1.0)
    n = R[:, 2]
    np.testing.assert_allclose(R2[:, 2], 2 * (u @ n) * u - n, atol=1e-12)  # normal mirrored about the line of sight
    # the in-plane axes are reflected about the plane normal to u, so the board projects orthographically
    # along u exactly as before
    P = np.eye(3) - np.outer(u, u)
    board = np.array([[x, y, 0.0] for x in (-0.1, 0.1) for y in (-0.1, 0.1)])
    np.testing.assert_allclose((board @ R2.T) @ P, (board @ R.T) @ P, atol=1e-12)
    # the flip is a rotation by twice the tilt (angle between the line of sight and the normal's line)
    tilt = np.arccos(abs(u @ n))
    assert pose_difference(flipped, cam_T_target)[0] == pytest.approx(2 * tilt, abs=1e-9)
    np.testing.assert_allclose(nc.planar_flip(flipped), cam_T_target, atol=1e-12)  # an involution


def test_flips_of_stations_aimed_at_the_target_origin_are_one_consistent_wrong_solution() -> None:
    """Paper geometry: the flip is ``Rz(pi) target_T_cam Rz(pi)``, so flipped stations agree with ``X Rz, Z Rz``."""
    truth = _truth("eye_in_hand", 8)
    Rz = se3(np.diag([-1.0, -1.0, 1.0]), np.zeros(3))
    flipped = np.array([nc.planar_flip(C) for C in truth.cam_T_target])
    np.testing.assert_allclose(se3_inv(flipped), Rz @ se3_inv(truth.cam_T_target) @ Rz, atol=1e-12)
    r = cramer_rao.loop_residuals(truth.tcp_T_mounted @ Rz, truth.base_T_fixed @ Rz, truth.base_T_tcp, flipped)
    assert np.abs(r).max() < 1e-12
    cap = geo.cap_geometry(np.random.default_rng(8))  # aim points off the origin break it
    cap_flipped = np.array([nc.planar_flip(C) for C in cap.cam_T_target])
    assert np.abs(se3_inv(cap_flipped) - Rz @ se3_inv(cap.cam_T_target) @ Rz).max() > 1e-3


def test_planar_flip_of_a_fronto_parallel_view_is_the_identity() -> None:
    cam_T_target = se3(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.4]))  # normal facing the camera
    np.testing.assert_allclose(nc.planar_flip(cam_T_target), cam_T_target, atol=1e-15)


def test_gross_camera_error_has_the_stated_magnitudes() -> None:
    rng = np.random.default_rng(3)
    cam_T_target = se3(random_rotation(rng), np.array([0.05, -0.02, 0.5]))
    errors = np.array([pose_difference(nc.gross_camera_error(cam_T_target, rng), cam_T_target) for _ in range(500)])
    assert np.deg2rad(10) - 1e-12 <= errors[:, 0].min() and errors[:, 0].max() <= np.deg2rad(90) + 1e-12
    assert errors[:, 1].min() >= 0.020 - 1e-12 and errors[:, 1].max() <= 0.200 + 1e-12
    assert errors[:, 0].max() - errors[:, 0].min() > np.deg2rad(70)  # spread over the range


@pytest.mark.parametrize("kind", nc.OUTLIER_KINDS)
def test_outliers_replace_only_the_chosen_camera_readings(kind: str) -> None:
    truth = _truth("eye_in_hand", 0)
    case = nc.CASES["robot_camera"]
    clean = nc.simulate_measurements(truth, case, np.random.default_rng(1))
    sets = []
    for fraction in (0.2, 0.4):
        d = nc.simulate_measurements(truth, case, np.random.default_rng(1), fraction, kind)
        assert d.outliers.sum() == round(fraction * truth.n) and d.outlier_kind == kind
        np.testing.assert_array_equal(d.base_T_tcp, clean.base_T_tcp)  # same noise draws
        np.testing.assert_array_equal(d.cam_T_target[~d.outliers], clean.cam_T_target[~d.outliers])
        if kind == "flip":
            flipped = np.array([nc.planar_flip(T) for T in clean.cam_T_target[d.outliers]])
            np.testing.assert_allclose(d.cam_T_target[d.outliers], flipped)
        sets.append(d.outliers)
    assert np.all(sets[1][sets[0]])  # a smaller fraction's outliers are among a larger one's
    with pytest.raises(ValueError, match="outlier_kind"):
        nc.simulate_measurements(truth, case, np.random.default_rng(1), 0.1)


# ------------------------------------------------------------------------------------------------
# Residual covariance


@pytest.mark.parametrize("setup", geo.SETUPS)
def test_noise_jacobians_agree_with_the_first_order_algebra(setup: str) -> None:
    """Numerical ``d r / d e`` against ``D_T = I``, ``D_B = Ad(inv(A))`` and ``D_C = Ad(X)`` / ``-Ad(X inv(C))``."""
    truth = _truth(setup, 2)
    D_B, D_T, D_C = cramer_rao.residual_noise_jacobians(truth)
    np.testing.assert_allclose(D_T, np.broadcast_to(np.eye(6), D_T.shape), atol=1e-8)
    np.testing.assert_allclose(D_B, [_adjoint(se3_inv(A)) for A in truth.base_T_tcp], atol=1e-8)
    X = truth.tcp_T_mounted
    expected_C = ([_adjoint(X)] * truth.n if setup == "eye_in_hand"
                  else [-_adjoint(X @ se3_inv(C)) for C in truth.cam_T_target])
    np.testing.assert_allclose(D_C, expected_C, atol=1e-8)


@pytest.mark.parametrize("setup", geo.SETUPS)
def test_residual_covariance_matches_monte_carlo(setup: str) -> None:
    """4000 simulated residuals per station: whitened sample covariance within 0.1 of the identity.

    Every source has a random, fully correlated covariance, and the camera one is distance-scaled (a
    callable). The whitened sample covariance of 4000 samples has element standard deviations of about
    0.016 (off-diagonal) to 0.022 (diagonal); 0.1 is more than 4 of them, and the second-order bias of the
    first-order covariance is ~1e-3 relative at these noise levels.
    """
    rng = np.random.default_rng(11)
    base = _truth(setup, 4)
    case = nc.NoiseCase("mc", "", _random_spd(rng, 2e-3, 1e-3), _random_spd(rng, 2e-3, 1e-3),
                        nc.DistanceScaledCovariance(_random_spd(rng, 1e-3, 1e-3)))
    stations, samples = 3, 4000
    tiled = geo.truth_from_stations("mc", setup, base.tcp_T_mounted, base.base_T_fixed,
                                   np.tile(base.cam_T_target[:stations], (samples, 1, 1)))
    data = nc.simulate_measurements(tiled, case, rng)
    r = cramer_rao.loop_residuals(tiled.tcp_T_mounted, tiled.base_T_fixed, data.base_T_tcp, data.cam_T_target, setup)
    small = geo.truth_from_stations("mc", setup, base.tcp_T_mounted, base.base_T_fixed, base.cam_T_target[:stations])
    predicted = cramer_rao.residual_covariances(small, case)
    for i in range(stations):
        ri = r[i::stations]
        S = ri.T @ ri / samples
        L = np.linalg.cholesky(predicted[i])
        W = np.linalg.solve(L, np.linalg.solve(L, S).T)
        assert np.abs(W - np.eye(6)).max() < 0.1, (i, np.abs(W - np.eye(6)).max())


# ------------------------------------------------------------------------------------------------
# The CRB and the oracle


def test_crb_scales_with_the_noise() -> None:
    truth = _truth("eye_in_hand", 5)
    case = nc.CASES["robot_camera"]
    crb = cramer_rao.crb_of_case(truth, case)
    half = nc.NoiseCase("half", "", case.cov_base / 4, case.cov_tcp / 4, np.asarray(case.cov_cam) / 4)
    crb_half = cramer_rao.crb_of_case(truth, half)
    assert crb_half.rot_rms_rad == pytest.approx(crb.rot_rms_rad / 2, rel=1e-6)
    assert crb_half.tra_rms_m == pytest.approx(crb.tra_rms_m / 2, rel=1e-6)
    np.testing.assert_allclose(crb.covariance @ crb.information, np.eye(12), atol=1e-6)
    assert crb.hand_eye_covariance.shape == crb.robot_world_covariance.shape == (6, 6)


def test_oracle_is_the_minimum_scipy_finds() -> None:
    """The oracle's Levenberg-Marquardt against scipy's least_squares on the same whitened residuals."""
    truth = _truth("eye_in_hand", 6)
    case = nc.CASES["robot_anisotropic"]
    data = nc.simulate_measurements(truth, case, np.random.default_rng(6))
    covs = cramer_rao.residual_covariances(truth, case)
    oracle = cramer_rao.oracle_ml(data.base_T_tcp, data.cam_T_target, covs)
    assert oracle.converged
    L = np.linalg.cholesky(covs)

    def whitened(d: np.ndarray) -> np.ndarray:
        r = cramer_rao.loop_residuals(truth.tcp_T_mounted @ geo.se3_exp(d[:6]), truth.base_T_fixed @ geo.se3_exp(d[6:]),
                                      data.base_T_tcp, data.cam_T_target)
        return np.linalg.solve(L, r[..., None]).reshape(-1)

    sol = optimize.least_squares(whitened, np.zeros(12), x_scale=1e-3, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    X = truth.tcp_T_mounted @ geo.se3_exp(sol.x[:6])
    assert oracle.cost <= 2 * sol.cost * (1 + 1e-9)
    rot, tra = pose_difference(oracle.tcp_T_mounted, X)
    assert rot < 1e-8 and tra < 1e-9


@pytest.mark.parametrize(("geometry", "case"), [("paper", "robot_camera"), ("cap", "robot_anisotropic")])
def test_oracle_error_is_the_crb(geometry: str, case: str) -> None:
    """The ML estimate with the true covariances has the CRB's RMS errors: ratios in [0.8, 1.2] (40 trials).

    Trial k draws a new geometry and noise from ``default_rng([2024, k])``, runs the oracle from Shah's
    closed form, and compares ``RMS(error) / sqrt(mean(CRB trace))`` for the hand-eye rotation angle and
    translation. The Monte-Carlo standard deviation of each ratio is 6.5-8 % at 40 trials (3.5-4 % at 150,
    4-5 % at 100, bootstrap), so the margin of 20 % is 2.5-3 of them. The 12-dimensional NEES of (X, Z)
    with the CRB's information has a mean within 20 % of 12 (its Monte-Carlo standard deviation is 6-7 %
    at 40 trials). These seeds give 0.94 / 1.09 / NEES 1.01 (paper) and 1.06 / 0.88 / 0.89 (cap). The
    same check on 150 and 100 trials, margins 10 %: ``benchmarks/bench_statistics.py`` (0.99 / 1.02 and
    1.00 / 0.97).
    """
    sq = np.zeros(4)
    nees = []
    for k in range(40):
        rng = np.random.default_rng([2024, k])
        truth = geo.GEOMETRIES[geometry](rng)
        covs = cramer_rao.residual_covariances(truth, nc.CASES[case])
        crb = cramer_rao.cramer_rao_bound(truth, covs)
        data = nc.simulate_measurements(truth, nc.CASES[case], rng)
        oracle = cramer_rao.oracle_ml(data.base_T_tcp, data.cam_T_target, covs)
        rot, tra = pose_difference(oracle.tcp_T_mounted, truth.tcp_T_mounted)
        sq += [rot**2, tra**2, crb.rot_rms_rad**2, crb.tra_rms_m**2]
        xi = np.concatenate([cramer_rao.tangent_error(oracle.tcp_T_mounted, truth.tcp_T_mounted),
                             cramer_rao.tangent_error(oracle.base_T_fixed, truth.base_T_fixed)])
        nees.append(xi @ crb.information @ xi)
    ratio_rot, ratio_tra = np.sqrt(sq[0] / sq[2]), np.sqrt(sq[1] / sq[3])
    assert 0.8 <= ratio_rot <= 1.2, ratio_rot
    assert 0.8 <= ratio_tra <= 1.2, ratio_tra
    assert abs(np.mean(nees) / 12 - 1) < 0.2, np.mean(nees)


def test_oracle_eye_to_hand_is_consistent_with_the_crb() -> None:
    """Eye-to-hand: the oracle's 12-dim NEES against the CRB averages 12 within 25 % (20 trials, MC std 10 %).

    These seeds give 1.07; on 60 trials, margin 15 % (MC std 6 %): ``benchmarks/bench_statistics.py`` (1.01).
    """
    nees = []
    for k in range(20):
        rng = np.random.default_rng([77, k])
        truth = geo.paper_geometry_eye_to_hand(rng)
        covs = cramer_rao.residual_covariances(truth, nc.CASES["robot_camera"])
        crb = cramer_rao.cramer_rao_bound(truth, covs)
        data = nc.simulate_measurements(truth, nc.CASES["robot_camera"], rng)
        oracle = cramer_rao.oracle_ml(data.base_T_tcp, data.cam_T_target, covs, setup="eye_to_hand")
        xi = np.concatenate([cramer_rao.tangent_error(oracle.tcp_T_mounted, truth.tcp_T_mounted),
                             cramer_rao.tangent_error(oracle.base_T_fixed, truth.base_T_fixed)])
        nees.append(xi @ crb.information @ xi)
    assert abs(np.mean(nees) / 12 - 1) < 0.25, np.mean(nees)


def test_log_is_gtsams() -> None:
    """The vectorised SE(3) log equals ``gtsam.Pose3.Logmap`` from 1e-9 rad to pi (and back through Exp)."""
    rng = np.random.default_rng(10)
    angles = np.concatenate([[0.0, 1e-9, 1e-6, 1e-4 * (1 - 1e-9), 1e-4 * (1 + 1e-9), 1e-2, 1.0, 3.0, np.pi - 1e-2,
                              np.pi - 1e-3, np.pi], rng.uniform(0, np.pi, 200)])
    xi = np.array([np.concatenate([a * random_unit_vector(rng), rng.normal(size=3)]) for a in angles])
    T = geo.se3_exp_stack(xi)
    expected = np.array([gtsam.Pose3.Logmap(gtsam.Pose3(t)) for t in T])
    got = cramer_rao.se3_log_stack(T)
    np.testing.assert_allclose(got, expected, atol=1e-9)
    ok = angles < np.pi - 1e-6  # at pi the sign of the axis is arbitrary
    np.testing.assert_allclose(got[ok], xi[ok], atol=1e-9)
    np.testing.assert_allclose(geo.se3_exp_stack(got), T, atol=1e-12)


def test_nees_and_tangent_error_conventions() -> None:
    rng = np.random.default_rng(9)
    truth = se3(random_rotation(rng), rng.normal(size=3))
    xi = np.array([1e-3, -2e-3, 5e-4, 1e-3, 2e-3, -3e-3])
    estimate = truth @ se3_inv(geo.se3_exp(xi))  # truth = estimate Exp(xi)
    np.testing.assert_allclose(cramer_rao.tangent_error(estimate, truth), xi, atol=1e-12)
    np.testing.assert_allclose(cramer_rao.tangent_error(estimate, truth),
                               gtsam.Pose3(estimate).localCoordinates(gtsam.Pose3(truth)), atol=1e-12)
    cov = np.diag([1e-6] * 3 + [4e-6] * 3)
    assert cramer_rao.nees(estimate, truth, cov) == pytest.approx(float(xi @ np.linalg.solve(cov, xi)))


def test_geometries() -> None:
    rng = np.random.default_rng(0)
    paper, cap = geo.paper_geometry(rng), geo.cap_geometry(rng)
    assert (paper.n, cap.n) == (18, 30) and paper.setup == cap.setup == "eye_in_hand"
    for truth in (paper, cap):
        r = cramer_rao.loop_residuals(truth.tcp_T_mounted, truth.base_T_fixed, truth.base_T_tcp, truth.cam_T_target)
        assert np.abs(r).max() < 1e-12
    target_T_cam = se3_inv(cap.cam_T_target)
    distance_to_origin = np.linalg.norm(target_T_cam[:, :3, 3], axis=1)
    assert distance_to_origin.min() > 0.25 and distance_to_origin.max() < 0.75
    assert np.all(target_T_cam[:, 2, 3] > 0)  # all above the board
    assert np.linalg.norm(cap.tcp_T_mounted[:3, 3]) == pytest.approx(geo.CAP_HAND_EYE_NORM_M)
