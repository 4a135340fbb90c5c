"""The AX=XB overlap covariance (gtsam_handeye.covariance.overlap) by blocks against its dense formulas.

The module forms everything from L's two blocks per motion (O(M + N)); the reference here is the dense
computation it replaced (L as a (6M, 6N) matrix, R = L - J A^-1 (WJ)^T L, the sandwich with
blockdiag(C)), kept only for these tests. Equal to 1e-10 relative (measured: a few 1e-15). The variance
components' re-weighting can be ill-conditioned on a few stations (eye-to-hand, 14 stations, seed 2: once
a component is dropped the motions' covariances V reach a condition number of 3e11 in the third pass),
and then both computations differ as much as the rounding of either is amplified (1e-8 there); the
cases here are well-conditioned.
"""

from __future__ import annotations

import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye.covariance import overlap
from gtsam_handeye.covariance.uncertainty import inverse_information, symmetric
from gtsam_handeye.factors.keys import HAND_EYE_KEY, ROBOT_WORLD_KEY
from gtsam_handeye.weighting import variance
from helpers import make_data

RTOL = 1e-10


def _dense_station_variances(r: np.ndarray, J: np.ndarray, W: np.ndarray, L: np.ndarray, Q: np.ndarray,
                             iterations: int = 3) -> np.ndarray:
    """The dense reference of station_variances_from_motions (as the module computed it before)."""
    M, _, p = J.shape
    K, N = Q.shape[:2]
    Jf, WJ = J.reshape(-1, p), (W @ J).reshape(-1, p)
    R = L - Jf @ (inverse_information(Jf.T @ WJ) @ (WJ.T @ L))
    R4, L4 = R.reshape(M, 6, N, 6), L.reshape(M, 6, N, 6)
    RQR = np.einsum("maib,libc,mdic->lmad", R4, Q, R4, optimize=True)
    LQL = np.einsum("maib,libc,mdic->lmad", L4, Q, L4, optimize=True)
    rm, theta = r.reshape(M, 6), np.ones(K)
    for it in range(iterations + 1):
        V = np.einsum("k,kmij->mij", theta, LQL) if it else np.einsum("kmij->mij", LQL)
        Vi = np.linalg.inv(V + 1e-12 * np.trace(V, axis1=1, axis2=2).mean() * np.eye(6))
        D = Vi[None] @ LQL @ Vi[None]
        q, F = np.einsum("ma,kmab,mb->k", rm, D, rm), np.einsum("kmab,lmba->kl", D, RQR)
        live = np.ones(K, dtype=bool)
        while True:
            sol = np.zeros(K)
            sol[live] = np.linalg.lstsq(F[np.ix_(live, live)], q[live], rcond=None)[0]
            if np.all(sol >= 0) or live.sum() == 1:
                break
            live[int(np.argmin(sol))] = False
        theta = np.maximum(sol, 0.0)
        if not np.any(theta > 0):
            break
    return theta


def _inputs(setup: str, n: int, pairs: str | list[tuple[int, int]], seed: int) -> tuple[np.ndarray, ...]:
    """(B, C, X, pairs, r, J, W, Q) of an AX=XB fit's motions, as motion_uncertainty builds them."""
    d = make_data(setup, seed, 1)
    B, C = d.base_T_tcp[:n], d.cam_T_target[:n]
    r = ghe.calibrate(B, C, formulation="AX=XB", pairs=pairs, setup=setup, noise="isotropic", robust=None)
    X = r.hand_eye.matrix()
    ij = ghe.motion_pairs(n, pairs)
    i, j = np.array(ij).T
    term = ghe.motion_term(HAND_EYE_KEY, ghe.tcp_motion(B[i], B[j]), ghe.mounted_motion(C[i], C[j], setup),
                           "gaussian")
    frame = "mounted" if setup == "eye_in_hand" else "fixed"
    iso = variance.MODELS["isotropic"]
    Qm = variance.component_matrices(term, {HAND_EYE_KEY: X}, iso, frame)
    cov_m = variance.covariances(Qm, np.array([3e-6, 4e-7, 1e-6]))
    res, H = term.residual([X], True)
    assert H is not None
    stations = ghe.station_term(HAND_EYE_KEY, ROBOT_WORLD_KEY, B, C, setup, "gaussian")
    Q = variance.component_matrices(stations, {HAND_EYE_KEY: X, ROBOT_WORLD_KEY: np.eye(4)}, iso, frame)
    return (B, C, X, ij, np.asarray(res).reshape(-1, 6), np.asarray(H[0]).reshape(-1, 6, 6),
            np.linalg.inv(cov_m), Q, cov_m)


CASES = [("eye_in_hand", 12, "consecutive", 0), ("eye_in_hand", 9, "all", 1), ("eye_to_hand", 14, "consecutive", 4),
         ("eye_to_hand", 10, [(0, 3), (3, 1), (1, 7), (7, 2), (2, 9), (4, 5), (5, 8), (8, 6), (6, 0)], 3)]


@pytest.mark.parametrize(("setup", "n", "pairs", "seed"), CASES)
def test_blocks_equal_the_dense_overlap_covariance(setup: str, n: int, pairs: str | list[tuple[int, int]],
                                                   seed: int) -> None:
    B, C, X, ij, r, J, W, Q, cov_m = _inputs(setup, n, pairs, seed)
    i, j = np.array(ij).T
    smap = overlap.StationMap.of(ghe.tcp_motion(B[i], B[j]), ij, n)
    L = smap.dense()
    np.testing.assert_array_equal(L, overlap.station_to_motion_map(ghe.tcp_motion(B[i], B[j]), ij, n))

    for iterations in (0, 3):
        np.testing.assert_allclose(overlap.station_variances_from_motions(r, J, W, smap, Q, iterations),
                                   _dense_station_variances(r, J, W, L, Q, iterations), rtol=RTOL, atol=0)
    theta = overlap.station_variances_from_motions(r, J, W, smap, Q)

    mu = overlap.motion_uncertainty(B, C, X, pairs, cov_m, setup)
    np.testing.assert_allclose(list(mu.station_variances.values()), theta, rtol=RTOL, atol=0)
    cov_e = variance.covariances(Q, theta)
    Jf, WJ = J.reshape(-1, 6), (W @ J).reshape(-1, 6)
    A_inv = inverse_information(Jf.T @ WJ)
    K = -A_inv @ WJ.T @ L
    blocks = np.zeros((6 * n, 6 * n))
    for s in range(n):
        blocks[6 * s:6 * s + 6, 6 * s:6 * s + 6] = cov_e[s]
    scale = np.abs(mu.hand_eye).max()
    np.testing.assert_allclose(mu.hand_eye, symmetric(K @ blocks @ K.T), rtol=RTOL, atol=RTOL * scale)
    np.testing.assert_allclose(mu.sensitivity, K.reshape(6, n, 6), rtol=RTOL, atol=RTOL * np.abs(K).max())
    np.testing.assert_allclose(mu.information_inverse, A_inv, rtol=RTOL, atol=0)
    # the sandwich with the full motion covariance (dense) is the same
    np.testing.assert_allclose(overlap.estimator_covariance(J, W, mu.motion_covariance), mu.hand_eye, rtol=1e-8,
                               atol=1e-12 * scale)


def test_station_map_blocks_are_the_dense_products() -> None:
    """L^T X and the motions' own blocks of L C L^T by blocks equal the dense products."""
    rng = np.random.default_rng(5)
    B = make_data("eye_in_hand", 4, 0).base_T_tcp[:7]
    pairs = [(0, 1), (1, 2), (2, 0), (3, 6), (6, 4), (5, 3)]
    i, j = np.array(pairs).T
    smap = overlap.StationMap.of(ghe.tcp_motion(B[i], B[j]), pairs, 7)
    L = smap.dense()
    X = rng.normal(size=(6, 6, 4))
    np.testing.assert_allclose(smap.transpose_times(X).reshape(-1, 4), L.T @ X.reshape(-1, 4), rtol=1e-13,
                               atol=1e-13)
    A = rng.normal(size=(7, 6, 6))
    C = A @ np.swapaxes(A, 1, 2)
    full = overlap.motion_residual_covariance(ghe.tcp_motion(B[i], B[j]), pairs, C)
    own = np.array([full[6 * m:6 * m + 6, 6 * m:6 * m + 6] for m in range(len(pairs))])
    np.testing.assert_allclose(smap.diagonal_blocks(C), own, rtol=1e-12, atol=1e-12 * np.abs(own).max())


@pytest.mark.parametrize("bad", [[(0, 1), (2, 2)], [(0, 1), (1, 5)], [(-1, 2)]])
def test_station_map_refuses_pairs_that_are_not_two_stations(bad: list[tuple[int, int]]) -> None:
    motions = np.broadcast_to(np.eye(4), (len(bad), 4, 4))
    with pytest.raises(ValueError, match="not a pair of distinct stations in 0..4"):
        overlap.StationMap.of(motions, bad, 5)
    with pytest.raises(ValueError, match="2 motions but 1 pairs"):
        overlap.StationMap.of(np.broadcast_to(np.eye(4), (2, 4, 4)), [(0, 1)], 5)
