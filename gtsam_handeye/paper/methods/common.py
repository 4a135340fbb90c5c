"""What every compared method shares: the result, the registry entry, the input checks, the solver.

Every method (the paper's seven in :mod:`gtsam_handeye.paper.methods`, OpenCV's in
:mod:`gtsam_handeye.paper.opencv`) is a :class:`MethodFunction` on eye-in-hand data::

    f(base_T_tcp (N, 4, 4), cam_T_target (N, 4, 4), ratio=None) -> MethodResult

and is registered as a :class:`Method` (its name, function, formulation and weighting). Frame names and
the ``a_T_b`` convention: see ``docs/frames.md``; the letters A, B, X, Z: see
:mod:`gtsam_handeye.paper.methods`.

Also here: :func:`checked_stations` (the input checks all methods apply), :func:`check_ratio` and
:func:`require_no_ratio` (the ``ratio`` argument), :func:`consecutive_motions` and :func:`axxb_result`
(the motions an AX = XB method uses, and the robot-world pose it reports), and the small numpy
Levenberg-Marquardt :func:`levenberg_marquardt` with :func:`forward_difference_jacobian`, which minimises
the two nonlinear baselines FN and nl (their unknowns are free matrices and quaternions, not manifold
elements, so they are not GTSAM problems).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from numbers import Real
from typing import Protocol

import numpy as np

from gtsam_handeye.degeneracy import check_rotations_determine
from gtsam_handeye.factors.factories import fixed_T_mounted, mounted_motion, tcp_motion
from gtsam_handeye.start import initialization
from gtsam_handeye.validation import as_pose_stack, check_station_pair

#: The two problem forms: "AX=ZB" (the stations; the robot-world Z is estimated jointly) and "AX=XB"
#: (the motions between consecutive stations; Z is eliminated).
FORMULATIONS: tuple[str, str] = ("AX=ZB", "AX=XB")


@dataclass(frozen=True)
class MethodResult:
    """The result of one method.

    Attributes:
        tcp_T_cam: (4, 4) hand-eye X, pose of the camera in the tcp frame [m]; rotation in SO(3).
        base_T_target: (4, 4) robot-world Z, pose of the target in the robot base frame [m]; estimated
            jointly by the AX = ZB methods, computed from the stations after the hand-eye (chordal mean,
            :func:`axxb_result`) by the AX = XB methods; None if a method does not provide one.
        ratio: the rotation/translation weighting ratio actually used, ``sigma_tra / sigma_rot`` [m/rad]
            in the method's own sense (see each method); for SE/se with automatic weighting the final
            estimated ratio; None for the unweighted methods.
        rounds: SE/se with automatic weighting: the solves until the ratio settled (the final, tight
            solve at the settled sigmas not counted); None otherwise.
    """

    tcp_T_cam: np.ndarray
    base_T_target: np.ndarray | None
    ratio: float | None
    rounds: int | None = None


class MethodFunction(Protocol):
    """The call signature every method shares."""

    def __call__(
        self, base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None
    ) -> MethodResult:
        """Calibrate eye-in-hand data.

        Args:
            base_T_tcp: (N, 4, 4) robot readings A_i, pose of the tcp in the base [m], N >= 3.
            cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
            ratio: the rotation/translation weighting ``sigma_tra / sigma_rot`` [m/rad] of a weighted
                method; None for its default. Unweighted methods accept None only.

        Returns:
            The hand-eye ``tcp_T_cam`` and the robot-world ``base_T_target``.
        """
        ...


@dataclass(frozen=True)
class Method:
    """One registered method: its name, its function and what the comparison needs to know about it.

    Calling a ``Method`` calls its :attr:`function`.

    Attributes:
        name: the name it is reported under (the paper's "SE", "FN", ...; OpenCV's "cv_TSAI", ...).
        function: the :class:`MethodFunction`.
        formulation: "AX=ZB" (estimates ``base_T_target`` jointly from the stations) or "AX=XB" (from
            the consecutive motions).
        weighted: whether the method has a rotation/translation weighting, i.e. accepts a ``ratio``
            other than None (and is swept over ratios in the Monte Carlo comparison).
        default_weighting: what ``ratio=None`` means, as reported ("automatic", "none", ...).
        reference: where the method comes from (short citation).

    Raises:
        ValueError: (on construction) an unknown formulation.
    """

    name: str
    function: MethodFunction
    formulation: str
    weighted: bool
    default_weighting: str = "none"
    reference: str = ""

    def __post_init__(self) -> None:
        """Check the formulation."""
        if self.formulation not in FORMULATIONS:
            raise ValueError(f"{self.name}: formulation must be one of {FORMULATIONS}, got {self.formulation!r}")

    def __call__(
        self, base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None
    ) -> MethodResult:
        """``self.function(base_T_tcp, cam_T_target, ratio)``; see :class:`MethodFunction`."""
        return self.function(base_T_tcp, cam_T_target, ratio)


# ----------------------------------------------------------------------------------------------
# Input checks and the AX=XB robot-world pose
# ----------------------------------------------------------------------------------------------


def checked_stations(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Checked float copies of both station stacks, as :func:`gtsam_handeye.calibrate` checks them.

    Args:
        base_T_tcp: (N, 4, 4) robot readings [m].
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].

    Returns:
        ``(base_T_tcp, cam_T_target)``, new (N, 4, 4) float arrays.

    Raises:
        ValueError: bad shapes, NaN/inf, non-rotations, different lengths, fewer than 3 stations, or
            robot rotations all about one axis.
    """
    base_T_tcp = as_pose_stack(base_T_tcp, "base_T_tcp")
    cam_T_target = as_pose_stack(cam_T_target, "cam_T_target")
    check_station_pair(base_T_tcp, cam_T_target)
    check_rotations_determine(base_T_tcp)
    return base_T_tcp, cam_T_target


def check_ratio(ratio: float | None, method: str) -> float | None:
    """A weighted method's ``ratio`` argument, checked.

    Args:
        ratio: None or a positive finite real number [m/rad] (not a bool).
        method: the method's name, for the message.

    Returns:
        None, or ``ratio`` as a float.

    Raises:
        ValueError: anything else.
    """
    if ratio is None:
        return None
    if isinstance(ratio, bool) or not isinstance(ratio, Real) or not (np.isfinite(ratio) and ratio > 0):
        raise ValueError(f"{method}: ratio must be None or a positive finite number [m/rad], got {ratio!r}")
    return float(ratio)


def require_no_ratio(ratio: float | None, method: str) -> None:
    """Check an unweighted method's ``ratio`` argument: it has no rotation/translation weighting to set.

    Args:
        ratio: must be None.
        method: the method's name, for the message.

    Raises:
        ValueError: ``ratio`` is not None.
    """
    if ratio is not None:
        raise ValueError(f"{method} is not a weighted method (no rotation/translation weighting); pass ratio=None")


def consecutive_motions(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The N - 1 consecutive motions (i, i + 1) an AX = XB method uses, as the paper's sums do.

    Args:
        base_T_tcp: (N, 4, 4) checked robot readings [m].
        cam_T_target: (N, 4, 4) checked camera views of the target [m].

    Returns:
        ``(tcp_i_T_tcp_j, cam_i_T_cam_j)``, each (N - 1, 4, 4) [m], j = i + 1: the A_k and B_k of
        ``A_k X = X B_k``.
    """
    return (tcp_motion(base_T_tcp[:-1], base_T_tcp[1:]),
            mounted_motion(cam_T_target[:-1], cam_T_target[1:], "eye_in_hand"))


def axxb_result(
    base_T_tcp: np.ndarray, cam_T_target: np.ndarray, tcp_T_cam: np.ndarray, ratio: float | None
) -> MethodResult:
    """The :class:`MethodResult` of an AX = XB method, with ``base_T_target`` computed from the stations.

    AX = XB eliminates the robot-world pose, so for comparability it is computed afterwards in the same
    way for every AX = XB method: the chordal mean (rotation: SVD projection of the summed rotations;
    translation: arithmetic mean) of the poses ``base_T_tcp[i] @ tcp_T_cam @ cam_T_target[i]`` implied by
    each station (:func:`gtsam_handeye.start.initialization.robot_world_from_stations`).

    Args:
        base_T_tcp: (N, 4, 4) checked robot readings [m].
        cam_T_target: (N, 4, 4) checked camera views of the target [m].
        tcp_T_cam: (4, 4) the method's hand-eye [m].
        ratio: the weighting ratio the method used [m/rad], or None.

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, ratio)``.
    """
    base_T_target = initialization.robot_world_from_stations(
        tcp_T_cam, base_T_tcp, fixed_T_mounted(cam_T_target, "eye_in_hand"))
    return MethodResult(tcp_T_cam, base_T_target, ratio)


# ----------------------------------------------------------------------------------------------
# The small numpy Levenberg-Marquardt of the nonlinear baselines
# ----------------------------------------------------------------------------------------------


def forward_difference_jacobian(residual_fn: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    """Forward-difference Jacobian of ``residual_fn`` at ``x``, step ``sqrt(eps) max(1, |x_k|)`` per unknown.

    Args:
        residual_fn: x (n,) -> residual vector (m,).
        x: (n,) point.

    Returns:
        (m, n) Jacobian.
    """
    r0 = residual_fn(x)
    J = np.empty((r0.size, x.size))
    for k in range(x.size):
        h = np.sqrt(np.finfo(float).eps) * max(1.0, abs(x[k]))
        xk = x.copy()
        xk[k] += h
        J[:, k] = (residual_fn(xk) - r0) / h
    return J


def levenberg_marquardt(
    residual_fn: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    jac_fn: Callable[[np.ndarray], np.ndarray] | None = None,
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
        jac_fn: x (n,) -> (m, n) Jacobian of ``residual_fn``; None for
            :func:`forward_difference_jacobian`.
        max_iter: maximum number of iterations (Jacobian evaluations).
        tol: relative step and cost-decrease tolerance.

    Returns:
        (n,) the minimiser found (a new array).
    """
    jacobian = jac_fn if jac_fn is not None else (lambda x: forward_difference_jacobian(residual_fn, x))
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


__all__ = [
    "FORMULATIONS",
    "Method",
    "MethodFunction",
    "MethodResult",
    "axxb_result",
    "check_ratio",
    "checked_stations",
    "consecutive_motions",
    "forward_difference_jacobian",
    "levenberg_marquardt",
    "require_no_ratio",
]
