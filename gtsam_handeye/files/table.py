"""The table every pose reader returns, and the checks the readers share.

:class:`PoseTable` holds the poses of one file (or ViSP series) with their stamps, source rows and
warnings. The helpers read files (regular files only, at most :data:`MAX_FILE_BYTES`), parse JSON / YAML
and turn text, cells, quaternions and matrices into checked numbers, raising
:class:`~gtsam_handeye.files.errors.InputError` with the file and the row; :func:`float_text` is the
round-trip float format of every writer. Frames: see docs/frames.md.

Rounding: rotations printed with few digits are not exactly orthonormal. A rotation block within
:data:`ROTATION_REPAIR_TOL` of orthonormal (max |R^T R - I|) is replaced by the nearest rotation, a
quaternion within :data:`QUAT_NORM_TOL` of unit norm is normalised; :func:`make_table` turns these repairs
into one warning per file (:attr:`PoseTable.warnings`, also logged on the ``gtsam_handeye.files`` logger).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import re
import reprlib
import stat
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gtsam_handeye.files.errors import InputError
from gtsam_handeye.geometry.poses import nearest_rotation, quat_xyzw_to_matrix, so3_exp

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_ROTATION_VECTOR_RAD",
    "MAX_TRANSLATION_M",
    "QUAT_NORM_TOL",
    "ROTATION_REPAIR_TOL",
    "ROUNDING_TOL",
    "PathLike",
    "PoseTable",
    "Repairs",
    "cell",
    "check_file",
    "check_matrix",
    "check_translation",
    "clip",
    "content_lines",
    "float_list",
    "float_text",
    "make_table",
    "number",
    "parse_json",
    "quat_matrix",
    "read_bytes",
    "read_text",
    "read_yaml_document",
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
#: Largest file a reader reads [bytes] (512 MiB; 100 000 stations of CSV take about 15 MB).
MAX_FILE_BYTES = 512 * 1024**2
#: Largest plausible length of a translation read from a file [m]: beyond it the numbers are not a pose.
MAX_TRANSLATION_M = 1e6
#: Largest plausible rotation angle of a rotation vector read from a file [rad].
MAX_ROTATION_VECTOR_RAD = 1e6

_LOG = logging.getLogger("gtsam_handeye.files")
_RECORD_FORMATS = ("json-matrices", "yaml-matrices", "npy")  # rows are pose numbers
_SPECIAL = ((stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISCHR, "a character device (such as /dev/zero)"),
            (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder"))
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


def _special_kind(mode: int) -> str | None:
    """What a file that is not a regular file is ("a named pipe (FIFO)", ...), or None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    return next((what for test, what in _SPECIAL if test(mode)), "not a regular file")


def _size_text(n: int) -> str:
    """``"512 MiB"``, ``"600.5 MiB (629673984 bytes)"`` or ``"100 bytes"``."""
    mib = 1024**2
    if n >= mib:
        return f"{n // mib} MiB" if n % mib == 0 else f"{n / mib:.1f} MiB ({n} bytes)"
    return f"{n} bytes"


def check_file(path: PathLike, mode: int, size: int) -> None:
    """Refuse anything but a regular file of at most :data:`MAX_FILE_BYTES` (from its ``stat``).

    Args:
        path: the file, for the message.
        mode: its ``st_mode``.
        size: its ``st_size`` [bytes].

    Raises:
        InputError: a named pipe, device, socket or folder, or a file larger than :data:`MAX_FILE_BYTES`.
    """
    kind = _special_kind(mode)
    if kind is not None:
        raise InputError(path, None, f"this is {kind}, not a regular file: save the poses to a file and pass "
                         "that file")
    if size > MAX_FILE_BYTES:
        raise InputError(path, None, f"the file is {_size_text(size)}, more than the {_size_text(MAX_FILE_BYTES)} "
                         "a pose file may have: check that this is the right file (100 000 stations of CSV take "
                         "about 15 MB)")


def read_bytes(path: Path) -> bytes:
    """The content of the regular file ``path`` (checked with :func:`check_file` before anything is read).

    The file is opened without blocking (a named pipe without a writer does not hang) and read up to
    :data:`MAX_FILE_BYTES` + 1 bytes, so a file that grows while read is refused too.

    Raises:
        InputError: not a regular file, too large, or unreadable.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise InputError(path, None, f"cannot read the file ({exc.strerror or exc}): check its permissions") from None
    try:
        st = os.fstat(fd)
        check_file(path, st.st_mode, st.st_size)
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise InputError(path, None, f"cannot read the file ({exc.strerror or exc}): check its permissions") from None
    finally:
        os.close(fd)
    if len(data) > MAX_FILE_BYTES:
        check_file(path, stat.S_IFREG, len(data))
    return data


def read_text(path: Path) -> str:
    """The UTF-8 text of ``path`` (a leading byte-order mark dropped; see :func:`read_bytes`).

    Raises:
        InputError: not a regular file, too large, unreadable, or not UTF-8 (the row is the line of the first
            bad byte).
    """
    data = read_bytes(path)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError(path, line, "the file is not UTF-8 text (a binary or spreadsheet file?): export it as "
                         "plain text / CSV") from None


def _digits_error(path: PathLike, text: str, kind: str) -> InputError:
    """The error of a number with more digits than Python converts (``sys.get_int_max_str_digits``)."""
    limit = sys.get_int_max_str_digits() if hasattr(sys, "get_int_max_str_digits") else 4300
    m = re.search(rf"\d{{{limit + 1},}}", text) if limit > 0 else None
    line = text.count("\n", 0, m.start()) + 1 if m else None
    return InputError(path, line, f"a number in this {kind} file has more than {limit} digits, more than Python "
                      "reads (a pose value has at most 17 significant digits): fix the number")


def _depth_error(path: PathLike, kind: str) -> InputError:
    return InputError(path, None, f"the {kind} document nests lists or objects too deeply for the parser (a pose "
                      "file nests 3 levels: a list of matrices of rows): fix the brackets")


def parse_json(path: PathLike, text: str) -> Any:
    """The JSON document of ``text`` (read from ``path``).

    Raises:
        InputError: a syntax error (with its line), a number of more digits than Python converts, or nesting
            too deep for the parser.
    """
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(path, exc.lineno, f"not valid JSON ({exc.msg} at column {exc.colno}): fix the syntax "
                         "(a missing comma or bracket?)") from None
    except RecursionError:
        raise _depth_error(path, "JSON") from None
    except (ValueError, OverflowError):  # an integer beyond sys.get_int_max_str_digits()
        raise _digits_error(path, text, "JSON") from None


def read_yaml_document(path: Path) -> Any:
    """The YAML document of ``path`` (``yaml.safe_load``); PyYAML is imported only here.

    Raises:
        InputError: an empty or unreadable file, a YAML syntax error (with its line), a value PyYAML cannot
            construct (an integer of too many digits, an impossible date), or nesting too deep for the parser.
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
                         f"not valid YAML ({clip(problem)[1:-1]}): fix the syntax (indentation, a missing "
                         "bracket?)") from None
    except RecursionError:
        raise _depth_error(path, "YAML") from None
    except (ValueError, OverflowError, TypeError) as exc:
        if "digits" in str(exc):
            raise _digits_error(path, text, "YAML") from None
        raise InputError(path, None, f"a value PyYAML cannot read ({clip(str(exc))[1:-1]}; an impossible date?): "
                         "fix the value, or quote it") from None


def content_lines(text: str) -> list[tuple[int, str]]:
    """(1-based line number, line) of the lines that are neither blank nor ``#`` comments."""
    return [(i, line) for i, line in enumerate(text.splitlines(), 1)
            if line.strip() and not line.lstrip().startswith("#")]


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


def csv_cells(path: PathLike, row: int, line: str) -> list[str]:
    """The stripped cells of one CSV line (quotes honoured).

    Raises:
        InputError: a line the csv module cannot read.
    """
    try:
        return [c.strip() for c in next(csv.reader([line], skipinitialspace=True))]
    except csv.Error as exc:
        raise InputError(path, row, f"unreadable row ({exc}): fix or delete the row") from None


def csv_header(path: PathLike, row: int, line: str, example: str) -> tuple[list[str], dict[str, int]]:
    """The lower-case column names of a CSV header line and name -> column.

    Args:
        path: the file, for the message.
        row: the header's line number.
        line: the header line.
        example: what to say a header looks like, e.g. "'stamp,x,y,z,qx,qy,qz,qw' (...)".

    Raises:
        InputError: a line of numbers (no header), or a column named twice.
    """
    header = [c.lower() for c in csv_cells(path, row, line)]
    if any(header) and all(number(c) is not None for c in header if c):
        raise InputError(path, row, f"the first line holds numbers, not column names: add a header line such as "
                         f"{example}")
    index: dict[str, int] = {}
    for k, name in enumerate(header):
        if name and name in index:
            raise InputError(path, row, f"column {clip(name)[1:-1]} appears twice in the header: rename or delete one")
        index.setdefault(name, k)
    return header, index
