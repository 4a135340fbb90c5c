"""TUM trajectory files (format ``tum``, ``.tum`` / ``.txt``), as the TUM RGB-D benchmark and evo write them.

One pose per line, ``stamp tx ty tz qx qy qz qw`` separated by spaces: stamp [s], translation [m] (or mm
with ``units="mm"``), unit quaternion (normalised; a warning when printed with few digits). Blank lines and
``#`` comment lines are skipped. A ``.txt`` file is read as TUM when its first line has 8 values
(:func:`gtsam_handeye.files.formats.matrices_txt.sniff`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gtsam_handeye.files.errors import InputError
from gtsam_handeye.files.reading import content_lines, read_text
from gtsam_handeye.files.table import PoseTable, Repairs, cell, float_text, make_table, quat_matrix
from gtsam_handeye.geometry.poses import matrix_to_quat_xyzw, se3

__all__ = ["encode_tum", "parse_tum", "read_tum"]

_NAMES = ("stamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")


def read_tum(path: Path, divisor: float) -> PoseTable:
    """Read a TUM trajectory file.

    Args:
        path: the file.
        divisor: file translation / divisor = metres (1 or 1000).

    Returns:
        The table, with stamps; rows are line numbers.

    Raises:
        InputError: an empty file or a bad line (with its number).
    """
    return parse_tum(path, read_text(path), divisor)


def parse_tum(path: Path, text: str, divisor: float) -> PoseTable:
    """The table of the TUM ``text`` read from ``path`` (as :func:`read_tum`)."""
    lines = content_lines(text)
    if not lines:
        raise InputError(path, None, "the file is empty (or only comments): write one line "
                         "'stamp tx ty tz qx qy qz qw' per pose")
    fix = "fix or delete the line"
    poses, stamps, rows = [], [], []
    repairs = Repairs()
    for row, line in lines:
        cells = line.split()
        if len(cells) != len(_NAMES):
            comma = " (commas are not separators here: use spaces)" if "," in line else ""
            raise InputError(path, row, f"the line has {len(cells)} values, a TUM line has 8 (stamp tx ty tz qx qy qz "
                             f"qw){comma}: fix or delete the line")
        v = [cell(path, row, c, n, fix) for c, n in zip(cells, _NAMES)]
        poses.append(se3(quat_matrix(path, row, np.array(v[4:8]), repairs), np.array(v[1:4]) / divisor))
        stamps.append(v[0])
        rows.append(row)
    return make_table(poses, stamps, rows, path, "tum", repairs)


def encode_tum(poses: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """The TUM text of ``poses`` (N, 4, 4) [m] at ``stamps`` (N,) [s] (required), quaternions with qw >= 0."""
    if stamps is None:
        raise ValueError("a TUM file needs a stamp per pose")
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for s, T in zip(stamps, poses):
        lines.append(" ".join(float_text(v) for v in [s, *T[:3, 3], *matrix_to_quat_xyzw(T[:3, :3])]))
    return ("\n".join(lines) + "\n").encode("utf-8")
