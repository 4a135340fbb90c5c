"""ViSP pose files (format ``visp``): one ``vpPoseVector::saveYAML`` file per station.

As in ViSP's hand-eye calibration tutorial, e.g. ``pose_fPe_1.yaml`` (robot) and ``pose_cPo_1.yaml``
(camera)::

    rows: 6
    cols: 1
    data:
      - [tx]
      - [ty]
      - [tz]
      - [tux]
      - [tuy]
      - [tuz]

translation [m] (or mm with ``units="mm"``) and theta-u rotation vector [rad]. A series is read from a
glob pattern such as ``"data/pose_fPe_*.yaml"`` or a folder holding a single series; the files are
taken in natural order of the number in their name, which is also the station's ``row``. PyYAML is
imported only when a file is read.
"""

from __future__ import annotations

import glob
import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gtsam_handeye.files.atomic import atomic_write_text, check_target
from gtsam_handeye.files.errors import InputError, OutputError
from gtsam_handeye.files.reading import read_yaml_document
from gtsam_handeye.files.table import PathLike, PoseTable, check_translation, clip, float_text, number, rotation_vector
from gtsam_handeye.geometry.poses import se3, so3_log
from gtsam_handeye.validation import as_pose_stack

__all__ = ["is_visp", "natural_key", "read_visp_folder", "read_visp_pattern", "visp_table", "write_visp"]

#: A ViSP pose file name: a prefix, the station number, ``.yaml`` / ``.yml``.
VISP_NAME = re.compile(r"^(.*?)(\d+)\.ya?ml$", re.IGNORECASE)
_VALUES = ("tx", "ty", "tz", "tux", "tuy", "tuz")


def natural_key(p: Path) -> list:
    """Sort key of a file name with numbers compared as numbers (``pose_2`` before ``pose_10``)."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def _station_number(p: Path) -> int | None:
    m = VISP_NAME.match(p.name)
    return int(m.group(2)) if m else None


def is_visp(data: Any) -> bool:
    """Whether a parsed YAML document looks like a ViSP pose vector (``rows``, ``cols`` and ``data``)."""
    return isinstance(data, dict) and {"rows", "cols", "data"} <= set(data)


def read_visp_pattern(pattern: str, divisor: float) -> PoseTable:
    """Read the ViSP series of the files matching a glob ``pattern`` (``divisor``: file unit / metre).

    Raises:
        InputError: no match, files that are not ViSP pose files, several series, or a bad file.
    """
    files = sorted((Path(f) for f in glob.glob(pattern) if Path(f).is_file()), key=natural_key)
    if not files:
        raise InputError(pattern, None, "no file matches this pattern: check the folder and the file names")
    return _read_series(pattern, files, divisor)


def read_visp_folder(folder: Path, divisor: float) -> PoseTable:
    """Read the one ViSP series (``<name>_<number>.yaml``) in ``folder``.

    Raises:
        InputError: no series or several series in the folder, or a bad file.
    """
    series: dict[str, list[Path]] = {}
    for f in folder.iterdir():
        m = VISP_NAME.match(f.name)
        if m and f.is_file():
            series.setdefault(m.group(1), []).append(f)
    if not series:
        raise InputError(folder, None, "the folder holds no ViSP pose files (<name>_<number>.yaml): pass a pose file, "
                         "or a folder or pattern of ViSP pose files such as 'data/pose_fPe_*.yaml'")
    if len(series) > 1:
        names = ", ".join(f"{prefix}*.yaml" for prefix in sorted(series))
        first = sorted(series)[0]
        raise InputError(folder, None, f"the folder holds several series of pose files ({names}): pass a pattern "
                         f"such as '{folder / (first + '*.yaml')}'")
    (files,) = series.values()
    return _read_series(str(folder), sorted(files, key=natural_key), divisor)


def _read_series(origin: str, files: list[Path], divisor: float) -> PoseTable:
    bad = [f.name for f in files if f.suffix.lower() not in (".yaml", ".yml")]
    if bad:
        raise InputError(origin, None, f"the pattern matches files that are not ViSP pose files (.yaml): "
                         f"{', '.join(bad[:5])}: narrow the pattern, e.g. 'data/pose_fPe_*.yaml'")
    prefixes = sorted({m.group(1) for f in files if (m := VISP_NAME.match(f.name))})
    if len(prefixes) > 1:
        raise InputError(origin, None, f"the pattern matches several series of pose files "
                         f"({', '.join(p + '*.yaml' for p in prefixes)}): narrow it to one, e.g. "
                         f"'{Path(origin).parent / (prefixes[0] + '*.yaml')}'")
    docs = []
    for f in files:
        data = read_yaml_document(f)
        if not is_visp(data):
            raise InputError(f, None, "not a ViSP pose file (expected 'rows: 6', 'cols: 1' and 'data' with 6 values "
                             "[tx, ty, tz, tux, tuy, tuz]): remove it from the folder or narrow the pattern")
        docs.append(data)
    return visp_table(origin, files, docs, divisor)


def _pose_vector(f: Path, r: int, data: dict) -> np.ndarray:
    """The 6 numbers [tx, ty, tz, tux, tuy, tuz] of one parsed ViSP file (station ``r``)."""
    expected = "a ViSP pose vector has 'rows: 6', 'cols: 1' and 6 values in 'data' [tx, ty, tz, tux, tuy, tuz]"
    values = data["data"]
    if isinstance(values, list):
        values = [v[0] if isinstance(v, list) and len(v) == 1 else v for v in values]
    if data["rows"] != 6 or data["cols"] != 1 or not isinstance(values, list) or len(values) != 6:
        n = len(values) if isinstance(values, list) else type(values).__name__
        raise InputError(f, r, f"rows: {clip(data['rows'])}, cols: {clip(data['cols'])} and {n} data values, but "
                         f"{expected}: write the file with vpPoseVector::saveYAML")
    v = np.empty(6)
    for k, (name, value) in enumerate(zip(_VALUES, values)):
        x = number(value)
        if x is None:
            raise InputError(f, r, f"value {clip(value)} of {name} is not a number: fix the file or delete the station")
        if not math.isfinite(x):
            why = f"an integer of {len(str(abs(value)))} digits, too large" if isinstance(value, int) else "not finite"
            raise InputError(f, r, f"{name} is {clip(value)} ({why}): re-measure this station or delete the file")
        v[k] = x
    return v


def visp_table(origin: str, files: Sequence[Path], docs: Sequence[Any], divisor: float) -> PoseTable:
    """The table of parsed ViSP files; rows are the station numbers of the file names (else 1, 2, ...).

    Args:
        origin: the pattern, folder or file read (the table's path).
        files: the files, in station order.
        docs: their parsed YAML documents (each passes :func:`is_visp`).
        divisor: file translation / divisor = metres.

    Raises:
        InputError: two files of one station, or a file that is not a 6-vector of finite numbers.
    """
    numbers = [_station_number(f) for f in files]
    rows = tuple(n for n in numbers if n is not None) if None not in numbers else tuple(range(1, len(files) + 1))
    seen: dict[int, Path] = {}
    for f, r in zip(files, rows):
        if r in seen:
            raise InputError(f, r, f"station {r} has two files ({seen[r].name} and {f.name}): delete one")
        seen[r] = f
    poses = []
    for f, r, data in zip(files, rows, docs):
        v = _pose_vector(f, r, data)
        check_translation(f, r, v[:3] / divisor, "the translation")
        poses.append(se3(rotation_vector(f, r, v[3:]), v[:3] / divisor))
    return PoseTable(np.array(poses), None, rows, origin, "visp")


def write_visp(
    directory: PathLike, poses: np.ndarray | Iterable, prefix: str, *, force: bool = False
) -> list[Path]:
    """Write one ViSP ``vpPoseVector::saveYAML`` file per station: ``{prefix}_1.yaml``, ``{prefix}_2.yaml``, ...

    Each file holds ``rows: 6``, ``cols: 1`` and ``data`` = [tx, ty, tz] [m] and the theta-u rotation
    vector [rad] (angle in [0, pi]), at round-trip precision. Nothing is written when any file would be
    refused.

    Args:
        directory: an existing folder.
        poses: (N, 4, 4) poses [m] (or ``gtsam.Pose3`` objects).
        prefix: the name before the station number, e.g. "pose_fPe" (robot) or "pose_cPo" (camera); a
            trailing "_" is optional.
        force: overwrite existing files of the same names.

    Returns:
        The files written, in station order.

    Raises:
        OutputError: missing folder, or the folder already holds files of this series with station numbers
            beyond N (they would be read as extra stations: delete them first).
        FileExistsError: a file exists and ``force`` is false.
        ValueError: poses that are not (N, 4, 4) homogeneous with orthonormal rotations.
    """
    directory = Path(directory)
    T = as_pose_stack(poses, "poses")
    stem = prefix.rstrip("_") + "_"
    if not directory.is_dir():
        raise OutputError(directory, f"folder {directory} does not exist: create it first")
    paths = [directory / f"{stem}{i}.yaml" for i in range(1, len(T) + 1)]
    stale = sorted((f for f in directory.iterdir()
                    if (m := VISP_NAME.match(f.name)) and m.group(1) == stem and int(m.group(2)) > len(T)),
                   key=natural_key)
    if stale:
        more = f" (and {len(stale) - 5} more)" if len(stale) > 5 else ""
        names = ", ".join(f.name for f in stale[:5])
        raise OutputError(directory, f"the folder already holds {names}{more}, which would be "
                          f"read as extra stations of the {len(T)} written: delete them or write to an empty folder")
    for p in paths:
        check_target(p, force)
    for p, Tk in zip(paths, T):
        values = [*Tk[:3, 3], *so3_log(Tk[:3, :3])]
        text = "rows: 6\ncols: 1\ndata:\n" + "".join(f"  - [{float_text(v)}]\n" for v in values)
        atomic_write_text(p, text, force)
    return paths
