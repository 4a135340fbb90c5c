"""The seven calibration methods compared by Strobl & Hirzinger (IROS 2006, Sec. IV), on one signature.

Every method is called the same way, on the same eye-in-hand data::

    f(base_T_tcp (N, 4, 4), cam_T_target (N, 4, 4), ratio=None) -> MethodResult

and returns the hand-eye ``tcp_T_cam`` and the robot-world ``base_T_target``. Frame legend (see
``DESIGN.md``): ``a_T_b`` is the pose of frame b in frame a, a (4, 4) homogeneous matrix in metres
and radians, mapping points from b to a; ``base`` robot base (paper S_B), ``tcp`` tool flange (S_T),
``cam`` camera (S_C), ``target`` calibration object (S_0). The loop of station i is::

    base_T_tcp[i] @ tcp_T_cam = base_T_target @ target_T_cam[i],   target_T_cam = inv(cam_T_target)

The AX=XB methods use the N - 1 consecutive motions (i, i + 1), as the paper's sums do::

    tcp motion  tcp_i_T_tcp_j = inv(base_T_tcp[i]) @ base_T_tcp[j]
    cam motion  cam_i_T_cam_j = cam_T_target[i] @ inv(cam_T_target[j])
    tcp_i_T_tcp_j = tcp_T_cam @ cam_i_T_cam_j @ inv(tcp_T_cam)

Methods (:data:`METHODS`, in the paper's order; upper case AX=ZB, lower case AX=XB):

    name  formulation  what                                                    weighted
    SE    AX=ZB        the paper's metric on SE(3), :func:`calibrate`            yes (automatic)
    FN    AX=ZB        Dornaika & Horaud 1998, Frobenius norms + penalties       yes (lambda1 = lambda2 = 1)
    LI    AX=ZB        linear quaternion solution in rotation, then translation  no
    se    AX=XB        the paper's metric on SE(3), :func:`calibrate`            yes (automatic)
    nl    AX=XB        Horaud & Dornaika 1995, quaternion + penalty              yes (paper's policy)
    dq    AX=XB        Daniilidis 1999, dual quaternions                         no
    li    AX=XB        Tsai & Lenz 1989, linear LS in rotation, then translation no

``ratio`` is the rotation/translation weighting of the weighted methods (:data:`WEIGHTED`), the
position/orientation precision ratio ``sigma_tra / sigma_rot`` [m/rad] of the paper's Sec. III-C;
``None`` selects each method's default (see the method). The unweighted methods have no weighting to
set and raise ``ValueError`` for any ``ratio`` other than ``None``.

``base_T_target`` of the AX=XB methods: these eliminate the robot-world pose, so for comparability it
is computed afterwards from every station, in the same way for all four of them, as the chordal mean
(rotation: SVD projection of the summed rotations; translation: arithmetic mean) of the poses
``base_T_tcp[i] @ tcp_T_cam @ cam_T_target[i]`` implied by each station. (``calibrate(..., "AX=XB")``
itself refines it further with the paper's metric; ``se`` uses the chordal mean like the others.)

The two nonlinear baselines (FN, nl) are minimised by :func:`_levenberg_marquardt`, a small numpy
Levenberg-Marquardt with analytic Jacobians, not by GTSAM: their unknowns are free (non-manifold)
matrices and quaternions held near SO(3) by penalty terms, exactly as in the original papers.

All functions use numpy (and GTSAM for SE/se), never modify their inputs, and raise ``ValueError``
for bad input (shapes, NaN/inf, non-rotations, fewer than 3 stations, rotations all about one axis) or a
bad ``ratio``.

Reference: K. H. Strobl, G. Hirzinger, "Optimal hand-eye calibration", IEEE/RSJ IROS 2006; Sec. III a-d
for the baselines' metrics, Sec. IV for the comparison.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from numbers import Real
from typing import Callable, Optional

import numpy as np

from .. import initialization
from ..calibration import calibrate
from ..factors import mounted_motion, tcp_motion
from ..poses import matrix_to_quat_xyzw, quat_xyzw_to_matrix, se3, se3_inv, skew, so3_log
from ..validation import as_pose_stack, check_rotations_determine, check_station_pair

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


@dataclass(frozen=True)
class MethodResult:
    """The result of one method.

    Attributes:
        tcp_T_cam: (4, 4) hand-eye, pose of the camera in the tcp frame [m]; rotation in SO(3).
        base_T_target: (4, 4) robot-world, pose of the target in the robot base frame [m]; estimated
            jointly by the AX=ZB methods, computed from the stations after the hand-eye (chordal mean,
            see the module docstring) by the AX=XB methods.
        ratio: the rotation/translation weighting ratio actually used, ``sigma_tra / sigma_rot`` [m/rad]
            in the method's own sense (see each method); for SE/se with automatic weighting the final
            estimated ratio; ``None`` for the unweighted methods.
        rounds: SE/se with automatic weighting: the solves until the ratio settled (the final, tight
            solve at the settled sigmas not counted); None otherwise.
    """

    tcp_T_cam: np.ndarray
    base_T_target: Optional[np.ndarray]
    ratio: Optional[float]
    rounds: Optional[int] = None


Method = Callable[..., MethodResult]


# ----------------------------------------------------------------------------------------------
# Shared helpers
# ----------------------------------------------------------------------------------------------


def _stations(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Checked (N, 4, 4) float copies of both stacks (raises ``ValueError`` as :func:`calibrate` does)."""
    B = as_pose_stack(base_T_tcp, "base_T_tcp")
    C = as_pose_stack(cam_T_target, "cam_T_target")
    check_station_pair(B, C)
    check_rotations_determine(B)
    return B, C


def _check_ratio(ratio: Optional[float], method: str) -> Optional[float]:
    """``ratio`` as a float if it is None or a positive finite real number, else ``ValueError``."""
    if ratio is None:
        return None
    if isinstance(ratio, bool) or not isinstance(ratio, Real) or not (np.isfinite(ratio) and ratio > 0):
        raise ValueError(f"{method}: ratio must be None or a positive finite number [m/rad], got {ratio!r}")
    return float(ratio)


def _no_ratio(ratio: Optional[float], method: str) -> None:
    """Raise ``ValueError`` unless ``ratio`` is None: ``method`` has no rotation/translation weighting."""
    if ratio is not None:
        raise ValueError(f"{method} is not a weighted method (no rotation/translation weighting); pass ratio=None")


def _consecutive_motions(B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(tcp motions, cam motions), each (N-1, 4, 4): ``tcp_i_T_tcp_{i+1}`` and ``cam_i_T_cam_{i+1}``."""
    return tcp_motion(B[:-1], B[1:]), mounted_motion(C[:-1], C[1:], "eye_in_hand")


def _axxb_result(B: np.ndarray, C: np.ndarray, tcp_T_cam: np.ndarray, ratio: Optional[float]) -> MethodResult:
    """A :class:`MethodResult` of an AX=XB method, with ``base_T_target`` as the stations' chordal mean."""
    return MethodResult(tcp_T_cam, initialization.robot_world_from_stations(tcp_T_cam, B, se3_inv(C)), ratio)


def _forward_difference_jacobian(residual_fn: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    """(m, n) forward-difference Jacobian of ``residual_fn`` at ``x`` (n,), step ``sqrt(eps) max(1, |x_k|)``."""
    r0 = residual_fn(x)
    J = np.empty((r0.size, x.size))
    for k in range(x.size):
        h = np.sqrt(np.finfo(float).eps) * max(1.0, abs(x[k]))
        xk = x.copy()
        xk[k] += h
        J[:, k] = (residual_fn(xk) - r0) / h
    return J


def _levenberg_marquardt(
    residual_fn: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    jac_fn: Optional[Callable[[np.ndarray], np.ndarray]] = None,
    max_iter: int = 200,
    tol: float = 1e-12,
) -> np.ndarray:
    """Minimise ``|residual_fn(x)|^2`` over x in R^n by Levenberg-Marquardt (Marquardt's scaling).

    Each step solves ``[J; sqrt(mu) D] dx = [-r; 0]`` by least squares (no normal equations, so the
    large penalty weights of FN and nl do not square the condition number), ``D = diag(|J_k|)``
    (scale invariance in the unknowns); ``mu`` is divided by 3 after an accepted step and multiplied
    by 4 after a rejected one. Stops when the step is below ``tol`` relative to ``|x|``, when an
    accepted step lowers the cost by less than ``tol`` relative to it, when the cost is 0, when ``mu``
    exceeds 1e20 (no descent left at machine precision), or after ``max_iter`` iterations.

    Args:
        residual_fn: x (n,) -> residual vector (m,), m >= n.
        x0: (n,) start.
        jac_fn: x (n,) -> (m, n) Jacobian of ``residual_fn``; None for forward differences.
        max_iter: maximum number of iterations (Jacobian evaluations).
        tol: relative step and cost-decrease tolerance.

    Returns:
        (n,) the minimiser found (a new array).
    """
    jacobian = jac_fn if jac_fn is not None else (lambda x: _forward_difference_jacobian(residual_fn, x))
    x = np.array(x0, dtype=float, copy=True)
    r = residual_fn(x)
    cost = float(r @ r)
    mu = 1e-3
    for _ in range(max_iter):
        if cost == 0.0:
            break
        J = jacobian(x)
        d = np.linalg.norm(J, axis=0)
        d = np.where(d > 0, d, 1.0)
        n = x.size
        while True:
            A = np.vstack([J, np.sqrt(mu) * np.diag(d)])
            dx = np.linalg.lstsq(A, np.concatenate([-r, np.zeros(n)]), rcond=None)[0]
            x_new = x + dx
            r_new = residual_fn(x_new)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                break
            mu *= 4.0
            if mu > 1e20 or np.linalg.norm(dx) <= tol * (np.linalg.norm(x) + tol):
                return x
        decrease = cost - cost_new
        x, r, cost = x_new, r_new, cost_new
        mu = max(mu / 3.0, 1e-12)
        if np.linalg.norm(dx) <= tol * (np.linalg.norm(x) + tol) or decrease <= tol * cost:
            break
    return x


# ----------------------------------------------------------------------------------------------
# The paper's metric: SE (AX=ZB) and se (AX=XB)
# ----------------------------------------------------------------------------------------------


def _metric_sigmas(ratio: Optional[float]) -> Optional[tuple[float, float]]:
    """``calibrate``'s ``sigmas`` for a ratio: None (automatic weighting) or ``(1 rad, ratio m)``."""
    return None if ratio is None else (1.0, ratio)


def _rounds(res, ratio: Optional[float]) -> Optional[int]:
    """Re-weighting solves of an automatic calibration (its history less the final tight solve)."""
    return None if ratio is not None else len(res.weighting_history) - 1


def SE(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: Optional[float] = None) -> MethodResult:
    """"SE": the paper's metric on SE(3) within AX = ZB (Strobl & Hirzinger 2006, Sec. III-C, D).

    Minimises ``sum_i theta_i^2 / sigma_rot^2 + O_tra_i^2 / sigma_tra^2`` over ``tcp_T_cam`` and
    ``base_T_target`` with :func:`gtsam_handeye.calibrate` (``formulation="AX=ZB"``), where theta_i and
    O_tra_i compare the predicted robot reading ``base_T_target @ target_T_cam[i] @ inv(tcp_T_cam)``
    with the measured ``base_T_tcp[i]``.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: ``sigma_tra / sigma_rot`` [m/rad], fixed (``sigmas=(1.0, ratio)``); None for the
            paper's automatic weighting (Sec. III-D).

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, ratio)``; ``ratio`` is the given one or the final
        automatically estimated ``sigma_tra / sigma_rot``.

    Raises:
        ValueError: bad input or a non-positive / non-finite ratio.
    """
    ratio = _check_ratio(ratio, "SE")
    B, C = _stations(base_T_tcp, cam_T_target)
    res = calibrate(B, C, "AX=ZB", sigmas=_metric_sigmas(ratio))
    return MethodResult(res.hand_eye.matrix(), res.robot_world.matrix(), res.sigma_tra / res.sigma_rot,
                        _rounds(res, ratio))


def se(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: Optional[float] = None) -> MethodResult:
    """"se": the paper's metric on SE(3) within AX = XB (Strobl & Hirzinger 2006, Sec. III-C, D).

    Minimises the metric over ``tcp_T_cam`` alone, comparing the predicted tcp motion
    ``tcp_T_cam @ cam_i_T_cam_j @ inv(tcp_T_cam)`` with the measured ``tcp_i_T_tcp_j`` for the
    consecutive motions (j = i + 1), with :func:`gtsam_handeye.calibrate` (``formulation="AX=XB"``).
    ``base_T_target`` is the chordal mean over the stations (module docstring).

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: ``sigma_tra / sigma_rot`` [m/rad], fixed; None for the automatic weighting.

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, ratio)``; ``ratio`` as for :func:`SE`.

    Raises:
        ValueError: bad input or a non-positive / non-finite ratio.
    """
    ratio = _check_ratio(ratio, "se")
    B, C = _stations(base_T_tcp, cam_T_target)
    res = calibrate(B, C, "AX=XB", sigmas=_metric_sigmas(ratio))
    return replace(_axxb_result(B, C, res.hand_eye.matrix(), res.sigma_tra / res.sigma_rot), rounds=_rounds(res, ratio))


# ----------------------------------------------------------------------------------------------
# Linear methods: LI (AX=ZB), li (AX=XB), dq (AX=XB)
# ----------------------------------------------------------------------------------------------


def LI(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: None = None) -> MethodResult:
    """"LI": linear least-squares solution in rotation, then translation, within AX = ZB.

    :func:`gtsam_handeye.initialization.linear_axzb`: the quaternion equations
    ``q_A q_X = q_Z q_B`` of all stations as one homogeneous linear system (SVD), then both
    translations by linear least squares (Zhuang, Roth & Sudhakar 1994; the linear part of Dornaika &
    Horaud 1998; Strobl & Hirzinger 2006, Sec. III-a and IV).

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: must be None (the method has no weighting).

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, None)``.

    Raises:
        ValueError: bad input, or a ratio given.
    """
    _no_ratio(ratio, "LI")
    B, C = _stations(base_T_tcp, cam_T_target)
    X, Z = initialization.linear_axzb(B, se3_inv(C))
    return MethodResult(X, Z, None)


def li(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: None = None) -> MethodResult:
    """"li": linear least-squares solution in rotation, then translation, within AX = XB.

    :func:`gtsam_handeye.initialization.tsai_lenz` on the consecutive motions: the rotation from the
    linear least-squares system ``[P_A + P_B]x P' = P_B - P_A`` in the modified Rodrigues parameters,
    then the translation from the linear least-squares system ``(R_A - I) t_X = R_X t_B - t_A``.
    Tsai-Lenz rather than Park-Martin because it is literally a *linear* least-squares problem in the
    rotation parameters, the classical decoupled solution the paper means (Shiu & Ahmad 1989, Tsai &
    Lenz 1989, cited in its Sec. I); Park-Martin's rotation is an orthogonal-Procrustes (SVD) fit on
    SO(3) instead, and serves as the start of :func:`nl`.

    Reference: R. Y. Tsai, R. K. Lenz, IEEE Trans. Robotics and Automation 5(3):345-358, 1989;
    Strobl & Hirzinger 2006, Sec. III-a and IV.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: must be None (the method has no weighting).

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, None)``, ``base_T_target`` from the stations.

    Raises:
        ValueError: bad input, or a ratio given.
    """
    _no_ratio(ratio, "li")
    B, C = _stations(base_T_tcp, cam_T_target)
    return _axxb_result(B, C, initialization.tsai_lenz(*_consecutive_motions(B, C)), None)


def dq(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: None = None) -> MethodResult:
    """"dq": Daniilidis's dual-quaternion solution of AX = XB (one SVD for rotation and translation).

    :func:`gtsam_handeye.initialization.daniilidis` on the consecutive motions.

    Reference: K. Daniilidis, "Hand-eye calibration using dual quaternions", IJRR 18(3):286-298, 1999;
    Strobl & Hirzinger 2006, Sec. III-d and IV.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: must be None (the method has no weighting).

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, None)``, ``base_T_target`` from the stations.

    Raises:
        ValueError: bad input, or a ratio given.
    """
    _no_ratio(ratio, "dq")
    B, C = _stations(base_T_tcp, cam_T_target)
    return _axxb_result(B, C, initialization.daniilidis(*_consecutive_motions(B, C)), None)


# ----------------------------------------------------------------------------------------------
# FN: Dornaika & Horaud 1998 (AX=ZB, Frobenius norms)
# ----------------------------------------------------------------------------------------------


def _orthonormality_residual(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``vec(R R^T - I)`` (9,) of a free (3, 3) matrix and its (9, 9) Jacobian w.r.t. ``vec(R)`` (row-major)."""
    eye = np.eye(3)
    # d(R R^T)_ij / dR_ab = delta_ia R_jb + R_ib delta_ja
    J = np.einsum("ia,jb->ijab", eye, R) + np.einsum("ja,ib->ijab", eye, R)
    return (R @ R.T - eye).reshape(9), J.reshape(9, 9)


def _fn_problem(
    R_A: np.ndarray,
    t_A: np.ndarray,
    R_B: np.ndarray,
    t_B: np.ndarray,
    lambda1: float,
    lambda2: float,
    lambda_orth: float,
) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]:
    """Residual and Jacobian functions of FN in x = [vec R_X (9), t_X (3), vec R_Z (9), t_Z (3)].

    Residual rows: ``sqrt(l1) vec(R_A R_X - R_Z R_B)`` (9 per station), ``sqrt(l2) (R_A t_X + t_A - R_Z
    t_B - t_Z)`` (3 per station), ``sqrt(l3) vec(R_X R_X^T - I)``, ``sqrt(l4) vec(R_Z R_Z^T - I)``.
    """
    N = len(R_A)
    eye = np.eye(3)
    s1, s2, s3 = np.sqrt(lambda1), np.sqrt(lambda2), np.sqrt(lambda_orth)
    # Constant blocks of the Jacobian (the problem is bilinear in the station data).
    J_rot_X = np.einsum("nik,jl->nijkl", R_A, eye).reshape(9 * N, 9)  # d vec(R_A R_X) / d vec(R_X)
    J_rot_Z = -np.einsum("ik,nlj->nijkl", eye, R_B).reshape(9 * N, 9)  # d vec(-R_Z R_B) / d vec(R_Z)
    J_tra_tX = R_A.reshape(3 * N, 3)
    J_tra_Z = -np.einsum("ik,nl->nikl", eye, t_B).reshape(3 * N, 9)  # d(-R_Z t_B) / d vec(R_Z)
    J_tra_tZ = -np.tile(eye, (N, 1))

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return x[0:9].reshape(3, 3), x[9:12], x[12:21].reshape(3, 3), x[21:24]

    def residual(x: np.ndarray) -> np.ndarray:
        R_X, t_X, R_Z, t_Z = unpack(x)
        rot = (R_A @ R_X - R_Z @ R_B).reshape(-1)
        tra = (t_A + R_A @ t_X - t_B @ R_Z.T - t_Z).reshape(-1)
        return np.concatenate(
            [s1 * rot, s2 * tra, s3 * _orthonormality_residual(R_X)[0], s3 * _orthonormality_residual(R_Z)[0]]
        )

    def jacobian(x: np.ndarray) -> np.ndarray:
        R_X, _, R_Z, _ = unpack(x)
        J = np.zeros((12 * N + 18, 24))
        J[: 9 * N, 0:9] = s1 * J_rot_X
        J[: 9 * N, 12:21] = s1 * J_rot_Z
        J[9 * N : 12 * N, 9:12] = s2 * J_tra_tX
        J[9 * N : 12 * N, 12:21] = s2 * J_tra_Z
        J[9 * N : 12 * N, 21:24] = s2 * J_tra_tZ
        J[12 * N : 12 * N + 9, 0:9] = s3 * _orthonormality_residual(R_X)[1]
        J[12 * N + 9 :, 12:21] = s3 * _orthonormality_residual(R_Z)[1]
        return J

    return residual, jacobian


def FN(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: Optional[float] = None) -> MethodResult:
    """"FN": Dornaika & Horaud's nonlinear minimisation of Frobenius norms within AX = ZB.

    In the paper's form (Strobl & Hirzinger 2006, Sec. III-c, eq. (1)) ``A_i X = Z B_i`` with
    ``A_i = target_T_cam[i]`` (0T^c), ``X = cam_T_tcp`` (cT^t), ``Z = target_T_base`` (0T^b),
    ``B_i = base_T_tcp[i]`` (bT^t): both sides are ``target_T_tcp`` of station i, predicted through the
    camera and through the robot. Over free 3x3 matrices ``R_X, R_Z`` and translations ``t_X, t_Z``
    [m] it minimises::

        lambda1 sum_i ||R_A R_X - R_Z R_B||_F^2 + lambda2 sum_i ||R_A t_X + t_A - R_Z t_B - t_Z||^2
        + lambda3 ||R_X R_X^T - I||_F^2 + lambda4 ||R_Z R_Z^T - I||_F^2,   lambda3 = lambda4 = 1e6

    so the translation residual is the tcp position mismatch in the target frame [m]. Minimised by
    :func:`_levenberg_marquardt` (analytic Jacobian, 24 unknowns) from :func:`LI`'s solution; at the
    end ``R_X`` and ``R_Z`` are projected onto SO(3) (nearest rotation, SVD; the penalties keep them
    within ~1e-6 of it, so this changes the cost negligibly) with the translations kept, and the result
    is inverted into ``tcp_T_cam`` and ``base_T_target``.

    Weighting: ``lambda1 = 1, lambda2 = 1 / ratio^2``; ``ratio=None`` is the paper's ``lambda1 =
    lambda2 = 1`` (ratio 1 m/rad). Note that ``||R~ - R^||_F^2 = 8 sin^2(theta/2) ~ 2 theta^2``, so a
    given ratio here weights like ``ratio / sqrt(2)`` of :func:`SE`.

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
    ratio = _check_ratio(ratio, "FN")
    ratio = 1.0 if ratio is None else ratio
    B, C = _stations(base_T_tcp, cam_T_target)
    X0, Z0 = initialization.linear_axzb(B, se3_inv(C))  # tcp_T_cam, base_T_target
    A = se3_inv(C)  # A_i = target_T_cam[i]
    X0, Z0 = se3_inv(X0), se3_inv(Z0)  # cam_T_tcp, target_T_base
    x0 = np.concatenate([X0[:3, :3].reshape(-1), X0[:3, 3], Z0[:3, :3].reshape(-1), Z0[:3, 3]])
    residual, jacobian = _fn_problem(
        A[:, :3, :3], A[:, :3, 3], B[:, :3, :3], B[:, :3, 3], 1.0, 1.0 / ratio**2, FN_ORTHONORMALITY_WEIGHT
    )
    x = _levenberg_marquardt(residual, x0, jacobian)
    cam_T_tcp = se3(initialization._project_to_so3(x[0:9].reshape(3, 3)), x[9:12])
    target_T_base = se3(initialization._project_to_so3(x[12:21].reshape(3, 3)), x[21:24])
    return MethodResult(se3_inv(cam_T_tcp), se3_inv(target_T_base), ratio)


# ----------------------------------------------------------------------------------------------
# nl: Horaud & Dornaika 1995 (AX=XB, quaternion + translation)
# ----------------------------------------------------------------------------------------------


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``q * v * q^*`` (M, 3) for a free quaternion q (4,) ``[x, y, z, w]`` and vectors v (M, 3), and its
    Jacobian (M, 3, 4) w.r.t. q. For |q| = 1 it is the rotation of v; in general ``|q|^2 R(q/|q|) v``.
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
    v: np.ndarray,
    v_prime: np.ndarray,
    t_A: np.ndarray,
    R_B: np.ndarray,
    t_B: np.ndarray,
    lambda1: float,
    lambda2: float,
    lambda_unit: float,
) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]:
    """Residual and Jacobian functions of nl in x = [q (4, [x, y, z, w]), t (3)].

    Residual rows: ``sqrt(l1) (v'_i - q v_i q^*)`` (3 per axis pair), ``sqrt(l2) (q t_A_i q^* - (R_B_i
    - I) t - t_B_i)`` (3 per motion), ``sqrt(l) (1 - q.q)``.
    """
    s1, s2, s3 = np.sqrt(lambda1), np.sqrt(lambda2), np.sqrt(lambda_unit)
    RB_minus_I = R_B - np.eye(3)
    M_rot, M = len(v), len(t_A)

    def residual(x: np.ndarray) -> np.ndarray:
        q, t = x[:4], x[4:]
        rot = v_prime - _quat_rotate(q, v)[0]
        tra = _quat_rotate(q, t_A)[0] - RB_minus_I @ t - t_B
        return np.concatenate([s1 * rot.reshape(-1), s2 * tra.reshape(-1), [s3 * (1.0 - q @ q)]])

    def jacobian(x: np.ndarray) -> np.ndarray:
        q = x[:4]
        J = np.zeros((3 * M_rot + 3 * M + 1, 7))
        J[: 3 * M_rot, :4] = -s1 * _quat_rotate(q, v)[1].reshape(-1, 4)
        J[3 * M_rot : 3 * (M_rot + M), :4] = s2 * _quat_rotate(q, t_A)[1].reshape(-1, 4)
        J[3 * M_rot : 3 * (M_rot + M), 4:] = -s2 * RB_minus_I.reshape(-1, 3)
        J[-1, :4] = -2.0 * s3 * q
        return J

    return residual, jacobian


@dataclass(frozen=True)
class _NlData:
    """The consecutive motions and their rotation axes as nl uses them, and its start ``cam_T_tcp``."""

    tcp_motions: np.ndarray  # (M, 4, 4) A_i = tcp_i_T_tcp_{i+1}
    cam_motions: np.ndarray  # (M, 4, 4) B_i = cam_i_T_cam_{i+1}
    cam_T_tcp_0: np.ndarray  # (4, 4) start, from Park-Martin
    v: np.ndarray  # (K, 3) unit axes of the tcp motions kept in the axis term
    v_prime: np.ndarray  # (K, 3) unit axes of the matching camera motions

    def problem(self, lambda2: float) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]:
        """nl's residual and Jacobian functions with ``lambda1 = 1`` and the given ``lambda2``."""
        A, B = self.tcp_motions, self.cam_motions
        return _nl_problem(
            self.v, self.v_prime, A[:, :3, 3], B[:, :3, :3], B[:, :3, 3], 1.0, lambda2, NL_UNIT_QUATERNION_WEIGHT
        )

    def x0(self) -> np.ndarray:
        """The start ``[q (4, [x, y, z, w]), t (3)]`` of ``cam_T_tcp``."""
        return np.concatenate([matrix_to_quat_xyzw(self.cam_T_tcp_0[:3, :3]), self.cam_T_tcp_0[:3, 3]])


def _nl_data(B: np.ndarray, C: np.ndarray) -> _NlData:
    """:class:`_NlData` of checked stations: motions, Park-Martin start, sign-consistent axes."""
    tcp_motions, cam_motions = _consecutive_motions(B, C)
    X0 = se3_inv(initialization.park_martin(tcp_motions, cam_motions))  # cam_T_tcp
    v, angle_a = _rotation_axes(tcp_motions[:, :3, :3])
    v_prime, angle_b = _rotation_axes(cam_motions[:, :3, :3])
    # v'_i = R_X v_i: the angle-in-[0, pi] signs agree except near pi, where the start decides.
    v_prime = v_prime * np.where(np.sum(v_prime * (v @ X0[:3, :3].T), axis=1) < 0, -1.0, 1.0)[:, None]
    keep = (angle_a > NL_MIN_AXIS_ANGLE_RAD) & (angle_b > NL_MIN_AXIS_ANGLE_RAD)
    return _NlData(tcp_motions, cam_motions, X0, v[keep], v_prime[keep])


def _nl_policy(data: _NlData) -> float:
    """The paper's nl weighting (see :func:`nl_policy_ratio`) from prepared :class:`_NlData`."""
    residual, _ = data.problem(1.0)
    r = residual(data.x0())
    k, m = len(data.v), len(data.tcp_motions)
    rms_rot = float(np.sqrt(np.mean(r[: 3 * k] ** 2))) if k else 0.0
    rms_tra = float(np.sqrt(np.mean(r[3 * k : 3 * (k + m)] ** 2)))
    length = float(np.mean(np.linalg.norm(data.cam_motions[:, :3, 3], axis=1)))
    if not length > 0:
        raise ValueError("nl: the camera does not move between stations; the weighting is undefined")
    if min(rms_rot, rms_tra / length) <= NL_EXACT_RESIDUAL:
        return length  # (near) exact data: every weighting gives the same solution
    return rms_tra / rms_rot


def nl_policy_ratio(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> float:
    """nl's default weighting ratio ``s`` [m] (``lambda1 = 1, lambda2 = 1 / s^2``), the paper's policy.

    The paper's policy for nl (Sec. IV) "aims simply at bringing both translational (Euclidean
    distances) and rotational (quaternion distances) errors to the same order of magnitude". Here,
    concretely: ``s = RMS_i |q t_A_i q^* - (R_B_i - I) t - t_B_i| / RMS_i |v'_i - q v_i q^*|``, both
    residuals of nl's cost evaluated once at its start (Park-Martin's solution), so that both terms
    enter the weighted cost with errors of the same size. It uses the data only (no noise level is
    assumed) and is scale-covariant (metres or millimetres give the same solution). When either RMS is
    at round-off level (below :data:`NL_EXACT_RESIDUAL`, the translation one relative to the motion
    length), the data are exact, any weighting gives the same solution, and ``s`` falls back to the
    mean translation length of the camera motions ``mean_i |t_B_i|``.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].

    Returns:
        ``s`` [m/rad] (> 0).

    Raises:
        ValueError: bad input.
    """
    return _nl_policy(_nl_data(*_stations(base_T_tcp, cam_T_target)))


def nl(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: Optional[float] = None) -> MethodResult:
    """"nl": Horaud & Dornaika's nonlinear minimisation within AX = XB, with the paper's weighting policy.

    In the paper's form (Strobl & Hirzinger 2006, Sec. III-b) the unknown is ``X = cam_T_tcp`` (cT^t),
    rotation as a free quaternion q [x, y, z, w] and translation t [m]; per consecutive motion i the tcp
    motion ``A_i = tcp_i_T_tcp_{i+1}`` and the camera motion ``B_i = cam_i_T_cam_{i+1}`` satisfy
    ``B_i X = X A_i``. It minimises::

        lambda1 sum_i ||v'_i - q v_i q^*||^2 + lambda2 sum_i ||q t_A_i q^* - (R_B_i - I) t - t_B_i||^2
        + lambda (1 - q.q)^2,   lambda = 2e6

    where ``v_i`` and ``v'_i`` are the unit rotation axes (eigenvectors of eigenvalue 1) of ``R_A_i`` and
    ``R_B_i``, signed by the rotation angle in [0, pi] and, where that is ambiguous (near pi), made to
    agree with the start ``R(q_0) v_i``; motions with angle below :data:`NL_MIN_AXIS_ANGLE_RAD` are left
    out of the axis term (undefined axis). The translation residual is expressed in the camera frame.
    Minimised by :func:`_levenberg_marquardt` (analytic Jacobian, 7 unknowns) from
    :func:`gtsam_handeye.initialization.park_martin`; the result's q is normalised and ``X`` inverted.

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
        the stations.

    Raises:
        ValueError: bad input or a non-positive / non-finite ratio.
    """
    ratio = _check_ratio(ratio, "nl")
    B, C = _stations(base_T_tcp, cam_T_target)
    data = _nl_data(B, C)
    if ratio is None:
        ratio = _nl_policy(data)
    residual, jacobian = data.problem(1.0 / ratio**2)
    x = _levenberg_marquardt(residual, data.x0(), jacobian)
    cam_T_tcp = se3(quat_xyzw_to_matrix(x[:4]), x[4:])
    return _axxb_result(B, C, se3_inv(cam_T_tcp), ratio)


# ----------------------------------------------------------------------------------------------
# Registry
# ----------------------------------------------------------------------------------------------

#: The seven methods by the paper's names, in the paper's order (Figs. 3-7, Table I).
METHODS: dict[str, Method] = {"SE": SE, "FN": FN, "LI": LI, "se": se, "nl": nl, "dq": dq, "li": li}
#: The methods with a rotation/translation weighting (they accept a ``ratio``).
WEIGHTED: frozenset[str] = frozenset({"SE", "se", "FN", "nl"})
#: Formulation of each method: "AX=ZB" (stations, estimates base_T_target jointly) or "AX=XB" (motions).
FORMULATION: dict[str, str] = {
    "SE": "AX=ZB", "FN": "AX=ZB", "LI": "AX=ZB", "se": "AX=XB", "nl": "AX=XB", "dq": "AX=XB", "li": "AX=XB",
}

__all__ = [
    "FN",
    "FORMULATION",
    "LI",
    "METHODS",
    "MethodResult",
    "SE",
    "WEIGHTED",
    "dq",
    "li",
    "nl",
    "nl_policy_ratio",
    "se",
]
