"""Pose files holding 4x4 homogeneous matrices: JSON, YAML and NumPy.

JSON, ``.json`` (``json-matrices``)
    A list of 4x4 matrices (each a list of 4 rows of 4 numbers), or an object
    ``{"poses": [...], "stamps": [...]}`` with optional ``stamps`` [s], one per pose.

YAML, ``.yaml`` / ``.yml`` (``yaml-matrices``)
    The same structure as JSON. A YAML file holding a ViSP pose vector is read as ViSP
    (:mod:`gtsam_handeye.files.formats.visp`). PyYAML is imported only when a YAML file is read.

NumPy, ``.npy`` (``npy``)
    One float array of shape (N, 4, 4) (``numpy.save``; no pickled objects, no stamps).

Translations in metres (or mm with ``units="mm"``); every matrix is checked
(:func:`~gtsam_handeye.files.table.check_matrix`: rotation blocks off orthonormal by rounding are replaced
by the nearest rotation, with a warning). Rows of the table are 1-based pose indices. The text format of
4x4 matrices (``matrices-txt``) is :mod:`gtsam_handeye.files.formats.matrices_txt`.
"""

from __future__ import annotations

import math
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np

from gtsam_handeye.files.errors import InputError
from gtsam_handeye.files.formats.visp import is_visp, visp_table
from gtsam_handeye.files.reading import parse_json, read_bytes, read_text, read_yaml_document
from gtsam_handeye.files.table import PoseTable, Repairs, check_matrix, clip, float_list, make_table, number

__all__ = ["encode_json", "encode_npy", "encode_yaml", "load_npy", "npy_matrices", "read_json", "read_npy", "read_yaml",
           "yaml_matrices"]

_SHAPE_HELP = 'a list of 4x4 matrices or an object {"poses": [...], "stamps": [...]}'


# ---------------------------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------------------------


def _value(path: Path, k: int, value: Any, what: str) -> float | None:
    """``number(value)``; an integer too large for a float is refused here, naming ``what`` of pose ``k``."""
    x = number(value)
    if x is not None and not math.isfinite(x) and isinstance(value, int):
        raise InputError(path, k, f"{what} is an integer of {len(str(abs(value)))} digits, too large for a float "
                         "(and for a pose): fix the number or delete the pose")
    return x


def _matrix_from_document(path: Path, k: int, m: Any, repairs: Repairs) -> np.ndarray:
    """Pose ``k`` (1-based) of a JSON / YAML document as a checked (4, 4) array."""
    what = f"pose {k}"
    if not isinstance(m, (list, tuple)) or not all(isinstance(r, (list, tuple)) for r in m):
        flat = " (a flat list? nest it as 4 rows of 4 numbers)" if isinstance(m, (list, tuple)) and len(m) == 16 else ""
        raise InputError(path, k, f"{what} is not a 4x4 matrix (a list of 4 rows of 4 numbers){flat}: fix or delete "
                         "the pose")
    if len(m) != 4 or any(len(r) != 4 for r in m):
        if not m:
            shape = "an empty"
        elif len({len(r) for r in m}) == 1:
            shape = f"a {len(m)}x{len(m[0])}"
        else:
            shape = f"a {len(m)}-row (row lengths {'/'.join(str(len(r)) for r in m)})"
        hint = "add the bottom row [0, 0, 0, 1]" if len(m) == 3 and all(len(r) == 4 for r in m) else \
            "write a 4x4 homogeneous matrix (4 rows of 4 numbers)"
        raise InputError(path, k, f"{what} is {shape} matrix, expected 4x4: {hint}")
    T = np.empty((4, 4))
    for i, r in enumerate(m):
        for j, value in enumerate(r):
            x = _value(path, k, value, f"entry (row {i + 1}, column {j + 1}) of {what}")
            if x is None:
                raise InputError(path, k, f"entry {clip(value)} (row {i + 1}, column {j + 1}) of {what} is not a "
                                 "number: fix or delete the pose")
            T[i, j] = x
    return check_matrix(path, k, T, what, repairs)


def _stamps_from_document(path: Path, stamps_raw: Any, n: int) -> np.ndarray:
    """The (n,) finite stamps [s] of a document's ``stamps`` list."""
    if not isinstance(stamps_raw, list) or len(stamps_raw) != n:
        count = len(stamps_raw) if isinstance(stamps_raw, list) else type(stamps_raw).__name__
        raise InputError(path, None, f"'stamps' has {count} entries for {n} poses: give one stamp [s] per "
                         "pose, or leave 'stamps' out")
    stamps = np.empty(n)
    for k, value in enumerate(stamps_raw, 1):
        x = _value(path, k, value, f"the stamp of pose {k}")
        if x is None or not math.isfinite(x):
            raise InputError(path, k, f"stamp {clip(value)} of pose {k} is not a finite number: fix the stamp or "
                             "delete the pose")
        stamps[k - 1] = x
    return stamps


def _from_document(path: Path, data: Any, fmt: str, divisor: float) -> PoseTable:
    """The table of a parsed JSON / YAML document (a list of matrices or ``{"poses", "stamps"}``)."""
    kind = "JSON" if fmt.startswith("json") else "YAML"
    if data is None or (isinstance(data, (str, list, dict)) and len(data) == 0):
        raise InputError(path, None, f"the file is empty: write {_SHAPE_HELP}")
    stamps_raw = None
    if isinstance(data, dict):
        if "poses" not in data:
            keys = clip(", ".join(repr(str(k)) for k in data))[1:-1]
            raise InputError(path, None, f"the {kind} object has keys {keys} but no 'poses': write {_SHAPE_HELP}")
        poses_raw, stamps_raw = data["poses"], data.get("stamps")
    elif isinstance(data, list):
        poses_raw = data
    else:
        raise InputError(path, None, f"the file holds a {type(data).__name__}, not poses: write {_SHAPE_HELP}")
    if not isinstance(poses_raw, list):
        raise InputError(path, None, f"'poses' is a {type(poses_raw).__name__}, expected a list of 4x4 matrices: "
                         f"write {_SHAPE_HELP}")
    if not poses_raw:
        raise InputError(path, None, "'poses' is an empty list: add one 4x4 matrix per station")
    if len(poses_raw) == 4 and all(number(v) is not None for r in poses_raw if isinstance(r, list) for v in r) and \
            all(isinstance(r, list) and len(r) == 4 for r in poses_raw):
        raise InputError(path, None, f"the file holds a single 4x4 matrix: write {_SHAPE_HELP} (wrap the matrix in a "
                         "list for one station)")
    repairs = Repairs()
    poses = np.array([_matrix_from_document(path, k, m, repairs) for k, m in enumerate(poses_raw, 1)])
    poses[:, :3, 3] /= divisor
    stamps = None if stamps_raw is None else _stamps_from_document(path, stamps_raw, len(poses))
    return make_table(poses, stamps, range(1, len(poses) + 1), path, fmt, repairs)


def read_json(path: Path, divisor: float) -> PoseTable:
    """Read a JSON file of 4x4 matrices (``divisor``: file translation / divisor = metres).

    Raises:
        InputError: empty file, syntax error (with its line), numbers of too many digits, nesting too deep for
            the parser, or bad content (with the pose index).
    """
    text = read_text(path)
    if not text.strip():
        raise InputError(path, None, 'the file is empty: write a list of 4x4 matrices or {"poses": [...]}')
    return _from_document(path, parse_json(path, text), "json-matrices", divisor)


def read_yaml(path: Path, divisor: float) -> PoseTable:
    """Read a YAML file of 4x4 matrices, or a single ViSP pose file (format ``visp``, one station).

    Raises:
        InputError: empty file, syntax error (with its line), or bad content (with the pose index).
    """
    data = read_yaml_document(path)
    if is_visp(data):
        return visp_table(str(path), [path], [data], divisor)
    return _from_document(path, data, "yaml-matrices", divisor)


def load_npy(path: Path, shape_help: str) -> np.ndarray:
    """The array of an ``.npy`` file (``numpy.save``): no pickles, and a header that fits the data.

    Args:
        path: the file.
        shape_help: what to save instead, for the messages (e.g. "the poses as a float array (N, 4, 4)").

    Raises:
        InputError: not a regular file, too large, not ``.npy``, pickled objects, or a header whose shape does
            not fit the bytes of the file (a truncated file, or a forged shape that would need gigabytes).
    """
    data = read_bytes(path)
    if data[:6] != b"\x93NUMPY":
        raise InputError(path, None, f"not a NumPy .npy file (no .npy header): save {shape_help} with numpy.save")
    buf = BytesIO(data)
    try:
        version = np.lib.format.read_magic(buf)
        header = (np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0)
        shape, _, dtype = header(buf)
        if dtype.hasobject:
            raise ValueError("Object arrays cannot be loaded when allow_pickle=False")
        need = math.prod(shape) * dtype.itemsize
        if need != len(data) - buf.tell():
            raise InputError(path, None, f"the .npy header says shape {clip(tuple(shape))} of {dtype} ({need} bytes) "
                             f"but the file holds {len(data) - buf.tell()} bytes of data (truncated or damaged): save "
                             f"{shape_help} again with numpy.save")
        buf.seek(0)
        return np.load(buf, allow_pickle=False)
    except InputError:
        raise
    except Exception as exc:  # numpy's header parser raises ValueError, SyntaxError, TypeError, ...
        if "pickle" in str(exc).lower():
            raise InputError(path, None, f"the array holds Python objects (pickled): save {shape_help} with "
                             "numpy.save") from None
        raise InputError(path, None, f"not a NumPy .npy file ({clip(str(exc))[1:-1]}): save {shape_help} with "
                         "numpy.save") from None


def read_npy(path: Path, divisor: float) -> PoseTable:
    """Read an (N, 4, 4) float ``.npy`` array (no pickles; ``divisor``: file translation / divisor = metres).

    Raises:
        InputError: not an ``.npy`` file, a pickled or non-numeric array, a wrong shape or a bad matrix.
    """
    arr = load_npy(path, "the poses as a float array (N, 4, 4)")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(path, None, f"the array has dtype {arr.dtype}: save a float array of shape (N, 4, 4)")
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        hint = " (one 4x4 matrix: save it as shape (1, 4, 4))" if arr.shape == (4, 4) else ""
        raise InputError(path, None, f"the array has shape {arr.shape}, expected (N, 4, 4){hint}: save an (N, 4, 4) "
                         "stack of 4x4 homogeneous matrices")
    if len(arr) == 0:
        raise InputError(path, None, "the array holds no poses: save one 4x4 matrix per station")
    repairs = Repairs()
    poses = np.array([check_matrix(path, k, T, f"pose {k}", repairs)
                      for k, T in enumerate(np.array(arr, dtype=float), 1)])
    poses[:, :3, 3] /= divisor
    return make_table(poses, None, range(1, len(poses) + 1), path, "npy", repairs)


# ---------------------------------------------------------------------------------------------------------------
# writing (floats at round-trip precision: the readers get the same matrices back)
# ---------------------------------------------------------------------------------------------------------------


def _json_matrix(T: np.ndarray, indent: int) -> str:
    """A 4x4 matrix as a JSON list of rows, one row per line, the first indented by ``indent``."""
    return " " * indent + "[" + (",\n" + " " * (indent + 1)).join(float_list(r) for r in T) + "]"


def encode_json(poses: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """JSON of ``poses`` (N, 4, 4) [m]: a list of matrices, or ``{"poses", "stamps"}`` with stamps (N,) [s]."""
    if stamps is None:
        lines = ["[", ",\n".join(_json_matrix(T, 2) for T in poses), "]"]
    else:
        lines = ["{", '  "poses": [', ",\n".join(_json_matrix(T, 4) for T in poses), "  ],",
                 '  "stamps": ' + float_list(stamps), "}"]
    return ("\n".join(lines) + "\n").encode("utf-8")


def yaml_matrices(key: str, matrices: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """YAML ``<key>:`` a block list of matrices (N, r, c), each as r flow rows, and optional ``stamps`` [s]."""
    lines = [f"{key}:"]
    for M in matrices:
        lines += [("  - - " if i == 0 else "    - ") + float_list(r) for i, r in enumerate(M)]
    if stamps is not None:
        lines.append("stamps: " + float_list(stamps))
    return ("\n".join(lines) + "\n").encode("utf-8")


def npy_matrices(matrices: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """The ``numpy.save`` bytes of matrices (N, r, c) as floats; an ``.npy`` file holds no stamps."""
    if stamps is not None:
        raise ValueError("the .npy format cannot hold stamps")
    buf = BytesIO()
    np.save(buf, np.asarray(matrices, dtype=float), allow_pickle=False)
    return buf.getvalue()


def encode_yaml(poses: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """YAML of ``poses`` (N, 4, 4) [m]: ``poses:`` a block list of 4 flow rows each, optional ``stamps`` [s]."""
    return yaml_matrices("poses", poses, stamps)


def encode_npy(poses: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """The ``numpy.save`` bytes of ``poses`` (N, 4, 4) [m]; an ``.npy`` file holds no stamps."""
    return npy_matrices(poses, stamps)

