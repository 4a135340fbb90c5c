"""The pose file formats by name and by extension, and :func:`read_poses` / :func:`write_poses` that use them.

=================  ==============  ==============================  ========
format             extensions      module (in ``files.formats``)   stamps
=================  ==============  ==============================  ========
``csv-quat-xyzw``  ``.csv``        :mod:`.csv_poses`               optional
``csv-quat-wxyz``  ``.csv``        :mod:`.csv_poses`               optional
``csv-rotvec``     ``.csv``        :mod:`.csv_poses`               optional
``json-matrices``  ``.json``       :mod:`.matrices`                optional
``yaml-matrices``  ``.yaml .yml``  :mod:`.matrices`                optional
``npy``            ``.npy``        :mod:`.matrices`                never
``tum``            ``.tum .txt``   :mod:`.tum`                     required
``matrices-txt``   ``.txt .dat``   :mod:`.matrices_txt`            never
``visp``           folder / glob   :mod:`.visp`                    never
=================  ==============  ==============================  ========

Each module's docstring describes its layout. Reading chooses the reader by extension (one reader per
file type: the CSV reader tells the CSV variant from the header, the YAML reader also reads a single
ViSP file), except for ``.txt``, ``.dat`` and files without extension, whose first line tells TUM
from 4x4-matrix text (:func:`~.matrices_txt.sniff`); a folder or a glob pattern is a ViSP series. Only
regular files (and folders for ViSP) of at most :data:`~gtsam_handeye.files.reading.MAX_FILE_BYTES` are
read: a named pipe or a device is refused before it is opened. Readers raise only
:class:`~gtsam_handeye.files.errors.InputError`, whose text is ``"{path}:{row}: {what is wrong}: {what to
do}"``; what they repaired (rotations printed with few digits) is in
:attr:`~gtsam_handeye.files.table.PoseTable.warnings`. Every pose is a (4, 4) homogeneous matrix,
translations in metres (``units="mm"`` divides the file's by 1000), at most
:data:`~gtsam_handeye.files.table.MAX_TRANSLATION_M` long. Frames: see docs/frames.md.
"""

from __future__ import annotations

import stat
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Literal

import numpy as np

from gtsam_handeye.conventions import MM
from gtsam_handeye.files.atomic import atomic_write_bytes
from gtsam_handeye.files.errors import InputError, OutputError
from gtsam_handeye.files.formats import (
    csv_poses,
    matrices,
    matrices_txt,
    tum,
    visp,
)
from gtsam_handeye.files.reading import check_file, read_text
from gtsam_handeye.files.table import PathLike, PoseTable
from gtsam_handeye.validation import as_pose_stack

__all__ = ["EXTENSIONS", "FORMATS", "PoseFormat", "read_poses", "write_poses"]

Reader = Callable[[Path, float], PoseTable]
Writer = Callable[[np.ndarray, "np.ndarray | None"], bytes]

#: Extensions whose files are read by content (:func:`~.matrices_txt.sniff`): TUM or 4x4-matrix text.
SNIFFED = (".txt", ".dat", "")

@dataclass(frozen=True)
class PoseFormat:
    """One pose file format.

    Attributes:
        name: the format name (:attr:`PoseTable.format <gtsam_handeye.files.table.PoseTable.format>`).
        label: its name in messages ("CSV", "TUM", ...).
        extensions: the file extensions (lower case, with the dot); empty for ViSP (folder or pattern).
        read: ``read(path, divisor) -> PoseTable`` of the file type (file translation / divisor = metres);
            None for ViSP (read from a folder or pattern).
        write: ``write(poses (N, 4, 4) [m], stamps (N,) [s] or None) -> file bytes``; None for ViSP
            (:func:`~gtsam_handeye.files.formats.visp.write_visp` writes one file per station).
        stamps: whether a file holds stamps: "optional", "required" or "never".
    """

    name: str
    label: str
    extensions: tuple[str, ...]
    read: Reader | None
    write: Writer | None
    stamps: Literal["optional", "required", "never"]


#: Every format by name, in a stable order.
FORMATS: dict[str, PoseFormat] = {f.name: f for f in (
    PoseFormat("csv-quat-xyzw", "CSV", (".csv",), csv_poses.read_csv, partial(csv_poses.encode_csv, "csv-quat-xyzw"),
               "optional"),
    PoseFormat("csv-quat-wxyz", "CSV", (".csv",), csv_poses.read_csv, partial(csv_poses.encode_csv, "csv-quat-wxyz"),
               "optional"),
    PoseFormat("csv-rotvec", "CSV", (".csv",), csv_poses.read_csv, partial(csv_poses.encode_csv, "csv-rotvec"),
               "optional"),
    PoseFormat("json-matrices", "JSON", (".json",), matrices.read_json, matrices.encode_json, "optional"),
    PoseFormat("yaml-matrices", "YAML", (".yaml", ".yml"), matrices.read_yaml, matrices.encode_yaml, "optional"),
    PoseFormat("npy", "NumPy .npy", (".npy",), matrices.read_npy, matrices.encode_npy, "never"),
    PoseFormat("tum", "TUM", (".tum", ".txt"), tum.read_tum, tum.encode_tum, "required"),
    PoseFormat("matrices-txt", "4x4-matrix text", (".txt", ".dat"), matrices_txt.read_matrices_txt,
               matrices_txt.encode_matrices_txt, "never"),
    PoseFormat("visp", "ViSP", (), None, None, "never"),
)}

#: The format of each extension: what :func:`read_poses` reads it with, what :func:`write_poses` writes.
EXTENSIONS: dict[str, str] = {}
for _f in FORMATS.values():
    for _ext in _f.extensions:
        EXTENSIONS.setdefault(_ext, _f.name)
del _f, _ext


def _extension_groups(predicate: Callable[[PoseFormat], bool] = lambda f: True) -> list[str]:
    """``".yaml/.yml"``-style extension lists of the formats passing ``predicate``, each extension once."""
    groups: list[str] = []
    seen: set[str] = set()
    for f in FORMATS.values():
        new = [e for e in f.extensions if e not in seen]
        if new and predicate(f):
            groups.append("/".join(new))
            seen.update(new)
    return groups


def _either(groups: list[str]) -> str:
    """``"a, b or c"``."""
    return groups[0] if len(groups) == 1 else ", ".join(groups[:-1]) + " or " + groups[-1]


def _supported() -> str:
    return (", ".join(_extension_groups()) + " (.txt, .dat and no extension: TUM lines or 4x4 matrices, told by "
            "content), or a folder or glob pattern of ViSP pose files (e.g. 'data/pose_fPe_*.yaml')")


def _read_sniffed(p: Path, ext: str, divisor: float) -> PoseTable:
    """Read a ``.txt`` / ``.dat`` / extension-less file as TUM or 4x4-matrix text, by its first line."""
    try:
        text = read_text(p)
    except InputError:
        if ext:
            raise
        text = ""  # a binary file without extension: an unknown file type
    fmt = matrices_txt.sniff(text)
    if fmt == "tum" or (fmt is None and ext == ".txt"):  # .txt defaults to TUM (its messages)
        return tum.parse_tum(p, text, divisor)
    if fmt == "matrices-txt":
        return matrices_txt.parse_matrices_txt(p, text, divisor)
    if not ext:
        raise InputError(p, None, f"unknown file type '(no extension)': supported are {_supported()}")
    raise InputError(p, None, f"a {ext} file is read as TUM (8 values a line: stamp tx ty tz qx qy qz qw) or as 4x4 "
                     "matrices (an optional count line, then 4 lines of 4 numbers per pose), and its first line is "
                     "neither: fix the file, or give it the extension of its format")


def read_poses(path: PathLike, units: str = "m") -> PoseTable:
    """Read the poses of one file, ViSP folder or ViSP glob pattern.

    Args:
        path: the file (format by extension, see :data:`EXTENSIONS`), a folder holding one series of
            ViSP pose files, or a glob pattern of ViSP pose files (e.g. ``"data/pose_fPe_*.yaml"``).
        units: the translation unit of the file, ``"m"`` or ``"mm"`` (divided by 1000).

    Returns:
        The poses (N, 4, 4) in metres, their stamps [s] (or None), source rows, path, format and warnings
        (rotations repaired: show them to the user).

    Raises:
        InputError: missing or unreadable file, a named pipe, device or socket, a file larger than
            :data:`~gtsam_handeye.files.reading.MAX_FILE_BYTES`, unknown format, or bad content (the message
            names the row).
    """
    if units not in ("m", "mm"):
        raise InputError(path, None, f"units must be 'm' or 'mm', got {units!r}: pass `units='m'` or `units='mm'`")
    divisor = MM if units == "mm" else 1.0  # file translation / divisor = metres
    p = Path(path)
    try:
        st = p.stat()
    except (OSError, ValueError) as exc:  # ValueError: a NUL character in the path
        missing = isinstance(exc, (FileNotFoundError, NotADirectoryError))
        if missing and any(c in str(path) for c in "*?["):
            return visp.read_visp_pattern(str(path), divisor)
        if missing:
            raise InputError(path, None, "file does not exist: check the path (relative paths start in the current "
                             "folder)") from None
        raise InputError(path, None, f"cannot read the file ({getattr(exc, 'strerror', None) or exc}): check the "
                         "path and its permissions") from None
    if stat.S_ISDIR(st.st_mode):
        return visp.read_visp_folder(p, divisor)
    check_file(path, st.st_mode, st.st_size)  # before anything opens it: a FIFO would block, /dev/zero never end
    ext = p.suffix.lower()
    if ext in SNIFFED:
        return _read_sniffed(p, ext, divisor)
    reader = FORMATS[EXTENSIONS[ext]].read if ext in EXTENSIONS else None
    if reader is None:
        raise InputError(path, None, f"unknown file type {ext or '(no extension)'!r}: supported are {_supported()}")
    return reader(p, divisor)


def _check_stamps(path: Path, fmt: PoseFormat, stamps: np.ndarray | None) -> None:
    """Refuse stamps a format cannot hold, or their absence where it needs them."""
    if stamps is not None and fmt.stamps == "never":
        other = _either(_extension_groups(lambda f: f.write is not None and f.stamps != "never"))
        raise OutputError(path, f"the {fmt.label} format cannot hold stamps: use {other}")
    if stamps is None and fmt.stamps == "required":
        other = _either(_extension_groups(lambda f: f.write is not None and f.stamps != "required"))
        txt = "; 4x4 matrices without stamps: `fmt='matrices-txt'`" if path.suffix.lower() == ".txt" else ""
        raise OutputError(path, f"a {fmt.label} file needs a stamp per pose: pass stamps (or write {other}{txt})")


def write_poses(
    path: PathLike,
    poses: np.ndarray | Iterable,
    stamps: Sequence[float] | np.ndarray | None = None,
    fmt: str | None = None,
    *,
    force: bool = False,
) -> str:
    """Write poses in one of the readable formats, so that :func:`read_poses` reads them back exactly.

    Floats are written with round-trip precision; quaternions with qw >= 0, rotation vectors with angle
    in [0, pi]. The file is written atomically (see :func:`~gtsam_handeye.files.atomic.atomic_write_text`).

    Args:
        path: the file; its extension must fit the format.
        poses: (N, 4, 4) poses [m] (or ``gtsam.Pose3`` objects).
        stamps: (N,) stamps [s], or None. Needed for TUM; not possible for NPY and 4x4-matrix text.
        fmt: a name of :data:`FORMATS` but "visp" (use :func:`~gtsam_handeye.files.formats.visp.write_visp`);
            None: by extension (:data:`EXTENSIONS`: ``.csv`` -> "csv-quat-xyzw", ``.json``, ``.yaml``/``.yml``,
            ``.npy``, ``.tum``/``.txt`` -> "tum", ``.dat`` -> "matrices-txt"; write "matrices-txt" to a ``.txt``
            file with ``fmt="matrices-txt"``).
        force: overwrite an existing file.

    Returns:
        The format written.

    Raises:
        OutputError: unknown format or extension, extension not fitting the format, stamps the format
            cannot hold (or missing for TUM), wrong number of stamps, missing folder.
        FileExistsError: the file exists and ``force`` is false.
        ValueError: poses that are not (N, 4, 4) homogeneous with orthonormal rotations.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if fmt == "visp":
        raise OutputError(path, "ViSP writes one file per station: use write_visp(folder, poses, prefix)")
    if fmt is None:
        if ext not in EXTENSIONS:
            raise OutputError(path, f"unknown file type {ext or '(no extension)'!r}: use "
                              f"{', '.join(sorted(EXTENSIONS))} (or write_visp for ViSP)")
        fmt = EXTENSIONS[ext]
    spec = FORMATS.get(fmt)
    if spec is None or spec.write is None:
        writable = [name for name, f in FORMATS.items() if f.write is not None]
        raise OutputError(path, f"unknown format {fmt!r}: use one of {', '.join(writable)}")
    if ext not in spec.extensions:
        raise OutputError(path, f"a {fmt} file needs the extension {' or '.join(spec.extensions)} (read_poses "
                          "chooses the reader by extension, by content for .txt and .dat): rename the file")
    T = as_pose_stack(poses, "poses")
    st = None
    if stamps is not None:
        st = np.asarray(stamps, dtype=float).reshape(-1)
        if len(st) != len(T) or not np.all(np.isfinite(st)):
            raise OutputError(path, f"{len(st)} stamps for {len(T)} poses (or a non-finite stamp): give one finite "
                              "stamp per pose")
    _check_stamps(path, spec, st)
    atomic_write_bytes(path, spec.write(T, st), force)
    return fmt
