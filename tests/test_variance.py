"""The Gaussian noise model: whitened factors, variance components re-estimated without bias, the ML estimate.

Simulated data here are exactly the model's: robot readings ``Exp(e_B) @ base_T_tcp @ Exp(e_T)`` with
Gaussian e_T (tcp frame) and e_B (base frame), the paper's station geometry. Seeds are fixed; the
margins are stated next to each assertion.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import W, X
from gtsam.utils.numerical_derivative import numericalDerivative21, numericalDerivative22

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import pose_difference, se3_inv, to_pose3
from gtsam_handeye.paper import geometries as geo
from gtsam_handeye.paper import noise_cases as nc
from gtsam_handeye.paper import simulation as sim
from gtsam_handeye.weighting import components, variance
from helpers import gaussian_stations, perturbed_values

ROT, TRA = np.deg2rad(0.1), 0.2e-3  # per-axis sigmas of e_T and e_B [rad], [m]


ISO = np.array([ROT] * 3 + [TRA] * 3)


def test_whitened_factor_is_a_gaussian_negative_log_likelihood() -> None:
    """error() is 0.5 sum_i r_i^T inv(Cov_i) r_i, and the whitened Jacobians match numerical derivatives."""
    d = gaussian_stations(0, 5, ISO, ISO)
    term = ghe.station_term(X(0), W(0), d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
    rng = np.random.default_rng(1)
    A = rng.normal(size=(5, 6, 6))
    cov = A @ np.swapaxes(A, 1, 2) * 1e-6 + 1e-7 * np.eye(6)
    S = variance.sqrt_information(cov)
    factor = term.factor(gtsam.noiseModel.Unit.Create(30), S)
    v = perturbed_values({X(0): d["tcp_T_cam"], W(0): d["base_T_target"]}, 1e-3, 2)
    r, _ = term.residual([v.atPose3(X(0)).matrix(), v.atPose3(W(0)).matrix()], False)
    expected = 0.5 * sum(ri @ np.linalg.solve(ci, ri) for ri, ci in zip(r.reshape(5, 6), cov))
    assert factor.error(v) == pytest.approx(expected, rel=1e-10)

    def f(x: gtsam.Pose3, z: gtsam.Pose3) -> np.ndarray:
        vals = gtsam.Values()
        vals.insert(X(0), x)
        vals.insert(W(0), z)
        return factor.unwhitenedError(vals)

    A_lin = factor.linearize(v).jacobian()[0]
    numeric = np.hstack([numericalDerivative21(f, v.atPose3(X(0)), v.atPose3(W(0)), 1e-6),
                         numericalDerivative22(f, v.atPose3(X(0)), v.atPose3(W(0)), 1e-6)])
    np.testing.assert_allclose(A_lin, numeric, atol=1e-5 * np.abs(numeric).max())


def test_noise_free_data_give_the_truth() -> None:
    d = gaussian_stations(3, 12, 0 * ISO, 0 * ISO)
    for noise in ("isotropic", "anisotropic", "auto"):
        r = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"], noise=noise)
        assert r.hand_eye.equals(to_pose3(d["tcp_T_cam"]), 1e-8), noise
        assert r.robot_world.equals(to_pose3(d["base_T_target"]), 1e-8), noise


def test_variance_components_are_recovered() -> None:
    """200 stations, tcp-frame noise 2x the base-frame noise: each sigma within 10 % of the truth.

    The relative standard error of a variance from ~600 squared residuals is ~6 %, of a sigma ~3 %:
    10 % is over 3 standard errors. An isotropic translation error looks the same in both frames: the
    model's one translation component holds both, sqrt(0.4^2 + 0.2^2) mm.
    """
    d = gaussian_stations(4, 200, 2 * ISO, ISO)
    r = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"], noise="isotropic")
    s = r.noise_components
    assert set(s) == {"robot_tcp.rot", "robot_tcp.tra", "robot_base.rot"}
    assert s["robot_tcp.rot"] == pytest.approx(2 * ROT, rel=0.1)
    assert s["robot_tcp.tra"] == pytest.approx(np.hypot(2 * TRA, TRA), rel=0.1)
    assert s["robot_base.rot"] == pytest.approx(ROT, rel=0.1)


def test_redundancy_correction_removes_the_small_sample_bias() -> None:
    """8 stations (48 residual rows, 12 fitted parameters): the plain mean of squares is ~25 % low.

    Over 60 runs the mean of the estimated per-axis variances (one tcp-frame group) is within 12 % of
    the truth (standard error ~ sqrt(2/(60*36)) = 3 %, so 4 standard errors), while the uncorrected
    mean of squared residuals falls below 0.85x.
    """
    ratios, naive = [], []
    for seed in range(60):
        d = gaussian_stations(100 + seed, 8, ISO, 0 * ISO)
        term = ghe.station_term(X(0), W(0), d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
        weighting = components.VarianceComponents([term], groups=(variance.NoiseGroup("robot_tcp"),))
        graph = gtsam.NonlinearFactorGraph()
        weighting.add_to(graph)
        initial = perturbed_values({X(0): d["tcp_T_cam"], W(0): d["base_T_target"]}, 1e-3, seed)
        values = weighting.optimize(graph, initial)
        assert weighting.variances is not None
        ratios.append(weighting.variances / np.array([ROT**2, TRA**2]))
        r, _ = term.residual([values.atPose3(X(0)).matrix(), values.atPose3(W(0)).matrix()], False)
        r = r.reshape(-1, 6)
        naive.append(np.array([np.mean(r[:, :3] ** 2), np.mean(r[:, 3:] ** 2)]) / np.array([ROT**2, TRA**2]))
    assert np.all(np.abs(np.mean(ratios, axis=0) - 1.0) < 0.12), np.mean(ratios, axis=0)
    assert np.all(np.mean(naive, axis=0) < 0.85), np.mean(naive, axis=0)


def test_estimate_is_the_minimum_of_the_gaussian_cost() -> None:
    """With the final covariances held, no pose nearby has a lower sum of squared whitened residuals."""
    d = gaussian_stations(5, 18, ISO, ISO)
    r = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"], noise="isotropic")
    term = ghe.station_term(X(0), W(0), d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
    comps = r.noise_components
    groups = variance.MODELS["isotropic"]
    theta = np.array([comps[label] ** 2 for label in variance.component_labels(groups)])
    values = gtsam.Values()
    values.insert(X(0), r.hand_eye)
    values.insert(W(0), r.robot_world)
    poses = {X(0): r.hand_eye.matrix(), W(0): r.robot_world.matrix()}
    cov = variance.covariances(variance.component_matrices(term, poses, groups, "mounted"), theta)
    S = variance.sqrt_information(cov)

    def cost(x: gtsam.Pose3, z: gtsam.Pose3) -> float:
        res, _ = term.residual([x.matrix(), z.matrix()], False)
        return float(np.sum(np.einsum("nij,nj->ni", S, res.reshape(-1, 6)) ** 2))

    best = cost(r.hand_eye, r.robot_world)
    rng = np.random.default_rng(6)
    for _ in range(50):
        dx, dz = rng.normal(size=6) * 1e-5, rng.normal(size=6) * 1e-5
        assert cost(r.hand_eye.retract(dx), r.robot_world.retract(dz)) >= best * (1 - 1e-12)


def test_covariance_is_honest_on_gaussian_noise() -> None:
    """Mean NEES of tcp_T_cam over 100 runs of 18 stations is 6 +- 1.0 (standard error 0.35: ~3 s.e.)."""
    nees = []
    for seed in range(100):
        d = gaussian_stations(200 + seed, 18, ISO, ISO)
        r = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"])
        e = r.hand_eye.localCoordinates(to_pose3(d["tcp_T_cam"]))
        nees.append(e @ np.linalg.solve(r.covariance_hand_eye, e))
    assert abs(np.mean(nees) - 6.0) < 1.0, np.mean(nees)


def test_auto_climbs_the_model_ladder_only_as_far_as_the_data_need() -> None:
    """isotropic data keep "isotropic"; the tool z axis 6x -> "tool"; tcp x only 6x -> "anisotropic";
    a camera 4x worse in depth with a precise robot -> "camera" (40 stations each, fixed seeds)."""
    d = gaussian_stations(7, 40, ISO, ISO)
    assert ghe.calibrate(d["base_T_tcp"], d["cam_T_target"]).noise_model == "isotropic"
    tool_z = ISO.copy()
    tool_z[[2, 5]] *= 6.0  # rotation about and translation along the tool z axis
    d = gaussian_stations(8, 40, tool_z, 0.2 * ISO)
    r = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"])
    assert r.noise_model == "tool" and r.model_selection["tool"] < r.model_selection["isotropic"]
    tool_x = ISO.copy()
    tool_x[[0, 3]] *= 6.0  # not symmetric about the tool axis
    d = gaussian_stations(8, 40, tool_x, 0.2 * ISO)
    r = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"])
    assert r.noise_model == "anisotropic" and r.model_selection["anisotropic"] < r.model_selection["tool"]
    data = nc.simulate_measurements(geo.cap_geometry(np.random.default_rng(3), 40), nc.CASES["camera_dominant"],
                                    np.random.default_rng(4))
    r = ghe.calibrate(data.base_T_tcp, data.cam_T_target)
    assert r.noise_model == "camera" and r.model_selection["camera"] < r.model_selection["isotropic"]


def _ladder_data() -> list[tuple[np.ndarray, np.ndarray]]:
    """The four Gaussian cases on the paper's geometry (3 seeds each) and the paper's noise model #1 (4 seeds)."""
    out = []
    for case in nc.GAUSSIAN_CASES:
        for k in range(3):
            d = nc.simulate_measurements(geo.paper_geometry(np.random.default_rng([5, k])), nc.CASES[case],
                                         np.random.default_rng([5, k, 1]))
            out.append((d.base_T_tcp, d.cam_T_target))
    return out + [(s.base_T_tcp, s.cam_T_target) for s in (sim.simulate(seed, 1) for seed in range(4))]


def test_screened_ladder_picks_the_models_of_the_full_ladder(monkeypatch: pytest.MonkeyPatch) -> None:
    """Stopping a screen after its first iteration (fitting.screen_model) changes no model choice on fixed
    seeds of every Gaussian case: the same model as with every screen run to the end, and the same estimate
    (a richer model's fit starts from slightly other components only when an earlier screen stopped: 1e-6)."""
    from gtsam_handeye.weighting import fitting

    data = _ladder_data()
    screened = [ghe.calibrate(B, C) for B, C in data]
    monkeypatch.setattr(fitting, "PRESCREEN_MARGIN", np.inf)  # never stop a screen early
    full = [ghe.calibrate(B, C) for B, C in data]
    assert [r.noise_model for r in screened] == [r.noise_model for r in full]
    assert len({r.noise_model for r in full}) >= 3  # the seeds climb the ladder
    for a, b in zip(screened, full):
        rot, tra = pose_difference(a.hand_eye, b.hand_eye)
        assert rot < 1e-7 and tra < 1e-6, (rot, tra)


def test_screen_model_stops_only_far_from_winning(monkeypatch: pytest.MonkeyPatch) -> None:
    """screen_model: a screen run to the end has the components of one uninterrupted screen of SCREEN_INNER
    iterations; a model that wins (the camera model on camera-dominated data) is screened to the end and
    passes; one that does not (the camera model on isotropic robot noise) stops after its first iteration."""
    from gtsam_handeye.weighting import fitting

    captured: list[tuple] = []
    fit_auto = fitting.fit_auto

    def spy(term, initial, options, start=None):  # type: ignore[no-untyped-def]
        fitted = fit_auto(term, initial, options, start)
        captured.append((term, options, fitting.fit(term, "isotropic", initial, options, start=start)))
        return fitted

    monkeypatch.setattr(fitting, "fit_auto", spy)
    cases = {"camera_dominant": (True, True), "robot_isotropic": (False, False)}
    for case, (complete_expected, passes) in cases.items():
        d = nc.simulate_measurements(geo.cap_geometry(np.random.default_rng(3), 40), nc.CASES[case],
                                     np.random.default_rng(4))
        ghe.calibrate(d.base_T_tcp, d.cam_T_target)
        term, options, simple = captured[-1]
        groups = fitting.groups_of("camera", options)
        start = variance.refine(simple.weighting.sigmas_by_component, groups)

        def screen(start: np.ndarray = start, groups: tuple = groups, term: object = term,
                   frame: str = options.camera_frame) -> components.VarianceComponents:
            return components.VarianceComponents([term], groups=groups, camera_frame=frame, variances=start)

        base = fitting.bic(simple.weighting, simple.values)
        split = screen()
        bic, complete = fitting.screen_model(split, simple.values, base)
        assert complete == complete_expected and (bic < base) == passes, (case, bic - base)
        if complete:
            whole = screen()
            whole.reestimate(simple.values, inner=fitting.SCREEN_INNER, whiten=False)
            np.testing.assert_array_equal(split.variances, whole.variances)
            assert bic == fitting.bic(whole, simple.values)


def test_other_factors_enter_the_redundancy_correction() -> None:
    """A prior on the robot-world in the user's graph: the owner's estimate uses the graph's information."""
    d = gaussian_stations(9, 6, ISO, 0 * ISO)
    term = ghe.station_term(X(0), W(0), d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
    results = []
    for with_prior in (False, True):
        weighting = components.VarianceComponents([term], groups=(variance.NoiseGroup("robot_tcp"),))
        graph = gtsam.NonlinearFactorGraph()
        if with_prior:  # the robot-world known to 1e-7: 6 fewer parameters fitted to the residuals
            graph.add(gtsam.PriorFactorPose3(W(0), to_pose3(d["base_T_target"]),
                                             gtsam.noiseModel.Isotropic.Sigma(6, 1e-7)))
        weighting.add_to(graph)
        initial = perturbed_values({X(0): d["tcp_T_cam"], W(0): d["base_T_target"]}, 1e-3, 9)
        values = weighting.optimize(graph, initial)
        r, _ = term.residual([values.atPose3(X(0)).matrix(), values.atPose3(W(0)).matrix()], False)
        results.append(weighting.cost(values))
    # At the estimate the sum of squared whitened residuals equals the redundancy (rows minus fitted
    # parameters): 36 - 12 = 24 free, 36 - 6 = 30 with the robot-world held by the prior (to the settling
    # tolerance of the weighting, 1e-3 in sigma).
    assert results[0] == pytest.approx(24.0, rel=0.01)
    assert results[1] == pytest.approx(30.0, rel=0.01)


def _gross(cam_T_target: np.ndarray, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Camera poses with ``fraction`` of them replaced by gross errors (0.5 rad, 50 mm per axis)."""
    rng = np.random.default_rng(seed)
    bad = rng.choice(len(cam_T_target), size=round(fraction * len(cam_T_target)), replace=False)
    out = cam_T_target.copy()
    for i in bad:
        error = np.concatenate((rng.normal(size=3) * 0.5, rng.normal(size=3) * 0.05))
        out[i] = gtsam.Pose3.Expmap(error).matrix() @ out[i]
    return out, bad


def test_robust_default_rejects_gross_outliers_and_leaves_clean_data_alone() -> None:
    """10 runs of the paper's set-up: with 40 % gross camera outliers every bad station is left out and the
    error is within 1.2x that of the same solve on the clean stations alone; on clean data the default
    equals robust=None exactly (measured: 1.00x / 1.00x; 0.087 deg / 0.59 mm vs 0.055 / 0.44 on 18 clean)."""
    with_outliers, clean_only = [], []
    for seed in range(10):
        d = sim.simulate(seed, noise_model=1)
        plain = ghe.calibrate(d.base_T_tcp, d.cam_T_target, robust=None)
        default = ghe.calibrate(d.base_T_tcp, d.cam_T_target)
        assert default.hand_eye.equals(plain.hand_eye, 1e-12) and default.inliers.all()
        C, bad = _gross(d.cam_T_target, 0.4, seed)
        r = ghe.calibrate(d.base_T_tcp, C)
        assert set(np.flatnonzero(~r.inliers)) == set(bad)
        assert np.all(r.outliers[bad]) and r.to_dict()["residuals"][bad[0]]["inlier"] is False
        good = np.setdiff1d(np.arange(d.n), bad)
        ref = ghe.calibrate(d.base_T_tcp[good], d.cam_T_target[good], robust=None)
        with_outliers.append(pose_difference(r.hand_eye, d.tcp_T_cam))
        clean_only.append(pose_difference(ref.hand_eye, d.tcp_T_cam))
    rms = lambda e: np.sqrt(np.mean(np.square(e), axis=0))
    assert np.all(rms(with_outliers) <= 1.2 * rms(clean_only)), (rms(with_outliers), rms(clean_only))


def test_given_camera_covariances_are_scaled_and_used() -> None:
    """Camera-dominated noise with known per-station covariances (PnP-like, 4x larger along the optical
    axis, growing with distance): the common scale is recovered within 15 % (100 stations), and on 18
    stations over 30 runs the hand-eye error is smaller than without them (measured: 0.128 deg / 0.69 mm
    with, 0.171 deg / 1.26 mm without)."""
    rng = np.random.default_rng(12)
    d = gaussian_stations(12, 100, 0.05 * ISO, 0 * ISO)
    depth = np.linalg.norm(se3_inv(d["cam_T_target"])[:, :3, 3], axis=1)
    base = np.diag([ROT, ROT, ROT, TRA, TRA, 4 * TRA]) ** 2
    covs = np.array([base * (z / 0.3) ** 2 for z in depth])
    noisy = np.array([gtsam.Pose3.Expmap(rng.multivariate_normal(np.zeros(6), 4.0 * c)).matrix() @ C
                      for c, C in zip(covs, d["cam_T_target"])])
    r = ghe.calibrate(d["base_T_tcp"], noisy, camera_covariances=covs)
    assert r.noise_components["camera.given"] == pytest.approx(2.0, rel=0.15)
    with pytest.raises(ValueError, match="positive definite"):
        ghe.calibrate(d["base_T_tcp"], noisy, camera_covariances=-covs)
    with pytest.raises(ValueError, match="one 6x6 per station"):
        ghe.calibrate(d["base_T_tcp"], noisy, camera_covariances=covs[:5])

    with_cov, without = [], []
    for seed in range(30):
        rng = np.random.default_rng(seed)
        d = gaussian_stations(300 + seed, 18, 0.05 * ISO, 0 * ISO)
        depth = np.linalg.norm(se3_inv(d["cam_T_target"])[:, :3, 3], axis=1)
        covs = np.array([base * (z / 0.3) ** 2 for z in depth])
        noisy = np.array([gtsam.Pose3.Expmap(rng.multivariate_normal(np.zeros(6), 4.0 * c)).matrix() @ C
                          for c, C in zip(covs, d["cam_T_target"])])
        with_cov.append(pose_difference(ghe.calibrate(d["base_T_tcp"], noisy, camera_covariances=covs).hand_eye,
                                        d["tcp_T_cam"]))
        without.append(pose_difference(ghe.calibrate(d["base_T_tcp"], noisy).hand_eye, d["tcp_T_cam"]))
    rms = lambda e: np.sqrt(np.mean(np.square(e), axis=0))
    assert np.all(rms(with_cov) < rms(without)), (rms(with_cov), rms(without))


@pytest.mark.parametrize("n", [5, variance.VECTORISED_INVERSE + 3])
def test_inverses_of_many_covariances_match_lapack(n: int) -> None:
    """sqrt_information and inverse_covariances (vectorised over the stations from VECTORISED_INVERSE on)
    equal numpy's per-station inverses to rounding, on covariances of mixed rad^2 / m^2 scales."""
    rng = np.random.default_rng(4)
    M = rng.normal(size=(n, 6, 6))
    scale = np.sqrt(np.r_[1e-6, 1e-6, 1e-6, 1e-7, 1e-7, 1e-7])
    cov = scale[:, None] * (M @ np.swapaxes(M, 1, 2)) * scale + np.diag([1e-9] * 3 + [1e-10] * 3)
    expected = np.linalg.inv(cov)
    S = variance.sqrt_information(cov)
    atol = 1e-9 * np.abs(expected).max()
    np.testing.assert_allclose(np.swapaxes(S, 1, 2) @ S, expected, rtol=1e-9, atol=atol)
    np.testing.assert_array_equal(np.triu(S, 1), 0.0)  # the inverse of a Cholesky factor: lower triangular
    np.testing.assert_allclose(variance.inverse_covariances(cov), expected, rtol=1e-9, atol=atol)
    L = np.linalg.cholesky(cov)
    np.testing.assert_allclose(S, np.linalg.inv(L), rtol=1e-12, atol=1e-12 * np.abs(S).max())
    with pytest.raises(np.linalg.LinAlgError):
        variance.sqrt_information(-cov)


@pytest.mark.parametrize("n", [5, variance.VECTORISED_INVERSE + 3])
def test_squared_distances_and_log_determinants_match_numpy(n: int) -> None:
    """squared_distances_logdets (a vectorised Cholesky substitution from VECTORISED_INVERSE stations on) gives
    numpy's ``r^T inv(Cov) r`` and ``log det Cov`` to rounding."""
    rng = np.random.default_rng(6)
    M = rng.normal(size=(n, 6, 6))
    scale = np.sqrt(np.r_[1e-6, 1e-6, 1e-6, 1e-7, 1e-7, 1e-7])
    cov = scale[:, None] * (M @ np.swapaxes(M, 1, 2)) * scale + np.diag([1e-9] * 3 + [1e-10] * 3)
    r = rng.normal(size=(n, 6)) * scale
    d2, logdet = variance.squared_distances_logdets(cov, r)
    np.testing.assert_allclose(d2, np.einsum("na,na->n", r, np.linalg.solve(cov, r[..., None])[..., 0]), rtol=1e-9)
    np.testing.assert_allclose(logdet, np.linalg.slogdet(cov)[1], rtol=1e-12)
