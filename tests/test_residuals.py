"""Every analytic Jacobian of gtsam_handeye.geometry.residuals against gtsam.utils.numerical_derivative."""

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

from gtsam_handeye.geometry import residuals
from gtsam_handeye.geometry.poses import random_rotation, skew

# Central differences with delta 1e-6 on functions with O(1) curvature: errors ~1e-9 are expected;
# 1e-7 leaves two orders of margin while a wrong term (O(0.1..1)) fails by six.
ATOL = 1e-7


def _pose(rng: np.random.Generator, scale: float = 0.3) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3(random_rotation(rng)), rng.normal(size=3) * scale)


def _noisy(T: np.ndarray, rng: np.random.Generator, size: float) -> gtsam.Pose3:
    return gtsam.Pose3(T).compose(gtsam.Pose3.Expmap(rng.normal(size=6) * size))


@pytest.mark.parametrize("metric", ["paper", "rms", "gaussian"])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("noise", [1e-2, 1e-4])
def test_station_jacobians(metric: str, seed: int, noise: float) -> None:
    rng = np.random.default_rng(seed)
    X, Z, S = _pose(rng), _pose(rng), _pose(rng)
    M = _noisy(residuals.predict_base_T_tcp(X.matrix(), Z.matrix(), S.matrix()), rng, noise).matrix()
    r, H = residuals.station_residual(X.matrix(), Z.matrix(), M, S.matrix(), True, metric)

    def f(x: gtsam.Pose3, z: gtsam.Pose3, s: gtsam.Pose3) -> np.ndarray:
        return residuals.station_residual(x.matrix(), z.matrix(), M, s.matrix(), False, metric)[0]

    assert r.shape == (residuals.METRIC_ROWS[metric],)
    # The weights curve on the scale of the residual itself: the step must be well below it.
    delta = min(1e-6, noise * 1e-4)
    for Hk, nd in zip(H, (numericalDerivative31, numericalDerivative32, numericalDerivative33)):
        assert Hk.shape == (residuals.METRIC_ROWS[metric], 6)
        np.testing.assert_allclose(Hk, nd(f, X, Z, S, delta), atol=ATOL)


@pytest.mark.parametrize("metric", ["paper", "rms", "gaussian"])
@pytest.mark.parametrize("seed", [0, 1])
def test_motion_jacobian(metric: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    X, B = _pose(rng), _pose(rng)
    A = _noisy(residuals.predict_tcp_motion(X.matrix(), B.matrix()), rng, 1e-2).matrix()
    _, H = residuals.motion_residual(X.matrix(), A, B.matrix(), True, metric)
    numeric = numericalDerivative11(
        lambda x: residuals.motion_residual(x.matrix(), A, B.matrix(), False, metric)[0], X, 1e-6)
    np.testing.assert_allclose(H[0], numeric, atol=ATOL)


@pytest.mark.parametrize("metric", ["paper", "rms", "gaussian"])
def test_motion_with_cameras_jacobians(metric: str) -> None:
    rng = np.random.default_rng(7)
    X, Si, Sj = _pose(rng), _pose(rng), _pose(rng)
    A = _noisy(residuals.predict_tcp_motion(X.matrix(), Si.inverse().compose(Sj).matrix()), rng, 1e-2).matrix()
    _, H = residuals.motion_residual_with_cameras(X.matrix(), A, Si.matrix(), Sj.matrix(), True, metric)

    def f(x: gtsam.Pose3, a: gtsam.Pose3, b: gtsam.Pose3) -> np.ndarray:
        return residuals.motion_residual_with_cameras(x.matrix(), A, a.matrix(), b.matrix(), False, metric)[0]

    for Hk, nd in zip(H, (numericalDerivative31, numericalDerivative32, numericalDerivative33)):
        np.testing.assert_allclose(Hk, nd(f, X, Si, Sj, 1e-6), atol=ATOL)


def test_batch_equals_single() -> None:
    """A stack of N stations gives the same rows and Jacobians as N single evaluations."""
    rng = np.random.default_rng(3)
    X, Z = _pose(rng).matrix(), _pose(rng).matrix()
    S = np.array([_pose(rng).matrix() for _ in range(5)])
    M = np.array([_noisy(residuals.predict_base_T_tcp(X, Z, s), rng, 1e-2).matrix() for s in S])
    r, H = residuals.station_residual(X, Z, M, S, True)
    for n in range(5):
        rn, Hn = residuals.station_residual(X, Z, M[n], S[n], True)
        np.testing.assert_allclose(r[n], rn, atol=1e-15)
        for k in range(3):
            np.testing.assert_allclose(H[k][n], Hn[k], atol=1e-14)


@pytest.mark.parametrize("angle", [1e-9, 1e-5, 0.3, np.pi - 1e-4, np.pi - 1e-7])
def test_rotation_rows_are_log_map(angle: float) -> None:
    """The rotation rows are GTSAM's Rot3.Logmap of R~^T R^, including near 0 and near pi."""
    rng = np.random.default_rng(4)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    P = _pose(rng)
    M = P.compose(gtsam.Pose3(gtsam.Rot3.Expmap(axis * angle), np.zeros(3)))
    r, J = residuals.metric_residual(P.matrix(), M.matrix(), True)
    np.testing.assert_allclose(r[:3], gtsam.Rot3.Logmap(gtsam.Rot3.Expmap(axis * angle)), atol=1e-9)
    if angle < 3.0:  # the log map itself is not differentiable at pi
        numeric = numericalDerivative11(lambda p: residuals.metric_residual(p.matrix(), M.matrix())[0], P, 1e-7)
        np.testing.assert_allclose(J[:3], numeric[:3], atol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_residual_norm_is_the_papers_metric(seed: int) -> None:
    """|r_rot| = theta and |r_tra| = O_tra = (|t^ - t~| + |t'^ - t'~|)/2, computed independently here."""
    rng = np.random.default_rng(seed)
    P, M = _pose(rng).matrix(), _noisy(_pose(rng).matrix(), rng, 0.05).matrix()
    r, _ = residuals.metric_residual(P, M)
    R_err = P[:3, :3].T @ M[:3, :3]
    theta = np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1, 1))
    t_inv = lambda T: -T[:3, :3].T @ T[:3, 3]
    o_tra = (np.linalg.norm(M[:3, 3] - P[:3, 3]) + np.linalg.norm(t_inv(M) - t_inv(P))) / 2
    assert np.linalg.norm(r[:3]) == pytest.approx(theta, abs=1e-12)
    assert np.linalg.norm(r[3:]) == pytest.approx(o_tra, rel=1e-12)
    np.testing.assert_allclose(residuals.metric_errors(P, M), [theta, o_tra], rtol=1e-10, atol=1e-14)


def test_zero_residual_is_finite() -> None:
    """At an exact fit (noise-free data) residual and Jacobian are finite (no 0/0 in the weights)."""
    rng = np.random.default_rng(5)
    P = _pose(rng).matrix()
    r, J = residuals.metric_residual(P, P, True)
    assert np.abs(r).max() < 1e-15 and np.all(np.isfinite(J))


def test_unknown_metric_raises() -> None:
    with pytest.raises(ValueError, match="metric"):
        residuals.metric_residual(np.eye(4), np.eye(4), metric="frobenius")


def test_gaussian_residual_is_the_residual_pose_in_the_tangent() -> None:
    """The "gaussian" rows are [Log(R_P^T R_M); R_P^T (t_M - t_P)]: rotation vector and translation of inv(P) M."""
    rng = np.random.default_rng(11)
    P = _pose(rng)
    M = _noisy(P, rng, 1e-2)
    r, _ = residuals.metric_residual(P.matrix(), M.matrix(), False, "gaussian")
    E = P.between(M)
    np.testing.assert_allclose(r[:3], gtsam.Rot3.Logmap(E.rotation()), atol=1e-12)
    np.testing.assert_allclose(r[3:], E.translation(), atol=1e-12)


def test_skew_is_the_cross_product_for_one_vector_and_for_stacks() -> None:
    """One skew helper for a (3,) vector and (..., 3) stacks: exactly gtsam's hat, ``cross`` to rounding."""
    rng = np.random.default_rng(5)
    w = rng.normal(size=3)
    np.testing.assert_array_equal(skew(w), gtsam.Rot3.Hat(w))
    np.testing.assert_array_equal(skew(list(w)), skew(w))
    stack, u = rng.normal(size=(2, 4, 3)), rng.normal(size=(2, 4, 3))
    K = skew(stack)
    assert K.shape == (2, 4, 3, 3)
    np.testing.assert_array_equal(K, -np.swapaxes(K, -1, -2))
    np.testing.assert_array_equal(K[1, 2], skew(stack[1, 2]))
    np.testing.assert_allclose(np.einsum("...ij,...j->...i", K, u), np.cross(stack, u), rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.5, 2.0, np.pi - 1e-6])
def test_fast_station_forms_match_the_general_ones(angle: float) -> None:
    """The "gaussian" stations' fast forms (residuals.Stations) give the general forms' numbers to rounding:
    the residuals and Jacobians of metric_residual times the adjoints, and metric_errors, at any residual angle."""
    rng = np.random.default_rng(8)
    X, Z = _pose(rng), _pose(rng)
    B = np.array([_pose(rng).matrix() for _ in range(5)])
    axes = rng.normal(size=(5, 3))
    E = [gtsam.Pose3(gtsam.Rot3.Expmap(angle * a / np.linalg.norm(a)), rng.normal(size=3) * 1e-3) for a in axes]
    P = residuals.predict_base_T_tcp(X.matrix(), Z.matrix(), B)
    A = np.array([p @ e.matrix() for p, e in zip(P, E)])  # measured = predicted @ E
    stations = residuals.Stations.of(A, B)
    r, H = residuals.gaussian_station_residual(X.matrix(), Z.matrix(), stations, True)
    r0, J0 = residuals.metric_residual(P, A, True, "gaussian")
    assert H is not None and J0 is not None
    Ad_X = gtsam.Pose3(X).AdjointMap()
    Ad_XB = np.array([(X.matrix() @ np.linalg.inv(b)) for b in B])
    expected = [-J0 @ Ad_X, J0 @ np.array([gtsam.Pose3(T).AdjointMap() for T in Ad_XB]), J0 @ Ad_X]
    # Near a half turn the log map amplifies R's rounding by 1 / (pi - angle): 1e-16 in R, 1e-10 in phi.
    atol = 1e-12 if angle < 3.0 else 1e-9
    np.testing.assert_allclose(r, r0, rtol=0, atol=atol)
    for Hk, Ek in zip(H, expected):
        np.testing.assert_allclose(Hk, Ek, rtol=0, atol=atol)
    np.testing.assert_allclose(residuals.station_errors(X.matrix(), Z.matrix(), stations),
                               residuals.metric_errors(P, A), rtol=0, atol=1e-12)


def test_fast_station_forms_give_each_station_its_rows_to_the_bit() -> None:
    """A station evaluated alone gives exactly its rows of the batch (a term split into stations, e.g. for
    a robust kernel or the inliers, must not change its residuals)."""
    rng = np.random.default_rng(12)
    X, Z = _pose(rng).matrix(), _pose(rng).matrix()
    B = np.array([_pose(rng).matrix() for _ in range(23)])
    A = np.array([_noisy(residuals.predict_base_T_tcp(X, Z, b), rng, 1e-2).matrix() for b in B])
    r, H = residuals.gaussian_station_residual(X, Z, residuals.Stations.of(A, B), True)
    e = residuals.station_errors(X, Z, residuals.Stations.of(A, B))
    assert H is not None
    for k in range(len(A)):
        one = residuals.Stations.of(A[k : k + 1], B[k : k + 1])
        rk, Hk = residuals.gaussian_station_residual(X, Z, one, True)
        assert Hk is not None
        np.testing.assert_array_equal(rk[0], r[k])
        for Hj, Hjk in zip(H, Hk):
            np.testing.assert_array_equal(Hjk[0], Hj[k])
        np.testing.assert_array_equal(residuals.station_errors(X, Z, one)[0], e[k])
