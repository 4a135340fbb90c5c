"""gtsam_handeye: optimal hand-eye calibration (Strobl & Hirzinger, IROS 2006) as GTSAM factors.

Frames: ``a_T_b`` is the pose of frame b in frame a (metres, radians); ``base`` robot base, ``tcp`` tool
flange, ``cam`` camera, ``target`` calibration object. Eye-in-hand loop:
``base_T_tcp[i] @ tcp_T_cam = base_T_target @ inv(cam_T_target[i])``.

Entry points:
    calibrate()              standalone calibration from two lists of poses
    AutoWeighting           the owner of the hand-eye factors in your own graph (automatic weighting)
    station_factor() & co.   plain gtsam.CustomFactor factories
"""

from .calibration import CalibrationResult, calibrate
from .factors import (
    HandEyeTerm,
    mounted_motion,
    metric_noise_model,
    motion_camera_factor,
    motion_camera_term,
    motion_factor,
    motion_pairs,
    motion_term,
    robot_world_term,
    station_camera_factor,
    station_camera_term,
    station_factor,
    station_term,
    tcp_motion,
    fixed_T_mounted,
)
from .weighting import AutoWeighting, WeightingRound, default_lm_params

__version__ = "0.1.0"

__all__ = [
    "CalibrationResult",
    "AutoWeighting",
    "HandEyeTerm",
    "WeightingRound",
    "calibrate",
    "default_lm_params",
    "mounted_motion",
    "metric_noise_model",
    "motion_camera_factor",
    "motion_camera_term",
    "motion_factor",
    "motion_pairs",
    "motion_term",
    "robot_world_term",
    "station_camera_factor",
    "station_camera_term",
    "station_factor",
    "station_term",
    "tcp_motion",
    "fixed_T_mounted",
]
