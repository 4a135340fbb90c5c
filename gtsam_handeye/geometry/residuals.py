"""The paper's error metric on SE(3) as pure residual functions with analytic Jacobians.

Frames: see docs/frames.md (``mounted`` = the sensor frame the tcp carries, ``fixed`` = the frame fixed
in the base; eye-in-hand: cam and target). The model predicts the robot reading and compares it with
the measured one (Sec. III):

    AX=ZB, station i:  predicted  base_T~tcp = base_T_fixed @ fixed_T_mounted[i] @ inv(tcp_T_mounted)
    AX=XB, motion i-j: predicted  tcp_i_T~tcp_j = tcp_T_mounted @ mounted_i_T_mounted_j @ inv(tcp_T_mounted)

For predicted P = (R~, t~) and measured M = (R^, t^):

    theta  = |Log(R~^T R^)|                                   rotation error [rad]        (Sec. III-A)
    a      = R~^T (t^ - t~)      |a| = |t^ - t~|              translation residual in S_B
    b      = R~ (t'^ - t'~)      |b| = |t'^ - t'~|, t' = -R^T t, the residual in S_T   (Sec. III-B)
    O_tra  = (|a| + |b|) / 2                                  translation error [m]

Residual vector (9,), rotation first, so that with per-row sigmas ``[s_rot]*3 + [s_tra]*6``

    r = [Log(R~^T R^) (3); w_a a (3); w_b b (3)],  w_a = sqrt(s/(4|a|)),  w_b = sqrt(s/(4|b|)),  s = |a|+|b|

has ``|r_rot|^2 = theta^2`` and ``|r_tra|^2 = w_a^2|a|^2 + w_b^2|b|^2 = s^2/4 = O_tra^2`` *exactly*, so a
factor's whitened squared norm is the paper's ``O_i = theta^2/s_rot^2 + O_tra^2/s_tra^2``. The weights
are functions of the pose (their derivatives are part of the Jacobian), so the least-squares gradient
``J^T r`` is the exact gradient of ``O_i / 2`` and Gauss-Newton / Levenberg-Marquardt converge to the exact
minimum of the paper's cost. ``metric="rms"`` gives the smooth alternative ``w_a = w_b = 1/sqrt(2)``
(``(|a|^2 + |b|^2)/2``, the mean of squares, *not* the paper's metric), useful as a warm start.

Jacobians are with respect to GTSAM's right perturbation ``T * Exp(xi)``, ``xi = [omega; v]`` of each
argument, shape (9, 6) per residual.

Every function is vectorised: measurements may be one pose (4, 4) or a stack (N, 4, 4); the residuals
then have shape (N, 9) and each Jacobian (N, 9, 6). The unknowns (hand-eye, robot-world) are single
poses (4, 4), shared by all N residuals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtsam_handeye.geometry.poses import adjoint, se3_inv, skew

RESIDUAL_DIM = 9
#: "paper": the paper's exact metric (9 rows); "rms": its smooth mean of squares (9 rows); "gaussian":
#: the residual pose's rotation vector and translation in the measured frame's axes (6 rows), the
#: tangent in which a Gaussian noise model with a per-station covariance is written.
METRICS = ("paper", "rms", "gaussian")
#: Rows of one station's or motion's residual per metric.
METRIC_ROWS = {"paper": 9, "rms": 9, "gaussian": 6}

_I3 = np.eye(3)
_SQRT_HALF = float(np.sqrt(0.5))
# Below this length [m] a translation residual counts as zero (guards 0/0 in the weights).
_TINY = 1e-15


def _stack(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    return T[None] if T.ndim == 2 else T


# (row, column) of the entries of R - R^T that hold the rotation axis (times 2 sin theta).
_AXIS_A, _AXIS_B = (2, 0, 1), (1, 2, 0)


def _so3_log_and_left_inverse_jacobian(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation vectors phi (N, 3), norm in [0, pi], of R (N, 3, 3) and Jl^-1(phi) (N, 3, 3).

    ``Log(Exp(d) R) ~= phi + Jl^-1(phi) d`` for small d.
    """
    cos_theta = np.minimum(np.maximum((R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0) * 0.5, -1.0), 1.0)
    theta = np.arccos(cos_theta)
    w = R[:, _AXIS_A, _AXIS_B] - R[:, _AXIS_B, _AXIS_A]  # (R21 - R12, R02 - R20, R10 - R01)
    sin_theta = np.sin(theta)
    if theta.min() >= 1e-4 and np.pi - theta.max() >= 1e-3:  # the usual case: the closed forms everywhere
        phi = w * (theta / (2.0 * sin_theta))[:, None]
        c = 1.0 / theta**2 - (1.0 + cos_theta) / (2.0 * theta * sin_theta)
        K = skew(phi)
        return phi, _I3 - 0.5 * K + c[:, None, None] * (K @ K)
    small = theta < 1e-4
    near_pi = np.pi - theta < 1e-3
    regular = ~(small | near_pi)
    scale = np.empty_like(theta)
    scale[small] = 0.5 * (1.0 + theta[small] ** 2 / 6.0)
    scale[~small] = theta[~small] / (2.0 * np.where(near_pi[~small], 1.0, sin_theta[~small]))
    phi = w * scale[:, None]
    for n in np.flatnonzero(near_pi):
        # The antisymmetric part vanishes at pi: take the axis from the symmetric part.
        B = 0.5 * (R[n] + R[n].T) + 0.5 * (1.0 - cos_theta[n]) * _I3
        k = int(np.argmax(np.diag(B)))
        axis = B[:, k] / np.linalg.norm(B[:, k])
        phi[n] = theta[n] * (axis if axis @ w[n] >= 0 else -axis)
    c = np.full_like(theta, 1.0 / 12.0)
    c[small] += theta[small] ** 2 / 720.0
    c[regular] = 1.0 / theta[regular] ** 2 - (1.0 + cos_theta[regular]) / (2.0 * theta[regular] * sin_theta[regular])
    c[near_pi] = 1.0 / theta[near_pi] ** 2
    K = skew(phi)
    return phi, _I3 - 0.5 * K + c[:, None, None] * (K @ K)


def metric_residual(
    base_T_tcp_predicted: np.ndarray,
    base_T_tcp_measured: np.ndarray,
    jacobian: bool = False,
    metric: str = "paper",
) -> tuple[np.ndarray, np.ndarray | None]:
    """The paper's residual between predicted and measured poses of the same frame.

    Written for the robot reading ``base_T_tcp`` (AX=ZB); it is the same function for a tcp motion
    ``tcp_i_T_tcp_j`` (AX=XB), with "base" then meaning the tcp frame at station i.

    Args:
        base_T_tcp_predicted: P (N, 4, 4) or (4, 4), the model's prediction [m].
        base_T_tcp_measured: M, same shape, the measurement [m].
        jacobian: also return d r / d xi_P for P <- P * Exp(xi_P).
        metric: "paper" (exact O_tra, the default), "rms" (smooth mean of squares; not the paper's) or
            "gaussian" (``[phi; a]``: the rotation vector and the translation of ``inv(P) @ M``, 6 rows).

    Returns:
        ``(r, J)``: r (N, 9) = [rotation vector (rad); weighted translation residuals (m)] (N, 6 for
        "gaussian"); J (N, rows, 6) or None. Shapes lose the leading N when the inputs were single poses.
    """
    single = np.ndim(base_T_tcp_predicted) == 2
    P, M = _stack(base_T_tcp_predicted), _stack(base_T_tcp_measured)
    RP, tP, RM, tM = P[:, :3, :3], P[:, :3, 3], M[:, :3, :3], M[:, :3, 3]
    RPt = np.swapaxes(RP, 1, 2)
    phi, Jl_inv = _so3_log_and_left_inverse_jacobian(RPt @ RM)  # rotation of E = inv(P) @ M
    a = (RPt @ (tM - tP)[:, :, None])[:, :, 0]  # translation of E: |a| = |t^ - t~|
    n = len(P)
    if metric == "gaussian":
        r = np.concatenate((phi, a), axis=1)
        if not jacobian:
            return (r[0], None) if single else (r, None)
        J = np.zeros((n, 6, 6))
        J[:, :3, :3] = -Jl_inv
        J[:, 3:, :3] = skew(a)
        J[:, 3:, 3:] = -_I3
        return (r[0], J[0]) if single else (r, J)
    u = (np.swapaxes(RM, 1, 2) @ tM[:, :, None])[:, :, 0]  # -t'^: the base origin seen from measured tcp
    b = tP - (RP @ u[:, :, None])[:, :, 0]  # translation of G = P @ inv(M): R~ (t'^ - t'~)
    if metric == "rms":
        wa = wb = np.full(n, _SQRT_HALF)
    elif metric == "paper":
        na = np.maximum(np.sqrt(np.einsum("ni,ni->n", a, a)), _TINY)
        nb = np.maximum(np.sqrt(np.einsum("ni,ni->n", b, b)), _TINY)
        wa, wb = 0.5 * np.sqrt(1.0 + nb / na), 0.5 * np.sqrt(1.0 + na / nb)
    else:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    r = np.concatenate((phi, wa[:, None] * a, wb[:, None] * b), axis=1)
    if not jacobian:
        return (r[0], None) if single else (r, None)

    # Derivatives of phi, a, b with respect to xi_P = [dw; dv]:
    #   phi: -Jl^-1(phi) dw;   a: [a]x dw - dv;   b: R~ ([u]x dw + dv).
    Da = np.zeros((n, 3, 6))
    Da[:, :, :3] = skew(a)
    Da[:, :, 3:] = -_I3
    Db = np.empty((n, 3, 6))
    Db[:, :, :3] = RP @ skew(u)
    Db[:, :, 3:] = RP
    J = np.zeros((n, RESIDUAL_DIM, 6))
    J[:, :3, :3] = -Jl_inv
    J[:, 3:6] = wa[:, None, None] * Da
    J[:, 6:9] = wb[:, None, None] * Db
    if metric == "paper":
        # Weights' own derivatives: w_a = sqrt(1 + nb/na)/2  =>  dw_a = d(nb/na) / (8 w_a).
        live = (na > _TINY) & (nb > _TINY)
        dna = np.einsum("ni,nij->nj", a / na[:, None], Da)
        dnb = np.einsum("ni,nij->nj", b / nb[:, None], Db)
        dwa = (dnb / na[:, None] - (nb / na**2)[:, None] * dna) / (8.0 * wa[:, None])
        dwb = (dna / nb[:, None] - (na / nb**2)[:, None] * dnb) / (8.0 * wb[:, None])
        J[:, 3:6] += live[:, None, None] * a[:, :, None] * dwa[:, None, :]
        J[:, 6:9] += live[:, None, None] * b[:, :, None] * dwb[:, None, :]
    return (r[0], J[0]) if single else (r, J)


def metric_errors(base_T_tcp_predicted: np.ndarray, base_T_tcp_measured: np.ndarray) -> np.ndarray:
    """The paper's two error metrics between predicted and measured poses.

    Args:
        base_T_tcp_predicted: P (N, 4, 4) or (4, 4) [m].
        base_T_tcp_measured: M, same shape [m].

    Returns:
        (N, 2) array (or (2,) for single poses) of ``[theta (rad), O_tra (m)]``.
    """
    single = np.ndim(base_T_tcp_predicted) == 2
    P, M = _stack(base_T_tcp_predicted), _stack(base_T_tcp_measured)
    E, G = se3_inv(P) @ M, P @ se3_inv(M)
    RE = E[:, :3, :3]
    cos_theta = (np.trace(RE, axis1=1, axis2=2) - 1.0) * 0.5
    sin_theta = 0.5 * np.linalg.norm(
        np.stack((RE[:, 2, 1] - RE[:, 1, 2], RE[:, 0, 2] - RE[:, 2, 0], RE[:, 1, 0] - RE[:, 0, 1]), axis=1), axis=1
    )
    theta = np.arctan2(sin_theta, cos_theta)
    o_tra = 0.5 * (np.linalg.norm(E[:, :3, 3], axis=1) + np.linalg.norm(G[:, :3, 3], axis=1))
    out = np.stack((theta, o_tra), axis=1)
    return out[0] if single else out


# --------------------------------------------------------------------------------------------------
# AX=ZB: stations.


def predict_base_T_tcp(tcp_T_mounted: np.ndarray, base_T_fixed: np.ndarray, fixed_T_mounted: np.ndarray) -> np.ndarray:
    """Predicted robot readings ``base_T_fixed @ fixed_T_mounted @ inv(tcp_T_mounted)``, (4, 4) or (N, 4, 4).

    Args:
        tcp_T_mounted: hand-eye (4, 4) [m] (eye-in-hand ``tcp_T_cam``).
        base_T_fixed: robot-world (4, 4) [m] (eye-in-hand ``base_T_target``).
        fixed_T_mounted: the sensor's poses (4, 4) or (N, 4, 4) [m] (eye-in-hand ``target_T_cam``).
    """
    return base_T_fixed @ np.asarray(fixed_T_mounted, dtype=float) @ se3_inv(tcp_T_mounted)


def station_residual(
    tcp_T_mounted: np.ndarray,
    base_T_fixed: np.ndarray,
    base_T_tcp: np.ndarray,
    fixed_T_mounted: np.ndarray,
    jacobians: bool = False,
    metric: str = "paper",
) -> tuple[np.ndarray, list[np.ndarray] | None]:
    """Residuals of AX=ZB stations: measured ``base_T_tcp`` against the loop through the sensor.

    Loop ``base_T_tcp @ tcp_T_mounted = base_T_fixed @ fixed_T_mounted`` (eye-in-hand: mounted = cam,
    fixed = target; eye-to-hand: mounted = target, fixed = cam).

    Args:
        tcp_T_mounted: hand-eye (4, 4) [m], variable.
        base_T_fixed: robot-world (4, 4) [m], variable.
        base_T_tcp: measured robot readings, (4, 4) or (N, 4, 4) [m].
        fixed_T_mounted: the sensor's poses, same shape as ``base_T_tcp`` [m]; measured or variable.
        jacobians: also return the Jacobians.
        metric: "paper" or "rms", see :func:`metric_residual`.

    Returns:
        ``(r, [H_tcp_T_mounted, H_base_T_fixed, H_fixed_T_mounted])`` with r (N, 9), each H (N, 9, 6) (no
        leading N for single poses); or ``(r, None)``.
    """
    tcp_T_mounted = np.asarray(tcp_T_mounted, dtype=float)
    if metric == "gaussian" and np.ndim(base_T_fixed) == 2:  # the fast form takes one robot-world pose
        single = np.ndim(base_T_tcp) == 2
        r, H = gaussian_station_residual(tcp_T_mounted, base_T_fixed, Stations.of(base_T_tcp, fixed_T_mounted),
                                         jacobians)
        if single:
            return r[0], None if H is None else [h[0] for h in H]
        return r, H
    base_T_tcp_predicted = predict_base_T_tcp(tcp_T_mounted, base_T_fixed, fixed_T_mounted)
    r, J = metric_residual(base_T_tcp_predicted, base_T_tcp, jacobians, metric)
    if J is None:
        return r, None
    # P = Z B inv(X):  xi_P = Ad(X inv(B)) xi_Z - Ad(X) xi_X + Ad(X) xi_B.
    J_mounted = J @ adjoint(tcp_T_mounted)
    J_fixed = J @ adjoint(tcp_T_mounted @ se3_inv(fixed_T_mounted))
    return r, [-J_mounted, J_fixed, J_mounted]


@dataclass(frozen=True, eq=False)
class Stations:
    """The measurements of N AX=ZB stations in the layout :func:`gaussian_station_residual` multiplies fastest.

    Pose-free: built once per stack of stations (a term remembers it). Contiguous float arrays, read-only:

    Attributes:
        R_A_t: (3N, 3) the robot rotations transposed, ``R_A[i]^T`` stacked by rows.
        t_A: (N, 3) the robot translations [m].
        R_B: (N, 3, 3) the sensor rotations.
        R_B_t: (N, 3, 3) their transposes.
        R_B_rows: (3N, 3) the same stacked by rows.
        t_B: (N, 3) the sensor translations [m].
        Y_t_rows: (3N, 3) ``(R_B^T [t_B]x)^T = -[t_B]x R_B`` stacked by rows [m].
        u_A: (N, 3) ``R_A^T t_A`` [m] (minus the base origin in the measured tcp frame).
    """

    R_A_t: np.ndarray
    t_A: np.ndarray
    R_B: np.ndarray
    R_B_t: np.ndarray
    R_B_rows: np.ndarray
    t_B: np.ndarray
    Y_t_rows: np.ndarray
    u_A: np.ndarray

    @classmethod
    def of(cls, base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray) -> Stations:
        """The stations of robot readings ``base_T_tcp`` and sensor poses ``fixed_T_mounted``, (N, 4, 4) or (4, 4)."""
        A, B = _stack(base_T_tcp), _stack(fixed_T_mounted)
        R_B = np.ascontiguousarray(B[:, :3, :3])
        t_B = np.ascontiguousarray(B[:, :3, 3])
        t_A = np.ascontiguousarray(A[:, :3, 3])
        parts = (np.ascontiguousarray(np.swapaxes(A[:, :3, :3], 1, 2)).reshape(-1, 3), t_A, R_B,
                 np.ascontiguousarray(np.swapaxes(R_B, 1, 2)), R_B.reshape(-1, 3), t_B,
                 (-skew(t_B) @ R_B).reshape(-1, 3), _transposed_times(A[:, :3, :3], t_A))
        for part in parts:
            part.setflags(write=False)
        return cls(*parts)


def gaussian_station_residual(tcp_T_mounted: np.ndarray, base_T_fixed: np.ndarray, stations: Stations,
                              jacobians: bool, sensor: bool = True) -> tuple[np.ndarray, list[np.ndarray] | None]:
    """:func:`station_residual` with the "gaussian" metric on stations (N,): equal to rounding, faster.

    ``E = inv(P) A = X inv(B) inv(Z) A``: its rotation ``R_E = R_X D``, ``D = R_B^T R_Z^T R_A`` (the one stacked
    product), its translation ``a = R_X R_B^T (R_Z^T (t_A - t_Z) - t_B) + t_X``; a product with X or Z (shared by
    every station) is one matrix product of the stacked rows. The Jacobians are those of :func:`metric_residual`,
    ``J = [[-Jl^-1, 0], [[a]x, -I]]``, times ``Ad(X) = [[R_X, 0], [[t_X]x R_X, R_X]]`` by blocks,
    ``J Ad(X) = [[-Jl^-1 R_X, 0], [[a - t_X]x R_X, -R_X]]``, and that times
    ``Ad(inv(B)) = [[R_B^T, 0], [-R_B^T [t_B]x, R_B^T]]`` for the robot-world pose.

    Args:
        tcp_T_mounted: hand-eye X (4, 4) [m].
        base_T_fixed: robot-world Z (4, 4) [m].
        stations: the measurements (:class:`Stations`).
        jacobians: also return the Jacobians.
        sensor: also return the sensor poses' Jacobian (a variable sensor or a scale; else two Jacobians).

    Returns:
        ``(r (N, 6), [H_tcp_T_mounted, H_base_T_fixed, H_fixed_T_mounted] (N, 6, 6) each)`` (without the last
        unless ``sensor``) or ``(r, None)``.
    """
    X, Z = np.asarray(tcp_T_mounted, dtype=float), np.asarray(base_T_fixed, dtype=float)
    n = len(stations.t_A)
    R_X, t_X = X[:3, :3], X[:3, 3]
    R_E_t, a = _residual_pose(X, Z, stations)
    phi, Jl_inv = _so3_log_and_left_inverse_jacobian(np.swapaxes(R_E_t, 1, 2))
    r = np.concatenate((phi, a), axis=1)
    if not jacobians:
        return r, None
    rows = np.empty((n, 6, 3))
    rows[:, :3] = Jl_inv
    rows[:, 3:] = skew(t_X - a)
    rows = (rows.reshape(-1, 3) @ R_X).reshape(n, 6, 3)  # -[-Jl^-1 R_X; [a - t_X]x R_X], J Ad(X)'s first columns
    H_X = np.empty((n, 6, 6))  # -J Ad(X)
    H_X[:, :, :3] = rows
    H_X[:, :3, 3:] = 0.0
    H_X[:, 3:, 3:] = R_X
    H_Z = np.empty((n, 6, 6))  # J Ad(X) Ad(inv(B))
    H_Z[:, :, :3] = -(rows @ stations.R_B_t)
    H_Z[:, 3:, :3] += np.swapaxes((stations.Y_t_rows @ R_X.T).reshape(n, 3, 3), 1, 2)  # R_X R_B^T [t_B]x
    H_Z[:, :3, 3:] = 0.0
    H_Z[:, 3:, 3:] = -np.swapaxes((stations.R_B_rows @ R_X.T).reshape(n, 3, 3), 1, 2)  # -R_X R_B^T
    return r, [H_X, H_Z, -H_X] if sensor else [H_X, H_Z]


def _residual_pose(X: np.ndarray, Z: np.ndarray, stations: Stations) -> tuple[np.ndarray, np.ndarray]:
    """``(R_E^T (N, 3, 3), a (N, 3))`` of the residual poses ``E = inv(P) A = X inv(B) inv(Z) A`` [m]."""
    n = len(stations.t_A)
    R_X, t_X, R_Z, t_Z = X[:3, :3], X[:3, 3], Z[:3, :3], Z[:3, 3]
    D_t = (stations.R_A_t @ R_Z).reshape(n, 3, 3) @ stations.R_B  # D^T = R_A^T R_Z R_B
    v = _rows(stations.t_A - t_Z, R_Z) - stations.t_B  # R_Z^T (t_A - t_Z) - t_B
    w = _transposed_times(stations.R_B, v)  # R_B^T v
    return (D_t.reshape(-1, 3) @ R_X.T).reshape(n, 3, 3), _rows(w, R_X.T) + t_X  # R_E^T = D^T R_X^T, a = R_X w + t_X


# The stations' fast forms compute each station's rows as they would for that station alone (a term split into
# stations must give its rows to the bit): no product or reduction whose path depends on the number of
# stations (a matrix product of one row takes another BLAS path, einsum's reductions another loop), only
# elementwise arithmetic and products of a fixed size per station (stacked, or rows times a shared 3x3).


def _rows(v: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``v @ R`` (N, 3) for vectors v (N, 3) and one R (3, 3), elementwise."""
    return v[:, 0, None] * R[0] + v[:, 1, None] * R[1] + v[:, 2, None] * R[2]


def _times(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R_i v_i`` (N, 3) for R (N, 3, 3) and v (N, 3), elementwise."""
    return R[:, :, 0] * v[:, 0, None] + R[:, :, 1] * v[:, 1, None] + R[:, :, 2] * v[:, 2, None]


def _transposed_times(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R_i^T v_i`` (N, 3) for R (N, 3, 3) and v (N, 3), elementwise."""
    return R[:, 0, :] * v[:, 0, None] + R[:, 1, :] * v[:, 1, None] + R[:, 2, :] * v[:, 2, None]


def _norms(v: np.ndarray) -> np.ndarray:
    """``|v_i|`` (N,) of vectors (N, 3), elementwise."""
    return np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])


def station_errors(tcp_T_mounted: np.ndarray, base_T_fixed: np.ndarray, stations: Stations) -> np.ndarray:
    """:func:`metric_errors` (N, 2) ``[theta (rad), O_tra (m)]`` of AX=ZB stations, equal to rounding, faster.

    theta and ``|a|`` from the residual pose E (as :func:`gaussian_station_residual`); ``b``, the translation
    of ``P inv(A)``, is ``R_Z (t_B - R_B R_X^T (t_X + R_A^T t_A)) + t_Z``.
    """
    X, Z = np.asarray(tcp_T_mounted, dtype=float), np.asarray(base_T_fixed, dtype=float)
    R_X, t_X, R_Z, t_Z = X[:3, :3], X[:3, 3], Z[:3, :3], Z[:3, 3]
    R_E_t, a = _residual_pose(X, Z, stations)
    b = _rows(stations.t_B - _times(stations.R_B, _rows(stations.u_A + t_X, R_X)), R_Z.T) + t_Z
    cos_theta = (R_E_t[:, 0, 0] + R_E_t[:, 1, 1] + R_E_t[:, 2, 2] - 1.0) * 0.5
    w = R_E_t[:, _AXIS_B, _AXIS_A] - R_E_t[:, _AXIS_A, _AXIS_B]  # the axis of R_E = swapped R_E^T
    theta = np.arctan2(0.5 * _norms(w), cos_theta)
    o_tra = 0.5 * (_norms(a) + _norms(b))
    return np.stack((theta, o_tra), axis=1)


# --------------------------------------------------------------------------------------------------
# AX=XB: motions.


def predict_tcp_motion(tcp_T_mounted: np.ndarray, mounted_i_T_mounted_j: np.ndarray) -> np.ndarray:
    """Predicted tcp motions ``tcp_T_mounted @ mounted_i_T_mounted_j @ inv(tcp_T_mounted)``, (4, 4) or (N, 4, 4)."""
    tcp_T_mounted = np.asarray(tcp_T_mounted, dtype=float)
    return tcp_T_mounted @ np.asarray(mounted_i_T_mounted_j, dtype=float) @ se3_inv(tcp_T_mounted)


def motion_residual(
    tcp_T_mounted: np.ndarray,
    tcp_i_T_tcp_j: np.ndarray,
    mounted_i_T_mounted_j: np.ndarray,
    jacobians: bool = False,
    metric: str = "paper",
) -> tuple[np.ndarray, list[np.ndarray] | None]:
    """Residuals of AX=XB motions: measured tcp motions against the sensor's motions seen through the hand-eye.

    Args:
        tcp_T_mounted: hand-eye (4, 4) [m], variable (eye-in-hand ``tcp_T_cam``).
        tcp_i_T_tcp_j: measured tcp motions (4, 4) or (N, 4, 4) [m], ``inv(base_T_tcp[i]) @ base_T_tcp[j]``.
        mounted_i_T_mounted_j: the sensor's motions, same shape [m] (eye-in-hand
            ``cam_T_target[i] @ inv(cam_T_target[j])``; eye-to-hand ``inv(cam_T_target[i]) @ cam_T_target[j]``).
        jacobians: also return the Jacobian.
        metric: "paper" or "rms".

    Returns:
        ``(r, [H_tcp_T_mounted])``, r (N, 9), H (N, 9, 6) (no leading N for single poses); or ``(r, None)``.
    """
    tcp_T_mounted = np.asarray(tcp_T_mounted, dtype=float)
    mounted_i_T_mounted_j = np.asarray(mounted_i_T_mounted_j, dtype=float)
    predicted = predict_tcp_motion(tcp_T_mounted, mounted_i_T_mounted_j)
    r, J = metric_residual(predicted, tcp_i_T_tcp_j, jacobians, metric)
    if J is None:
        return r, None
    # P = X B inv(X):  xi_P = (Ad(X inv(B)) - Ad(X)) xi_X.
    return r, [J @ (adjoint(tcp_T_mounted @ se3_inv(mounted_i_T_mounted_j)) - adjoint(tcp_T_mounted))]


def motion_residual_with_cameras(
    tcp_T_mounted: np.ndarray,
    tcp_i_T_tcp_j: np.ndarray,
    fixed_T_mounted_i: np.ndarray,
    fixed_T_mounted_j: np.ndarray,
    jacobians: bool = False,
    metric: str = "paper",
) -> tuple[np.ndarray, list[np.ndarray] | None]:
    """AX=XB residual with the two sensor poses as variables (e.g. visual-odometry camera poses).

    The sensor motion is ``mounted_i_T_mounted_j = inv(fixed_T_mounted_i) @ fixed_T_mounted_j`` for any
    frame fixed while the robot moves (the target, or a visual-odometry map). Shapes as
    :func:`motion_residual`.

    Returns:
        ``(r, [H_tcp_T_mounted, H_fixed_T_mounted_i, H_fixed_T_mounted_j])``; or ``(r, None)``.
    """
    tcp_T_mounted = np.asarray(tcp_T_mounted, dtype=float)
    mounted_i_T_mounted_j = se3_inv(fixed_T_mounted_i) @ fixed_T_mounted_j
    predicted = predict_tcp_motion(tcp_T_mounted, mounted_i_T_mounted_j)
    r, J = metric_residual(predicted, tcp_i_T_tcp_j, jacobians, metric)
    if J is None:
        return r, None
    # xi_P = (Ad(X inv(B)) - Ad(X)) xi_X - Ad(X inv(B)) xi_i + Ad(X) xi_j.
    J_i = J @ adjoint(tcp_T_mounted @ se3_inv(mounted_i_T_mounted_j))
    J_j = J @ adjoint(tcp_T_mounted)
    return r, [J_i - J_j, -J_i, J_j]


# --------------------------------------------------------------------------------------------------
# A sensor known up to scale (monocular visual odometry): its translations times the scale s.


def scale_translations(poses: np.ndarray, scale: float) -> np.ndarray:
    """A new stack (N, 4, 4) (or (4, 4)) of ``poses`` with their translations times ``scale`` [m per sensor unit]."""
    out = np.array(poses, dtype=float)
    out[..., :3, 3] *= scale
    return out


def scale_jacobian(H_pose: np.ndarray, poses_unscaled: np.ndarray) -> np.ndarray:
    """d r / d s from the Jacobian of r with respect to the scaled sensor poses ``(R, s t)``.

    Changing s moves the translation by ``t ds`` in the parent frame, the right tangent ``[0; R^T t] ds``.

    Args:
        H_pose: (N, k, 6) the residuals' Jacobian with respect to the scaled pose (right perturbation).
        poses_unscaled: (N, 4, 4) the sensor's poses as measured (sensor units).

    Returns:
        (N, k, 1) the Jacobian with respect to the scale.
    """
    P = _stack(poses_unscaled)
    local = np.einsum("nji,nj->ni", P[:, :3, :3], P[:, :3, 3])  # R^T t
    return np.einsum("nkj,nj->nk", np.asarray(H_pose)[..., 3:], local)[..., None]

