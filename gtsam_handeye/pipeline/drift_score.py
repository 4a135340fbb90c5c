"""The score test of a drifting world at the AX=ZB solution: how ``formulation="auto"`` decides cheaply.

Frames: see docs/frames.md; the drift model: :mod:`gtsam_handeye.pipeline.joint`. The drift model replaces
AX=ZB's one robot-world pose Z by one per station, ``Z_i = Z Exp(u_i)``, the walk ``u_i`` a sum of steps
``w_k ~ N(0, s_k diag(q_rot I3, q_tra I3))`` (``s_k`` the step's length in frames). Linearised at the AX=ZB
solution, with the station covariances ``C_i`` fitted there (components ``theta``), the drift adds
``J_Z,i u_i`` to the residual of station i: the stations' covariance becomes
``V(q) = C + G (T (x) Q(q)) G^T`` with ``G = diag(J_Z,i)`` and ``T_ij = t_min(i, j)`` (``t_i`` the walk's
length to station i). The drift model's log-evidence less AX=ZB's is, for this linear model, the
restricted (REML) log-likelihood gain ``l(q) - l(0)`` (the poses, scale and clock offset integrated out
under a flat prior, as the Laplace evidence does).

At ``q = 0`` (AX=ZB) this module computes the REML score ``U = dl/dq`` and the expected information of
``(q, theta)``, with the station components as nuisance parameters (their score is zero at the AX=ZB
fit): the efficient information ``I = I_qq - I_qtheta I_thetatheta^-1 I_thetaq``. The local quadratic
``2 l(q) - 2 l(0) ~ 2 U^T q - q^T I q`` has its maximum over ``q >= 0`` at the one-step (Fisher scoring)
estimate; that maximum, :attr:`DriftScore.gain`, is the score statistic (measured, it over-estimates
the gain of the fitted models' evidence several times over: :data:`gtsam_handeye.pipeline.choice.SCORE_SHARE`).

Every sum over pairs of stations is one over the walk's steps (``t_min(i, j) = sum_{k <= min(i, j)} s_k``):
suffix and prefix sums, O(n) for n stations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_handeye.factors.terms import HandEyeTerm
from gtsam_handeye.geometry.poses import se3_inv, so3_log_stack
from gtsam_handeye.weighting import variance

#: The two blocks of a drift step: rotation, translation (the indices of the 6-vector).
_BLOCKS = (np.arange(3), np.arange(3, 6))


@dataclass(frozen=True)
class DriftScore:
    """The score test of a random-walk drift at the AX=ZB solution.

    Attributes:
        gain: the local approximation of ``2 x`` the log-evidence gain of the drift model, at its maximum
            over non-negative walk variances (the score statistic).
        step: the one-step estimate of the walk's variance per step, ``(q_rot [rad^2], q_tra [m^2])`` per
            axis (>= 0).
        score: ``U`` (2,), the REML score in ``(q_rot, q_tra)``.
        information: (2, 2) the efficient expected information of ``(q_rot, q_tra)``.
    """

    gain: float
    step: tuple[float, float]
    score: np.ndarray
    information: np.ndarray


def drift_score(term: HandEyeTerm, values: gtsam.Values, groups: Sequence[variance.NoiseGroup],
                theta: np.ndarray, camera_frame: str, steps: np.ndarray,
                nuisance: np.ndarray | None = None) -> DriftScore:
    """The score test of a drifting world for the AX=ZB stations of ``term`` at ``values`` (module docstring).

    Args:
        term: the stations (a station term with a robot-world key, "gaussian" metric), all of them.
        values: the AX=ZB solution.
        groups: the stations' noise groups; ``theta`` (K,) their fitted components.
        camera_frame: "mounted" (eye-in-hand) or "fixed" (eye-to-hand).
        steps: (n - 1,) the walk's length between neighbouring stations (frames).
        nuisance: (n, 6, m) the residuals' Jacobians in further unknowns that ``values`` holds at a start
            (e.g. a scale at its closed-form value), or None: projected out with the term's own unknowns
            (the restricted likelihood does not depend on where they are held, to first order).
    """
    poses = term.poses_at(values)
    r, H = term.residual(poses, True)
    assert H is not None
    Q = variance.component_matrices(term, dict(zip(term.keys, poses)), groups, camera_frame)  # (K, n, 6, 6)
    W = np.linalg.inv(variance.covariances(Q, theta))  # (n, 6, 6)
    A = np.concatenate(H if nuisance is None else [*H, nuisance], axis=2)  # (n, 6, p): every unknown of AX=ZB
    G = H[term.keys.index(term.robot_world_key)]  # type: ignore[attr-defined]
    p = A.shape[2]
    s = np.asarray(steps, dtype=float)
    t = np.concatenate(([0.0], np.cumsum(s)))  # the walk's length to each station
    WA, WG = W @ A, W @ G
    N_inv = np.linalg.inv(A.reshape(-1, p).T @ WA.reshape(-1, p))
    M = np.swapaxes(A, 1, 2) @ WG  # (n, p, 6): A_i^T W_i G_i
    D = np.swapaxes(G, 1, 2) @ WG  # (n, 6, 6): G_i^T W_i G_i
    Wr = (W @ r[:, :, None])[:, :, 0]
    y = Wr - WA @ (N_inv @ (A.reshape(-1, p).T @ Wr.reshape(-1)))  # P r
    v = (np.swapaxes(G, 1, 2) @ y[:, :, None])[:, :, 0]  # (n, 6): G_i^T (P r)_i
    R = _suffix(M)[1:]  # (n - 1, p, 6): sum_{i >= k} M_i for the steps k = 1 .. n - 1
    walk = _Walk(s, t, R, N_inv)
    score = np.array([0.5 * (walk.quadratic(v, b) - walk.trace(D, b)) for b in _BLOCKS])
    I_qt, I_tt = _nuisance_information(W, WA, WG, np.swapaxes(Q, 0, 1), walk)
    info = _walk_information(D, walk) - I_qt @ _pinv(I_tt) @ I_qt.T
    gain, step = _best_gain(score, info)
    return DriftScore(gain, step, score, info)


def _suffix(x: np.ndarray) -> np.ndarray:
    """``sum_{i >= k} x_i`` for every k (along axis 0)."""
    return np.cumsum(x[::-1], axis=0)[::-1]


@dataclass
class _Walk:
    """The walk's sums: ``s`` (n - 1,) steps, ``t`` (n,) lengths, ``R`` (n - 1, p, 6) suffix sums of
    ``M_i = A_i^T W_i G_i``, ``N_inv`` (p, p) the inverse information of the unknowns."""

    s: np.ndarray
    t: np.ndarray
    R: np.ndarray
    N_inv: np.ndarray

    def quadratic(self, v: np.ndarray, b: np.ndarray) -> float:
        """``v^T (T (x) E_b) v = sum_k s_k |S_k[b]|^2`` with ``S_k = sum_{i >= k} v_i``."""
        S = _suffix(v)[1:, b]
        return float(self.s @ np.sum(S**2, axis=1))

    def trace(self, D: np.ndarray, b: np.ndarray) -> float:
        """``tr(P G (T (x) E_b) G^T) = sum_i t_i tr(D_i E_b) - tr(N^-1 M (T (x) E_b) M^T)``."""
        return float(self.t @ np.trace(D[:, b][:, :, b], axis1=1, axis2=2) - np.sum(self.N_inv * self.product(b)))

    def product(self, b: np.ndarray) -> np.ndarray:
        """``M (T (x) E_b) M^T = sum_k s_k R_k E_b R_k^T`` (p, p)."""
        X = (self.R[:, :, b] * np.sqrt(self.s)[:, None, None]).transpose(1, 0, 2).reshape(self.R.shape[1], -1)
        return X @ X.T

    def prefix(self) -> np.ndarray:
        """``sum_{k <= i} s_k R_k`` (n, p, 6): ``(K_b M^T)_i = E_b`` times its transpose."""
        cum = np.cumsum(self.s[:, None, None] * self.R, axis=0)
        return np.concatenate((np.zeros((1, *self.R.shape[1:])), cum))


def _walk_information(D: np.ndarray, walk: _Walk) -> np.ndarray:
    """``I_cd = tr(H K_c H K_d) / 2`` (2, 2) with ``H = G^T P G = D - M^T N^-1 M``, ``K_c = T (x) E_c``."""
    n, t2 = len(D), walk.t**2
    prefix = walk.prefix()
    products = [walk.product(b) for b in _BLOCKS]
    info = np.zeros((2, 2))
    for c, bc in enumerate(_BLOCKS):
        for d, bd in enumerate(_BLOCKS):
            # tr(D K_c D K_d) = sum_ij t_min(i, j)^2 tr(D_i E_c D_j E_d), tr(D_i E_c D_j E_d) = a_i . b_j
            a = D[:, bd][:, :, bc].reshape(n, -1)  # (D_i)[d-rows, c-cols]
            b = np.swapaxes(D[:, bc][:, :, bd], 1, 2).reshape(n, -1)
            t1 = (t2[:-1] @ np.sum(a[:-1] * _suffix(b)[1:], axis=1) + t2[:-1] @ np.sum(b[:-1] * _suffix(a)[1:], axis=1)
                  + t2 @ np.sum(a * b, axis=1))
            # tr(N^-1 (K_d M^T)^T D (K_c M^T)): rows d of the one, c of the other
            p = prefix.shape[1]
            Z = (prefix[:, :, bd] @ D[:, bd][:, :, bc]).transpose(1, 0, 2).reshape(p, -1)
            t23 = 2.0 * np.sum(walk.N_inv * (Z @ prefix[:, :, bc].transpose(1, 0, 2).reshape(p, -1).T))
            t4 = np.sum((walk.N_inv @ products[c]) * (walk.N_inv @ products[d]).T)
            info[c, d] = 0.5 * (t1 - t23 + t4)
    return 0.5 * (info + info.T)


def _nuisance_information(W: np.ndarray, WA: np.ndarray, WG: np.ndarray, V: np.ndarray, walk: _Walk
                          ) -> tuple[np.ndarray, np.ndarray]:
    """``I_q,theta`` (2, K) and ``I_theta,theta`` (K, K): the expected REML information with the station
    components ``theta`` (``dC_i / dtheta_k = V_i,k``, (n, K, 6, 6))."""
    K = V.shape[1]
    VWA = V @ WA[:, None]  # (n, K, 6, p): V_k W A_i
    VWG = V @ WG[:, None]
    X0 = np.swapaxes(WG, 1, 2)[:, None] @ VWG  # (n, K, 6, 6): G_i^T W V_k W G_i
    F = np.swapaxes(WG, 1, 2)[:, None] @ VWA  # (n, K, 6, p): G_i^T W V_k W A_i
    Omega = np.einsum("nia,nkib->kab", WA, VWA)  # (K, p, p): sum_i A_i^T W V_k W A_i
    FN = _suffix(F)[1:] @ walk.N_inv  # (n - 1, K, 6, p)
    FNR = np.sum(FN * np.swapaxes(walk.R, 1, 2)[:, None], axis=3)  # (n - 1, K, 6): (F N^-1 R_k) diagonals
    I_qt = np.zeros((2, K))
    for c, b in enumerate(_BLOCKS):
        x0 = walk.t @ np.trace(X0[:, :, b][:, :, :, b], axis1=2, axis2=3)
        x1 = walk.s @ FNR[:, :, b].sum(axis=2)
        x2 = np.einsum("kab,ba->k", walk.N_inv @ Omega @ walk.N_inv, walk.product(b))
        I_qt[c] = 0.5 * (x0 - 2.0 * x1 + x2)
    B = (W[:, None] @ V).transpose(1, 0, 2, 3).reshape(K, -1)  # W V_k
    Bt = np.swapaxes(W[:, None] @ V, 2, 3).transpose(1, 0, 2, 3).reshape(K, -1)
    first = B @ Bt.T  # tr(W V_k W V_l)
    UN = (VWA @ walk.N_inv).transpose(1, 0, 2, 3).reshape(K, -1)  # V_l W A N^-1
    WU = (W[:, None] @ VWA).transpose(1, 0, 2, 3).reshape(K, -1)  # W V_k W A
    mixed = WU @ UN.T  # tr(N^-1 A^T W V_l W V_k W A)
    ON = walk.N_inv @ Omega  # (K, p, p)
    last = np.einsum("kab,lba->kl", ON, ON)
    I_tt = 0.5 * (first - 2.0 * mixed + last)
    return I_qt, 0.5 * (I_tt + I_tt.T)


def _pinv(S: np.ndarray) -> np.ndarray:
    """The pseudo-inverse of a symmetric positive semi-definite information matrix, scaled to unit diagonal
    first (its components are in rad^2, m^2, s^2): the directions the data do not determine are dropped."""
    d = np.sqrt(np.maximum(np.diag(S), 1e-300))
    return np.linalg.pinv(S / np.outer(d, d), rcond=1e-9, hermitian=True) / np.outer(d, d)


def _best_gain(score: np.ndarray, info: np.ndarray) -> tuple[float, tuple[float, float]]:
    """The maximum of ``2 U^T q - q^T I q`` over ``q >= 0`` and its q."""
    best, best_q = 0.0, np.zeros(2)
    candidates = [np.linalg.lstsq(info, score, rcond=None)[0]]
    candidates += [np.eye(2)[c] * score[c] / info[c, c] for c in range(2) if info[c, c] > 0]
    for q in candidates:
        if np.all(q >= 0):
            gain = float(2.0 * score @ q - q @ info @ q)
            if gain > best:
                best, best_q = gain, q
    return best, (float(best_q[0]), float(best_q[1]))


def walk_moments(base_T_tcp: np.ndarray, tcp_T_mounted: np.ndarray, fixed_T_mounted: np.ndarray,
                 steps: np.ndarray, lags: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Moment estimates of a drift's step and of the stations' noise, per axis: ``(step, station)`` (2,) each,
    rotation [rad] and translation [m].

    Each station closes its loop with its own robot-world pose ``Z_i = base_T_tcp[i] tcp_T_mounted
    inv(fixed_T_mounted[i])``; the difference of two of them (rotation vector and translation of
    ``inv(Z_i) Z_j``) has, per block and axis, the mean square ``L q + 2 sigma^2``: L the walk's length
    between them (frames), q its variance per step, sigma^2 a station's share (its noise in the robot-world
    frame). A least-squares line through the pairs ``(i, i + m)``, m = 1 .. ``lags``, gives q (the slope)
    and sigma^2 (half the intercept), each at least 0.
    """
    Z = base_T_tcp @ tcp_T_mounted @ se3_inv(fixed_T_mounted)
    t = np.concatenate(([0.0], np.cumsum(np.asarray(steps, dtype=float))))
    lengths, squares = [], []
    for m in range(1, min(lags, len(Z) - 1) + 1):
        E = se3_inv(Z[:-m]) @ Z[m:]
        squares.append(np.stack([np.mean(so3_log_stack(E[:, :3, :3]) ** 2, axis=1),
                                 np.mean(E[:, :3, 3] ** 2, axis=1)], axis=1))
        lengths.append(t[m:] - t[:-m])
    L, y = np.concatenate(lengths), np.concatenate(squares)
    (slope, intercept), *_ = np.linalg.lstsq(np.stack([L, np.ones_like(L)], axis=1), y, rcond=None)
    return np.sqrt(np.maximum(slope, 0.0)), np.sqrt(np.maximum(intercept, 0.0) / 2.0)
