"""The nonlinear baselines of Horaud & Dornaika: "FN" (A X = Z B, 1998) and "nl" (A X = X B, 1995).

Both minimise their original cost over free (non-manifold) unknowns, 3x3 matrices or a quaternion, held
near SO(3) by penalty terms exactly as in the original papers, with the numpy Levenberg-Marquardt
:func:`~.common.levenberg_marquardt` and analytic Jacobians (Strobl & Hirzinger 2006, Sec. III-b, c).
Both papers write the inverted loop (their unknown is ``cam_T_tcp``, see
:mod:`gtsam_handeye.paper.methods`); the costs below are quoted in this package's letters and frame
names. Frames: ``docs/frames.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gtsam_handeye.factors.factories import fixed_T_mounted
from gtsam_handeye.geometry.poses import (
    matrix_to_quat_xyzw,
    nearest_rotation,
    quat_xyzw_to_matrix,
    se3,
    se3_inv,
    skew,
    so3_log,
)
from gtsam_handeye.paper.methods.common import (
    MethodResult,
    axxb_result,
    check_ratio,
    checked_stations,
    consecutive_motions,
    levenberg_marquardt,
)
from gtsam_handeye.start import initialization

#: Penalty weight of FN on ``||R R^T - I||_F^2`` of each free 3x3 rotation (paper: lambda3 = lambda4 = 1e6).
FN_ORTHONORMALITY_WEIGHT = 1e6
#: Penalty weight of nl on ``(1 - q.q)^2`` (paper: lambda = 2e6).
NL_UNIT_QUATERNION_WEIGHT = 2e6
#: nl leaves a motion out of the rotation-axis term when its rotation angle is below this [rad]: the axis
#: of a (near) identity rotation is undefined.
NL_MIN_AXIS_ANGLE_RAD = 1e-6
#: nl's weighting policy treats data as exact when its RMS axis residual [rad], or its RMS translation
#: residual relative to the mean camera-motion length, is below this at the start solution.
NL_EXACT_RESIDUAL = 1e-10

#: A residual function x (n,) -> (m,) and its Jacobian function x (n,) -> (m, n).
Problem = tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]


# ----------------------------------------------------------------------------------------------
# FN: Dornaika & Horaud 1998 (A X = Z B, Frobenius norms)
# ----------------------------------------------------------------------------------------------


def _orthonormality_residual(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``vec(R R^T - I)`` (9,) of a free (3, 3) matrix and its (9, 9) Jacobian w.r.t. ``vec(R)`` (row-major)."""
    eye = np.eye(3)
    # d(R R^T)_ij / dR_ab = delta_ia R_jb + R_ib delta_ja
    J = np.einsum("ia,jb->ijab", eye, R) + np.einsum("ja,ib->ijab", eye, R)
    return (R @ R.T - eye).reshape(9), J.reshape(9, 9)


def _fn_problem(
    base_R_tcp: np.ndarray,
    base_t_tcp: np.ndarray,
    target_R_cam: np.ndarray,
    target_t_cam: np.ndarray,
    lambda1: float,
    lambda2: float,
    lambda_orth: float,
) -> Problem:
    """FN's residual and Jacobian functions of x = [vec cam_R_tcp (9), cam_t_tcp (3), vec target_R_base (9),
    target_t_base (3)] (row-major vec; free matrices, translations [m]).

    Args:
        base_R_tcp: (N, 3, 3) rotations of ``base_T_tcp[i]`` (A_i).
        base_t_tcp: (N, 3) translations of ``base_T_tcp[i]`` [m].
        target_R_cam: (N, 3, 3) rotations of ``target_T_cam[i]`` (B_i).
        target_t_cam: (N, 3) translations of ``target_T_cam[i]`` [m].
        lambda1: weight of the rotation rows.
        lambda2: weight of the translation rows [1/m^2].
        lambda_orth: weight of the orthonormality penalties.

    Returns:
        ``(residual, jacobian)``: rows ``sqrt(l1) vec(target_R_cam cam_R_tcp - target_R_base base_R_tcp)``
        (9 per station), ``sqrt(l2) (target_R_cam cam_t_tcp + target_t_cam - target_R_base base_t_tcp -
        target_t_base)`` (3 per station), ``sqrt(l_orth) vec(R R^T - I)`` of ``cam_R_tcp`` and of
        ``target_R_base`` (9 each); the Jacobian (12 N + 18, 24).
    """
    N = len(target_R_cam)
    eye = np.eye(3)
    s1, s2, s3 = np.sqrt(lambda1), np.sqrt(lambda2), np.sqrt(lambda_orth)
    # Constant blocks of the Jacobian (the problem is bilinear in the station data).
    d_rot_d_cam_R_tcp = np.einsum("nik,jl->nijkl", target_R_cam, eye).reshape(9 * N, 9)
    d_rot_d_target_R_base = -np.einsum("ik,nlj->nijkl", eye, base_R_tcp).reshape(9 * N, 9)
    d_tra_d_cam_t_tcp = target_R_cam.reshape(3 * N, 3)
    d_tra_d_target_R_base = -np.einsum("ik,nl->nikl", eye, base_t_tcp).reshape(3 * N, 9)
    d_tra_d_target_t_base = -np.tile(eye, (N, 1))

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return x[0:9].reshape(3, 3), x[9:12], x[12:21].reshape(3, 3), x[21:24]

    def residual(x: np.ndarray) -> np.ndarray:
        cam_R_tcp, cam_t_tcp, target_R_base, target_t_base = unpack(x)
        rot = (target_R_cam @ cam_R_tcp - target_R_base @ base_R_tcp).reshape(-1)
        tra = (target_t_cam + target_R_cam @ cam_t_tcp - base_t_tcp @ target_R_base.T - target_t_base).reshape(-1)
        return np.concatenate([s1 * rot, s2 * tra, s3 * _orthonormality_residual(cam_R_tcp)[0],
                               s3 * _orthonormality_residual(target_R_base)[0]])

    def jacobian(x: np.ndarray) -> np.ndarray:
        cam_R_tcp, _, target_R_base, _ = unpack(x)
        J = np.zeros((12 * N + 18, 24))
        J[: 9 * N, 0:9] = s1 * d_rot_d_cam_R_tcp
        J[: 9 * N, 12:21] = s1 * d_rot_d_target_R_base
        J[9 * N : 12 * N, 9:12] = s2 * d_tra_d_cam_t_tcp
        J[9 * N : 12 * N, 12:21] = s2 * d_tra_d_target_R_base
        J[9 * N : 12 * N, 21:24] = s2 * d_tra_d_target_t_base
        J[12 * N : 12 * N + 9, 0:9] = s3 * _orthonormality_residual(cam_R_tcp)[1]
        J[12 * N + 9 :, 12:21] = s3 * _orthonormality_residual(target_R_base)[1]
        return J

    return residual, jacobian


def FN(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None) -> MethodResult:
    """"FN": Dornaika & Horaud's nonlinear minimisation of Frobenius norms within A X = Z B.

    The paper (Strobl & Hirzinger 2006, Sec. III-c, eq. (1)) writes the loop inverted, with unknowns
    ``cam_T_tcp`` (= X^-1) and ``target_T_base`` (= Z^-1): both sides of ``target_T_cam[i] @ cam_T_tcp =
    target_T_base @ base_T_tcp[i]`` are ``target_T_tcp`` of station i, predicted through the camera and
    through the robot. Over free 3x3 matrices ``cam_R_tcp``, ``target_R_base`` and translations
    ``cam_t_tcp``, ``target_t_base`` [m] it minimises::

        lambda1 sum_i ||target_R_cam[i] cam_R_tcp - target_R_base base_R_tcp[i]||_F^2
        + lambda2 sum_i ||target_R_cam[i] cam_t_tcp + target_t_cam[i] - target_R_base base_t_tcp[i] - target_t_base||^2
        + lambda3 ||cam_R_tcp cam_R_tcp^T - I||_F^2 + lambda4 ||target_R_base target_R_base^T - I||_F^2

    with lambda3 = lambda4 = :data:`FN_ORTHONORMALITY_WEIGHT`, so the translation residual is the tcp
    position mismatch in the target frame [m]. Minimised by :func:`~.common.levenberg_marquardt`
    (analytic Jacobian, 24 unknowns) from LI's solution (:func:`~.linear.LI`); at the end both rotations
    are projected onto SO(3) (:func:`gtsam_handeye.geometry.poses.nearest_rotation`; the penalties keep them
    within ~1e-6 of it, so this changes the cost negligibly) with the translations kept, and the result is inverted into
    ``tcp_T_cam`` and ``base_T_target``.

    Weighting: ``lambda1 = 1, lambda2 = 1 / ratio^2``; ``ratio=None`` is the paper's ``lambda1 =
    lambda2 = 1`` (ratio 1 m/rad). Note that ``||R~ - R^||_F^2 = 8 sin^2(theta/2) ~ 2 theta^2``, so a
    given ratio here weights like ``ratio / sqrt(2)`` of SE (:func:`~.metric.SE`).

    Reference: F. Dornaika, R. Horaud, "Simultaneous robot-world and hand-eye calibration", IEEE Trans.
    Robotics and Automation 14(4):617-622, 1998.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: rotation/translation weighting [m/rad] (``lambda2 = 1 / ratio^2``); None for 1.

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, ratio)`` with the ratio used (1.0 for None).

    Raises:
        ValueError: bad input or a non-positive / non-finite ratio.
    """
    ratio = check_ratio(ratio, "FN")
    ratio = 1.0 if ratio is None else ratio
    base_T_tcp, cam_T_target = checked_stations(base_T_tcp, cam_T_target)
    target_T_cam = fixed_T_mounted(cam_T_target, "eye_in_hand")
    tcp_T_cam_0, base_T_target_0 = initialization.linear_axzb(base_T_tcp, target_T_cam)
    cam_T_tcp_0, target_T_base_0 = se3_inv(tcp_T_cam_0), se3_inv(base_T_target_0)
    x0 = np.concatenate([cam_T_tcp_0[:3, :3].reshape(-1), cam_T_tcp_0[:3, 3],
                         target_T_base_0[:3, :3].reshape(-1), target_T_base_0[:3, 3]])
    residual, jacobian = _fn_problem(base_T_tcp[:, :3, :3], base_T_tcp[:, :3, 3], target_T_cam[:, :3, :3],
                                     target_T_cam[:, :3, 3], 1.0, 1.0 / ratio**2, FN_ORTHONORMALITY_WEIGHT)
    x = levenberg_marquardt(residual, x0, jacobian)
    cam_T_tcp = se3(nearest_rotation(x[0:9].reshape(3, 3)), x[9:12])
    target_T_base = se3(nearest_rotation(x[12:21].reshape(3, 3)), x[21:24])
    return MethodResult(se3_inv(cam_T_tcp), se3_inv(target_T_base), ratio)


# ----------------------------------------------------------------------------------------------
# nl: Horaud & Dornaika 1995 (A X = X B, quaternion + translation)
# ----------------------------------------------------------------------------------------------


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``q * v * q^*`` for a free quaternion and many vectors, and its Jacobian w.r.t. q.

    For |q| = 1 it is the rotation of v; in general ``|q|^2 R(q/|q|) v``.

    Args:
        q: (4,) quaternion ``[x, y, z, w]``, not necessarily of unit norm.
        v: (M, 3) vectors.

    Returns:
        ``(f, J)``: f (M, 3) and J (M, 3, 4) = d f / d q.
    """
    u, w = q[:3], q[3]
    uv = v @ u
    f = (w * w - u @ u) * v + 2.0 * uv[:, None] * u + 2.0 * w * np.cross(u, v)
    J = np.empty((len(v), 3, 4))
    J[:, :, :3] = (
        -2.0 * v[:, :, None] * u[None, None, :]
        + 2.0 * u[None, :, None] * v[:, None, :]
        + 2.0 * uv[:, None, None] * np.eye(3)
        - 2.0 * w * np.array([skew(vi) for vi in v])
    )
    J[:, :, 3] = 2.0 * w * v + 2.0 * np.cross(u, v)
    return f, J


def _rotation_axes(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit rotation axes (M, 3) of rotations (M, 3, 3), angle in [0, pi], and the angles (M,) [rad]."""
    w = np.array([so3_log(Ri) for Ri in R])
    angle = np.linalg.norm(w, axis=1)
    return w / np.where(angle > 0, angle, 1.0)[:, None], angle


def _nl_problem(
    tcp_axes: np.ndarray,
    cam_axes: np.ndarray,
    tcp_motion_t: np.ndarray,
    cam_motion_R: np.ndarray,
    cam_motion_t: np.ndarray,
    lambda1: float,
    lambda2: float,
    lambda_unit: float,
) -> Problem:
    """nl's residual and Jacobian functions of x = [q (4, ``[x, y, z, w]``, rotation of cam_T_tcp), cam_t_tcp (3)].

    Args:
        tcp_axes: (K, 3) unit rotation axes v_A of the tcp motions kept in the axis term.
        cam_axes: (K, 3) unit rotation axes v_B of the matching camera motions.
        tcp_motion_t: (M, 3) translations t_A of the tcp motions ``tcp_i_T_tcp_j`` [m].
        cam_motion_R: (M, 3, 3) rotations R_B of the camera motions ``cam_i_T_cam_j``.
        cam_motion_t: (M, 3) translations t_B of the camera motions [m].
        lambda1: weight of the axis rows.
        lambda2: weight of the translation rows [1/m^2].
        lambda_unit: weight of the unit-quaternion penalty.

    Returns:
        ``(residual, jacobian)``: rows ``sqrt(l1) (v_B - q v_A q^*)`` (3 per axis pair),
        ``sqrt(l2) (q t_A q^* - (R_B - I) cam_t_tcp - t_B)`` (3 per motion), ``sqrt(l_unit) (1 - q.q)``;
        the Jacobian (3 K + 3 M + 1, 7).
    """
    s1, s2, s3 = np.sqrt(lambda1), np.sqrt(lambda2), np.sqrt(lambda_unit)
    cam_motion_R_minus_I = cam_motion_R - np.eye(3)
    K, M = len(tcp_axes), len(tcp_motion_t)

    def residual(x: np.ndarray) -> np.ndarray:
        q, cam_t_tcp = x[:4], x[4:]
        rot = cam_axes - _quat_rotate(q, tcp_axes)[0]
        tra = _quat_rotate(q, tcp_motion_t)[0] - cam_motion_R_minus_I @ cam_t_tcp - cam_motion_t
        return np.concatenate([s1 * rot.reshape(-1), s2 * tra.reshape(-1), [s3 * (1.0 - q @ q)]])

    def jacobian(x: np.ndarray) -> np.ndarray:
        q = x[:4]
        J = np.zeros((3 * K + 3 * M + 1, 7))
        J[: 3 * K, :4] = -s1 * _quat_rotate(q, tcp_axes)[1].reshape(-1, 4)
        J[3 * K : 3 * (K + M), :4] = s2 * _quat_rotate(q, tcp_motion_t)[1].reshape(-1, 4)
        J[3 * K : 3 * (K + M), 4:] = -s2 * cam_motion_R_minus_I.reshape(-1, 3)
        J[-1, :4] = -2.0 * s3 * q
        return J

    return residual, jacobian


@dataclass(frozen=True)
class _NlData:
    """The consecutive motions and their rotation axes as nl uses them, and its start ``cam_T_tcp``.

    Attributes:
        tcp_motions: (M, 4, 4) A_k = ``tcp_i_T_tcp_{i+1}`` [m].
        cam_motions: (M, 4, 4) B_k = ``cam_i_T_cam_{i+1}`` [m].
        cam_T_tcp_0: (4, 4) the start, X^-1 of Park-Martin [m].
        tcp_axes: (K, 3) unit axes v_A of the tcp motions kept in the axis term.
        cam_axes: (K, 3) unit axes v_B of the matching camera motions.
    """

    tcp_motions: np.ndarray
    cam_motions: np.ndarray
    cam_T_tcp_0: np.ndarray
    tcp_axes: np.ndarray
    cam_axes: np.ndarray

    def problem(self, lambda2: float) -> Problem:
        """nl's residual and Jacobian functions with ``lambda1 = 1`` and the given ``lambda2`` [1/m^2]."""
        return _nl_problem(self.tcp_axes, self.cam_axes, self.tcp_motions[:, :3, 3], self.cam_motions[:, :3, :3],
                           self.cam_motions[:, :3, 3], 1.0, lambda2, NL_UNIT_QUATERNION_WEIGHT)

    def x0(self) -> np.ndarray:
        """The start ``[q (4, [x, y, z, w]), cam_t_tcp (3)]`` of ``cam_T_tcp``."""
        return np.concatenate([matrix_to_quat_xyzw(self.cam_T_tcp_0[:3, :3]), self.cam_T_tcp_0[:3, 3]])


def _nl_data(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> _NlData:
    """:class:`_NlData` of checked stations: motions, Park-Martin start, sign-consistent axes."""
    tcp_motions, cam_motions = consecutive_motions(base_T_tcp, cam_T_target)
    cam_T_tcp_0 = se3_inv(initialization.park_martin(tcp_motions, cam_motions))
    tcp_axes, tcp_angles = _rotation_axes(tcp_motions[:, :3, :3])
    cam_axes, cam_angles = _rotation_axes(cam_motions[:, :3, :3])
    # v_B = cam_R_tcp v_A: the angle-in-[0, pi] signs agree except near pi, where the start decides.
    flip = np.sum(cam_axes * (tcp_axes @ cam_T_tcp_0[:3, :3].T), axis=1) < 0
    cam_axes = cam_axes * np.where(flip, -1.0, 1.0)[:, None]
    keep = (tcp_angles > NL_MIN_AXIS_ANGLE_RAD) & (cam_angles > NL_MIN_AXIS_ANGLE_RAD)
    return _NlData(tcp_motions, cam_motions, cam_T_tcp_0, tcp_axes[keep], cam_axes[keep])


def _nl_policy(data: _NlData) -> float:
    """The paper's nl weighting (see :func:`nl_policy_ratio`) from prepared :class:`_NlData` [m/rad]."""
    residual, _ = data.problem(1.0)
    r = residual(data.x0())
    k, m = len(data.tcp_axes), len(data.tcp_motions)
    rms_rot = float(np.sqrt(np.mean(r[: 3 * k] ** 2))) if k else 0.0
    rms_tra = float(np.sqrt(np.mean(r[3 * k : 3 * (k + m)] ** 2)))
    length = float(np.mean(np.linalg.norm(data.cam_motions[:, :3, 3], axis=1)))
    if not length > 0:
        raise ValueError("nl: the camera does not move between stations; the weighting is undefined")
    if min(rms_rot, rms_tra / length) <= NL_EXACT_RESIDUAL:
        return length  # (near) exact data: every weighting gives the same solution
    return rms_tra / rms_rot


def nl_policy_ratio(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> float:
    """nl's default weighting ratio ``s`` [m/rad] (``lambda1 = 1, lambda2 = 1 / s^2``), the paper's policy.

    The paper's policy for nl (Sec. IV) "aims simply at bringing both translational (Euclidean
    distances) and rotational (quaternion distances) errors to the same order of magnitude". Here,
    concretely: ``s = RMS_k |q t_A_k q^* - (R_B_k - I) cam_t_tcp - t_B_k| / RMS_k |v_B_k - q v_A_k q^*|``,
    both residuals of nl's cost (:func:`nl`) evaluated once at its start (Park-Martin's solution), so
    that both terms enter the weighted cost with errors of the same size. It uses the data only (no noise
    level is assumed) and is scale-covariant (metres or millimetres give the same solution). When either
    RMS is at round-off level (below :data:`NL_EXACT_RESIDUAL`, the translation one relative to the
    motion length), the data are exact, any weighting gives the same solution, and ``s`` falls back to
    the mean translation length of the camera motions ``mean_k |t_B_k|``.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].

    Returns:
        ``s`` [m/rad] (> 0).

    Raises:
        ValueError: bad input.
    """
    return _nl_policy(_nl_data(*checked_stations(base_T_tcp, cam_T_target)))


def nl(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None) -> MethodResult:
    """"nl": Horaud & Dornaika's nonlinear minimisation within A X = X B, with the paper's weighting policy.

    Per consecutive motion k (A_k = ``tcp_i_T_tcp_j``, B_k = ``cam_i_T_cam_j``, j = i + 1) the paper
    (Strobl & Hirzinger 2006, Sec. III-b) writes the loop inverted, ``B_k X^-1 = X^-1 A_k``, with the
    unknown ``cam_T_tcp`` = X^-1: rotation as a free quaternion q ``[x, y, z, w]`` and translation
    ``cam_t_tcp`` [m]. It minimises::

        lambda1 sum_k ||v_B_k - q v_A_k q^*||^2 + lambda2 sum_k ||q t_A_k q^* - (R_B_k - I) cam_t_tcp - t_B_k||^2
        + lambda (1 - q.q)^2,   lambda = NL_UNIT_QUATERNION_WEIGHT

    where ``v_A_k`` and ``v_B_k`` are the unit rotation axes (eigenvectors of eigenvalue 1) of the tcp and
    the camera motion, signed by the rotation angle in [0, pi] and, where that is ambiguous (near pi),
    made to agree with the start ``R(q_0) v_A_k``; motions with angle below :data:`NL_MIN_AXIS_ANGLE_RAD`
    are left out of the axis term (undefined axis). The translation residual is expressed in the camera
    frame. Minimised by :func:`~.common.levenberg_marquardt` (analytic Jacobian, 7 unknowns) from
    :func:`gtsam_handeye.start.initialization.park_martin`; the result's q is normalised and inverted into X.

    Weighting: ``lambda1 = 1, lambda2 = 1 / ratio^2``. ``ratio=None`` applies the paper's policy
    (:func:`nl_policy_ratio`: the ratio of the RMS translation and axis residuals at the start); the
    original method's ``lambda1 = lambda2 = 1`` is ``ratio=1.0``.

    Reference: R. Horaud, F. Dornaika, "Hand-eye calibration", IJRR 14(3):195-210, 1995.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: rotation/translation weighting [m/rad] (``lambda2 = 1 / ratio^2``); None for the policy.

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, ratio)`` with the ratio used; ``base_T_target`` from
        the stations (:func:`~.common.axxb_result`).

    Raises:
        ValueError: bad input or a non-positive / non-finite ratio.
    """
    ratio = check_ratio(ratio, "nl")
    base_T_tcp, cam_T_target = checked_stations(base_T_tcp, cam_T_target)
    data = _nl_data(base_T_tcp, cam_T_target)
    if ratio is None:
        ratio = _nl_policy(data)
    residual, jacobian = data.problem(1.0 / ratio**2)
    x = levenberg_marquardt(residual, data.x0(), jacobian)
    cam_T_tcp = se3(quat_xyzw_to_matrix(x[:4]), x[4:])
    return axxb_result(base_T_tcp, cam_T_target, se3_inv(cam_T_tcp), ratio)


__all__ = [
    "FN",
    "FN_ORTHONORMALITY_WEIGHT",
    "NL_EXACT_RESIDUAL",
    "NL_MIN_AXIS_ANGLE_RAD",
    "NL_UNIT_QUATERNION_WEIGHT",
    "nl",
    "nl_policy_ratio",
]
