"""Closed-form hand-eye start for a sensor known only up to scale (monocular visual odometry, structure-from-motion).

Frames and letters: see docs/frames.md (A robot side, B sensor side, X the hand-eye ``tcp_T_mounted``, Z the
robot-world ``base_T_fixed``). A monocular camera measures its motions ``B_k = (R_B, t_B)`` with translations in
*camera units*, an unknown multiple of metres. With ``scale`` = metres per camera unit and
``S(B) = (R_B, scale * t_B)`` the motion in metres, AX = XB reads::

    A_k X = X S(B_k):    R_A R_X = R_X R_B,     R_A t_X + t_A = scale * R_X t_B + t_X

Poses in camera units become metres by multiplying their translations by ``scale`` (:func:`scale_translations`);
e.g. ``scale = 0.5`` means one camera unit is 0.5 m.

Linear step (Andreff, Horaud & Espiau 2001, "unknown scale factor"). With numpy's row-major
``vec(M) = M.reshape(9)``, ``vec(R_A M R_B^T) = (R_A (x) R_B) vec(M)`` and ``M t = (I3 (x) t^T) vec(M)``
(column-major: ``R_B (x) R_A`` and ``t^T (x) I3``). Dividing the translation equation by ``scale`` makes
the system homogeneous and linear in ``y = [vec(R_X); t_X / scale; 1 / scale]`` (13 unknowns)::

    [ I9 - R_A (x) R_B    0          0   ]
    [ I3 (x) t_B^T        I3 - R_A   -t_A ]  y = 0                  (12 rows per motion)

Its least-squares null vector ``v = alpha y`` (SVD) is normalised by ``det(R_X) = 1``:
``alpha = cbrt(det(V_X))`` with ``V_X`` the first 9 entries as a 3x3 matrix. Then, as Andreff does,
``R_X = proj_SO3(V_X / alpha)`` and ``t_X`` and ``scale`` are solved again by linear least squares with
``R_X`` fixed (4 unknowns)::

    [ I3 - R_A   R_X t_B ] [t_X; scale] = t_A                     (3 rows per motion)

Reference: N. Andreff, R. Horaud, B. Espiau, "Robot hand-eye calibration using structure-from-motion",
International Journal of Robotics Research 20(3):228-248, 2001.

Eye-to-hand is the same function on the eye-to-hand motions (``mounted_motions`` of the target carried by
the tcp, seen from the fixed camera). Everything is numpy only; inputs are never modified.
"""

from __future__ import annotations

import numpy as np

from gtsam_handeye.geometry.poses import nearest_rotation, se3
from gtsam_handeye.geometry.residuals import scale_translations
from gtsam_handeye.start.initialization import (
    RANK_RTOL,
    _check_inputs,
    _hand_rotation_rows,
    _null_space,
    _require_rank,
    robot_world_from_stations,
)

__all__ = ["andreff_scaled", "robot_world_scaled", "scale_translations"]


def _scaled_system(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The homogeneous (12 M, 13) system in ``[vec(R_X); t_X / scale; 1 / scale]`` (row-major vec), see the module."""
    M = len(A)
    R_A, R_B, t_A, t_B = A[:, :3, :3], B[:, :3, :3], A[:, :3, 3], B[:, :3, 3]
    K = np.zeros((M, 12, 13))
    kron = (R_A[:, :, None, :, None] * R_B[:, None, :, None, :]).reshape(M, 9, 9)  # R_A (x) R_B per motion
    K[:, :9, :9] = np.eye(9) - kron
    K[:, 9:, :9] = np.einsum("ij,mk->mijk", np.eye(3), t_B).reshape(M, 3, 9)  # I3 (x) t_B^T
    K[:, 9:, 9:12] = np.eye(3) - R_A
    K[:, 9:, 12] = -t_A
    return K.reshape(12 * M, 13)


def andreff_scaled(tcp_motions: np.ndarray, mounted_motions: np.ndarray) -> tuple[np.ndarray, float]:
    """Hand-eye transformation and sensor scale from motions, ``A_k X = X S(B_k)``, by Andreff et al. (2001).

    The linear formulation with unknown scale (see the module docstring): the null vector of the stacked
    homogeneous system gives ``R_X`` (normalised by ``det = 1``, projected onto SO(3)); ``t_X`` and ``scale``
    are then re-solved by linear least squares with ``R_X`` fixed.

    Args:
        tcp_motions: (M, 4, 4) hand motions ``A_k = tcp_i_T_tcp_j`` [m], M >= 2.
        mounted_motions: (M, 4, 4) sensor motions ``B_k = mounted_i_T_mounted_j`` (eye-in-hand
            ``cam_i_T_cam_j = cam_T_target[i] @ inv(cam_T_target[j])``) with translations in camera units,
            paired with ``tcp_motions``.

    Returns:
        ``(tcp_T_mounted, scale)``: the (4, 4) hand-eye pose [m] (eye-in-hand ``tcp_T_cam``) and ``scale`` > 0,
        metres per camera unit.

    Raises:
        ValueError: bad shapes, M < 2, the robot's rotations all about one axis, camera translations that do not
            determine the scale (e.g. pure rotations), or a non-positive scale.
    """
    A, B = _check_inputs(tcp_motions, mounted_motions, ("tcp_motions", "mounted_motions"), 2, "motions")
    # The 13-column system can look well-posed when only noise separates the axes; check A directly.
    _require_rank(np.linalg.svd(_hand_rotation_rows(A), compute_uv=False), 3, "andreff_scaled: hand rotation system")
    v = _null_space(_scaled_system(A, B), 1, "andreff_scaled: linear system")[:, 0]
    V_X = v[:9].reshape(3, 3)
    det = float(np.linalg.det(V_X))
    ratio = det / (np.linalg.norm(V_X) / np.sqrt(3.0)) ** 3 if np.any(V_X) else 0.0  # 1 for alpha R, any alpha
    if abs(ratio) <= RANK_RTOL:
        raise ValueError(
            f"andreff_scaled: the linear solution's rotation block is singular (normalised det {ratio:.1e}): the "
            "motions do not determine the hand-eye rotation; add motions that rotate about different axes"
        )
    R_X = nearest_rotation(V_X / np.cbrt(det))
    # Re-solve [I - R_A, R_X t_B] [t_X; scale] = t_A with R_X fixed.
    C = np.concatenate([np.eye(3) - A[:, :3, :3], (B[:, :3, 3] @ R_X.T)[:, :, None]], axis=2).reshape(-1, 4)
    U, s, Vt = np.linalg.svd(C, full_matrices=False)
    if s[0] <= 0 or s[-1] / s[0] <= RANK_RTOL:
        raise ValueError(
            "andreff_scaled: translation and scale system is degenerate (singular value ratio "
            f"{s[-1] / s[0] if s[0] > 0 else 0.0:.1e}): the camera translations do not determine the scale "
            "(e.g. the camera only rotates about its centre); add motions that translate the camera"
        )
    x = Vt.T @ ((U.T @ A[:, :3, 3].reshape(-1)) / s)
    scale = float(x[3])
    if not scale > 0:
        raise ValueError(
            f"andreff_scaled: non-positive scale {scale:.3g} (metres per camera unit): the camera translations do "
            "not match the robot's; check the pairing of the motions and the direction of the camera poses "
            "(eye-in-hand cam_i_T_cam_j = cam_T_target[i] @ inv(cam_T_target[j]))"
        )
    return se3(R_X, x[:3]), scale


def robot_world_scaled(
    tcp_T_mounted: np.ndarray, scale: float, base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray
) -> np.ndarray:
    """The robot-world pose ``base_T_fixed`` (4, 4) [m] for sensor poses known up to scale.

    The translations of ``fixed_T_mounted`` are scaled to metres (:func:`scale_translations`), then
    :func:`gtsam_handeye.start.initialization.robot_world_from_stations` gives the chordal mean of the stations'
    ``base_T_tcp[i] @ tcp_T_mounted @ inv(scale_translations(fixed_T_mounted[i]))``.

    Args:
        tcp_T_mounted: the hand-eye pose (4, 4) [m], e.g. from :func:`andreff_scaled`.
        scale: metres per camera unit, e.g. from :func:`andreff_scaled`.
        base_T_tcp: robot readings (n, 4, 4) [m].
        fixed_T_mounted: (n, 4, 4) the mounted frame in the fixed one per station, translations in camera units
            (eye-in-hand ``inv(cam_T_target[i])``, the camera in the visual-odometry map).

    Raises:
        ValueError: a non-positive scale, bad shapes or different lengths.
    """
    if not scale > 0:
        raise ValueError(f"scale must be > 0 (metres per camera unit), got {scale!r}")
    A, B = _check_inputs(base_T_tcp, fixed_T_mounted, ("base_T_tcp", "fixed_T_mounted"), 1, "stations")
    return robot_world_from_stations(np.asarray(tcp_T_mounted, dtype=float), A, scale_translations(B, scale))
