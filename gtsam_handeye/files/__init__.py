"""Calibrating from files: pose file readers and writers, stamp pairing, atomic output.

Read the robot's ``base_T_tcp`` and the camera's ``cam_T_target`` per station with :func:`read_poses`
(the format by extension, see :mod:`.registry`), pair them with :func:`pair_by_stamp`, write poses with
:func:`write_poses` / :func:`write_visp`. The calibrate / verify session is :mod:`.session`, its warnings
:mod:`.diagnostics`, the PNG report :mod:`.report` (import it yourself: it loads matplotlib). Every
error is a :class:`FileToolError` (a ``ValueError``). Frames: see docs/frames.md.
"""

from __future__ import annotations

from .atomic import atomic_write_text, dump_result
from .errors import FileToolError, InputError, OutputError, ToolError
from .formats.visp import write_visp
from .pairing import pair_by_stamp
from .registry import EXTENSIONS, FORMATS, PoseFormat, read_poses, write_poses
from .samples import write_sample_files
from .table import PoseTable

__all__ = [
    "EXTENSIONS",
    "FORMATS",
    "FileToolError",
    "InputError",
    "OutputError",
    "PoseFormat",
    "PoseTable",
    "ToolError",
    "atomic_write_text",
    "dump_result",
    "pair_by_stamp",
    "read_poses",
    "write_poses",
    "write_sample_files",
    "write_visp",
]
