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
from gtsam_handeye.geometry.poses import se3_inv
from gtsam_handeye.weighting import components, reml, variance
from gtsam_handeye.weighting.selected import ChainLayout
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
    sums = reml.RemlSums(r, J, Q)
    for got, want in zip(sums(cov, n_other, True), _dense(r, J, Q, cov, n_other)):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
    q, trace, S = sums(cov, n_other, False)
    assert S is None and np.allclose(q, _dense(r, J, Q, cov, n_other)[0], rtol=1e-9)


def test_reml_sums_on_each_stations_own_columns_equal_their_dense_definitions() -> None:
    """Many coordinates (a drift model's pose per station): the sums gathered per station's columns."""
    n, K, chain = 40, 3, 10
    p = 6 * chain + 7  # every station sees one of the chain's blocks and 7 shared columns
    assert p > reml.SPARSE_COLUMNS
    r, J, Q, theta, _ = _problem(11, n, K, p)
    own = np.zeros((n, 6, p), dtype=bool)
    for i in range(n):
        own[i, :, 6 * (i % chain):6 * (i % chain) + 6] = True
        own[i, :, 6 * chain:] = True
    J = np.where(own, J, 0.0)
    cov = variance.covariances(Q, theta)
    n_other = np.zeros((p, p))
    sums = reml.RemlSums(r, J, Q)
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
            new = reml.scoring_step(th, q, trace, S if name == "sparse" else None, quasi=True)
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
        new = reml.scoring_step(theta, q, trace, S)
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
    remembered = [key for key in term.__dict__["_remembered"] if key[0] == "component_matrices"]
    assert {g.name for key in remembered for g in key[1]} == set(variance.POSE_FREE_GROUPS) & used
    assert len(term.__dict__["_remembered_at"]) <= 3  # the camera group's blocks: of the last points only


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


# ---------------------------------------------------------------- the sparse path: a chain of local blocks


def _chain(seed: int, n_local: int, K: int) -> tuple[np.ndarray, ...]:
    """A drift model's pattern: globals (a pose and two floats, 8 columns) and n_local poses in a chain; row
    block i < n_local sees the globals and pose i, row block n_local + i the poses i, i + 1 and the first float
    (a link, padded). Returns (r, Jc (N, 6, m), support (N, m), dims, p, Q, theta)."""
    rng = np.random.default_rng(seed)
    dims = np.array([6] + [6] * n_local + [1, 1])
    starts = np.concatenate(([0], np.cumsum(dims)))
    p = int(starts[-1])
    col = lambda k: list(range(starts[k], starts[k + 1]))
    support = np.array([col(0) + col(1 + i) + col(n_local + 1) + col(n_local + 2) for i in range(n_local)]
                       + [col(1 + i) + col(2 + i) + col(n_local + 1) + [p] for i in range(n_local - 1)])
    n, m = support.shape
    Jc = rng.normal(size=(n, 6, m)) * (support != p)[:, None, :]
    A = rng.normal(size=(K, n, 6, 6))
    return (rng.normal(size=(n, 6)) * 1e-3, Jc, support, dims, p, A @ np.swapaxes(A, -1, -2),
            np.exp(rng.normal(size=K)) * 1e-6)


def _dense_J(Jc: np.ndarray, support: np.ndarray, p: int) -> np.ndarray:
    J = np.zeros((len(Jc), 6, p + 1))
    np.put_along_axis(J, np.broadcast_to(support[:, None, :], Jc.shape), Jc, axis=2)
    return J[:, :, :p]


@pytest.mark.parametrize("n_local", [4, 5, 9, 40])
def test_selected_inverse_of_the_chain_equals_the_dense_inverse(n_local: int) -> None:
    """Each station's block of C = N^-1, a solve N x = b and log det N from the odd-even reduction of the chain
    equal the dense inverse, solve and determinant (levels of even and odd length: 4, 5, 9 and 40 poses)."""
    r, Jc, support, dims, p, Q, theta = _chain(n_local, n_local, 2)
    layout = ChainLayout.detect(support, dims, p)
    rows = support
    assert layout is not None and layout.n_local == n_local and layout.n_global == 8
    blocks = np.swapaxes(Jc[:len(rows)], -1, -2) @ Jc[:len(rows)]
    packed = layout.pack(blocks)
    D, _, _, A = layout.unpack(packed)
    D += 1e-3 * np.eye(6)  # the globals seen by all, the chain regularised a little: positive definite
    A += 1e-3 * np.eye(8)
    N = np.zeros((p + 1, p + 1))
    for i, cols in enumerate(rows):
        N[np.ix_(cols, cols)] += blocks[i]
    N = N[:p, :p] + 1e-3 * np.eye(p)
    b = np.random.default_rng(1).normal(size=p)
    got, x, logdet = layout.covariance_blocks(packed, b)
    C = np.zeros((p + 1, p + 1))
    C[:p, :p] = np.linalg.inv(N)
    want = C[rows[:, :, None], rows[:, None, :]]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())
    np.testing.assert_allclose(x, C[:p, :p] @ b, rtol=0, atol=1e-9 * np.abs(C[:p, :p] @ b).max())
    assert logdet == pytest.approx(np.linalg.slogdet(N)[1], rel=1e-10)


def test_chain_layout_refuses_what_is_no_chain() -> None:
    """A station that sees two poses that are not neighbours, or no local block at all: no layout (the sums
    then take the dense inverse)."""
    _, _, support, dims, p, _, _ = _chain(0, 10, 2)
    assert ChainLayout.detect(support, dims, p) is not None
    stations = support[:10]  # the globals and pose i each: a chain without links
    assert ChainLayout.detect(stations, dims, p) is not None
    skip = np.concatenate((support[0, 6:12], support[5, 6:12], np.full(2, p)))[None]  # poses 0 and 5
    assert ChainLayout.detect(np.concatenate((stations, skip)), dims, p) is None
    assert ChainLayout.detect(support[:10, :6], dims[:1], 6) is None  # no local block at all


def test_reml_sums_on_the_chain_layout_equal_their_dense_definitions() -> None:
    """The sums of a drift model's pattern (40 poses: p = 255) from the selected inverse: q, the traces and the
    information's log det exactly those of the dense definitions; S the per-station form (the same as from the
    dense inverse on each station's columns); with the re-solve from g_0 = 0, q is ``r^T P Q_k P r``."""
    r, Jc, support, dims, p, Q, theta = _chain(7, 40, 3)
    layout = ChainLayout.detect(support, dims, p)
    assert layout is not None
    sums = reml.RemlSums(r, Jc, Q, support=support, p=p, layout=layout)
    J = _dense_J(Jc, support, p)
    cov = variance.covariances(Q, theta)
    q, trace, S = sums(cov, None, True)
    want = _dense(r, J, Q, cov, np.zeros((p, p)))
    for g, w in zip((q, trace), want[:2]):
        np.testing.assert_allclose(g, w, rtol=1e-8, atol=1e-12 * np.abs(w).max())
    W = np.linalg.inv(cov)
    N = np.einsum("nai,nab,nbj->ij", J, W, J)
    assert sums.logdet == pytest.approx(np.linalg.slogdet(N)[1], rel=1e-10)
    assert sums.information_logdet(cov, None) == pytest.approx(np.linalg.slogdet(N)[1], rel=1e-10)
    on_columns = reml.RemlSums(r, Jc, Q, support=support, p=p, layout=None)  # the dense inverse's blocks
    np.testing.assert_allclose(S, on_columns(cov, None, True)[2], rtol=1e-8)
    # The re-solve: W (r - J C g) with g = J^T W r is P r, so q becomes the restricted likelihood's r^T P Q_k P r.
    n = len(r)
    Wd = np.zeros((6 * n, 6 * n))
    for i in range(n):
        Wd[6 * i:6 * i + 6, 6 * i:6 * i + 6] = W[i]
    Jd = J.reshape(6 * n, p)
    P = Wd - Wd @ Jd @ np.linalg.inv(N) @ Jd.T @ Wd
    Pr = P @ r.reshape(-1)
    block = lambda M: np.kron(np.eye(n), np.ones((6, 6))) * np.tile(np.hstack(list(M)), (n, 1))
    q_resolved = [Pr @ block(Qk) @ Pr for Qk in Q]
    np.testing.assert_allclose(sums(cov, None, False, np.zeros(p))[0], q_resolved, rtol=1e-8)
    np.testing.assert_allclose(sums.gradient(cov), Jd.T @ Wd @ r.reshape(-1), rtol=1e-10,
                               atol=1e-12 * np.abs(Jd.T @ Wd @ r.reshape(-1)).max())


def test_drift_weighting_uses_the_selected_inverse_and_agrees_with_the_dense_information() -> None:
    """A drift model of 40 stations (p = 247 coordinates): the weighting's sums take the chain layout, and the
    information's log det (the evidence's) equals that of the dense information."""
    from gtsam_handeye.factors.keys import HAND_EYE_KEY, SCALE_KEY
    from gtsam_handeye.paper.recordings import simulate_recording
    from gtsam_handeye.pipeline import joint

    rec = simulate_recording(1, duration=39 / 30.0, scale=2.0, drift_tra=1e-3)
    B, C = rec.stations()
    F = se3_inv(C)
    stations, links, z = joint.joint_terms(B, F, True, True, None)
    groups = variance.MODELS["isotropic"] + (variance.DRIFT,)
    weighting = components.VarianceComponents(stations + links, groups=groups,
                                              variances=np.array([1e-7, 1e-8, 1e-9, 1e-7, 1e-6]))
    values = gtsam.Values()
    values.insert(HAND_EYE_KEY, gtsam.Pose3(rec.tcp_T_cam))
    values.insert(SCALE_KEY, 2.0)
    for key, pose in zip(z, rec.base_T_world):
        values.insert(key, gtsam.Pose3(pose))
    point = weighting._point(values)
    assert point.columns.sparse and point.columns.layout is not None and point.columns.p == 6 * 41 + 1
    logdet, p = weighting.information_logdet(values)
    assert p == point.columns.p
    assert logdet == pytest.approx(np.linalg.slogdet(weighting.information(values))[1], rel=1e-10)


def test_lm_stepped_from_python_is_gtsams_lm() -> None:
    """weighting.lm.optimize runs GTSAM's LM (same steps, lambdas and stop): on a drift model of 40 stations
    from a perturbed start it ends where gtsam.LevenbergMarquardtOptimizer ends, after as many iterations."""
    from gtsam_handeye.factors.keys import HAND_EYE_KEY, SCALE_KEY
    from gtsam_handeye.paper.recordings import simulate_recording
    from gtsam_handeye.pipeline import joint
    from gtsam_handeye.weighting import lm

    rec = simulate_recording(2, duration=39 / 30.0, scale=2.0, drift_tra=1e-3, vo_sigma_tra=2e-4)
    B, C = rec.stations()
    stations, links, z = joint.joint_terms(B, se3_inv(C), True, True, None)
    weighting = components.VarianceComponents(stations + links, groups=variance.MODELS["isotropic"] + (variance.DRIFT,),
                                              variances=np.array([1e-7, 1e-8, 1e-9, 1e-7, 1e-6]), fixed=True)
    graph = gtsam.NonlinearFactorGraph()
    weighting.add_to(graph)
    start = perturbed_values({HAND_EYE_KEY: rec.tcp_T_cam, **dict(zip(z, rec.base_T_world))}, 1e-3, 4)
    start.insert(SCALE_KEY, 2.1)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    ours, iterations = lm.optimize(graph, start, params)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, start, params)
    theirs = optimizer.optimize()
    assert iterations == optimizer.iterations() > 2
    assert graph.error(ours) == pytest.approx(graph.error(theirs), rel=1e-12)
    for key in [HAND_EYE_KEY, *z]:
        np.testing.assert_allclose(ours.atPose3(key).matrix(), theirs.atPose3(key).matrix(), rtol=0, atol=1e-10)
    assert ours.atDouble(SCALE_KEY) == pytest.approx(theirs.atDouble(SCALE_KEY), rel=1e-12)
    assert start.atDouble(SCALE_KEY) == 2.1  # the start is not modified


def test_fisher_matrix_is_the_sums_and_kenward_rogers_s() -> None:
    """One implementation of S = tr(P Q_k P Q_l): the dense sums' S is fisher_matrix at their C (the
    Kenward-Roger correction takes it at its covariance)."""
    r, J, Q, theta, n_other = _problem(5, 9, 3)
    cov = variance.covariances(Q, theta)
    S = reml.RemlSums(r, J, Q)(cov, n_other, True)[2]
    W = np.linalg.inv(cov)
    U = W @ J
    C = np.linalg.inv(np.einsum("nai,naj->ij", J, U) + n_other)
    np.testing.assert_allclose(reml.fisher_matrix(W, U @ C @ np.swapaxes(U, -1, -2), Q, U, C), S, rtol=1e-10)
    np.testing.assert_allclose(S, _dense(r, J, Q, cov, n_other)[2], rtol=1e-9)


def test_other_factors_enter_the_sparse_sums_packed_in_the_chain() -> None:
    """Priors on a drift model's poses and scale (other factors of the graph, on its keys, in the chain's
    pattern) enter the selected inverse packed: the information's log det is that of the dense information
    with the other factors' Hessian, and a prior outside the pattern (two poses apart) falls back to the
    dense conditioning."""
    from gtsam_handeye.factors.keys import HAND_EYE_KEY, SCALE_KEY
    from gtsam_handeye.paper.recordings import simulate_recording
    from gtsam_handeye.pipeline import joint

    rec = simulate_recording(3, duration=39 / 30.0, scale=2.0, drift_tra=1e-3)
    B, C = rec.stations()
    stations, links, z = joint.joint_terms(B, se3_inv(C), True, True, None)
    weighting = components.VarianceComponents(stations + links, groups=variance.MODELS["isotropic"] + (variance.DRIFT,),
                                              variances=np.array([1e-7, 1e-8, 1e-9, 1e-7, 1e-6]))
    graph = gtsam.NonlinearFactorGraph()
    weighting.add_to(graph)
    values = gtsam.Values()
    values.insert(HAND_EYE_KEY, gtsam.Pose3(rec.tcp_T_cam))
    values.insert(SCALE_KEY, 2.0)
    for key, pose in zip(z, rec.base_T_world):
        values.insert(key, gtsam.Pose3(pose))
    graph.add(gtsam.PriorFactorPose3(z[0], gtsam.Pose3(rec.base_T_world[0]), gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
    graph.add(gtsam.PriorFactorDouble(SCALE_KEY, 2.0, gtsam.noiseModel.Isotropic.Sigma(1, 1e-2)))
    graph.add(gtsam.BetweenFactorPose3(z[5], z[6], gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-2)))
    weighting._graph = graph  # as while optimize() runs
    point = weighting._point(values)
    other = weighting._other_information(values, point)
    assert other is not None and other.ndim == 1  # packed in the chain layout
    logdet, _ = weighting.information_logdet(values)
    assert logdet == pytest.approx(np.linalg.slogdet(weighting.information(values))[1], rel=1e-10)
    graph.add(gtsam.BetweenFactorPose3(z[5], z[7], gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-2)))
    dense = weighting._other_information(values, point)
    assert dense is not None and dense.shape == (point.columns.p, point.columns.p)


def test_dense_information_of_a_long_drift_model_is_refused_with_the_remedy() -> None:
    """A drift model of 400 stations has 2,407 coordinates: information() says what to use instead."""
    from gtsam_handeye.factors.keys import HAND_EYE_KEY, SCALE_KEY
    from gtsam_handeye.paper.recordings import simulate_recording
    from gtsam_handeye.pipeline import joint

    rec = simulate_recording(0, duration=399 / 30.0, scale=2.0)
    B, C = rec.stations()
    stations, links, z = joint.joint_terms(B, se3_inv(C), True, True, None)
    weighting = components.VarianceComponents(stations + links, groups=variance.MODELS["isotropic"] + (variance.DRIFT,),
                                              variances=np.full(5, 1e-7))
    values = gtsam.Values()
    values.insert(HAND_EYE_KEY, gtsam.Pose3(rec.tcp_T_cam))
    values.insert(SCALE_KEY, 2.0)
    for key, pose in zip(z, rec.base_T_world):
        values.insert(key, gtsam.Pose3(pose))
    with pytest.raises(ValueError, match=r"2407 coordinates .* information_logdet\(\) .* gtsam.Marginals"):
        weighting.information(values)
    logdet, p = weighting.information_logdet(values)
    assert p == 2407 and np.isfinite(logdet)


def _fixed_point(step, r: np.ndarray, J: np.ndarray, Q: np.ndarray, theta: np.ndarray, n_other: np.ndarray,
                 iterations: int) -> tuple[np.ndarray, int]:
    """Iterate ``step(theta, q, trace, S)`` on the exact dense sums until it stops moving."""
    sums = reml.RemlSums(r, J, Q)
    for k in range(iterations):
        q, trace, S = sums(variance.covariances(Q, theta), n_other, True)
        new = step(theta, q, trace, S)
        if np.allclose(new, theta, rtol=1e-13, atol=0.0):
            return new, k
        theta = new
    return theta, iterations


def _model_problem(seed: int, n: int, K: int) -> tuple[np.ndarray, ...]:
    """As ``_problem``, with the residuals drawn from the model: ``r_i ~ N(0, sum_k theta_k Q_k,i)`` at
    components 1-10x the start's."""
    r, J, Q, theta, n_other = _problem(seed, n, K)
    truth = theta * np.exp(np.random.default_rng(seed + 100).uniform(0.0, np.log(10.0), K))
    L = np.linalg.cholesky(variance.covariances(Q, truth))
    r = (L @ np.random.default_rng(seed + 200).normal(size=(n, 6, 1)))[:, :, 0]
    return r, J, Q, theta, n_other


def test_bounded_newton_step_reaches_the_multiplicative_fixed_point_in_few_steps() -> None:
    """Many stations' rounds (reml.bounded_step): the fixed point q = trace of the multiplicative
    step, in a few Newton steps instead of many, every step within 0.1-10 times each component."""
    r, J, Q, theta, n_other = _model_problem(3, 300, 4)
    multiplicative = lambda th, q, trace, S: reml.scoring_step(th, q, trace, None)
    slow, slow_steps = _fixed_point(multiplicative, r, J, Q, theta, n_other, 20000)
    fast, fast_steps = _fixed_point(reml.bounded_step, r, J, Q, theta, n_other, 100)
    np.testing.assert_allclose(fast, slow, rtol=1e-7)
    assert fast_steps <= 20 and 5 * fast_steps < slow_steps
    q, trace, S = reml.RemlSums(r, J, Q)(variance.covariances(Q, theta), n_other, True)
    new = reml.bounded_step(theta, q, trace, S)
    assert np.all(new >= 0.1 * theta - 1e-30) and np.all(new <= 10.0 * theta + 1e-30)
    far = reml.bounded_step(theta, q * 1e6, trace, S)  # a step far outside: held at the bounds
    assert np.all(far >= 0.1 * theta * (1 - 1e-12)) and np.all(far <= 10.0 * theta * (1 + 1e-12))
    assert np.any(np.isclose(far, 10.0 * theta, rtol=1e-12))


def test_bounded_newton_step_with_collinear_components_keeps_their_sum() -> None:
    """Two components with the same matrices (the robot's translation noise and the camera's along all its
    axes): S is singular, the minimum-norm step fits their sum, which is the one component's fixed point."""
    r, J, Q, theta, n_other = _model_problem(8, 100, 2)
    one, _ = _fixed_point(reml.bounded_step, r, J, Q, theta, n_other, 100)
    twice = np.concatenate((Q, Q[1:]))  # component 2 duplicated
    split = np.array([theta[0], 0.3 * theta[1], 0.7 * theta[1]])
    both, steps = _fixed_point(reml.bounded_step, r, J, twice, split, n_other, 100)
    assert steps < 100
    np.testing.assert_allclose([both[0], both[1] + both[2]], one, rtol=1e-7)


def test_many_stations_settle_in_few_rounds_at_the_fixed_point(monkeypatch: pytest.MonkeyPatch) -> None:
    """Above FISHER_SCORING_LIMIT components x stations the rounds take bounded Newton steps
    (``_estimate_scored``): optimize() settles in a few rounds, at the fixed point that the estimate iterated
    to convergence at its poses gives (within a tenth of the components' standard errors)."""
    d = gaussian_stations(4, 60, ISO, 0.5 * ISO)
    term = ghe.station_term(X(0), W(0), d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
    values = perturbed_values({X(0): d["tcp_T_cam"], W(0): d["base_T_target"]}, 1e-4, 5)
    calls = []
    monkeypatch.setattr(components, "FISHER_SCORING_LIMIT", 100)
    scored = components.VarianceComponents._estimate_scored
    monkeypatch.setattr(components.VarianceComponents, "_estimate_scored",
                        lambda self, *a: calls.append(1) or scored(self, *a))
    weighting = components.VarianceComponents([term], groups=variance.MODELS["camera"])
    result = weighting.optimize(gtsam.NonlinearFactorGraph(), values, max_rounds=20)
    assert calls and weighting.converged and len(weighting.history) <= 4
    settled, se = weighting.variances.copy(), reml.standard_errors(weighting._fisher)
    reference = weighting._estimate(result, inner=5000, tol=1e-12)
    assert np.all(np.abs(reference - settled) <= 0.1 * se)


@pytest.mark.parametrize("split", [False, True])
def test_dense_solve_is_gtsams_lm(split: bool) -> None:
    """A weighting's own solve (weighting.lm.dense_optimize on its whitened system, no callbacks) ends where
    gtsam.LevenbergMarquardtOptimizer ends on the same graph, after as many iterations; a graph with another
    factor takes GTSAM's LM."""
    d = gaussian_stations(25, 12, ISO, ISO)
    term = ghe.station_term(X(0), W(0), d["base_T_tcp"], d["cam_T_target"], metric="gaussian")
    start = perturbed_values({X(0): d["tcp_T_cam"], W(0): d["base_T_target"]}, 2e-2, 5)
    weighting = components.VarianceComponents(term.split() if split else [term], groups=variance.MODELS["isotropic"],
                                              variances=np.array([1e-6, 1e-7, 1e-6]), fixed=True)
    graph = gtsam.NonlinearFactorGraph()
    weighting.add_to(graph)
    solve, _ = weighting._solvers(None, None)
    assert weighting._dense_solvable(graph, start)
    ours, iterations = solve(graph, start)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, start, solve.params)
    theirs = optimizer.optimize()
    assert iterations == optimizer.iterations() > 2
    assert graph.error(ours) == pytest.approx(graph.error(theirs), rel=1e-12)
    for key in (X(0), W(0)):
        np.testing.assert_allclose(ours.atPose3(key).matrix(), theirs.atPose3(key).matrix(), rtol=0, atol=1e-12)
    weighting.set_point(ours)  # new whitening, not yet in the graph: GTSAM's LM on the graph's factors
    assert not weighting._dense_solvable(graph, start)
    weighting.replace_in(graph)
    assert weighting._dense_solvable(graph, start)
    graph.add(gtsam.PriorFactorPose3(X(0), start.atPose3(X(0)), gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
    assert not weighting._dense_solvable(graph, start)
