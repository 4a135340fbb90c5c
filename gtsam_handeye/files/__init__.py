"""Calibrating from files: pose file readers and writers, stamp pairing, atomic output.

Read the robot's ``base_T_tcp`` and the camera's ``cam_T_target`` per station with :func:`read_poses`
(the format by extension, see :mod:`.registry`), pair them with :func:`pair_by_stamp`, write poses with
:func:`write_poses` / :func:`write_visp`. The calibrate / verify session is :mod:`.session`, its warnings
:mod:`.diagnostics`, the PNG report :mod:`.report` (import it yourself: it loads matplotlib). Per-pose camera
covariances: :func:`read_covariances` / :func:`write_covariances` (:mod:`.covariances`). Every error is a
:class:`FileToolError` (a ``ValueError``). Frames: see docs/frames.md.
"""

from __future__ import annotations

from gtsam_handeye.files.atomic import atomic_write_text, dump_result
from gtsam_handeye.files.covariances import (
    COVARIANCE_FORMATS,
    CovarianceTable,
    read_covariances,
    write_covariances,
)
from gtsam_handeye.files.errors import (
    FileToolError,
    InputError,
    OutputError,
    ToolError,
)
from gtsam_handeye.files.formats.visp import write_visp
from gtsam_handeye.files.pairing import pair_by_stamp
from gtsam_handeye.files.registry import (
    EXTENSIONS,
    FORMATS,
    PoseFormat,
    read_poses,
    write_poses,
)
from gtsam_handeye.files.samples import write_sample_files
from gtsam_handeye.files.table import PoseTable

__all__ = [
    "COVARIANCE_FORMATS",
    "EXTENSIONS",
    "FORMATS",
    "CovarianceTable",
    "FileToolError",
    "InputError",
    "OutputError",
    "PoseFormat",
    "PoseTable",
    "ToolError",
    "atomic_write_text",
    "dump_result",
    "pair_by_stamp",
    "read_covariances",
    "read_poses",
    "write_covariances",
    "write_poses",
    "write_sample_files",
    "write_visp",
]
