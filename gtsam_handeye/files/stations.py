"""The stations of the file tool: the two pose files read and paired, their rows, the result payload.

Frames: see docs/frames.md. ROBOT holds ``base_T_tcp`` per station, CAMERA ``cam_T_target`` (in any format of
:mod:`gtsam_handeye.files.registry`), optionally a camera covariance file with one 6x6 covariance per camera
pose (:mod:`gtsam_handeye.files.covariances`). :class:`FileOptions` says how they are read and paired;
:func:`load_stations` reads, pairs and checks them (raising :class:`~gtsam_handeye.files.errors.ToolError`
with one line naming the file, the row and what to do). Used by the stamp-paired session
(:mod:`gtsam_handeye.files.session`) and the stream session (:mod:`gtsam_handeye.files.stream_session`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gtsam_handeye.conventions import OUTLIER_SIGMAS
from gtsam_handeye.files.covariances import (
    CovarianceTable,
    covariances_per_pose,
    read_covariances,
    station_covariances,
)
from gtsam_handeye.files.errors import InputError, OutputError, ToolError
from gtsam_handeye.files.pairing import pair_by_stamp
from gtsam_handeye.files.registry import read_poses
from gtsam_handeye.files.table import PoseTable
from gtsam_handeye.geometry.poses import se3_inv
from gtsam_handeye.pipeline.options import CalibrationOptions
from gtsam_handeye.results import CalibrationResult
from gtsam_handeye.validation import as_count, as_pose_stack, check_station_pair

#: A 0-based station index in a library message.
_STATION = re.compile(r"\bstation (\d+)\b")
#: The stamp pairing's tolerance when none is given [s].
DEFAULT_TOLERANCE_S = 0.01


@dataclass(frozen=True)
class FileOptions:
    """How the file tool reads and pairs the two files (the calibration's options: ``CalibrationOptions``).

    Attributes:
        units: "m" or "mm", the translations' unit in both files (and the covariance file).
        robot_inverse: ROBOT holds ``tcp_T_base``: invert it.
        camera_inverse: CAMERA holds ``target_T_cam``: invert it (and transform the covariances).
        tolerance_s: the largest stamp difference of one station's robot and camera poses [s], or None
            (:data:`DEFAULT_TOLERANCE_S`); stamp pairing only (not with a time offset).
        interpolate: interpolate the robot poses at the camera stamps (stamp pairing only).
        camera_covariances_path: a camera covariance file (one 6x6 per camera pose), or None.
        accept_convention: keep the poses as given (with a warning) when inverting them fits much better.
        stride: keep every ``stride``-th station (stamp pairing: of the paired stations; with a time offset:
            every ``stride``-th camera frame), >= 1.
    """

    units: str = "m"
    robot_inverse: bool = False
    camera_inverse: bool = False
    tolerance_s: float | None = None
    interpolate: bool = False
    camera_covariances_path: str | None = None
    accept_convention: bool = False
    stride: int = 1

    def __post_init__(self) -> None:
        t = self.tolerance_s
        if t is not None and not (isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
                                  and t > 0):
            raise ToolError(f"`tolerance_s=...` must be a positive number of seconds, got {t!r}: pass the "
                            "largest stamp difference of a robot and a camera pose of one station, e.g. 0.01")
        try:
            object.__setattr__(self, "stride", as_count(self.stride, "stride"))
        except ValueError as exc:
            raise ToolError(f"`stride=...`: {exc}: give 1 (every station) or more") from None

    @property
    def tolerance(self) -> float:
        """The stamp pairing's tolerance [s]."""
        return DEFAULT_TOLERANCE_S if self.tolerance_s is None else float(self.tolerance_s)


#: The names of :class:`FileOptions`' fields.
FILE_FIELDS = tuple(f.name for f in dataclasses.fields(FileOptions))


@dataclass(frozen=True)
class Stations:
    """Paired, checked stations read from two files (and, optionally, the camera covariance file).

    Attributes:
        base_T_tcp: (N, 4, 4) robot poses in the library's convention (after ``robot_inverse``) [m].
        cam_T_target: (N, 4, 4) camera poses in the library's convention (after ``camera_inverse``) [m].
        robot: the robot file as read.
        camera: the camera file as read.
        robot_rows: source row of each station's robot pose ([before, after] when interpolated).
        camera_rows: source row of each station's camera pose.
        pairing: the pairing report (:func:`~gtsam_handeye.files.pairing.pair_by_stamp`).
        covariances: the camera covariance file as read, or None.
        camera_covariances: (N, 6, 6) covariance of each station's ``cam_T_target``, camera axes, rotation
            first [rad^2, m^2] (transformed when ``camera_inverse``), or None.
    """

    base_T_tcp: np.ndarray
    cam_T_target: np.ndarray
    robot: PoseTable
    camera: PoseTable
    robot_rows: list[int]
    camera_rows: list[int]
    pairing: dict
    covariances: CovarianceTable | None = None
    camera_covariances: np.ndarray | None = None


def load_stations(robot_path: str, camera_path: str, units: str = "m", robot_inverse: bool = False,
                  camera_inverse: bool = False, tolerance_s: float = 0.01, interpolate: bool = False,
                  camera_covariances_path: str | None = None) -> Stations:
    """Read, pair and check the files (see the module docstring); raise :class:`ToolError`.

    The camera covariance file (``camera_covariances_path``) gives one covariance per camera-file pose
    (by stamp or by order, :func:`~gtsam_handeye.files.covariances.covariances_per_pose`); each paired
    station takes that of its camera row, transformed to ``cam_T_target`` when ``camera_inverse``.
    """
    if not (isinstance(tolerance_s, (int, float)) and not isinstance(tolerance_s, bool) and math.isfinite(tolerance_s)
            and tolerance_s > 0):
        raise ToolError(f"`tolerance_s=...` must be a positive number of seconds, got {tolerance_s!r}: pass the "
                        "largest stamp difference of a robot and a camera pose of one station, e.g. 0.01")
    if camera_covariances_path is not None:
        check_readable(camera_covariances_path)
    robot, camera = read_tables(robot_path, camera_path, units)
    reading = camera_covariances_path or camera_path
    try:
        table, per_pose = None, None
        if camera_covariances_path is not None:
            table = read_covariances(camera_covariances_path, units)
            per_pose = covariances_per_pose(table, camera)
        B, C, pairing = pair_by_stamp(robot, camera, tolerance_s, interpolate)
    except (InputError, OutputError) as exc:
        raise ToolError(str(exc)) from None
    except OSError as exc:
        raise ToolError(cannot_read(exc, reading)) from None
    robot_rows, camera_rows = _paired_rows(robot, camera, pairing, len(B))
    try:
        B = as_pose_stack(B, robot.path, [f"row {row_text(r)}" for r in robot_rows])
        C = as_pose_stack(C, camera.path, [f"row {row_text(r)}" for r in camera_rows])
        check_station_pair(B, C)
    except ValueError as exc:
        raise ToolError(f"{robot.path}, {camera.path}: {exc}" if "stations" in str(exc) else str(exc)) from None
    if robot_inverse:
        B = se3_inv(B)
    if camera_inverse:
        C = se3_inv(C)
    cov = None if per_pose is None else station_covariances(per_pose, camera, camera_rows, camera_inverse)
    return Stations(B, C, robot, camera, robot_rows, camera_rows, pairing, table, cov)


def read_tables(robot_path: str, camera_path: str, units: str) -> tuple[PoseTable, PoseTable]:
    """The robot and the camera pose files as read; raise :class:`ToolError` naming the file."""
    for path in (robot_path, camera_path):
        check_readable(path)
    reading = robot_path
    try:
        robot = read_poses(robot_path, units)
        reading = camera_path
        return robot, read_poses(camera_path, units)
    except (InputError, OutputError) as exc:
        raise ToolError(str(exc)) from None
    except OSError as exc:
        raise ToolError(cannot_read(exc, reading)) from None


def _paired_rows(robot: PoseTable, camera: PoseTable, pairing: dict, n: int) -> tuple[list, list]:
    """Source rows of each paired station (robot, camera); an interpolated robot pose has [before, after]."""
    return list(pairing.get("robot_rows") or robot.rows[:n]), list(pairing.get("camera_rows") or camera.rows[:n])


def check_readable(path: str) -> None:
    """Refuse an input file or folder that exists but cannot be read (before the readers look at it)."""
    try:
        p = Path(path)
        if not p.exists():
            return  # a glob pattern, or missing: the readers say which
        mode = os.R_OK | os.X_OK if p.is_dir() else os.R_OK
        readable = os.access(p, mode)
    except (OSError, ValueError) as exc:
        raise ToolError(cannot_read(exc, path)) from None
    if not readable:
        what = "folder" if p.is_dir() else "file"
        raise ToolError(f"{p}: cannot read the {what} (permission denied): check its permissions (chmod u+r), "
                        "or copy it somewhere readable")


def cannot_read(exc: BaseException, path: str) -> str:
    """The one-line message of an input that the system refused to read (``exc`` an ``OSError``)."""
    where = getattr(exc, "filename", None) or path
    why = getattr(exc, "strerror", None) or str(exc)
    return f"{where}: cannot read it ({why}): check the path and its permissions"


def row_text(row: int | Sequence[int]) -> str:
    """A source row as the messages give it: ``"7"``, or ``"7-8"`` for an interpolated robot pose."""
    return str(row) if isinstance(row, int) else "-".join(str(r) for r in row)


def _source_rows(result: CalibrationResult, st: Stations) -> list[dict[str, Any]]:
    """The file rows behind each residual row of ``result``: station (or motion) to robot and camera rows."""
    rows: list[dict[str, Any]] = []
    for k in range(len(result.residuals)):
        if result.motion_pairs:
            i, j = result.motion_pairs[k]
            rows.append({"robot_rows": [st.robot_rows[i], st.robot_rows[j]],
                         "camera_rows": [st.camera_rows[i], st.camera_rows[j]]})
        else:
            rows.append({"robot_row": st.robot_rows[k], "camera_row": st.camera_rows[k]})
    return rows


def station_labels(result: CalibrationResult, st: Stations) -> list[str]:
    """How the text names each residual row: the station (motion), numbered from 1, and its rows in the files.

    E.g. ``"station 3 (robot row 4, camera row 4)"``, ``"motion 3-4 (robot rows 4, 5; camera rows 4, 5)"``;
    an interpolated robot pose has the two rows around it (``"robot row 4-5"``).
    """
    labels = []
    for k, src in enumerate(_source_rows(result, st)):
        if result.motion_pairs:
            i, j = result.motion_pairs[k]
            (ri, rj), (ci, cj) = src["robot_rows"], src["camera_rows"]
            labels.append(f"motion {i + 1}-{j + 1} (robot rows {row_text(ri)}, {row_text(rj)}; camera rows "
                          f"{row_text(ci)}, {row_text(cj)})")
        else:
            labels.append(station_text(k, src["robot_row"], src["camera_row"]))
    return labels


def station_text(k: int, robot_row: int | Sequence[int], camera_row: int | Sequence[int]) -> str:
    """``"station {k + 1} (robot row R, camera row C)"``: station index ``k`` (0-based) as the text numbers it."""
    return f"station {k + 1} (robot row {row_text(robot_row)}, camera row {row_text(camera_row)})"


def name_stations(message: str, st: Stations) -> str:
    """A library message with its 0-based "station k" as :func:`station_text` (numbered from 1, with the rows)."""

    def name(m: re.Match[str]) -> str:
        k = int(m.group(1))
        if not 0 <= k < len(st.robot_rows):
            return m.group(0)
        return station_text(k, st.robot_rows[k], st.camera_rows[k])

    return _STATION.sub(name, message)


def payload_of(result: CalibrationResult, st: Stations, warnings: list[str], fits: Any,
             options: dict[str, Any]) -> dict[str, Any]:
    """The result file's payload: the result, the file rows of each residual, inputs, options and warnings."""
    camera_inverse = bool(options["camera_inverse"])
    warnings = warnings + result.warnings
    outliers = result.outliers
    if outliers.any():
        unit = "motions" if result.motion_pairs else "stations"
        warnings.append(f"{int(outliers.sum())} {unit} exceed {OUTLIER_SIGMAS:g} sigma (flagged 'outlier'); "
                        "check them, or try `robust='cauchy'`")
    payload = result.to_dict()
    for row, src in zip(payload["residuals"], _source_rows(result, st)):
        row.update(src)
    payload.update({
        "inputs": {
            "robot": {"path": st.robot.path, "format": st.robot.format, "poses": len(st.robot.poses)},
            "camera": {"path": st.camera.path, "format": st.camera.format, "poses": len(st.camera.poses)},
            "pairing": {k: v for k, v in st.pairing.items() if k not in ("robot_rows", "camera_rows")},
            "stations": len(st.base_T_tcp),
            "camera_covariances": None if st.covariances is None else {
                "path": st.covariances.path, "format": st.covariances.format,
                "covariances": len(st.covariances),
                "matched": "stamp" if st.covariances.stamps is not None else "index",
                "transformed_to_cam_T_target": camera_inverse},
        },
        "options": options,
        "convention_check": fits,
        "warnings": warnings,
    })
    return payload



def recorded_options(options: CalibrationOptions, files: FileOptions) -> dict[str, Any]:
    """The options as the result file records them (``payload["options"]``)."""
    out: dict[str, Any] = {"formulation": options.formulation, "setup": options.setup, "noise": options.noise,
                           "units": files.units, "robust": options.robust, "robot_inverse": files.robot_inverse,
                           "camera_inverse": files.camera_inverse, "pairs": options.pairs}
    if options.time_offset is None:
        out.update(tolerance_s=files.tolerance, interpolate=files.interpolate)
    out["scale"] = options.scale
    if options.time_offset is not None:
        out["time_offset"] = options.time_offset
    if files.stride != 1:
        out["stride"] = files.stride
    return out


def strided(st: Stations, stride: int) -> Stations:
    """Every ``stride``-th station of ``st`` (their rows and camera covariances with them)."""
    if stride == 1:
        return st
    cov = None if st.camera_covariances is None else st.camera_covariances[::stride]
    return dataclasses.replace(st, base_T_tcp=st.base_T_tcp[::stride], cam_T_target=st.cam_T_target[::stride],
                               robot_rows=st.robot_rows[::stride], camera_rows=st.camera_rows[::stride],
                               camera_covariances=cov)
