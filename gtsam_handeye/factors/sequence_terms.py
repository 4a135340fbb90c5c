"""Hand-eye terms for recordings: a drifting camera world and a robot stream on another clock.

Frames: see docs/frames.md (``mounted`` = the sensor frame the tcp carries, ``fixed`` = the frame fixed in
the base: the target, or the map of a visual odometry). Two term kinds beside those of
:mod:`gtsam_handeye.factors.terms`, both with the "gaussian" metric (6 rows per station: the rotation vector and
translation of ``inv(P) @ M``), both usable in a user's graph and with
:class:`~gtsam_handeye.weighting.components.VarianceComponents`:

* :class:`DriftTerm` links the robot-world poses ``base_T_fixed`` of two stations, for a camera world that
  drifts against the robot base (visual odometry) as a random walk:

      base_T_fixed[j] = base_T_fixed[i] @ Exp(w),   w ~ N(0, steps * diag(s_rot^2 I3, s_tra^2 I3)),

  so that a chain of them spans AX=ZB (no drift: one robot-world pose) to a free pose per station. The
  random walk's variances are the "drift" noise group, re-estimated between solves like the sensors'.
  With a scale variable s (a monocular VO's map) the walk's translation is in the sensor's units: its
  residual translation is divided by s. (Written in metres, the drift's likelihood would leave out the
  Jacobian ``s^(3n)`` of the VO's units, and a joint solve would shrink s to shrink the drift: measured,
  scale 2 estimated at 1.67 with 1.5 mm of drift per frame; in the sensor's units it is 2.00.)

* :class:`StreamStationTerm` is an AX=ZB station whose robot reading is interpolated in the robot's
  stream at the camera's stamp minus the clock offset d (a variable, [s]: camera clock minus robot clock;
  a frame stamped t on the camera clock was taken at robot time t - d):

      base_T_tcp(t_i - d) @ tcp_T_mounted = base_T_fixed @ S(fixed_T_mounted[i]),

  with the rotation interpolated on the geodesic and the translation linearly
  (:func:`gtsam_handeye.geometry.timing.interpolate`), and the derivative in d from the stream's rate.

A drift model holds a robot-world pose per station, thousands of keys: its stations and links come in
batches (:mod:`gtsam_handeye.factors.drift_batches`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from gtsam_handeye.factors.terms import (
    HandEyeTerm,
    Jacobians,
    pose_stack,
    read_only,
)
from gtsam_handeye.geometry import residuals, timing
from gtsam_handeye.geometry.poses import adjoint, se3_inv


@dataclass(frozen=True, eq=False)
class DriftTerm(HandEyeTerm):
    """The random-walk link between the robot-world poses of stations i and j (a drifting camera world).

    Residual ``[phi; a]`` of ``inv(base_T_fixed_i) @ base_T_fixed_j`` (6 rows), zero without drift.

    Attributes:
        robot_world_i_key: key of ``base_T_fixed`` at station i (a Pose3).
        robot_world_j_key: key of ``base_T_fixed`` at station j.
        steps: the random walk's length between them (> 0): the drift covariance is ``steps`` times the
            drift group's per-step covariance (e.g. camera frames, or seconds, between the stations).
        metric: "gaussian" (the only one: the drift is a Gaussian random walk).
        scale_key: None (the walk in metres), or the key of the sensor's scale s [m per sensor unit]: the
            walk's translation in sensor units (residual translation / s).
    """

    robot_world_i_key: int
    robot_world_j_key: int
    steps: float = 1.0
    metric: str = "gaussian"
    scale_key: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.metric != "gaussian":
            raise ValueError(f"DriftTerm needs metric='gaussian' (a Gaussian random walk), got {self.metric!r}")
        steps = float(self.steps) if isinstance(self.steps, (int, float, np.floating, np.integer)) else np.nan
        if not np.isfinite(steps) or steps <= 0 or isinstance(self.steps, bool):
            raise ValueError(f"steps must be a positive number (frames or seconds between the stations), got "
                             f"{self.steps!r}")
        object.__setattr__(self, "steps", steps)

    @property
    def size(self) -> int:
        return 1

    def split(self) -> list[DriftTerm]:
        return [self]

    def select(self, mask: np.ndarray) -> DriftTerm:
        if np.asarray(mask, dtype=bool).shape != (1,) or not np.asarray(mask, dtype=bool)[0]:
            raise ValueError("a DriftTerm holds one link: mask must be [True]")
        return self

    @property
    def keys(self) -> tuple[int, ...]:
        keys = (self.robot_world_i_key, self.robot_world_j_key)
        return keys if self.scale_key is None else (*keys, self.scale_key)

    def residual(self, poses: list[np.ndarray], jacobians: bool) -> tuple[np.ndarray, Jacobians]:
        scale = None if self.scale_key is None else float(np.ravel(poses[2])[0])
        return walk_residual(poses[0][None], poses[1][None], scale, jacobians)

    def predict(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        return poses[0][None], poses[1][None]


@dataclass(frozen=True, eq=False)
class StreamStationTerm(HandEyeTerm):
    """AX=ZB stations whose robot readings are interpolated in the robot's stream at ``camera_stamps - d``.

    Attributes:
        hand_eye_key: key of ``tcp_T_mounted`` (a Pose3).
        robot_world_key: key of ``base_T_fixed`` (a Pose3).
        offset_key: key of the clock offset d [s] (a float): camera clock minus robot clock; or None: d is
            held at ``reference_offset`` (a known offset; the stream still gives each station's rate, the
            map of the "clock" noise group).
        robot_stamps: (M,) the robot stream's stamps, strictly increasing [s, robot clock].
        robot_poses: (M, 4, 4) its readings ``base_T_tcp`` [m].
        camera_stamps: (n,) the stations' camera stamps [s, camera clock].
        fixed_T_mounted: (n, 4, 4) the sensor's poses [m, or sensor units with a scale].
        metric: "gaussian" (the only one: its residual is a function of ``inv(P) @ M`` alone).
        scale_key: None, or the key of the sensor's scale [m per sensor unit] (a float).
        reference_offset: the offset [s] at which :attr:`base_T_tcp` is interpolated for the noise model's
            maps (the robot errors' frames; e.g. the start value of d).
    """

    hand_eye_key: int
    robot_world_key: int
    offset_key: int | None
    robot_stamps: np.ndarray
    robot_poses: np.ndarray
    camera_stamps: np.ndarray
    fixed_T_mounted: np.ndarray
    metric: str = "gaussian"
    scale_key: int | None = None
    reference_offset: float = 0.0
    _BATCHED: ClassVar[tuple[str, ...]] = ("fixed_T_mounted",)
    _PER_STATION: ClassVar[tuple[str, ...]] = ("camera_stamps",)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.metric != "gaussian":  # d r / d d through E = inv(P) M holds for a residual of E alone
            raise ValueError(f"StreamStationTerm needs metric='gaussian', got {self.metric!r}")
        stamps = timing.check_stamps(self.robot_stamps, "robot_stamps")
        stamps.setflags(write=False)
        object.__setattr__(self, "robot_stamps", stamps)
        poses = pose_stack(self.robot_poses, "robot_poses", "robot sample")
        if len(poses) != len(stamps):
            raise ValueError(f"robot_poses has {len(poses)} poses for {len(stamps)} robot_stamps: give one pose per "
                             "stamp")
        object.__setattr__(self, "robot_poses", poses)
        camera = np.array(self.camera_stamps, dtype=float).reshape(-1)
        if camera.shape != (len(self.fixed_T_mounted),) or not np.all(np.isfinite(camera)):
            raise ValueError(f"camera_stamps must be {len(self.fixed_T_mounted)} finite stamps [s], one per "
                             f"station, got shape {np.shape(self.camera_stamps)}")
        camera.setflags(write=False)
        object.__setattr__(self, "camera_stamps", camera)
        offset = float(self.reference_offset)
        if not np.isfinite(offset):
            raise ValueError(f"reference_offset must be a finite offset [s], got {self.reference_offset!r}")
        object.__setattr__(self, "reference_offset", offset)

    @property
    def keys(self) -> tuple[int, ...]:
        scale = () if self.scale_key is None else (self.scale_key,)
        offset = () if self.offset_key is None else (self.offset_key,)
        return (self.hand_eye_key, self.robot_world_key, *scale, *offset)

    @property
    def base_T_tcp(self) -> np.ndarray:
        """(n, 4, 4) the robot readings interpolated at ``camera_stamps - reference_offset`` [m] (read-only)."""
        return self.remember(("base_T_tcp", self.reference_offset), lambda: read_only(
            timing.interpolate(self.robot_stamps, self.robot_poses, self.camera_stamps - self.reference_offset,
                               extrapolate=True)[0]))

    def _parts(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(robot readings at t - d (n, 4, 4), their rates (n, 6) [per s], the sensor's poses in metres)."""
        offset = self.reference_offset if self.offset_key is None else float(np.ravel(poses[-1])[0])
        M, rates = timing.interpolate(self.robot_stamps, self.robot_poses, self.camera_stamps - offset,
                                      extrapolate=True)
        F = self.fixed_T_mounted
        if self.scale_key is not None:
            F = residuals.scale_translations(F, float(np.ravel(poses[2])[0]))
        return M, rates, F

    def _residual(self, poses: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
        """``(r, [H_X, H_Z, H_sensor], d r / d d)`` with d r / d d (n, 6, 1) [per s]."""
        tcp_T_mounted, base_T_fixed = poses[:2]
        M, rates, F = self._parts(poses)
        r, H = residuals.station_residual(tcp_T_mounted, base_T_fixed, M, F, True, self.metric)
        assert H is not None
        # H[2] = J_P Ad(X) (J_P: with respect to the prediction P). M(t - d) moves by M Exp(-rates dd), and a
        # right perturbation m of M acts as one of P by -Ad(E) m, E = inv(P) M: d r / d d = J_P Ad(E) rates.
        J_P = H[2] @ adjoint(se3_inv(tcp_T_mounted))
        E = se3_inv(residuals.predict_base_T_tcp(tcp_T_mounted, base_T_fixed, F)) @ M
        return r, H, np.einsum("nkj,nj->nk", J_P @ adjoint(E), rates)[..., None]

    def time_jacobian(self, poses: list[np.ndarray]) -> np.ndarray:
        """d r / d d (n, 6, 1) [per s] at the keys' values: a stamp off by dt moves the residual by minus it.

        With the offset a variable this is its Jacobian, taken from :meth:`evaluate` (the point's evaluation
        the factor and the re-estimation share)."""
        if self.offset_key is not None:
            return self.evaluate(poses)[1][-1]
        return self._residual(poses)[2]

    def residual(self, poses: list[np.ndarray], jacobians: bool) -> tuple[np.ndarray, Jacobians]:
        if not jacobians:
            tcp_T_mounted, base_T_fixed = poses[:2]
            M, _, F = self._parts(poses)
            return residuals.station_residual(tcp_T_mounted, base_T_fixed, M, F, False, self.metric)[0], None
        r, H, J_d = self._residual(poses)
        out = [H[0], H[1]]
        if self.scale_key is not None:
            out.append(residuals.scale_jacobian(H[2], self.fixed_T_mounted))
        return r, out if self.offset_key is None else [*out, J_d]

    def predict(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        M, _, F = self._parts(poses)
        return residuals.predict_base_T_tcp(poses[0], poses[1], F), M


def walk_residual(base_T_fixed_i: np.ndarray, base_T_fixed_j: np.ndarray, scale: float | None,
                  jacobians: bool) -> tuple[np.ndarray, Jacobians]:
    """The random walk's residuals ``[phi; a]`` of ``inv(base_T_fixed_i) @ base_T_fixed_j`` for n links.

    Args:
        base_T_fixed_i: (n, 4, 4) the robot-world poses at the links' first stations [m].
        base_T_fixed_j: (n, 4, 4) those at their second stations [m].
        scale: None (the walk in metres), or the sensor's scale s [m per sensor unit]: the residual's
            translation is then in sensor units (divided by s).
        jacobians: also return the Jacobians.

    Returns:
        ``(r, [H_i, H_j, (H_s)])``: r (n, 6); H_i, H_j (n, 6, 6) with respect to the two poses (right
        perturbation), H_s (n, 6, 1) with respect to the scale; or ``(r, None)``.
    """
    r, J = residuals.metric_residual(base_T_fixed_i, base_T_fixed_j, jacobians, "gaussian")
    units = np.ones(6)
    r_metres = r
    if scale is not None:  # the translation in sensor units
        units[3:] = 1.0 / scale
        r = r * units
    if J is None:
        return r, None
    # A right perturbation d of the "measured" j equals one of the "predicted" i by -Ad(E) d, E = inv(i) j.
    E = se3_inv(base_T_fixed_i) @ base_T_fixed_j
    out = [units[:, None] * J, -(units[:, None] * J) @ adjoint(E)]
    if scale is not None:
        out.append(np.concatenate((np.zeros((len(r), 3)), -r_metres[:, 3:] / scale**2), axis=1)[..., None])
    return r, out
