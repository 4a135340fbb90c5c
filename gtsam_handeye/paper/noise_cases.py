"""Realistic, exactly tangent-Gaussian noise for hand-eye data (its Cramer-Rao bound: :mod:`.crb`).

A measuring stick for estimators, independent of them: it simulates robot and camera readings whose errors
are Gaussian (or Student-t) *in the SE(3) tangent*, optionally with camera outliers. Its Cramer-Rao bound, the
loop residuals and the oracle are in :mod:`.crb`; the noise-free stations and the geometries in
:mod:`.geometries`, which also gives the frames and conventions (``[omega; v]`` tangents, ``Exp`` =
``gtsam.Pose3.Expmap``, the neutral frame names ``tcp_T_mounted`` / ``base_T_fixed`` of both set-ups).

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
  as at every station of :func:`.geometries.paper_geometry`) the flip equals ``target_T_cam' = Rz(pi) @ target_T_cam
  @ Rz(pi)``: the target turned 180 deg about its normal and the camera rolled 180 deg. Flipped stations of
  such a geometry are therefore *mutually consistent*, with the hand-eye ``X @ Rz(pi)`` and robot-world
  ``Z @ Rz(pi)``; once they (with the fronto-parallel stations, whose flip changes nothing) outnumber the
  others, the data support the wrong solution better than the true one. Aim points off the origin
  (:func:`.geometries.cap_geometry`) break this.
* ``"gross"`` -- :func:`gross_camera_error`, a wrong pose: the target rotated about its own origin by an
  angle uniform in [10, 90] deg about a uniform axis (``R' = R_err R``) and moved by a length uniform in
  [20, 200] mm in a uniform direction (``t' = t + d``), both in the camera axes, so
  ``pose_difference(wrong, right)`` is exactly ``(angle, length)``.

Cases (:data:`CASES`; per-axis standard deviations, i.e. ``cov = diag(std^2)``; the four Gaussian ones are
:data:`GAUSSIAN_CASES`)::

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

This module uses numpy only (and the package's core and :mod:`.geometries`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from gtsam_handeye.geometry.poses import random_unit_vector, se3, so3_exp
from gtsam_handeye.paper.geometries import Truth, se3_exp_stack

#: A camera covariance: one (6, 6) matrix, an (N, 6, 6) stack, or a function of one true ``cam_T_target``
#: (4, 4) returning its (6, 6) covariance.
CameraCovariance = np.ndarray | Callable[[np.ndarray], np.ndarray]

OUTLIER_KINDS: tuple[str, str] = ("flip", "gross")
#: Degrees of freedom of the heavy-tailed (Student-t) variant.
DEFAULT_NU: float = 3.0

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


def case_table(cases: Mapping[str, NoiseCase] | None = None) -> list[tuple[str, str]]:
    """``(name, description)`` of each case (default :data:`CASES`), for printing."""
    return [(name, c.description) for name, c in (CASES if cases is None else cases).items()]


__all__ = [
    "CAMERA_ROT_STD_RAD",
    "CAMERA_TRA_STD_M",
    "CASES",
    "DEFAULT_NU",
    "GAUSSIAN_CASES",
    "OUTLIER_KINDS",
    "DistanceScaledCovariance",
    "NoiseCase",
    "NoisyDataset",
    "case_table",
    "covariance_sqrt",
    "diagonal_covariance",
    "gross_camera_error",
    "heavy_tailed",
    "perturb_camera",
    "perturb_robot",
    "planar_flip",
    "sample_noise",
    "simulate_measurements",
]
