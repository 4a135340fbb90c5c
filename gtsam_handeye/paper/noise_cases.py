"""Realistic, exactly tangent-Gaussian noise for hand-eye data, and its Cramer-Rao bound (CRB).

A measuring stick for estimators, independent of them: it simulates robot and camera readings whose errors
are Gaussian (or Student-t) *in the SE(3) tangent*, computes the true covariance of every station's loop
residual by numerical differentiation, and from it the CRB of the hand-eye and robot-world poses, i.e. the
smallest error covariance any unbiased estimator can reach (to first order in the noise). An oracle,
:func:`oracle_ml` (maximum likelihood with the true covariances), reaches the bound and so validates it.

Frames and conventions: ``docs/frames.md``. ``a_T_b`` is the pose of frame b in frame a, (4, 4) in metres;
tangent vectors and 6x6 covariances are ``[omega (rad); v (m)]``, rotation first, and ``Exp`` is
``gtsam.Pose3.Expmap``. The neutral frame names of the package are used: eye-in-hand the *mounted* frame is
``cam`` and the *fixed* one ``target`` (hand-eye ``tcp_T_mounted = tcp_T_cam``, robot-world
``base_T_fixed = base_T_target``, ``fixed_T_mounted[i] = inv(cam_T_target[i])``); eye-to-hand ``target`` and
``cam`` (``fixed_T_mounted[i] = cam_T_target[i]``). Everything below works for both set-ups; the two
geometries of :data:`GEOMETRIES` are eye-in-hand, :func:`paper_geometry_eye_to_hand` is eye-to-hand.

Noise model (per station i, all draws independent):

    robot reading     base_T_tcp_meas[i]   = Exp(e_B) @ base_T_tcp_true[i] @ Exp(e_T)
                      e_B ~ N(0, cov_base)  in the base axes,   e_T ~ N(0, cov_tcp)  in the tcp axes
    camera reading    cam_T_target_meas[i] = Exp(e_C) @ cam_T_target_true[i]
                      e_C ~ N(0, cov_cam[i]) in the camera axes (its rotation turns about the camera centre)

``cov_cam`` is one (6, 6) matrix, an (N, 6, 6) stack (one per station) or a callable of the true
``cam_T_target[i]`` (e.g. :class:`DistanceScaledCovariance`, covariance proportional to distance^2).
Heavy tails (:func:`heavy_tailed`): every 6-vector is instead multivariate Student-t with ``nu`` degrees of
freedom (default 3), scaled so that its covariance is the same matrix: ``e = S z sqrt((nu - 2) / w)``,
``S S^T = cov``, ``z ~ N(0, I_6)``, ``w ~ chi^2(nu)``.

Outliers (:func:`simulate_measurements` with ``outlier_fraction``): ``round(fraction * N)`` stations, the
first ones of a random permutation (so a smaller fraction's outliers are a subset of a larger one's, with
the same seed), get their camera reading replaced after the noise is applied:

* ``"flip"`` -- :func:`planar_flip`, the PnP ambiguity of a flat board: with ``u`` the unit viewing ray
  from the camera centre to the target origin and ``S = I - 2 u u^T`` the reflection about the plane
  through the target origin perpendicular to ``u``, the flipped pose keeps the target origin and has the
  axes ``x' = S x``, ``y' = S y`` and ``z' = x' cross y' = 2 (u . z) u - z`` (the target normal mirrored
  about the line of sight), i.e. ``R' = S R diag(1, 1, -1)``, a proper rotation. The board's points project
  orthographically along ``u`` exactly as before, so under weak perspective the two poses give the same
  image. The flip is a rotation by twice the tilt (the angle between the line of sight and the normal)
  about ``u x z`` through the target origin: no change for a fronto-parallel view, about 70-120 deg at the
  paper's oblique stations. For a camera aimed at the target origin (the optical axis is the viewing ray,
  as at every station of :func:`paper_geometry`) the flip equals ``target_T_cam' = Rz(pi) @ target_T_cam
  @ Rz(pi)``: the target turned 180 deg about its normal and the camera rolled 180 deg. Flipped stations of
  such a geometry are therefore *mutually consistent*, with the hand-eye ``X @ Rz(pi)`` and robot-world
  ``Z @ Rz(pi)``; once they (with the fronto-parallel stations, whose flip changes nothing) outnumber the
  others, the data support the wrong solution better than the true one. Aim points off the origin
  (:func:`cap_geometry`) break this.
* ``"gross"`` -- :func:`gross_camera_error`, a wrong pose: the target rotated about its own origin by an
  angle uniform in [10, 90] deg about a uniform axis (``R' = R_err R``) and moved by a length uniform in
  [20, 200] mm in a uniform direction (``t' = t + d``), both in the camera axes, so
  ``pose_difference(wrong, right)`` is exactly ``(angle, length)``.

Cases (:data:`CASES`; per-axis standard deviations, i.e. ``cov = diag(std^2)``; the four Gaussian ones are
:data:`GAUSSIAN_CASES`):

    name               cov_base (rot, tra)   cov_tcp (rot, tra)                   cov_cam (rot, tra x/y/z)
    robot_isotropic    0.1 deg, 0.2 mm       0.1 deg, 0.2 mm                      0
    robot_anisotropic  0.1 deg, 0.2 mm       0.1 deg, 0.2 mm; tool z 0.4 deg,     0
                                             0.8 mm (std 4x about / along z)
    robot_camera       0.1 deg, 0.2 mm       0.1 deg, 0.2 mm                      0.05 deg, 0.2/0.2/0.8 mm
    camera_dominant    0.01 deg, 0.02 mm     0.01 deg, 0.02 mm                    0.05 deg, 0.2/0.2/0.8 mm
    robot_camera_distance   as robot_camera, camera covariance x (d / 0.4 m)^2, d = camera-target distance

Reasoning: a calibrated industrial arm repeats to ~0.02-0.05 mm but its *absolute* pose error (what the
calibration sees) is a few tenths of a mm and a few hundredths to tenths of a degree, split here between
the base side (joint offsets near the base, lever arm to the tcp) and the tool side (wrist). A checkerboard
PnP at 0.3-0.7 m with a ~1000 px focal length gives a target orientation to ~0.02-0.1 deg and its position
to ~0.1-0.3 mm across the image but 3-5 times worse in depth (along the optical axis z). "camera_dominant"
is a laser-tracker-class robot (10x better than robot_isotropic) with the same camera.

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
(both as in :func:`gtsam_handeye.poses.pose_difference`, to first order).

This module uses numpy and gtsam only (and the package's core and :mod:`.simulation`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Literal

import gtsam
import numpy as np

from .. import initialization
from ..poses import random_unit_vector, se3, se3_inv, so3_exp
from . import simulation

Setup = Literal["eye_in_hand", "eye_to_hand"]
Distribution = Literal["gaussian", "student_t"]
OutlierKind = Literal["flip", "gross"]
#: A camera covariance: one (6, 6) matrix, an (N, 6, 6) stack, or a function of one true ``cam_T_target``
#: (4, 4) returning its (6, 6) covariance.
CameraCovariance = np.ndarray | Callable[[np.ndarray], np.ndarray]

SETUPS: tuple[str, str] = ("eye_in_hand", "eye_to_hand")
OUTLIER_KINDS: tuple[str, str] = ("flip", "gross")
#: Degrees of freedom of the heavy-tailed (Student-t) variant.
DEFAULT_NU: float = 3.0
#: Central-difference step [rad or m] of every numerical derivative here.
DIFF_STEP: float = 1e-6

ROBOT_ROT_STD_RAD: float = float(np.deg2rad(0.1))
"""Robot per-axis rotation std [rad] in each of the base and the tcp frame (0.1 deg)."""
ROBOT_TRA_STD_M: float = 0.2e-3
"""Robot per-axis translation std [m] in each of the base and the tcp frame (0.2 mm)."""
TOOL_Z_FACTOR: float = 4.0
"""robot_anisotropic: std factor of the rotation about and translation along the tool (tcp) z axis."""
CAMERA_ROT_STD_RAD: float = float(np.deg2rad(0.05))
"""Camera (PnP) per-axis rotation std [rad] (0.05 deg)."""
CAMERA_TRA_STD_M: tuple[float, float, float] = (0.2e-3, 0.2e-3, 0.8e-3)
"""Camera (PnP) translation std along camera x, y, z [m]; z is the optical axis (depth)."""
CAMERA_DOMINANT_ROBOT_FACTOR: float = 0.1
"""camera_dominant: the robot's stds relative to robot_isotropic."""
DISTANCE_REFERENCE_M: float = 0.4
"""robot_camera_distance: camera-target distance [m] at which the camera covariance is robot_camera's."""

GROSS_ROT_RANGE_RAD: tuple[float, float] = (float(np.deg2rad(10.0)), float(np.deg2rad(90.0)))
"""Gross camera outliers: rotation error angle, uniform in [low, high] [rad]."""
GROSS_TRA_RANGE_M: tuple[float, float] = (0.020, 0.200)
"""Gross camera outliers: translation error length, uniform in [low, high] [m]."""

CAP_STATIONS: int = 30
"""Cap geometry: number of stations."""
CAP_DISTANCE_RANGE_M: tuple[float, float] = (0.30, 0.70)
"""Cap geometry: camera-to-aim-point distance, uniform in [low, high) [m]."""
CAP_MAX_TILT_RAD: float = float(np.deg2rad(65.0))
"""Cap geometry: largest angle between the line of sight and the target normal [rad]."""
CAP_ROLL_RANGE_RAD: tuple[float, float] = (-np.pi / 2, np.pi / 2)
"""Cap geometry: camera roll about its optical axis, uniform in [low, high) [rad]."""
CAP_AIM_RADIUS_M: float = 0.05
"""Cap geometry: each optical axis aims at a point uniform in a disc of this radius in the target plane [m]."""
CAP_HAND_EYE_NORM_M: float = 0.10
"""Cap geometry: |t| of ``tcp_T_cam`` [m] (a camera on the flange)."""
CAP_ROBOT_WORLD_NORM_M: float = 0.60
"""Cap geometry: |t| of ``base_T_target`` [m] (a target on the table in front of the robot)."""


# ----------------------------------------------------------------------------------------------
# SE(3) helpers (gtsam's exponential and logarithm, [omega; v] order)
# ----------------------------------------------------------------------------------------------


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """``Exp(xi)`` (4, 4) of a tangent vector (6,) ``[omega (rad); v (m)]`` (``gtsam.Pose3.Expmap``)."""
    return np.asarray(gtsam.Pose3.Expmap(np.asarray(xi, dtype=float)).matrix(), dtype=float)


def se3_exp_stack(xi: np.ndarray) -> np.ndarray:
    """``Exp`` of each row of an (N, 6) array of tangent vectors: (N, 4, 4)."""
    return np.array([se3_exp(x) for x in np.asarray(xi, dtype=float).reshape(-1, 6)]).reshape(-1, 4, 4)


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
# Geometries (the truth)
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Truth:
    """The noise-free stations of one calibration set-up (compare fields with ``np.array_equal``).

    Attributes:
        geometry: name of the geometry that produced it.
        setup: "eye_in_hand" or "eye_to_hand".
        tcp_T_mounted: (4, 4) true hand-eye X (eye-in-hand ``tcp_T_cam``) [m].
        base_T_fixed: (4, 4) true robot-world Z (eye-in-hand ``base_T_target``) [m].
        base_T_tcp: (N, 4, 4) true robot poses, ``Z @ fixed_T_mounted[i] @ inv(X)`` [m].
        cam_T_target: (N, 4, 4) true camera poses of the target [m].
    """

    geometry: str
    setup: str
    tcp_T_mounted: np.ndarray
    base_T_fixed: np.ndarray
    base_T_tcp: np.ndarray
    cam_T_target: np.ndarray

    @property
    def n(self) -> int:
        """Number of stations N."""
        return len(self.base_T_tcp)


def fixed_T_mounted_of(cam_T_target: np.ndarray, setup: str) -> np.ndarray:
    """``fixed_T_mounted`` (N, 4, 4): eye-in-hand ``inv(cam_T_target)``, eye-to-hand ``cam_T_target`` (a copy)."""
    _check_setup(setup)
    T = np.asarray(cam_T_target, dtype=float)
    return se3_inv(T) if setup == "eye_in_hand" else T.copy()


def truth_from_stations(
    geometry: str, setup: str, tcp_T_mounted: np.ndarray, base_T_fixed: np.ndarray, cam_T_target: np.ndarray
) -> Truth:
    """A :class:`Truth` from the unknowns and the true camera readings; the robot poses close the loop.

    Args:
        geometry: a name for the geometry.
        setup: "eye_in_hand" or "eye_to_hand".
        tcp_T_mounted: (4, 4) hand-eye X [m].
        base_T_fixed: (4, 4) robot-world Z [m].
        cam_T_target: (N, 4, 4) true camera poses of the target [m].

    Returns:
        The truth, with ``base_T_tcp[i] = Z @ fixed_T_mounted[i] @ inv(X)``.
    """
    X, Z = np.array(tcp_T_mounted, dtype=float), np.array(base_T_fixed, dtype=float)
    C = np.array(cam_T_target, dtype=float)
    return Truth(geometry, setup, X, Z, Z @ fixed_T_mounted_of(C, setup) @ se3_inv(X), C)


def paper_geometry(rng: np.random.Generator) -> Truth:
    """The paper's set-up (Sec. IV), eye-in-hand: :func:`.simulation.simulate` without noise.

    18 stations at 25 and 45 cm above the target on the grid x, y in {-30, 0, 30} cm, all looking at the
    target origin (roll +-45 deg), random ``tcp_T_cam`` and ``base_T_target`` with |t| = 30 cm.

    Args:
        rng: source of the random poses (advanced in place; draws as ``simulate``).

    Returns:
        The truth, ``geometry="paper"``.
    """
    d = simulation.simulate(rng, 0)
    return truth_from_stations("paper", "eye_in_hand", d.tcp_T_cam, d.base_T_target, d.cam_T_target)


def cap_stations(
    rng: np.random.Generator,
    n: int = CAP_STATIONS,
    distance_range_m: tuple[float, float] = CAP_DISTANCE_RANGE_M,
    max_tilt_rad: float = CAP_MAX_TILT_RAD,
    roll_range_rad: tuple[float, float] = CAP_ROLL_RANGE_RAD,
    aim_radius_m: float = CAP_AIM_RADIUS_M,
) -> np.ndarray:
    """Camera stations ``target_T_cam`` (n, 4, 4) on a spherical cap above the target.

    Per station, in this order: an aim point uniform in the disc of radius ``aim_radius_m`` in the target
    plane z = 0; a viewing direction uniform in area on the cap of half-angle ``max_tilt_rad`` around the
    target normal +z (``cos(tilt)`` uniform, azimuth uniform); a distance uniform in ``distance_range_m``;
    a roll uniform in ``roll_range_rad`` about the optical axis (as
    :func:`.simulation.camera_looking_at_origin`). The camera looks along its +z at the aim point.

    Args:
        rng: source of randomness.
        n: number of stations.
        distance_range_m: [low, high) of the camera-to-aim-point distance [m].
        max_tilt_rad: largest tilt of the line of sight from the target normal [rad], < pi / 2.
        roll_range_rad: [low, high) of the roll [rad].
        aim_radius_m: radius of the aim disc [m].

    Returns:
        (n, 4, 4) pose of the camera in the target [m].
    """
    out = np.empty((n, 4, 4))
    for k in range(n):
        r, phi = aim_radius_m * np.sqrt(rng.uniform()), rng.uniform(0.0, 2 * np.pi)
        aim = np.array([r * np.cos(phi), r * np.sin(phi), 0.0])
        cos_tilt = rng.uniform(np.cos(max_tilt_rad), 1.0)
        azimuth = rng.uniform(0.0, 2 * np.pi)
        sin_tilt = np.sqrt(1.0 - cos_tilt**2)
        direction = np.array([sin_tilt * np.cos(azimuth), sin_tilt * np.sin(azimuth), cos_tilt])
        distance = rng.uniform(*distance_range_m)
        roll = rng.uniform(*roll_range_rad)
        local = simulation.camera_looking_at_origin(distance * direction, roll)
        out[k] = se3(np.eye(3), aim) @ local
    return out


def cap_geometry(rng: np.random.Generator, n: int = CAP_STATIONS) -> Truth:
    """A second eye-in-hand geometry: ``n`` stations on a spherical cap around the target (:func:`cap_stations`).

    Draws, in this order: ``tcp_T_cam`` (uniform rotation, |t| = :data:`CAP_HAND_EYE_NORM_M` = 10 cm),
    ``base_T_target`` (uniform rotation, |t| = :data:`CAP_ROBOT_WORLD_NORM_M` = 60 cm), then the stations:
    distances 0.3-0.7 m, tilts up to 65 deg from the target normal, roll +-90 deg, aim points within 5 cm of
    the target origin. Compared with the paper's grid: more stations, a continuous spread of distances and
    tilts, wider rolls, a short hand-eye lever and a longer robot-world one.

    Args:
        rng: source of randomness (advanced in place).
        n: number of stations.

    Returns:
        The truth, ``geometry="cap"``.
    """
    tcp_T_cam = simulation.random_hand_eye(rng, CAP_HAND_EYE_NORM_M)
    base_T_target = simulation.random_hand_eye(rng, CAP_ROBOT_WORLD_NORM_M)
    target_T_cam = cap_stations(rng, n)
    return truth_from_stations("cap", "eye_in_hand", tcp_T_cam, base_T_target, se3_inv(target_T_cam))


def paper_geometry_eye_to_hand(rng: np.random.Generator) -> Truth:
    """Eye-to-hand counterpart of :func:`paper_geometry`: the camera is fixed, the target is on the tcp.

    Draws ``tcp_T_target`` and ``base_T_cam`` (|t| = 30 cm), then the paper's 18 relative poses as seen from
    the camera (``cam_T_target = inv(paper_camera_stations)``).

    Args:
        rng: source of randomness.

    Returns:
        The truth, ``setup="eye_to_hand"``, ``tcp_T_mounted = tcp_T_target``, ``base_T_fixed = base_T_cam``.
    """
    tcp_T_target = simulation.random_hand_eye(rng)
    base_T_cam = simulation.random_hand_eye(rng)
    cam_T_target = se3_inv(simulation.paper_camera_stations(rng))
    return truth_from_stations("paper_eye_to_hand", "eye_to_hand", tcp_T_target, base_T_cam, cam_T_target)


#: The two eye-in-hand geometries by name: ``f(rng) -> Truth``.
GEOMETRIES: dict[str, Callable[[np.random.Generator], Truth]] = {"paper": paper_geometry, "cap": cap_geometry}


# ----------------------------------------------------------------------------------------------
# Noise cases and sampling
# ----------------------------------------------------------------------------------------------


def diagonal_covariance(rot_std_rad: float | np.ndarray, tra_std_m: float | np.ndarray) -> np.ndarray:
    """A (6, 6) diagonal covariance ``diag([rot_std^2] * 3 + [tra_std^2] * 3)`` (scalars or (3,) per-axis stds)."""
    rot = np.broadcast_to(np.asarray(rot_std_rad, dtype=float), (3,))
    tra = np.broadcast_to(np.asarray(tra_std_m, dtype=float), (3,))
    return np.diag(np.concatenate([rot, tra]) ** 2)


@dataclass(frozen=True)
class DistanceScaledCovariance:
    """A camera covariance that grows with the camera-target distance: ``covariance * (d / d_ref)^exponent``.

    ``d = |t|`` of the true ``cam_T_target`` (the distance of the target origin from the camera centre).
    The default exponent 2 makes every standard deviation proportional to the distance. A picklable
    callable for :attr:`NoiseCase.cov_cam`.

    Attributes:
        covariance: (6, 6) covariance at the reference distance [rad^2, m^2].
        reference_distance_m: d_ref [m], > 0.
        exponent: power of the distance ratio.
    """

    covariance: np.ndarray
    reference_distance_m: float = DISTANCE_REFERENCE_M
    exponent: float = 2.0

    def __call__(self, cam_T_target: np.ndarray) -> np.ndarray:
        """The (6, 6) covariance at the station with true pose ``cam_T_target`` (4, 4)."""
        d = float(np.linalg.norm(np.asarray(cam_T_target, dtype=float)[:3, 3]))
        return np.asarray(self.covariance, dtype=float) * (d / self.reference_distance_m) ** self.exponent


@dataclass(frozen=True, eq=False)
class NoiseCase:
    """One noise configuration (the module docstring gives the model).

    Attributes:
        name: short name.
        description: one line with the magnitudes.
        cov_base: (6, 6) covariance of ``e_B`` (robot error in the base axes) [rad^2, m^2].
        cov_tcp: (6, 6) covariance of ``e_T`` (robot error in the tcp axes).
        cov_cam: covariance of ``e_C`` (camera error in the camera axes): (6, 6), (N, 6, 6) or a callable of
            one true ``cam_T_target`` (4, 4) -> (6, 6).
        distribution: "gaussian" or "student_t" (multivariate, same covariance).
        nu: degrees of freedom of "student_t", > 2.
    """

    name: str
    description: str
    cov_base: np.ndarray
    cov_tcp: np.ndarray
    cov_cam: CameraCovariance = field(default_factory=lambda: np.zeros((6, 6)))
    distribution: str = "gaussian"
    nu: float = DEFAULT_NU

    def camera_covariances(self, cam_T_target: np.ndarray) -> np.ndarray:
        """The per-station camera covariances (N, 6, 6) for the true camera poses ``cam_T_target`` (N, 4, 4).

        Raises:
            ValueError: an (M, 6, 6) stack with M != N, or a matrix of the wrong shape.
        """
        C = np.asarray(cam_T_target, dtype=float)
        if callable(self.cov_cam):
            out = np.array([np.asarray(self.cov_cam(T), dtype=float) for T in C]).reshape(len(C), 6, 6)
        else:
            cov = np.asarray(self.cov_cam, dtype=float)
            if cov.shape == (6, 6):
                out = np.broadcast_to(cov, (len(C), 6, 6)).copy()
            elif cov.shape == (len(C), 6, 6):
                out = cov.copy()
            else:
                raise ValueError(f"cov_cam must be (6, 6), ({len(C)}, 6, 6) or a callable, got shape {cov.shape}")
        return out


def _robot_cov(factor: float = 1.0) -> np.ndarray:
    return diagonal_covariance(factor * ROBOT_ROT_STD_RAD, factor * ROBOT_TRA_STD_M)


def _camera_cov() -> np.ndarray:
    return diagonal_covariance(CAMERA_ROT_STD_RAD, np.array(CAMERA_TRA_STD_M))


def _anisotropic_tcp_cov() -> np.ndarray:
    z = np.array([1.0, 1.0, TOOL_Z_FACTOR])
    return diagonal_covariance(ROBOT_ROT_STD_RAD * z, ROBOT_TRA_STD_M * z)


#: The cases by name (module docstring); the first four are :data:`GAUSSIAN_CASES`.
CASES: dict[str, NoiseCase] = {
    "robot_isotropic": NoiseCase(
        "robot_isotropic", "robot 0.1 deg / 0.2 mm per axis in base and tcp, camera exact",
        _robot_cov(), _robot_cov()),
    "robot_anisotropic": NoiseCase(
        "robot_anisotropic", "as robot_isotropic, tcp error about/along tool z 0.4 deg / 0.8 mm (std 4x)",
        _robot_cov(), _anisotropic_tcp_cov()),
    "robot_camera": NoiseCase(
        "robot_camera", "robot_isotropic + camera 0.05 deg, 0.2/0.2/0.8 mm (x/y/z) per axis",
        _robot_cov(), _robot_cov(), _camera_cov()),
    "camera_dominant": NoiseCase(
        "camera_dominant", "robot 0.01 deg / 0.02 mm per axis, camera 0.05 deg, 0.2/0.2/0.8 mm",
        _robot_cov(CAMERA_DOMINANT_ROBOT_FACTOR), _robot_cov(CAMERA_DOMINANT_ROBOT_FACTOR), _camera_cov()),
    "robot_camera_distance": NoiseCase(
        "robot_camera_distance", "robot_camera with the camera covariance x (d / 0.4 m)^2",
        _robot_cov(), _robot_cov(), DistanceScaledCovariance(_camera_cov())),
}
#: The four Gaussian cases of the benchmark, in order (1) to (4).
GAUSSIAN_CASES: tuple[str, ...] = ("robot_isotropic", "robot_anisotropic", "robot_camera", "camera_dominant")


def heavy_tailed(case: NoiseCase, nu: float = DEFAULT_NU) -> NoiseCase:
    """The same case with multivariate Student-t noise of ``nu`` degrees of freedom and the same covariances.

    Args:
        case: a case.
        nu: degrees of freedom, > 2 (the covariance exists only then).

    Returns:
        A new case named ``"<name>_t<nu>"``.

    Raises:
        ValueError: ``nu <= 2``.
    """
    if not nu > 2:
        raise ValueError(f"nu must be > 2 for a finite covariance, got {nu!r}")
    return replace(case, name=f"{case.name}_t{nu:g}", description=f"{case.description}; Student-t, nu = {nu:g}",
                   distribution="student_t", nu=float(nu))


def covariance_sqrt(cov: np.ndarray) -> np.ndarray:
    """A square root ``S`` with ``S @ S.T == cov`` of a symmetric positive semi-definite (..., 6, 6) matrix.

    Eigen-decomposition based, so singular (e.g. zero) covariances are fine; tiny negative eigenvalues
    from round-off are clipped to zero.
    """
    cov = np.asarray(cov, dtype=float)
    w, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, -1, -2)))
    return V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


def sample_noise(
    rng: np.random.Generator, covariances: np.ndarray, distribution: str = "gaussian", nu: float = DEFAULT_NU
) -> np.ndarray:
    """One zero-mean 6-vector per station with the given covariances.

    Draws ``z ~ N(0, I)`` of shape (N, 6) first, then (Student-t only) ``w ~ chi^2(nu)`` of shape (N,);
    returns ``S_i z_i`` (Gaussian) or ``S_i z_i sqrt((nu - 2) / w_i)`` (multivariate Student-t, covariance
    ``S_i S_i^T``), with ``S_i`` = :func:`covariance_sqrt` of ``covariances[i]``.

    Args:
        rng: source of randomness.
        covariances: (N, 6, 6) covariances.
        distribution: "gaussian" or "student_t".
        nu: Student-t degrees of freedom, > 2.

    Returns:
        (N, 6) samples.

    Raises:
        ValueError: an unknown distribution or ``nu <= 2``.
    """
    covariances = np.asarray(covariances, dtype=float)
    z = rng.standard_normal(covariances.shape[:-1])
    if len(covariances) and np.all(covariances == covariances[0]):  # one shared covariance: factor it once
        e = z @ covariance_sqrt(covariances[0]).T
    else:
        e = np.einsum("nij,nj->ni", covariance_sqrt(covariances), z)
    if distribution == "gaussian":
        return e
    if distribution == "student_t":
        if not nu > 2:
            raise ValueError(f"nu must be > 2 for a finite covariance, got {nu!r}")
        w = rng.chisquare(nu, size=covariances.shape[:-2])
        return e * np.sqrt((nu - 2.0) / w)[..., None]
    raise ValueError(f"distribution must be 'gaussian' or 'student_t', got {distribution!r}")


# ----------------------------------------------------------------------------------------------
# Perturbations and outliers
# ----------------------------------------------------------------------------------------------


def perturb_robot(base_T_tcp: np.ndarray, base_noise: np.ndarray, tcp_noise: np.ndarray) -> np.ndarray:
    """Robot readings ``Exp(e_B[i]) @ base_T_tcp[i] @ Exp(e_T[i])`` (N, 4, 4).

    Args:
        base_T_tcp: (N, 4, 4) true robot poses [m].
        base_noise: (N, 6) ``e_B``, in the base axes.
        tcp_noise: (N, 6) ``e_T``, in the tcp axes.
    """
    return se3_exp_stack(base_noise) @ np.asarray(base_T_tcp, dtype=float) @ se3_exp_stack(tcp_noise)


def perturb_camera(cam_T_target: np.ndarray, cam_noise: np.ndarray) -> np.ndarray:
    """Camera readings ``Exp(e_C[i]) @ cam_T_target[i]`` (N, 4, 4), ``e_C`` (N, 6) in the camera axes."""
    return se3_exp_stack(cam_noise) @ np.asarray(cam_T_target, dtype=float)


def planar_flip(cam_T_target: np.ndarray) -> np.ndarray:
    """The other PnP solution of a flat target: reflected about the plane through its origin normal to the view.

    With ``u = t / |t|`` the viewing ray to the target origin ``t`` and ``S = I - 2 u u^T``: position
    ``t`` unchanged, in-plane axes ``x' = S x``, ``y' = S y``, normal ``z' = x' cross y' = 2 (u . z) u - z``
    (mirrored about the line of sight); ``R' = S R diag(1, 1, -1)``, a proper rotation. Applying it twice
    gives the input back.

    Args:
        cam_T_target: (4, 4) camera pose of the target [m], target origin not at the camera centre.

    Returns:
        (4, 4) flipped pose.
    """
    T = np.asarray(cam_T_target, dtype=float)
    t = T[:3, 3]
    u = t / np.linalg.norm(t)
    S = np.eye(3) - 2.0 * np.outer(u, u)
    return se3(S @ T[:3, :3] @ np.diag([1.0, 1.0, -1.0]), t)


def gross_camera_error(
    cam_T_target: np.ndarray,
    rng: np.random.Generator,
    rot_range_rad: tuple[float, float] = GROSS_ROT_RANGE_RAD,
    tra_range_m: tuple[float, float] = GROSS_TRA_RANGE_M,
) -> np.ndarray:
    """A grossly wrong camera pose: ``R' = Exp(angle * a) R`` about the target origin, ``t' = t + length * b``.

    Draws, in this order: the angle uniform in ``rot_range_rad``, the axis ``a`` uniform on the sphere, the
    length uniform in ``tra_range_m``, the direction ``b`` uniform (all in the camera axes).

    Args:
        cam_T_target: (4, 4) camera pose of the target [m].
        rng: source of randomness.
        rot_range_rad: [low, high] of the rotation error [rad].
        tra_range_m: [low, high] of the translation error [m].

    Returns:
        (4, 4) wrong pose with ``pose_difference(wrong, cam_T_target) == (angle, length)``.
    """
    T = np.asarray(cam_T_target, dtype=float)
    angle = rng.uniform(*rot_range_rad)
    axis = random_unit_vector(rng)
    length = rng.uniform(*tra_range_m)
    direction = random_unit_vector(rng)
    return se3(so3_exp(angle * axis) @ T[:3, :3], T[:3, 3] + length * direction)


@dataclass(frozen=True, eq=False)
class NoisyDataset:
    """Simulated measurements of a :class:`Truth` under a :class:`NoiseCase` (compare with ``np.array_equal``).

    Attributes:
        truth: the noise-free stations and the true unknowns.
        case: the noise case.
        base_T_tcp: (N, 4, 4) measured robot readings [m].
        cam_T_target: (N, 4, 4) measured camera readings [m], outliers included.
        base_noise: (N, 6) drawn ``e_B``.
        tcp_noise: (N, 6) drawn ``e_T``.
        cam_noise: (N, 6) drawn ``e_C`` (before any outlier replaced a reading).
        camera_covariances: (N, 6, 6) the camera covariance of each station.
        outliers: (N,) bool, the stations whose camera reading is an outlier.
        outlier_kind: "flip", "gross" or None.
    """

    truth: Truth
    case: NoiseCase
    base_T_tcp: np.ndarray
    cam_T_target: np.ndarray
    base_noise: np.ndarray
    tcp_noise: np.ndarray
    cam_noise: np.ndarray
    camera_covariances: np.ndarray
    outliers: np.ndarray
    outlier_kind: str | None

    @property
    def n(self) -> int:
        """Number of stations N."""
        return self.truth.n


def simulate_measurements(
    truth: Truth,
    case: NoiseCase,
    rng: np.random.Generator,
    outlier_fraction: float = 0.0,
    outlier_kind: str | None = None,
) -> NoisyDataset:
    """Noisy robot and camera readings of ``truth`` under ``case``, optionally with camera outliers.

    Draws, in this order: ``e_B``, ``e_T``, ``e_C`` (each :func:`sample_noise`, all stations), then, with
    outliers, a permutation of the stations (the first ``round(outlier_fraction * N)`` become outliers) and
    for "gross" the errors of each outlier in station order. Outliers replace the *noisy* camera reading:
    "flip" by :func:`planar_flip` of it, "gross" by :func:`gross_camera_error` of it.

    Args:
        truth: the noise-free stations.
        case: the noise case.
        rng: source of randomness (advanced in place).
        outlier_fraction: fraction in [0, 1] of stations with an outlier camera reading.
        outlier_kind: "flip" or "gross"; required when ``outlier_fraction > 0``.

    Returns:
        The measurements.

    Raises:
        ValueError: a fraction outside [0, 1], or a missing or unknown outlier kind.
    """
    if not 0.0 <= outlier_fraction <= 1.0:
        raise ValueError(f"outlier_fraction must be in [0, 1], got {outlier_fraction!r}")
    if outlier_fraction > 0 and outlier_kind not in OUTLIER_KINDS:
        raise ValueError(f"outlier_kind must be one of {OUTLIER_KINDS} with outliers, got {outlier_kind!r}")
    n = truth.n
    cam_covs = case.camera_covariances(truth.cam_T_target)
    e_B = sample_noise(rng, np.broadcast_to(case.cov_base, (n, 6, 6)), case.distribution, case.nu)
    e_T = sample_noise(rng, np.broadcast_to(case.cov_tcp, (n, 6, 6)), case.distribution, case.nu)
    e_C = sample_noise(rng, cam_covs, case.distribution, case.nu)
    base_T_tcp = perturb_robot(truth.base_T_tcp, e_B, e_T)
    cam_T_target = perturb_camera(truth.cam_T_target, e_C)
    outliers = np.zeros(n, dtype=bool)
    if outlier_fraction > 0:
        outliers[rng.permutation(n)[: round(outlier_fraction * n)]] = True
        for i in np.flatnonzero(outliers):
            cam_T_target[i] = (planar_flip(cam_T_target[i]) if outlier_kind == "flip"
                               else gross_camera_error(cam_T_target[i], rng))
    return NoisyDataset(truth, case, base_T_tcp, cam_T_target, e_B, e_T, e_C, cam_covs, outliers,
                        outlier_kind if outlier_fraction > 0 else None)


# ----------------------------------------------------------------------------------------------
# Loop residual, its covariance, and the Cramer-Rao bound
# ----------------------------------------------------------------------------------------------


def _check_setup(setup: str) -> None:
    if setup not in SETUPS:
        raise ValueError(f"setup must be one of {SETUPS}, got {setup!r}")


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
    (:meth:`NoiseCase.camera_covariances`). The distribution (Gaussian or Student-t) does not matter: the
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
    Started by default from :func:`gtsam_handeye.initialization.shah`.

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


def case_table(cases: Mapping[str, NoiseCase] | None = None) -> list[tuple[str, str]]:
    """``(name, description)`` of each case (default :data:`CASES`), for printing."""
    return [(name, c.description) for name, c in (CASES if cases is None else cases).items()]


__all__ = [
    "CASES",
    "GAUSSIAN_CASES",
    "GEOMETRIES",
    "OUTLIER_KINDS",
    "CramerRaoBound",
    "DistanceScaledCovariance",
    "NoiseCase",
    "NoisyDataset",
    "OracleResult",
    "Truth",
    "cap_geometry",
    "cap_stations",
    "case_table",
    "covariance_sqrt",
    "cramer_rao_bound",
    "crb_of_case",
    "diagonal_covariance",
    "fixed_T_mounted_of",
    "gross_camera_error",
    "heavy_tailed",
    "loop_residuals",
    "nees",
    "oracle_for",
    "oracle_ml",
    "paper_geometry",
    "paper_geometry_eye_to_hand",
    "parameter_jacobians",
    "perturb_camera",
    "perturb_robot",
    "planar_flip",
    "residual_covariances",
    "residual_noise_jacobians",
    "sample_noise",
    "se3_exp",
    "se3_exp_stack",
    "se3_log_stack",
    "simulate_measurements",
    "tangent_error",
    "truth_from_stations",
]
