"""Small SE(3) / SO(3) helpers on plain numpy arrays, and conversion to and from ``gtsam.Pose3``.

Frames: see docs/frames.md (``a_T_b`` is the pose of frame b in frame a, a (4, 4) matrix or
``gtsam.Pose3``; tangent vectors ``[omega (rad); v (m)]``, rotation first, right perturbation).

Everything here is pure numpy (no gtsam state), so it can be used in worker processes and tests.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gtsam
import numpy as np

PoseLike = gtsam.Pose3 | np.ndarray
PoseSequence = Sequence[gtsam.Pose3] | np.ndarray


# Rows of the skew matrix [w]x of w = (w0, w1, w2), flattened: [[0, -w2, w1], [w2, 0, -w0], [-w1, w0, 0]].
_SKEW_BASIS = np.zeros((3, 9))
_SKEW_BASIS[2, 1] = _SKEW_BASIS[0, 5] = _SKEW_BASIS[1, 6] = -1.0
_SKEW_BASIS[1, 2] = _SKEW_BASIS[2, 3] = _SKEW_BASIS[0, 7] = 1.0


def skew(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices ``[w]x`` (..., 3, 3) of vectors ``w`` (..., 3): ``[w]x @ u == cross(w, u)``.

    One (3, 3) matrix for a (3,) vector, a stack for a stack. Exact (a product with a matrix of 0 and +-1)
    for finite ``w``, and one matrix product for any number of vectors.
    """
    w = np.asarray(w, dtype=float)
    return (w @ _SKEW_BASIS).reshape(w.shape[:-1] + (3, 3))


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of the rotation vector ``w`` (3,) [rad] (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    theta = float(np.linalg.norm(w))
    K = skew(w)
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (np.sin(theta) / theta) * K + ((1.0 - np.cos(theta)) / theta**2) * K @ K


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) [rad], norm in [0, pi], of a rotation matrix ``R`` (3, 3)."""
    return np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(np.asarray(R, dtype=float))), dtype=float)


def se3(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous (4, 4) matrix from a rotation (3, 3) and a translation (3,) [m]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def se3_inv(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (4, 4), or of a stack (..., 4, 4)."""
    T = np.asarray(T, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros(T.shape)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation (3, 3), det +1, nearest to a (3, 3) matrix in the Frobenius norm: ``U diag(1, 1, det(U V^T)) V^T``.

    Args:
        M: (3, 3) matrix, e.g. a rotation off orthonormal by rounding or a free estimate near SO(3).
    """
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def adjoint(T: np.ndarray) -> np.ndarray:
    """GTSAM's Pose3 adjoint ``Ad(T)`` (..., 6, 6) of poses (..., 4, 4), tangent ``[omega; v]``.

    ``T Exp(xi) = Exp(Ad(T) xi) T``; ``Ad(T) = [[R, 0], [[t]x R, R]]``.
    """
    T = np.asarray(T, dtype=float)
    R, t = T[..., :3, :3], T[..., :3, 3]
    A = np.zeros((*T.shape[:-2], 6, 6))
    A[..., :3, :3] = A[..., 3:, 3:] = R
    K = np.zeros((*t.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -t[..., 2], t[..., 1], -t[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = t[..., 2], -t[..., 1], t[..., 0]
    A[..., 3:, :3] = K @ R
    return A


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly distributed (Haar) random rotation matrix (3, 3)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return quat_xyzw_to_matrix(q)


def random_unit_vector(rng: np.random.Generator) -> np.ndarray:
    """Uniformly distributed direction on the unit sphere, shape (3,)."""
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion given as ``[qx, qy, qz, qw]``."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[qx, qy, qz, qw]`` (qw >= 0) of a rotation matrix (3, 3)."""
    q: Any = gtsam.Rot3(np.asarray(R, dtype=float)).toQuaternion()  # the wheel's stubs omit coeffs()
    out = np.asarray(q.coeffs(), dtype=np.float64)  # Eigen order: x, y, z, w
    return -out if out[3] < 0 else out


def to_matrix(pose: PoseLike) -> np.ndarray:
    """A (4, 4) float array from a ``gtsam.Pose3`` or a (4, 4) array-like (copied, never aliased)."""
    if isinstance(pose, gtsam.Pose3):
        return np.array(pose.matrix(), dtype=float)
    return np.array(pose, dtype=float, copy=True)


def to_matrices(poses: PoseSequence | Iterable[PoseLike]) -> np.ndarray:
    """A new (N, 4, 4) float array from a sequence of ``gtsam.Pose3`` or (4, 4) arrays, or an (N, 4, 4) array.

    The result is always a copy: callers' data is never modified through it. Shapes are not validated
    here; see :mod:`gtsam_handeye.validation` for checked conversion with user-facing errors.
    """
    if isinstance(poses, np.ndarray):
        return np.array(poses, dtype=float, copy=True)
    return np.array([to_matrix(p) for p in poses], dtype=float)


def to_pose3(T: PoseLike) -> gtsam.Pose3:
    """A ``gtsam.Pose3`` from a (4, 4) array (its rotation block must be orthonormal) or a Pose3."""
    if isinstance(T, gtsam.Pose3):
        return gtsam.Pose3(T)
    T = np.asarray(T, dtype=float)
    return gtsam.Pose3(gtsam.Rot3(T[:3, :3]), T[:3, 3].copy())


def rotation_angle(R: np.ndarray) -> float:
    """Rotation angle [rad] in [0, pi] of a rotation matrix (3, 3), computed stably via the log map."""
    return float(np.linalg.norm(so3_log(R)))


def pose_difference(estimate: PoseLike, truth: PoseLike) -> tuple[float, float]:
    """Rotation angle [rad] and translation distance [m] between two poses of the same frame.

    Returns ``(angle(R_est^T R_true), |t_est - t_true|)``: the parameter error used in the paper's
    Figs. 3 and 4 (orientation and position error of an estimated transformation).
    """
    Te, Tt = to_matrix(estimate), to_matrix(truth)
    return rotation_angle(Te[:3, :3].T @ Tt[:3, :3]), float(np.linalg.norm(Te[:3, 3] - Tt[:3, 3]))


# --------------------------------------------------------------------------------------------------
# Vectorised SO(3): stacks of rotations.


def so3_exp_stack(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of rotation vectors (n, 3) [rad] (Rodrigues, accurate at every angle)."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)
    a = np.sinc(theta / np.pi)  # sin(theta) / theta
    b = 0.5 * np.sinc(theta / (2.0 * np.pi)) ** 2  # (1 - cos(theta)) / theta^2 without cancellation
    K = skew(w)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def quaternions_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (n, 4), ``[x, y, z, w]`` with ``w >= 0``, of rotation matrices (n, 3, 3).

    Vectorised Shepperd's method: each quaternion is computed from the largest of ``1 + tr R``,
    ``1 + 2 R_kk - tr R`` (the numerically safe branch), then signed so that ``w >= 0``.
    """
    R = np.asarray(R, dtype=float)
    n = len(R)
    tr = np.trace(R, axis1=1, axis2=2)
    d = np.stack((R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]), axis=1)
    cand = np.column_stack((1.0 + 2.0 * d - tr[:, None], 1.0 + tr))  # 4 |x|^2, 4 |y|^2, 4 |z|^2, 4 w^2
    k = np.argmax(cand, axis=1)
    rows = np.arange(n)
    s = 2.0 * np.sqrt(np.maximum(cand[rows, k], 1e-300))  # 4 |q_k|
    sx, sy, sz = R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]
    px, py, pz = R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1]
    # Branch k: q_k = s / 4, q_j = M_kj / s with M the symmetric (4, 4) of these sums and differences.
    M = np.stack((s, px, py, sx, px, s, pz, sy, py, pz, s, sz, sx, sy, sz, s), axis=1).reshape(n, 4, 4)
    q = M[rows, k] / s[:, None]
    q[rows, k] = 0.25 * s
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(q[:, 3:] < 0, -q, q)


def so3_log_stack(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (n, 3) [rad], norm in [0, pi], of rotation matrices (n, 3, 3).

    Via the unit quaternion: accurate near the identity and up to (and at) a half turn.
    """
    q = quaternions_xyzw(R)
    v = q[:, :3]
    s = np.linalg.norm(v, axis=1)  # sin(theta / 2)
    theta = 2.0 * np.arctan2(s, q[:, 3])
    scale = np.where(s > 0.0, theta / np.where(s > 0.0, s, 1.0), 2.0 / np.maximum(q[:, 3], 1e-300))
    return v * scale[:, None]


def rotation_angles(R: np.ndarray) -> np.ndarray:
    """Rotation angles (n,) [rad] in [0, pi] of rotation matrices (n, 3, 3)."""
    q = quaternions_xyzw(R)
    return 2.0 * np.arctan2(np.linalg.norm(q[:, :3], axis=1), q[:, 3])

