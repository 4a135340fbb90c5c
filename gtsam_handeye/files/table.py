"""The table every pose reader returns, and the checks of the numbers the readers share.

:class:`PoseTable` holds the poses of one file (or ViSP series) with their stamps, source rows and
warnings. The helpers turn cells, quaternions, rotation vectors and matrices into checked numbers,
raising :class:`~gtsam_handeye.files.errors.InputError` with the file and the row; :func:`float_text` is
the round-trip float format of every writer. Reading a file's text and parsing it (JSON, YAML, CSV
lines) is :mod:`gtsam_handeye.files.reading`'s. Frames: see docs/frames.md.

Rounding: rotations printed with few digits are not exactly orthonormal. A rotation block within
:data:`ROTATION_REPAIR_TOL` of orthonormal (max |R^T R - I|) is replaced by the nearest rotation, a
quaternion within :data:`QUAT_NORM_TOL` of unit norm is normalised; :func:`make_table` turns these repairs
into one warning per file (:attr:`PoseTable.warnings`, also logged on the ``gtsam_handeye.files`` logger).
"""

from __future__ import annotations

import logging
import math
import reprlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gtsam_handeye.files.errors import InputError
from gtsam_handeye.geometry.poses import nearest_rotation, quat_xyzw_to_matrix, so3_exp

__all__ = [
    "MAX_ROTATION_VECTOR_RAD",
    "MAX_TRANSLATION_M",
    "QUAT_NORM_TOL",
    "ROTATION_REPAIR_TOL",
    "ROUNDING_TOL",
    "PathLike",
    "PoseTable",
    "Repairs",
    "cell",
    "check_matrix",
    "check_translation",
    "clip",
    "float_list",
    "float_text",
    "make_table",
    "number",
    "quat_matrix",
    "rotation_vector",
]

PathLike = str | Path

#: Largest accepted | |q| - 1 | of a quaternion read from a file (normalised, with a warning, above
#: :data:`ROUNDING_TOL`). Quaternions printed with 3 decimals are off by up to ~1e-3.
QUAT_NORM_TOL = 1e-3
#: Largest accepted max |R^T R - I| of a rotation block read from a file; above :data:`ROUNDING_TOL` it is
#: replaced by the nearest rotation, with a warning (6 printed digits give ~1e-6, 4 digits ~1e-4).
ROTATION_REPAIR_TOL = 1e-4
#: Deviations from orthonormality / unit norm up to this are float rounding: no repair, no warning.
ROUNDING_TOL = 1e-9
#: Largest plausible length of a translation read from a file [m]: beyond it the numbers are not a pose.
MAX_TRANSLATION_M = 1e6
#: Largest plausible rotation angle of a rotation vector read from a file [rad].
MAX_ROTATION_VECTOR_RAD = 1e6

_LOG = logging.getLogger("gtsam_handeye.files")
_RECORD_FORMATS = ("json-matrices", "yaml-matrices", "npy")  # rows are pose numbers
_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 40
_REPR.maxlong = 40


@dataclass(frozen=True, eq=False)
class PoseTable:
    """The poses of one file (or ViSP series), with where each came from.

    Attributes:
        poses: (N, 4, 4) homogeneous poses ``a_T_b``, translations in metres.
        stamps: (N,) time stamps [s], or None when the file has none.
        rows: source line number (CSV, TUM) or record number (JSON, YAML, NPY: 1-based pose index; ViSP:
            the station number in the file name; 4x4-matrix text: the line of the block's first row) of each
            pose, for error messages.
        path: the file, folder or pattern read.
        format: a format name of :data:`gtsam_handeye.files.registry.FORMATS`.
        warnings: what the reader repaired (e.g. re-orthonormalised rotations), one sentence per kind,
            each naming the file; show them to the user.
    """

    poses: np.ndarray
    stamps: np.ndarray | None
    rows: tuple[int, ...]
    path: str
    format: str
    warnings: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.poses)


def clip(value: Any) -> str:
    """A short ``repr`` of ``value`` for a message (at most about 40 characters, nesting cut)."""
    return _REPR.repr(value)


def number(value: Any) -> float | None:
    """``float(value)`` for numbers and numeric strings (PyYAML reads '1e-05' as a string), else None.

    An integer too large for a float (310 digits or more) gives +-inf, which the callers refuse as not finite.
    """
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, np.integer)):
        try:
            return float(value)
        except OverflowError:
            return math.inf if value > 0 else -math.inf
    if isinstance(value, (float, np.floating)):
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
        raise InputError(path, row, f"the cell in column {clip(column)[1:-1]} is empty: {fix}")
    value = number(text)
    if value is None:
        raise InputError(path, row, f"cell {clip(text.strip())} in column {clip(column)[1:-1]} is not a number: {fix}")
    if not math.isfinite(value):
        raise InputError(path, row, f"column {clip(column)[1:-1]} is {clip(text.strip())[1:-1]} (not finite): "
                         "re-measure this station or delete the row")
    return value


@dataclass
class Repairs:
    """The rounding repairs one reader made: ``(row, deviation)`` of each repaired rotation and quaternion.

    Attributes:
        rotations: re-orthonormalised rotation blocks, with their max |R^T R - I|.
        quaternions: normalised quaternions, with their | |q| - 1 |.
    """

    rotations: list[tuple[int, float]] = field(default_factory=list)
    quaternions: list[tuple[int, float]] = field(default_factory=list)

    def warnings(self, path: PathLike, total: int) -> tuple[str, ...]:
        """One sentence per kind of repair, naming the file, the count and the largest deviation (and its row)."""
        out = []
        for repaired, what, measure, done in (
                (self.rotations, "rotations were not orthonormal", "max |R^T R - I|",
                 "replaced each by the nearest rotation (SVD, det +1)"),
                (self.quaternions, "quaternions were not of unit norm", "| |q| - 1 |", "normalised them")):
            if repaired:
                row, dev = max(repaired, key=lambda r: r[1])
                out.append(f"{path}: {len(repaired)} of {total} {what} (largest {measure} = {dev:.1e}, row {row}), "
                           f"as in data printed with few digits: {done}; nothing to do unless unexpected")
        return tuple(out)


def quat_matrix(path: PathLike, row: int, q_xyzw: np.ndarray, repairs: Repairs | None = None) -> np.ndarray:
    """The (3, 3) rotation of a quaternion (qx, qy, qz, qw) read from a file (normalised).

    Args:
        path: the file, for the message.
        row: its line number.
        q_xyzw: (4,) the quaternion as read.
        repairs: where to record a normalisation beyond :data:`ROUNDING_TOL` (for the file's warning).

    Raises:
        InputError: the norm is off 1 by more than :data:`QUAT_NORM_TOL` (a column mix-up, Euler angles, ...).
    """
    norm = math.hypot(*(float(v) for v in q_xyzw))  # no overflow for huge entries
    dev = abs(norm - 1.0)
    if not dev <= QUAT_NORM_TOL:
        raise InputError(
            path, row,
            f"quaternion (qx, qy, qz, qw) = ({', '.join(f'{v:.6g}' for v in q_xyzw)}) has norm {norm:.6g}: this does "
            "not look like a unit quaternion; check the column order (qw first or last?) and that the four "
            "columns hold a quaternion (not Euler angles or a rotation vector)",
        )
    if dev > ROUNDING_TOL and repairs is not None:
        repairs.quaternions.append((row, dev))
    return quat_xyzw_to_matrix(q_xyzw)


def check_matrix(path: PathLike, row: int, T: np.ndarray, what: str, repairs: Repairs | None = None) -> np.ndarray:
    """Check that ``T`` (4, 4) is finite and homogeneous with a rotation block (det +1); return it.

    A rotation block off orthonormal by more than :data:`ROUNDING_TOL` but at most :data:`ROTATION_REPAIR_TOL`
    (max |R^T R - I|) is replaced by the nearest rotation in the returned copy and recorded in ``repairs``.

    Args:
        path: the file, for the message.
        row: the record (or line) number of the matrix.
        T: the matrix.
        what: its name in the message (e.g. "pose 3").
        repairs: where to record a re-orthonormalisation (for the file's warning).

    Returns:
        ``T``, or a copy with the nearest rotation.

    Raises:
        InputError: NaN or inf, a bottom row other than [0, 0, 0, 1], or a rotation block that is not a rotation
            (off orthonormal by more than :data:`ROTATION_REPAIR_TOL`, or det <= 0).
    """
    if not np.all(np.isfinite(T)):
        raise InputError(path, row, f"{what} contains NaN or inf: re-measure this station or delete the pose")
    if np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > 1e-9:
        raise InputError(path, row, f"{what} has bottom row {T[3].tolist()}, expected [0, 0, 0, 1]: write homogeneous "
                         "4x4 matrices row by row (is the matrix transposed?)")
    R = T[:3, :3]
    with np.errstate(over="ignore", invalid="ignore"):  # huge entries: dev = inf, refused below
        dev = float(np.abs(R.T @ R - np.eye(3)).max())
        det = float(np.linalg.det(R))
    if not dev <= ROTATION_REPAIR_TOL or det <= 0:
        mirror = " (a mirror image)" if det < 0 and dev <= ROTATION_REPAIR_TOL else ""
        raise InputError(path, row, f"the rotation of {what} is not a rotation (max |R^T R - I| = {dev:.2e}, more than "
                         f"{ROTATION_REPAIR_TOL:g} is not rounding; det = {det:.6f}{mirror}): check that the upper "
                         "left 3x3 block holds a rotation (scaled, transposed or mixed-up values?)")
    if dev <= ROUNDING_TOL:
        return T
    out = np.array(T, dtype=float)
    out[:3, :3] = nearest_rotation(R)
    if repairs is not None:
        repairs.rotations.append((row, dev))
    return out


def check_translation(path: PathLike, row: int | None, t_m: np.ndarray, what: str) -> None:
    """Refuse a translation (3,) [m] longer than :data:`MAX_TRANSLATION_M` (not a pose in metres).

    Raises:
        InputError: naming ``row`` and ``what`` (e.g. "the translation of pose 3").
    """
    length = math.hypot(*(float(v) for v in t_m))  # no overflow for huge entries
    if not length <= MAX_TRANSLATION_M:
        raise InputError(path, row, f"{what} is {length:.3g} m long, more than {MAX_TRANSLATION_M:g} m: these numbers "
                         "are not a pose in metres; check the columns and the units, or delete the pose")


def rotation_vector(path: PathLike, row: int | None, w: np.ndarray) -> np.ndarray:
    """The (3, 3) rotation of a rotation vector ``w`` (3,) [rad] read from a file, any angle up to
    :data:`MAX_ROTATION_VECTOR_RAD`.

    Raises:
        InputError: a longer rotation vector (naming ``row``): not a rotation in radians.
    """
    angle = math.hypot(*(float(v) for v in w))
    if not angle <= MAX_ROTATION_VECTOR_RAD:
        raise InputError(path, row, f"the rotation vector is {angle:.3g} rad long, more than "
                         f"{MAX_ROTATION_VECTOR_RAD:g} rad: these numbers are not a rotation in radians; check the "
                         "columns, or delete the pose")
    return so3_exp(w)


def make_table(poses: Sequence[np.ndarray] | np.ndarray, stamps: Sequence[float] | np.ndarray | None,
               rows: Sequence[int], path: PathLike, fmt: str, repairs: Repairs | None = None) -> PoseTable:
    """The :class:`PoseTable` of a reader, after checking every translation with :func:`check_translation`.

    The warnings of ``repairs`` go into :attr:`PoseTable.warnings` and to the ``gtsam_handeye.files``
    logger (level WARNING; without logging configured Python prints them on stderr).

    Args:
        poses: N (4, 4) poses, translations in metres.
        stamps: (N,) stamps [s], or None.
        rows: the N source rows (line or record numbers).
        path: the file read.
        fmt: the format name.
        repairs: the repairs made while reading.

    Raises:
        InputError: a translation longer than :data:`MAX_TRANSLATION_M` (naming its row).
    """
    T = np.array(poses, dtype=float).reshape(-1, 4, 4)
    by_record = fmt in _RECORD_FORMATS
    for k, (r, Tk) in enumerate(zip(rows, T), 1):
        check_translation(path, r, Tk[:3, 3], f"the translation of pose {k}" if by_record else "the translation")
    warnings = repairs.warnings(path, len(T)) if repairs is not None else ()
    for w in warnings:
        _LOG.warning("%s", w)
    return PoseTable(T, None if stamps is None else np.array(stamps, dtype=float), tuple(rows), str(path), fmt,
                     warnings)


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

