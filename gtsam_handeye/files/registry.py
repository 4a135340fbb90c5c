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
``visp``           folder / glob   :mod:`.visp`                    never
=================  ==============  ==============================  ========

Each module's docstring describes its layout. Reading chooses the reader by extension (one reader per
file type: the CSV reader tells the CSV variant from the header, the YAML reader also reads a single
ViSP file); a folder or a glob pattern is a ViSP series. Readers raise only
:class:`~gtsam_handeye.files.errors.InputError`, whose text is ``"{path}:{row}: {what is wrong}: {what to
do}"``. Every pose is a (4, 4) homogeneous matrix, translations in metres (``units="mm"`` divides the
file's by 1000). Frames: see docs/frames.md.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Literal

import numpy as np

from ..conventions import MM
from ..validation import as_pose_stack
from .atomic import atomic_write_bytes
from .errors import InputError, OutputError
from .formats import csv_poses, matrices, tum, visp
from .table import PathLike, PoseTable

__all__ = ["EXTENSIONS", "FORMATS", "PoseFormat", "read_poses", "write_poses"]

Reader = Callable[[Path, float], PoseTable]
Writer = Callable[[np.ndarray, "np.ndarray | None"], bytes]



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
    PoseFormat("visp", "ViSP", (), None, None, "never"),
)}

#: The format of each extension: what :func:`read_poses` reads it with, what :func:`write_poses` writes.
EXTENSIONS: dict[str, str] = {}
for _f in FORMATS.values():
    for _ext in _f.extensions:
        EXTENSIONS.setdefault(_ext, _f.name)
del _f, _ext


def _extension_groups(predicate: Callable[[PoseFormat], bool] = lambda f: True) -> list[str]:
    """``".yaml/.yml"``-style extension lists of the formats passing ``predicate``, each file type once."""
    groups: list[str] = []
    for f in FORMATS.values():
        text = "/".join(f.extensions)
        if f.extensions and predicate(f) and text not in groups:
            groups.append(text)
    return groups


def _either(groups: list[str]) -> str:
    """``"a, b or c"``."""
    return groups[0] if len(groups) == 1 else ", ".join(groups[:-1]) + " or " + groups[-1]


def _supported() -> str:
    return (", ".join(_extension_groups()) + ", or a folder or glob pattern of ViSP pose files "
            "(e.g. 'data/pose_fPe_*.yaml')")


def read_poses(path: PathLike, units: str = "m") -> PoseTable:
    """Read the poses of one file, ViSP folder or ViSP glob pattern.

    Args:
        path: the file (format by extension, see :data:`EXTENSIONS`), a folder holding one series of
            ViSP pose files, or a glob pattern of ViSP pose files (e.g. ``"data/pose_fPe_*.yaml"``).
        units: the translation unit of the file, ``"m"`` or ``"mm"`` (divided by 1000).

    Returns:
        The poses (N, 4, 4) in metres, their stamps [s] (or None), source rows, path and format.

    Raises:
        InputError: missing or unreadable file, unknown format, or bad content (the message names the row).
    """
    if units not in ("m", "mm"):
        raise InputError(path, None, f"units must be 'm' or 'mm', got {units!r}: pass `units='m'` or `units='mm'`")
    divisor = MM if units == "mm" else 1.0  # file translation / divisor = metres
    p = Path(path)
    if not p.exists() and any(c in str(path) for c in "*?["):
        return visp.read_visp_pattern(str(path), divisor)
    if p.is_dir():
        return visp.read_visp_folder(p, divisor)
    if not p.exists():
        raise InputError(path, None, "file does not exist: check the path (relative paths start in the current folder)")
    ext = p.suffix.lower()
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
        raise OutputError(path, f"a {fmt.label} file needs a stamp per pose: pass stamps (or write {other})")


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
        stamps: (N,) stamps [s], or None. Needed for TUM; not possible for NPY.
        fmt: a name of :data:`FORMATS` but "visp" (use :func:`~gtsam_handeye.files.formats.visp.write_visp`);
            None: by extension (:data:`EXTENSIONS`: ``.csv`` -> "csv-quat-xyzw", ``.json``, ``.yaml``/``.yml``,
            ``.npy``, ``.tum``/``.txt``).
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
                          "chooses the reader by extension): rename the file")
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
