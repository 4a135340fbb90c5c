"""The AX=XB terms: motions between two stations on the hand-eye pose.

A motion term pairs the robot's motion ``tcp_i_T_tcp_j`` with the sensor's ``mounted_i_T_mounted_j``
(frames: docs/frames.md); the shared machinery (factor, splitting, metrics, checked inputs) is
:class:`gtsam_handeye.factors.terms.HandEyeTerm`'s, and the station (AX=ZB) terms are in
:mod:`gtsam_handeye.factors.terms`.

    MotionTerm        batched motions on the hand-eye (and a scale)
    MotionCameraTerm  one motion whose two sensor poses are variables (visual odometry)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from gtsam_handeye.factors.terms import HandEyeTerm, Jacobians
from gtsam_handeye.geometry import residuals
from gtsam_handeye.geometry.poses import se3_inv


@dataclass(frozen=True, eq=False)
class MotionTerm(HandEyeTerm):
    """AX=XB motions on the hand-eye pose: ``tcp_i_T_tcp_j @ tcp_T_mounted = tcp_T_mounted @ S(mounted_i_T_mounted_j)``.

    ``S(T)``: T with its translation times the scale s (at ``scale_key``; the identity without one).

    Attributes:
        hand_eye_key: key of ``tcp_T_mounted``.
        tcp_i_T_tcp_j: the robot's motions (n, 4, 4) [m].
        mounted_i_T_mounted_j: the sensor's motions (n, 4, 4) [m, or sensor units with a scale]
            (eye-in-hand ``cam_i_T_cam_j``).
        metric: "paper", "rms" or "gaussian".
        scale_key: None, or the key of the scale s [m per sensor unit] (a float variable).
    """

    hand_eye_key: int
    tcp_i_T_tcp_j: np.ndarray
    mounted_i_T_mounted_j: np.ndarray
    metric: str = "paper"
    scale_key: int | None = None
    _BATCHED: ClassVar[tuple[str, ...]] = ("tcp_i_T_tcp_j", "mounted_i_T_mounted_j")

    @property
    def keys(self) -> tuple[int, ...]:
        return (self.hand_eye_key,) if self.scale_key is None else (self.hand_eye_key, self.scale_key)

    def _sensor(self, poses: list[np.ndarray]) -> np.ndarray:
        if self.scale_key is None:
            return self.mounted_i_T_mounted_j
        return residuals.scale_translations(self.mounted_i_T_mounted_j, float(poses[1][0]))

    def residual(self, poses: list[np.ndarray], jacobians: bool) -> tuple[np.ndarray, Jacobians]:
        if self.scale_key is None:
            return residuals.motion_residual(
                poses[0], self.tcp_i_T_tcp_j, self.mounted_i_T_mounted_j, jacobians, self.metric
            )
        # The scaled sensor motion B as the pose of a sensor frame j in frame i: its Jacobian gives d r / d s.
        B = self._sensor(poses)
        identity = np.broadcast_to(np.eye(4), B.shape)
        r, H = residuals.motion_residual_with_cameras(poses[0], self.tcp_i_T_tcp_j, identity, B, jacobians,
                                                      self.metric)
        if H is None:
            return r, None
        return r, [H[0], residuals.scale_jacobian(H[2], self.mounted_i_T_mounted_j)]

    def predict(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        return residuals.predict_tcp_motion(poses[0], self._sensor(poses)), self.tcp_i_T_tcp_j


@dataclass(frozen=True, eq=False)
class MotionCameraTerm(HandEyeTerm):
    """One AX=XB motion whose two sensor poses ``fixed_T_mounted`` at i and j are variables.

    Only the relative motion ``inv(fixed_T_mounted_i) @ fixed_T_mounted_j`` enters, so the fixed frame
    may be any frame that does not move with the robot (e.g. a visual-odometry map).

    Attributes:
        hand_eye_key: key of ``tcp_T_mounted``.
        camera_i_key: key of ``fixed_T_mounted`` at station i (eye-in-hand ``world_T_cam_i``).
        camera_j_key: the same at station j.
        tcp_i_T_tcp_j: the robot's motion (1, 4, 4) [m].
        metric: "paper" or "rms".
    """

    hand_eye_key: int
    camera_i_key: int
    camera_j_key: int
    tcp_i_T_tcp_j: np.ndarray
    metric: str = "paper"
    _BATCHED: ClassVar[tuple[str, ...]] = ("tcp_i_T_tcp_j",)
    _MAY_BATCH: ClassVar[bool] = False

    @property
    def keys(self) -> tuple[int, ...]:
        return (self.hand_eye_key, self.camera_i_key, self.camera_j_key)

    def residual(self, poses: list[np.ndarray], jacobians: bool) -> tuple[np.ndarray, Jacobians]:
        tcp_T_mounted, fixed_T_mounted_i, fixed_T_mounted_j = poses
        return residuals.motion_residual_with_cameras(
            tcp_T_mounted, self.tcp_i_T_tcp_j, fixed_T_mounted_i[None], fixed_T_mounted_j[None], jacobians,
            self.metric,
        )

    def predict(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        tcp_T_mounted, fixed_T_mounted_i, fixed_T_mounted_j = poses
        mounted_i_T_mounted_j = (se3_inv(fixed_T_mounted_i) @ fixed_T_mounted_j)[None]
        return residuals.predict_tcp_motion(tcp_T_mounted, mounted_i_T_mounted_j), self.tcp_i_T_tcp_j
