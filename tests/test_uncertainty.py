"""Honest uncertainty (gtsam_handeye.covariance.uncertainty): sandwich, overlapping motions, robot-world after
hand-eye, jackknife.

Seeds are fixed; every number quoted in a docstring was measured with these seeds, and the margins are
stated next to each assertion. NEES is the normalised estimation error squared ``e^T Cov^-1 e`` of a
6-dof pose (mean 6 for an honest covariance; a mean above 6 is overconfidence).
"""

from __future__ import annotations

from functools import cache

import gtsam
import numpy as np
import pytest
from test_variance import ISO, ROT, TRA

import gtsam_handeye as ghe
from gtsam_handeye.covariance import overlap
from gtsam_handeye.covariance import uncertainty as unc
from gtsam_handeye.geometry.poses import to_pose3
from gtsam_handeye.paper.simulation import simulate
from gtsam_handeye.weighting import components, variance
from helpers import gaussian_stations, make_data

HAND_EYE, ROBOT_WORLD = gtsam.symbol("x", 0), gtsam.symbol("z", 0)


def _generalised_eigenvalues(reference: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Sorted eigenvalues of ``reference^-1 other``: how much larger ``other`` is, per direction."""
    return np.sort(np.linalg.eigvals(np.linalg.solve(reference, other)).real)


def _station_system(data: dict[str, np.ndarray], result: ghe.CalibrationResult,
                    groups: tuple[variance.NoiseGroup, ...], theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whitened Jacobians (n, 6, 12) and residuals (n, 6) of the AX=ZB stations at the result."""
    term = ghe.station_term(HAND_EYE, ROBOT_WORLD, data["base_T_tcp"], data["cam_T_target"], metric="gaussian")
    values = gtsam.Values()
    values.insert(HAND_EYE, result.hand_eye)
    values.insert(ROBOT_WORLD, result.robot_world)
    r, J, keys = unc.stacked_jacobians([term], values)
    assert keys == sorted([HAND_EYE, ROBOT_WORLD]) and keys[0] == HAND_EYE  # hand-eye in columns 0..5
    poses = {HAND_EYE: result.hand_eye.matrix(), ROBOT_WORLD: result.robot_world.matrix()}
    cov = variance.covariances(variance.component_matrices(term, poses, groups, "mounted"), theta)
    rw, Jw = unc.whiten(cov, r, J)
    return Jw, rw


def _motion_covariances(result: ghe.CalibrationResult, base_T_tcp: np.ndarray, cam_T_target: np.ndarray,
                        ) -> np.ndarray:
    """The per-motion covariances calibrate() whitened with, rebuilt from its noise components."""
    i, j = np.array(result.motion_pairs).T
    term = ghe.motion_term(HAND_EYE, ghe.tcp_motion(base_T_tcp[i], base_T_tcp[j]),
                           ghe.mounted_motion(cam_T_target[i], cam_T_target[j], "eye_in_hand"), "gaussian")
    groups = variance.MODELS[result.noise_model]
    theta = np.array([result.noise_components[label] ** 2 for label in variance.component_labels(groups)])
    return variance.covariances(variance.component_matrices(term, {HAND_EYE: result.hand_eye.matrix()}, groups,
                                                            "mounted"), theta)


# --------------------------------------------------------------------------------------------------
# 1. The sandwich.


def test_cr2_sandwich_is_unbiased_under_the_model() -> None:
    """Linear model of 18 stations (12 parameters, whitened at the truth), 1000 draws of unit noise.

    The mean CR2 sandwich equals ``A^-1`` in every direction: measured 0.95 to 1.05 (margin 0.1; the
    Monte Carlo error is ~0.03 per direction). CR1 is right on the trace (measured 0.999, margin 0.05)
    but not per direction (0.90 to 1.14); the uncorrected sandwich is low (0.76 to 0.97, trace 0.846;
    asserted < 0.9).
    """
    d = gaussian_stations(21, 18, ISO, 0 * ISO)
    term = ghe.station_term(HAND_EYE, ROBOT_WORLD, d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
    values = gtsam.Values()
    values.insert(HAND_EYE, to_pose3(d["tcp_T_cam"]))
    values.insert(ROBOT_WORLD, to_pose3(d["base_T_target"]))
    r, J, _ = unc.stacked_jacobians([term], values)
    _, Jw = unc.whiten(np.broadcast_to(np.diag(ISO**2), (18, 6, 6)), r, J)
    Jf = Jw.reshape(-1, 12)
    A = Jf.T @ Jf
    H = Jf @ np.linalg.solve(A, Jf.T)
    rng = np.random.default_rng(0)
    mean = {s: np.zeros((12, 12)) for s in unc.SMALL_SAMPLE}
    draws = 1000
    for _ in range(draws):
        w = rng.normal(size=108)
        res = (w - H @ w).reshape(18, 6)  # the residuals at the least-squares fit
        for s in unc.SMALL_SAMPLE:
            mean[s] += unc.sandwich_covariance(Jw, res, small_sample=s) / draws
    ratio = _generalised_eigenvalues(np.linalg.inv(A), mean["CR2"])
    assert np.all(np.abs(ratio - 1.0) < 0.1), ratio
    assert np.trace(A @ mean["CR1"]) / 12 == pytest.approx(1.0, abs=0.05)
    assert np.trace(A @ mean["none"]) / 12 < 0.9


def test_sandwich_equals_the_inverse_information_when_the_model_is_right() -> None:
    """600 Gaussian stations, noise="isotropic": the sandwich's hand-eye block within [0.8, 1.25] of Marginals.

    Measured: 0.86 to 1.14 per direction (the sampling error of a covariance from 600 clusters, ~6 %
    per direction, over 6 directions). Also: calibrate's covariance is (J^T W J)^-1 rebuilt here, grown
    by less than 1 %.
    """
    d = gaussian_stations(11, 600, ISO, ISO)
    r = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"], noise="isotropic", robust=None)
    groups = variance.MODELS["isotropic"]
    theta = np.array([r.noise_components[label] ** 2 for label in variance.component_labels(groups)])
    Jw, rw = _station_system(d, r, groups, theta)
    A_inv = np.linalg.inv(np.einsum("nki,nkj->ij", Jw, Jw))
    # calibrate() adds the estimated components' uncertainty (kenward_roger): below 1 % at 600 stations.
    growth = _generalised_eigenvalues(A_inv[:6, :6], r.covariance_hand_eye)
    assert np.all((growth > 1.0 - 1e-9) & (growth < 1.01)), growth
    ratio = _generalised_eigenvalues(r.covariance_hand_eye, unc.sandwich_covariance(Jw, rw)[:6, :6])
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio


def test_sandwich_is_larger_when_the_translation_noise_is_three_times_the_assumed() -> None:
    """Weights fixed (sigmas) for per-axis ROT, TRA in the tcp frame; the data have 3 TRA.

    300 stations: the true covariance of the estimate (``A^-1 J^T D J A^-1``, D the true whitened noise
    covariance diag(1, 1, 1, 9, 9, 9)) is up to 9x the Marginals (measured 1.6 to 9.0 per direction);
    the sandwich recovers it within [0.6, 1.6] (measured 0.72 to 1.19). Monte Carlo, 40 runs of 40
    stations: mean NEES with Marginals 30.6 (asserted > 20), with the sandwich 7.2 (asserted in [5, 9.5];
    a covariance estimated from 40 clusters for 12 parameters inflates NEES above 6, Hotelling).
    """
    sigma_T = np.array([ROT] * 3 + [3 * TRA] * 3)
    fixed = (np.sqrt(3) * ROT, np.sqrt(3) * TRA)  # calibrate spreads sigmas over 3 axes
    groups = (variance.NoiseGroup("robot_tcp"),)
    theta = np.array([ROT**2, TRA**2])
    d = gaussian_stations(12, 300, sigma_T, 0 * ISO)
    r = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"], noise="isotropic", robust=None, sigmas=fixed)
    Jw, rw = _station_system(d, r, groups, theta)
    A_inv = np.linalg.inv(np.einsum("nki,nkj->ij", Jw, Jw))
    truth = A_inv @ np.einsum("nki,kl,nlj->ij", Jw, np.diag([1.0, 1, 1, 9, 9, 9]), Jw) @ A_inv
    sandwich = unc.sandwich_covariance(Jw, rw)
    assert _generalised_eigenvalues(r.covariance_hand_eye, truth[:6, :6])[-1] > 8.0
    ratio = _generalised_eigenvalues(truth[:6, :6], sandwich[:6, :6])
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio

    naive, robust = [], []
    for seed in range(40):
        d = gaussian_stations(300 + seed, 40, sigma_T, 0 * ISO)
        r = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"], noise="isotropic", robust=None, sigmas=fixed)
        Jw, rw = _station_system(d, r, groups, theta)
        truth_pose = to_pose3(d["tcp_T_cam"])
        naive.append(unc.nees(r.hand_eye, truth_pose, r.covariance_hand_eye))
        robust.append(unc.nees(r.hand_eye, truth_pose, unc.sandwich_covariance(Jw, rw)[:6, :6]))
    assert np.mean(naive) > 20.0, np.mean(naive)
    assert 5.0 < np.mean(robust) < 9.5, np.mean(robust)


def test_sandwich_input_checks() -> None:
    J = np.random.default_rng(0).normal(size=(5, 6, 3))
    r = np.zeros((5, 6))
    with pytest.raises(ValueError, match="two independent clusters"):
        unc.sandwich_covariance(J, r, clusters=np.zeros(5, dtype=int))
    with pytest.raises(ValueError, match="small_sample"):
        unc.sandwich_covariance(J, r, small_sample="HC3")
    with pytest.raises(ValueError, match="clusters"):
        unc.sandwich_covariance(J, r, clusters=[0, 1])
    assert unc.sandwich_covariance(J, r.reshape(-1)).shape == (3, 3)  # flat residuals accepted


# --------------------------------------------------------------------------------------------------
# 2. Overlapping motions.


def test_motion_clusters_join_motions_that_share_stations() -> None:
    assert np.array_equal(overlap.motion_clusters(ghe.motion_pairs(6, "consecutive")), np.zeros(5, dtype=int))
    assert np.array_equal(overlap.motion_clusters(ghe.motion_pairs(4, "all")), np.zeros(6, dtype=int))
    assert np.array_equal(overlap.motion_clusters([(0, 1), (2, 3), (4, 5)]), [0, 1, 2])
    assert np.array_equal(overlap.motion_clusters([(0, 1), (2, 3), (1, 4), (5, 6)]), [0, 1, 0, 2])


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_station_errors_move_the_motion_residuals_as_the_map_says(setup: str) -> None:
    """Any small change of station i's data (robot reading and camera pose) that changes the station
    residual by de_i changes the motion residuals by L de: on noise-free data to 1e-3 relative at
    perturbations of 1e-5 (measured 2e-5; on noisy data the error is of the order of the residuals,
    0.7 % at the paper's noise)."""
    d = make_data(setup, 3, 0)
    B, C, X, Z = d.base_T_tcp, d.cam_T_target, d.hand_eye, d.robot_world
    pairs = ghe.motion_pairs(len(B), "all")
    i, j = np.array(pairs).T

    def residuals(B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        stations = ghe.station_term(HAND_EYE, ROBOT_WORLD, B, C, setup, "gaussian").residual([X, Z], False)[0]
        motions = ghe.motion_term(HAND_EYE, ghe.tcp_motion(B[i], B[j]), ghe.mounted_motion(C[i], C[j], setup),
                                  "gaussian").residual([X], False)[0]
        return np.asarray(stations).reshape(-1), np.asarray(motions).reshape(-1)

    s0, m0 = residuals(B, C)
    L = overlap.station_to_motion_map(ghe.tcp_motion(B[i], B[j]), pairs, len(B))
    rng = np.random.default_rng(4)
    B2, C2 = B.copy(), C.copy()
    for k in (0, 7, 17):
        B2[k] = B[k] @ gtsam.Pose3.Expmap(rng.normal(size=6) * 1e-5).matrix()
        C2[k] = gtsam.Pose3.Expmap(rng.normal(size=6) * 1e-5).matrix() @ C[k]
    s1, m1 = residuals(B2, C2)
    predicted = L @ (s1 - s0)
    np.testing.assert_allclose(m1 - m0, predicted, atol=1e-3 * np.abs(predicted).max())


def test_estimator_covariance_and_gls_reduce_to_the_independent_case() -> None:
    """With block-diagonal Sigma = inv(W) both are (J^T W J)^-1; motion_uncertainty is the sandwich."""
    d = simulate(5, noise_model=1)
    r = ghe.calibrate(d.base_T_tcp, d.cam_T_target, formulation="AX=XB", pairs="all", noise="isotropic",
                      robust=None)
    cov_m = _motion_covariances(r, d.base_T_tcp, d.cam_T_target)
    mu = overlap.motion_uncertainty(d.base_T_tcp, d.cam_T_target, r.hand_eye, "all", cov_m)
    W = np.linalg.inv(cov_m)
    A_inv = np.linalg.inv(np.einsum("mki,mkl,mlj->ij", mu.jacobians, W, mu.jacobians))
    np.testing.assert_allclose(mu.information_inverse, A_inv, rtol=1e-8)
    # calibrate() reports the overlap-aware covariance (its Marginals would be A_inv).
    np.testing.assert_allclose(r.covariance_hand_eye, mu.hand_eye, rtol=1e-6, atol=1e-12 * np.abs(mu.hand_eye).max())
    independent = np.zeros((6 * len(cov_m), 6 * len(cov_m)))
    for m, block in enumerate(cov_m):
        independent[6 * m:6 * m + 6, 6 * m:6 * m + 6] = block
    np.testing.assert_allclose(overlap.estimator_covariance(mu.jacobians, W, independent), A_inv, rtol=1e-8)
    np.testing.assert_allclose(overlap.gls_covariance(mu.jacobians, np.eye(len(independent)), independent), A_inv,
                               rtol=1e-6)
    np.testing.assert_allclose(overlap.estimator_covariance(mu.jacobians, W, mu.motion_covariance), mu.hand_eye,
                               rtol=1e-8, atol=1e-12 * np.abs(mu.hand_eye).max())
    sigma = overlap.motion_residual_covariance(ghe.tcp_motion(d.base_T_tcp[:-1], d.base_T_tcp[1:]),
                                           ghe.motion_pairs(18), mu.station_covariances)
    assert sigma.shape == (6 * 17, 6 * 17) and np.linalg.matrix_rank(sigma) == 6 * 17


@cache
def _monte_carlo(pairs: str, runs: int) -> dict[str, np.ndarray]:
    """NEES per run on simulate(seed, noise_model=1) (18 stations, robot noise per station), AX=XB.

    Hand-eye: the Marginals of the motions counted as independent ("calibrate": what calibrate() reported
    before it used motion_uncertainty) and motion_uncertainty ("aware"). Robot-world,
    estimated after the hand-eye from every station (Gaussian model, hand-eye held): its Marginals
    ("conditional"), with the hand-eye's honest covariance added ("added"), also with the cross term
    ("cross"), with calibrate's hand-eye covariance added ("added_calibrate"); the 12-dof joint ("joint").
    """
    out: dict[str, list[float]] = {k: [] for k in ("calibrate", "aware", "conditional", "added", "cross",
                                                   "added_calibrate", "joint")}
    for seed in range(runs):
        d = simulate(seed, noise_model=1)
        B, C = d.base_T_tcp, d.cam_T_target
        r = ghe.calibrate(B, C, formulation="AX=XB", pairs=pairs, noise="isotropic", robust=None)
        mu = overlap.motion_uncertainty(B, C, r.hand_eye, pairs, _motion_covariances(r, B, C))
        X, X_true, Z_true = r.hand_eye, to_pose3(d.tcp_T_cam), to_pose3(d.base_T_target)
        out["calibrate"].append(unc.nees(X, X_true, mu.information_inverse))
        out["aware"].append(unc.nees(X, X_true, mu.hand_eye))

        term = ghe.robot_world_term(ROBOT_WORLD, X, B, C, "eye_in_hand", "gaussian")
        weighting = components.VarianceComponents([term], groups=variance.MODELS["isotropic"])
        graph = gtsam.NonlinearFactorGraph()
        weighting.add_to(graph)
        values = gtsam.Values()
        values.insert(ROBOT_WORLD, r.robot_world)
        values = weighting.optimize(graph, values)
        Z = values.atPose3(ROBOT_WORLD)
        covs = weighting.covariances(values)[0]
        J_X, J_Z, _ = unc.station_jacobians(X, Z, B, C, covs)
        cov_Z, _ = unc.robot_world_after_hand_eye_covariance(J_X, J_Z, mu.hand_eye)
        cross = unc.hand_eye_station_cross_covariance(mu.sensitivity, mu.station_covariances, covs)
        cov_Z_cross, joint = unc.robot_world_after_hand_eye_covariance(J_X, J_Z, mu.hand_eye, cross)
        cov_Z_calibrate, _ = unc.robot_world_after_hand_eye_covariance(J_X, J_Z, mu.information_inverse)
        out["conditional"].append(unc.nees(Z, Z_true, weighting.marginals(graph, values).marginalCovariance(
            ROBOT_WORLD)))
        out["added"].append(unc.nees(Z, Z_true, cov_Z))
        out["cross"].append(unc.nees(Z, Z_true, cov_Z_cross))
        out["added_calibrate"].append(unc.nees(Z, Z_true, cov_Z_calibrate))
        e = np.concatenate([X.localCoordinates(X_true), Z.localCoordinates(Z_true)])
        out["joint"].append(float(e @ np.linalg.solve(joint, e)))
    return {k: np.array(v) for k, v in out.items()}


RUNS = 50


@pytest.mark.parametrize(("pairs", "calibrate_low"), [("all", 30.0), ("consecutive", 8.0)])
def test_overlap_aware_hand_eye_covariance_is_honest(pairs: str, calibrate_low: float) -> None:
    """Mean NEES of the AX=XB hand-eye over 50 runs of simulate(seed, noise_model=1), seeds 0..49.

    Measured, 50 runs (100 runs, seeds 0..99, in brackets): pairs="all" (153 motions of 18 stations):
    calibrate's covariance (motions counted as independent) 63.0 (64.4), motion_uncertainty 5.92 (6.03).
    pairs="consecutive" (neighbouring motions share a station): calibrate 10.97 (11.1),
    motion_uncertainty 6.82 (6.92). Margins: |mean - 6| < 1.5 (the standard error of a mean of 50 NEES
    is ~0.5), calibrate above ``calibrate_low``.
    """
    mc = _monte_carlo(pairs, RUNS)
    assert np.mean(mc["calibrate"]) > calibrate_low, np.mean(mc["calibrate"])
    assert abs(np.mean(mc["aware"]) - 6.0) < 1.5, np.mean(mc["aware"])


@pytest.mark.parametrize("pairs", ["all", "consecutive"])
def test_robot_world_with_the_hand_eye_uncertainty_added_is_honest(pairs: str) -> None:
    """Mean NEES of the robot-world estimated after the AX=XB hand-eye, 50 runs (seeds 0..49).

    Measured, 50 runs (100 runs in brackets). pairs="all": conditional (Marginals of the robot-world
    solve) 25.8 (24.9); the hand-eye's honest covariance added (motion_uncertainty) 6.80 (6.39), with the
    cross term as well 6.79 (6.37: it is negligible); calibrate's overconfident hand-eye covariance
    added instead 17.1 (15.6); the 12-dof joint 13.4 (13.4). pairs="consecutive": conditional 36.6
    (38.4), added 7.08 (6.89), with the cross term 7.19 (6.96), with calibrate's 9.57 (9.19), joint
    13.8 (13.8). Margins: added within 6 +- 1.5, joint within 12 +- 3, conditional above 15.
    """
    mc = _monte_carlo(pairs, RUNS)
    assert np.mean(mc["conditional"]) > 15.0, np.mean(mc["conditional"])
    assert abs(np.mean(mc["added"]) - 6.0) < 1.5, np.mean(mc["added"])
    assert abs(np.mean(mc["cross"]) - 6.0) < 1.5, np.mean(mc["cross"])
    assert abs(np.mean(mc["joint"]) - 12.0) < 3.0, np.mean(mc["joint"])
    assert np.mean(mc["added_calibrate"]) > np.mean(mc["added"])


def test_gls_reaches_about_the_axzb_covariance() -> None:
    """With station-level noise the best estimator from all motions holds the stations' information:
    trace of its hand-eye covariance within [0.7, 1.4] of AX=ZB's Marginals on the same data (measured,
    seeds 0..2: 0.92, 0.89, 1.02), and below the AX=XB estimator's in every direction (the largest
    generalised eigenvalue 0.84, 0.81, 0.88; trace 0.56 to 0.66 of it)."""
    for seed in range(3):
        d = simulate(seed, noise_model=1)
        B, C = d.base_T_tcp, d.cam_T_target
        r = ghe.calibrate(B, C, formulation="AX=XB", pairs="all", noise="isotropic", robust=None)
        mu = overlap.motion_uncertainty(B, C, r.hand_eye, "all", _motion_covariances(r, B, C))
        gls = mu.hand_eye_gls()
        axzb = ghe.calibrate(B, C, noise="isotropic", robust=None).covariance_hand_eye
        ratio = np.trace(gls) / np.trace(axzb)
        assert 0.7 < ratio < 1.4, (seed, ratio)
        assert np.all(_generalised_eigenvalues(mu.hand_eye, gls) < 1.0 + 1e-6)


# --------------------------------------------------------------------------------------------------
# 3. The robot-world's formula.


def test_robot_world_covariance_is_the_linear_propagation() -> None:
    """dZ = -A^-1 J_Z^T (w + J_X dX): the formula equals the propagation of Cov([w; dX]), exactly."""
    rng = np.random.default_rng(7)
    n = 8
    J_X, J_Z = rng.normal(size=(n, 6, 6)), rng.normal(size=(n, 6, 6))
    F = rng.normal(size=(6, 6))
    cov_X = F @ F.T * 0.1
    cross = rng.normal(size=(6, n, 6)) * 0.05
    JX, JZ = J_X.reshape(-1, 6), J_Z.reshape(-1, 6)
    A_inv = np.linalg.inv(JZ.T @ JZ)
    stacked = np.vstack([np.hstack([np.zeros((6, 6 * n)), np.eye(6)]),  # dX
                         np.hstack([-A_inv @ JZ.T, -A_inv @ JZ.T @ JX])])  # dZ
    C_Xw = cross.reshape(6, -1)
    cov_in = np.block([[np.eye(6 * n), C_Xw.T], [C_Xw, cov_X]])
    expected = stacked @ cov_in @ stacked.T
    cov_Z, joint = unc.robot_world_after_hand_eye_covariance(J_X, J_Z, cov_X, cross)
    np.testing.assert_allclose(joint, expected, atol=1e-12)
    np.testing.assert_allclose(cov_Z, expected[6:, 6:], atol=1e-12)
    cov_Z0, joint0 = unc.robot_world_after_hand_eye_covariance(J_X, J_Z, 0 * cov_X)
    np.testing.assert_allclose(cov_Z0, A_inv, atol=1e-12)  # an exact hand-eye: the conditional covariance
    assert np.all(np.linalg.eigvalsh(unc.robot_world_after_hand_eye_covariance(J_X, J_Z, cov_X)[0] - A_inv) > -1e-12)


# --------------------------------------------------------------------------------------------------
# 4. Jackknife, 5. NEES.


def test_jackknife_agrees_with_marginals_on_gaussian_data() -> None:
    """30 Gaussian stations (seed 31), AX=ZB: jackknife vs Marginals per direction within [0.2, 5], trace
    within [0.7, 1.6]. Measured: 0.33 to 2.5 per direction, trace 1.15 (seeds 31..42: trace 0.98 to 1.52,
    mean 1.15, the jackknife's known upward bias; directions 0.26 to 3.5, the noise of 29 dof)."""
    d = gaussian_stations(31, 30, ISO, ISO)
    kwargs = {"noise": "isotropic", "robust": None}
    r = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"], **kwargs)
    jack = unc.jackknife_covariance(lambda B, C, **k: ghe.calibrate(B, C, **k).hand_eye,
                                    d["base_T_tcp"], d["cam_T_target"], **kwargs)
    ratio = _generalised_eigenvalues(r.covariance_hand_eye, jack)
    assert np.all((ratio > 0.2) & (ratio < 5.0)), ratio
    assert 0.7 < np.trace(np.linalg.solve(r.covariance_hand_eye, jack)) / 6 < 1.6


def test_nees_uses_the_error_from_the_estimate_to_the_truth() -> None:
    estimate = gtsam.Pose3(gtsam.Rot3.Rz(0.3), np.array([0.1, 0.2, 0.3]))
    xi = np.array([1e-3, -2e-3, 0.5e-3, 1e-4, 2e-4, -3e-4])
    truth = estimate.retract(xi)
    cov = np.diag([1e-6] * 3 + [1e-8] * 3)
    assert unc.nees(estimate, truth, cov) == pytest.approx(xi @ np.linalg.solve(cov, xi), rel=1e-6)
    assert unc.nees(estimate, estimate, cov) == 0.0


def test_calibrate_reports_honest_axxb_covariances() -> None:
    """calibrate(formulation="AX=XB") defaults: mean NEES of hand-eye and robot-world over 40 runs of the
    paper's simulation (robot noise per station) within 6 +- 1.6 (standard error ~ sqrt(12/40) = 0.55:
    3 s.e.). Measured: hand-eye 6.68, robot-world 7.38 (consecutive motions)."""
    nx, nz = [], []
    for seed in range(40):
        d = simulate(seed, noise_model=1)
        r = ghe.calibrate(d.base_T_tcp, d.cam_T_target, formulation="AX=XB")
        nx.append(unc.nees(r.hand_eye, to_pose3(d.tcp_T_cam), r.covariance_hand_eye))
        nz.append(unc.nees(r.robot_world, to_pose3(d.base_T_target), r.covariance_robot_world))
    assert abs(np.mean(nx) - 6.0) < 1.6, np.mean(nx)
    assert abs(np.mean(nz) - 6.0) < 1.6, np.mean(nz)


def test_kenward_roger_leaves_one_scale_component_alone_and_inflates_weights_estimated_in_two_groups() -> None:
    """One component scaling every covariance: the correction is exactly zero (P_1 Phi P_1 = Q_11). Two
    groups whose ratio is estimated from few stations: the covariance grows, and stays symmetric."""
    rng = np.random.default_rng(0)
    n, p = 8, 12
    J = rng.normal(size=(n, 6, p))
    one = np.broadcast_to(np.eye(6), (1, n, 6, 6)).copy()
    theta = np.array([2.5e-6])
    W1 = np.linalg.inv(variance.covariances(one, theta))  # the covariances the function whitens with
    phi = np.linalg.inv(np.einsum("nai,nab,nbj->ij", J, W1, J))
    assert np.allclose(unc.kenward_roger(J, one, theta, phi), phi, rtol=1e-10, atol=0)
    two = np.zeros((2, n, 6, 6))
    two[0, :, :3, :3] = two[1, :, 3:, 3:] = np.eye(3)
    theta2 = np.array([1e-6, 4e-6])
    W = np.linalg.inv(variance.covariances(two, theta2))
    phi2 = np.linalg.inv(np.einsum("nai,nab,nbj->ij", J, W, J))
    corrected = unc.kenward_roger(J, two, theta2, phi2)
    assert np.allclose(corrected, corrected.T)
    growth = np.linalg.eigvalsh(np.linalg.solve(np.linalg.cholesky(phi2), np.linalg.solve(
        np.linalg.cholesky(phi2), corrected).T))
    assert growth.min() > 1.0 - 1e-9 and growth.max() > 1.01


def test_kenward_roger_block_scale_is_the_t_factor_of_one_scale_component() -> None:
    """One component scaling every covariance: Phi_A = Phi, and a block's Wald scale is exactly
    ``1 + 2 / (6 n - p)`` (``A_2 = 2 l / (6 n - p)``), the first order of a t statistic's ``nu / (nu - 2)``
    with ``nu = 6 n - p``; the other block is scaled alike and the scaled joint covariance stays symmetric."""
    rng = np.random.default_rng(1)
    n, p = 8, 12
    J = rng.normal(size=(n, 6, p))
    one = np.broadcast_to(np.eye(6), (1, n, 6, 6)).copy()
    theta = np.array([2.5e-6])
    W1 = np.linalg.inv(variance.covariances(one, theta))
    phi = np.linalg.inv(np.einsum("nai,nab,nbj->ij", J, W1, J))
    scaled = unc.kenward_roger(J, one, theta, phi, [slice(0, 6), slice(6, 12)])
    assert np.allclose(scaled, phi * (1.0 + 2.0 / (6 * n - p)), rtol=1e-9, atol=0)
    only_x = unc.kenward_roger(J, one, theta, phi, [slice(0, 6)])
    f = np.sqrt(1.0 + 2.0 / (6 * n - p))
    assert np.allclose(only_x[:6, :6], phi[:6, :6] * f**2, rtol=1e-9, atol=0)
    assert np.allclose(only_x[:6, 6:], phi[:6, 6:] * f, rtol=1e-9, atol=0)
    assert np.allclose(only_x[6:, 6:], phi[6:, 6:], rtol=1e-9, atol=0)


def test_kenward_roger_is_continuous_as_a_component_shrinks_towards_zero() -> None:
    """A second group shrinking from the first's size to 1e-3 of it (61 steps, a factor 1.12 each): the
    correction's largest growth changes smoothly (largest step 0.026, measured; asserted < 0.05), from 1.147
    to 1.0000 (a component at the boundary adds nothing). Leaving the directions with a relative standard
    deviation above 1 out, as before, made it jump by 0.142 at that point."""
    rng = np.random.default_rng(0)
    n, p = 8, 12
    J = rng.normal(size=(n, 6, p))
    two = np.zeros((2, n, 6, 6))
    two[0, :, :3, :3] = two[1, :, 3:, 3:] = two[0, :, 3:, 3:] = np.eye(3)  # isotropic, and translation on top
    growth = []
    for small in np.geomspace(1e-3, 1.0, 61):
        theta = np.array([4e-6, 4e-6 * small])
        W = np.linalg.inv(variance.covariances(two, theta))
        phi = np.linalg.inv(np.einsum("nai,nab,nbj->ij", J, W, J))
        growth.append(_generalised_eigenvalues(phi, unc.kenward_roger(J, two, theta, phi)).max())
    assert np.abs(np.diff(growth)).max() < 0.05, np.abs(np.diff(growth)).max()
    assert growth[-1] > 1.1 and abs(growth[0] - 1.0) < 1e-4, (growth[0], growth[-1])


def test_covariance_is_honest_when_the_camera_dominates_on_few_stations() -> None:
    """bench_noise's camera-dominant case on the paper's geometry (18 stations, the `camera` model of 7
    components mostly kept): mean NEES of the hand-eye over 100 trials (the benchmark's seeds) in
    6 +- 15 % ([5.1, 6.9]). Measured 6.42 (before the capped Kenward-Roger and the Wald scale: 6.96; the
    standard error of the mean is about 0.35)."""
    from gtsam_handeye.paper import crb, geometries, noise_cases

    case = noise_cases.CASES["camera_dominant"]
    nees = []
    for k in range(100):
        truth = geometries.GEOMETRIES["paper"](np.random.default_rng([0, k]))
        d = noise_cases.simulate_measurements(
            truth, case, np.random.default_rng([0, k, 1 + noise_cases.GAUSSIAN_CASES.index("camera_dominant")]))
        r = ghe.calibrate(d.base_T_tcp, d.cam_T_target)
        nees.append(crb.nees(r.hand_eye.matrix(), truth.tcp_T_mounted, r.covariance_hand_eye))
    assert 5.1 <= np.mean(nees) <= 6.9, np.mean(nees)
