"""OpenCV's hand-eye solvers as baselines, registered like the paper's methods (:mod:`gtsam_handeye.paper.methods`).

Every method is a :class:`~.methods.common.MethodFunction` on eye-in-hand data, robot pose first::

    f(base_T_tcp (N, 4, 4), cam_T_target (N, 4, 4), ratio=None) -> MethodResult

and returns the hand-eye X = ``tcp_T_cam`` and the robot-world Z = ``base_T_target``. None of OpenCV's
solvers has a rotation/translation weighting, so ``ratio`` must be None (``ValueError`` otherwise), the
result's ``ratio`` is None and every :class:`~.methods.common.Method` of :data:`OPENCV_METHODS` has
``weighted=False``. Frames: ``docs/frames.md``; letters: :mod:`gtsam_handeye.paper.methods`.

Methods (:data:`OPENCV_METHODS`; the ``cv_`` prefix keeps OpenCV's ``LI`` apart from the paper's ``LI``):

    name           formulation  OpenCV call
    cv_TSAI        AX=XB        cv2.calibrateHandEye(..., method=cv2.CALIB_HAND_EYE_TSAI)
    cv_PARK        AX=XB        cv2.calibrateHandEye(..., method=cv2.CALIB_HAND_EYE_PARK)
    cv_HORAUD      AX=XB        cv2.calibrateHandEye(..., method=cv2.CALIB_HAND_EYE_HORAUD)
    cv_ANDREFF     AX=XB        cv2.calibrateHandEye(..., method=cv2.CALIB_HAND_EYE_ANDREFF)
    cv_DANIILIDIS  AX=XB        cv2.calibrateHandEye(..., method=cv2.CALIB_HAND_EYE_DANIILIDIS)
    cv_SHAH        AX=ZB        cv2.calibrateRobotWorldHandEye(..., method=cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH)
    cv_LI          AX=ZB        cv2.calibrateRobotWorldHandEye(..., method=cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI)

OpenCV's frame names mapped onto the package's (OpenCV's ``a2b`` is the pose of frame a in frame b,
i.e. the package's ``b_T_a``). ``cv2.calibrateHandEye`` (AX=XB; gripper = tcp)::

    input   R_gripper2base, t_gripper2base  = base_T_tcp[i]      (A_i)
    input   R_target2cam,   t_target2cam    = cam_T_target[i]    (inv(B_i))
    output  R_cam2gripper,  t_cam2gripper   = tcp_T_cam          (X)

``base_T_target`` is not estimated by these; as for the paper's AX=XB methods it is computed afterwards
from every station, as the chordal mean of ``base_T_tcp[i] @ tcp_T_cam @ cam_T_target[i]``
(:func:`~.methods.common.axxb_result`). ``cv2.calibrateRobotWorldHandEye`` (AX=ZB; world = target,
gripper = tcp)::

    input   R_world2cam,    t_world2cam     = cam_T_target[i]                   (inv(B_i))
    input   R_base2gripper, t_base2gripper  = tcp_T_base[i] = inv(base_T_tcp[i])  (inv(A_i))
    output  R_base2world,   t_base2world    = target_T_base,  returned inverted as base_T_target  (Z)
    output  R_gripper2cam,  t_gripper2cam   = cam_T_tcp,      returned inverted as tcp_T_cam      (X)

OpenCV is optional: this module imports without it and imports ``cv2`` only when a method is called
(:func:`available` tells whether it can be); install ``opencv-python-headless`` (the ``bench`` and
``test`` extras). :func:`check_conventions` verifies the mapping above on noise-free simulated data.

The inputs are checked as for the paper's methods (:func:`~.methods.common.checked_stations`:
``ValueError`` for bad shapes, NaN/inf, non-rotations, fewer than 3 stations, rotations all about one
axis) and never modified.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from types import ModuleType
from typing import Any

import numpy as np

from gtsam_handeye.geometry.poses import pose_difference, se3, se3_inv
from gtsam_handeye.paper import simulation
from gtsam_handeye.paper.methods.common import (
    Method,
    MethodFunction,
    MethodResult,
    axxb_result,
    checked_stations,
    require_no_ratio,
)

#: Largest rotation [rad] and translation [m] error :func:`check_conventions` allows on noise-free data.
SELF_CHECK_TOL = 1e-7

#: ``cv2.calibrateHandEye`` methods (AX=XB): package name -> suffix of OpenCV's ``CALIB_HAND_EYE_*`` flag.
_HAND_EYE_FLAGS: dict[str, str] = {
    "cv_TSAI": "TSAI", "cv_PARK": "PARK", "cv_HORAUD": "HORAUD", "cv_ANDREFF": "ANDREFF", "cv_DANIILIDIS": "DANIILIDIS",
}
#: ``cv2.calibrateRobotWorldHandEye`` methods (AX=ZB): name -> suffix of ``CALIB_ROBOT_WORLD_HAND_EYE_*``.
_ROBOT_WORLD_FLAGS: dict[str, str] = {"cv_SHAH": "SHAH", "cv_LI": "LI"}


class ConventionCheckError(AssertionError, RuntimeError):
    """A method failed :func:`check_conventions`: a wrong frame convention or inversion.

    Both an ``AssertionError`` (a failed self-check) and a ``RuntimeError`` (it is raised explicitly, so
    also under ``python -O``).
    """


def available() -> bool:
    """Whether OpenCV (``cv2``) can be imported, i.e. whether the methods of this module can run.

    Returns:
        True if ``import cv2`` succeeds.
    """
    try:
        importlib.import_module("cv2")
    except ImportError:
        return False
    return True


def _cv2() -> ModuleType:
    """The ``cv2`` module, imported on first use.

    Raises:
        ImportError: OpenCV is not installed (the message says how to install it).
    """
    try:
        return importlib.import_module("cv2")
    except ImportError as exc:
        raise ImportError(
            "the OpenCV baselines need OpenCV: pip install opencv-python-headless "
            "(or the package's 'bench' / 'test' extra)"
        ) from exc


def _r_t(T: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """OpenCV's per-station inputs from a stack (N, 4, 4): lists of N (3, 3) rotations and N (3, 1) translations [m]."""
    return [np.ascontiguousarray(R) for R in T[:, :3, :3]], [np.ascontiguousarray(t) for t in T[:, :3, 3:4]]


def _pose(R: Any, t: Any) -> np.ndarray:
    """(4, 4) pose from OpenCV's (3, 3) rotation and (3, 1) translation [m]."""
    return se3(np.asarray(R, dtype=float), np.asarray(t, dtype=float).reshape(3))


def _hand_eye_method(name: str, flag: str) -> Method:
    """The :class:`Method` ``name``: ``cv2.calibrateHandEye`` with ``cv2.CALIB_HAND_EYE_<flag>`` (AX=XB).

    Args:
        name: the method's name (``cv_<flag>``).
        flag: suffix of OpenCV's ``CALIB_HAND_EYE_*`` constant.

    Returns:
        The registry entry, ``formulation="AX=XB"``, ``weighted=False``.
    """

    def run(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None) -> MethodResult:
        require_no_ratio(ratio, name)
        base_T_tcp, cam_T_target = checked_stations(base_T_tcp, cam_T_target)
        cv2 = _cv2()
        R, t = cv2.calibrateHandEye(*_r_t(base_T_tcp), *_r_t(cam_T_target),
                                    method=getattr(cv2, f"CALIB_HAND_EYE_{flag}"))
        return axxb_result(base_T_tcp, cam_T_target, _pose(R, t), None)

    run.__name__ = run.__qualname__ = name
    run.__doc__ = f""""{name}": ``cv2.calibrateHandEye(..., method=cv2.CALIB_HAND_EYE_{flag})``, within AX = XB.

    OpenCV's gripper2base = ``base_T_tcp``, target2cam = ``cam_T_target``, cam2gripper = ``tcp_T_cam``;
    ``base_T_target`` is the chordal mean over the stations (module docstring).

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: must be None (the method has no weighting).

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, None)``.

    Raises:
        ValueError: bad input, or a ratio given.
        ImportError: OpenCV is not installed.
    """
    return Method(name, run, "AX=XB", weighted=False, reference=f"OpenCV cv2.calibrateHandEye, CALIB_HAND_EYE_{flag}")


def _robot_world_method(name: str, flag: str) -> Method:
    """The :class:`Method` ``name``: ``cv2.calibrateRobotWorldHandEye`` with ``CALIB_ROBOT_WORLD_HAND_EYE_<flag>``.

    Args:
        name: the method's name (``cv_<flag>``).
        flag: suffix of OpenCV's ``CALIB_ROBOT_WORLD_HAND_EYE_*`` constant.

    Returns:
        The registry entry, ``formulation="AX=ZB"``, ``weighted=False``.
    """

    def run(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None) -> MethodResult:
        require_no_ratio(ratio, name)
        base_T_tcp, cam_T_target = checked_stations(base_T_tcp, cam_T_target)
        cv2 = _cv2()
        target_R_base, target_t_base, cam_R_tcp, cam_t_tcp = cv2.calibrateRobotWorldHandEye(
            *_r_t(cam_T_target), *_r_t(se3_inv(base_T_tcp)), method=getattr(cv2, f"CALIB_ROBOT_WORLD_HAND_EYE_{flag}"))
        return MethodResult(se3_inv(_pose(cam_R_tcp, cam_t_tcp)), se3_inv(_pose(target_R_base, target_t_base)), None)

    run.__name__ = run.__qualname__ = name
    run.__doc__ = f""""{name}": ``cv2.calibrateRobotWorldHandEye(..., CALIB_ROBOT_WORLD_HAND_EYE_{flag})``, AX = ZB.

    OpenCV's world2cam = ``cam_T_target``, base2gripper = ``inv(base_T_tcp)``; its outputs base2world =
    ``target_T_base`` and gripper2cam = ``cam_T_tcp`` are returned inverted.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: must be None (the method has no weighting).

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, None)``, both estimated jointly by OpenCV.

    Raises:
        ValueError: bad input, or a ratio given.
        ImportError: OpenCV is not installed.
    """
    return Method(name, run, "AX=ZB", weighted=False,
                  reference=f"OpenCV cv2.calibrateRobotWorldHandEye, CALIB_ROBOT_WORLD_HAND_EYE_{flag}")


#: OpenCV's seven solvers by name, as registry entries (all ``weighted=False``): five AX=XB
#: (``cv2.calibrateHandEye``), then two AX=ZB (``cv2.calibrateRobotWorldHandEye``).
OPENCV_METHODS: dict[str, Method] = {
    **{name: _hand_eye_method(name, flag) for name, flag in _HAND_EYE_FLAGS.items()},
    **{name: _robot_world_method(name, flag) for name, flag in _ROBOT_WORLD_FLAGS.items()},
}


def check_conventions(
    seeds: Sequence[int] = (0, 1, 2),
    methods: Mapping[str, MethodFunction] | None = None,
    tol: float = SELF_CHECK_TOL,
) -> float:
    """Check that every method recovers the truth from noise-free data; return the largest error seen.

    For each seed, ``simulation.simulate(seed, 0)`` (the paper's set-up without noise) is given to every
    method, and its ``tcp_T_cam`` and ``base_T_target`` are compared with the truth by
    :func:`gtsam_handeye.geometry.poses.pose_difference`. A wrong frame convention or inversion shows as a large
    error.

    Args:
        seeds: simulation seeds.
        methods: the methods to check, by name: :class:`Method` entries or plain functions with the
            :class:`~.methods.common.MethodFunction` signature; None for :data:`OPENCV_METHODS`.
        tol: largest rotation [rad] and translation [m] error allowed.

    Returns:
        The largest rotation [rad] or translation [m] error over all methods, seeds and both poses.

    Raises:
        ConventionCheckError: (an ``AssertionError`` and ``RuntimeError``) an error exceeds ``tol`` or is
            NaN; the message names the method, the pose, the seed and the errors.
        ImportError: OpenCV is not installed (with the default ``methods``).
    """
    checked: Mapping[str, MethodFunction] = OPENCV_METHODS if methods is None else methods
    worst = 0.0
    for seed in seeds:
        d = simulation.simulate(seed, 0)
        for name, method in checked.items():
            result = method(d.base_T_tcp, d.cam_T_target)
            checks = [("tcp_T_cam", result.tcp_T_cam, d.tcp_T_cam)]
            if result.base_T_target is not None:
                checks.append(("base_T_target", result.base_T_target, d.base_T_target))
            for what, estimate, truth in checks:
                rot, tra = pose_difference(estimate, truth)
                worst = max(worst, rot, tra)
                if not (rot <= tol and tra <= tol):  # also catches NaN
                    raise ConventionCheckError(
                        f"convention self-check failed: {name} {what} on noise-free seed {seed}: "
                        f"rotation {rot:.3g} rad, translation {tra:.3g} m (tol {tol:g}); "
                        "a wrong frame convention or inversion")
    return worst


__all__ = [
    "OPENCV_METHODS",
    "SELF_CHECK_TOL",
    "ConventionCheckError",
    "available",
    "check_conventions",
]
