"""The keys of the standalone calibration's own graph (``calibrate()``, ``calibrate_streams()``).

A user's graph never sees them: the factories take the user's keys. Defined once, here, for every module
that builds or reads the standalone graph (the pipeline, the joint model, the covariance propagation).

    key                    variable                                              type
    HAND_EYE_KEY   x0      tcp_T_mounted (eye-in-hand tcp_T_cam)                 Pose3
    ROBOT_WORLD_KEY z0     base_T_fixed (eye-in-hand base_T_target); drift: z_i  Pose3
    SCALE_KEY      s0      the camera's scale [m per camera unit]                float
    OFFSET_KEY     d0      the clock offset d = camera clock - robot clock [s]   float
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam

HAND_EYE_KEY = int(gtsam.symbol("x", 0))
ROBOT_WORLD_KEY = int(gtsam.symbol("z", 0))
SCALE_KEY = int(gtsam.symbol("s", 0))
OFFSET_KEY = int(gtsam.symbol("d", 0))


def robot_world_key(i: int) -> int:
    """The key of the robot-world pose of station i in the drift model (``z`` i; AX=ZB uses ``z`` 0)."""
    return int(gtsam.symbol("z", i))


@dataclass(frozen=True)
class Keys:
    """The keys of one graph's calibration variables (:data:`STANDALONE`: the standalone graph's)."""

    hand_eye: int
    robot_world: int
    scale: int
    offset: int


#: The standalone calibration's keys.
STANDALONE = Keys(HAND_EYE_KEY, ROBOT_WORLD_KEY, SCALE_KEY, OFFSET_KEY)
