"""calibrate() beyond a metric camera in a fixed world: an estimated scale, a drifting world, formulation
"auto", and calibrate_streams() with a clock offset (gtsam_handeye.pipeline.extended, gtsam_handeye.pipeline.choice,
gtsam_handeye.pipeline.streams).

The drift model takes seconds per call: its recordings are 2-3 s long and each is calibrated once (module
fixtures); the whole file runs in about half a minute.
"""

from __future__ import annotations

import json

import gtsam
import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye.factors.terms import StationTerm
from gtsam_handeye.geometry.poses import se3_inv
from gtsam_handeye.geometry.residuals import scale_translations
from gtsam_handeye.paper import simulation as sim
from gtsam_handeye.paper.recordings import simulate_recording
from gtsam_handeye.pipeline.streams import EDGE_S
from gtsam_handeye.results import CalibrationResult

TRUE_SCALE = 2.0  # metres per camera unit: the camera translations are halved
#: Small VO and robot noise of the recordings [rad, m] (VO: camera frame, before the scale; robot: tcp frame).
NOISE = {"vo_sigma_rot": 1e-3, "vo_sigma_tra": 5e-4, "robot_sigma_rot": 2e-4, "robot_sigma_tra": 1e-4}


def _paper(seed: int, noise_model: int):
    """The paper's simulation with the camera in half-metres: (data, cam_T_target in camera units)."""
    data = sim.simulate(seed, noise_model=noise_model)
    return data, scale_translations(data.cam_T_target, 1.0 / TRUE_SCALE)


def _hand_eye_error(result, truth: np.ndarray) -> np.ndarray:
    """The estimate's error as a right tangent of the truth, (6,) [rad, m], rotation first (as hand_eye_std)."""
    return gtsam.Pose3.Logmap(gtsam.Pose3(se3_inv(truth) @ result.hand_eye.matrix()))


# ---------------------------------------------------------------- the scale


@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_scale_estimated_on_the_paper_simulation(formulation: str) -> None:
    """Measured (seed 1): scale 1.99948 +- 0.0022 (AX=ZB, -0.24 sigma), 1.99494 +- 0.0041 (AX=XB, -1.24 sigma);
    the hand-eye error at most 0.64 (AX=ZB) / 2.2 (AX=XB) of its sigma per coordinate. Bounds: 3 sigma and 1 %
    for the scale, 4 sigma per hand-eye coordinate (two-sided 6e-5 each for a Gaussian error)."""
    data, cam = _paper(1, noise_model=1)
    result = ghe.calibrate(data.base_T_tcp, cam, scale="estimate", formulation=formulation)
    assert result.formulation == formulation and result.initializer == "andreff-scaled"
    assert result.scale_std is not None and 0 < result.scale_std < 0.01
    assert abs(result.scale - TRUE_SCALE) < 3 * result.scale_std
    assert abs(result.scale / TRUE_SCALE - 1) < 0.01
    error = _hand_eye_error(result, data.tcp_T_cam)
    assert np.all(np.abs(error) < 4 * result.hand_eye_std), error / result.hand_eye_std
    assert result.robot_world_track.shape == (0, 4, 4) and result.time_offset is None


@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_scale_recovered_exactly_from_noise_free_data(formulation: str) -> None:
    """Noise-free stations: the scale to 1e-6 (measured 1e-15) and the hand-eye to 1e-9 (measured 3e-16)."""
    data, cam = _paper(1, noise_model=0)
    result = ghe.calibrate(data.base_T_tcp, cam, scale="estimate", formulation=formulation)
    assert result.scale == pytest.approx(TRUE_SCALE, rel=1e-6)
    np.testing.assert_allclose(result.hand_eye.matrix(), data.tcp_T_cam, rtol=0, atol=1e-9)
    if formulation == "AX=ZB":
        np.testing.assert_allclose(result.robot_world.matrix(), data.base_T_target, rtol=0, atol=1e-9)


@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_scale_survives_the_result_file(formulation: str) -> None:
    data, cam = _paper(2, noise_model=1)
    result = ghe.calibrate(data.base_T_tcp, cam, scale="estimate", formulation=formulation)
    entry = json.loads(json.dumps(result.to_dict()))  # through JSON, as a result file
    assert entry["camera_scale"] == {"scale_m_per_unit": result.scale, "std": result.scale_std, "estimated": True}
    loaded = CalibrationResult.from_dict(entry)
    assert loaded.scale == result.scale and loaded.scale_std == result.scale_std
    assert loaded.formulation == formulation
    np.testing.assert_array_equal(loaded.hand_eye.matrix(), result.hand_eye.matrix())
    metric = CalibrationResult.from_dict(ghe.calibrate(data.base_T_tcp, data.cam_T_target).to_dict())
    assert metric.scale == 1.0 and metric.scale_std is None


def _golden_section(f, a: float, b: float, tol: float) -> float:
    """The minimiser of a unimodal f on [a, b], to ``tol``."""
    g = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


@pytest.mark.parametrize("seed", [1, 3])
def test_scale_minimises_the_gaussian_cost(seed: int) -> None:
    """At the joint optimum the cost's derivative in the scale is zero, so with the hand-eye and robot-world held
    at the result a 1-D search over the scale alone must land on result.scale. The cost is rebuilt here from
    the documented "isotropic" model: per station ``Cov_i = s_tr^2 diag(I, 0) + s_tt^2 diag(0, I) +
    s_br^2 Ad(inv(M_i)) diag(I, 0) Ad(inv(M_i))^T`` (robot errors in the tcp and, rotation only, base frames),
    with the reported components. Measured: 3.8e-7 (seed 1) and 1.2e-7 (seed 3) relative, at most 5.5e-7 over
    seeds 1-5 (the reported components are re-estimated once after the last solve, by < 1 %: the weights of
    the returned estimate differ from them by that); the cost 0.1 % off the scale is 42-53 higher."""
    data, cam = _paper(seed, noise_model=1)
    result = ghe.calibrate(data.base_T_tcp, cam, scale="estimate", noise="isotropic")
    assert result.noise_model == "isotropic" and result.inliers.all()
    sigma = result.noise_components
    X, Z = result.hand_eye.matrix(), result.robot_world.matrix()
    term = StationTerm(1, 2, data.base_T_tcp, se3_inv(cam), "gaussian", scale_key=3)
    rot, tra = np.diag([1.0, 1, 1, 0, 0, 0]), np.diag([0.0, 0, 0, 1, 1, 1])
    covs = []
    for M in data.base_T_tcp:
        Ad = gtsam.Pose3(M).inverse().AdjointMap()
        covs.append(sigma["robot_tcp.rot"] ** 2 * rot + sigma["robot_tcp.tra"] ** 2 * tra
                    + sigma["robot_base.rot"] ** 2 * Ad @ rot @ Ad.T)
    information = np.linalg.inv(np.array(covs))

    def cost(s: float) -> float:
        r = term.residual([X, Z, np.array([s])], False)[0]
        return float(np.einsum("ni,nij,nj->", r, information, r))

    best = _golden_section(cost, 0.99 * result.scale, 1.01 * result.scale, 1e-12)
    assert best == pytest.approx(result.scale, rel=1e-6)
    assert cost(result.scale * (1 + 1e-3)) > cost(result.scale) + 1.0
    assert cost(result.scale * (1 - 1e-3)) > cost(result.scale) + 1.0


# ---------------------------------------------------------------- a drifting world


@pytest.fixture(scope="module")
def drifting():
    """A 2 s recording (61 frames) of a VO in camera units (scale 2) whose map drifts 1.5 mm per frame and axis,
    and its drift-model calibration."""
    rec = simulate_recording(0, duration=2.0, scale=TRUE_SCALE, drift_tra=1.5e-3, **NOISE)
    B, C = rec.stations()
    return rec, ghe.calibrate(B, C, scale="estimate", formulation="drift")


def test_drift_model_estimates_scale_and_walk(drifting) -> None:
    """Measured (seed 0): scale 2.0015 +- 0.070 (+0.02 sigma); drift.tra 1.51 mm (true 1.5 mm). Bounds: 3 sigma
    and a factor 1.5 (the walk's sigma from 60 steps x 3 axes has a relative sigma of ~5 %, more with the VO
    noise it must be told apart from; over seeds 0-25 it was 1.0-1.8 mm)."""
    rec, result = drifting
    assert result.formulation == "drift"
    assert abs(result.scale - TRUE_SCALE) < 3 * result.scale_std
    assert result.robot_world_track.shape == (rec.n, 4, 4)
    np.testing.assert_array_equal(result.robot_world_track[0], result.robot_world.matrix())
    walk = result.noise_components["drift.tra"]  # metres per frame and axis
    assert 1.5e-3 / 1.5 < walk < 1.5e-3 * 1.5
    assert result.residuals.shape == (rec.n, 2) and result.inliers.shape == (rec.n,)


def test_drift_track_follows_the_true_map(drifting) -> None:
    """The per-station robot-world poses follow the true drifting map: their displacement from station 0 is
    the map's to an RMS of 0.19 of the map's own RMS displacement (measured 2.6 mm of 14.3 mm; bound 0.4: the
    track is as precise as the stations, whose hand-eye translation is known to ~1.5 cm only in this model)."""
    rec, result = drifting
    moved_true = rec.base_T_world[:, :3, 3] - rec.base_T_world[0, :3, 3]
    moved = result.robot_world_track[:, :3, 3] - result.robot_world_track[0, :3, 3]
    rms_true = np.sqrt(np.mean(np.sum(moved_true**2, axis=1)))
    assert rms_true > 5e-3
    assert np.sqrt(np.mean(np.sum((moved - moved_true) ** 2, axis=1))) < 0.4 * rms_true


def test_drift_result_survives_the_result_file(drifting) -> None:
    _, result = drifting
    loaded = CalibrationResult.from_dict(json.loads(json.dumps(result.to_dict())))
    assert loaded.formulation == "drift" and loaded.scale == result.scale and loaded.scale_std == result.scale_std


@pytest.mark.xfail(strict=True, reason="drift model: the scale is biased low / its std too small (see the test)")
def test_drift_model_scale_within_3_sigma_seed_21() -> None:
    """The drift model's scale error over seeds 0-25 (2 s, this file's noise; seeds 8 and 16 refused as
    rotating about one axis): z = (scale - 2) / scale_std has mean -1.1 and spread 1.4 over 23 seeds (expected
    0 and 1), every z in -5.4 .. +1.5; seed 21: scale 1.815 +- 0.035, z = -5.4 (seed 6: -4.6, seed 17: -3.2).
    Without VO noise (robot noise only) the mean is still -0.7 over 13 seeds."""
    rec = simulate_recording(21, duration=2.0, scale=TRUE_SCALE, drift_tra=1.5e-3, **NOISE)
    result = ghe.calibrate(*rec.stations(), scale="estimate", formulation="drift")
    assert abs(result.scale - TRUE_SCALE) < 3 * result.scale_std


# ---------------------------------------------------------------- formulation "auto"


@pytest.mark.parametrize("drift, allowed", [(0.0, {"AX=ZB"}), (2e-3, {"drift", "AX=XB"})])
def test_auto_chooses_by_the_evidence(drift: float, allowed: set[str]) -> None:
    """Measured (seed 0): without drift the score test's gain 0.0 (<= the penalty 11.8): AX=ZB, the drift
    model not fitted (both fitted: 2 x log-evidence gain -0.4); 2 mm drift per frame: gain 411: drift."""
    rec = simulate_recording(0, duration=2.0, drift_tra=drift, **NOISE)
    result = ghe.calibrate(*rec.stations(), formulation="auto")
    assert result.formulation in allowed
    assert result.formulation_reason.startswith(result.formulation + ":")
    assert ("does not explain" in result.formulation_reason) == (drift == 0.0)


@pytest.mark.parametrize("scale", [1.0, TRUE_SCALE])
def test_auto_keeps_ax_zb_without_fitting_the_drift_model(scale: float, monkeypatch) -> None:
    """No drift: the score test at the AX=ZB solution decides; the result is formulation="AX=ZB"'s, to the bit."""
    from gtsam_handeye.pipeline import choice

    rec = simulate_recording(1, duration=2.0, scale=scale, **NOISE)
    B, C = rec.stations()
    options = {"scale": "estimate"} if scale != 1.0 else {}
    plain = ghe.calibrate(B, C, **options)
    real = choice.solve_joint

    def no_drift(*args, **kwargs):
        assert not kwargs.get("drift"), "the drift model was fitted"
        return real(*args, **kwargs)

    monkeypatch.setattr(choice, "solve_joint", no_drift)
    auto = ghe.calibrate(B, C, formulation="auto", **options)
    assert auto.formulation == "AX=ZB" and "the drift model was not fitted" in auto.formulation_reason
    np.testing.assert_array_equal(auto.hand_eye.matrix(), plain.hand_eye.matrix())
    np.testing.assert_array_equal(auto.covariance_hand_eye, plain.covariance_hand_eye)
    assert auto.scale == plain.scale and auto.warnings == plain.warnings


def test_auto_keeps_ax_xb_without_fitting_the_drift_model(monkeypatch) -> None:
    """A drift of 5 mm and 0.1 deg per frame, far above the stations' noise: the score test shows it, its moment
    estimates (measured 0.095 deg, 4.3 mm against the stations' 0.05 deg, 1.2 mm) keep AX=XB unfitted, as the
    evidence of both models fitted does (checked on seeds 0-2 with 3-5 mm, 0.05-0.1 deg)."""
    from gtsam_handeye.pipeline import choice

    monkeypatch.setattr(choice, "solve_joint", lambda *a, **k: pytest.fail("a joint model was fitted"))
    rec = simulate_recording(1, duration=4.0, drift_tra=5e-3, drift_rot=np.deg2rad(0.1),
                             vo_sigma_rot=np.deg2rad(0.05), vo_sigma_tra=0.2e-3, robot_sigma_rot=np.deg2rad(0.02),
                             robot_sigma_tra=0.05e-3)
    result = ghe.calibrate(*rec.stations(), formulation="auto")
    assert result.formulation == "AX=XB" and "the drift model was not fitted" in result.formulation_reason


@pytest.mark.parametrize("scale", [1.0, TRUE_SCALE])
def test_auto_skips_the_richer_ax_zb_fits_of_a_drifting_world(scale: float, monkeypatch) -> None:
    """A drift of 2 mm per frame (0.02 deg: not evident from the moment estimates): the score test at the
    isotropic AX=ZB fit already shows it, so no richer noise model of the AX=ZB stations is fitted (and,
    with a scale, neither the AX=ZB calibration nor its joint solve); the drift model is kept, as when
    every model is fitted."""
    from gtsam_handeye.pipeline import choice
    from gtsam_handeye.weighting import fitting

    rec = simulate_recording(0, duration=2.0, scale=scale, drift_tra=2e-3, drift_rot=np.deg2rad(0.02), **NOISE)
    B, C = rec.stations()
    options = {"scale": "estimate"} if scale != 1.0 else {}
    real_auto, real_joint = fitting.fit_auto, choice.solve_joint

    def no_station_models(term, *args, **kwargs):
        assert not isinstance(term, StationTerm), "the richer models of the AX=ZB stations were fitted"
        return real_auto(term, *args, **kwargs)

    joints: list[bool] = []

    def joint(*args, **kwargs):
        joints.append(bool(kwargs.get("drift")))
        return real_joint(*args, **kwargs)

    monkeypatch.setattr(fitting, "fit_auto", no_station_models)
    monkeypatch.setattr(choice, "solve_joint", joint)
    result = ghe.calibrate(B, C, formulation="auto", **options)
    assert result.formulation == "drift"
    assert sorted(joints) == [False, True]  # the two candidates of the AX=XB start only


def test_auto_keeps_an_evident_drift_without_the_score_test(monkeypatch) -> None:
    """5 mm and 0.1 deg per frame: the moment estimates at the AX=ZB closed form's hand-eye already exceed
    the margin; AX=XB is kept without an AX=ZB fit or the score test, as the test would have kept it."""
    from gtsam_handeye.pipeline import choice

    rec = simulate_recording(1, duration=4.0, drift_tra=5e-3, drift_rot=np.deg2rad(0.1),
                             vo_sigma_rot=np.deg2rad(0.05), vo_sigma_tra=0.2e-3, robot_sigma_rot=np.deg2rad(0.02),
                             robot_sigma_tra=0.05e-3)
    B, C = rec.stations()
    real = choice._screen
    monkeypatch.setattr(choice, "_screen", lambda *a, **k: pytest.fail("the AX=ZB stations were fitted"))
    result = ghe.calibrate(B, C, formulation="auto")
    assert result.formulation == "AX=XB" and "the score test not needed" in result.formulation_reason
    monkeypatch.setattr(choice, "WALK_MARGIN", 1e9)  # no shortcut: both models fitted, the evidence decides
    monkeypatch.setattr(choice, "_screen", real)
    assert ghe.calibrate(B, C, formulation="auto").formulation == "AX=XB"


def test_auto_ax_zb_result_is_formulation_ax_zb_to_the_bit() -> None:
    """The AX=ZB result "auto" computes when the evidence keeps AX=ZB after the screen skipped it (with a
    scale: the joint AX=ZB solve) is what ``formulation="AX=ZB"`` returns."""
    from gtsam_handeye.pipeline import choice
    from gtsam_handeye.pipeline.options import CalibrationOptions

    rec = simulate_recording(1, duration=1.5, scale=TRUE_SCALE, **NOISE)
    B, C = rec.stations()
    plain = ghe.calibrate(B, C, scale="estimate")
    found = choice._axzb_result(B, C, CalibrationOptions(scale="estimate"), None, list(plain.warnings))
    np.testing.assert_array_equal(found.hand_eye.matrix(), plain.hand_eye.matrix())
    np.testing.assert_array_equal(found.covariance_hand_eye, plain.covariance_hand_eye)
    assert found.scale == plain.scale and found.formulation == "AX=ZB"


@pytest.mark.parametrize("with_nuisance", [False, True])
def test_the_score_test_is_the_restricted_likelihoods_derivative(with_nuisance: bool) -> None:
    """The score and the efficient information of the walk's two variances, computed by the O(n) sums, against
    the dense restricted log-likelihood of the linearised drift model (numerical derivative, traces of the
    6n x 6n matrices) on 25 stations with uneven steps; with a further unknown's Jacobian (``nuisance``, as a
    scale's) projected out with the term's own."""
    from gtsam_handeye.pipeline import standard
    from gtsam_handeye.pipeline.drift_score import _pinv, drift_score
    from gtsam_handeye.pipeline.options import CalibrationOptions
    from gtsam_handeye.weighting import variance

    rec = simulate_recording(0, duration=0.8, drift_tra=5e-4, **NOISE)
    B, C = rec.stations()
    options = CalibrationOptions(noise="camera", robust=None)
    fitted = standard.solve(B, C, options, []).solved
    w, values = fitted.weighting, fitted.values
    term, n = w.terms[0], w.terms[0].size
    steps = np.random.default_rng(1).uniform(0.5, 2.0, n - 1)
    nuisance = np.random.default_rng(2).normal(size=(n, 6, 1)) if with_nuisance else None
    test = drift_score(term, values, w.groups, w.variances, options.camera_frame, steps, nuisance)

    poses = term.poses_at(values)
    r, H = term.residual(poses, True)
    Q = variance.component_matrices(term, dict(zip(term.keys, poses)), w.groups, options.camera_frame)
    A = np.concatenate(H if nuisance is None else [*H, nuisance], axis=2).reshape(6 * n, -1)
    t = np.concatenate(([0.0], np.cumsum(steps)))
    G = np.zeros((6 * n, 6 * n))
    for i in range(n):
        G[6 * i:6 * i + 6, 6 * i:6 * i + 6] = H[1][i]

    def blocks(X: np.ndarray) -> np.ndarray:
        out = np.zeros((6 * n, 6 * n))
        for i in range(n):
            out[6 * i:6 * i + 6, 6 * i:6 * i + 6] = X[i]
        return out

    E = [np.diag([1.0] * 3 + [0.0] * 3), np.diag([0.0] * 3 + [1.0] * 3)]
    K = [G @ np.kron(np.minimum.outer(t, t), e) @ G.T for e in E]
    C_stations = blocks(variance.covariances(Q, w.variances))

    def reml(q: np.ndarray) -> tuple[float, np.ndarray]:
        V = C_stations + q[0] * K[0] + q[1] * K[1]
        Vi = np.linalg.inv(V)
        N = A.T @ Vi @ A
        P = Vi - Vi @ A @ np.linalg.solve(N, A.T @ Vi)
        return -0.5 * (np.linalg.slogdet(V)[1] + np.linalg.slogdet(N)[1] + r.reshape(-1) @ P @ r.reshape(-1)), P

    P = reml(np.zeros(2))[1]
    h = 1e-11
    numeric = [(reml(h * np.eye(2)[c])[0] - reml(-h * np.eye(2)[c])[0]) / (2 * h) for c in range(2)]
    np.testing.assert_allclose(test.score, numeric, rtol=1e-3)
    V = [blocks(Q[k]) for k in range(len(Q))]
    info = lambda X, Y: np.array([[0.5 * np.trace(P @ a @ P @ b) for b in Y] for a in X])
    efficient = info(K, K) - info(K, V) @ _pinv(info(V, V)) @ info(K, V).T
    np.testing.assert_allclose(test.information, efficient, rtol=1e-6)
    assert test.gain >= 0 and min(test.step) >= 0


@pytest.mark.parametrize("q, sigma, station_rtol", [((2e-3, 3e-3), (5e-4, 1e-3), 0.6),
                                                    ((1e-3, 1e-3), (1e-3, 1e-3), 0.15)])
def test_walk_moments_recover_a_random_walk(q: tuple, sigma: tuple, station_rtol: float) -> None:
    """Per-station robot-world poses on a random walk (uneven steps) with a station noise, 3000 stations: the
    walk's step within 10 % (measured 0.95-1.04 over seeds 0-5); the station noise within 15 % where it is as
    large as the step (0.97-1.02), within 60 % where the walk dominates it 9-16 times in variance (0.48-1.22:
    a small intercept under a steep line; the ratio step / station, what formulation="auto" compares with
    WALK_MARGIN = 1.5, is then 3 or more)."""
    from gtsam_handeye.geometry.poses import se3_inv
    from gtsam_handeye.pipeline.drift_score import walk_moments

    rng = np.random.default_rng(3)
    n, q_, sigma_ = 3000, np.array(q), np.array(sigma)
    steps = rng.uniform(0.5, 1.5, n - 1)
    walk = np.cumsum(np.concatenate([np.zeros((1, 6)), rng.normal(size=(n - 1, 6)) * np.sqrt(steps)[:, None]
                                     * np.repeat(q_, 3)]), axis=0)
    noisy = walk + rng.normal(size=(n, 6)) * np.repeat(sigma_, 3)
    Z = np.array([gtsam.Pose3(gtsam.Rot3.Expmap(v[:3]), v[3:]).matrix() for v in noisy])
    F = np.array([gtsam.Pose3.Expmap(v).matrix() for v in rng.normal(size=(n, 6)) * 0.3])
    X = gtsam.Pose3.Expmap(np.array([0.1, -0.2, 0.3, 0.05, 0.0, 0.1])).matrix()
    step, station = walk_moments(Z @ F @ se3_inv(X), X, F, steps)
    np.testing.assert_allclose(step, q_, rtol=0.1)
    np.testing.assert_allclose(station, sigma_, rtol=station_rtol)


# ---------------------------------------------------------------- stamped streams


@pytest.fixture(scope="module")
def streams():
    """3 s at 30 Hz (82 frames kept of 91), robot 200 Hz, camera clock 50 ms ahead, 2 ms stamp jitter."""
    return simulate_recording(0, duration=3.0, robot_rate=200.0, time_offset=0.05, jitter=2e-3, drop=0.1, **NOISE)


def test_calibrate_streams_estimates_the_offset(streams) -> None:
    """Measured (seed 0): d = 49.903 ms +- 0.251 ms (-0.39 sigma); jitter 1.69 ms (true 2 ms). Over seeds 0-5:
    |d - 50 ms| <= 0.40 ms, |z| <= 1.63. Bounds: 1.5 ms and 4 sigma; the jitter within a factor 1.5."""
    rec = streams
    result = ghe.calibrate_streams(rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps, rec.cam_T_target)
    assert abs(result.time_offset - 0.05) < 1.5e-3
    assert abs(result.time_offset - 0.05) < 4 * result.time_offset_std
    assert 2e-3 / 1.5 < result.noise_components["clock.jitter"] < 2e-3 * 1.5
    assert result.formulation == "AX=ZB" and not result.warnings
    np.testing.assert_array_equal(result.station_frames, np.arange(rec.n))
    error = _hand_eye_error(result, rec.tcp_T_cam)
    assert np.all(np.abs(error) < 4 * result.hand_eye_std), error / result.hand_eye_std
    loaded = CalibrationResult.from_dict(json.loads(json.dumps(result.to_dict())))
    assert loaded.time_offset == result.time_offset and loaded.time_offset_std == result.time_offset_std


def test_calibrate_streams_with_a_given_offset(streams) -> None:
    rec = streams
    result = ghe.calibrate_streams(rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps, rec.cam_T_target,
                                   time_offset=0.05)
    assert result.time_offset == 0.05 and result.time_offset_std == 0.0
    # The offset held, the stamps' jitter is still a variance component: 2 ms simulated, 1.68 ms estimated.
    assert 1e-3 < result.noise_components["clock.jitter"] < 3e-3


def test_calibrate_streams_leaves_out_frames_outside_the_robot_stream(streams) -> None:
    """The robot stream cut at 2.5 s: the frames whose robot time is later than 2.5 s - EDGE_S are left out, with
    a warning, and station_frames says which were kept."""
    rec = streams
    cut = rec.robot_stamps <= 2.5
    result = ghe.calibrate_streams(rec.robot_stamps[cut], rec.base_T_tcp[cut], rec.camera_stamps, rec.cam_T_target,
                                   time_offset=0.05)
    inside = np.flatnonzero(rec.camera_stamps - 0.05 <= 2.5 - EDGE_S)
    assert 0 < len(inside) < rec.n
    np.testing.assert_array_equal(result.station_frames, inside)
    assert len(result.residuals) == len(inside)
    assert any(f"{rec.n - len(inside)} camera frames outside the robot stream" in w for w in result.warnings)


def test_calibrate_streams_refusals(streams) -> None:
    rec = streams
    args = (rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps, rec.cam_T_target)
    with pytest.raises(ValueError, match="'estimate'"):
        ghe.calibrate_streams(*args, time_offset="soon")
    with pytest.raises(ValueError, match="formulation"):
        ghe.calibrate_streams(*args, formulation="AX=XB")
    with pytest.raises(ValueError, match="inside the robot stream"):
        ghe.calibrate_streams(rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps + 100.0, rec.cam_T_target,
                              time_offset=0.05)
    swapped = rec.camera_stamps.copy()
    swapped[[3, 4]] = swapped[[4, 3]]
    with pytest.raises(ValueError, match="camera_stamps"):
        ghe.calibrate_streams(rec.robot_stamps, rec.base_T_tcp, swapped, rec.cam_T_target)
    with pytest.raises(ValueError, match="robot_stamps"):
        ghe.calibrate_streams(rec.robot_stamps[::-1], rec.base_T_tcp, rec.camera_stamps, rec.cam_T_target)
    with pytest.raises(ValueError, match="cam_T_target has 81 poses for 82 stamps"):
        ghe.calibrate_streams(rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps, rec.cam_T_target[:-1])


# ---------------------------------------------------------------- refusals of calibrate


@pytest.mark.parametrize("option, value, named", [
    ("noise", "paper", "noise"),
    ("robust", "huber", "robust"),
    ("sigmas", (1e-3, 1e-3), "sigmas"),
    ("start_sigmas", (1e-3, 1e-3), "start_sigmas"),
])
@pytest.mark.parametrize("extended", [{"scale": "estimate"}, {"formulation": "drift"}, {"formulation": "auto"}])
def test_extended_calibration_refuses_what_it_cannot_take(option: str, value, named: str, extended: dict) -> None:
    data, cam = _paper(1, noise_model=1)
    with pytest.raises(ValueError, match=named):
        ghe.calibrate(data.base_T_tcp, cam, **extended, **{option: value})


def test_scale_must_be_metric_or_estimate() -> None:
    data, cam = _paper(1, noise_model=1)
    with pytest.raises(ValueError, match="scale"):
        ghe.calibrate(data.base_T_tcp, cam, scale="maybe")


def test_the_drift_model_takes_more_than_300_stations() -> None:
    """The drift model's re-estimation is sparse (no refusal above 300 stations any more): 331 frames (11 s at
    30 Hz, scale 2, 1 mm of drift per frame) in about 2 s of CPU. Measured (seed 0): scale 1.990 +- 0.015, every
    station's robot-world pose in the track, the walk's translation 1.08 mm per frame and axis (true 1 mm)."""
    rec = simulate_recording(0, duration=11.0, scale=TRUE_SCALE, drift_tra=1e-3, **NOISE)
    B, C = rec.stations()
    assert len(B) == 331
    result = ghe.calibrate(B, C, scale="estimate", formulation="drift")
    assert result.formulation == "drift" and result.robot_world_track.shape == (331, 4, 4)
    assert abs(result.scale - TRUE_SCALE) < 3 * result.scale_std
    assert 1e-3 / 1.5 < result.noise_components["drift.tra"] < 1e-3 * 1.5
