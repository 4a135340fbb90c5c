"""The ``planar`` camera model: a PnP covariance of a virtual planar target predicted at each station's pose.

The projections' Jacobian is checked against central differences, the predicted covariance against
:func:`gtsam_handeye.camera.pnp_covariance` of the same points (an independent implementation); on data
simulated with this noise (fixed seeds) the model recovers the target's size and its scale, and the ladder
chooses it. Margins are stated next to each assertion.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import adjoint, pose_difference, se3_inv
from gtsam_handeye.paper import geometries, simulation
from gtsam_handeye.weighting import camera_planar, variance

SHAPE = (0.08, 0.05)  # half-sizes [m] of the simulated target
THETA = 4e-7  # the scale: 4 sigma_px^2 / (N f^2)


def _poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """cam_T_target (n, 4, 4) on the cap geometry (0.3-0.7 m, tilts up to 65 deg)."""
    return se3_inv(geometries.cap_stations(rng, n))


def _project(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    p = T[:3, :3] @ x + T[:3, 3]
    return p[:2] / p[2]


def test_projection_jacobians_match_finite_differences() -> None:
    """d pi(T Exp(xi) x) / d xi at xi = 0 within 1e-7 (central differences, step 1e-6)."""
    T = _poses(np.random.default_rng(3), 3)
    x = camera_planar.virtual_points(SHAPE)
    J = camera_planar.projection_jacobians(T, x)
    h = 1e-6
    for n in range(len(T)):
        for m in range(len(x)):
            num = np.zeros((2, 6))
            for k in range(6):
                e = np.zeros(6)
                e[k] = h
                plus, minus = T[n] @ gtsam.Pose3.Expmap(e).matrix(), T[n] @ gtsam.Pose3.Expmap(-e).matrix()
                num[:, k] = (_project(plus, x[m]) - _project(minus, x[m])) / (2 * h)
            np.testing.assert_allclose(J[n, m], num, atol=1e-7)


def test_planar_shapes_are_the_pnp_covariance_of_the_virtual_target() -> None:
    """Ad(T) S_i Ad(T)^T (sigma_px / f)^2 equals ghe.pnp_covariance of the four points (1e-9 relative)."""
    T = _poses(np.random.default_rng(4), 4)
    f, sigma = 800.0, 0.4
    K = np.array([[f, 0.0, 640.0], [0.0, f, 480.0], [0.0, 0.0, 1.0]])
    x = camera_planar.virtual_points(SHAPE)
    S = camera_planar.planar_shapes(T, SHAPE)
    L = camera_planar.planar_root(T, SHAPE)
    np.testing.assert_allclose(L @ np.swapaxes(L, 1, 2), S, rtol=1e-9, atol=0)
    for Ti, Si in zip(T, S):
        px = np.array([K[:2, :2] @ _project(Ti, xi) + K[:2, 2] for xi in x])
        expected = ghe.pnp_covariance(x, px, K, Ti, sigma_px=sigma)
        A = adjoint(Ti)
        np.testing.assert_allclose(A @ Si @ A.T * (sigma / f) ** 2, expected, rtol=1e-9, atol=1e-18)


def test_shape_is_for_the_planar_group_only() -> None:
    with pytest.raises(ValueError, match="camera_planar"):
        variance.NoiseGroup("camera_target", "rotation", (0.1, 0.1))
    with pytest.raises(ValueError, match="planar"):
        variance.NoiseGroup("camera", "planar")
    with pytest.raises(ValueError, match="half-sizes"):
        variance.NoiseGroup("camera_planar", "planar", (0.1, -1.0))


def _simulated(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """X, Z, robot readings (exact), camera readings with the planar noise, their true errors (n, 6)."""
    rng = np.random.default_rng(seed)
    X = simulation.random_hand_eye(rng, geometries.CAP_HAND_EYE_NORM_M)
    Z = simulation.random_hand_eye(rng, geometries.CAP_ROBOT_WORLD_NORM_M)
    C = _poses(rng, n)
    B = Z @ se3_inv(C) @ se3_inv(X)
    L = camera_planar.planar_root(C, SHAPE)
    e = np.sqrt(THETA) * np.einsum("nij,nj->ni", L, rng.standard_normal((n, 6)))
    C_meas = np.array([Ci @ gtsam.Pose3.Expmap(ei).matrix() for Ci, ei in zip(C, e)])
    return X, Z, B, C_meas, e


def test_choose_shape_recovers_the_target_size() -> None:
    """The profile log-likelihood of the true errors (40 stations, seed 5) peaks within a factor 1.3 of each
    half-size (the search's fine step is 2^(1/4) = 1.19)."""
    _, _, _, C, e = _simulated(5, 40)

    def score(shape: tuple[float, float]) -> float:
        S = camera_planar.planar_shapes(C, shape)
        q = np.einsum("ni,ni->n", e, np.linalg.solve(S, e[..., None])[..., 0])
        theta = q.mean() / 6.0
        return float(-0.5 * (6 * len(e) * np.log(theta) + np.linalg.slogdet(S)[1].sum() + q.sum() / theta))

    sx, sy = camera_planar.choose_shape(score, C)
    assert abs(np.log(sx / SHAPE[0])) < np.log(1.3) and abs(np.log(sy / SHAPE[1])) < np.log(1.3), (sx, sy)


def test_planar_model_recovers_its_scale_and_is_chosen() -> None:
    """On 40 stations of this noise (robot exact, seed 6): noise='planar' estimates the scale within 30 % (its
    relative standard error sqrt(2 / 240) is 9 %, the size's choice adds to it), beats the isotropic model's
    hand-eye errors, and noise='auto' chooses it."""
    X, Z, B, C, _ = _simulated(6, 40)
    planar = ghe.calibrate(B, C, setup="eye_in_hand", noise="planar")
    assert planar.noise_model == "planar"
    assert abs(planar.noise_components["camera_planar.scale"] ** 2 / THETA - 1.0) < 0.3, planar.noise_components
    iso = ghe.calibrate(B, C, setup="eye_in_hand", noise="isotropic")
    err = [np.hypot(*np.array(pose_difference(r.hand_eye.matrix(), X)) * (1.0, 100.0)) for r in (planar, iso)]
    assert err[0] < err[1]
    auto = ghe.calibrate(B, C, setup="eye_in_hand")
    assert auto.noise_model == "planar"


def test_planar_model_is_refused_with_motions() -> None:
    X, Z, B, C, _ = _simulated(7, 12)
    with pytest.raises(ValueError, match="planar"):
        ghe.calibrate(B, C, setup="eye_in_hand", noise="planar", formulation="AX=XB")
