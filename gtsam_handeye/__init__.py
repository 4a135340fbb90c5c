"""gtsam_handeye: optimal hand-eye calibration (Strobl & Hirzinger, IROS 2006) as GTSAM factors.

Frames: see docs/frames.md (``a_T_b`` is the pose of frame b in frame a, metres, radians).

Entry points::

    calibrate()              standalone calibration from two lists of poses (scale, drift: extended)
    calibrate_streams()      the same from stamped robot and camera streams on different clocks
    AutoWeighting            the paper's automatic weighting of hand-eye factors in your own graph
    station_term() & co.     the factors as typed terms; station_factor() & co. build single factors
    CalibrationResult        the result, with to_dict() / from_dict() (one versioned schema)

This package imports only gtsam and numpy; the file tool (:mod:`gtsam_handeye.files`) and the paper's
reproduction (:mod:`gtsam_handeye.paper`) are subpackages loaded on demand.
"""

from importlib import metadata as _metadata

from gtsam_handeye.camera.pnp import pnp_covariance, pnp_covariances
from gtsam_handeye.factors.factories import (
    drift_term,
    fixed_T_mounted,
    motion_camera_factor,
    motion_camera_term,
    motion_factor,
    motion_pairs,
    motion_term,
    mounted_motion,
    robot_world_term,
    station_camera_factor,
    station_camera_term,
    station_factor,
    station_term,
    stream_station_term,
    tcp_motion,
)
from gtsam_handeye.factors.motion_terms import MotionCameraTerm, MotionTerm
from gtsam_handeye.factors.noise import metric_noise_model
from gtsam_handeye.factors.sequence_terms import DriftTerm, StreamStationTerm
from gtsam_handeye.factors.terms import (
    HandEyeTerm,
    RobotWorldTerm,
    StationCameraTerm,
    StationTerm,
)
from gtsam_handeye.pipeline.calibration import calibrate
from gtsam_handeye.pipeline.streams import calibrate_streams
from gtsam_handeye.results import CalibrationResult, WeightingRound, format_result
from gtsam_handeye.weighting.auto import AutoWeighting
from gtsam_handeye.weighting.base import default_lm_params
from gtsam_handeye.weighting.components import VarianceComponents
from gtsam_handeye.weighting.variance import NoiseGroup

try:
    __version__ = _metadata.version("gtsam-handeye")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "AutoWeighting",
    "CalibrationResult",
    "DriftTerm",
    "HandEyeTerm",
    "MotionCameraTerm",
    "MotionTerm",
    "NoiseGroup",
    "RobotWorldTerm",
    "StationCameraTerm",
    "StationTerm",
    "StreamStationTerm",
    "VarianceComponents",
    "WeightingRound",
    "__version__",
    "calibrate",
    "calibrate_streams",
    "default_lm_params",
    "drift_term",
    "fixed_T_mounted",
    "format_result",
    "metric_noise_model",
    "motion_camera_factor",
    "motion_camera_term",
    "motion_factor",
    "motion_pairs",
    "motion_term",
    "mounted_motion",
    "pnp_covariance",
    "pnp_covariances",
    "robot_world_term",
    "station_camera_factor",
    "station_camera_term",
    "station_factor",
    "station_term",
    "stream_station_term",
    "tcp_motion",
]
