"""Fit-free invariants of AX=ZB stations: what every pair of stations must agree on whatever X and Z are.

Frames: see docs/frames.md. With ``A_i X = Z B_i`` (``A_i`` the robot reading ``base_T_tcp[i]``, ``B_i`` the
sensor pose ``fixed_T_mounted[i]``), the motions ``A_i^-1 A_j`` and ``B_i^-1 B_j`` are conjugate, so they have
the same rotation angle and the same translation along their screw axis. The consensus
(:mod:`gtsam_handeye.start.consensus`) uses them to decide, before any search, whether every station is
consistent; outliers cannot hide from them by pulling a fit.
"""

from __future__ import annotations

import numpy as np

from gtsam_handeye.conventions import OUTLIER_SIGMAS

#: Numerical floor of the robust scales, in rad and in units of the lever arm (noise-free data).
SCALE_FLOOR = 1e-9
#: The lower quartile of a half-normal error (|N(0, sigma)|) in sigmas, the normal's 62.5 % point.
HALF_NORMAL_QUARTILE = 0.31863936396437515
#: Partners of each station in the screen's motion invariants at most (:func:`screen_stations`).
SCREEN_PARTNERS = 32


def median_lever_arm(A: np.ndarray, B: np.ndarray) -> float:
    """Conversion length L [m]: the median of ``(|t_A| + |t_B|) / 2`` over the items (1 m if all are 0)."""
    L = float(np.median(0.5 * (np.linalg.norm(A[:, :3, 3], axis=1) + np.linalg.norm(B[:, :3, 3], axis=1))))
    return L if L > 0.0 else 1.0


def screen_stations(base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray,
                    lever_arm: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Whether each AX=ZB station agrees with the others by the invariants of their motions, (N,) bool, and the
    invariants' robust scales (2,) ``[rad, m]``.

    No hand-eye or robot-world pose enters: the robot's motion ``A_i^-1 A_j`` and the sensor's ``B_i^-1 B_j`` are
    conjugate (``A_i X = Z B_i``), so they have the same rotation angle and the same ``sin(angle) (axis . t)``
    (the translation along the screw axis) [m]. Per station and invariant, the lower quartile and the (lower)
    median (order statistics) of the mismatch over its partners (every other station, or
    :data:`SCREEN_PARTNERS` evenly spread); the invariant's scale is ``sigma = q / HALF_NORMAL_QUARTILE``, q the
    lower median over the stations of the lower quartiles (an RMS-equivalent sigma, as the consensus's inlier scale); a
    station agrees when both medians are within ``OUTLIER_SIGMAS sigma``. A clean station's lower quartile is
    that of its motions with other clean stations while they are more than a quarter of its partners, so the
    scale holds with up to half of the stations corrupted (the search's breakdown); a station's median is
    broken as soon as half of its partners are outliers (or it is one).

    Args:
        base_T_tcp: (N, 4, 4) robot readings ``A_i`` [m], N >= 3.
        fixed_T_mounted: (N, 4, 4) sensor poses ``B_i`` [m].
        lever_arm: the stations' lever arm [m] (:func:`median_lever_arm`) if the caller has it, for the
            floor of the scale.
    """
    n = len(base_T_tcp)
    L = median_lever_arm(base_T_tcp, fixed_T_mounted) if lever_arm is None else lever_arm
    offsets = np.unique(np.linspace(1, n - 1, min(n - 1, SCREEN_PARTNERS)).astype(int))
    partners = (np.arange(n)[:, None] + offsets) % n  # (n, P)
    mismatch = [a - b for a, b in zip(_invariants(base_T_tcp, partners), _invariants(fixed_T_mounted, partners))]
    ok, sigmas = np.ones(n, dtype=bool), np.zeros(2)
    for k, (m, floor) in enumerate(zip(mismatch, (SCALE_FLOOR, SCALE_FLOOR * L))):
        ranked = np.sort(np.abs(m), axis=1)  # per station, over its partners: the quartile and the median
        low, score = ranked[:, (ranked.shape[1] - 1) // 4], ranked[:, (ranked.shape[1] - 1) // 2]
        sigmas[k] = max(float(np.sort(low)[(n - 1) // 2]) / HALF_NORMAL_QUARTILE, floor)  # the lower median
        ok &= score <= OUTLIER_SIGMAS * sigmas[k]
    return ok, sigmas


def _invariants(T: np.ndarray, partners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation angle [rad] and ``sin(angle) (axis . t)`` [m] of the motions ``T_i^-1 T_j``, (n, P) each, for the
    partners j (n, P) of each i: of every pair at once for few stations (``_pair_products``), else per partner."""
    n = len(T)
    if n - 1 <= SCREEN_PARTNERS:
        M, t = _pair_products(T)  # [a, b, i, j] and [a, i, j]
    else:
        R_t = np.swapaxes(T[:, :3, :3], 1, 2)[:, None]  # (n, 1, 3, 3)
        M = np.moveaxis(R_t @ T[partners, :3, :3], (2, 3), (0, 1))  # the motions' rotations R_i^T R_j
        t = np.moveaxis((R_t @ (T[partners, :3, 3] - T[:, None, :3, 3])[..., None])[..., 0], 2, 0)  # R_i^T (t_j - t_i)
    angle = np.arccos(np.clip(0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0), -1.0, 1.0))
    # vee(M - M^T) = 2 sin(angle) axis
    pitch = 0.5 * ((M[2, 1] - M[1, 2]) * t[0] + (M[0, 2] - M[2, 0]) * t[1] + (M[1, 0] - M[0, 1]) * t[2])
    if n - 1 <= SCREEN_PARTNERS:
        rows = np.arange(n)[:, None]
        return angle[rows, partners], pitch[rows, partners]
    return angle, pitch


def _pair_products(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R_i^T R_j`` (3, 3, n, n) and ``R_i^T (t_j - t_i)`` (3, n, n) of every pair of poses T (n, 4, 4), the pair's
    indices last: two matrix products of the stacked rotations."""
    n = len(T)
    R_t = np.ascontiguousarray(np.moveaxis(T[:, :3, :3], 0, 2)).reshape(3, 3 * n)  # [k, (a, i)] = R_i[k, a]
    M = (R_t.T @ R_t).reshape(3, n, 3, n).transpose(0, 2, 1, 3)  # [a, b, i, j] = (R_i^T R_j)[a, b]
    u = (R_t.T @ np.ascontiguousarray(T[:, :3, 3].T)).reshape(3, n, n)  # [a, i, j] = (R_i^T t_j)[a]
    return M, u - np.einsum("aii->ai", u)[:, :, None]
