"""The Cramer-Rao bound (CRB) of hand-eye calibration under the noise of :mod:`.noise_cases`, and its oracle.

The smallest error covariance any unbiased estimator of the hand-eye and robot-world poses can reach (to first
order in the noise), from the true covariance of every station's loop residual, computed by numerical
differentiation. An oracle, :func:`oracle_ml` (maximum likelihood with the true covariances), reaches the
bound and so validates it. :func:`tangent_error` and :func:`nees` measure an estimate against the truth.
Frames, conventions and the set-ups: :mod:`.geometries`; the noise model: :mod:`.noise_cases`.

Loop residual (both set-ups), station i, with ``M_i`` the measured ``base_T_tcp[i]`` and the prediction
``P_i = base_T_fixed @ fixed_T_mounted_meas[i] @ inv(tcp_T_mounted)`` (eye-in-hand
``base_T_target @ target_T_cam_meas[i] @ inv(tcp_T_cam)``)::

    r_i = Log(inv(P_i) @ M_i)                                           (6,), [omega; v]

:func:`residual_covariances` differentiates ``r_i`` numerically (central differences) with respect to
``e_B``, ``e_T`` and ``e_C`` at zero noise and the true poses and returns
``D_B cov_base D_B^T + D_T cov_tcp D_T^T + D_C cov_cam[i] D_C^T``; it relies on no closed-form algebra.
(For reference, to first order ``D_T = I``, ``D_B = Ad(inv(base_T_tcp[i]))`` and, eye-in-hand,
``D_C = Ad(tcp_T_cam)``.) :func:`cramer_rao_bound` takes ``J_i = d r_i / d(xi_X, xi_Z)``, the right
perturbations ``X Exp(xi_X)``, ``Z Exp(xi_Z)`` of the hand-eye X and the robot-world Z (numerical, at the
truth), the Fisher information ``F = sum_i J_i^T inv(Cov_i) J_i`` (12, 12) and its inverse. Eliminating
the unknown true station poses this way is exact for the linearised model, so the bound is the CRB of the
full errors-in-variables problem to first order. Its hand-eye block in the tangent of the truth gives the
expected RMS error of an efficient estimator: ``sqrt(trace(rotation block))`` [rad] is the RMS rotation
angle ``|Log(R_est^T R_true)|`` and ``sqrt(trace(translation block))`` [m] the RMS ``|t_est - t_true|``
(both as in :func:`gtsam_handeye.geometry.poses.pose_difference`, to first order).

This module uses numpy and gtsam only (and the package's core, :mod:`.geometries` and :mod:`.noise_cases`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_handeye.geometry.poses import se3_inv
from gtsam_handeye.paper.geometries import Truth, fixed_T_mounted_of, se3_exp
from gtsam_handeye.paper.noise_cases import (
    NoiseCase,
    NoisyDataset,
    perturb_camera,
    perturb_robot,
)
from gtsam_handeye.start import initialization

#: Central-difference step [rad or m] of every numerical derivative here.
DIFF_STEP: float = 1e-6


# ----------------------------------------------------------------------------------------------
# SE(3) logarithm and the error of an estimate
# ----------------------------------------------------------------------------------------------


#: Rotation angle [rad] above which :func:`se3_log_stack` hands a pose to ``gtsam.Pose3.Logmap``.
_LOG_NEAR_PI_RAD = np.pi - 1e-2


def se3_log_stack(T: np.ndarray) -> np.ndarray:
    """``Log`` of each pose of an (N, 4, 4) stack: (N, 6), ``[omega; v]``, equal to ``gtsam.Pose3.Logmap``.

    Vectorised: ``theta = atan2(|vee(R - R^T)| / 2, (trace(R) - 1) / 2)`` (accurate at small angles),
    ``omega = theta / (2 sin(theta)) vee(R - R^T)`` and ``v = V(omega)^-1 t`` with
    ``V^-1 = I - W / 2 + c W^2``, ``W = [omega]x``, ``c = (1 - (theta / 2) cot(theta / 2)) / theta^2``
    (series below 1e-4 rad). Poses rotated by more than ``pi - 0.01`` rad, where the antisymmetric part no
    longer determines the axis well, go to ``gtsam.Pose3.Logmap`` one by one.
    """
    T = np.asarray(T, dtype=float).reshape(-1, 4, 4)
    R, t = T[:, :3, :3], T[:, :3, 3]
    a = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    s = 0.5 * np.linalg.norm(a, axis=1)
    theta = np.arctan2(s, 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0))
    small = theta < 1e-4
    th2 = theta**2
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(small, 0.5 + th2 / 12.0, theta / (2.0 * np.where(small, 1.0, s)))
        c = np.where(small, 1.0 / 12.0 + th2 / 720.0,
                     (1.0 - 0.5 * theta / np.tan(0.5 * np.where(small, 1.0, theta))) / np.where(small, 1.0, th2))
    omega = k[:, None] * a
    w_x_t = np.cross(omega, t)
    v = t - 0.5 * w_x_t + c[:, None] * np.cross(omega, w_x_t)
    out = np.hstack([omega, v])
    for i in np.flatnonzero(theta > _LOG_NEAR_PI_RAD):
        out[i] = gtsam.Pose3.Logmap(gtsam.Pose3(T[i]))
    return out


def tangent_error(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Error of an estimate in its own tangent: ``xi = Log(inv(estimate) @ truth)``, ``truth = estimate Exp(xi)``.

    This is ``gtsam.Pose3.Logmap(estimate.between(truth))``, the convention of a GTSAM marginal covariance
    of ``estimate`` (right perturbation, rotation first).

    Args:
        estimate: (4, 4) estimated pose [m].
        truth: (4, 4) true pose of the same frames [m].

    Returns:
        (6,) ``[omega (rad); v (m)]``.
    """
    return se3_log_stack((se3_inv(np.asarray(estimate, dtype=float)) @ np.asarray(truth, dtype=float))[None])[0]


def nees(estimate: np.ndarray, truth: np.ndarray, covariance: np.ndarray) -> float:
    """Normalised estimation error squared ``xi^T inv(covariance) xi`` with ``xi`` = :func:`tangent_error`.

    Args:
        estimate: (4, 4) estimated pose [m].
        truth: (4, 4) true pose [m].
        covariance: (6, 6) claimed covariance of ``estimate`` in its tangent ``[omega; v]`` [rad^2, m^2].

    Returns:
        The NEES; its mean over trials is 6 for a consistent covariance.
    """
    xi = tangent_error(estimate, truth)
    return float(xi @ np.linalg.solve(np.asarray(covariance, dtype=float), xi))


# ----------------------------------------------------------------------------------------------
# Loop residual, its covariance, and the Cramer-Rao bound
# ----------------------------------------------------------------------------------------------


def loop_residuals(
    tcp_T_mounted: np.ndarray,
    base_T_fixed: np.ndarray,
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    setup: str = "eye_in_hand",
) -> np.ndarray:
    """The loop residuals ``r_i = Log(inv(P_i) @ M_i)`` with ``P_i = Z @ fixed_T_mounted[i] @ inv(X)``.

    Args:
        tcp_T_mounted: (4, 4) hand-eye X (eye-in-hand ``tcp_T_cam``) [m].
        base_T_fixed: (4, 4) robot-world Z (eye-in-hand ``base_T_target``) [m].
        base_T_tcp: (N, 4, 4) robot readings ``M_i`` [m].
        cam_T_target: (N, 4, 4) camera readings [m].
        setup: "eye_in_hand" or "eye_to_hand".

    Returns:
        (N, 6) ``[omega (rad); v (m)]``, in the tcp axes of the prediction.
    """
    X, Z = np.asarray(tcp_T_mounted, dtype=float), np.asarray(base_T_fixed, dtype=float)
    mounted_T_fixed = se3_inv(fixed_T_mounted_of(cam_T_target, setup))
    return se3_log_stack(X @ mounted_T_fixed @ se3_inv(Z) @ np.asarray(base_T_tcp, dtype=float))


def _central_difference(fn: Callable[[np.ndarray], np.ndarray], dim: int, step: float) -> np.ndarray:
    """Jacobian columns of ``fn(delta)`` (N, 6) at delta = 0 for a (dim,) delta: returns (N, 6, dim)."""
    cols = []
    for k in range(dim):
        d = np.zeros(dim)
        d[k] = step
        cols.append((fn(d) - fn(-d)) / (2.0 * step))
    return np.stack(cols, axis=-1)


def residual_noise_jacobians(truth: Truth, step: float = DIFF_STEP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Derivatives of every loop residual with respect to its own station's noise, at zero noise.

    Central differences of :func:`loop_residuals` at the true unknowns, with the readings
    ``Exp(e_B) base_T_tcp Exp(e_T)`` and ``Exp(e_C) cam_T_target`` built from the true poses (one noise
    component at a time, the same component at every station: station i's residual depends on station i's
    noise only).

    Args:
        truth: the noise-free stations.
        step: difference step [rad or m].

    Returns:
        ``(D_B, D_T, D_C)``, each (N, 6, 6): ``d r_i / d e_B``, ``d r_i / d e_T``, ``d r_i / d e_C``.
    """
    n, zero = truth.n, np.zeros((truth.n, 6))

    def residual(e_B: np.ndarray, e_T: np.ndarray, e_C: np.ndarray) -> np.ndarray:
        return loop_residuals(truth.tcp_T_mounted, truth.base_T_fixed, perturb_robot(truth.base_T_tcp, e_B, e_T),
                              perturb_camera(truth.cam_T_target, e_C), truth.setup)

    D_B = _central_difference(lambda d: residual(np.tile(d, (n, 1)), zero, zero), 6, step)
    D_T = _central_difference(lambda d: residual(zero, np.tile(d, (n, 1)), zero), 6, step)
    D_C = _central_difference(lambda d: residual(zero, zero, np.tile(d, (n, 1))), 6, step)
    return D_B, D_T, D_C


def residual_covariances(truth: Truth, case: NoiseCase, step: float = DIFF_STEP) -> np.ndarray:
    """The true covariance of every station's loop residual, to first order in the noise.

    ``Cov_i = D_B cov_base D_B^T + D_T cov_tcp D_T^T + D_C cov_cam[i] D_C^T`` with the numerical Jacobians of
    :func:`residual_noise_jacobians` and the camera covariance of the true station
    (:meth:`.noise_cases.NoiseCase.camera_covariances`). The distribution (Gaussian or Student-t) does not matter: the
    covariances are the same.

    Args:
        truth: the noise-free stations.
        case: the noise case.
        step: difference step [rad or m].

    Returns:
        (N, 6, 6) covariances of ``r_i`` [rad^2, m^2], symmetric.
    """
    D_B, D_T, D_C = residual_noise_jacobians(truth, step)
    cov_cam = case.camera_covariances(truth.cam_T_target)

    def push(D: np.ndarray, cov: np.ndarray) -> np.ndarray:
        return np.einsum("nij,njk,nlk->nil", D, np.broadcast_to(cov, D.shape), D)

    cov = push(D_B, case.cov_base) + push(D_T, case.cov_tcp) + push(D_C, cov_cam)
    return 0.5 * (cov + np.swapaxes(cov, -1, -2))


def parameter_jacobians(
    tcp_T_mounted: np.ndarray,
    base_T_fixed: np.ndarray,
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    setup: str = "eye_in_hand",
    step: float = DIFF_STEP,
) -> np.ndarray:
    """``J_i = d r_i / d(xi_X, xi_Z)`` (N, 6, 12) for the right perturbations ``X Exp(xi_X)``, ``Z Exp(xi_Z)``.

    Central differences of :func:`loop_residuals` at the given unknowns and readings.

    Args:
        tcp_T_mounted: (4, 4) hand-eye X [m].
        base_T_fixed: (4, 4) robot-world Z [m].
        base_T_tcp: (N, 4, 4) robot readings [m].
        cam_T_target: (N, 4, 4) camera readings [m].
        setup: "eye_in_hand" or "eye_to_hand".
        step: difference step.

    Returns:
        (N, 6, 12): columns 0-5 for ``xi_X``, 6-11 for ``xi_Z`` (each ``[omega; v]``).
    """
    X, Z = np.asarray(tcp_T_mounted, dtype=float), np.asarray(base_T_fixed, dtype=float)

    def residual(d: np.ndarray) -> np.ndarray:
        return loop_residuals(X @ se3_exp(d[:6]), Z @ se3_exp(d[6:]), base_T_tcp, cam_T_target, setup)

    return _central_difference(residual, 12, step)


@dataclass(frozen=True)
class CramerRaoBound:
    """The Cramer-Rao bound of the hand-eye X and the robot-world Z (first order in the noise).

    Attributes:
        information: (12, 12) Fisher information ``sum_i J_i^T inv(Cov_i) J_i``, order ``[xi_X; xi_Z]``.
        covariance: (12, 12) its inverse, the bound on the joint error covariance in the tangents of the
            true X and Z.
    """

    information: np.ndarray
    covariance: np.ndarray

    @property
    def hand_eye_covariance(self) -> np.ndarray:
        """(6, 6) marginal bound of X (eye-in-hand ``tcp_T_cam``), ``[omega; v]`` [rad^2, m^2]."""
        return self.covariance[:6, :6]

    @property
    def robot_world_covariance(self) -> np.ndarray:
        """(6, 6) marginal bound of Z (eye-in-hand ``base_T_target``)."""
        return self.covariance[6:, 6:]

    @property
    def rot_rms_rad(self) -> float:
        """``sqrt(trace)`` of the hand-eye rotation block [rad]: an efficient estimator's RMS rotation angle."""
        return float(np.sqrt(np.trace(self.covariance[:3, :3])))

    @property
    def tra_rms_m(self) -> float:
        """``sqrt(trace)`` of the hand-eye translation block [m]: an efficient estimator's RMS ``|t_est - t_true|``."""
        return float(np.sqrt(np.trace(self.covariance[3:6, 3:6])))


def cramer_rao_bound(truth: Truth, residual_covs: np.ndarray, step: float = DIFF_STEP) -> CramerRaoBound:
    """The CRB of (X, Z) from the loop residuals' covariances (module docstring).

    Args:
        truth: the noise-free stations (the Jacobians are taken at the truth, with the true readings).
        residual_covs: (N, 6, 6) covariances of the residuals, e.g. :func:`residual_covariances`.
        step: difference step.

    Returns:
        The bound.

    Raises:
        numpy.linalg.LinAlgError: a singular residual covariance or Fisher information.
    """
    J = parameter_jacobians(truth.tcp_T_mounted, truth.base_T_fixed, truth.base_T_tcp, truth.cam_T_target,
                            truth.setup, step)
    information = np.einsum("nji,njk,nkl->il", J, np.linalg.inv(residual_covs), J)
    information = 0.5 * (information + information.T)
    covariance = np.linalg.inv(information)
    return CramerRaoBound(information, 0.5 * (covariance + covariance.T))


def crb_of_case(truth: Truth, case: NoiseCase) -> CramerRaoBound:
    """:func:`cramer_rao_bound` with the residual covariances of ``case`` (:func:`residual_covariances`)."""
    return cramer_rao_bound(truth, residual_covariances(truth, case))


# ----------------------------------------------------------------------------------------------
# The oracle: maximum likelihood with the true residual covariances
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OracleResult:
    """The result of :func:`oracle_ml`.

    Attributes:
        tcp_T_mounted: (4, 4) estimated hand-eye X [m].
        base_T_fixed: (4, 4) estimated robot-world Z [m].
        cost: ``sum_i r_i^T inv(Cov_i) r_i`` at the estimate.
        covariance: (12, 12) inverse Gauss-Newton information at the estimate (tangents of the estimate).
        iterations: Gauss-Newton iterations taken.
        converged: whether the step fell below the tolerance, or no damped step lowered the cost any more.
    """

    tcp_T_mounted: np.ndarray
    base_T_fixed: np.ndarray
    cost: float
    covariance: np.ndarray
    iterations: int
    converged: bool


def oracle_ml(
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    residual_covs: np.ndarray,
    setup: str = "eye_in_hand",
    initial: tuple[np.ndarray, np.ndarray] | None = None,
    max_iterations: int = 50,
    tol: float = 1e-10,
) -> OracleResult:
    """Maximum-likelihood X and Z with known residual covariances: minimise ``sum_i r_i^T inv(Cov_i) r_i``.

    Levenberg-Marquardt (Gauss-Newton with a damping that starts at 1e-6 of the diagonal, is raised tenfold
    while a step would not lower the cost and lowered tenfold after each accepted step) on the whitened
    residuals ``L_i^-1 r_i`` (``Cov_i = L_i L_i^T``), with the numerical Jacobians of
    :func:`parameter_jacobians` and the updates ``X Exp(dX)``, ``Z Exp(dZ)``.
    Started by default from :func:`gtsam_handeye.start.initialization.shah`.

    Args:
        base_T_tcp: (N, 4, 4) measured robot readings [m].
        cam_T_target: (N, 4, 4) measured camera readings [m].
        residual_covs: (N, 6, 6) residual covariances, positive definite (:func:`residual_covariances`).
        setup: "eye_in_hand" or "eye_to_hand".
        initial: optional start ``(tcp_T_mounted, base_T_fixed)``, each (4, 4).
        max_iterations: largest number of iterations.
        tol: stop when the step's norm is below this [rad, m].

    Returns:
        The estimate.
    """
    base_T_tcp = np.asarray(base_T_tcp, dtype=float)
    cam_T_target = np.asarray(cam_T_target, dtype=float)
    if initial is None:
        X, Z = initialization.shah(base_T_tcp, fixed_T_mounted_of(cam_T_target, setup))
    else:
        X, Z = np.array(initial[0], dtype=float), np.array(initial[1], dtype=float)
    L = np.linalg.cholesky(residual_covs)

    def whitened(X: np.ndarray, Z: np.ndarray) -> np.ndarray:
        r = loop_residuals(X, Z, base_T_tcp, cam_T_target, setup)
        return np.linalg.solve(L, r[..., None])[..., 0].reshape(-1)

    w = whitened(X, Z)
    cost, damping, converged, iterations = float(w @ w), 1e-6, False, 0
    while iterations < max_iterations and not converged:
        iterations += 1
        J = np.linalg.solve(L, parameter_jacobians(X, Z, base_T_tcp, cam_T_target, setup)).reshape(-1, 12)
        H, g = J.T @ J, J.T @ w
        accepted = False
        while damping <= 1e10:
            delta = -np.linalg.solve(H + damping * np.diag(np.diag(H)), g)
            if np.linalg.norm(delta) < tol:
                converged = True
                break
            X_new, Z_new = X @ se3_exp(delta[:6]), Z @ se3_exp(delta[6:])
            w_new = whitened(X_new, Z_new)
            cost_new = float(w_new @ w_new)
            if cost_new < cost:
                X, Z, w, cost, accepted = X_new, Z_new, w_new, cost_new, True
                damping = max(damping / 10.0, 1e-9)
                break
            damping *= 10.0
        # No damped step lowers the cost: the minimum, to round-off.
        converged = converged or not accepted
    J = np.linalg.solve(L, parameter_jacobians(X, Z, base_T_tcp, cam_T_target, setup)).reshape(-1, 12)
    return OracleResult(X, Z, cost, np.linalg.inv(J.T @ J), iterations, converged)


def oracle_for(dataset: NoisyDataset, initial: tuple[np.ndarray, np.ndarray] | None = None) -> OracleResult:
    """:func:`oracle_ml` on a data set with its true residual covariances (:func:`residual_covariances`)."""
    return oracle_ml(dataset.base_T_tcp, dataset.cam_T_target, residual_covariances(dataset.truth, dataset.case),
                     dataset.truth.setup, initial)


__all__ = [
    "DIFF_STEP",
    "CramerRaoBound",
    "OracleResult",
    "cramer_rao_bound",
    "crb_of_case",
    "loop_residuals",
    "nees",
    "oracle_for",
    "oracle_ml",
    "parameter_jacobians",
    "residual_covariances",
    "residual_noise_jacobians",
    "se3_log_stack",
    "tangent_error",
]
