"""Reading and writing pose files: the robot's ``base_T_tcp`` and the camera's ``cam_T_target`` per station.

Every pose is a (4, 4) homogeneous matrix ``a_T_b`` (pose of frame b in frame a), translations in metres
(``read_poses(..., units="mm")`` divides the file's translations by 1000). :func:`read_poses` chooses
the reader from the file extension (and, for CSV, the header); every reader raises only
:class:`InputError` for bad input, whose text is ``"{path}:{row}: {what is wrong}: {what to do}"``.

Supported formats (the ``format`` name of the :class:`PoseTable` in brackets):

CSV, ``.csv`` (``csv-quat-xyzw``, ``csv-quat-wxyz``, ``csv-rotvec``)
    Comma-separated, one pose per row, a header line naming the columns (case-insensitive, cells may
    be padded with spaces). Translation ``x, y, z`` (or ``tx, ty, tz``); rotation either as a unit
    quaternion ``qx, qy, qz, qw`` in any column order (qw first or last is just the header order) or
    as a rotation vector ``rx, ry, rz`` [rad] (axis times angle, any angle); optional time stamp
    ``stamp`` (or ``time``, ``timestamp``) [s]. Other columns are ignored; blank lines and lines
    starting with ``#`` are skipped. Example::

        stamp,x,y,z,qx,qy,qz,qw
        0.0,0.1835,-0.3369,0.5209,-0.1611,-0.6992,0.1019,0.6891

JSON, ``.json`` (``json-matrices``)
    A list of 4x4 matrices (each a list of 4 rows of 4 numbers), or an object
    ``{"poses": [...], "stamps": [...]}`` with optional ``stamps`` [s], one per pose.

YAML, ``.yaml`` / ``.yml`` (``yaml-matrices``)
    The same structure as JSON. A YAML file holding a ViSP pose vector (below) is read as ViSP.

NumPy, ``.npy`` (``npy``)
    One float array of shape (N, 4, 4) (``numpy.save``; no pickled objects, no stamps).

TUM trajectory, ``.tum`` / ``.txt`` (``tum``)
    One pose per line, ``stamp tx ty tz qx qy qz qw`` separated by spaces, ``#`` comment lines
    allowed (the TUM RGB-D benchmark / evo format).

ViSP, a folder or a glob pattern of ``.yaml`` files (``visp``)
    One file per station as written by ViSP's ``vpPoseVector::saveYAML`` (e.g. ``pose_fPe_1.yaml``
    robot, ``pose_cPo_1.yaml`` camera, as in ViSP's hand-eye calibration tutorial)::

        rows: 6
        cols: 1
        data:
          - [tx]
          - [ty]
          - [tz]
          - [tux]
          - [tuy]
          - [tuz]

    translation [m] and theta-u rotation vector [rad]. Pass a pattern such as
    ``"data/pose_fPe_*.yaml"`` or a folder holding a single series; the files are taken in natural
    order of the number in their name, which is also the station's ``row``.

:func:`pair_by_stamp` pairs a robot and a camera table (nearest stamp, interpolated, or by index);
:func:`write_poses` writes every format but ViSP (which :func:`write_visp` writes) so that
:func:`read_poses` reads it back exactly; :func:`atomic_write_text` and :func:`dump_result` write
output files atomically and refuse to overwrite unless forced.
"""

from __future__ import annotations

import csv
import errno
import glob
import json
import math
import os
import re
import secrets
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence, Union

import numpy as np
import yaml

from ..poses import matrix_to_quat_xyzw, quat_xyzw_to_matrix, se3, so3_exp, so3_log
from ..validation import MIN_STATIONS, ORTHONORMAL_TOL, as_pose_stack

__all__ = [
    "FORMATS",
    "InputError",
    "OutputError",
    "PoseTable",
    "atomic_write_text",
    "dump_result",
    "pair_by_stamp",
    "read_poses",
    "write_poses",
    "write_sample_files",
    "write_visp",
]

PathLike = Union[str, Path]

#: Format names of :class:`PoseTable` (and the ``fmt`` of :func:`write_poses`, ViSP excepted).
FORMATS = ("csv-quat-xyzw", "csv-quat-wxyz", "csv-rotvec", "json-matrices", "yaml-matrices", "npy", "tum", "visp")
#: Largest accepted | |q| - 1 | of a quaternion read from a file.
QUAT_NORM_TOL = 1e-3
#: Slack added to the pairing tolerance so that a stamp difference equal to it survives rounding [s].
_STAMP_SLACK_S = 1e-9

_SUPPORTED = (
    ".csv, .json, .yaml/.yml, .npy, .tum/.txt (TUM), or a folder or glob pattern of ViSP pose files "
    "(e.g. 'data/pose_fPe_*.yaml')"
)
_CSV_HELP = (
    "expected translation x, y, z (or tx, ty, tz), rotation qx, qy, qz, qw (any order) or rx, ry, rz [rad], "
    "optional stamp (or time, timestamp)"
)
_MM_PER_M = 1000.0


class InputError(ValueError):
    """Bad input file: what is wrong and what to do, with the file and the line or record.

    Attributes:
        path: the file (or folder, pattern) concerned.
        row: 1-based line number (CSV, TUM, syntax errors) or record number (pose index in JSON, YAML and
            NPY files, station number of ViSP files); None when the problem is not in one row.
        message: what is wrong and what to do.
    """

    def __init__(self, path: PathLike, row: Optional[int], message: str) -> None:
        super().__init__(str(path), row, message)
        self.path = str(path)
        self.row = row
        self.message = message

    def __str__(self) -> str:
        if self.row is None:
            return f"{self.path}: {self.message}"
        return f"{self.path}:{self.row}: {self.message}"


class OutputError(ValueError):
    """An output file cannot be written (missing folder, unsupported extension, data the format cannot hold).

    Attributes:
        path: the file or folder concerned.
        message: what is wrong and what to do.
    """

    def __init__(self, path: PathLike, message: str) -> None:
        super().__init__(str(path), message)
        self.path = str(path)
        self.message = message

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


@dataclass(frozen=True, eq=False)
class PoseTable:
    """The poses of one file (or ViSP series), with where each came from.

    Attributes:
        poses: (N, 4, 4) homogeneous poses, translations in metres.
        stamps: (N,) time stamps [s], or None when the file has none.
        rows: source line number (CSV, TUM) or record number (JSON, YAML, NPY: 1-based pose index; ViSP:
            the station number in the file name) of each pose, for error messages.
        path: the file, folder or pattern read.
        format: one of :data:`FORMATS`.
    """

    poses: np.ndarray
    stamps: Optional[np.ndarray]
    rows: tuple[int, ...]
    path: str
    format: str

    def __len__(self) -> int:
        return len(self.poses)


# ---------------------------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------------------------


def read_poses(path: PathLike, units: str = "m") -> PoseTable:
    """Read the poses of one file, ViSP folder or ViSP glob pattern.

    Args:
        path: the file (format by extension, see the module docstring), a folder holding one series of
            ViSP pose files, or a glob pattern of ViSP pose files (e.g. ``"data/pose_fPe_*.yaml"``).
        units: the translation unit of the file, ``"m"`` or ``"mm"`` (divided by 1000).

    Returns:
        The poses in metres, their stamps (or None), source rows, path and format.

    Raises:
        InputError: missing or unreadable file, unknown format, or bad content (the message names the row).
    """
    if units not in ("m", "mm"):
        raise InputError(path, None, f"units must be 'm' or 'mm', got {units!r}: pass units='m' or units='mm'")
    divisor = _MM_PER_M if units == "mm" else 1.0  # file translation / divisor = metres
    p = Path(path)
    text_path = str(path)
    if not p.exists() and any(c in text_path for c in "*?["):
        files = sorted((Path(f) for f in glob.glob(text_path) if Path(f).is_file()), key=_natural_key)
        if not files:
            raise InputError(path, None, "no file matches this pattern: check the folder and the file names")
        return _read_visp_series(text_path, files, divisor)
    if p.is_dir():
        return _read_visp_folder(p, divisor)
    if not p.exists():
        raise InputError(path, None, "file does not exist: check the path (relative paths start in the current folder)")
    ext = p.suffix.lower()
    if ext == ".csv":
        return _read_csv(p, divisor)
    if ext == ".json":
        return _read_json(p, divisor)
    if ext in (".yaml", ".yml"):
        return _read_yaml(p, divisor)
    if ext == ".npy":
        return _read_npy(p, divisor)
    if ext in (".tum", ".txt"):
        return _read_tum(p, divisor)
    raise InputError(path, None, f"unknown file type {ext or '(no extension)'!r}: supported are {_SUPPORTED}")


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(path, None, f"cannot read the file ({exc.strerror or exc}): check its permissions") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError(path, line, "the file is not UTF-8 text (a binary or spreadsheet file?): export it as "
                         "plain text / CSV") from None


def _number(value: Any) -> Optional[float]:
    """``float(value)`` for numbers and numeric strings (PyYAML reads '1e-05' as a string), else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value.strip())
        except ValueError:
            return None
    return None


def _cell(path: Path, row: int, text: str, column: str, fix: str) -> float:
    if not text.strip():
        raise InputError(path, row, f"the cell in column {column} is empty: {fix}")
    value = _number(text)
    if value is None:
        raise InputError(path, row, f"cell {text.strip()!r} in column {column} is not a number: {fix}")
    if not math.isfinite(value):
        raise InputError(path, row, f"column {column} is {text.strip()} (not finite): re-measure this station or "
                         "delete the row")
    return value


def _quat_matrix(path: Path, row: int, q_xyzw: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(q_xyzw))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        raise InputError(
            path, row,
            f"quaternion (qx, qy, qz, qw) = ({', '.join(f'{v:.6g}' for v in q_xyzw)}) has norm {norm:.6g}: this does "
            "not look like a unit quaternion; check the column order (qw first or last?) and that the four "
            "columns hold a quaternion (not Euler angles or a rotation vector)",
        )
    return quat_xyzw_to_matrix(q_xyzw)


def _split_csv_line(path: Path, row: int, line: str) -> list[str]:
    try:
        return [c.strip() for c in next(csv.reader([line], skipinitialspace=True))]
    except csv.Error as exc:
        raise InputError(path, row, f"unreadable row ({exc}): fix or delete the row") from None


def _content_lines(text: str) -> list[tuple[int, str]]:
    """(1-based line number, line) of the lines that are neither blank nor ``#`` comments."""
    return [(i, line) for i, line in enumerate(text.splitlines(), 1)
            if line.strip() and not line.lstrip().startswith("#")]


def _resolve_column(path: Path, row: int, index: dict[str, int], names: Sequence[str]) -> Optional[int]:
    found = [n for n in names if n in index]
    if len(found) > 1:
        raise InputError(path, row, f"the header has both {' and '.join(found)}: keep one of these columns "
                         "(or rename the others)")
    return index[found[0]] if found else None


def _read_csv(path: Path, divisor: float) -> PoseTable:
    lines = _content_lines(_read_text(path))
    if not lines:
        raise InputError(path, None, "the file is empty: write a header line (e.g. 'stamp,x,y,z,qx,qy,qz,qw') and "
                         "one row per station")
    head_row, head_line = lines[0]
    header = [c.lower() for c in _split_csv_line(path, head_row, head_line)]
    if any(header) and all(_number(c) is not None for c in header if c):
        raise InputError(path, head_row, f"the first line holds numbers, not column names: add a header line such as "
                         f"'stamp,x,y,z,qx,qy,qz,qw' ({_CSV_HELP})")
    index: dict[str, int] = {}
    for k, name in enumerate(header):
        if name and name in index:
            raise InputError(path, head_row, f"column {name} appears twice in the header: rename or delete one")
        index.setdefault(name, k)
    col = {c: _resolve_column(path, head_row, index, (c, "t" + c)) for c in "xyz"}
    stamp_col = _resolve_column(path, head_row, index, ("stamp", "timestamp", "time"))
    q_present = [c for c in ("qx", "qy", "qz", "qw") if c in index]
    r_present = [c for c in ("rx", "ry", "rz") if c in index]
    missing = [c for c in "xyz" if col[c] is None]
    if q_present and r_present:
        raise InputError(path, head_row, "the header has both quaternion (qx, qy, qz, qw) and rotation vector "
                         "(rx, ry, rz) columns: keep one rotation (or rename the other columns)")
    if q_present:
        missing += [c for c in ("qx", "qy", "qz", "qw") if c not in index]
    elif r_present:
        missing += [c for c in ("rx", "ry", "rz") if c not in index]
    else:
        missing.append("qx, qy, qz, qw or rx, ry, rz")
    if missing:
        hint = ""
        if len(header) == 1 and re.search(r"[;\t ]", head_line.strip()):
            hint = "; the header has no commas: separate the cells with commas"
        raise InputError(
            path, head_row,
            f"the header is missing column(s) {', '.join(missing)}: it has {', '.join(repr(h) for h in header)}; "
            f"{_CSV_HELP}: rename the columns{hint}",
        )
    if len(lines) == 1:
        raise InputError(path, None, "no data rows after the header: add one row per station")
    rot_names = ("qx", "qy", "qz", "qw") if q_present else ("rx", "ry", "rz")
    used = [("x", col["x"]), ("y", col["y"]), ("z", col["z"])] + [(n, index[n]) for n in rot_names]
    fix = "fix or delete the row"
    poses, stamps, rows = [], [], []
    for row, line in lines[1:]:
        cells = _split_csv_line(path, row, line)
        if len(cells) != len(header):
            raise InputError(
                path, row,
                f"the row has {len(cells)} cells but the header has {len(header)} columns: fix the row (a missing "
                "or extra comma, or a decimal comma? use '.' for decimals) or delete it",
            )
        v = {name: _cell(path, row, cells[k], header[k], fix) for name, k in used}
        t = np.array([v["x"], v["y"], v["z"]]) / divisor
        if q_present:
            R = _quat_matrix(path, row, np.array([v["qx"], v["qy"], v["qz"], v["qw"]]))
        else:
            R = so3_exp(np.array([v["rx"], v["ry"], v["rz"]]))
        poses.append(se3(R, t))
        if stamp_col is not None:
            stamps.append(_cell(path, row, cells[stamp_col], header[stamp_col], fix))
        rows.append(row)
    if q_present:
        fmt = "csv-quat-wxyz" if index["qw"] < index["qx"] else "csv-quat-xyzw"
    else:
        fmt = "csv-rotvec"
    return PoseTable(np.array(poses), np.array(stamps) if stamp_col is not None else None, tuple(rows), str(path), fmt)


def _read_tum(path: Path, divisor: float) -> PoseTable:
    lines = _content_lines(_read_text(path))
    if not lines:
        raise InputError(path, None, "the file is empty (or only comments): write one line "
                         "'stamp tx ty tz qx qy qz qw' per pose")
    names = ("stamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
    fix = "fix or delete the line"
    poses, stamps, rows = [], [], []
    for row, line in lines:
        cells = line.split()
        if len(cells) != len(names):
            comma = " (commas are not separators here: use spaces)" if "," in line else ""
            raise InputError(path, row, f"the line has {len(cells)} values, a TUM line has 8 (stamp tx ty tz qx qy qz "
                             f"qw){comma}: fix or delete the line")
        v = [_cell(path, row, c, n, fix) for c, n in zip(cells, names)]
        poses.append(se3(_quat_matrix(path, row, np.array(v[4:8])), np.array(v[1:4]) / divisor))
        stamps.append(v[0])
        rows.append(row)
    return PoseTable(np.array(poses), np.array(stamps), tuple(rows), str(path), "tum")


def _check_matrix(path: PathLike, row: int, T: np.ndarray, what: str) -> None:
    """Raise InputError unless T (4, 4) is finite and homogeneous with an orthonormal rotation (det +1)."""
    if not np.all(np.isfinite(T)):
        raise InputError(path, row, f"{what} contains NaN or inf: re-measure this station or delete the pose")
    if np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > 1e-9:
        raise InputError(path, row, f"{what} has bottom row {T[3].tolist()}, expected [0, 0, 0, 1]: write homogeneous "
                         "4x4 matrices row by row (is the matrix transposed?)")
    R = T[:3, :3]
    dev = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if dev > ORTHONORMAL_TOL or det <= 0:
        raise InputError(path, row, f"the rotation of {what} is not a rotation (max |R^T R - I| = {dev:.2e}, det = "
                         f"{det:.6f}): write orthonormal rotations with det +1 and enough digits (%.17g)")


def _matrix_from_document(path: Path, k: int, m: Any) -> np.ndarray:
    what = f"pose {k}"
    if not isinstance(m, (list, tuple)) or not all(isinstance(r, (list, tuple)) for r in m):
        flat = " (a flat list? nest it as 4 rows of 4 numbers)" if isinstance(m, (list, tuple)) and len(m) == 16 else ""
        raise InputError(path, k, f"{what} is not a 4x4 matrix (a list of 4 rows of 4 numbers){flat}: fix or delete "
                         "the pose")
    if len(m) != 4 or any(len(r) != 4 for r in m):
        if not m:
            shape = "an empty"
        elif len({len(r) for r in m}) == 1:
            shape = f"a {len(m)}x{len(m[0])}"
        else:
            shape = f"a {len(m)}-row (row lengths {'/'.join(str(len(r)) for r in m)})"
        hint = "add the bottom row [0, 0, 0, 1]" if len(m) == 3 and all(len(r) == 4 for r in m) else \
            "write a 4x4 homogeneous matrix (4 rows of 4 numbers)"
        raise InputError(path, k, f"{what} is {shape} matrix, expected 4x4: {hint}")
    T = np.empty((4, 4))
    for i, r in enumerate(m):
        for j, value in enumerate(r):
            x = _number(value)
            if x is None:
                raise InputError(path, k, f"entry {value!r} (row {i + 1}, column {j + 1}) of {what} is not a number: "
                                 "fix or delete the pose")
            T[i, j] = x
    _check_matrix(path, k, T, what)
    return T


def _from_document(path: Path, data: Any, fmt: str, divisor: float) -> PoseTable:
    kind = "JSON" if fmt.startswith("json") else "YAML"
    shape_help = 'a list of 4x4 matrices or an object {"poses": [...], "stamps": [...]}'
    if data is None or (isinstance(data, (str, list, dict)) and len(data) == 0):
        raise InputError(path, None, f"the file is empty: write {shape_help}")
    stamps_raw = None
    if isinstance(data, dict):
        if "poses" not in data:
            keys = ", ".join(repr(str(k)) for k in data)
            raise InputError(path, None, f"the {kind} object has keys {keys} but no 'poses': write {shape_help}")
        poses_raw, stamps_raw = data["poses"], data.get("stamps")
    elif isinstance(data, list):
        poses_raw = data
    else:
        raise InputError(path, None, f"the file holds a {type(data).__name__}, not poses: write {shape_help}")
    if not isinstance(poses_raw, list):
        raise InputError(path, None, f"'poses' is a {type(poses_raw).__name__}, expected a list of 4x4 matrices: "
                         f"write {shape_help}")
    if not poses_raw:
        raise InputError(path, None, "'poses' is an empty list: add one 4x4 matrix per station")
    if len(poses_raw) == 4 and all(_number(v) is not None for r in poses_raw if isinstance(r, list) for v in r) and \
            all(isinstance(r, list) and len(r) == 4 for r in poses_raw):
        raise InputError(path, None, f"the file holds a single 4x4 matrix: write {shape_help} (wrap the matrix in a "
                         "list for one station)")
    poses = np.array([_matrix_from_document(path, k, m) for k, m in enumerate(poses_raw, 1)])
    poses[:, :3, 3] /= divisor
    stamps = None
    if stamps_raw is not None:
        if not isinstance(stamps_raw, list) or len(stamps_raw) != len(poses):
            n = len(stamps_raw) if isinstance(stamps_raw, list) else type(stamps_raw).__name__
            raise InputError(path, None, f"'stamps' has {n} entries for {len(poses)} poses: give one stamp [s] per "
                             "pose, or leave 'stamps' out")
        stamps = np.empty(len(poses))
        for k, value in enumerate(stamps_raw, 1):
            x = _number(value)
            if x is None or not math.isfinite(x):
                raise InputError(path, k, f"stamp {value!r} of pose {k} is not a finite number: fix the stamp or "
                                 "delete the pose")
            stamps[k - 1] = x
    return PoseTable(poses, stamps, tuple(range(1, len(poses) + 1)), str(path), fmt)


def _read_json(path: Path, divisor: float) -> PoseTable:
    text = _read_text(path)
    if not text.strip():
        raise InputError(path, None, 'the file is empty: write a list of 4x4 matrices or {"poses": [...]}')
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(path, exc.lineno, f"not valid JSON ({exc.msg} at column {exc.colno}): fix the syntax "
                         "(a missing comma or bracket?)") from None
    return _from_document(path, data, "json-matrices", divisor)


def _yaml_load(path: Path) -> Any:
    text = _read_text(path)
    if not text.strip():
        raise InputError(path, None, "the file is empty: write a list of 4x4 matrices, {poses: [...]} or a ViSP pose")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(path, mark.line + 1 if mark is not None else None,
                         f"not valid YAML ({problem}): fix the syntax (indentation, a missing bracket?)") from None


def _is_visp(data: Any) -> bool:
    return isinstance(data, dict) and {"rows", "cols", "data"} <= set(data)


def _read_yaml(path: Path, divisor: float) -> PoseTable:
    data = _yaml_load(path)
    if _is_visp(data):
        return _visp_table(str(path), [path], [data], divisor)
    return _from_document(path, data, "yaml-matrices", divisor)


def _read_npy(path: Path, divisor: float) -> PoseTable:
    try:
        with open(path, "rb") as f:
            if f.read(6) != b"\x93NUMPY":
                raise InputError(path, None, "not a NumPy .npy file (no .npy header): save the poses with numpy.save")
            f.seek(0)
            arr = np.load(f, allow_pickle=False)
    except InputError:
        raise
    except OSError as exc:
        raise InputError(path, None, f"cannot read the file ({exc.strerror or exc}): check its permissions") from None
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise InputError(path, None, "the array holds Python objects (pickled): save a float array of shape "
                             "(N, 4, 4) with numpy.save") from None
        raise InputError(path, None, f"not a NumPy .npy file ({exc}): save the poses with numpy.save") from None
    except Exception as exc:  # noqa: BLE001 - np.load raises assorted errors on corrupt files
        raise InputError(path, None, f"not a NumPy .npy file ({exc}): save the poses with numpy.save") from None
    if not isinstance(arr, np.ndarray) or not (np.issubdtype(arr.dtype, np.floating) or
                                               np.issubdtype(arr.dtype, np.integer)):
        kind = arr.dtype if isinstance(arr, np.ndarray) else type(arr).__name__
        raise InputError(path, None, f"the array has dtype {kind}: save a float array of shape (N, 4, 4)")
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        hint = " (one 4x4 matrix: save it as shape (1, 4, 4))" if arr.shape == (4, 4) else ""
        raise InputError(path, None, f"the array has shape {arr.shape}, expected (N, 4, 4){hint}: save an (N, 4, 4) "
                         "stack of 4x4 homogeneous matrices")
    if len(arr) == 0:
        raise InputError(path, None, "the array holds no poses: save one 4x4 matrix per station")
    poses = np.array(arr, dtype=float)
    for k, T in enumerate(poses, 1):
        _check_matrix(path, k, T, f"pose {k}")
    poses[:, :3, 3] /= divisor
    return PoseTable(poses, None, tuple(range(1, len(poses) + 1)), str(path), "npy")


# ViSP ---------------------------------------------------------------------------------------------------------

_VISP_NAME = re.compile(r"^(.*?)(\d+)\.ya?ml$", re.IGNORECASE)


def _natural_key(p: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def _station_number(p: Path) -> Optional[int]:
    m = _VISP_NAME.match(p.name)
    return int(m.group(2)) if m else None


def _read_visp_folder(folder: Path, divisor: float) -> PoseTable:
    series: dict[str, list[Path]] = {}
    for f in folder.iterdir():
        m = _VISP_NAME.match(f.name)
        if m and f.is_file():
            series.setdefault(m.group(1), []).append(f)
    if not series:
        raise InputError(folder, None, "the folder holds no ViSP pose files (<name>_<number>.yaml): pass a pose file, "
                         "or a folder or pattern of ViSP pose files such as 'data/pose_fPe_*.yaml'")
    if len(series) > 1:
        names = ", ".join(f"{prefix}*.yaml" for prefix in sorted(series))
        first = sorted(series)[0]
        raise InputError(folder, None, f"the folder holds several series of pose files ({names}): pass a pattern "
                         f"such as '{folder / (first + '*.yaml')}'")
    (files,) = series.values()
    return _read_visp_series(str(folder), sorted(files, key=_natural_key), divisor)


def _read_visp_series(origin: str, files: list[Path], divisor: float) -> PoseTable:
    bad = [f.name for f in files if f.suffix.lower() not in (".yaml", ".yml")]
    if bad:
        raise InputError(origin, None, f"the pattern matches files that are not ViSP pose files (.yaml): "
                         f"{', '.join(bad[:5])}: narrow the pattern, e.g. 'data/pose_fPe_*.yaml'")
    prefixes = sorted({_VISP_NAME.match(f.name).group(1) for f in files if _VISP_NAME.match(f.name)})
    if len(prefixes) > 1:
        raise InputError(origin, None, f"the pattern matches several series of pose files "
                         f"({', '.join(p + '*.yaml' for p in prefixes)}): narrow it to one, e.g. "
                         f"'{Path(origin).parent / (prefixes[0] + '*.yaml')}'")
    docs = []
    for f in files:
        data = _yaml_load(f)
        if not _is_visp(data):
            raise InputError(f, None, "not a ViSP pose file (expected 'rows: 6', 'cols: 1' and 'data' with 6 values "
                             "[tx, ty, tz, tux, tuy, tuz]): remove it from the folder or narrow the pattern")
        docs.append(data)
    return _visp_table(origin, files, docs, divisor)


def _visp_table(origin: str, files: Sequence[Path], docs: Sequence[Any], divisor: float) -> PoseTable:
    numbers = [_station_number(f) for f in files]
    rows = tuple(numbers) if None not in numbers else tuple(range(1, len(files) + 1))
    seen: dict[int, Path] = {}
    for f, r in zip(files, rows):
        if r in seen:
            raise InputError(f, r, f"station {r} has two files ({seen[r].name} and {f.name}): delete one")
        seen[r] = f
    poses = []
    for f, r, data in zip(files, rows, docs):
        expected = "a ViSP pose vector has 'rows: 6', 'cols: 1' and 6 values in 'data' [tx, ty, tz, tux, tuy, tuz]"
        values = data["data"]
        if isinstance(values, list):
            values = [v[0] if isinstance(v, list) and len(v) == 1 else v for v in values]
        if data["rows"] != 6 or data["cols"] != 1 or not isinstance(values, list) or len(values) != 6:
            n = len(values) if isinstance(values, list) else type(values).__name__
            raise InputError(f, r, f"rows: {data['rows']}, cols: {data['cols']} and {n} data values, but {expected}: "
                             "write the file with vpPoseVector::saveYAML")
        v = np.empty(6)
        for k, (name, value) in enumerate(zip(("tx", "ty", "tz", "tux", "tuy", "tuz"), values)):
            x = _number(value)
            if x is None:
                raise InputError(f, r, f"value {value!r} of {name} is not a number: fix the file or delete the station")
            if not math.isfinite(x):
                raise InputError(f, r, f"{name} is {value} (not finite): re-measure this station or delete the file")
            v[k] = x
        poses.append(se3(so3_exp(v[3:]), v[:3] / divisor))
    return PoseTable(np.array(poses), None, rows, origin, "visp")


# ---------------------------------------------------------------------------------------------------------------
# pairing
# ---------------------------------------------------------------------------------------------------------------


def _interpolate(T0: np.ndarray, T1: np.ndarray, a: float) -> np.ndarray:
    """SLERP rotation and linear translation from T0 (a = 0) to T1 (a = 1)."""
    R0, R1 = T0[:3, :3], T1[:3, :3]
    return se3(R0 @ so3_exp(a * so3_log(R0.T @ R1)), (1.0 - a) * T0[:3, 3] + a * T1[:3, 3])


def pair_by_stamp(
    robot: PoseTable, camera: PoseTable, tolerance_s: float = 0.01, interpolate: bool = False
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Pair the robot and the camera poses of the same stations.

    With stamps in both tables, each camera pose (in file order) gets the robot pose nearest in time if
    within ``tolerance_s`` (``interpolate=False``), or the robot pose interpolated at the camera stamp
    (SLERP rotation, linear translation between the two bracketing robot poses; only for camera stamps
    strictly inside the robot stamp range, no tolerance) (``interpolate=True``). Camera poses without a
    partner are left out and listed in the report. Otherwise (one or no table with stamps) the poses are
    paired by index, which needs equal lengths (and, for two ViSP series, the same station numbers).

    Args:
        robot: the robot's ``base_T_tcp`` table.
        camera: the camera's ``cam_T_target`` table.
        tolerance_s: largest robot/camera stamp difference of a nearest pair [s].
        interpolate: interpolate the robot pose at the camera stamp instead of taking the nearest.

    Returns:
        ``(base_T_tcp (M, 4, 4), cam_T_target (M, 4, 4), report)``; report keys: ``mode`` ("nearest",
        "interpolated" or "index"), ``paired`` (M), ``unpaired_camera`` (source rows of the camera poses
        left out), ``max_dt_s`` (largest |stamp difference| of a pair, for "interpolated" to the nearer
        bracketing robot stamp; None for "index"), ``camera_rows`` and ``robot_rows`` (source rows of each
        pair; for "interpolated" a [before, after] pair of robot rows), ``note`` (or None).

    Raises:
        InputError: different lengths when pairing by index, or fewer than 3 pairs.
        ValueError: a negative tolerance.
    """
    if tolerance_s < 0:
        raise ValueError(f"tolerance_s must be >= 0, got {tolerance_s}")
    if robot.stamps is None or camera.stamps is None:
        return _pair_by_index(robot, camera)
    rs, cs = np.asarray(robot.stamps, float), np.asarray(camera.stamps, float)
    order = np.argsort(rs, kind="stable")
    rs_sorted = rs[order]
    base, cam, cam_rows, rob_rows, unpaired, dts = [], [], [], [], [], []
    for k, s in enumerate(cs):
        if interpolate:
            if not rs_sorted[0] < s < rs_sorted[-1]:
                unpaired.append(camera.rows[k])
                continue
            j = int(np.searchsorted(rs_sorted, s, side="right"))  # rs_sorted[j-1] <= s < rs_sorted[j]
            i0, i1 = int(order[j - 1]), int(order[j])
            a = float((s - rs_sorted[j - 1]) / (rs_sorted[j] - rs_sorted[j - 1]))
            base.append(_interpolate(robot.poses[i0], robot.poses[i1], a))
            rob_rows.append([robot.rows[i0], robot.rows[i1]])
            dts.append(float(min(s - rs_sorted[j - 1], rs_sorted[j] - s)))
        else:
            j = int(np.searchsorted(rs_sorted, s))
            cands = [i for i in (j - 1, j) if 0 <= i < len(rs_sorted)]
            best = min(cands, key=lambda i: abs(rs_sorted[i] - s))
            dt = float(abs(rs_sorted[best] - s))
            if dt > tolerance_s + _STAMP_SLACK_S:
                unpaired.append(camera.rows[k])
                continue
            base.append(np.array(robot.poses[int(order[best])]))
            rob_rows.append(robot.rows[int(order[best])])
            dts.append(dt)
        cam.append(np.array(camera.poses[k]))
        cam_rows.append(camera.rows[k])
    mode = "interpolated" if interpolate else "nearest"
    if len(base) < MIN_STATIONS:
        how = ("camera stamps must lie strictly inside the robot stamp range" if interpolate else
               f"a pair needs stamps at most {tolerance_s:g} s apart")
        remedy = "record robot poses around every camera frame" if interpolate else "pass a larger tolerance"
        raise InputError(
            camera.path, None,
            f"only {len(base)} of {len(camera)} camera poses have a robot pose ({mode} pairing with {robot.path}; "
            f"{how}; robot stamps span [{rs.min():.10g}, {rs.max():.10g}] s, camera stamps [{cs.min():.10g}, "
            f"{cs.max():.10g}] s); at least {MIN_STATIONS} pairs are needed: check that both files use the same clock "
            f"and seconds, or {remedy}",
        )
    report = {"mode": mode, "paired": len(base), "unpaired_camera": unpaired, "max_dt_s": max(dts),
              "camera_rows": cam_rows, "robot_rows": rob_rows, "note": None}
    return np.array(base), np.array(cam), report


def _pair_by_index(robot: PoseTable, camera: PoseTable) -> tuple[np.ndarray, np.ndarray, dict]:
    n, m = len(robot), len(camera)
    if n != m:
        raise InputError(
            robot.path, None,
            f"robot file has {n} poses, camera file ({camera.path}) {m}: give one pose per station in the same "
            "order, or add a stamp column to both",
        )
    if robot.format == "visp" and camera.format == "visp" and robot.rows != camera.rows:
        k = next(i for i, (a, b) in enumerate(zip(robot.rows, camera.rows)) if a != b)
        raise InputError(
            robot.path, robot.rows[k],
            f"robot station {robot.rows[k]} meets camera station {camera.rows[k]} ({camera.path}): the station numbers "
            "of the two series differ; give both the same stations (delete the files without a partner)",
        )
    if n < MIN_STATIONS:
        raise InputError(robot.path, None, f"robot and camera files ({camera.path}) have {n} poses each: at least "
                         f"{MIN_STATIONS} stations are needed (10 or more recommended)")
    note = None
    if (robot.stamps is None) != (camera.stamps is None):
        which = "robot" if robot.stamps is not None else "camera"
        note = f"only the {which} file has stamps: paired by index"
    report = {"mode": "index", "paired": n, "unpaired_camera": [], "max_dt_s": None,
              "camera_rows": list(camera.rows), "robot_rows": list(robot.rows), "note": note}
    return np.array(robot.poses, dtype=float), np.array(camera.poses, dtype=float), report


# ---------------------------------------------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------------------------------------------


def _check_target(path: Path, force: bool) -> None:
    parent = path.parent
    if not parent.exists():
        raise OutputError(path, f"folder {parent} does not exist: create it first")
    if not parent.is_dir():
        raise OutputError(path, f"{parent} is not a folder: choose an output path inside a folder")
    if path.is_dir():
        raise OutputError(path, "this is a folder: give a file name")
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass --force to overwrite")


def _atomic_write_bytes(path: PathLike, data: bytes, force: bool) -> None:
    path = Path(path)
    _check_target(path, force)
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies, as for open()
            break
        except FileExistsError:
            continue
    else:  # pragma: no cover - 100 random name collisions
        raise OSError(errno.EEXIST, "cannot create a temporary file", str(path.parent))
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path: PathLike, text: str, force: bool) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically: a temporary file in the same folder, then ``os.replace``.

    Readers see either the old file or the complete new one, never a partial write; nothing is left
    behind on failure.

    Args:
        path: the file to write.
        text: its content.
        force: overwrite an existing file.

    Raises:
        FileExistsError: the file exists and ``force`` is false ("... exists; pass --force to overwrite").
        OutputError: the folder does not exist, or the path is a folder.
    """
    _atomic_write_bytes(path, text.encode("utf-8"), force)


def _builtin(obj: Any) -> Any:
    """JSON/YAML-safe copy of ``obj``: numpy arrays and scalars, tuples and paths to plain Python."""
    if isinstance(obj, dict):
        return {str(k): _builtin(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_builtin(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _builtin(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def dump_result(path: PathLike, payload: dict, force: bool) -> None:
    """Write a result dictionary as JSON (indent 2) or YAML, chosen by the extension, atomically.

    Args:
        path: ``.json``, ``.yaml`` or ``.yml`` file.
        payload: plain data; numpy arrays and scalars are converted to lists and numbers.
        force: overwrite an existing file.

    Raises:
        OutputError: another extension, or a missing folder.
        FileExistsError: the file exists and ``force`` is false.
    """
    path = Path(path)
    ext = path.suffix.lower()
    data = _builtin(payload)
    if ext == ".json":
        text = json.dumps(data, indent=2) + "\n"
    elif ext in (".yaml", ".yml"):
        text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    else:
        raise OutputError(path, f"unknown result file type {ext or '(no extension)'!r}: use .json, .yaml or .yml")
    atomic_write_text(path, text, force)


def _f(x: float) -> str:
    """Shortest text that reads back as exactly the same float (also valid YAML 1.1: always a '.')."""
    s = repr(float(x))
    if "e" in s and "." not in s:
        mantissa, exponent = s.split("e")
        s = f"{mantissa}.0e{exponent}"
    return s


_FMT_BY_EXT = {".csv": "csv-quat-xyzw", ".json": "json-matrices", ".yaml": "yaml-matrices", ".yml": "yaml-matrices",
               ".npy": "npy", ".tum": "tum", ".txt": "tum"}
_EXTS_BY_FMT = {"csv-quat-xyzw": (".csv",), "csv-quat-wxyz": (".csv",), "csv-rotvec": (".csv",),
                "json-matrices": (".json",), "yaml-matrices": (".yaml", ".yml"), "npy": (".npy",),
                "tum": (".tum", ".txt")}


def _row_text(row: np.ndarray) -> str:
    return "[" + ", ".join(_f(v) for v in row) + "]"


def _json_matrix(T: np.ndarray, indent: int) -> str:
    """A 4x4 matrix as a JSON list of rows, one row per line, the first indented by ``indent``."""
    return " " * indent + "[" + (",\n" + " " * (indent + 1)).join(_row_text(r) for r in T) + "]"


def write_poses(
    path: PathLike,
    poses: Union[np.ndarray, Iterable],
    stamps: Optional[Sequence[float]] = None,
    fmt: Optional[str] = None,
    *,
    force: bool = False,
) -> str:
    """Write poses in one of the readable formats, so that :func:`read_poses` reads them back exactly.

    Floats are written with round-trip precision; quaternions with qw >= 0, rotation vectors with angle
    in [0, pi]. The file is written atomically (see :func:`atomic_write_text`).

    Args:
        path: the file; its extension must fit the format.
        poses: (N, 4, 4) poses [m] (or ``gtsam.Pose3`` objects).
        stamps: (N,) stamps [s], or None. Needed for TUM; not possible for NPY.
        fmt: one of :data:`FORMATS` but "visp" (use :func:`write_visp`); None: by extension
            (``.csv`` -> "csv-quat-xyzw", ``.json``, ``.yaml``/``.yml``, ``.npy``, ``.tum``/``.txt``).
        force: overwrite an existing file.

    Returns:
        The format written.

    Raises:
        OutputError: unknown format or extension, extension not fitting the format, stamps the format
            cannot hold (or missing for TUM), wrong number of stamps, missing folder.
        FileExistsError: the file exists and ``force`` is false.
        ValueError: poses that are not (N, 4, 4) homogeneous with orthonormal rotations.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if fmt == "visp":
        raise OutputError(path, "ViSP writes one file per station: use write_visp(folder, poses, prefix)")
    if fmt is None:
        if ext not in _FMT_BY_EXT:
            raise OutputError(path, f"unknown file type {ext or '(no extension)'!r}: use "
                              f"{', '.join(sorted(_FMT_BY_EXT))} (or write_visp for ViSP)")
        fmt = _FMT_BY_EXT[ext]
    if fmt not in _EXTS_BY_FMT:
        raise OutputError(path, f"unknown format {fmt!r}: use one of {', '.join(_EXTS_BY_FMT)}")
    if ext not in _EXTS_BY_FMT[fmt]:
        raise OutputError(path, f"a {fmt} file needs the extension {' or '.join(_EXTS_BY_FMT[fmt])} (read_poses "
                          "chooses the reader by extension): rename the file")
    T = as_pose_stack(poses, "poses")
    st = None
    if stamps is not None:
        st = np.asarray(stamps, dtype=float).reshape(-1)
        if len(st) != len(T) or not np.all(np.isfinite(st)):
            raise OutputError(path, f"{len(st)} stamps for {len(T)} poses (or a non-finite stamp): give one finite "
                              "stamp per pose")
    if fmt == "npy":
        if st is not None:
            raise OutputError(path, "the .npy format cannot hold stamps: use .csv, .tum, .json or .yaml")
        buf = BytesIO()
        np.save(buf, T, allow_pickle=False)
        _atomic_write_bytes(path, buf.getvalue(), force)
        return fmt
    if fmt == "tum" and st is None:
        raise OutputError(path, "a TUM file needs a stamp per pose: pass stamps (or write .csv, .json, .yaml or .npy)")
    lines: list[str] = []
    if fmt.startswith("csv"):
        rot = {"csv-quat-xyzw": ["qx", "qy", "qz", "qw"], "csv-quat-wxyz": ["qw", "qx", "qy", "qz"],
               "csv-rotvec": ["rx", "ry", "rz"]}[fmt]
        lines.append(",".join((["stamp"] if st is not None else []) + ["x", "y", "z"] + rot))
        for k, Tk in enumerate(T):
            if fmt == "csv-rotvec":
                r = list(so3_log(Tk[:3, :3]))
            else:
                q = matrix_to_quat_xyzw(Tk[:3, :3])
                r = list(q) if fmt == "csv-quat-xyzw" else [q[3], q[0], q[1], q[2]]
            values = ([st[k]] if st is not None else []) + list(Tk[:3, 3]) + r
            lines.append(",".join(_f(v) for v in values))
    elif fmt == "tum":
        lines.append("# timestamp tx ty tz qx qy qz qw")
        for k, Tk in enumerate(T):
            lines.append(" ".join(_f(v) for v in [st[k], *Tk[:3, 3], *matrix_to_quat_xyzw(Tk[:3, :3])]))
    elif fmt == "json-matrices":
        if st is None:
            lines += ["[", ",\n".join(_json_matrix(Tk, 2) for Tk in T), "]"]
        else:
            lines += ["{", '  "poses": [', ",\n".join(_json_matrix(Tk, 4) for Tk in T), "  ],",
                      '  "stamps": [' + ", ".join(_f(v) for v in st) + "]", "}"]
    else:  # yaml-matrices: block list of poses, each a block list of 4 flow rows
        lines.append("poses:")
        for Tk in T:
            lines += [("  - - " if i == 0 else "    - ") + _row_text(r) for i, r in enumerate(Tk)]
        if st is not None:
            lines.append("stamps: [" + ", ".join(_f(v) for v in st) + "]")
    atomic_write_text(path, "\n".join(lines) + "\n", force)
    return fmt


def write_visp(
    directory: PathLike, poses: Union[np.ndarray, Iterable], prefix: str, *, force: bool = False
) -> list[Path]:
    """Write one ViSP ``vpPoseVector::saveYAML`` file per station: ``{prefix}_1.yaml``, ``{prefix}_2.yaml``, ...

    Each file holds ``rows: 6``, ``cols: 1`` and ``data`` = [tx, ty, tz] [m] and the theta-u rotation
    vector [rad] (angle in [0, pi]), at round-trip precision. Nothing is written when any file would be
    refused.

    Args:
        directory: an existing folder.
        poses: (N, 4, 4) poses [m].
        prefix: the name before the station number, e.g. "pose_fPe" (robot) or "pose_cPo" (camera); a
            trailing "_" is optional.
        force: overwrite existing files of the same names.

    Returns:
        The files written, in station order.

    Raises:
        OutputError: missing folder, or the folder already holds files of this series with station numbers
            beyond N (they would be read as extra stations: delete them first).
        FileExistsError: a file exists and ``force`` is false.
        ValueError: poses that are not (N, 4, 4) homogeneous with orthonormal rotations.
    """
    directory = Path(directory)
    T = as_pose_stack(poses, "poses")
    stem = prefix.rstrip("_") + "_"
    if not directory.is_dir():
        raise OutputError(directory, f"folder {directory} does not exist: create it first")
    paths = [directory / f"{stem}{i}.yaml" for i in range(1, len(T) + 1)]
    stale = sorted((f for f in directory.iterdir()
                    if (m := _VISP_NAME.match(f.name)) and m.group(1) == stem and int(m.group(2)) > len(T)),
                   key=_natural_key)
    if stale:
        more = f" (and {len(stale) - 5} more)" if len(stale) > 5 else ""
        names = ", ".join(f.name for f in stale[:5])
        raise OutputError(directory, f"the folder already holds {names}{more}, which would be "
                          f"read as extra stations of the {len(T)} written: delete them or write to an empty folder")
    for p in paths:
        _check_target(p, force)
    for p, Tk in zip(paths, T):
        values = [*Tk[:3, 3], *so3_log(Tk[:3, :3])]
        text = "rows: 6\ncols: 1\ndata:\n" + "".join(f"  - [{_f(v)}]\n" for v in values)
        atomic_write_text(p, text, force)
    return paths


# ---------------------------------------------------------------------------------------------------------------
# the shipped sample files
# ---------------------------------------------------------------------------------------------------------------

#: Seconds between two stations in the sample files' stamps.
SAMPLE_STATION_PERIOD_S = 4.0
#: The camera's stamps in the sample files lag the robot's by this [s] (exercises the pairing).
SAMPLE_CAMERA_DELAY_S = 0.003


def write_sample_files(folder: PathLike, force: bool = True) -> list[Path]:
    """Write the shipped sample (:func:`gtsam_handeye.sample_data.load_sample`) in every input format.

    Files: ``robot.csv`` (stamp, x, y, z, qx, qy, qz, qw), ``camera.csv`` (the same columns, stamps
    +3 ms), ``robot.tum``, ``camera.json`` (a list of 4x4 matrices), ``robot.npy`` and
    ``visp/pose_fPe_{i}.yaml`` + ``visp/pose_cPo_{i}.yaml`` (i = 1..18). Robot stamps are
    ``4 s * station index``. Regenerate the package's copies with ``python -m gtsam_handeye.io``.

    Args:
        folder: an existing folder (its ``visp`` subfolder is created).
        force: overwrite existing files.

    Returns:
        The files written.
    """
    from ..paper.sample_data import load_sample

    folder = Path(folder)
    sample = load_sample()
    robot_stamps = SAMPLE_STATION_PERIOD_S * np.arange(len(sample.base_T_tcp))
    camera_stamps = robot_stamps + SAMPLE_CAMERA_DELAY_S
    written = []
    for name, poses, stamps in (("robot.csv", sample.base_T_tcp, robot_stamps),
                                ("camera.csv", sample.cam_T_target, camera_stamps),
                                ("robot.tum", sample.base_T_tcp, robot_stamps),
                                ("camera.json", sample.cam_T_target, None),
                                ("robot.npy", sample.base_T_tcp, None)):
        write_poses(folder / name, poses, stamps, force=force)
        written.append(folder / name)
    (folder / "visp").mkdir(exist_ok=True)
    written += write_visp(folder / "visp", sample.base_T_tcp, "pose_fPe", force=force)
    written += write_visp(folder / "visp", sample.cam_T_target, "pose_cPo", force=force)
    return written


if __name__ == "__main__":
    target = Path(__file__).with_name("data") / "samples"
    target.mkdir(exist_ok=True)
    files = write_sample_files(target)
    print(f"wrote {len(files)} files to {target}")
