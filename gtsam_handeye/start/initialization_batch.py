"""Closed forms on many small sets at once: the sample consensus's minimal sets (:mod:`gtsam_handeye.start.consensus`).

:func:`shah_batch` is :func:`gtsam_handeye.start.initialization.shah` on T sets of k stations, equal to
rounding, with the sets it cannot take safely (rank test near, ill-conditioned translations) left to
``shah`` itself; :func:`lstsq_stack` solves T small least-squares problems by their normal equations.
Frames and letters: see docs/frames.md and :mod:`gtsam_handeye.start.initialization`.
"""

from __future__ import annotations

import numpy as np

from gtsam_handeye.start import initialization


def lstsq_stack(C: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x (T, n) of T least-squares ``C x = d`` (C (T, m, n), d (T, m)), and where ``tr(N) tr(N^-1) < 1e8`` (N = C^T C).

    Normal equations with one step of iterative refinement (accurate while cond(N) is far below 1 / eps).
    """
    C_t = C.transpose(0, 2, 1)
    N = C_t @ C
    scale = np.einsum("tii->t", N)
    N_inv = np.linalg.inv(N + (1e-14 * scale + 1e-300)[:, None, None] * np.eye(N.shape[1]))  # never singular
    x = N_inv @ (C_t @ d[..., None])
    x += N_inv @ (C_t @ (d[..., None] - C @ x))
    return x[..., 0], (scale > 0) & (scale * np.einsum("tii->t", N_inv) < 1e8)


def shah_batch(base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~gtsam_handeye.start.initialization.shah` on T sets of k stations at once (e.g. a sample
    consensus's minimal sets), to rounding.

    With rotations, Shah's system is ``k I + [[0, C], [C^T, 0]]``, ``C = -sum R_B^T (x) R_A^T`` (9, 9): its null
    vector is ``(u, -v)``, ``(u, v)`` C's leading singular vectors (a (9, 9) eigen-decomposition, not (18, 18)).
    Sets with ``sum R^T R`` off ``k I`` by 1e-14 k, the two smallest eigenvalues closer than 1e-5 k (shah's
    null vector ill-posed or rank test near) or ill-conditioned translations are left to
    :func:`~gtsam_handeye.start.initialization.shah` itself.

    Args:
        base_T_tcp: (T, k, 4, 4) robot readings ``A`` [m], k >= 3.
        fixed_T_mounted: (T, k, 4, 4) sensor poses ``B`` [m], paired with ``base_T_tcp``.

    Returns:
        ``(tcp_T_mounted, base_T_fixed, ok)``: (T, 4, 4) each [m] and (T,) bool, False (identity) where shah raises.
    """
    A, B = np.asarray(base_T_tcp, dtype=float), np.asarray(fixed_T_mounted, dtype=float)
    (n_sets, k), R_A, R_B = A.shape[:2], A[..., :3, :3], B[..., :3, :3]
    rows_A, cols_B = R_A.reshape(n_sets, 3 * k, 3), R_B.transpose(0, 2, 1, 3).reshape(n_sets, 3, 3 * k)
    grams = np.stack((rows_A.transpose(0, 2, 1) @ rows_A, cols_B @ cols_B.transpose(0, 2, 1)), 1)  # k I for rotations
    # C[(a, b), (c, d)] = -sum_n R_B[n, c, a] R_A[n, d, b], from a product over n indexed [(a, c), (b, d)].
    C = -(R_B.transpose(0, 3, 2, 1).reshape(n_sets, 9, k) @ R_A.transpose(0, 1, 3, 2).reshape(n_sets, k, 9))
    C = C.reshape(n_sets, 3, 3, 3, 3).transpose(0, 1, 3, 2, 4).reshape(n_sets, 9, 9)
    lam, vectors = np.linalg.eigh(C.transpose(0, 2, 1) @ C)  # sigma_j^2; G's eigenvalues are k -+ sigma_j
    u = np.einsum("tij,tj->ti", C, vectors[:, :, -1])
    V = np.stack((u / np.linalg.norm(u, axis=1, keepdims=True), -vectors[:, :, -1]), 1).reshape(n_sets, 2, 3, 3)
    V = V.transpose(0, 1, 3, 2) * np.where(np.linalg.det(V).sum(axis=1) >= 0, 1.0, -1.0)[:, None, None, None]
    U, _, Vt = np.linalg.svd(V)  # the nearest rotations, as nearest_rotation (vec is column-major: V transposed)
    U[..., :, 2] *= np.sign(np.linalg.det(U @ Vt))[..., None]
    R = U @ Vt
    C_t = np.concatenate([R_A, np.broadcast_to(-np.eye(3), R_A.shape)], axis=3).reshape(n_sets, 3 * k, 6)
    t, well = lstsq_stack(C_t, (B[..., :3, 3] @ R[:, 1].transpose(0, 2, 1) - A[..., :3, 3]).reshape(n_sets, 3 * k))
    XZ, ok = np.tile(np.eye(4), (n_sets, 2, 1, 1)), np.ones(n_sets, dtype=bool)
    XZ[..., :3, :3], XZ[..., :3, 3] = R, t.reshape(n_sets, 2, 3)
    gap = np.sqrt(lam[:, -1]) - np.sqrt(np.abs(lam[:, -2]))  # of G's two smallest eigenvalues; sigma_1 <= k
    fast = well & (np.abs(grams - k * np.eye(3)).max((1, 2, 3)) <= 1e-14 * k) & (gap > 1e-5 * k)
    for i in np.flatnonzero(~fast):
        try:
            XZ[i] = initialization.shah(A[i], B[i])
        except ValueError:
            XZ[i], ok[i] = np.eye(4), False
    return XZ[:, 0], XZ[:, 1], ok
