"""Text files of 4x4 homogeneous matrices (format ``matrices-txt``), as many lab scripts and data sets write them.

An optional first line holding the number N of matrices, then one block of 4 lines of 4 numbers per pose,
the rows of ``a_T_b`` (rotation block and translation [m, or mm with ``units="mm"``], last row
``0 0 0 1``); numbers separated by spaces, tabs or commas; blank lines (e.g. between blocks) and ``#``
comment lines are skipped. Without the count line the file holds a multiple of 4 such lines. Example::

    2
    1 0 0 0.1
    0 1 0 0.2
    0 0 1 0.3
    0 0 0 1

    0 -1 0 0.5
    1 0 0 0
    0 0 1 0.25
    0 0 0 1

Such files are often named ``.txt`` (the TUM extension too), ``.dat`` or have no extension: for these
:func:`sniff` tells the format from the first line (8 values: TUM; a single integer or 4 values:
matrices). Every matrix is checked (:func:`~gtsam_handeye.files.table.check_matrix`: a rotation block off
orthonormal by rounding is replaced by the nearest rotation, with a warning). Rows of the table are the
line numbers of each block's first row. The file holds no stamps.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from gtsam_handeye.files.errors import InputError
from gtsam_handeye.files.reading import content_lines, read_text
from gtsam_handeye.files.table import PoseTable, Repairs, check_matrix, clip, float_text, make_table, number

__all__ = ["encode_matrices_txt", "parse_matrices_txt", "read_matrices_txt", "sniff"]

_SEPARATORS = re.compile(r"[\s,;]+")
_COUNT = re.compile(r"\+?\d{1,18}")
_TUM_VALUES = 8
_BOTTOM = np.array([0.0, 0.0, 0.0, 1.0])


def _cells(line: str) -> list[str]:
    return [c for c in _SEPARATORS.split(line.strip()) if c]


def sniff(text: str) -> str | None:
    """The format of a text pose file from its first line that is neither blank nor a comment.

    Args:
        text: the file's text.

    Returns:
        "tum" (8 values separated by spaces), "matrices-txt" (a single integer, the count, or 4 numbers: a
        matrix row), or None (neither, or no such line).
    """
    lines = content_lines(text)
    if not lines:
        return None
    line = lines[0][1]
    if len(line.split()) == _TUM_VALUES:
        return "tum"
    cells = _cells(line)
    if len(cells) == 1 and _COUNT.fullmatch(cells[0]):
        return "matrices-txt"
    if len(cells) == 4 and all(number(c) is not None for c in cells):
        return "matrices-txt"
    return None


def read_matrices_txt(path: Path, divisor: float) -> PoseTable:
    """Read a text file of 4x4 matrices (see the module docstring).

    Args:
        path: the file.
        divisor: file translation / divisor = metres (1 or 1000).

    Returns:
        The table, without stamps; rows are the line numbers of the blocks' first rows.

    Raises:
        InputError: an empty file, a wrong count, a line without 4 numbers, an incomplete block, or a block that
            is not a rigid transform (with its line).
    """
    return parse_matrices_txt(path, read_text(path), divisor)


def _row(path: Path, k: int, i: int, row: int, line: str) -> np.ndarray:
    """Row ``i`` (0-based) of block ``k`` at line ``row``: its 4 finite numbers."""
    cells = _cells(line)
    if len(cells) != 4:
        hint = (" (a TUM file? There every line has 8 values, stamp tx ty tz qx qy qz qw, and no count line)"
                if len(cells) == _TUM_VALUES else "")
        raise InputError(path, row, f"row {i + 1} of block {k} has {len(cells)} values, a matrix row has 4{hint}: "
                         "write each 4x4 matrix as 4 lines of 4 numbers")
    out = np.empty(4)
    for j, c in enumerate(cells):
        x = number(c)
        if x is None:
            raise InputError(path, row, f"value {clip(c)} (row {i + 1}, column {j + 1} of block {k}) is not a number: "
                             "fix the line")
        out[j] = x
    return out


def parse_matrices_txt(path: Path, text: str, divisor: float) -> PoseTable:
    """The table of the 4x4-matrix ``text`` read from ``path`` (as :func:`read_matrices_txt`)."""
    lines = content_lines(text)
    if not lines:
        raise InputError(path, None, "the file is empty (or only comments): write the number of matrices, then each "
                         "4x4 matrix as 4 lines of 4 numbers")
    count, count_row, body = None, None, lines
    first = _cells(lines[0][1])
    if len(first) == 1 and _COUNT.fullmatch(first[0]):
        count, count_row, body = int(first[0]), lines[0][0], lines[1:]
        if count == 0:
            raise InputError(path, count_row, "the count line says 0 matrices: write the number of matrices, then one "
                             "4x4 matrix per station")
    if not body:
        raise InputError(path, None, "the file holds no matrices: write each 4x4 matrix as 4 lines of 4 numbers")
    repairs = Repairs()
    poses, rows = [], []
    for k, start in enumerate(range(0, len(body), 4), 1):
        block = body[start:start + 4]
        first_row = block[0][0]
        if count is not None and k > count:
            raise InputError(path, first_row, f"block {k} at line {first_row} is beyond the {count} matrices of the "
                             f"count line (line {count_row}): fix the count or delete the extra lines")
        T = np.array([_row(path, k, i, row, line) for i, (row, line) in enumerate(block)])
        if len(block) < 4:
            three = " (a 3x4 matrix? add the last row 0 0 0 1)" if len(block) == 3 else ""
            raise InputError(path, first_row, f"block {k} at line {first_row} has only {len(block)} of 4 rows{three}: "
                             "write each 4x4 matrix as 4 lines of 4 numbers (a missing or extra line?)")
        what = f"block {k} at line {first_row}"
        if np.all(np.isfinite(T)) and np.abs(T[3] - _BOTTOM).max() > 1e-9:
            last = " ".join(f"{v:.6g}" for v in T[3])
            raise InputError(path, block[3][0], f"{what} is not a rigid transform (its last row is {last}, must be "
                             "0 0 0 1): write each 4x4 matrix row by row, the last row 0 0 0 1 (is it transposed, "
                             "or a line missing?)")
        T = check_matrix(path, first_row, T, what, repairs)
        T[:3, 3] = T[:3, 3] / divisor
        poses.append(T)
        rows.append(first_row)
    if count is not None and len(poses) < count:
        raise InputError(path, count_row, f"the count line says {count} matrices but the file holds {len(poses)}: "
                         "fix the count or add the missing matrices")
    return make_table(poses, None, rows, path, "matrices-txt", repairs)


def encode_matrices_txt(poses: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """The text of ``poses`` (N, 4, 4) [m]: the count N, then one block of 4 rows per pose, blank-line separated.

    Raises:
        ValueError: stamps given (the format holds none).
    """
    if stamps is not None:
        raise ValueError("a 4x4-matrix text file cannot hold stamps")
    blocks = ["\n".join(" ".join(float_text(v) for v in r) for r in T) for T in poses]
    return (f"{len(poses)}\n" + "\n\n".join(blocks) + "\n").encode("utf-8")
