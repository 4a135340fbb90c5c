"""The truth of the noise benchmark: noise-free stations (:class:`Truth`) and the geometries that make them.

Frames and conventions: ``docs/frames.md``. ``a_T_b`` is the pose of frame b in frame a, (4, 4) in metres;
tangent vectors and 6x6 covariances are ``[omega (rad); v (m)]``, rotation first, and ``Exp`` is
``gtsam.Pose3.Expmap``. The neutral frame names of the package are used: eye-in-hand the *mounted* frame is
``cam`` and the *fixed* one ``target`` (hand-eye ``tcp_T_mounted = tcp_T_cam``, robot-world
``base_T_fixed = base_T_target``, ``fixed_T_mounted[i] = inv(cam_T_target[i])``); eye-to-hand ``target`` and
``cam`` (``fixed_T_mounted[i] = cam_T_target[i]``). Everything in :mod:`.noise_cases` and :mod:`.crb` works
for both set-ups; the two geometries of :data:`GEOMETRIES` are eye-in-hand, :func:`paper_geometry_eye_to_hand`
is eye-to-hand.

Used by :mod:`.noise_cases` (the noisy readings) and :mod:`.crb` (the bound); numpy and gtsam only (and the
package's core and :mod:`.simulation`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_handeye.geometry.poses import se3, se3_inv
from gtsam_handeye.paper import simulation

SETUPS: tuple[str, str] = ("eye_in_hand", "eye_to_hand")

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
# SE(3) exponential (gtsam's, [omega; v] order) and the set-ups
# ----------------------------------------------------------------------------------------------


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """``Exp(xi)`` (4, 4) of a tangent vector (6,) ``[omega (rad); v (m)]`` (``gtsam.Pose3.Expmap``)."""
    return np.asarray(gtsam.Pose3.Expmap(np.asarray(xi, dtype=float)).matrix(), dtype=float)


def se3_exp_stack(xi: np.ndarray) -> np.ndarray:
    """``Exp`` of each row of an (N, 6) array of tangent vectors: (N, 4, 4)."""
    return np.array([se3_exp(x) for x in np.asarray(xi, dtype=float).reshape(-1, 6)]).reshape(-1, 4, 4)


def _check_setup(setup: str) -> None:
    if setup not in SETUPS:
        raise ValueError(f"setup must be one of {SETUPS}, got {setup!r}")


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


__all__ = [
    "GEOMETRIES",
    "SETUPS",
    "Truth",
    "cap_geometry",
    "cap_stations",
    "fixed_T_mounted_of",
    "paper_geometry",
    "paper_geometry_eye_to_hand",
    "se3_exp",
    "se3_exp_stack",
    "truth_from_stations",
]
