"""Closed-form (linear) initial estimates for hand-eye and robot-world calibration.

Frames and letters: see docs/frames.md. A is the robot side, B the sensor side, X the hand-eye
``tcp_T_mounted``, Z the robot-world ``base_T_fixed`` (eye-in-hand: mounted = cam, fixed = target):

AX = XB, from motions between pairs of stations (i, j); :data:`AXXB_METHODS`::

    A_k = tcp_i_T_tcp_j = inv(base_T_tcp[i]) @ base_T_tcp[j]                  (robot motion)
    B_k = mounted_i_T_mounted_j (eye-in-hand cam_T_target[i] @ inv(cam_T_target[j]))   (sensor motion)
    f(tcp_motions, mounted_motions) -> tcp_T_mounted

AX = ZB, from the stations themselves; :data:`AXZB_METHODS`::

    A_i = base_T_tcp[i],  B_i = fixed_T_mounted[i] (eye-in-hand target_T_cam[i])
    f(base_T_tcp, fixed_T_mounted) -> (tcp_T_mounted, base_T_fixed)

All functions use numpy only, never modify their inputs, and return new arrays whose rotation
blocks are orthonormal with determinant +1. They raise ``ValueError`` when there is too little
data or when the rotations do not determine the solution (e.g. all about one axis).
Quaternions are ``[x, y, z, w]`` as in :mod:`gtsam_handeye.geometry.poses`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from gtsam_handeye.geometry.poses import (
    nearest_rotation,
    quat_xyzw_to_matrix,
    quaternions_xyzw,
    se3,
    skew,
    so3_log,
)

#: A singular value below this fraction of the largest one counts as zero (rank deficiency).
RANK_RTOL = 1e-6

_DEGENERATE_HINT = "rotations are all about one axis; add stations that rotate about a different axis"


# ----------------------------------------------------------------------------------------------
# Shared helpers
# ----------------------------------------------------------------------------------------------


def _check_inputs(
    A: np.ndarray, B: np.ndarray, names: tuple[str, str], min_count: int, what: str
) -> tuple[np.ndarray, np.ndarray]:
    """Both stacks as float (N, 4, 4) arrays (read only here, so no copy), with N >= min_count."""
    stacks = []
    for T, name in zip((A, B), names):
        T = np.asarray(T, dtype=float)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"{name} must have shape (N, 4, 4), got {T.shape}")
        stacks.append(T)
    A, B = stacks
    if len(A) != len(B):
        raise ValueError(f"{names[0]} and {names[1]} must have the same length, got {len(A)} and {len(B)}")
    if len(A) < min_count:
        raise ValueError(f"need at least {min_count} {what}, got {len(A)}")
    return A, B


def _require_rank(s: np.ndarray, rank: int, step: str) -> None:
    """Raise ``ValueError`` unless ``s[rank - 1]`` of the descending singular values ``s`` is non-negligible."""
    ratio = s[rank - 1] / s[0] if s[0] > 0 else 0.0
    if ratio <= RANK_RTOL:
        raise ValueError(f"{step} is degenerate (singular value ratio {ratio:.1e}): {_DEGENERATE_HINT}")


def _null_space(K: np.ndarray, nullity: int, step: str, fast: bool = False) -> np.ndarray:
    """Orthonormal basis (n, nullity) of the least-squares null space of ``K`` (m, n), m >= n.

    Raises if the null space is larger than ``nullity`` (the solution is not determined). ``fast``: from the
    eigenvectors of ``K^T K`` (one product and an (n, n) eigen-decomposition instead of the SVD of the tall K;
    the same space to rounding while K's nonzero singular values are well apart from the null space's).
    """
    if fast:
        lam, V = np.linalg.eigh(K.T @ K)  # ascending: the null space first
        _require_rank(np.sqrt(np.maximum(lam[::-1], 0.0)), K.shape[1] - nullity, step)
        return V[:, :nullity]
    _, s, Vt = np.linalg.svd(K, full_matrices=False)
    _require_rank(s, K.shape[1] - nullity, step)
    return Vt[K.shape[1] - nullity :].T


def _lstsq(C: np.ndarray, d: np.ndarray, step: str) -> np.ndarray:
    """Least-squares solution of ``C x = d`` for a tall ``C`` (m, n), which must have full column rank."""
    U, s, Vt = np.linalg.svd(C, full_matrices=False)
    _require_rank(s, C.shape[1], step)
    return Vt.T @ ((U.T @ d) / s)


def _quaternions(T: np.ndarray) -> np.ndarray:
    """Unit quaternions (N, 4), ``[x, y, z, w]`` with ``w >= 0``, of the rotations of a stack (N, 4, 4)."""
    return quaternions_xyzw(T[:, :3, :3])


def _relative_signs(q_a: np.ndarray, q_b: np.ndarray, fast: bool = False) -> np.ndarray:
    """Signs s (N,) of quaternions (N, 4) related by ``q_a[i] = s_i * f(q_b[i])``, up to one global sign.

    ``f`` is any map preserving 4D dot products (e.g. ``q -> q_X q q_X^*``, or ``q -> q_Z q q_X^*``),
    so ``s_i s_j = sign((q_ai . q_aj)(q_bi . q_bj))``. That matrix, weighted by ``(q_bi . q_bj)^2``,
    is ``D C D`` with ``D = diag(s)`` and ``C >= 0``; the signs are those of its leading eigenvector
    (Perron-Frobenius). Each sign is fixed by all other stations together, so it stays reliable
    where the ``w >= 0`` convention is ambiguous (rotations near 180 deg, ``w ~ 0``). ``fast``: that vector's
    signs as those of ``K v`` with v the leading eigenvector of ``K^T K`` (16, 16), not from K's SVD.
    """
    # (q_a q_a^T) o (q_b q_b^T) = K K^T with K the row-wise Kronecker product (N, 16): its leading
    # eigenvector is K's leading left singular vector, O(N) instead of an O(N^3) eigen-decomposition.
    K = (q_a[:, :, None] * q_b[:, None, :]).reshape(len(q_a), 16)
    leading = K @ np.linalg.eigh(K.T @ K)[1][:, -1] if fast else np.linalg.svd(K, full_matrices=False)[0][:, 0]
    return np.where(leading < 0, -1.0, 1.0)


def _motion_quaternions(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation quaternions (M, 4) of paired motions, signed so that ``q_A = q_X q_B q_X^*`` holds.

    Conjugation keeps the scalar part, so the global sign makes ``w_A w_B`` agree on the whole;
    the relative signs come from :func:`_relative_signs` rather than from ``w`` alone.
    """
    q_a, q_b = _quaternions(A), _quaternions(B)
    s = _relative_signs(q_a, q_b)
    if np.sum(s * q_a[:, 3] * q_b[:, 3]) < 0:
        s = -s
    return q_a, s[:, None] * q_b


def _quat_left(q: np.ndarray) -> np.ndarray:
    """(4, 4) matrix ``L(q)`` with ``q * p = L(q) @ p`` (Hamilton product, ``[x, y, z, w]``)."""
    L = np.empty((4, 4))
    L[:3, :3] = q[3] * np.eye(3) + skew(q[:3])
    L[:3, 3] = q[:3]
    L[3, :3] = -q[:3]
    L[3, 3] = q[3]
    return L


def _quat_right(q: np.ndarray) -> np.ndarray:
    """(4, 4) matrix ``R(q)`` with ``p * q = R(q) @ p`` (Hamilton product, ``[x, y, z, w]``)."""
    R = _quat_left(q)
    R[:3, :3] -= 2.0 * skew(q[:3])
    return R


def _quat_left_stack(q: np.ndarray) -> np.ndarray:
    """``L(q)`` (N, 4, 4) of quaternions (N, 4), as :func:`_quat_left`."""
    x, y, z, w = q.T
    return np.stack((w, -z, y, x, z, w, -x, y, -y, x, w, z, -x, -y, -z, w), axis=1).reshape(len(q), 4, 4)


def _quat_right_stack(q: np.ndarray) -> np.ndarray:
    """``R(q)`` (N, 4, 4) of quaternions (N, 4), as :func:`_quat_right`."""
    x, y, z, w = q.T
    return np.stack((w, z, -y, x, -z, w, x, y, y, -x, w, z, -x, -y, -z, w), axis=1).reshape(len(q), 4, 4)


def _hand_rotation_rows(A: np.ndarray) -> np.ndarray:
    """Stacked ``R_A - I`` (3M, 3): full rank 3 iff the motions' rotation axes are not all parallel."""
    return (A[:, :3, :3] - np.eye(3)).reshape(-1, 3)


def _axxb_translation(A: np.ndarray, B: np.ndarray, R_X: np.ndarray, step: str) -> np.ndarray:
    """tcp_t_cam (3,) [m] from the stacked ``(R_A - I) t_X = R_X t_B - t_A`` by least squares."""
    d = (B[:, :3, 3] @ R_X.T - A[:, :3, 3]).reshape(-1)
    return _lstsq(_hand_rotation_rows(A), d, step)


def _axzb_translations(
    A: np.ndarray, B: np.ndarray, R_X: np.ndarray, R_Z: np.ndarray, step: str, fast: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(t_X, t_Z), each (3,) [m], from the stacked ``R_A t_X - t_Z = R_Z t_B - t_A`` by least squares.

    ``fast``: by the normal equations, summed without the stacked (3N, 6) system (:func:`_axzb_normal`).
    """
    if fast:
        return _axzb_normal(A[:, :3, :3], B[:, :3, 3] @ R_Z.T - A[:, :3, 3], step)
    minus_eye = np.broadcast_to(-np.eye(3), A[:, :3, :3].shape)
    C = np.concatenate([A[:, :3, :3], minus_eye], axis=2).reshape(-1, 6)
    d = (B[:, :3, 3] @ R_Z.T - A[:, :3, 3]).reshape(-1)
    t = _lstsq(C, d, step)
    return t[:3], t[3:]


def _axzb_normal(R_A: np.ndarray, d: np.ndarray, step: str) -> tuple[np.ndarray, np.ndarray]:
    """The least squares of ``R_A[i] t_X - t_Z = d[i]`` (R_A (N, 3, 3), d (N, 3)) by the normal equations.

    ``N = [[sum R_A^T R_A, -sum R_A^T], [-sum R_A, N I]]``, ``C^T d = [sum R_A^T d; -sum d]``, solved with one
    step of iterative refinement; the rank test on ``sqrt`` of N's eigenvalues (C's singular values).
    """
    n = len(R_A)
    flat = R_A.reshape(n, 9)
    N = np.empty((6, 6))
    N[:3, :3] = np.einsum("jijk->ik", (flat.T @ flat).reshape(3, 3, 3, 3))  # sum_n R_A^T R_A
    N[3:, :3] = -flat.sum(axis=0).reshape(3, 3)  # -sum R_A
    N[:3, 3:] = N[3:, :3].T
    N[3:, 3:] = n * np.eye(3)
    _require_rank(np.sqrt(np.maximum(np.linalg.eigvalsh(N)[::-1], 0.0)), 6, step)

    def normal_rhs(res: np.ndarray) -> np.ndarray:  # C^T res for per-station residuals res (N, 3)
        return np.concatenate((np.einsum("nji,nj->i", R_A, res), -res.sum(axis=0)))

    t = np.linalg.solve(N, normal_rhs(d))
    t += np.linalg.solve(N, normal_rhs(d - (np.einsum("nij,j->ni", R_A, t[:3]) - t[3:])))
    return t[:3], t[3:]


# ----------------------------------------------------------------------------------------------
# AX = XB
# ----------------------------------------------------------------------------------------------


def tsai_lenz(tcp_motions: np.ndarray, mounted_motions: np.ndarray) -> np.ndarray:
    """Hand-eye transformation from motions, AX = XB, by Tsai & Lenz (1989).

    The rotation comes from the modified Rodrigues parameters ``P = 2 sin(theta/2) n`` of each
    motion: ``[P_A + P_B]x P' = P_B - P_A`` is solved for ``P' = tan(phi_X/2) n_X`` by least squares;
    then the translation from ``(R_A - I) t_X = R_X t_B - t_A``. The signs of ``P_B`` are made
    consistent with ``P_A`` (needed for motions near 180 deg, where ``w ~ 0``). Ill-conditioned
    when the hand-eye rotation angle approaches 180 deg (``tan(phi_X/2)`` diverges).

    Reference: R. Y. Tsai, R. K. Lenz, "A new technique for fully autonomous and efficient 3D
    robotics hand/eye calibration", IEEE Trans. Robotics and Automation 5(3):345-358, 1989.

    Args:
        tcp_motions: (M, 4, 4) hand motions ``A_k = tcp_i_T_tcp_j`` [m], M >= 2.
        mounted_motions: (M, 4, 4) sensor motions ``B_k = mounted_i_T_mounted_j`` (eye-in-hand
            ``cam_i_T_cam_j``) [m], paired with ``tcp_motions``.

    Returns:
        (4, 4) ``tcp_T_mounted`` [m] (eye-in-hand ``tcp_T_cam``).

    Raises:
        ValueError: bad shapes, M < 2, or the motions' rotation axes are all parallel.
    """
    A, B = _check_inputs(tcp_motions, mounted_motions, ("tcp_motions", "mounted_motions"), 2, "motions")
    q_a, q_b = _motion_quaternions(A, B)
    p_a, p_b = 2.0 * q_a[:, :3], 2.0 * q_b[:, :3]  # 2 sin(theta/2) n, with consistent signs
    C = np.vstack([skew(v) for v in p_a + p_b])
    p_x = _lstsq(C, (p_b - p_a).reshape(-1), "tsai_lenz: rotation system")
    # p_x = tan(phi/2) n = q_vec / q_w, so [p_x, 1] is the (unnormalised) quaternion of R_X.
    R_X = nearest_rotation(quat_xyzw_to_matrix(np.append(p_x, 1.0)))
    return se3(R_X, _axxb_translation(A, B, R_X, "tsai_lenz: translation system"))


def park_martin(tcp_motions: np.ndarray, mounted_motions: np.ndarray) -> np.ndarray:
    """Hand-eye transformation from motions, AX = XB, by Park & Martin (1994).

    With rotation vectors ``alpha_k = log(R_A_k)``, ``beta_k = log(R_B_k)`` (``alpha_k = R_X beta_k``)
    and ``M = sum_k beta_k alpha_k^T``, the rotation is ``R_X = (M^T M)^(-1/2) M^T``, computed as the
    orthogonal polar factor of ``M^T`` by SVD (identical when M has full rank, and still defined
    with a det +1 fix for two motions); then the translation from ``(R_A - I) t_X = R_X t_B - t_A``.
    A motion near 180 deg whose ``alpha`` and ``beta`` come out with opposite signs only adds a
    symmetric term to ``M^T = R_X sum_k (+-beta_k beta_k^T)``, which leaves the polar factor intact.

    Reference: F. C. Park, B. J. Martin, "Robot sensor calibration: solving AX = XB on the
    Euclidean group", IEEE Trans. Robotics and Automation 10(5):717-721, 1994.

    Args:
        tcp_motions: (M, 4, 4) hand motions ``A_k = tcp_i_T_tcp_j`` [m], M >= 2.
        mounted_motions: (M, 4, 4) sensor motions ``B_k = mounted_i_T_mounted_j`` (eye-in-hand
            ``cam_i_T_cam_j``) [m], paired with ``tcp_motions``.

    Returns:
        (4, 4) ``tcp_T_mounted`` [m] (eye-in-hand ``tcp_T_cam``).

    Raises:
        ValueError: bad shapes, M < 2, or the motions' rotation axes are all parallel.
    """
    A, B = _check_inputs(tcp_motions, mounted_motions, ("tcp_motions", "mounted_motions"), 2, "motions")
    alpha = np.array([so3_log(R) for R in A[:, :3, :3]])
    beta = np.array([so3_log(R) for R in B[:, :3, :3]])
    M = beta.T @ alpha  # sum_k beta_k alpha_k^T
    _require_rank(np.linalg.svd(M, compute_uv=False), 2, "park_martin: rotation system")
    R_X = nearest_rotation(M.T)
    return se3(R_X, _axxb_translation(A, B, R_X, "park_martin: translation system"))


def daniilidis(tcp_motions: np.ndarray, mounted_motions: np.ndarray) -> np.ndarray:
    """Hand-eye transformation from motions, AX = XB, by Daniilidis (1999) dual quaternions.

    Each motion gives 6 linear equations in the 8 dual-quaternion coefficients of X; the stacked
    (6M, 8) system has a 2D (least-squares) null space, found by SVD, and the combination
    ``lambda_1 v_7 + lambda_2 v_8`` satisfying ``|q|^2 = 1`` and ``q . q' = 0`` is taken.
    The equations need ``q_A = q_X q_B q_X^*`` with matching signs (equal real scalar parts): the
    B quaternions are signed accordingly, robustly also for motions near 180 deg.

    Reference: K. Daniilidis, "Hand-eye calibration using dual quaternions", International
    Journal of Robotics Research 18(3):286-298, 1999.

    Args:
        tcp_motions: (M, 4, 4) hand motions ``A_k = tcp_i_T_tcp_j`` [m], M >= 2.
        mounted_motions: (M, 4, 4) sensor motions ``B_k = mounted_i_T_mounted_j`` (eye-in-hand
            ``cam_i_T_cam_j``) [m], paired with ``tcp_motions``.

    Returns:
        (4, 4) ``tcp_T_mounted`` [m] (eye-in-hand ``tcp_T_cam``).

    Raises:
        ValueError: bad shapes, M < 2, or the motions' rotation axes are all parallel.
    """
    A, B = _check_inputs(tcp_motions, mounted_motions, ("tcp_motions", "mounted_motions"), 2, "motions")
    # The 8-column system can look well-posed when only noise separates the axes; check A directly.
    _require_rank(np.linalg.svd(_hand_rotation_rows(A), compute_uv=False), 3, "daniilidis: hand rotation system")
    blocks = []
    for T_a, T_b, a, b in zip(A, B, *_motion_quaternions(A, B)):
        # Dual parts q' = t q / 2, then the vector parts of q_A q = q q_B and of its dual part,
        # in the unknowns [q_vec, q_w, q'_vec, q'_w].
        a_d = 0.5 * _quat_left(np.append(T_a[:3, 3], 0.0)) @ a
        b_d = 0.5 * _quat_left(np.append(T_b[:3, 3], 0.0)) @ b
        real = np.hstack([skew(a[:3] + b[:3]), (a[:3] - b[:3])[:, None]])
        dual = np.hstack([skew(a_d[:3] + b_d[:3]), (a_d[:3] - b_d[:3])[:, None]])
        blocks.append(np.block([[real, np.zeros((3, 4))], [dual, real]]))
    V = _null_space(np.vstack(blocks), 2, "daniilidis: dual-quaternion system")
    u, v = V[:4], V[4:]  # real and dual parts of the two null vectors, (4, 2) each
    # q . q' = lam^T Q lam = 0: with eigenvalues e0 <= 0 <= e1 of Q, lam = sqrt(e1) p0 +- sqrt(-e0) p1.
    e, P = np.linalg.eigh(0.5 * (u.T @ v + v.T @ u))
    root0, root1 = np.sqrt(max(e[1], 0.0)) * P[:, 0], np.sqrt(max(-e[0], 0.0)) * P[:, 1]
    lam = max((root0 + root1, root0 - root1), key=lambda x: float(np.sum((u @ x) ** 2)))
    lam = lam / np.linalg.norm(u @ lam)  # |q| = 1
    q, q_d = u @ lam, v @ lam
    t = 2.0 * (_quat_right(q * np.array([-1.0, -1.0, -1.0, 1.0])) @ q_d)[:3]  # t = 2 q' q^*
    return se3(nearest_rotation(quat_xyzw_to_matrix(q)), t)


# ----------------------------------------------------------------------------------------------
# AX = ZB
# ----------------------------------------------------------------------------------------------


def shah(base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray, fast: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Hand-eye and robot-world transformations, AX = ZB, by Shah (2013) Kronecker product.

    ``R_A R_X = R_Z R_B`` is linear in ``[vec(R_X); vec(R_Z)]``:
    ``[I (x) R_A, -(R_B^T (x) I)] [vec(R_X); vec(R_Z)] = 0`` (column-major vec). The stacked (9N, 18)
    system's null vector (SVD) is signed so that the determinants are positive and each 3x3 block is
    projected onto SO(3); then both translations come from one linear least-squares problem
    ``R_A t_X - t_Z = R_Z t_B - t_A``.

    Reference: M. Shah, "Solving the robot-world/hand-eye calibration problem using the Kronecker
    product", ASME Journal of Mechanisms and Robotics 5(3):031007, 2013.

    Args:
        base_T_tcp: (N, 4, 4) robot readings ``A_i`` [m], N >= 3.
        fixed_T_mounted: (N, 4, 4) sensor poses ``B_i`` (eye-in-hand ``target_T_cam``) [m], paired with ``base_T_tcp``.
        fast: the same estimate to rounding, about 6x faster on 10,000 stations: the sums of products as
            matrix products, the translations by the normal equations (default False: the published
            computation, to the bit, as the paper's estimator reproduces it).

    Returns:
        ``(tcp_T_cam, base_T_target)``, each (4, 4) [m].

    Raises:
        ValueError: bad shapes, N < 3, or the relative rotations are all about one axis.
    """
    A, B = _check_inputs(base_T_tcp, fixed_T_mounted, ("base_T_tcp", "fixed_T_mounted"), 3, "stations")
    # The null vector of the stacked (9N, 18) K is the eigenvector of the smallest eigenvalue of
    # G = sum_i K_i^T K_i (18, 18), summed in closed form: O(N) and one small eigen-decomposition.
    lam, vectors = np.linalg.eigh(_shah_gram(A[:, :3, :3], B[:, :3, :3], fast))
    if lam[-1] <= 0 or max(lam[1], 0.0) / lam[-1] <= RANK_RTOL**2:
        raise ValueError(f"shah: Kronecker rotation system is rank deficient: {_DEGENERATE_HINT}")
    v = vectors[:, 0]
    V_x, V_z = v[:9].reshape(3, 3, order="F"), v[9:].reshape(3, 3, order="F")
    sign = 1.0 if np.linalg.det(V_x) + np.linalg.det(V_z) >= 0 else -1.0
    R_X, R_Z = nearest_rotation(sign * V_x), nearest_rotation(sign * V_z)
    t_X, t_Z = _axzb_translations(A, B, R_X, R_Z, "shah: translation system", fast)
    return se3(R_X, t_X), se3(R_Z, t_Z)


def _shah_gram(R_A: np.ndarray, R_B: np.ndarray, fast: bool) -> np.ndarray:
    """Shah's ``G = sum_i K_i^T K_i`` (18, 18) of rotations R_A, R_B (N, 3, 3); ``fast``: from two (9, 9) products of
    the rotations' entries (N, 9) instead of three einsum sums over the stations (equal to rounding)."""
    G = np.empty((18, 18))
    if fast:
        n = len(R_A)
        a, b = R_A.reshape(n, 9), R_B.reshape(n, 9)
        AA = (a.T @ a).reshape(3, 3, 3, 3)  # [j, i, l, k] = sum_n R_A[n, j, i] R_A[n, l, k]
        BB = (b.T @ b).reshape(3, 3, 3, 3)
        G[:9, :9] = np.kron(np.eye(3), np.einsum("jijk->ik", AA))  # sum R_A^T R_A
        G[9:, 9:] = np.kron(np.einsum("ijkj->ik", BB), np.eye(3))  # sum R_B R_B^T
        G[:9, 9:] = -(b.T @ a).reshape(3, 3, 3, 3).transpose(1, 3, 0, 2).reshape(9, 9)  # [c, a, d, b] -> [a, b, c, d]
    else:
        G[:9, :9] = np.kron(np.eye(3), np.einsum("nji,njk->ik", R_A, R_A))
        G[9:, 9:] = np.kron(np.einsum("nij,nkj->ik", R_B, R_B), np.eye(3))
        G[:9, 9:] = -np.einsum("nca,ndb->abcd", R_B, R_A).reshape(9, 9)  # -(R_B^T (x) R_A^T) summed
    G[9:, :9] = G[:9, 9:].T
    return G


def linear_axzb(base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray,
                fast: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Hand-eye and robot-world transformations, AX = ZB, linear quaternion method ("LI").

    ``q_A q_X = s_i q_Z q_B`` per station is linear in ``[q_X; q_Z]``:
    ``[L(q_A), -s_i R(q_B)] [q_X; q_Z] = 0``; the stacked (4N, 8) system's null vector (SVD, i.e.
    the eigenvector of Dornaika & Horaud's closed form with the unit-norm constraint relaxed) gives
    both rotations; then both translations come from ``R_A t_X - t_Z = R_Z t_B - t_A``.
    The per-station quaternion signs ``s_i`` satisfy ``s_i s_j = sign((q_Ai . q_Aj)(q_Bi . q_Bj))``
    (the scalar part of a relative rotation is invariant under conjugation); they are read off the
    leading eigenvector of that (N, N) matrix, which is robust to relative rotations near 180 deg.

    References: F. Dornaika, R. Horaud, "Simultaneous robot-world and hand-eye calibration", IEEE
    Trans. Robotics and Automation 14(4):617-622, 1998; H. Zhuang, Z. S. Roth, R. Sudhakar,
    "Simultaneous robot/world and tool/flange calibration by solving homogeneous transformation
    equations of the form AX = YB", IEEE Trans. Robotics and Automation 10(4):549-554, 1994;
    method "LI" of K. H. Strobl, G. Hirzinger, "Optimal hand-eye calibration", IROS 2006.

    Args:
        base_T_tcp: (N, 4, 4) robot readings ``A_i`` [m], N >= 3.
        fixed_T_mounted: (N, 4, 4) sensor poses ``B_i`` (eye-in-hand ``target_T_cam``) [m], paired with ``base_T_tcp``.
        fast: the same estimate to rounding, about 3x faster on 10,000 stations: the signs' vector, the
            null vector and the translations from normal equations (default False: to the bit as published).

    Returns:
        ``(tcp_T_cam, base_T_target)``, each (4, 4) [m].

    Raises:
        ValueError: bad shapes, N < 3, or the relative rotations are all about one axis.
    """
    A, B = _check_inputs(base_T_tcp, fixed_T_mounted, ("base_T_tcp", "fixed_T_mounted"), 3, "stations")
    q_a, q_b = _quaternions(A), _quaternions(B)
    signs = _relative_signs(q_a, q_b, fast)  # q_A = s q_Z q_B q_X^*; the global sign is absorbed by q_Z
    K = np.concatenate([_quat_left_stack(q_a), -signs[:, None, None] * _quat_right_stack(q_b)], axis=2).reshape(-1, 8)
    v = _null_space(K, 1, "linear_axzb: quaternion rotation system", fast)[:, 0]
    R_X, R_Z = nearest_rotation(quat_xyzw_to_matrix(v[:4])), nearest_rotation(quat_xyzw_to_matrix(v[4:]))
    t_X, t_Z = _axzb_translations(A, B, R_X, R_Z, "linear_axzb: translation system", fast)
    return se3(R_X, t_X), se3(R_Z, t_Z)


def robot_world_from_stations(
    tcp_T_mounted: np.ndarray, base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray
) -> np.ndarray:
    """The robot-world pose ``base_T_fixed`` (4, 4) implied by a hand-eye pose and every station.

    Each station gives ``base_T_tcp[i] @ tcp_T_mounted @ inv(fixed_T_mounted[i])``; the result is their
    chordal mean (rotations: SVD projection of the sum; translations: the mean).

    Args:
        tcp_T_mounted: the hand-eye pose (4, 4) [m].
        base_T_tcp: robot readings (N, 4, 4) [m].
        fixed_T_mounted: the mounted sensor frame in the fixed one per station (N, 4, 4) [m].
    """
    per_station = base_T_tcp @ tcp_T_mounted @ np.linalg.inv(fixed_T_mounted)
    U, _, Vt = np.linalg.svd(per_station[:, :3, :3].sum(axis=0))
    Z = np.eye(4)
    Z[:3, :3] = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    Z[:3, 3] = per_station[:, :3, 3].mean(axis=0)
    return Z


AxxbMethod = Callable[[np.ndarray, np.ndarray], np.ndarray]
class AxzbMethod(Protocol):
    """An AX = ZB closed form: ``f(base_T_tcp, fixed_T_mounted, fast=False) -> (tcp_T_mounted, base_T_fixed)``."""

    def __call__(self, base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray,
                 fast: bool = False) -> tuple[np.ndarray, np.ndarray]: ...


#: AX = XB initialisers by name: ``f(tcp_motions, mounted_motions) -> tcp_T_mounted``.
AXXB_METHODS: dict[str, AxxbMethod] = {
    "tsai_lenz": tsai_lenz,
    "park_martin": park_martin,
    "daniilidis": daniilidis,
}

#: AX = ZB initialisers by name: ``f(base_T_tcp, fixed_T_mounted, fast=False) -> (tcp_T_mounted, base_T_fixed)``
#: (``fast``: the same estimate to rounding by matrix products and normal equations).
AXZB_METHODS: dict[str, AxzbMethod] = {"shah": shah, "linear_axzb": linear_axzb}
