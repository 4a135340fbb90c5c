"""Atomic output: every file of the tool is written to a temporary file beside it, then moved into place.

Readers see either the old file or the complete new one, never a partial write, and nothing is left
behind on failure. :func:`atomic_write_with` is the one implementation (the caller fills the temporary
file, e.g. matplotlib drawing a PNG); :func:`atomic_write_bytes`, :func:`atomic_write_text` and
:func:`dump_result` (a result dictionary as JSON or YAML) use it. An existing file is replaced only
with ``force``. :func:`write_all` writes several files as one: all or none (see there);
:func:`check_writable` refuses, before any work, a path that could not be written.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gtsam_handeye.files.errors import OutputError
from gtsam_handeye.files.table import PathLike

__all__ = ["RESULT_SUFFIXES", "atomic_write_bytes", "atomic_write_text", "atomic_write_with", "check_name_lengths",
           "check_target", "check_writable", "dump_result", "result_text", "to_builtin", "write_all"]

#: The extensions of a result file (:func:`dump_result`).
RESULT_SUFFIXES = (".json", ".yaml", ".yml")
#: The longest file name (bytes) when the file system does not say.
NAME_MAX = 255
#: What a temporary name adds to the file's: ``.{name}.{8 hex}.tmp``.
_TEMP_EXTRA = len("..01234567.tmp")

# The tests of the writers match this text; a front end may rewrite "--force" into its own option.
_EXISTS = "{path} exists; pass `force=True` to overwrite"


def check_target(path: PathLike, force: bool) -> None:
    """Refuse an output path before anything is written.

    Raises:
        OutputError: a file or folder name too long for the file system, the folder does not exist (or is
            not a folder, or cannot be looked into), or ``path`` is a folder.
        FileExistsError: ``path`` exists and ``force`` is false.
    """
    path = Path(path)
    parent = path.parent
    check_name_lengths(path)
    try:
        if not parent.exists():
            raise OutputError(path, f"folder {parent} does not exist: create it first")
        if not parent.is_dir():
            raise OutputError(path, f"{parent} is not a folder: choose an output path inside a folder")
        if path.is_dir():
            raise OutputError(path, "this is a folder: give a file name")
        exists = path.exists()
    except OSError as exc:
        raise OutputError(path, f"cannot look into the folder {parent} ({exc.strerror or exc}): check its "
                          "permissions, or choose another folder") from None
    if exists and not force:
        raise FileExistsError(_EXISTS.format(path=path))


def _name_max(folder: Path) -> int:
    """The longest file name [bytes] in ``folder`` (or the first existing folder above it)."""
    for d in (folder, *folder.parents):
        try:
            if d.is_dir():
                return int(os.pathconf(d, "PC_NAME_MAX"))
        except (OSError, ValueError):
            break
    return NAME_MAX


def check_name_lengths(path: PathLike) -> None:
    """Refuse a path with a file or folder name longer than the file system takes (before touching it).

    Raises:
        OutputError: the first name too long, with its length and the limit.
    """
    path = Path(path)
    limit = _name_max(Path(os.path.dirname(os.path.abspath(path))))
    for part in path.parts:
        n = len(os.fsencode(part))
        if n > limit:
            what = "file name" if part == path.name else f"folder name {part[:20]}..."
            raise OutputError(path, f"the {what} is {n} bytes long, over the file system's limit of {limit}: "
                              "choose a shorter name")


def check_writable(path: PathLike, force: bool) -> Path:
    """Refuse an output before any work: :func:`check_target`, plus an existing file that is not a regular
    file and a folder in which no file can be created (read-only, no permission; tried with a temporary file).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        OutputError: as :func:`check_target`, or not a regular file, or the folder is not writable.
        FileExistsError: ``path`` exists and ``force`` is false.
    """
    path = Path(path)
    check_target(path, force)
    if path.exists() and not path.is_file():
        raise OutputError(path, "this is not a regular file (a device, a pipe): choose another name")
    try:
        os.unlink(_reserve_temp(path))
    except OSError as exc:
        raise OutputError(path, f"cannot create a file in the folder {path.parent} ({exc.strerror or exc}): "
                          "choose a folder you can write to") from None
    return path


def _sibling(path: Path, kind: str) -> Path:
    """A new name ``.{name}.{random}.{kind}`` beside ``path``, the name cut to stay within the limit."""
    stem = path.name
    room = _name_max(path.parent) - _TEMP_EXTRA
    while len(os.fsencode(stem)) > room:
        stem = stem[:-1]
    return path.with_name(f".{stem}.{secrets.token_hex(4)}.{kind}")


def _reserve_temp(path: Path) -> Path:
    """Create an empty, new temporary file ``.{name}.{random}.tmp`` beside ``path`` (the umask applies)."""
    for _ in range(100):
        tmp = _sibling(path, "tmp")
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
    atomic_write_text(path, result_text(path, payload), force)


#: Top-level lists longer than this are written one entry per line (e.g. 10,000 residuals).
LONG_LIST = 100


def json_text(data: dict) -> str:
    """``json.dumps(data, indent=2)``, but with each entry of a long top-level list on one line.

    The same JSON value, readable at 10,000 stations, and written by the C encoder (``indent`` makes
    Python's encoder take 0.4 s there).
    """
    long = {k: v for k, v in data.items() if isinstance(v, list) and len(v) > LONG_LIST}
    marks = {k: f"@@gtsam_handeye:{k}@@" for k in long}
    text = json.dumps({k: marks.get(k, v) for k, v in data.items()}, indent=2)
    for k, entries in long.items():
        rows = ",\n    ".join(json.dumps(e) for e in entries)
        text = text.replace(json.dumps(marks[k]), "[\n    " + rows + "\n  ]", 1)
    return text + "\n"


def result_text(path: PathLike, payload: dict) -> str:
    """The text :func:`dump_result` writes: JSON (indent 2) or YAML, chosen by the extension of ``path``.

    Raises:
        OutputError: an extension not in :data:`RESULT_SUFFIXES`.
    """
    path = Path(path)
    ext = path.suffix.lower()
    data = to_builtin(payload)
    if ext == ".json":
        return json_text(data)
    if ext in (".yaml", ".yml"):
        import yaml

        return str(yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
    raise OutputError(path, f"unknown result file type {ext or '(no extension)'!r}: use .json, .yaml or .yml")


def write_all(items: Sequence[tuple[PathLike, Callable[[Path], object]]], force: bool) -> list[Path]:
    """Write several files as one: every one, or none of them.

    Each ``write`` fills its own temporary file beside its path (as :func:`atomic_write_with`); only when
    all are written are they moved into place. When a move fails, the files moved before it in this call
    are undone: a new file is removed, a file it replaced (``force``) gets its old content back (kept as a
    hard link while moving, where the file system has them). Nothing existing is replaced without ``force``.

    Args:
        items: ``(path, write)`` pairs; the paths must differ.
        force: overwrite existing files.

    Returns:
        The paths written.

    Raises:
        OutputError: two items name the same file, or :func:`check_target` refuses a path.
        FileExistsError: a file exists and ``force`` is false.
        OSError: writing or moving failed (nothing of this call is left behind).
        Exception: whatever a ``write`` raises (nothing is left behind).
    """
    paths = [Path(p) for p, _ in items]
    seen: dict[str, Path] = {}
    for p in paths:
        key = os.path.realpath(p)
        if key in seen:
            raise OutputError(p, f"given twice (also as {seen[key]}): give each output its own file name")
        seen[key] = p
        check_target(p, force)
    temps: list[Path] = []
    try:
        for p, (_, write) in zip(paths, items):
            temps.append(_reserve_temp(p))
            write(temps[-1])
            with open(temps[-1], "ab") as f:
                os.fsync(f.fileno())
        _move_all(paths, temps)
    finally:
        for tmp in temps:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
    return paths


def _move_all(paths: Sequence[Path], temps: Sequence[Path]) -> None:
    """Move each temporary file onto its path; on failure undo the moves done (see :func:`write_all`)."""
    done: list[tuple[Path, Path | None]] = []  # (path, hard link to its old content, or None for a new file)
    try:
        for p, tmp in zip(paths, temps):
            backup = _keep_old(p)
            try:
                os.replace(tmp, p)
            except BaseException:
                if backup is not None:
                    os.unlink(backup)
                raise
            done.append((p, backup))
    except BaseException:
        for p, backup in reversed(done):
            with contextlib.suppress(OSError):
                if backup is None:
                    os.unlink(p)
                else:
                    os.replace(backup, p)
        raise
    for _, backup in done:
        if backup is not None:
            with contextlib.suppress(OSError):
                os.unlink(backup)


def _keep_old(path: Path) -> Path | None:
    """A hard link ``.{name}.{random}.old`` to the existing file ``path`` (None: no file, or no hard links)."""
    if not path.is_file():
        return None
    for _ in range(100):
        link = _sibling(path, "old")
        try:
            os.link(path, link)
            return link
        except FileExistsError:
            continue
        except OSError:
            return None
    return None  # pragma: no cover
