"""The camera's errors where they arise: maps of a target pose's error onto the station residuals.

Frames: see docs/frames.md. A camera that measures the target's pose ``cam_T_target[i]`` errs about the
target, not about the camera: a rotation error of the estimated pose turns the target about its own origin.
Seen in the camera frame (the ``camera`` noise group, ``Exp(c) cam_T_target``) it is a rotation plus a
lateral translation ``|t| x`` the rotation, fully correlated, with a lever ``t = cam_t_target`` that changes
from station to station: no covariance shared by all stations describes it there. These groups write the
error in a frame at the target's origin instead, where its rotation and translation are independent:

``camera_target``
    the error ``e_i`` of ``cam_T_target[i] Exp(e_i)`` (a right perturbation), in the target's axes at its
    origin.
``camera_sight``
    the error ``e_i`` of ``cam_T_sight[i] Exp(e_i) sight_T_cam[i] cam_T_target[i]`` with
    ``cam_T_sight[i] = (R_u, cam_t_target[i])``: at the target's origin, z along the line of sight ``u``
    from the camera to it (PnP: the rotation about axes across the line of sight is coupled with the lateral
    translation in the camera frame, and the origin's lateral position is known best).
``camera_planar``
    the ``camera_target`` error, with the covariance of PnP of a planar target predicted at each station's
    pose (:mod:`gtsam_handeye.weighting.camera_planar`).

The camera-frame error is ``c_i = Ad(cam_T_frame[i]) e_i``, so the group's map onto the residual is
``G_i = G^cam_i Ad(cam_T_frame[i])``, with ``G^cam_i`` the ``camera`` group's map
(:func:`gtsam_handeye.weighting.variance.group_maps`: ``Ad(X)`` eye-in-hand, ``Ad(X) Ad(inv(B_i))``
eye-to-hand). Eye-in-hand ``camera_target`` is ``Ad(X) Ad(cam_T_target[i])``; eye-to-hand it is ``Ad(X)``
(the lever from the tcp to the target is the constant ``tcp_T_target``). With a scale the sensor poses'
translations are taken in metres (times the current scale).

Only station terms with measured sensor poses have these maps: a motion term holds the camera's motions,
not its poses of the target, so its map is None (see :data:`STATION_ONLY_GROUPS`).
"""

from __future__ import annotations

import numpy as np

from gtsam_handeye.geometry.poses import adjoint, se3_inv

#: The camera groups written at the target's origin (module docstring).
TARGET_GROUPS = ("camera_target", "camera_sight", "camera_planar")
#: Groups that need each station's sensor pose (station terms only; a motion term has no map for them).
STATION_ONLY_GROUPS = TARGET_GROUPS
#: Below this distance [m] from the camera the line of sight counts as undefined (the optical axis is used).
_TINY_DISTANCE = 1e-12


def cam_T_target(sensor: np.ndarray, camera_frame: str) -> np.ndarray:
    """The camera's poses of the target (n, 4, 4) [m] from the term's sensor poses ``fixed_T_mounted``.

    Args:
        sensor: (n, 4, 4) ``fixed_T_mounted`` in metres (eye-in-hand ``target_T_cam``, eye-to-hand ``cam_T_target``).
        camera_frame: "mounted" (eye-in-hand) or "fixed" (eye-to-hand).
    """
    return se3_inv(sensor) if camera_frame == "mounted" else np.asarray(sensor, dtype=float)


def sight_frames(cam_T_tgt: np.ndarray) -> np.ndarray:
    """``cam_T_sight`` (n, 4, 4): at the target's origin, its z axis along the line of sight.

    The rotation takes the camera's z axis to ``u = t / |t|`` (``t = cam_t_target``) by the shortest turn
    (any turn about ``u`` would do: the "axial" patterns are symmetric about z); a target at the camera's
    centre keeps the camera's axes.

    Args:
        cam_T_tgt: (n, 4, 4) the camera's poses of the target [m].
    """
    t = np.asarray(cam_T_tgt, dtype=float)[:, :3, 3]
    norm = np.linalg.norm(t, axis=1)
    u = np.where(norm[:, None] > _TINY_DISTANCE, t / np.maximum(norm, _TINY_DISTANCE)[:, None], [0.0, 0.0, 1.0])
    # Rodrigues' rotation of e_z onto u: R = I + [k]x + [k]x^2 / (1 + c), k = e_z x u, c = u_z.
    k = np.stack((-u[:, 1], u[:, 0], np.zeros(len(u))), axis=1)
    c = u[:, 2]
    K = np.zeros((len(u), 3, 3))
    K[:, 0, 2], K[:, 1, 2], K[:, 2, 0], K[:, 2, 1] = k[:, 1], -k[:, 0], -k[:, 1], k[:, 0]
    opposite = c < -1.0 + 1e-9  # looking back along -z: a half turn about x
    scale = np.where(opposite, 0.0, 1.0 / np.maximum(1.0 + c, 1e-9))
    R = np.eye(3) + K + (K @ K) * scale[:, None, None]
    R[opposite] = np.diag([1.0, -1.0, -1.0])
    out = np.zeros((len(u), 4, 4))
    out[:, :3, :3], out[:, :3, 3], out[:, 3, 3] = R, t, 1.0
    return out


def target_group_map(name: str, camera_map: np.ndarray, sensor: np.ndarray, camera_frame: str) -> np.ndarray:
    """The map ``G_i`` (n, 6, 6) of the group ``name`` (:data:`TARGET_GROUPS`) onto the station residuals.

    Args:
        name: "camera_target", "camera_sight" or "camera_planar" (the camera_target map: the planar model's
            covariance root multiplies it, :mod:`gtsam_handeye.weighting.camera_planar`).
        camera_map: (n, 6, 6) the ``camera`` group's map ``G^cam_i`` (of a camera-frame left perturbation).
        sensor: (n, 4, 4) the stations' ``fixed_T_mounted`` [m] (times the scale, if any).
        camera_frame: "mounted" (eye-in-hand) or "fixed" (eye-to-hand).
    """
    poses = cam_T_target(sensor, camera_frame)
    if name in ("camera_target", "camera_planar"):  # camera_planar: times its root (variance.component_matrices)
        return camera_map @ adjoint(poses)
    if name == "camera_sight":
        return camera_map @ adjoint(sight_frames(poses))
    raise ValueError(f"not a target-frame camera group: {name!r} (one of {TARGET_GROUPS})")
