"""Honest uncertainty of a calibration: covariances that stay right when the noise model is not.

Frames and conventions: see docs/frames.md. Every covariance here is in GTSAM's Pose3 tangent
``[omega; v]`` (rad, m), right perturbation ``T * Exp(xi)``; Jacobians are ``d r / d xi`` of the
"gaussian" residual ``r_i = [phi; a]`` (rotation vector and translation of ``inv(P_i) @ M_i``, 6 rows per
station or motion, see :mod:`gtsam_handeye.weighting.variance`).

``gtsam.Marginals`` of a whitened graph is the inverse Fisher information ``(J^T W J)^-1``. It is the
covariance of the estimate only when the noise model is the truth: the right covariance *and* independent
stations (motions). This module gives the tools for when that is in doubt:

    sandwich_covariance                   Huber-White / cluster-robust ``A^-1 B A^-1`` from the residuals
    (overlapping AX=XB motions: :mod:`gtsam_handeye.covariance.overlap`)
    station_jacobians                     whitened station Jacobians for the robot-world step
    robot_world_after_hand_eye_covariance robot-world covariance with the hand-eye's uncertainty added
    hand_eye_station_cross_covariance     the correlation of that hand-eye with the station noise
    jackknife_covariance                  leave-one-station-out jackknife of any estimator
    nees                                  normalised estimation error squared

Why overlapping motions need this: with N stations, ``pairs="all"`` forms N(N-1)/2 motions, but they are
all functions of the same N robot readings (and camera poses): motion (i, j) carries the errors of
stations i and j, so every two motions that share a station are correlated. Counted as independent, the
motions claim about N/2 times the information they hold; consecutive motions share a station too, with a
negative correlation. The remedy here is exact first-order propagation (:func:`~.overlap.motion_uncertainty`):
errors ``e_i`` per station (6, in the frame of the station residual, i.e. the tcp frame of the robot
reading), their covariance modelled with the same noise groups as :mod:`gtsam_handeye.weighting.variance` and its
components estimated from the motion residuals with the correlation taken into account; then

    r_ij = e_j - Ad(inv(tcp_i_T_tcp_j)) e_i          (first order, :func:`~.overlap.station_to_motion_map`)

and the covariance of the estimator actually used (the motions whitened as if independent) is the
sandwich ``(J^T W J)^-1 J^T W Sigma W J (J^T W J)^-1`` with ``Sigma = L blockdiag(Cov(e_i)) L^T``. A
cluster-robust sandwich by shared stations is no alternative for the usual pairs: the motions then form
one connected cluster (:func:`~.overlap.motion_clusters`), and one cluster estimates nothing.

Measured on the paper's simulation (``simulate(seed, noise_model=1)``: 18 stations, robot noise per
station; mean NEES over seeds 0..99, honest = 6; tests/test_uncertainty.py): the AX=XB hand-eye's
``gtsam.Marginals`` covariance gives 64.4 with ``pairs="all"`` and 11.1 with ``"consecutive"``;
:func:`~.overlap.motion_uncertainty` gives 6.03 and 6.92. The robot-world estimated afterwards with the hand-eye
held: its conditional covariance 24.9 ("all") / 38.4 ("consecutive"), with the hand-eye's honest
covariance added (:func:`robot_world_after_hand_eye_covariance`) 6.4 / 6.9.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gtsam
import numpy as np

from gtsam_handeye.factors.callback import key_columns
from gtsam_handeye.factors.factories import station_term
from gtsam_handeye.factors.keys import HAND_EYE_KEY, ROBOT_WORLD_KEY
from gtsam_handeye.factors.terms import HandEyeTerm
from gtsam_handeye.geometry.poses import PoseLike, to_matrix, to_pose3
from gtsam_handeye.weighting import reml, variance
from gtsam_handeye.weighting.reml import inverse_information

#: Small-sample corrections of :func:`sandwich_covariance`.
SMALL_SAMPLE = ("CR2", "CR1", "none")
# Keys of the temporary terms built here (never seen by a user's graph).
_HAND_EYE_KEY, _ROBOT_WORLD_KEY = HAND_EYE_KEY, ROBOT_WORLD_KEY


# --------------------------------------------------------------------------------------------------
# Small helpers.


def symmetric(C: np.ndarray) -> np.ndarray:
    return 0.5 * (C + np.swapaxes(C, -1, -2))


def _as_blocks(jacobians: np.ndarray, residuals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians (n, k, p) and residuals (n, k) checked; residuals may come flat (n*k,)."""
    J = np.asarray(jacobians, dtype=float)
    if J.ndim != 3:
        raise ValueError(f"jacobians must be (n, k, p) (row blocks, rows per block, parameters), got {J.shape}")
    r = np.asarray(residuals, dtype=float).reshape(J.shape[0], J.shape[1])
    if not (np.all(np.isfinite(J)) and np.all(np.isfinite(r))):
        raise ValueError("jacobians and residuals must be finite")
    return J, r


def stacked_jacobians(terms: Sequence[HandEyeTerm], values: gtsam.Values) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Unwhitened residuals and Jacobians of ``terms`` at ``values``, over the union of their keys.

    Args:
        terms: hand-eye terms (any metric; rows per station ``k`` = 6 for "gaussian", 9 otherwise).
        values: the poses of every key of the terms.

    Returns:
        ``(r, J, keys)``: r (n, k) residuals of all stations (motions) in term order, J (n, k, p) the
        Jacobians, keys sorted, with the columns of each key in that order (6 per pose, right perturbation;
        1 per float: :func:`gtsam_handeye.factors.callback.key_columns`).
    """
    keys = sorted({k for t in terms for k in t.keys})
    col = key_columns(keys, {k: d for t in terms for k, d in zip(t.keys, t.key_dims)})
    width = max(c.stop for c in col.values())
    rs, Js = [], []
    for term in terms:
        r, H = term.residual(term.poses_at(values), True)
        assert H is not None
        rows = term.rows // term.size
        J = np.zeros((term.size, rows, width))
        for k, Hk in zip(term.keys, H):
            J[:, :, col[k]] = np.asarray(Hk).reshape(term.size, rows, -1)
        rs.append(np.asarray(r).reshape(term.size, rows))
        Js.append(J)
    return np.concatenate(rs), np.concatenate(Js), keys


def whiten(covariances: np.ndarray, residuals: np.ndarray, jacobians: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whitened residuals ``S_i r_i`` (n, k) and Jacobians ``S_i J_i`` (n, k, p), ``S_i^T S_i = inv(Cov_i)``.

    Args:
        covariances: (n, k, k) per-station (per-motion) covariances of the residuals.
        residuals: (n, k).
        jacobians: (n, k, p).
    """
    S = variance.sqrt_information(np.asarray(covariances, dtype=float))
    return np.einsum("nij,nj->ni", S, residuals), S @ jacobians


# --------------------------------------------------------------------------------------------------
# 1. The sandwich.


def sandwich_covariance(
    jacobians: np.ndarray,
    whitened_residuals: np.ndarray,
    clusters: np.ndarray | Sequence[int] | None = None,
    small_sample: str = "CR2",
) -> np.ndarray:
    """Misspecification-robust (Huber-White, cluster-robust) covariance ``A^-1 B A^-1`` of the parameters.

    ``A = sum_i J_i^T J_i`` is the information the noise model claims, and ``B = sum_c s_c s_c^T`` the
    spread of the scores ``s_c = sum_{i in c} J_i^T r_i`` that the data show, clusters c independent.
    When the model is right ``E[B] = A`` (to the small-sample correction) and the sandwich equals the
    inverse information ``A^-1`` (what ``gtsam.Marginals`` reports). When it is wrong, ``A^-1`` is not the
    covariance of the estimate but the sandwich still is (to first order, for many clusters): a wrong
    covariance (3x the assumed translation noise makes ``A^-1`` 9x too small in the translation-dominated
    directions) shows in the residuals' scores, and rows that are not independent (e.g. AX=XB motions that
    share stations) are summed into one cluster before squaring, so that their correlation counts.

    The sandwich is itself estimated from the residuals: with G clusters it has roughly G - p degrees of
    freedom, so a NEES computed with it averages above p (about ``p (G-1)/(G-p-1)``, Hotelling) even when
    it is unbiased; use it with many more clusters than parameters.

    Args:
        jacobians: whitened Jacobians ``J_i`` (n, k, p): n row blocks (stations or motions) of k rows, with
            respect to p parameters (e.g. 12 for hand-eye and robot-world, tangent ``[omega; v]`` each).
        whitened_residuals: whitened residuals ``r_i`` (n, k) (or flat (n k,)) at the estimate.
        clusters: (n,) integer label per row block: blocks with the same label are one cluster (e.g. the
            connected group of motions, :func:`~.overlap.motion_clusters`); None: each block its own cluster.
        small_sample: the correction for the residuals being smaller than the errors (the fit absorbs p
            of the N = n k rows):

            * "CR2" (default; Bell & McCaffrey 2002): each cluster's residuals are scaled by
              ``(I - H_cc)^(-1/2)`` with ``H_cc = J_c A^-1 J_c^T`` the cluster's leverage before forming its
              score. Exactly unbiased, ``E[sandwich] = A^-1``, when the model is right (tested).
            * "CR1" (Stata's): the sandwich times ``G/(G-1) * (N-1)/(N-p)``, G clusters, N rows. Right on
              average over directions, but not per direction when the leverage is uneven (18 stations,
              12 parameters: 0.89 to 1.13 of the truth, measured).
            * "none": the plain (HC0/CR0) sandwich, biased low by about the mean leverage ``p/N`` (18
              stations: 0.85 of the truth on average, measured).

    Returns:
        (p, p) covariance of the parameters, in their tangent [rad, m].

    Raises:
        ValueError: shapes, non-finite input, fewer than two clusters, unknown ``small_sample``.
    """
    J, r = _as_blocks(jacobians, whitened_residuals)
    if small_sample not in SMALL_SAMPLE:
        raise ValueError(f"small_sample must be one of {SMALL_SAMPLE}, got {small_sample!r}")
    n, k, p = J.shape
    labels = np.arange(n) if clusters is None else np.asarray(clusters)
    if labels.shape != (n,):
        raise ValueError(f"clusters must be one integer label per row block, shape ({n},), got {labels.shape}")
    groups = [np.flatnonzero(labels == c) for c in np.unique(labels)]
    G = len(groups)
    if G < 2:
        raise ValueError("the sandwich needs at least two independent clusters (got one: every row block is "
                         "correlated with the others; see motion_uncertainty for overlapping motions)")
    A = np.einsum("nki,nkj->ij", J, J)
    A_inv = inverse_information(A)
    B = np.zeros((p, p))
    for idx in groups:
        Jc = J[idx].reshape(-1, p)
        rc = r[idx].reshape(-1)
        if small_sample == "CR2":
            H = Jc @ A_inv @ Jc.T
            w, V = np.linalg.eigh(np.eye(len(rc)) - symmetric(H))
            w = np.maximum(w, 1e-12)  # a cluster that alone determines a direction: leverage 1
            rc = V @ ((V.T @ rc) / np.sqrt(w))
        s = Jc.T @ rc
        B += np.outer(s, s)
    cov = A_inv @ B @ A_inv
    if small_sample == "CR1":
        N = n * k
        cov *= G / (G - 1) * (N - 1) / max(N - p, 1)
    return symmetric(cov)


# --------------------------------------------------------------------------------------------------
# 3. The robot-world after the hand-eye (AX=XB).


def station_jacobians(
    hand_eye: PoseLike,
    robot_world: PoseLike,
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    covariances: np.ndarray,
    setup: str = "eye_in_hand",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whitened station Jacobians and residuals of the "gaussian" AX=ZB residual at (hand-eye, robot-world).

    Args:
        hand_eye: ``tcp_T_mounted`` (Pose3 or (4, 4)).
        robot_world: ``base_T_fixed``.
        base_T_tcp: (N, 4, 4) robot readings [m].
        cam_T_target: (N, 4, 4) camera poses of the target [m].
        covariances: (N, 6, 6) the station residuals' covariances the robot-world solve whitened with.
        setup: "eye_in_hand" or "eye_to_hand".

    Returns:
        ``(J_X, J_Z, r)``: whitened Jacobians (N, 6, 6) with respect to the hand-eye and the robot-world,
        and the whitened residuals (N, 6).
    """
    term = station_term(_HAND_EYE_KEY, _ROBOT_WORLD_KEY, base_T_tcp, cam_T_target, setup, "gaussian")
    r, H = term.residual([to_matrix(hand_eye), to_matrix(robot_world)], True)
    assert H is not None
    n = term.size
    S = variance.sqrt_information(np.asarray(covariances, dtype=float))
    J_X = S @ np.asarray(H[0]).reshape(n, 6, 6)
    J_Z = S @ np.asarray(H[1]).reshape(n, 6, 6)
    return J_X, J_Z, np.einsum("nij,nj->ni", S, np.asarray(r).reshape(n, 6))


def robot_world_after_hand_eye_covariance(
    J_X: np.ndarray, J_Z: np.ndarray, cov_X: np.ndarray, cross: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Covariance of a robot-world estimated from stations with an estimated hand-eye held fixed.

    The robot-world solve minimises ``sum_i |w_i + J_X,i dX + J_Z,i dZ|^2`` (whitened station noise w,
    ``Cov(w) = I``) with the hand-eye's error dX held, so ``dZ = -A^-1 J_Z^T w + G dX`` with
    ``A = J_Z^T J_Z`` and ``G = -A^-1 J_Z^T J_X``, and

        Cov_Z = A^-1 + G Cov_X G^T - A^-1 J_Z^T C_wX G^T - G C_Xw J_Z A^-1,
        Cov(X, Z) = Cov_X G^T - C_Xw J_Z A^-1,

    with ``C_Xw = Cov(dX, w)`` the hand-eye's correlation with the station noise (``cross``; zero for a
    hand-eye from independent data). ``A^-1`` alone (``gtsam.Marginals`` of the robot-world solve) is the
    covariance *conditional* on the hand-eye being exact: overconfident, because the hand-eye's error
    moves the robot-world through the lever arm of the stations.

    Args:
        J_X: (n, 6, 6) whitened station Jacobians with respect to the hand-eye (:func:`station_jacobians`).
        J_Z: (n, 6, 6) whitened station Jacobians with respect to the robot-world.
        cov_X: (6, 6) covariance of the hand-eye [rad^2, m^2] (for overlapping motions
            :attr:`~.overlap.MotionUncertainty.hand_eye`).
        cross: optional (6, n, 6) ``Cov(dX, w_i)`` (:func:`hand_eye_station_cross_covariance`). For an
            AX=XB hand-eye from the same stations it is small: the motions see differences of the
            station errors, the robot-world their mean (mean NEES 6.39 without, 6.37 with it, 100 runs).

    Returns:
        ``(cov_Z, joint)``: the robot-world's (6, 6) covariance and the (12, 12) joint covariance of
        (hand-eye, robot-world), in that order.
    """
    JX = np.asarray(J_X, dtype=float).reshape(-1, 6)
    JZ = np.asarray(J_Z, dtype=float).reshape(-1, 6)
    if JX.shape != JZ.shape:
        raise ValueError(f"J_X and J_Z must have the same shape (n, 6, 6), got {np.shape(J_X)} and {np.shape(J_Z)}")
    cov_X = np.asarray(cov_X, dtype=float)
    A_inv = inverse_information(JZ.T @ JZ)
    G = -A_inv @ JZ.T @ JX
    cov_Z = A_inv + G @ cov_X @ G.T
    cov_XZ = cov_X @ G.T
    if cross is not None:
        C_Xw = np.asarray(cross, dtype=float).reshape(6, -1)
        if C_Xw.shape[1] != JZ.shape[0]:
            raise ValueError(f"cross must be (6, n, 6) with n = {JZ.shape[0] // 6}, got {np.shape(cross)}")
        T = G @ C_Xw @ JZ @ A_inv
        cov_Z = cov_Z - T - T.T
        cov_XZ = cov_XZ - C_Xw @ JZ @ A_inv
    joint = np.block([[cov_X, cov_XZ], [cov_XZ.T, cov_Z]])
    return symmetric(cov_Z), symmetric(joint)


def hand_eye_station_cross_covariance(
    sensitivity: np.ndarray, station_covariances: np.ndarray, station_covariances_assumed: np.ndarray
) -> np.ndarray:
    """``Cov(dX, w_i)`` of a hand-eye from motions and the whitened noise of the same stations.

    ``dX = sum_i K_i e_i`` (:attr:`~.overlap.MotionUncertainty.sensitivity`) and ``w_i = S_i e_i`` with ``S_i`` the
    robot-world solve's whitening (``S_i^T S_i = inv(Cov_i)``), so ``Cov(dX, w_i) = K_i C_i S_i^T``.

    Args:
        sensitivity: (6, N, 6) K.
        station_covariances: (N, 6, 6) the station errors' covariances ``C_i``.
        station_covariances_assumed: (N, 6, 6) the covariances the robot-world solve whitened with.

    Returns:
        (6, N, 6).
    """
    K = np.asarray(sensitivity, dtype=float)
    S = variance.sqrt_information(np.asarray(station_covariances_assumed, dtype=float))
    return np.einsum("pib,ibc,idc->pid", K, np.asarray(station_covariances, dtype=float), S)


# --------------------------------------------------------------------------------------------------
# 4. Jackknife, 5. NEES.


def jackknife_covariance(
    estimate: Callable[..., Any], base_T_tcp: np.ndarray, cam_T_target: np.ndarray, **kwargs: Any
) -> np.ndarray:
    """Leave-one-station-out jackknife covariance of a pose estimator, in the tangent at the full estimate.

    With ``x`` the estimate from all n stations and ``x_(i)`` the one without station i,
    ``d_i = x.localCoordinates(x_(i))`` and ``Cov = (n-1)/n sum_i (d_i - mean d)(d_i - mean d)^T``. It
    assumes nothing about the noise (only that stations are independent and the estimator smooth); it is
    noisy for few stations (about n - 1 degrees of freedom) and, for nonlinear estimators, somewhat
    conservative. Costs n + 1 calls of ``estimate``.

    Args:
        estimate: ``estimate(base_T_tcp, cam_T_target, **kwargs)`` returning the pose (``gtsam.Pose3`` or
            (4, 4)), e.g. ``lambda B, C: gtsam_handeye.calibrate(B, C).hand_eye``.
        base_T_tcp: (n, 4, 4) robot readings [m].
        cam_T_target: (n, 4, 4) camera poses [m].
        **kwargs: passed to ``estimate``.

    Returns:
        (6, 6) covariance, tangent ``[omega; v]`` [rad^2, m^2].
    """
    B = np.asarray(base_T_tcp, dtype=float)
    C = np.asarray(cam_T_target, dtype=float)
    n = len(B)
    if len(C) != n or n < 3:
        raise ValueError(f"the jackknife needs n >= 3 stations of both kinds, got {len(B)} and {len(C)}")
    full = to_pose3(estimate(B, C, **kwargs))
    keep = np.ones(n, dtype=bool)
    d = np.zeros((n, 6))
    for i in range(n):
        keep[i] = False
        d[i] = full.localCoordinates(to_pose3(estimate(B[keep], C[keep], **kwargs)))
        keep[i] = True
    dc = d - d.mean(axis=0)
    return symmetric((n - 1) / n * dc.T @ dc)


def nees(estimate: gtsam.Pose3, truth: gtsam.Pose3, covariance: np.ndarray) -> float:
    """Normalised estimation error squared ``e^T Cov^-1 e`` with ``e = estimate.localCoordinates(truth)``.

    For a consistent estimator and covariance its mean over independent runs is the dimension, 6
    (chi-square with 6 degrees of freedom); above, the covariance is overconfident.

    Args:
        estimate: the estimated pose.
        truth: the true pose.
        covariance: (6, 6) the estimate's covariance, tangent ``[omega; v]`` [rad^2, m^2].
    """
    e = np.asarray(to_pose3(estimate).localCoordinates(to_pose3(truth)), dtype=float)
    return float(e @ np.linalg.solve(np.asarray(covariance, dtype=float), e))


__all__ = [
    "SMALL_SAMPLE",
    "hand_eye_station_cross_covariance",
    "inverse_information",
    "jackknife_covariance",
    "nees",
    "robot_world_after_hand_eye_covariance",
    "sandwich_covariance",
    "stacked_jacobians",
    "station_jacobians",
    "symmetric",
    "whiten",
]


#: Above this many stations ``calibrate()`` does not apply :func:`kenward_roger`: the correction is of order
#: (components / stations), below 0.2 % there.
KR_MAX_STATIONS = 2000
#: The relative standard deviation of a variance component in :func:`kenward_roger` is taken at most this:
#: directions of the components (in log theta) that the data determine worse count with this one. A component
#: estimated near zero (its uncertainty many times its value: the robot's components when the camera dominates,
#: or a component that the others make redundant) is at the boundary, where the symmetric second-order expansion
#: overstates its spread; leaving such directions out instead (as before) made the correction jump with the
#: estimate and left 4-6 % of the hand-eye's variance out on 18 stations (benchmarks/bench_noise.py).
KR_MAX_RELATIVE_SD = 2.0


def _components_covariance(S: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """``Cov(theta) = 2 S^-1`` (K, K), each direction of ``log theta`` at most :data:`KR_MAX_RELATIVE_SD`.

    Args:
        S: (K, K) the restricted-likelihood information of the components (times 2).
        theta: (K,) the components.
    """
    D = np.diag(theta)
    ev, E = np.linalg.eigh(symmetric(D @ S @ D))  # information of log theta (times 2)
    ev = np.maximum(ev, 2.0 / KR_MAX_RELATIVE_SD**2)
    return 2.0 * D @ (E / ev) @ E.T @ D


def kenward_roger(jacobians: np.ndarray, components: np.ndarray, variances: np.ndarray,
                  covariance: np.ndarray, blocks: Sequence[slice] = ()) -> np.ndarray:
    """The covariance of the estimated variables with the uncertainty of estimated variance components.

    ``gtsam.Marginals`` of a graph whitened with *estimated* variance components is ``Phi = (J^T W J)^-1``
    at those components; the estimator's covariance is larger, because the weights are themselves noisy
    (with few stations, a NEES about 10-20 % above its dimension). The Kackar-Harville / Kenward-Roger
    (1997) second-order correction:

        Phi_A = Phi + 2 Phi [sum_kl Cov(theta)_kl (Q_kl - P_k Phi P_l)] Phi,
        P_k  = sum_i U_i^T Q_k,i U_i,   Q_kl = sum_i U_i^T Q_k,i W_i Q_l,i U_i,   U_i = W_i J_i,

    with ``Cov(theta) = 2 S^-1`` (``S_kl = tr(P Q_k P Q_l)``, the restricted-likelihood information,
    ``P = W - W J Phi J^T W``: :func:`gtsam_handeye.weighting.reml.fisher_matrix`, as the
    re-estimation forms it), with the relative standard deviation of every direction of the components at
    most :data:`KR_MAX_RELATIVE_SD` (components estimated near zero are at the boundary).

    ``Phi_A`` is the estimator's covariance to second order, but it is itself estimated: the Wald statistic
    ``e^T Phi_A^-1 e`` of a block of ``l`` coordinates averages ``l + A_2`` (Kenward & Roger's ``E*``,
    ``A_2 = sum_kl Cov(theta)_kl tr(Phi_bb^-1 D_k,bb Phi_bb^-1 D_l,bb)``, ``D_k = Phi P_k Phi = dPhi /
    dtheta_k``), like a t statistic's square averages ``nu / (nu - 2)``. For each of ``blocks`` (e.g. the
    hand-eye's 6 columns) the rows and columns of that block are scaled by ``sqrt(1 + A_2 / l)``, so that
    Gaussian confidence regions of the block have their stated coverage and its NEES averages ``l``
    (measured on 18 stations with 7 components: 1.04-1.07; a joint covariance scaled block by block stays
    positive definite).

    Args:
        jacobians: (n, 6, p) residual Jacobians of the stations (motions), unwhitened.
        components: (K, n, 6, 6) the component matrices ``Q_k,i``
            (:func:`gtsam_handeye.weighting.variance.component_matrices`).
        variances: (K,) the estimated components theta.
        covariance: (p, p) ``Phi``, the covariance at the estimated components (it may include the
            information of other factors of the graph).
        blocks: column slices of the blocks whose small-sample Wald scale is applied (none: ``Phi_A``).

    Returns:
        (p, p) the corrected covariance.
    """
    J, Q = np.asarray(jacobians, dtype=float), np.asarray(components, dtype=float)
    theta, Phi = np.asarray(variances, dtype=float), np.asarray(covariance, dtype=float)
    W = variance.inverse_covariances(variance.covariances(Q, theta))  # (n, 6, 6)
    U = W @ J  # (n, 6, p)
    (K, n), p = Q.shape[:2], J.shape[2]
    B = Q @ U[None]  # (K, n, 6, p): Q_k,i U_i
    V = U @ Phi @ np.swapaxes(U, -1, -2)  # (n, 6, 6)
    A = U.reshape(n * 6, p).T @ B.reshape(K, n * 6, p)  # P_k = sum_i U_i^T Q_k,i U_i (K, p, p)
    # the re-estimation's S = tr(P Q_k P Q_l), P at Phi
    cov_theta = _components_covariance(reml.fisher_matrix(W, V, Q, U, Phi), theta)
    G = np.tensordot(cov_theta, B, axes=(1, 0))  # sum_l Cov_kl Q_l,i U_i (K, n, 6, p)
    # sum_kl Cov_kl Q_kl = sum_k,i B_k,i^T W_i G_k,i and sum_kl Cov_kl P_k Phi P_l = sum_k P_k Phi (sum_l Cov_kl P_l),
    # as matrix products (the sums over stations and components in one product each).
    T = np.tensordot(cov_theta, A, axes=(1, 0))  # sum_l Cov_kl P_l (K, p, p)
    M = B.reshape(K * n * 6, p).T @ (W[None] @ G).reshape(K * n * 6, p) - (A @ (Phi[None] @ T)).sum(axis=0)
    corrected = symmetric(Phi + 2.0 * Phi @ M @ Phi)
    if not blocks:
        return corrected
    scale = np.ones(p)
    D = Phi[None] @ A @ Phi[None]  # dPhi / dtheta_k (K, p, p)
    for b in blocks:
        F = np.linalg.inv(Phi[b, b]) @ D[:, b, b]  # Phi_bb^-1 D_k,bb (K, l, l)
        a2 = float(np.sum(cov_theta * (F.reshape(K, -1) @ np.swapaxes(F, 1, 2).reshape(K, -1).T)))
        scale[b] = np.sqrt(1.0 + max(a2, 0.0) / F.shape[1])
    return corrected * scale[:, None] * scale[None, :]
