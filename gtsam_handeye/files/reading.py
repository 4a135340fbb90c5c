"""Reading a pose file's text safely, and parsing it: regular files only, JSON, YAML, CSV lines.

A reader never blocks or reads without bound: only a regular file of at most :data:`MAX_FILE_BYTES` is
read (a named pipe, device, socket or folder is refused before anything is read), as UTF-8 text. The
parsers turn a syntax error, a number of more digits than Python converts or nesting too deep into an
:class:`~gtsam_handeye.files.errors.InputError` with the file and the line. The numbers in the parsed
cells are checked by :mod:`gtsam_handeye.files.table`.
"""

from __future__ import annotations

import csv
import json
import os
import re
import stat
import sys
from pathlib import Path
from typing import Any

from gtsam_handeye.files.errors import InputError
from gtsam_handeye.files.table import PathLike, clip, number

__all__ = [
    "MAX_FILE_BYTES",
    "check_file",
    "content_lines",
    "csv_cells",
    "csv_header",
    "parse_json",
    "read_bytes",
    "read_text",
    "read_yaml_document",
]

#: Largest file a reader reads [bytes] (512 MiB; 100 000 stations of CSV take about 15 MB).
MAX_FILE_BYTES = 512 * 1024**2

_SPECIAL = ((stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISCHR, "a character device (such as /dev/zero)"),
            (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder"))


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
