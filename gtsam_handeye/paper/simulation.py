"""Synthetic eye-in-hand calibration data after the paper's simulation (Strobl & Hirzinger 2006, Sec. IV).

Frames, the ``a_T_b`` convention and the letters: ``docs/frames.md``. Poses are (4, 4) float arrays in
metres; the camera's optical axis is its +z axis and the stations lie above the target, at its +z.
Eye-in-hand ground truth, for every station i (A_i X = Z B_i)::

    base_T_tcp[i] @ tcp_T_cam = base_T_target @ target_T_cam[i]

Recipe (paper, Sec. IV): camera stations ``target_T_cam`` at 25 and 45 cm above the target on the grid
x, y in {-30, 0, 30} cm, all looking at the target origin (n = 18); a random hand-eye ``tcp_T_cam`` and
robot-world ``base_T_target`` with |t| = 30 cm; the true robot readings ``base_T_tcp`` follow from the
loop above and are then perturbed (noise model #1: pose noise, #2: motion noise, see
:func:`perturb_pose` and :func:`simulate_stations`). The camera poses are kept noise-free: the paper
takes the robot reading as the dominant error (Sec. II-C).

Choices the paper leaves open, fixed here:
    * Roll of each camera about its optical axis: uniform in :data:`DEFAULT_ROLL_RANGE_RAD`
      = [-pi/4, pi/4) about a reference frame whose x axis is the target x axis projected onto the
      image plane (roll 0 at the centre station: camera x = target x, camera y = -target y,
      looking straight down).
    * Station order: heights outer loop, then x, then y, each in the order given (ascending for the
      defaults); noise model #2 accumulates along this order.
    * Pose noise is a rigid error in each of the base and the tcp frame (:func:`perturb_pose`),
      symmetric under inversion like the paper's metric.

All randomness comes from a ``numpy.random.Generator`` (or an int seed for :func:`simulate`), so every
result is reproducible.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import product

import numpy as np

from gtsam_handeye.geometry.poses import (
    random_rotation,
    random_unit_vector,
    se3,
    se3_inv,
    so3_exp,
    to_matrices,
)

PAPER_SIGMA_ROT_RAD: float = float(np.deg2rad(0.15))
"""Paper's std of the rotation-noise angle, 0.15 deg, in rad (each of the two factors, in base and in tcp)."""
PAPER_SIGMA_TRA_M: float = 0.35e-3
"""Paper's std of the translation-noise length, 0.35 mm, in m."""
PAPER_HEIGHTS_M: tuple[float, ...] = (0.25, 0.45)
"""Paper's station heights above the target [m]."""
PAPER_OFFSETS_M: tuple[float, ...] = (-0.30, 0.0, 0.30)
"""Paper's lateral station offsets in target x and y [m]."""
PAPER_TRANSLATION_NORM_M: float = 0.30
"""Paper's |t| of the hand-eye and robot-world transforms [m]."""
DEFAULT_ROLL_RANGE_RAD: tuple[float, float] = (-np.pi / 4, np.pi / 4)
"""Camera roll about its optical axis, drawn uniformly from [low, high) [rad] (the paper leaves it open).
+-45 deg is a modest, robot-friendly wrist range; on the paper's grid it gives station-to-station
rotations of about 30-165 deg (median ~70 deg), i.e. well spread motion axes, while keeping every
relative rotation clear of pi, where axis-angle based AX = XB methods become ill-conditioned
(a full [-pi, pi) roll puts ~7 % of station pairs above 170 deg)."""
NOISE_MODELS: tuple[int, ...] = (0, 1, 2)
"""0: noise-free readings; 1: independent pose noise per station; 2: noise on each consecutive motion."""

SeedLike = int | np.random.Generator


@dataclass(frozen=True, eq=False)
class SimulatedCalibration:
    """One synthetic eye-in-hand calibration data set (compare fields with ``np.array_equal``).

    Attributes:
        tcp_T_cam: (4, 4) true hand-eye transform, pose of the camera in the tcp [m].
        base_T_target: (4, 4) true robot-world transform, pose of the target in the base.
        target_T_cam: (N, 4, 4) camera stations, pose of the camera in the target (noise-free).
        cam_T_target: (N, 4, 4) their inverses, pose of the target in the camera (what PnP would return; noise-free).
        base_T_tcp_true: (N, 4, 4) true robot poses, pose of the tcp in the base.
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base, perturbed by ``noise_model``.
        noise_model: ``"none"``, ``"pose"`` (paper's #1) or ``"motion"`` (paper's #2).
        sigma_rot_rad: std [rad] of each rotation-noise angle (0 for ``"none"``).
        sigma_tra_m: std [m] of the translation-noise length (0 for ``"none"``).
        seed: the int seed the data were drawn from, or None if a Generator was passed.
    """

    tcp_T_cam: np.ndarray
    base_T_target: np.ndarray
    target_T_cam: np.ndarray
    cam_T_target: np.ndarray
    base_T_tcp_true: np.ndarray
    base_T_tcp: np.ndarray
    noise_model: str
    sigma_rot_rad: float
    sigma_tra_m: float
    seed: int | None

    @property
    def n(self) -> int:
        """Number of stations N."""
        return len(self.target_T_cam)


_NOISE_MODEL_NAMES = {0: "none", 1: "pose", 2: "motion"}


def _check_noise_model(noise_model: int) -> None:
    """Raise ValueError unless ``noise_model`` is one of :data:`NOISE_MODELS`."""
    if noise_model not in NOISE_MODELS:
        raise ValueError(f"noise_model must be one of {NOISE_MODELS}, got {noise_model!r}")


def camera_looking_at_origin(position: np.ndarray, roll_rad: float) -> np.ndarray:
    """Pose ``target_T_cam`` (4, 4) of a camera at ``position`` whose optical axis (+z) hits the target origin.

    Args:
        position: (3,) camera centre in the target frame [m], not at the origin.
        roll_rad: rotation [rad] about the optical axis, from a reference x axis: the target x axis
            projected onto the image plane (the target y axis if x is nearly along the optical axis).

    Returns:
        (4, 4) pose of the camera in the target, right-handed, camera z = -position / |position|.
    """
    p = np.asarray(position, dtype=float)
    z = -p / np.linalg.norm(p)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x0 = ref - (ref @ z) * z
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(z, x0)
    x = np.cos(roll_rad) * x0 + np.sin(roll_rad) * y0
    return se3(np.column_stack([x, np.cross(z, x), z]), p)


def _stations_at(positions: np.ndarray, rng: np.random.Generator, roll_range_rad: tuple[float, float]) -> np.ndarray:
    """(N, 4, 4) ``target_T_cam`` looking at the origin from (N, 3) positions, rolls uniform in the range."""
    rolls = rng.uniform(roll_range_rad[0], roll_range_rad[1], size=len(positions))
    return np.array([camera_looking_at_origin(p, r) for p, r in zip(positions, rolls)])


def paper_camera_stations(
    rng: np.random.Generator,
    heights: Sequence[float] = PAPER_HEIGHTS_M,
    offsets: Sequence[float] = PAPER_OFFSETS_M,
    roll_range_rad: tuple[float, float] = DEFAULT_ROLL_RANGE_RAD,
) -> np.ndarray:
    """The paper's camera stations: a grid above the target, every camera looking at the target origin.

    Args:
        rng: source of the random rolls.
        heights: station heights z above the target [m], each > 0 (paper: 0.25, 0.45).
        offsets: lateral positions x and y in the target frame [m] (paper: -0.30, 0, 0.30).
        roll_range_rad: [low, high) of the uniform roll about the optical axis [rad].

    Returns:
        (len(heights) * len(offsets)**2, 4, 4) ``target_T_cam``, pose of the camera in the target, ordered by height
        (outer loop), then x, then y. The camera at x = y = 0 looks straight down (camera z = -target z).
    """
    positions = np.array([(x, y, h) for h, x, y in product(heights, offsets, offsets)], dtype=float)
    return _stations_at(positions, rng, roll_range_rad)


def verification_stations(
    rng: np.random.Generator,
    n: int,
    height_range_m: tuple[float, float] = (0.20, 0.50),
    lateral_m: float = 0.35,
    roll_range_rad: tuple[float, float] = DEFAULT_ROLL_RANGE_RAD,
) -> np.ndarray:
    """Random further camera stations in the calibration working volume (for the paper's Table I).

    Args:
        rng: source of positions and rolls.
        n: number of stations.
        height_range_m: [low, high) of the uniform height z above the target [m] (> 0).
        lateral_m: x and y uniform in [-lateral_m, lateral_m) [m].
        roll_range_rad: [low, high) of the uniform roll about the optical axis [rad].

    Returns:
        (n, 4, 4) ``target_T_cam``, pose of the camera in the target, each looking at the target origin.
    """
    xy = rng.uniform(-lateral_m, lateral_m, size=(n, 2))
    z = rng.uniform(height_range_m[0], height_range_m[1], size=(n, 1))
    return _stations_at(np.hstack([xy, z]), rng, roll_range_rad)


def random_hand_eye(rng: np.random.Generator, translation_norm: float = PAPER_TRANSLATION_NORM_M) -> np.ndarray:
    """A random rigid transform: uniform (Haar) rotation, translation of fixed norm in a uniform direction.

    Used for the true ``tcp_T_cam`` and ``base_T_target`` (paper: |t| = 0.30 m).

    Args:
        rng: source of randomness.
        translation_norm: |t| [m].

    Returns:
        (4, 4) homogeneous transform.
    """
    return se3(random_rotation(rng), translation_norm * random_unit_vector(rng))


def random_perturbation_vector(rng: np.random.Generator, sigma: float) -> np.ndarray:
    """A (3,) vector of length ~ N(0, sigma) along a uniformly distributed direction.

    A negative length flips the direction, so the norm is half-normal with RMS ``sigma`` (the paper's
    sigma_theta or sigma_t); each component has std ``sigma / sqrt(3)``. Used as a rotation vector
    [rad] and as a translation [m].

    Args:
        rng: source of randomness (draws the length, then the direction).
        sigma: RMS of the length [rad or m].

    Returns:
        (3,) vector.
    """
    return rng.normal(0.0, sigma) * random_unit_vector(rng)


def perturb_pose(T: np.ndarray, rng: np.random.Generator, sigma_rot_rad: float, sigma_tra_m: float) -> np.ndarray:
    """The paper's noise model #1 on one robot reading ``a_T_b`` (e.g. ``base_T_tcp``).

    Reading of Sec. IV and footnote 7 ("rotational errors appear both in S_T and S_B", the tcp and the
    base frame; "the Euclidean residual distances t~t and b~t also present real Gaussian pdfs"): a rigid
    error in each of the two frames,

        noisy = E_a @ T @ E_b,     E_x = (Exp(w_x), d_x)                 x = a (base), b (tcp)

    with rotation vectors ``w_x`` of angle ~ N(0, sigma_rot_rad) about uniform axes and translations
    ``d_x`` of length ~ N(0, sigma_tra_m) in uniform directions (:func:`random_perturbation_vector`),
    drawn in the order w_a, d_a, w_b, d_b. The model is symmetric under inversion (``inv(noisy)`` has
    the same distribution around ``inv(T)``), as the paper's metric is; each frame's rotation error moves
    the other frame's origin by its lever arm, so the residual distances in both frames carry rotation
    noise too. The combined rotation error ``angle(R^T R_noisy)`` has RMS ~ sqrt(2) * sigma_rot_rad.

    (A reading with the rotation noise on the orientation only, positions perturbed by ``d`` alone, makes
    the base-frame position residual noise-free of rotation; it favours one-frame metrics such as FN
    over the paper's symmetric one, contrary to the paper's Fig. 3. See the README.)

    Args:
        T: (4, 4) pose of frame b in frame a.
        rng: source of the noise.
        sigma_rot_rad: std of each rotation angle [rad].
        sigma_tra_m: std of each translation length [m].

    Returns:
        (4, 4) perturbed pose (a new array).
    """
    E_a = se3(so3_exp(random_perturbation_vector(rng, sigma_rot_rad)), random_perturbation_vector(rng, sigma_tra_m))
    E_b = se3(so3_exp(random_perturbation_vector(rng, sigma_rot_rad)), random_perturbation_vector(rng, sigma_tra_m))
    return E_a @ T @ E_b


def true_robot_poses(tcp_T_cam: np.ndarray, base_T_target: np.ndarray, target_T_cam: np.ndarray) -> np.ndarray:
    """True robot poses from the eye-in-hand loop: ``base_T_tcp[i] = base_T_target @ target_T_cam[i] @ cam_T_tcp``.

    Args:
        tcp_T_cam: (4, 4) hand-eye X [m].
        base_T_target: (4, 4) robot-world Z [m].
        target_T_cam: (N, 4, 4) camera stations B_i [m].

    Returns:
        (N, 4, 4) ``base_T_tcp`` (A_i = Z B_i X^-1) [m].
    """
    return base_T_target @ np.asarray(target_T_cam, dtype=float) @ se3_inv(tcp_T_cam)


def simulate_stations(
    rng: np.random.Generator,
    tcp_T_cam: np.ndarray,
    base_T_target: np.ndarray,
    target_T_cam: np.ndarray,
    noise_model: int,
    sigma_rot_rad: float = PAPER_SIGMA_ROT_RAD,
    sigma_tra_m: float = PAPER_SIGMA_TRA_M,
) -> np.ndarray:
    """Noisy robot readings ``base_T_tcp`` for given camera stations (shared by calibration and verification data).

    Noise models:
        0: none, the true poses.
        1: pose noise, :func:`perturb_pose` applied to every true ``base_T_tcp[i]`` independently.
        2: motion noise, :func:`perturb_pose` applied to every true consecutive motion
           ``tcp_i_T_tcp_{i+1} = base_T_tcp[i]^-1 @ base_T_tcp[i+1]`` (rotation noise in tcp_i and
           tcp_{i+1}, translation noise in tcp_i) and the readings chained:
           ``noisy[0] = perturb_pose(base_T_tcp[0])`` (one model-#1 error as the starting pose),
           ``noisy[i+1] = noisy[i] @ perturb_pose(tcp_i_T_tcp_{i+1})``. The pose error grows along
           the station order (a random walk), while each measured motion has model-#1 statistics.

    Args:
        rng: source of the noise (draws in station order).
        tcp_T_cam: (4, 4) true hand-eye, pose of the camera in the tcp.
        base_T_target: (4, 4) true robot-world, pose of the target in the base.
        target_T_cam: (N, 4, 4) camera stations, pose of the camera in the target.
        noise_model: 0, 1 or 2.
        sigma_rot_rad: std of each rotation-noise angle [rad].
        sigma_tra_m: std of the translation-noise length [m].

    Returns:
        (N, 4, 4) robot readings, pose of the tcp in the base.

    Raises:
        ValueError: for an unknown ``noise_model``.
    """
    _check_noise_model(noise_model)
    truth = true_robot_poses(tcp_T_cam, base_T_target, target_T_cam)
    if noise_model == 0:
        return truth
    if noise_model == 1:
        return np.array([perturb_pose(T, rng, sigma_rot_rad, sigma_tra_m) for T in truth])
    noisy = [perturb_pose(truth[0], rng, sigma_rot_rad, sigma_tra_m)]
    for motion in se3_inv(truth[:-1]) @ truth[1:]:
        noisy.append(noisy[-1] @ perturb_pose(motion, rng, sigma_rot_rad, sigma_tra_m))
    return np.array(noisy)


def simulate(
    seed_or_rng: SeedLike,
    noise_model: int = 1,
    sigma_rot_rad: float = PAPER_SIGMA_ROT_RAD,
    sigma_tra_m: float = PAPER_SIGMA_TRA_M,
    target_T_cam: np.ndarray | None = None,
    translation_norm: float = PAPER_TRANSLATION_NORM_M,
) -> SimulatedCalibration:
    """One Monte-Carlo run of the paper's simulation (Sec. IV).

    Draws, in this order: ``tcp_T_cam``, ``base_T_target`` (:func:`random_hand_eye`), the stations
    (:func:`paper_camera_stations`, the paper's grid, unless ``target_T_cam`` is given), then the noise
    (:func:`simulate_stations`).

    Args:
        seed_or_rng: an int seed (``np.random.default_rng(seed)``) or a Generator (advanced in place).
        noise_model: 0 (none), 1 (pose noise, paper's #1) or 2 (motion noise, paper's #2).
        sigma_rot_rad: std of each rotation-noise angle [rad] (paper: 0.15 deg).
        sigma_tra_m: std of the translation-noise length [m] (paper: 0.35 mm).
        target_T_cam: optional (N, 4, 4) camera stations, pose of the camera in the target, used instead of the
            paper's grid (e.g. another grid: ``paper_camera_stations(rng, heights, offsets, roll_range_rad)``).
        translation_norm: |t| of ``tcp_T_cam`` and ``base_T_target`` [m] (paper: 0.30).

    Returns:
        The data set; noise sigmas are recorded as 0 for ``noise_model=0``.

    Raises:
        ValueError: for an unknown ``noise_model``.
    """
    _check_noise_model(noise_model)
    seed: int | None
    if isinstance(seed_or_rng, np.random.Generator):
        seed, rng = None, seed_or_rng
    else:
        seed = int(seed_or_rng)
        rng = np.random.default_rng(seed)
    tcp_T_cam = random_hand_eye(rng, translation_norm)
    base_T_target = random_hand_eye(rng, translation_norm)
    stations = paper_camera_stations(rng) if target_T_cam is None else to_matrices(target_T_cam)
    if noise_model == 0:
        sigma_rot_rad, sigma_tra_m = 0.0, 0.0
    return SimulatedCalibration(
        tcp_T_cam=tcp_T_cam,
        base_T_target=base_T_target,
        target_T_cam=stations,
        cam_T_target=se3_inv(stations),
        base_T_tcp_true=true_robot_poses(tcp_T_cam, base_T_target, stations),
        base_T_tcp=simulate_stations(rng, tcp_T_cam, base_T_target, stations, noise_model, sigma_rot_rad, sigma_tra_m),
        noise_model=_NOISE_MODEL_NAMES[noise_model],
        sigma_rot_rad=float(sigma_rot_rad),
        sigma_tra_m=float(sigma_tra_m),
        seed=seed,
    )
