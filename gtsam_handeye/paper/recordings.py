"""Simulated continuous recordings for hand-eye calibration with visual odometry and sensor streams.

Frames, the ``a_T_b`` convention and the letters: ``docs/frames.md``. Poses are (4, 4) float arrays, metres
and radians, except the camera's translations, which are in *camera units* (metres / ``scale``; ``scale`` is
metres per camera unit, as in :mod:`gtsam_handeye.start.initialization_scale`). Eye-in-hand: the camera rides on the
tcp and looks at a target (the scene) about 0.5 m away. Ground truth at every time t::

    base_T_tcp(t) @ tcp_T_cam = base_T_target @ target_T_cam(t)

The recording (:func:`simulate_recording`):

* **Motion.** ``base_T_tcp(t) = base_T_tcp0 @ (Exp(w(t)), p(t))`` (:class:`SmoothTrajectory`, defined at any t):
  each of the 3 rotation [rad] and 3 translation [m] components, in the axes of the nominal tcp
  ``base_T_tcp0``, is a sum of 3 sinusoids with frequencies in [0.15, 0.8] Hz, random phases and a total
  amplitude (the sum of the 3 amplitudes, a bound on the excursion) of 15-25 deg (rotation) or 0.10-0.15 m
  (translation). At the nominal pose the camera is 0.45-0.55 m above the target, looking at its origin; along
  the motion the target stays 0.3-0.75 m away and within ~45 deg of the optical axis.
* **Robot stream.** Stamps ``robot_stamps`` at ``robot_rate`` on the robot clock, covering
  [-0.5, duration + 0.5] s (margins of 0.5 s, so camera stamps shifted by an offset below 0.5 s stay inside).
  Readings ``base_T_tcp = base_T_tcp(t) @ (Exp(n_rot), n_tra)``, ``n_rot ~ N(0, robot_sigma_rot^2 I)`` [rad],
  ``n_tra ~ N(0, robot_sigma_tra^2 I)`` [m] in the tcp frame, independent per sample.
* **Camera frames.** Captured at the true robot-clock times ``t_k = k / camera_rate`` in [0, duration];
  ``round(drop * count)`` of them removed at random (the kept ones keep their index ``k``). Camera stamps
  ``t_k + time_offset + N(0, jitter^2)`` on the camera clock (jitter is a stamp error only: the image is
  taken at ``t_k``). Pairing a camera stamp ``c`` with the robot stream therefore needs ``c - time_offset``.
* **Visual odometry.** The VO map ("world") starts at the target frame and drifts as a random walk over the
  frame index k (dropped frames included): ``base_T_world[0] = base_T_target``,
  ``base_T_world[k] = base_T_world[k-1] @ (Exp(d_rot), d_tra)``, ``d_rot ~ N(0, drift_rot^2 I)`` [rad],
  ``d_tra ~ N(0, drift_tra^2 I)`` [m]. Each frame's VO pose carries independent white noise in the camera frame,
  ``world_T~cam = world_T_cam @ (Exp(e_rot), e_tra)``, ``e_rot ~ N(0, vo_sigma_rot^2 I)`` [rad],
  ``e_tra ~ N(0, vo_sigma_tra^2 I)`` [m]; finally every translation is divided by ``scale``. The output
  ``cam_T_target[i] = inv(world_T~cam)`` with translation / scale: the (drifting) VO map in the camera.

Randomness: one ``numpy.random.SeedSequence(seed)`` spawns independent streams for the trajectory and frames,
the robot noise, the drop, the jitter, the drift and the VO noise; each stream draws standard normals of a
fixed shape that the sigmas only multiply. So recordings with the same seed, duration and rates share the
trajectory and noise realisations (e.g. ``scale=2`` only halves the camera translations, and a larger
``drop`` removes a superset of the frames).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from gtsam_handeye.geometry import timing
from gtsam_handeye.geometry.poses import (
    random_rotation,
    se3,
    se3_inv,
    so3_exp_stack,
)
from gtsam_handeye.paper.simulation import camera_looking_at_origin, random_hand_eye

__all__ = [
    "ROBOT_MARGIN_S",
    "Recording",
    "RecordingSettings",
    "SmoothTrajectory",
    "simulate_recording",
    "stride_motions",
]

ROBOT_MARGIN_S: float = 0.5
"""The robot stream starts this long before the first camera frame and ends this long after the last [s]."""
FREQUENCY_RANGE_HZ: tuple[float, float] = (0.15, 0.8)
"""Frequencies of the trajectory's sinusoids [Hz]."""
ROTATION_AMPLITUDE_RANGE_RAD: tuple[float, float] = (float(np.deg2rad(15.0)), float(np.deg2rad(25.0)))
"""Total amplitude of each rotation component of the trajectory [rad]."""
TRANSLATION_AMPLITUDE_RANGE_M: tuple[float, float] = (0.10, 0.15)
"""Total amplitude of each translation component of the trajectory [m]."""
N_SINUSOIDS: int = 3
"""Sinusoids per trajectory component."""


# ----------------------------------------------------------------------------------------------
# Vectorised SO(3) / SE(3) helpers
# ----------------------------------------------------------------------------------------------


def _se3_stack(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous (N, 4, 4) matrices from rotations (N, 3, 3) and translations (N, 3)."""
    T = np.zeros((len(R), 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R, t, 1.0
    return T


def _exp_perturbations(xi: np.ndarray) -> np.ndarray:
    """(N, 4, 4) ``(Exp(omega), v)`` of perturbations (N, 6) ``[omega (rad); v (m)]``."""
    return _se3_stack(so3_exp_stack(xi[:, :3]), xi[:, 3:])


def _cumulative_products(M: np.ndarray) -> np.ndarray:
    """Inclusive prefix products ``P[i] = M[0] @ M[1] @ ... @ M[i]`` of (N, k, k) matrices, in log2(N) batched steps."""
    P = np.array(M, dtype=float, copy=True)
    step = 1
    while step < len(P):
        P[step:] = P[:-step] @ P[step:]  # the right-hand side is evaluated before the assignment
        step *= 2
    return P


def stride_motions(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Eye-in-hand motions between stations ``i`` and ``j = i + stride``: ``(tcp_i_T_tcp_j, cam_i_T_cam_j)``.

    ``tcp_i_T_tcp_j = inv(base_T_tcp[i]) @ base_T_tcp[j]``, ``cam_i_T_cam_j = cam_T_target[i] @ inv(cam_T_target[j])``
    (the camera motion in the camera's units), each (n - stride, 4, 4).
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    A = np.asarray(base_T_tcp, dtype=float)
    C = np.asarray(cam_T_target, dtype=float)
    return se3_inv(A[:-stride]) @ A[stride:], C[:-stride] @ se3_inv(C[stride:])


# ----------------------------------------------------------------------------------------------
# The trajectory and the recording
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SmoothTrajectory:
    """A smooth tcp trajectory ``base_T_tcp(t) = base_T_tcp0 @ (Exp(w(t)), p(t))``, defined at any time t [s].

    ``[w(t); p(t)] = sum_k amplitudes[:, k] * sin(2 pi frequencies[:, k] t + phases[:, k])``, rotation first
    ([rad], then [m]), in the axes of the nominal tcp frame.

    Attributes:
        base_T_tcp0: (4, 4) nominal pose of the tcp in the base [m].
        frequencies: (6, K) [Hz].
        amplitudes: (6, K) [rad] for rows 0-2, [m] for rows 3-5.
        phases: (6, K) [rad].
    """

    base_T_tcp0: np.ndarray
    frequencies: np.ndarray
    amplitudes: np.ndarray
    phases: np.ndarray

    def perturbations(self, times: np.ndarray) -> np.ndarray:
        """``[w(t); p(t)]`` (T, 6) at times (T,) [s]."""
        t = np.asarray(times, dtype=float).reshape(-1)
        arg = 2.0 * np.pi * self.frequencies[None] * t[:, None, None] + self.phases[None]
        return np.einsum("jk,tjk->tj", self.amplitudes, np.sin(arg))

    def __call__(self, times: np.ndarray) -> np.ndarray:
        """True ``base_T_tcp`` (T, 4, 4) [m] at times (T,) [s] on the robot clock."""
        return self.base_T_tcp0 @ _exp_perturbations(self.perturbations(times))


@dataclass(frozen=True, eq=False)
class Recording:
    """One simulated eye-in-hand recording: a robot stream and a monocular-VO camera stream.

    Arrays are compared with ``np.array_equal`` (``eq=False``).

    Attributes:
        robot_stamps: (M,) robot stamps [s], robot clock, at ``robot_rate`` over [-0.5, duration + 0.5].
        base_T_tcp: (M, 4, 4) robot readings (noisy), pose of the tcp in the base [m].
        camera_stamps: (n,) camera stamps [s], camera clock: ``capture_times + time_offset + jitter noise``.
        cam_T_target: (n, 4, 4) VO poses: the (drifting) VO map in the camera, translations in camera units.
        capture_times: (n,) true capture times [s] on the robot clock (``frame_indices / camera_rate``).
        frame_indices: (n,) index k of each kept frame among all captured ones (gaps where frames were dropped).
        base_T_tcp_at_camera: (n, 4, 4) noise-free robot poses at the capture times [m].
        tcp_T_cam: (4, 4) true hand-eye, pose of the camera in the tcp [m].
        base_T_target: (4, 4) true pose of the target (where the VO map starts) in the base [m].
        base_T_world: (n, 4, 4) true pose of the drifting VO map in the base at each kept frame [m]; the
            loop ``base_T_tcp_at_camera[i] @ tcp_T_cam = base_T_world[i] @ inv(cam_T_target[i])`` holds
            with the camera translations times ``scale`` when there is no VO noise.
        trajectory: the true tcp trajectory, evaluable at any robot-clock time.
        seed: the int seed.
        duration: camera frames span [0, duration] [s].
        camera_rate: camera frame rate [Hz].
        robot_rate: robot sample rate [Hz].
        scale: metres per camera unit.
        time_offset: camera clock minus robot clock [s].
        drift_tra: std of each VO-map translation increment per frame and axis [m].
        drift_rot: std of each VO-map rotation increment per frame and axis [rad].
        vo_sigma_rot: std of the white VO rotation noise per axis [rad], camera frame.
        vo_sigma_tra: std of the white VO translation noise per axis [m], camera frame (before scaling).
        robot_sigma_rot: std of the robot rotation noise per axis [rad], tcp frame.
        robot_sigma_tra: std of the robot translation noise per axis [m], tcp frame.
        jitter: std of the camera stamp noise [s].
        drop: fraction of the captured frames removed.
    """

    robot_stamps: np.ndarray
    base_T_tcp: np.ndarray
    camera_stamps: np.ndarray
    cam_T_target: np.ndarray
    capture_times: np.ndarray
    frame_indices: np.ndarray
    base_T_tcp_at_camera: np.ndarray
    tcp_T_cam: np.ndarray
    base_T_target: np.ndarray
    base_T_world: np.ndarray
    trajectory: SmoothTrajectory
    seed: int
    duration: float
    camera_rate: float
    robot_rate: float
    scale: float
    time_offset: float
    drift_tra: float
    drift_rot: float
    vo_sigma_rot: float
    vo_sigma_tra: float
    robot_sigma_rot: float
    robot_sigma_tra: float
    jitter: float
    drop: float

    @property
    def n(self) -> int:
        """Number of camera frames n."""
        return len(self.capture_times)

    def stations(self) -> tuple[np.ndarray, np.ndarray]:
        """Paired stations ``(base_T_tcp (n, 4, 4) [m], cam_T_target (n, 4, 4) [camera units])``, new arrays.

        The robot readings interpolated (:func:`gtsam_handeye.geometry.timing.interpolate`) at each frame's *true*
        capture time, i.e. with perfect time synchronisation; the camera poses as recorded.
        """
        readings = timing.interpolate(self.robot_stamps, self.base_T_tcp, self.capture_times)[0]
        return readings, self.cam_T_target.copy()


@dataclass(frozen=True)
class RecordingSettings:
    """The settings of :func:`simulate_recording` (the module docstring says what each one does); checked when built.

    Attributes:
        duration: camera frames are captured over [0, duration] [s].
        camera_rate: camera frame rate [Hz].
        robot_rate: robot sample rate [Hz].
        scale: metres per camera unit (the camera translations are divided by it).
        drift_tra: std of the VO map's translation increment per frame and axis [m].
        drift_rot: std of the VO map's rotation increment per frame and axis [rad].
        vo_sigma_rot: std of the white VO rotation noise per axis [rad], in the camera frame.
        vo_sigma_tra: std of the white VO translation noise per axis [m], in the camera frame.
        robot_sigma_rot: std of the robot reading's rotation noise per axis [rad], in the tcp frame.
        robot_sigma_tra: std of the robot reading's translation noise per axis [m], in the tcp frame.
        time_offset: camera clock minus robot clock [s] (the camera stamps are shifted by it).
        jitter: std of the camera stamps' noise [s].
        drop: fraction of the camera frames removed at random, in [0, 1).

    Raises:
        ValueError: non-finite settings, non-positive duration, rates or scale, negative stds, or a drop
            outside [0, 1).
    """

    duration: float = 4.0
    camera_rate: float = 30.0
    robot_rate: float = 200.0
    scale: float = 1.0
    drift_tra: float = 0.0
    drift_rot: float = 0.0
    vo_sigma_rot: float = 0.0
    vo_sigma_tra: float = 0.0
    robot_sigma_rot: float = 0.0
    robot_sigma_tra: float = 0.0
    time_offset: float = 0.0
    jitter: float = 0.0
    drop: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = float(getattr(self, f.name))
            if not np.isfinite(value):
                raise ValueError(f"{f.name} must be finite, got {getattr(self, f.name)!r}")
            object.__setattr__(self, f.name, value)
        for name in ("duration", "camera_rate", "robot_rate", "scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("drift_tra", "drift_rot", "vo_sigma_rot", "vo_sigma_tra", "robot_sigma_rot", "robot_sigma_tra",
                     "jitter"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.drop < 1.0:
            raise ValueError(f"drop must be in [0, 1), got {self.drop!r}")


def _random_trajectory(rng: np.random.Generator) -> tuple[SmoothTrajectory, np.ndarray, np.ndarray]:
    """A random smooth trajectory, hand-eye ``tcp_T_cam`` and ``base_T_target`` (camera ~0.5 m from the target)."""
    tcp_T_cam = random_hand_eye(rng, rng.uniform(0.08, 0.12))
    base_T_tcp0 = se3(random_rotation(rng), np.array([0.5, 0.0, 0.4]) + rng.uniform(-0.1, 0.1, 3))
    position = np.array([*rng.uniform(-0.05, 0.05, 2), rng.uniform(0.45, 0.55)])  # camera in the target frame
    target_T_cam0 = camera_looking_at_origin(position, rng.uniform(-np.pi, np.pi))
    base_T_target = base_T_tcp0 @ tcp_T_cam @ se3_inv(target_T_cam0)
    totals = np.concatenate(
        [rng.uniform(*ROTATION_AMPLITUDE_RANGE_RAD, 3), rng.uniform(*TRANSLATION_AMPLITUDE_RANGE_M, 3)]
    )
    weights = rng.uniform(0.5, 1.5, (6, N_SINUSOIDS))
    trajectory = SmoothTrajectory(
        base_T_tcp0=base_T_tcp0,
        frequencies=rng.uniform(*FREQUENCY_RANGE_HZ, (6, N_SINUSOIDS)),
        amplitudes=totals[:, None] * weights / weights.sum(axis=1, keepdims=True),
        phases=rng.uniform(-np.pi, np.pi, (6, N_SINUSOIDS)),
    )
    return trajectory, tcp_T_cam, base_T_target


def simulate_recording(seed: int, settings: RecordingSettings | None = None, **changes: float) -> Recording:
    """Simulate one eye-in-hand recording with a robot stream and monocular visual odometry (see the module).

    Args:
        seed: int seed of all randomness.
        settings: the recording's settings (default: :class:`RecordingSettings` ``()``: 4 s, camera 30 Hz,
            robot 200 Hz, metric, no drift, noise, offset, jitter or drop).
        **changes: settings to change, by the names of :class:`RecordingSettings`' attributes, e.g.
            ``simulate_recording(0, duration=2.0, scale=2.0, drift_tra=1.5e-3)``.

    Returns:
        The :class:`Recording`.

    Raises:
        ValueError: invalid settings, or fewer than 2 camera frames.
        TypeError: a change that is not a setting.
    """
    s = replace(settings if settings is not None else RecordingSettings(), **changes)
    rng_traj, rng_robot, rng_drop, rng_jitter, rng_drift, rng_vo = (
        np.random.default_rng(seq) for seq in np.random.SeedSequence(int(seed)).spawn(6)
    )
    trajectory, tcp_T_cam, base_T_target = _random_trajectory(rng_traj)
    robot_stamps, base_T_tcp = _robot_stream(trajectory, s, rng_robot)

    # Camera frames: all captured indices k, then the kept ones.
    n_frames = int(np.floor(s.duration * s.camera_rate + 1e-9)) + 1
    n_drop = round(s.drop * n_frames)
    if n_frames - n_drop < 2:
        raise ValueError(
            f"only {n_frames - n_drop} camera frames remain (duration {s.duration} s, rate {s.camera_rate} Hz, "
            f"drop {s.drop}); need at least 2"
        )
    keep = np.sort(rng_drop.permutation(n_frames)[n_drop:])
    stamp_noise = rng_jitter.standard_normal(n_frames)
    capture_times = keep / s.camera_rate
    camera_stamps = capture_times + s.time_offset + s.jitter * stamp_noise[keep]
    base_T_tcp_at_camera = trajectory(capture_times)
    base_T_world = _drifting_map(base_T_target, keep, n_frames, s, rng_drift)
    world_T_cam = se3_inv(base_T_world) @ base_T_tcp_at_camera @ tcp_T_cam
    cam_T_target = _visual_odometry(world_T_cam, keep, n_frames, s, rng_vo)
    return Recording(
        robot_stamps=robot_stamps,
        base_T_tcp=base_T_tcp,
        camera_stamps=camera_stamps,
        cam_T_target=cam_T_target,
        capture_times=capture_times,
        frame_indices=keep,
        base_T_tcp_at_camera=base_T_tcp_at_camera,
        tcp_T_cam=tcp_T_cam,
        base_T_target=base_T_target,
        base_T_world=base_T_world,
        trajectory=trajectory,
        seed=int(seed),
        **asdict(s),
    )


def _robot_stream(trajectory: SmoothTrajectory, s: RecordingSettings,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Robot stamps and readings: [-margin, duration + margin] at robot_rate, right-perturbed in the tcp frame."""
    n_robot = int(np.floor((s.duration + 2.0 * ROBOT_MARGIN_S) * s.robot_rate + 1e-9)) + 1
    robot_stamps = np.arange(n_robot) / s.robot_rate - ROBOT_MARGIN_S
    robot_noise = rng.standard_normal((n_robot, 6)) * np.repeat([s.robot_sigma_rot, s.robot_sigma_tra], 3)
    return robot_stamps, trajectory(robot_stamps) @ _exp_perturbations(robot_noise)


def _drifting_map(base_T_target: np.ndarray, keep: np.ndarray, n_frames: int, s: RecordingSettings,
                  rng: np.random.Generator) -> np.ndarray:
    """The VO map ``base_T_world`` at the kept frames: a random walk of right increments per frame index
    (dropped frames included), starting at the target."""
    drift_steps = rng.standard_normal((n_frames, 6)) * np.repeat([s.drift_rot, s.drift_tra], 3)
    drift_steps[0] = 0.0
    return base_T_target @ _cumulative_products(_exp_perturbations(drift_steps))[keep]


def _visual_odometry(world_T_cam: np.ndarray, keep: np.ndarray, n_frames: int, s: RecordingSettings,
                     rng: np.random.Generator) -> np.ndarray:
    """The VO poses ``cam_T_target`` (camera units) of the kept frames: white noise in the camera frame."""
    vo_noise = rng.standard_normal((n_frames, 6)) * np.repeat([s.vo_sigma_rot, s.vo_sigma_tra], 3)
    cam_T_target = se3_inv(world_T_cam @ _exp_perturbations(vo_noise[keep]))
    cam_T_target[:, :3, 3] /= s.scale
    return cam_T_target
