"""The table every pose reader returns, and the checks the readers share.

:class:`PoseTable` holds the poses of one file (or ViSP series) with their stamps and source rows. The
helpers turn text, cells, quaternions and matrices into checked numbers, raising
:class:`~gtsam_handeye.files.errors.InputError` with the file and the row; :func:`float_text` is the
round-trip float format of every writer. Frames: see docs/frames.md.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..poses import quat_xyzw_to_matrix
from ..validation import ORTHONORMAL_TOL
from .errors import InputError

__all__ = [
    "QUAT_NORM_TOL",
    "PathLike",
    "PoseTable",
    "cell",
    "check_matrix",
    "content_lines",
    "float_list",
    "float_text",
    "number",
    "quat_matrix",
    "read_text",
    "read_yaml_document",
]

PathLike = str | Path

#: Largest accepted | |q| - 1 | of a quaternion read from a file.
QUAT_NORM_TOL = 1e-3


@dataclass(frozen=True, eq=False)
class PoseTable:
    """The poses of one file (or ViSP series), with where each came from.

    Attributes:
        poses: (N, 4, 4) homogeneous poses ``a_T_b``, translations in metres.
        stamps: (N,) time stamps [s], or None when the file has none.
        rows: source line number (CSV, TUM) or record number (JSON, YAML, NPY: 1-based pose index; ViSP:
            the station number in the file name) of each pose, for error messages.
        path: the file, folder or pattern read.
        format: a format name of :data:`gtsam_handeye.files.registry.FORMATS`.
    """

    poses: np.ndarray
    stamps: np.ndarray | None
    rows: tuple[int, ...]
    path: str
    format: str

    def __len__(self) -> int:
        return len(self.poses)


def read_text(path: Path) -> str:
    """The UTF-8 text of ``path`` (a leading byte-order mark dropped).

    Raises:
        InputError: the file cannot be read, or is not UTF-8 (the row is the line of the first bad byte).
    """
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


def read_yaml_document(path: Path) -> Any:
    """The YAML document of ``path`` (``yaml.safe_load``); PyYAML is imported only here.

    Raises:
        InputError: an empty or unreadable file, or a YAML syntax error (with its line).
    """
    import yaml

    text = read_text(path)
    if not text.strip():
        raise InputError(path, None, "the file is empty: write a list of 4x4 matrices, {poses: [...]} or a ViSP pose")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(path, mark.line + 1 if mark is not None else None,
                         f"not valid YAML ({problem}): fix the syntax (indentation, a missing bracket?)") from None


def content_lines(text: str) -> list[tuple[int, str]]:
    """(1-based line number, line) of the lines that are neither blank nor ``#`` comments."""
    return [(i, line) for i, line in enumerate(text.splitlines(), 1)
            if line.strip() and not line.lstrip().startswith("#")]


def number(value: Any) -> float | None:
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


def cell(path: PathLike, row: int, text: str, column: str, fix: str) -> float:
    """The finite number in one text cell.

    Args:
        path: the file, for the message.
        row: its line number.
        text: the cell.
        column: the column name, for the message.
        fix: what to do about a bad cell (e.g. "fix or delete the row").

    Raises:
        InputError: an empty, non-numeric or non-finite cell.
    """
    if not text.strip():
        raise InputError(path, row, f"the cell in column {column} is empty: {fix}")
    value = number(text)
    if value is None:
        raise InputError(path, row, f"cell {text.strip()!r} in column {column} is not a number: {fix}")
    if not math.isfinite(value):
        raise InputError(path, row, f"column {column} is {text.strip()} (not finite): re-measure this station or "
                         "delete the row")
    return value


def quat_matrix(path: PathLike, row: int, q_xyzw: np.ndarray) -> np.ndarray:
    """The (3, 3) rotation of a quaternion (qx, qy, qz, qw) read from a file.

    Raises:
        InputError: the norm is off 1 by more than :data:`QUAT_NORM_TOL` (a column mix-up, Euler angles, ...).
    """
    norm = float(np.linalg.norm(q_xyzw))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        raise InputError(
            path, row,
            f"quaternion (qx, qy, qz, qw) = ({', '.join(f'{v:.6g}' for v in q_xyzw)}) has norm {norm:.6g}: this does "
            "not look like a unit quaternion; check the column order (qw first or last?) and that the four "
            "columns hold a quaternion (not Euler angles or a rotation vector)",
        )
    return quat_xyzw_to_matrix(q_xyzw)


def check_matrix(path: PathLike, row: int, T: np.ndarray, what: str) -> None:
    """Check that ``T`` (4, 4) is finite and homogeneous with an orthonormal rotation (det +1).

    Args:
        path: the file, for the message.
        row: the record number of the matrix.
        T: the matrix.
        what: its name in the message (e.g. "pose 3").

    Raises:
        InputError: NaN or inf, a bottom row other than [0, 0, 0, 1], or a rotation block that is not a rotation.
    """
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


def float_text(x: float) -> str:
    """Shortest text that reads back as exactly the same float (also valid YAML 1.1: always a '.')."""
    s = repr(float(x))
    if "e" in s and "." not in s:
        mantissa, exponent = s.split("e")
        s = f"{mantissa}.0e{exponent}"
    return s


def float_list(values: Iterable[float]) -> str:
    """``[v0, v1, ...]`` with :func:`float_text` numbers (a JSON and YAML flow list)."""
    return "[" + ", ".join(float_text(v) for v in values) + "]"
