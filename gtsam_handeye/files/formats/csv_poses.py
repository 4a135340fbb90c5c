"""CSV pose files: one pose per row, columns named by a header line.

Formats ``csv-quat-xyzw``, ``csv-quat-wxyz`` (a unit quaternion, the name tells which of qx or qw comes
first) and ``csv-rotvec`` (a rotation vector). The header names the columns (case-insensitive, cells may
be padded with spaces): translation ``x, y, z`` (or ``tx, ty, tz``) [m, or mm with ``units="mm"``];
rotation either ``qx, qy, qz, qw`` in any column order or ``rx, ry, rz`` [rad] (axis times angle, any
angle); optional time stamp ``stamp`` (or ``time``, ``timestamp``) [s]. Other columns are ignored;
blank lines and lines starting with ``#`` are skipped. Quaternions are normalised (a warning when
printed with few digits). Example::

    stamp,x,y,z,qx,qy,qz,qw
    0.0,0.1835,-0.3369,0.5209,-0.1611,-0.6992,0.1019,0.6891
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gtsam_handeye.files.errors import InputError
from gtsam_handeye.files.reading import content_lines, csv_cells, csv_header, read_text
from gtsam_handeye.files.table import (
    QUAT_NORM_TOL,
    ROUNDING_TOL,
    PoseTable,
    Repairs,
    cell,
    clip,
    float_text,
    make_table,
    quat_matrix,
    rotation_vector,
)
from gtsam_handeye.geometry.poses import matrix_to_quat_xyzw, se3, so3_log

__all__ = ["CSV_FORMATS", "encode_csv", "read_csv"]

#: The rotation columns of each CSV format, in the order written.
CSV_FORMATS = {
    "csv-quat-xyzw": ("qx", "qy", "qz", "qw"),
    "csv-quat-wxyz": ("qw", "qx", "qy", "qz"),
    "csv-rotvec": ("rx", "ry", "rz"),
}

_CSV_HELP = (
    "expected translation x, y, z (or tx, ty, tz), rotation qx, qy, qz, qw (any order) or rx, ry, rz [rad], "
    "optional stamp (or time, timestamp)"
)
_QUAT = ("qx", "qy", "qz", "qw")
_ROTVEC = ("rx", "ry", "rz")


def _resolve_column(path: Path, row: int, index: dict[str, int], names: Sequence[str]) -> int | None:
    """The column of the one name of ``names`` (aliases) in the header, or None; two aliases are an error."""
    found = [n for n in names if n in index]
    if len(found) > 1:
        raise InputError(path, row, f"the header has both {' and '.join(found)}: keep one of these columns "
                         "(or rename the others)")
    return index[found[0]] if found else None


def read_csv(path: Path, divisor: float) -> PoseTable:
    """Read a CSV pose file (see the module docstring).

    Args:
        path: the file.
        divisor: file translation / divisor = metres (1 or 1000).

    Returns:
        The table; its format tells the rotation columns found.

    Raises:
        InputError: an empty file, a bad header or a bad row (with its line number).
    """
    lines = content_lines(read_text(path))
    if not lines:
        raise InputError(path, None, "the file is empty: write a header line (e.g. 'stamp,x,y,z,qx,qy,qz,qw') and "
                         "one row per station")
    layout = _layout(path, *lines[0])
    if len(lines) == 1:
        raise InputError(path, None, "no data rows after the header: add one row per station")
    split = []
    for row, line in lines[1:]:
        cells = csv_cells(path, row, line)
        if len(cells) != len(layout.header):
            raise InputError(
                path, row,
                f"the row has {len(cells)} cells but the header has {len(layout.header)} columns: fix the row (a "
                "missing or extra comma, or a decimal comma? use '.' for decimals) or delete it",
            )
        split.append((row, cells))
    repairs = Repairs()
    rows = [row for row, _ in split]
    stamped = layout.stamp is not None
    fast = _numeric_block(split, [k for _, k in layout.columns] + ([layout.stamp] if layout.stamp is not None else []))
    if fast is not None and layout.quaternion and _quaternions_fine(fast[:, 3:7]):
        block = _quaternion_poses(path, rows, fast[:, :3] / divisor, fast[:, 3:7], repairs)
        return make_table(block, list(fast[:, 7]) if stamped else None, rows, path, layout.fmt, repairs)
    poses, stamps = _poses_cell_by_cell(path, split, layout, divisor, repairs)
    return make_table(poses, stamps if stamped else None, rows, path, layout.fmt, repairs)


@dataclass(frozen=True)
class _Layout:
    """The columns a CSV header names.

    Attributes:
        header: the header's cells.
        columns: ``(name, column)`` of x, y, z, then of the rotation's (qx, qy, qz, qw or rx, ry, rz).
        stamp: the stamp's column, or None.
        fmt: the format, by the rotation columns (and for quaternions, whether qw comes before qx).
    """

    header: list[str]
    columns: list[tuple[str, int]]
    stamp: int | None
    fmt: str

    @property
    def quaternion(self) -> bool:
        return self.fmt != "csv-rotvec"


def _layout(path: Path, head_row: int, head_line: str) -> _Layout:
    """The layout of the header line; raise naming the missing or conflicting columns."""
    header, index = csv_header(path, head_row, head_line, f"'stamp,x,y,z,qx,qy,qz,qw' ({_CSV_HELP})")
    col = {c: _resolve_column(path, head_row, index, (c, "t" + c)) for c in "xyz"}
    stamp_col = _resolve_column(path, head_row, index, ("stamp", "timestamp", "time"))
    q_present = [c for c in _QUAT if c in index]
    r_present = [c for c in _ROTVEC if c in index]
    missing = [c for c in "xyz" if col[c] is None]
    if q_present and r_present:
        raise InputError(path, head_row, "the header has both quaternion (qx, qy, qz, qw) and rotation vector "
                         "(rx, ry, rz) columns: keep one rotation (or rename the other columns)")
    if q_present or r_present:
        missing += [c for c in (_QUAT if q_present else _ROTVEC) if c not in index]
    else:
        missing.append("qx, qy, qz, qw or rx, ry, rz")
    if missing:
        hint = ""
        if len(header) == 1 and re.search(r"[;\t ]", head_line.strip()):
            hint = "; the header has no commas: separate the cells with commas"
        raise InputError(
            path, head_row,
            f"the header is missing column(s) {', '.join(missing)}: it has {', '.join(clip(h) for h in header[:20])}"
            f"{', ...' if len(header) > 20 else ''}; "
            f"{_CSV_HELP}: rename the columns{hint}",
        )
    rot_names = _QUAT if q_present else _ROTVEC
    columns = [(c, k) for c, k in col.items() if k is not None] + [(n, index[n]) for n in rot_names]
    fmt = "csv-rotvec"
    if q_present:
        fmt = "csv-quat-wxyz" if index["qw"] < index["qx"] else "csv-quat-xyzw"
    return _Layout(header, columns, stamp_col, fmt)


def _poses_cell_by_cell(path: Path, split: list[tuple[int, list[str]]], layout: _Layout, divisor: float,
                        repairs: Repairs) -> tuple[list[np.ndarray], list[float]]:
    """The poses [m] and stamps of the rows, every cell checked: the first bad one gives its row's message."""
    fix = "fix or delete the row"
    header = layout.header
    poses: list[np.ndarray] = []
    stamps: list[float] = []
    for row, cells in split:
        v = {name: cell(path, row, cells[k], header[k], fix) for name, k in layout.columns}
        t = np.array([v["x"], v["y"], v["z"]]) / divisor
        if layout.quaternion:
            R = quat_matrix(path, row, np.array([v["qx"], v["qy"], v["qz"], v["qw"]]), repairs)
        else:
            R = rotation_vector(path, row, np.array([v["rx"], v["ry"], v["rz"]]))
        poses.append(se3(R, t))
        if layout.stamp is not None:
            stamps.append(cell(path, row, cells[layout.stamp], header[layout.stamp], fix))
    return poses, stamps


def _numeric_block(split: list[tuple[int, list[str]]], columns: list[int]) -> np.ndarray | None:
    """The cells of ``columns`` of every row as one (rows, columns) float array when every one is a finite
    number (the common case, parsed at once), else None: the per-cell checks then name the bad cell."""
    try:
        block = np.array([[float(cells[k]) for k in columns] for _, cells in split], dtype=float)
    except ValueError:
        return None
    return block if np.isfinite(block).all() else None


def _quaternions_fine(q: np.ndarray) -> bool:
    """Whether every quaternion (n, 4) is within :data:`QUAT_NORM_TOL` of unit norm (else the per-row check
    gives the message)."""
    return bool(np.all(np.abs(np.linalg.norm(q, axis=1) - 1.0) <= QUAT_NORM_TOL))


def _quaternion_poses(path: Path, rows: list[int], t: np.ndarray, q: np.ndarray, repairs: Repairs) -> np.ndarray:
    """(n, 4, 4) poses of translations t (n, 3) [m] and quaternions q (n, 4) xyzw (normalised; those off unit
    norm by more than the rounding of printed digits are recorded in ``repairs``), as :func:`quat_matrix`."""
    dev = np.abs(np.linalg.norm(q, axis=1) - 1.0)
    repairs.quaternions.extend((rows[i], float(dev[i])) for i in np.flatnonzero(dev > ROUNDING_TOL))
    x, y, z, w = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    T = np.zeros((len(q), 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    T[:, 1, 0], T[:, 1, 1], T[:, 1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    T[:, 2, 0], T[:, 2, 1], T[:, 2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    T[:, :3, 3] = t
    T[:, 3, 3] = 1.0
    return T


def encode_csv(fmt: str, poses: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """The CSV text of ``poses`` in format ``fmt`` (a key of :data:`CSV_FORMATS`).

    Quaternions are written with qw >= 0, rotation vectors with angle in [0, pi], floats at round-trip
    precision.

    Args:
        fmt: "csv-quat-xyzw", "csv-quat-wxyz" or "csv-rotvec".
        poses: (N, 4, 4) checked poses [m].
        stamps: (N,) stamps [s] (a leading ``stamp`` column), or None.

    Returns:
        The UTF-8 file content.
    """
    rot = CSV_FORMATS[fmt]
    lines = [",".join((["stamp"] if stamps is not None else []) + ["x", "y", "z", *rot])]
    for k, T in enumerate(poses):
        if fmt == "csv-rotvec":
            r = list(so3_log(T[:3, :3]))
        else:
            q = matrix_to_quat_xyzw(T[:3, :3])
            r = list(q) if fmt == "csv-quat-xyzw" else [q[3], q[0], q[1], q[2]]
        values = ([stamps[k]] if stamps is not None else []) + list(T[:3, 3]) + r
        lines.append(",".join(float_text(v) for v in values))
    return ("\n".join(lines) + "\n").encode("utf-8")
