"""The errors of the file tool: one base class, one subclass per kind of problem.

Every message says what is wrong and then what to do. Where it names an option it names the Python
keyword argument in backticks (e.g. `force=True`); a command-line front end may rewrite these into
its own flags.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["FileToolError", "InputError", "OutputError", "ToolError"]


class FileToolError(ValueError):
    """Base class of every user-facing error of :mod:`gtsam_handeye.files` (a ``ValueError``)."""


class InputError(FileToolError):
    """Bad input file: what is wrong and what to do, with the file and the line or record.

    ``str(err)`` is ``"{path}:{row}: {message}"`` (``"{path}: {message}"`` without a row).

    Attributes:
        path: the file (or folder, pattern) concerned.
        row: 1-based line number (CSV, TUM, syntax errors) or record number (pose index in JSON, YAML and
            NPY files, station number of ViSP files); None when the problem is not in one row.
        message: what is wrong and what to do.
    """

    def __init__(self, path: str | Path, row: int | None, message: str) -> None:
        super().__init__(str(path), row, message)
        self.path = str(path)
        self.row = row
        self.message = message

    def __str__(self) -> str:
        if self.row is None:
            return f"{self.path}: {self.message}"
        return f"{self.path}:{self.row}: {self.message}"


class OutputError(FileToolError):
    """An output file cannot be written (missing folder, unsupported extension, data the format cannot hold).

    ``str(err)`` is ``"{path}: {message}"``.

    Attributes:
        path: the file or folder concerned.
        message: what is wrong and what to do.
    """

    def __init__(self, path: str | Path, message: str) -> None:
        super().__init__(str(path), message)
        self.path = str(path)
        self.message = message

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


class ToolError(FileToolError):
    """A calibrate / verify session cannot go on: one line naming the file, the row and what to do."""
