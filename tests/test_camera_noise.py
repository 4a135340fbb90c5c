"""The camera's errors where they arise: the target-frame camera groups, their maps and their models.

The maps G_i of ``camera_target`` / ``camera_sight`` (:mod:`gtsam_handeye.weighting.camera_maps`) are checked
against finite differences of the station residual with respect to the perturbation they stand for; the
ladder keeps "target" on OpenCV's protocol (rvec noise of the target pose, robot exact) and gains accuracy
there. Seeds are fixed; margins are stated next to each assertion.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye.factors.factories import motion_term, station_term
from gtsam_handeye.factors.terms import StationTerm
from gtsam_handeye.geometry.poses import pose_difference, se3, se3_inv, so3_exp
from gtsam_handeye.paper import protocols as pr
from gtsam_handeye.weighting import camera_maps, fitting, variance


def _pose(rng: np.random.Generator, scale: float) -> np.ndarray:
    return se3(so3_exp(rng.normal(size=3)), scale * rng.normal(size=3))


def _exp(xi: np.ndarray) -> np.ndarray:
    return gtsam.Pose3.Expmap(xi).matrix()


def _stations(setup: str, scale: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """X, Z, B (n, 4, 4) and the camera readings (sensor units) of noise-free stations."""
    rng = np.random.default_rng(1)
    X, Z = _pose(rng, 0.3), _pose(rng, 1.0)
    B = np.array([_pose(rng, 1.0) for _ in range(4)])
    F = se3_inv(Z) @ B @ X  # fixed_T_mounted in metres
    C = se3_inv(F) if setup == "eye_in_hand" else F.copy()
    C[:, :3, 3] /= 1.0 if scale is None else scale
    return X, Z, B, C


def _perturbed(name: str, C: np.ndarray, d: np.ndarray, scale: float) -> np.ndarray:
    """The camera reading C (sensor units) with the error d (6,) of group ``name``, [rad, m]."""
    metric = C.copy()
    metric[:3, 3] *= scale
    if name == "camera":
        out = _exp(d) @ metric
    elif name in ("camera_target", "camera_planar"):  # camera_planar: the camera_target map (times its root)
        out = metric @ _exp(d)
    else:
        S = camera_maps.sight_frames(metric[None])[0]
        out = S @ _exp(d) @ se3_inv(S) @ metric
    out[:3, 3] /= scale
    return out


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
@pytest.mark.parametrize("scale", [None, 1.7])
def test_camera_maps_match_finite_differences(setup: str, scale: float | None) -> None:
    """G_i of every camera group equals d r_i / d e (central differences, 1e-6 step) up to one sign per
    set-up (the sign does not enter a covariance); with a scale the lever arms are in metres."""
    X, Z, B, C = _stations(setup, scale)
    kw = {} if scale is None else {"scale_key": 2}
    poses = {0: X, 1: Z} if scale is None else {0: X, 1: Z, 2: np.array([scale])}
    frame = "mounted" if setup == "eye_in_hand" else "fixed"

    def residuals(readings: np.ndarray) -> np.ndarray:
        term = station_term(0, 1, B, readings, setup, "gaussian", **kw)
        return np.asarray(term.residual(list(poses.values()), False)[0]).reshape(len(B), 6)

    term = station_term(0, 1, B, C, setup, "gaussian", **kw)
    maps = variance.group_maps(term, poses, frame)
    signs = set()
    for name in ("camera", *camera_maps.TARGET_GROUPS):
        G = maps[name]
        assert G is not None
        for i in range(len(B)):
            J = np.zeros((6, 6))
            for k in range(6):
                d = np.zeros(6)
                d[k] = 1e-6
                plus, minus = C.copy(), C.copy()
                plus[i] = _perturbed(name, C[i], d, scale or 1.0)
                minus[i] = _perturbed(name, C[i], -d, scale or 1.0)
                J[:, k] = (residuals(plus)[i] - residuals(minus)[i]) / 2e-6
            sign = 1.0 if np.abs(J - G[i]).max() < np.abs(J + G[i]).max() else -1.0
            signs.add(sign)
            np.testing.assert_allclose(sign * J, G[i], atol=1e-6)
    assert len(signs) == 1


def test_sight_frames_look_along_the_line_of_sight() -> None:
    """cam_T_sight: the origin at the target's, z along cam_t_target / |cam_t_target|, a rotation."""
    rng = np.random.default_rng(2)
    C = np.array([_pose(rng, 2.0) for _ in range(20)] + [se3(np.eye(3), np.array([0.0, 0.0, -1.0]))])
    S = camera_maps.sight_frames(C)
    u = C[:, :3, 3] / np.linalg.norm(C[:, :3, 3], axis=1)[:, None]
    np.testing.assert_allclose(S[:, :3, 2], u, atol=1e-12)
    np.testing.assert_allclose(S[:, :3, 3], C[:, :3, 3])
    np.testing.assert_allclose(np.swapaxes(S[:, :3, :3], 1, 2) @ S[:, :3, :3], np.broadcast_to(np.eye(3), (21, 3, 3)),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(S[:, :3, :3]), 1.0)


def test_target_groups_have_no_map_on_motions() -> None:
    """A motion term holds no pose of the target: the target-frame groups are not applicable there, and the
    models that use them are refused by name."""
    X, _, B, C = _stations("eye_in_hand", None)
    term = motion_term(0, se3_inv(B[:-1]) @ B[1:], C[:-1] @ se3_inv(C[1:]), "gaussian")
    maps = variance.group_maps(term, {0: X}, "mounted")
    assert all(maps[name] is None for name in camera_maps.TARGET_GROUPS)
    assert not fitting.applicable("target", term) and fitting.applicable("camera", term)
    d = pr.opencv_dataset(np.random.default_rng(0), "eye_in_hand")
    with pytest.raises(ValueError, match="formulation='AX=ZB'"):
        ghe.calibrate(d.base_T_tcp, d.cam_T_target, "AX=XB", noise="target")


def test_auto_keeps_the_target_model_where_the_camera_errs_about_the_target() -> None:
    """OpenCV's protocol eye-in-hand (rvec noise of cam_T_target, robot exact; 12 tests of 10 stations):
    "auto" keeps "target" in most tests and its mean hand-eye error is at least 20 % below the isotropic
    model's in rotation and translation (measured: 0.0015 vs 0.0025 rad, 9.6 vs 13.1 mm)."""
    errors: dict[str, list[tuple[float, float]]] = {"auto": [], "isotropic": []}
    kept = []
    for k in range(12):
        d = pr.opencv_dataset(np.random.default_rng([0, k]), "eye_in_hand")
        for noise, found in errors.items():
            r = ghe.calibrate(d.base_T_tcp, d.cam_T_target, noise=noise)
            found.append(pose_difference(r.hand_eye.matrix(), d.tcp_T_mounted))
            if noise == "auto":
                kept.append(r.noise_model)
    assert sum(m in ("target", "sight") for m in kept) >= 9, kept
    auto, iso = np.mean(errors["auto"], axis=0), np.mean(errors["isotropic"], axis=0)
    assert (auto < 0.8 * iso).all(), (auto, iso)


def test_richer_models_need_residual_degrees_of_freedom_for_their_components() -> None:
    """At :data:`fitting.MIN_ROWS_PER_COMPONENT` = 10 residual degrees of freedom per component (6 n - 12 on n
    stations): "target" (4 components) needs 9 stations, "tool" (5) 11, "sight" (7) 14, "anisotropic" (18) 32; and
    ``calibrate()`` on 7 stations never keeps (or screens) a model that is not supported."""
    d = pr.opencv_dataset(np.random.default_rng(0), "eye_in_hand")
    assert fitting.MIN_ROWS_PER_COMPONENT == 10
    B, C = np.concatenate([d.base_T_tcp] * 4), np.concatenate([d.cam_T_target] * 4)  # 40: only the count counts

    def term(n: int) -> StationTerm:  # n stations' term
        return station_term(0, 1, B[:n], C[:n], metric="gaussian")

    for model, first in (("target", 9), ("tool", 11), ("sight", 14), ("anisotropic", 32)):
        assert not fitting.supported(variance.MODELS[model], term(first - 1)), model
        assert fitting.supported(variance.MODELS[model], term(first)), model
    for k in range(4):
        d = pr.opencv_dataset(np.random.default_rng([1, k]), "eye_in_hand")
        r = ghe.calibrate(d.base_T_tcp[:7], d.cam_T_target[:7])
        assert r.noise_model == "isotropic", r.noise_model
        assert set(r.model_selection) == {"isotropic"}, r.model_selection


def test_camera_screens_get_the_aic_allowance_on_few_stations_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """On 300 stations of isotropic robot noise (cap geometry, seeds 0-3) only the isotropic model is fitted:
    without ALLOWANCE_MAX_STATIONS the camera models' AIC screen fits `target` in 1 of the 4 (measured)."""
    from gtsam_handeye.paper import geometries, noise_cases

    fitted: list[str] = []
    fit = fitting.fit

    def counting(term, model, *args, **kwargs):  # type: ignore[no-untyped-def]
        fitted.append(model)
        return fit(term, model, *args, **kwargs)

    monkeypatch.setattr(fitting, "fit", counting)
    for seed in range(4):
        truth = geometries.cap_geometry(np.random.default_rng(seed), 300)
        d = noise_cases.simulate_measurements(truth, noise_cases.CASES["robot_isotropic"],
                                              np.random.default_rng([seed, 1]))
        assert ghe.calibrate(d.base_T_tcp, d.cam_T_target).noise_model == "isotropic"
    assert set(fitted) == {"isotropic"}
    fitted.clear()
    monkeypatch.setattr(fitting, "ALLOWANCE_MAX_STATIONS", 10**9)
    for seed in range(4):
        truth = geometries.cap_geometry(np.random.default_rng(seed), 300)
        d = noise_cases.simulate_measurements(truth, noise_cases.CASES["robot_isotropic"],
                                              np.random.default_rng([seed, 1]))
        ghe.calibrate(d.base_T_tcp, d.cam_T_target)
    assert "target" in fitted  # the rule is what keeps the fits away (the test can fail)
