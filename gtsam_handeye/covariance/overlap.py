"""Overlapping AX=XB motions: their correlation through shared stations, and the honest hand-eye covariance.

Frames and conventions: see docs/frames.md; the reasoning, and what was measured, in
:mod:`gtsam_handeye.covariance.uncertainty`.

    motion_clusters                       independent groups of motions (connected by shared stations)
    StationMap, station_to_motion_map     first-order map L of station errors to motion residuals (6M, 6N)
    motion_residual_covariance            the full (6M, 6M) covariance of overlapping motions
    estimator_covariance, gls_covariance  covariance of a weighted estimator / of the best one, given it
    station_variances_from_motions        station-level variance components from motion residuals
    motion_uncertainty                    all of it for an AX=XB calibration (pairs "all"/"consecutive")

L has two (6, 6) blocks per motion (the motion's two stations), so :class:`StationMap` keeps just those:
everything on the calibration's path (:func:`station_variances_from_motions`, :func:`motion_uncertainty`)
costs O(M + N) for M motions of N stations, never a dense (6M, 6N) or (6N, 6N) matrix. The dense
matrices (``StationMap.dense``, :func:`motion_residual_covariance`, :func:`gls_covariance`) are for
reference on small sets.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_handeye.covariance import uncertainty
from gtsam_handeye.covariance.uncertainty import inverse_information, symmetric
from gtsam_handeye.factors.factories import (
    check_setup,
    motion_pairs,
    motion_term,
    mounted_motion,
    robot_world_term,
    station_term,
    tcp_motion,
)
from gtsam_handeye.factors.keys import ROBOT_WORLD_KEY
from gtsam_handeye.geometry.poses import (
    PoseLike,
    adjoint,
    se3_inv,
    to_matrix,
    to_pose3,
)
from gtsam_handeye.start import initialization
from gtsam_handeye.weighting import variance
from gtsam_handeye.weighting.components import VarianceComponents

#: The robot-world key of :func:`axxb_uncertainty`'s own small graph.
_ROBOT_WORLD_KEY = ROBOT_WORLD_KEY

# Keys of the temporary terms built here (never seen by a user's graph).
_HAND_EYE_KEY, __ROBOT_WORLD_KEY = 0, 1


# --------------------------------------------------------------------------------------------------
# 2. Overlapping motions.


def motion_clusters(pairs: Sequence[tuple[int, int]]) -> np.ndarray:
    """Independent groups of motions: the connected components of the stations they share.

    Two motions sharing a station are correlated (the station's error enters both), so the only
    clustering under which clusters are independent joins every chain of shared stations. For
    ``pairs="consecutive"`` and ``"all"`` this is one cluster (no cluster-robust sandwich is possible:
    use :func:`motion_uncertainty`); for disjoint pairs ``(0, 1), (2, 3), ...`` each motion is its own.

    Args:
        pairs: M station index pairs (i, j) of the motions (as :func:`gtsam_handeye.motion_pairs` returns).

    Returns:
        (M,) int labels 0..G-1, numbered in order of first appearance.
    """
    ij = [(int(i), int(j)) for i, j in pairs]
    parent: dict[int, int] = {}

    def find(a: int) -> int:
        parent.setdefault(a, a)
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in ij:
        parent[find(i)] = find(j)
    roots: dict[int, int] = {}
    return np.array([roots.setdefault(find(i), len(roots)) for i, _ in ij], dtype=int)


@dataclass(frozen=True)
class StationMap:
    """The first-order map ``r = L e`` of the station errors onto the motion residuals, by its blocks.

    A station error ``e_i`` (6) is a right perturbation of the robot reading, ``base_T_tcp[i] Exp(e_i)``,
    and equally whatever else enters the station residual ``r_i`` as ``+e_i`` (a camera error ``c_i``
    enters eye-in-hand as ``e_i = -Ad(X) c_i``, as in :func:`gtsam_handeye.weighting.variance.group_maps`). The
    measured motion is then ``Exp(-e_i) M_ij Exp(e_j) = M_ij Exp(e_j - Ad(inv(M_ij)) e_i)``, so

        r_ij = e_j - Ad(inv(tcp_i_T_tcp_j)) e_i:

    L's row block m (motion ``(i, j) = pairs[m]``) holds the identity at column block j and
    ``-adjoints[m]`` at column block i, and nothing else.

    Attributes:
        pairs: (M, 2) int station indices (i, j) of the motions, i != j.
        adjoints: (M, 6, 6) ``Ad(inv(tcp_i_T_tcp_j))``.
        n_stations: N.
    """

    pairs: np.ndarray
    adjoints: np.ndarray
    n_stations: int

    @classmethod
    def of(cls, tcp_i_T_tcp_j: np.ndarray, pairs: Sequence[tuple[int, int]] | np.ndarray,
           n_stations: int) -> StationMap:
        """The map of the M measured tcp motions (M, 4, 4) [m] between the station ``pairs`` of N stations."""
        M = np.asarray(tcp_i_T_tcp_j, dtype=float).reshape(-1, 4, 4)
        ij = np.asarray(pairs, dtype=int).reshape(-1, 2)
        if len(M) != len(ij):
            raise ValueError(f"{len(M)} motions but {len(ij)} pairs")
        bad = np.flatnonzero((ij[:, 0] == ij[:, 1]) | np.any((ij < 0) | (ij >= n_stations), axis=1))
        if bad.size:
            i, j = ij[bad[0]]
            raise ValueError(f"motion pair ({i}, {j}) is not a pair of distinct stations in 0..{n_stations - 1}")
        return cls(ij, adjoint(se3_inv(M)), int(n_stations))

    def dense(self) -> np.ndarray:
        """L as a (6M, 6N) matrix, motion m's rows at ``6m:6m+6``, station i's columns at ``6i:6i+6``."""
        L = np.zeros((6 * len(self.pairs), 6 * self.n_stations))
        for m, (i, j) in enumerate(self.pairs):
            L[6 * m:6 * m + 6, 6 * j:6 * j + 6] = np.eye(6)
            L[6 * m:6 * m + 6, 6 * i:6 * i + 6] = -self.adjoints[m]
        return L

    def transpose_times(self, X: np.ndarray) -> np.ndarray:
        """``L^T X`` by station blocks, (N, 6, p), for X (M, 6, p) by motion blocks."""
        out = np.zeros((self.n_stations, 6, X.shape[2]))
        np.add.at(out, self.pairs[:, 1], X)
        np.add.at(out, self.pairs[:, 0], -np.swapaxes(self.adjoints, 1, 2) @ X)
        return out

    def diagonal_blocks(self, C: np.ndarray) -> np.ndarray:
        """The motions' own blocks ``(L blockdiag(C_i) L^T)_mm = C_j + Ad_m C_i Ad_m^T``: (..., M, 6, 6) for
        station blocks C (..., N, 6, 6)."""
        i, j = self.pairs.T
        return C[..., j, :, :] + self.adjoints @ C[..., i, :, :] @ np.swapaxes(self.adjoints, 1, 2)


def station_to_motion_map(tcp_i_T_tcp_j: np.ndarray, pairs: Sequence[tuple[int, int]], n_stations: int) -> np.ndarray:
    """First-order map L (6M, 6N) of the station errors onto the motion residuals, ``r = L e``, as a matrix.

    See :class:`StationMap` (which keeps only L's nonzero blocks).

    Args:
        tcp_i_T_tcp_j: (M, 4, 4) measured tcp motions [m].
        pairs: the M station pairs (i, j).
        n_stations: N.

    Returns:
        (6M, 6N) matrix, motion m's rows at ``6m:6m+6``, station i's columns at ``6i:6i+6``.
    """
    return StationMap.of(tcp_i_T_tcp_j, pairs, n_stations).dense()


def _block_diag(blocks: np.ndarray) -> np.ndarray:
    n, k, _ = blocks.shape
    out = np.zeros((n * k, n * k))
    for i in range(n):
        out[k * i:k * i + k, k * i:k * i + k] = blocks[i]
    return out


def motion_residual_covariance(
    tcp_i_T_tcp_j: np.ndarray, pairs: Sequence[tuple[int, int]], station_covariances: np.ndarray
) -> np.ndarray:
    """The full covariance (6M, 6M) of the motion residuals when the errors are per station.

    ``Cov(r_ij, r_kl)`` is nonzero whenever the motions share a station: ``Sigma = L blockdiag(C_i) L^T``
    with L from :func:`station_to_motion_map`. Its rank is at most 6N - 6 (a common base-frame error of
    all stations moves no motion), far below 6M for ``pairs="all"``.

    Args:
        tcp_i_T_tcp_j: (M, 4, 4) measured tcp motions [m].
        pairs: the M station pairs (i, j).
        station_covariances: (N, 6, 6) covariances ``C_i`` of the station errors ``e_i`` (or one (6, 6) for
            all), tangent ``[omega; v]`` of the tcp frame [rad^2, m^2].
    """
    C = np.asarray(station_covariances, dtype=float)
    n = 1 + max(max(i, j) for i, j in pairs)
    if C.ndim == 2:
        C = np.broadcast_to(C, (n, 6, 6))
    L = station_to_motion_map(tcp_i_T_tcp_j, pairs, len(C))
    return symmetric(L @ _block_diag(np.asarray(C)) @ L.T)


def estimator_covariance(jacobians: np.ndarray, weights: np.ndarray, residual_covariance: np.ndarray) -> np.ndarray:
    """Covariance of the weighted least-squares estimate when its weights are not the inverse covariance.

    The estimator minimises ``sum_m r_m^T W_m r_m`` (independent blocks, e.g. the motions whitened one by
    one); the residuals' true covariance is ``Sigma`` (full, e.g. :func:`motion_residual_covariance`):

        Cov = (J^T W J)^-1 J^T W Sigma W J (J^T W J)^-1.

    With ``Sigma = blockdiag(inv(W_m))`` this is ``(J^T W J)^-1``, the inverse information.

    Args:
        jacobians: (M, k, p) unwhitened Jacobians of the residual blocks.
        weights: (M, k, k) the weights ``W_m`` the estimator used (``inv(Cov_m)``).
        residual_covariance: (M k, M k) the true covariance of the stacked residuals.

    Returns:
        (p, p).
    """
    J = np.asarray(jacobians, dtype=float)
    WJ = (np.asarray(weights, dtype=float) @ J).reshape(-1, J.shape[2])
    A_inv = inverse_information(J.reshape(-1, J.shape[2]).T @ WJ)
    return symmetric(A_inv @ WJ.T @ np.asarray(residual_covariance, dtype=float) @ WJ @ A_inv)


def gls_covariance(
    jacobians: np.ndarray, station_map: np.ndarray, station_covariances: np.ndarray, rcond: float = 1e-6
) -> np.ndarray:
    """Covariance ``(J^T Sigma^+ J)^-1`` of the best (generalised least-squares) estimator, ``Sigma = L C L^T``.

    For correlated residuals this is the covariance that an estimator weighting with the full ``Sigma``
    would reach. ``Sigma`` of overlapping motions is singular (rank <= 6N - 6 of 6M rows; the Jacobians lie
    in its range to first order), so it is taken in the range of L: with U an orthonormal basis of it,
    ``(J^T U (U^T Sigma U)^-1 U^T J)^-1``, computed from ``L^T L`` (6N, 6N) rather than from Sigma
    (6M, 6M). For the motions of N stations with station-level noise it is about the covariance the AX=ZB
    formulation reaches on the same stations (measured).

    Args:
        jacobians: (M, k, p) unwhitened Jacobians.
        station_map: (M k, q) L (:func:`station_to_motion_map`; the identity for a plain full Sigma).
        station_covariances: (N, 6, 6) blocks of C (q = 6N) or the full (q, q) C.
        rcond: singular values of L below ``rcond`` times the largest count as zero.

    Returns:
        (p, p).
    """
    J = np.asarray(jacobians, dtype=float)
    J = J.reshape(-1, J.shape[2])
    L = np.asarray(station_map, dtype=float)
    C = np.asarray(station_covariances, dtype=float)
    if C.ndim == 3:
        C = _block_diag(C)
    G = symmetric(L.T @ L)
    s2, V = np.linalg.eigh(G)
    keep = s2 > (rcond**2) * s2[-1]
    T = V[:, keep] / np.sqrt(s2[keep])  # U = L T is an orthonormal basis of the range of L
    UJ = T.T @ (L.T @ J)
    USU = symmetric(T.T @ G @ C @ G @ T)
    return inverse_information(UJ.T @ np.linalg.solve(USU, UJ))


def _fit(jacobians: np.ndarray, weights: np.ndarray, station_map: StationMap) -> tuple[np.ndarray, np.ndarray]:
    """``(A^-1, P)`` of the estimator's linearised fit: ``A = J^T W J`` (p, p), and P (N, p, 6) with
    ``P_i = A^-1 (W J)^T L_:,i``: the estimate moves by ``-sum_i P_i e_i`` for station errors e."""
    J = jacobians
    WJ = weights @ J  # (M, 6, p)
    A_inv = inverse_information(J.reshape(-1, J.shape[2]).T @ WJ.reshape(-1, J.shape[2]))
    return A_inv, A_inv @ np.swapaxes(station_map.transpose_times(WJ), 1, 2)


def _fitted_blocks(jacobians: np.ndarray, P: np.ndarray, station_map: StationMap, Q: np.ndarray,
                   LQL: np.ndarray) -> np.ndarray:
    """The motions' own blocks of ``R Q_k R^T`` (K, M, 6, 6) with ``R = L - J P`` the residuals' map after the fit.

    ``R_m Q R_m^T = (L Q L^T)_mm - J_m X_m - X_m^T J_m^T + J_m S J_m^T`` with ``S = sum_i P_i Q_i P_i^T`` and
    ``X_m = sum_i P_i Q_i L_mi^T = P_j Q_j - P_i Q_i Ad_m^T``: two stations per motion, O(M + N).
    """
    J, (i, j) = jacobians, station_map.pairs.T
    S = np.einsum("npa,knab,nqb->kpq", P, Q, P, optimize=True)  # (K, p, p)
    X = P[j] @ Q[:, j] - P[i] @ Q[:, i] @ np.swapaxes(station_map.adjoints, 1, 2)  # (K, M, p, 6)
    JX = J @ X
    return LQL - JX - np.swapaxes(JX, -1, -2) + J @ S[:, None] @ np.swapaxes(J, 1, 2)


def station_variances_from_motions(
    residuals: np.ndarray,
    jacobians: np.ndarray,
    weights: np.ndarray,
    station_map: StationMap,
    station_components: np.ndarray,
    iterations: int = 3,
) -> np.ndarray:
    """Variance components of the station errors, estimated from correlated motion residuals.

    The station errors have ``Cov(e_i) = sum_k theta_k Q_k,i`` (the components of
    :func:`gtsam_handeye.weighting.variance.component_matrices` for a station term). At the estimate the motion
    residuals are, to first order, ``r = R e`` with ``R = (I - J (J^T W J)^-1 J^T W) L`` (the fit of the
    estimator actually used). Quadratic forms ``q_k = sum_m r_m^T D_k,m r_m`` with
    ``D_k,m = V_m^-1 (L Q_k L^T)_mm V_m^-1`` (V_m the current marginal covariance of motion m) have the
    expectation ``E q_k = sum_l theta_l tr(D_k R Q_l R^T)``: solved for theta, an unbiased estimate
    that takes the correlation of the motions (and the degrees of freedom of the fit) into account,
    unlike one that treats the motions as independent. A component estimated below zero is dropped
    (set to 0) and the others re-solved, which biases the survivors a little. The weights D are
    re-formed from the estimate ``iterations`` times. Only the motions' own (6, 6) blocks of
    ``R Q_l R^T`` enter, each from the motion's two stations: O(M + N).

    Measured on the linear model of the paper's 18 stations (300 draws, ``variance.MODELS["isotropic"]``
    at station level): mean estimate / truth 0.97, 1.10, 0.99 (robot_tcp.rot, robot_tcp.tra,
    robot_base.rot) for ``pairs="all"``, 0.92, 1.17, 0.97 for consecutive pairs. The tcp translation
    component is weakly determined by motions (relative spread ~60 % per data set with all pairs, 2 % of
    the sets at 0; 21 % with consecutive pairs): the lever arm of the base-frame rotation errors
    dominates the motions' translations.

    Args:
        residuals: (M, 6) unwhitened motion residuals at the estimate.
        jacobians: (M, 6, p) their unwhitened Jacobians.
        weights: (M, 6, 6) the weights ``W_m`` of the estimator that produced the estimate.
        station_map: L of the motions (:class:`StationMap`).
        station_components: (K, N, 6, 6) ``Q_k,i``.
        iterations: re-weightings of the quadratic forms.

    Returns:
        (K,) variances theta (non-negative) [rad^2, m^2 per axis, as the components' patterns].
    """
    J = np.asarray(jacobians, dtype=float)
    rm = np.asarray(residuals, dtype=float).reshape(len(J), 6)
    Q = np.asarray(station_components, dtype=float)
    K = len(Q)
    _, P = _fit(J, np.asarray(weights, dtype=float), station_map)
    LQL = station_map.diagonal_blocks(Q)  # (K, M, 6, 6)
    RQR = _fitted_blocks(J, P, station_map, Q, LQL)
    theta = np.ones(K)
    for it in range(iterations + 1):
        V = np.einsum("k,kmij->mij", theta, LQL) if it else np.einsum("kmij->mij", LQL)
        V = V + 1e-12 * np.trace(V, axis1=1, axis2=2).mean() * np.eye(6)
        Vi = np.linalg.inv(V)
        D = Vi[None] @ LQL @ Vi[None]  # (K, M, 6, 6)
        q = np.einsum("ma,kmab,mb->k", rm, D, rm)
        F = np.einsum("kmab,lmba->kl", D, RQR)
        live = np.ones(K, dtype=bool)
        while True:
            sol = np.zeros(K)
            sol[live] = np.linalg.lstsq(F[np.ix_(live, live)], q[live], rcond=None)[0]
            if np.all(sol >= 0) or live.sum() == 1:
                break
            live[int(np.argmin(sol))] = False  # the most negative component is dropped, the rest re-solved
        theta = np.maximum(sol, 0.0)
        if not np.any(theta > 0):
            break
    return theta


@dataclass(frozen=True)
class MotionUncertainty:
    """The honest uncertainty of an AX=XB hand-eye estimated from (overlapping) motions.

    Attributes:
        hand_eye: (6, 6) covariance of the estimate actually computed (motions whitened as independent),
            with the correlation through shared stations: ``(J^T W J)^-1 J^T W Sigma W J (J^T W J)^-1``.
        information_inverse: (6, 6) ``(J^T W J)^-1``: what ``gtsam.Marginals`` reports (motions counted
            as independent).
        station_variances: the station-level variance components, label -> variance [rad^2, m^2].
        station_covariances: (N, 6, 6) ``Cov(e_i)`` of the station errors, tcp frame [rad^2, m^2].
        sensitivity: (6, N, 6) ``d xi_X / d e_i``: the hand-eye's error is ``sum_i sensitivity[:, i] e_i``.
        jacobians: (M, 6, 6) unwhitened motion Jacobians with respect to the hand-eye.
        station_map: L (:class:`StationMap`; ``station_map.dense()`` is the (6M, 6N) matrix).
    """

    hand_eye: np.ndarray
    information_inverse: np.ndarray
    station_variances: dict[str, float]
    station_covariances: np.ndarray
    sensitivity: np.ndarray
    jacobians: np.ndarray
    station_map: StationMap

    @property
    def motion_covariance(self) -> np.ndarray:
        """(6M, 6M) the full covariance ``Sigma = L blockdiag(C_i) L^T`` of the motion residuals (dense)."""
        L = self.station_map.dense()
        return symmetric(L @ _block_diag(self.station_covariances) @ L.T)

    def hand_eye_gls(self) -> np.ndarray:
        """(6, 6) covariance of the best linear estimator (weighting with the full Sigma), for reference (dense)."""
        return gls_covariance(self.jacobians, self.station_map.dense(), self.station_covariances)


def motion_uncertainty(
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    hand_eye: PoseLike,
    pairs: str | Sequence[tuple[int, int]],
    motion_covariances: np.ndarray,
    setup: str = "eye_in_hand",
    groups: Sequence[variance.NoiseGroup] = variance.MODELS["isotropic"],
) -> MotionUncertainty:
    """Covariance of an AX=XB hand-eye when the motions share stations (``pairs="all"``, consecutive, ...).

    The errors are modelled per station (robot reading, camera pose) with the noise ``groups`` of
    :mod:`gtsam_handeye.weighting.variance` applied to *stations* (robot_tcp: in the tcp frame; robot_base: in the
    base frame, ``Ad(inv(base_T_tcp[i]))``; camera: in the camera frame). Their variance components are
    estimated from the motion residuals with :func:`station_variances_from_motions`, the full motion
    covariance is propagated (:func:`motion_residual_covariance`) and the estimator's covariance is the
    sandwich :func:`estimator_covariance` with the weights the estimator used. The whole chain is linear
    in the station errors, so :attr:`MotionUncertainty.sensitivity` also gives the hand-eye's
    correlation with anything else computed from the same stations (the robot-world step:
    :func:`~.uncertainty.hand_eye_station_cross_covariance`). The sandwich is formed station by station,
    ``sum_i K_i C_i K_i^T`` with ``K = d xi_X / d e``: O(M + N) for M motions of N stations.

    This is the right model when the errors are independent per station (the paper's noise model 1:
    mean NEES 6.03 with all pairs, 6.92 with consecutive ones, 100 runs). When they are independent per
    *consecutive motion* (a drifting robot, the paper's noise model 2), the consecutive motions are
    independent and ``gtsam.Marginals`` of ``pairs="consecutive"`` is about right (measured 7.1, 50 runs;
    this function then 5.0, conservative); with all pairs Marginals is overconfident there too (57.8)
    and this function gives 5.7.

    Args:
        base_T_tcp: (N, 4, 4) robot readings [m].
        cam_T_target: (N, 4, 4) camera poses of the target [m].
        hand_eye: the estimate ``tcp_T_mounted`` (Pose3 or (4, 4)).
        pairs: the motions the estimate used: "consecutive", "all" or a list of (i, j).
        motion_covariances: (M, 6, 6) the per-motion covariances the estimator whitened with (e.g.
            ``VarianceComponents.covariances(values)``, concatenated over terms), [rad^2, m^2].
        setup: "eye_in_hand" or "eye_to_hand".
        groups: the station-level noise groups (default: robot errors in the tcp frame, isotropic, and
            rotation errors in the base frame, as ``variance.MODELS["isotropic"]``).

    Returns:
        A :class:`MotionUncertainty`.
    """
    check_setup(setup)
    B = np.asarray(base_T_tcp, dtype=float)
    C = np.asarray(cam_T_target, dtype=float)
    X = to_matrix(hand_eye)
    ij = motion_pairs(len(B), pairs)
    i, j = np.array(ij).T
    motions = tcp_motion(B[i], B[j])
    term = motion_term(_HAND_EYE_KEY, motions, mounted_motion(C[i], C[j], setup), "gaussian")
    r, H = term.residual([X], True)
    assert H is not None
    J = np.asarray(H[0]).reshape(len(ij), 6, 6)
    r = np.asarray(r).reshape(len(ij), 6)
    cov_m = np.asarray(motion_covariances, dtype=float)
    if cov_m.shape != (len(ij), 6, 6):
        raise ValueError(f"motion_covariances must be ({len(ij)}, 6, 6), one per motion, got {cov_m.shape}")
    W = np.linalg.inv(cov_m)

    stations = station_term(_HAND_EYE_KEY, __ROBOT_WORLD_KEY, B, C, setup, "gaussian")
    camera_frame = "mounted" if setup == "eye_in_hand" else "fixed"
    Q = variance.component_matrices(stations, {_HAND_EYE_KEY: X, __ROBOT_WORLD_KEY: np.eye(4)}, groups, camera_frame)
    L = StationMap.of(motions, ij, len(B))
    theta = station_variances_from_motions(r, J, W, L, Q)
    cov_e = variance.covariances(Q, theta)
    A_inv, P = _fit(J, W, L)  # d xi_X / d e_i = -P_i
    return MotionUncertainty(
        hand_eye=symmetric(np.einsum("nab,nbc,ndc->ad", P, cov_e, P, optimize=True)),
        information_inverse=A_inv,
        station_variances=dict(zip(variance.component_labels(groups), (float(t) for t in theta))),
        station_covariances=cov_e,
        sensitivity=-np.swapaxes(P, 0, 1),
        jacobians=J,
        station_map=L,
    )


def axxb_uncertainty(
    hand_eye: gtsam.Pose3,
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    setup: str,
    pairs: list[tuple[int, int]],
    motion_covariances: np.ndarray,
) -> tuple[np.ndarray, gtsam.Pose3, np.ndarray]:
    """Honest AX=XB covariances: (hand-eye covariance, robot-world, robot-world covariance).

    Motions that share stations are correlated: the hand-eye's covariance is propagated from per-station
    errors (:func:`gtsam_handeye.covariance.overlap.motion_uncertainty`) instead of counting the motions as
    independent. The robot-world is then estimated from the stations of the used motions with the
    hand-eye held, and its covariance includes the hand-eye's (and their correlation through the shared
    stations: :func:`gtsam_handeye.covariance.uncertainty.robot_world_after_hand_eye_covariance`).
    """
    mu = motion_uncertainty(base_T_tcp, cam_T_target, hand_eye, pairs, motion_covariances, setup)
    stations = np.array(sorted({i for pair in pairs for i in pair}))
    B, C = base_T_tcp[stations], cam_T_target[stations]
    term = robot_world_term(_ROBOT_WORLD_KEY, hand_eye.matrix(), B, C, setup, "gaussian")
    weighting = VarianceComponents([term], groups=variance.MODELS["isotropic"],
                                   camera_frame="mounted" if setup == "eye_in_hand" else "fixed")
    graph = gtsam.NonlinearFactorGraph()
    weighting.add_to(graph)
    values = gtsam.Values()
    values.insert(_ROBOT_WORLD_KEY, to_pose3(initialization.robot_world_from_stations(
        hand_eye.matrix(), B, term.fixed_T_mounted)))
    values = weighting.optimize(graph, values)
    robot_world = values.atPose3(_ROBOT_WORLD_KEY)
    covs = weighting.covariances(values)[0]
    J_X, J_Z, _ = uncertainty.station_jacobians(hand_eye, robot_world, B, C, covs, setup)
    cross = uncertainty.hand_eye_station_cross_covariance(mu.sensitivity[:, stations], mu.station_covariances[stations],
                                                          covs)
    cov_robot_world, _ = uncertainty.robot_world_after_hand_eye_covariance(J_X, J_Z, mu.hand_eye, cross)
    return mu.hand_eye, robot_world, cov_robot_world
