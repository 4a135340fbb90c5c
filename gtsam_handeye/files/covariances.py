"""Camera covariance files: the formats by name and extension, reading, writing, and matching them to stations.

=====================  ==============  ========
format                 extensions      stamps
=====================  ==============  ========
``csv-std``            ``.csv``        optional
``csv-upper``          ``.csv``        optional
``json-covariances``   ``.json``       optional
``yaml-covariances``   ``.yaml .yml``  optional
``npy-covariances``    ``.npy``        never
=====================  ==============  ========

The layouts are in :mod:`gtsam_handeye.files.formats.covariances`. A file gives one (6, 6) covariance per
pose of the camera file, for a left perturbation of that pose in the axes of its first frame, tangent
``[rotation (rad); translation (m)]``: for ``cam_T_target``, ``cam_T_target_meas = Exp(e) @ cam_T_target``
with ``e ~ N(0, C)`` in the camera axes, what :func:`gtsam_handeye.calibrate` takes as
``camera_covariances``. With ``units="mm"`` the file's translation is in mm, as for the poses: the
translation rows and columns are scaled by 1e-3 (the translation block by 1e-6).

Matching (:func:`covariances_per_pose`): with stamps in the covariance file, each covariance belongs to
the camera pose of the same stamp (within :data:`STAMP_TOL_S`), in any order; without, to the camera
pose of the same index, and the counts must agree. The stations the robot/camera pairing keeps then take
the covariances of their camera rows (:func:`station_covariances`).

Inverted camera files (``camera_inverse``): the file holds ``P = target_T_cam`` and its covariance is that
of ``P_meas = Exp(f) @ P``, ``f ~ N(0, C_file)`` in the target axes. Then ``cam_T_target_meas = inv(P_meas)
= inv(P) @ Exp(-f) = Exp(-Ad(inv(P)) f) @ inv(P)`` (exact, as ``T Exp(x) inv(T) = Exp(Ad(T) x)``), so
``e = -Ad(inv(P)) f`` and ``C = Ad(inv(P)) C_file Ad(inv(P))^T`` (:func:`invert_covariances`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gtsam_handeye.conventions import MM
from gtsam_handeye.files.atomic import atomic_write_bytes
from gtsam_handeye.files.errors import InputError, OutputError
from gtsam_handeye.files.formats import covariances as fc
from gtsam_handeye.files.formats.covariances import CovarianceTable
from gtsam_handeye.files.table import PathLike, PoseTable
from gtsam_handeye.geometry.poses import adjoint, se3_inv

__all__ = [
    "COVARIANCE_EXTENSIONS",
    "COVARIANCE_FORMATS",
    "STAMP_TOL_S",
    "CovarianceFormat",
    "CovarianceTable",
    "covariances_per_pose",
    "invert_covariances",
    "read_covariances",
    "station_covariances",
    "write_covariances",
]

#: Largest |stamp difference| of a covariance and its camera pose [s] (both come from the same image).
STAMP_TOL_S = 1e-6


@dataclass(frozen=True)
class CovarianceFormat:
    """One camera covariance file format.

    Attributes:
        name: the format name (:attr:`CovarianceTable.format`).
        label: its name in messages.
        extensions: the file extensions (lower case, with the dot).
        read: ``read(path, divisor) -> CovarianceTable`` of the file type (file translation / divisor = metres).
        write: ``write(covariances (N, 6, 6) [rad^2, m^2], stamps (N,) [s] or None) -> file bytes``.
        stamps: whether a file can hold stamps: "optional" or "never".
    """

    name: str
    label: str
    extensions: tuple[str, ...]
    read: Callable[[Path, float], CovarianceTable]
    write: Callable[[np.ndarray, np.ndarray | None], bytes]
    stamps: str


#: Every covariance format by name; the first of each extension is the one written by default.
COVARIANCE_FORMATS: dict[str, CovarianceFormat] = {f.name: f for f in (
    CovarianceFormat("csv-upper", "CSV", (".csv",), fc.read_csv, fc.encode_csv_upper, "optional"),
    CovarianceFormat("csv-std", "CSV", (".csv",), fc.read_csv, fc.encode_csv_std, "optional"),
    CovarianceFormat("json-covariances", "JSON", (".json",), fc.read_json, fc.encode_json, "optional"),
    CovarianceFormat("yaml-covariances", "YAML", (".yaml", ".yml"), fc.read_yaml, fc.encode_yaml, "optional"),
    CovarianceFormat("npy-covariances", "NumPy .npy", (".npy",), fc.read_npy, fc.encode_npy, "never"),
)}

#: The format of each extension (reading: the CSV reader tells csv-std from csv-upper by the header).
COVARIANCE_EXTENSIONS: dict[str, str] = {}
for _f in COVARIANCE_FORMATS.values():
    for _ext in _f.extensions:
        COVARIANCE_EXTENSIONS.setdefault(_ext, _f.name)
del _f, _ext


def read_covariances(path: PathLike, units: str = "m") -> CovarianceTable:
    """Read a camera covariance file (format by extension, see :data:`COVARIANCE_EXTENSIONS`).

    Args:
        path: the file.
        units: the translation unit of the file, "m" or "mm" (translation rows and columns x 1e-3).

    Returns:
        The covariances (N, 6, 6) [rad^2, m^2], rotation first, with stamps [s] (or None) and source rows.

    Raises:
        InputError: missing or unreadable file, unknown extension, or bad content (the message names the row).
    """
    if units not in ("m", "mm"):
        raise InputError(path, None, f"units must be 'm' or 'mm', got {units!r}: pass `units='m'` or `units='mm'`")
    p = Path(path)
    if not p.is_file():
        what = "is a folder" if p.is_dir() else "does not exist"
        raise InputError(path, None, f"the camera covariance file {what}: check the path (relative paths start in "
                         "the current folder)")
    ext = p.suffix.lower()
    if ext not in COVARIANCE_EXTENSIONS:
        supported = ", ".join(sorted(COVARIANCE_EXTENSIONS))
        raise InputError(path, None, f"unknown covariance file type {ext or '(no extension)'!r}: supported are "
                         f"{supported}")
    return COVARIANCE_FORMATS[COVARIANCE_EXTENSIONS[ext]].read(p, MM if units == "mm" else 1.0)


def write_covariances(
    path: PathLike,
    covariances: np.ndarray,
    stamps: Sequence[float] | np.ndarray | None = None,
    fmt: str | None = None,
    *,
    force: bool = False,
) -> str:
    """Write camera covariances so that :func:`read_covariances` reads them back (atomically).

    Args:
        path: the file; its extension must fit the format.
        covariances: (N, 6, 6) symmetric positive definite covariances [rad^2, m^2], rotation first.
        stamps: (N,) stamps [s] or None (not possible for ``.npy``).
        fmt: a name of :data:`COVARIANCE_FORMATS`; None: by extension (``.csv`` -> "csv-upper").
            "csv-std" needs diagonal covariances.
        force: overwrite an existing file.

    Returns:
        The format written.

    Raises:
        OutputError: unknown format or extension, extension not fitting the format, stamps the format
            cannot hold, wrong number of stamps, non-diagonal covariances for "csv-std", bad covariances.
        FileExistsError: the file exists and ``force`` is false.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if fmt is None:
        if ext not in COVARIANCE_EXTENSIONS:
            raise OutputError(path, f"unknown file type {ext or '(no extension)'!r}: use "
                              f"{', '.join(sorted(COVARIANCE_EXTENSIONS))}")
        fmt = COVARIANCE_EXTENSIONS[ext]
    spec = COVARIANCE_FORMATS.get(fmt)
    if spec is None:
        raise OutputError(path, f"unknown format {fmt!r}: use one of {', '.join(COVARIANCE_FORMATS)}")
    if ext not in spec.extensions:
        raise OutputError(path, f"a {fmt} file needs the extension {' or '.join(spec.extensions)}: rename the file")
    C = np.asarray(covariances, dtype=float)
    if C.ndim != 3 or C.shape[1:] != (6, 6) or len(C) == 0:
        raise OutputError(path, f"covariances must have shape (N, 6, 6), got {C.shape}")
    try:
        for k, Ck in enumerate(C, 1):
            fc.check_covariance(path, k, Ck, f"covariance {k}")
    except InputError as exc:
        raise OutputError(path, exc.message) from None
    st = None
    if stamps is not None:
        if spec.stamps == "never":
            raise OutputError(path, f"the {spec.label} format cannot hold stamps: use .csv, .json or .yaml")
        st = np.asarray(stamps, dtype=float).reshape(-1)
        if len(st) != len(C) or not np.all(np.isfinite(st)):
            raise OutputError(path, f"{len(st)} stamps for {len(C)} covariances (or a non-finite stamp): give one "
                              "finite stamp per covariance")
    try:
        data = spec.write(C, st)
    except ValueError as exc:
        raise OutputError(path, str(exc)) from None
    atomic_write_bytes(path, data, force)
    return fmt


def covariances_per_pose(table: CovarianceTable, camera: PoseTable) -> np.ndarray:
    """The covariance of each pose of the camera file, in its order: (len(camera), 6, 6) [rad^2, m^2].

    Args:
        table: the covariance file.
        camera: the camera file it belongs to (as read, before any inversion).

    Returns:
        ``out[k]`` is the covariance of ``camera.poses[k]``: by stamp when the covariance file has stamps
        (within :data:`STAMP_TOL_S`), else by index.

    Raises:
        InputError: different counts (by index); by stamp: a camera file without stamps, a covariance
            stamp matching no camera pose or one already matched, a camera pose without a covariance.
    """
    n = len(camera)
    if table.stamps is None:
        if len(table) != n:
            raise InputError(table.path, None, f"{len(table)} covariances for the {n} poses of the camera file "
                             f"{camera.path}: give one covariance per camera pose, in the camera file's order (or "
                             "add a stamp column to both files)")
        return np.array(table.covariances)
    if camera.stamps is None:
        raise InputError(table.path, None, f"the covariances have stamps but the camera file {camera.path} has none: "
                         "drop the stamp column (covariances in camera-file order) or give the camera poses stamps")
    cs = np.asarray(camera.stamps, dtype=float)
    owner: dict[int, int] = {}  # camera index -> covariance index
    for j, s in enumerate(table.stamps):
        dt = np.abs(cs - s)
        k = int(np.argmin(dt))
        if dt[k] > STAMP_TOL_S:
            raise InputError(table.path, table.rows[j], f"stamp {s:.10g} s matches no pose of the camera file "
                             f"{camera.path} (nearest {cs[k]:.10g} s, within {STAMP_TOL_S:g} s): use the camera "
                             "poses' stamps, or delete the row")
        if k in owner:
            raise InputError(table.path, table.rows[j], f"stamp {s:.10g} s is also the stamp of row "
                             f"{table.rows[owner[k]]}: give one covariance per camera pose (delete one of the rows)")
        owner[k] = j
    missing = [k for k in range(n) if k not in owner]
    if missing:
        k = missing[0]
        raise InputError(table.path, None, f"no covariance for {len(missing)} camera pose(s), the first at stamp "
                         f"{cs[k]:.10g} s ({camera.path}:{camera.rows[k]}): give one covariance per camera pose")
    return np.array([table.covariances[owner[k]] for k in range(n)])


def invert_covariances(poses: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """Covariances of the inverse poses: ``Ad(inv(P)) C Ad(inv(P))^T`` for left perturbations.

    Args:
        poses: (N, 4, 4) poses ``P`` as in the file (e.g. ``target_T_cam``) [m].
        covariances: (N, 6, 6) covariances of ``Exp(f) @ P`` (``f`` in the axes of P's first frame) [rad^2, m^2].

    Returns:
        (N, 6, 6) covariances of ``e`` in ``inv(P_meas) = Exp(e) @ inv(P)`` (``e`` in the axes of inv(P)'s
        first frame, e.g. the camera's), exactly symmetric. See the module docstring for the derivation.
    """
    A = adjoint(se3_inv(np.asarray(poses, dtype=float)))
    out = A @ np.asarray(covariances, dtype=float) @ np.swapaxes(A, -1, -2)
    return 0.5 * (out + np.swapaxes(out, -1, -2))


def station_covariances(per_pose: np.ndarray, camera: PoseTable, camera_rows: Sequence[int],
                        camera_inverse: bool = False) -> np.ndarray:
    """The camera covariance of each paired station, in the library's convention (``cam_T_target``).

    Args:
        per_pose: (len(camera), 6, 6) covariances of the camera file's poses (:func:`covariances_per_pose`).
        camera: the camera file as read.
        camera_rows: the source row of each paired station's camera pose (the pairing report's ``camera_rows``).
        camera_inverse: the file holds ``target_T_cam``: transform with :func:`invert_covariances`.

    Returns:
        (M, 6, 6) covariances [rad^2, m^2], camera axes, rotation first, one per station.
    """
    index = {row: k for k, row in enumerate(camera.rows)}
    picked = np.array([index[r] for r in camera_rows], dtype=int)
    cov = np.array(per_pose[picked])
    if camera_inverse:
        cov = invert_covariances(np.asarray(camera.poses)[picked], cov)
    return cov
