"""The Gaussian owner's fast paths: remembered evaluations, the batched re-estimation sums, the SO(3) log.

Every fast path is checked against its plain definition: dense matrices for the re-estimation's sums, the
per-term loop it replaced for the estimate, ``residual()`` and numerical derivatives for the remembered
residuals and Jacobians.
"""

from __future__ import annotations

import dataclasses
import pickle

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import W, X
from gtsam.utils.numerical_derivative import numericalDerivative21, numericalDerivative22

import gtsam_handeye as ghe
from gtsam_handeye.geometry import residuals
from gtsam_handeye.weighting import components, variance
from helpers import gaussian_stations, perturbed_values

ISO = np.array([np.deg2rad(0.1)] * 3 + [0.2e-3] * 3)  # per-axis sigmas of the robot's errors [rad], [m]


def _problem(seed: int, n: int, K: int, p: int = 12) -> tuple[np.ndarray, ...]:
    """Random residuals (n, 6), Jacobians (n, 6, p), symmetric PSD Q (K, n, 6, 6), components and N_other."""
    rng = np.random.default_rng(seed)
    r = rng.normal(size=(n, 6)) * 1e-3
    J = rng.normal(size=(n, 6, p))
    A = rng.normal(size=(K, n, 6, 6))
    Q = A @ np.swapaxes(A, -1, -2)
    theta = np.exp(rng.normal(size=K)) * 1e-6
    B = rng.normal(size=(p, p))
    return r, J, Q, theta, B @ B.T * 1e4


def _dense(r: np.ndarray, J: np.ndarray, Q: np.ndarray, cov: np.ndarray, n_other: np.ndarray):
    """q, trace and S from their definitions with 6n x 6n matrices."""
    n, K = len(r), len(Q)
    block = lambda M: np.kron(np.eye(n), np.ones((6, 6))) * np.tile(np.hstack(list(M)), (n, 1))
    Wd = block(np.linalg.inv(cov))
    Jd, rd = J.reshape(6 * n, -1), r.reshape(6 * n)
    C = np.linalg.inv(Jd.T @ Wd @ Jd + n_other)
    P = Wd - Wd @ Jd @ C @ Jd.T @ Wd
    Qd = [block(Q[k]) for k in range(K)]
    q = np.array([rd @ Wd @ Qk @ Wd @ rd for Qk in Qd])
    trace = np.array([np.trace(P @ Qk) for Qk in Qd])
    S = np.array([[np.trace(P @ Qk @ P @ Ql) for Ql in Qd] for Qk in Qd])
    return q, trace, S


@pytest.mark.parametrize("K", [1, 3, 7])
def test_reml_sums_equal_their_dense_definitions(K: int) -> None:
    r, J, Q, theta, n_other = _problem(K, 9, K)
    cov = variance.covariances(Q, theta)
    sums = variance.RemlSums(r, J, Q)
    for got, want in zip(sums(cov, n_other, True), _dense(r, J, Q, cov, n_other)):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
    q, trace, S = sums(cov, n_other, False)
    assert S is None and np.allclose(q, _dense(r, J, Q, cov, n_other)[0], rtol=1e-9)


def test_reml_sums_on_each_stations_own_columns_equal_their_dense_definitions() -> None:
    """Many coordinates (a drift model's pose per station): the sums gathered per station's columns."""
    n, K, chain = 40, 3, 10
    p = 6 * chain + 7  # every station sees one of the chain's blocks and 7 shared columns
    assert p > variance.SPARSE_COLUMNS
    r, J, Q, theta, _ = _problem(11, n, K, p)
    own = np.zeros((n, 6, p), dtype=bool)
    for i in range(n):
        own[i, :, 6 * (i % chain):6 * (i % chain) + 6] = True
        own[i, :, 6 * chain:] = True
    J = np.where(own, J, 0.0)
    cov = variance.covariances(Q, theta)
    n_other = np.zeros((p, p))
    sums = variance.RemlSums(r, J, Q)
    assert sums.support is not None and sums.width == 13 and not sums.exact_fisher
    got, want = sums(cov, n_other, True), _dense(r, J, Q, cov, n_other)
    for g, w in zip(got[:2], want[:2]):  # q and trace exactly
        np.testing.assert_allclose(g, w, rtol=1e-9, atol=1e-12 * np.abs(w).max())
    # S holds tr(C A_k C A_l) over each station with itself only: its quasi-Newton steps reach the fixed
    # point q = trace of the exact sums, the one the multiplicative steps on the dense definitions reach.
    fixed_point = {}
    for name in ("sparse", "dense"):
        th = theta.copy()
        for _ in range(3000):
            c = variance.covariances(Q, th)
            q, trace, S = sums(c, n_other, True) if name == "sparse" else _dense(r, J, Q, c, n_other)
            new = variance.scoring_step(th, q, trace, S if name == "sparse" else None, quasi=True)
            if np.allclose(new, th, rtol=1e-12, atol=0.0):
                break
            th = new
        fixed_point[name] = th
    np.testing.assert_allclose(fixed_point["sparse"], fixed_point["dense"], rtol=1e-8)
    q, trace, _ = _dense(r, J, Q, variance.covariances(Q, fixed_point["sparse"]), n_other)
    np.testing.assert_allclose(q, trace, rtol=1e-9)
    assert not np.allclose(fixed_point["dense"], theta, rtol=1e-2)  # the iterations moved


def _reference_estimate(weighting: components.VarianceComponents, values: gtsam.Values, inner: int = 8,
                        tol: float = 1e-4) -> np.ndarray:
    """The estimate by a per-term loop (no other factors), with the exact Fisher matrix ``tr(P Q_k P Q_l)``:
    its ``tr(C A_k C A_l)`` takes ``A_k`` summed over the stations of all terms."""
    keys = sorted({k for t in weighting.terms for k in t.keys})
    poses = {k: values.atPose3(k).matrix() for k in keys}
    rs, Js, Qs = [], [], []
    for term, cov_cam in zip(weighting.terms, weighting.camera_covariances):
        r, H = term.residual([poses[k] for k in term.keys], True)
        Jt = np.zeros((term.size, 6, 6 * len(keys)))
        for k, Hk in zip(term.keys, H):
            Jt[:, :, 6 * keys.index(k):6 * keys.index(k) + 6] = Hk.reshape(term.size, 6, 6)
        rs.append(r.reshape(term.size, 6))
        Js.append(Jt)
        Qs.append(variance.component_matrices(term, poses, weighting.groups, weighting.camera_frame, cov_cam))
    theta = np.maximum(weighting.variances, variance.VARIANCE_FLOOR)
    for _ in range(inner):
        Ws = [np.linalg.inv(variance.covariances(Q, theta)) for Q in Qs]
        Us = [Wi @ Jt for Wi, Jt in zip(Ws, Js)]
        C = np.linalg.inv(sum(np.einsum("nai,naj->ij", Jt, U) for Jt, U in zip(Js, Us)))
        q, trace, S = np.zeros(len(theta)), np.zeros(len(theta)), np.zeros((len(theta), len(theta)))
        CA = 0.0
        for r, Q, Wi, U in zip(rs, Qs, Ws, Us):
            Wr, V = np.einsum("nab,nb->na", Wi, r), U @ C @ np.swapaxes(U, 1, 2)
            q += np.einsum("na,knab,nb->k", Wr, Q, Wr)
            trace += np.einsum("knab,nba->k", Q, Wi - V)
            WQ, VQ = Wi[None] @ Q, V[None] @ Q
            CA = CA + C @ np.einsum("nap,knab,nbq->kpq", U, Q, U)
            S += np.einsum("knab,lnba->kl", WQ, WQ) - 2 * np.einsum("knab,lnba->kl", VQ, WQ)
        S += np.einsum("kab,lba->kl", CA, CA)
        new = variance.scoring_step(theta, q, trace, S)
        done = np.all(np.abs(new - theta) <= tol * new)
        theta = new
        if done:
            break
    return theta


@pytest.mark.parametrize("model", ["isotropic", "anisotropic"])
@pytest.mark.parametrize("split", [False, True])
def test_estimate_equals_the_per_term_loop(model: str, split: bool) -> None:
    d = gaussian_stations(21, 10, ISO, ISO)
    term = ghe.station_term(X(0), W(0), d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
    values = perturbed_values({X(0): d["tcp_T_cam"], W(0): d["base_T_target"]}, 1e-4, 3)
    groups = variance.MODELS[model]
    weighting = components.VarianceComponents(term.split() if split else [term], groups=groups,
                                              variances=np.full(len(variance.component_labels(groups)), 1e-7))
    np.testing.assert_allclose(weighting._estimate(values), _reference_estimate(weighting, values), rtol=1e-9)


def test_term_remembers_its_last_points_exactly() -> None:
    d = gaussian_stations(22, 6, ISO, ISO)
    term = ghe.station_term(X(0), W(0), d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
    rng = np.random.default_rng(0)
    points = [[d["tcp_T_cam"] @ gtsam.Pose3.Expmap(rng.normal(size=6) * 1e-3).matrix(), d["base_T_target"]]
              for _ in range(5)]
    for poses in points + points[::-1]:
        r, J = term.evaluate(poses)
        r0, J0 = term.residual(poses, True)
        assert np.array_equal(r, r0) and all(np.array_equal(a, b) for a, b in zip(J, J0))
        assert not r.flags.writeable and not any(Ji.flags.writeable for Ji in J)
    assert len(term.__dict__["_evaluated"]) <= 3
    copy = pickle.loads(pickle.dumps(term))
    assert "_evaluated" not in copy.__dict__
    assert np.array_equal(copy.evaluate(points[0])[0], term.evaluate(points[0])[0])
    assert "_evaluated" not in dataclasses.replace(term).__dict__


def test_remembered_linearisation_matches_numerical_derivatives_at_every_point() -> None:
    """error() and linearize() at alternating values: each Jacobian is that of its own point."""
    d = gaussian_stations(23, 4, ISO, ISO)
    term = ghe.station_term(X(0), W(0), d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
    S = variance.sqrt_information(np.broadcast_to(np.diag(ISO**2), (4, 6, 6)).copy())
    factor = term.factor(gtsam.noiseModel.Unit.Create(24), S)
    fresh = lambda: term.with_metric("gaussian").factor(gtsam.noiseModel.Unit.Create(24), S)  # no memory
    vs = [perturbed_values({X(0): d["tcp_T_cam"], W(0): d["base_T_target"]}, 1e-3, seed) for seed in (1, 2)]

    def f(x: gtsam.Pose3, z: gtsam.Pose3) -> np.ndarray:
        vals = gtsam.Values()
        vals.insert(X(0), x)
        vals.insert(W(0), z)
        return factor.whitenedError(vals)

    for v in (vs[0], vs[1], vs[1], vs[0]):
        assert factor.error(v) == fresh().error(v)
        A = factor.linearize(v).jacobian()[0]
        x, z = v.atPose3(X(0)), v.atPose3(W(0))
        numeric = np.hstack([numericalDerivative21(f, x, z, 1e-6), numericalDerivative22(f, x, z, 1e-6)])
        np.testing.assert_allclose(A, numeric, atol=1e-5 * np.abs(numeric).max())
        np.testing.assert_array_equal(A, fresh().linearize(v).jacobian()[0])


def test_weighting_follows_the_poses_and_remembers_only_pose_free_blocks() -> None:
    """Covariances at new values are those of the component matrices there (the camera group moves with
    the hand-eye; the robot groups' blocks are computed once per term)."""
    d = gaussian_stations(24, 5, ISO, ISO)
    term = ghe.station_term(X(0), W(0), d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
    groups = variance.MODELS["anisotropic"]
    weighting = components.VarianceComponents([term], groups=groups, variances=np.full(18, 1e-7))
    for seed in (1, 2, 1):
        v = perturbed_values({X(0): d["tcp_T_cam"], W(0): d["base_T_target"]}, 1e-1, seed)
        poses = {k: v.atPose3(k).matrix() for k in (X(0), W(0))}
        expected = variance.covariances(variance.component_matrices(term, poses, groups, "mounted"), np.full(18, 1e-7))
        np.testing.assert_array_equal(weighting.covariances(v)[0], expected)
        assert weighting.mahalanobis(v).shape == (5,)
    used = {g.name for g in groups}
    assert {key[1].name for key in term.__dict__["_remembered"]} == set(variance.POSE_FREE_GROUPS) & used


def test_so3_log_is_the_same_in_mixed_and_regular_batches() -> None:
    """The closed forms' fast path (every rotation regular) gives the rows of the general path."""
    rng = np.random.default_rng(3)
    axes = rng.normal(size=(6, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([0.3, 1.0, 2.0, 3.0, 1e-6, np.pi - 1e-5])  # the last two: small and near pi
    R = np.array([gtsam.Rot3.Expmap(a * w).matrix() for a, w in zip(angles, axes)])
    phi_all, J_all = residuals._so3_log_and_left_inverse_jacobian(R)
    phi_reg, J_reg = residuals._so3_log_and_left_inverse_jacobian(R[:4])
    np.testing.assert_allclose(phi_all[:4], phi_reg, rtol=0, atol=1e-15)
    np.testing.assert_allclose(J_all[:4], J_reg, rtol=0, atol=1e-14)
    for Ri, phi in zip(R, phi_all):
        np.testing.assert_allclose(phi, gtsam.Rot3.Logmap(gtsam.Rot3(Ri)), atol=1e-9)
