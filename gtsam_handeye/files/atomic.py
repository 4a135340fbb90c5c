"""Atomic output: every file of the tool is written to a temporary file beside it, then moved into place.

Readers see either the old file or the complete new one, never a partial write, and nothing is left
behind on failure. :func:`atomic_write_with` is the one implementation (the caller fills the temporary
file, e.g. matplotlib drawing a PNG); :func:`atomic_write_bytes`, :func:`atomic_write_text` and
:func:`dump_result` (a result dictionary as JSON or YAML) use it. An existing file is replaced only
with ``force``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .errors import OutputError
from .table import PathLike

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_with", "check_target", "dump_result", "to_builtin"]

# The tests of the writers match this text; a front end may rewrite "--force" into its own option.
_EXISTS = "{path} exists; pass `force=True` to overwrite"


def check_target(path: PathLike, force: bool) -> None:
    """Refuse an output path before anything is written.

    Raises:
        OutputError: the folder does not exist (or is not a folder), or ``path`` is a folder.
        FileExistsError: ``path`` exists and ``force`` is false.
    """
    path = Path(path)
    parent = path.parent
    if not parent.exists():
        raise OutputError(path, f"folder {parent} does not exist: create it first")
    if not parent.is_dir():
        raise OutputError(path, f"{parent} is not a folder: choose an output path inside a folder")
    if path.is_dir():
        raise OutputError(path, "this is a folder: give a file name")
    if path.exists() and not force:
        raise FileExistsError(_EXISTS.format(path=path))


def _reserve_temp(path: Path) -> Path:
    """Create an empty, new temporary file ``.{name}.{random}.tmp`` beside ``path`` (the umask applies)."""
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:
            continue
    raise OSError(errno.EEXIST, "cannot create a temporary file", str(path.parent))  # pragma: no cover


def atomic_write_with(path: PathLike, write: Callable[[Path], object], force: bool) -> None:
    """Let ``write`` fill a temporary file beside ``path``, flush it to disk and move it onto ``path``.

    Args:
        path: the file to write.
        write: called once with the temporary file's path (an existing empty file); writes the content
            (its return value is ignored).
        force: overwrite an existing file.

    Raises:
        FileExistsError: the file exists and ``force`` is false.
        OutputError: the folder does not exist, or the path is a folder.
        Exception: whatever ``write`` raises (the temporary file is removed, ``path`` is untouched).
    """
    path = Path(path)
    check_target(path, force)
    tmp = _reserve_temp(path)
    try:
        write(tmp)
        with open(tmp, "ab") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: PathLike, data: bytes, force: bool) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write_with`)."""
    atomic_write_with(path, lambda tmp: tmp.write_bytes(data), force)


def atomic_write_text(path: PathLike, text: str, force: bool) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically: a temporary file in the same folder, then ``os.replace``.

    Args:
        path: the file to write.
        text: its content.
        force: overwrite an existing file.

    Raises:
        FileExistsError: the file exists and ``force`` is false.
        OutputError: the folder does not exist, or the path is a folder.
    """
    atomic_write_bytes(path, text.encode("utf-8"), force)


def to_builtin(obj: Any) -> Any:
    """JSON/YAML-safe copy of ``obj``: numpy arrays and scalars, tuples and paths to plain Python."""
    if isinstance(obj, dict):
        return {str(k): to_builtin(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_builtin(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_builtin(obj.tolist())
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
    data = to_builtin(payload)
    if ext == ".json":
        text = json.dumps(data, indent=2) + "\n"
    elif ext in (".yaml", ".yml"):
        import yaml

        text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    else:
        raise OutputError(path, f"unknown result file type {ext or '(no extension)'!r}: use .json, .yaml or .yml")
    atomic_write_text(path, text, force)
