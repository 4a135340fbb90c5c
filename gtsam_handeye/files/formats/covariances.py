"""Camera covariance files: one 6x6 covariance per camera pose, in GTSAM's tangent order.

Each covariance is that of a left perturbation of the camera file's pose, in the axes of the pose's first
frame: for ``cam_T_target``, ``cam_T_target_meas = Exp(e) @ cam_T_target``, ``e ~ N(0, C)`` in the camera
axes; the order of ``e`` is ``[rx, ry, rz, tx, ty, tz]`` (rotation first) [rad, m; mm with ``units="mm"``].
:mod:`gtsam_handeye.files.covariances` chooses the reader by extension and matches the covariances to the
camera poses.

CSV, ``.csv`` (``csv-std`` or ``csv-upper``, told from the header)
    A header line naming the columns (case-insensitive), one row per camera pose; optional ``stamp`` (or
    ``time``, ``timestamp``) [s]; either the six standard deviations ``std_rx, std_ry, std_rz`` [rad] and
    ``std_tx, std_ty, std_tz`` [m] (a diagonal covariance, ``csv-std``), or the 21 entries of the upper
    triangle ``c11, c12, ..., c16, c22, ..., c66`` (``cij`` = row i, column j, 1-based, ``csv-upper``).
    Other columns are ignored; blank lines and ``#`` comments are skipped. Example::

        stamp,std_rx,std_ry,std_rz,std_tx,std_ty,std_tz
        0.0,0.00087,0.00087,0.00087,0.0002,0.0002,0.0008

JSON / YAML, ``.json`` / ``.yaml`` / ``.yml`` (``json-covariances`` / ``yaml-covariances``)
    ``{"covariances": [C_1, ..., C_N], "stamps": [...]}``, each ``C_k`` a 6x6 list of rows, ``stamps``
    [s] optional (a bare list of 6x6 matrices is read too).

NumPy, ``.npy`` (``npy-covariances``)
    One float array of shape (N, 6, 6) (``numpy.save``; no pickles, no stamps).

Every covariance is checked (:func:`check_covariance`): finite, symmetric to 1e-9 relative, positive
definite (eigenvalue ratio above :data:`CONDITION_TOL`); standard deviations must be > 0. Rows of the
table are line numbers (CSV) or 1-based record indices (JSON, YAML, NPY), as for pose files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gtsam_handeye.files.errors import InputError
from gtsam_handeye.files.formats.matrices import load_npy, npy_matrices, yaml_matrices
from gtsam_handeye.files.reading import content_lines, csv_cells, csv_header, parse_json, read_text, read_yaml_document
from gtsam_handeye.files.table import cell, clip, float_list, float_text, number

__all__ = [
    "CONDITION_TOL",
    "STD_COLUMNS",
    "SYMMETRY_TOL",
    "UPPER_COLUMNS",
    "CovarianceTable",
    "check_covariance",
    "encode_csv_std",
    "encode_csv_upper",
    "encode_json",
    "encode_npy",
    "encode_yaml",
    "read_csv",
    "read_json",
    "read_npy",
    "read_yaml",
    "to_metres",
]

#: The standard deviation columns of ``csv-std``, in tangent order (rotation [rad], translation [m]).
STD_COLUMNS = ("std_rx", "std_ry", "std_rz", "std_tx", "std_ty", "std_tz")
#: The upper-triangle columns of ``csv-upper``, row-major: c11, c12, ..., c16, c22, ..., c66.
UPPER_COLUMNS = tuple(f"c{i}{j}" for i in range(1, 7) for j in range(i, 7))
#: Largest accepted max |C - C^T| relative to max |C|.
SYMMETRY_TOL = 1e-9
#: Smallest accepted ratio of the smallest to the largest eigenvalue (below: numerically singular).
CONDITION_TOL = 1e-12

_STAMP_NAMES = ("stamp", "timestamp", "time")
_CSV_HELP = ("expected std_rx, std_ry, std_rz [rad], std_tx, std_ty, std_tz [m] (a diagonal covariance) or the "
             "upper triangle c11, c12, ..., c66 (row-major, rotation first), optional stamp")
_DOC_HELP = 'write {"covariances": [6x6, ...]} (one 6x6 list of rows per camera pose, rotation first)'


@dataclass(frozen=True, eq=False)
class CovarianceTable:
    """The covariances of one camera covariance file, with where each came from.

    Attributes:
        covariances: (N, 6, 6) symmetric positive definite covariances of the camera file's poses, left
            perturbation in the axes of the pose's first frame, tangent ``[rotation; translation]``,
            [rad^2, m^2] (already converted from mm when read with ``units="mm"``).
        stamps: (N,) time stamps [s], or None.
        rows: source line number (CSV) or 1-based record index (JSON, YAML, NPY) of each covariance.
        path: the file read.
        format: a format name of :data:`gtsam_handeye.files.covariances.COVARIANCE_FORMATS`.
    """

    covariances: np.ndarray
    stamps: np.ndarray | None
    rows: tuple[int, ...]
    path: str
    format: str

    def __len__(self) -> int:
        return len(self.covariances)


def to_metres(cov: np.ndarray, divisor: float) -> np.ndarray:
    """Covariances (..., 6, 6) with translation in file units / ``divisor`` = metres: ``D C D``.

    ``D = diag(1, 1, 1, 1/divisor, 1/divisor, 1/divisor)``: the translation rows and columns are divided
    by ``divisor`` (the translation block by ``divisor**2``), the rotation block is unchanged.
    """
    d = np.array([1.0, 1.0, 1.0, 1.0 / divisor, 1.0 / divisor, 1.0 / divisor])
    return np.asarray(cov, dtype=float) * d[:, None] * d[None, :]


def check_covariance(path: str | Path, row: int, C: np.ndarray, what: str) -> np.ndarray:
    """Check one (6, 6) covariance read from a file; return it exactly symmetric ((C + C^T) / 2).

    Args:
        path: the file, for the message.
        row: its line or record number.
        C: the matrix [rad^2, m^2 or mm^2], rotation first.
        what: its name in the message (e.g. "covariance 3").

    Raises:
        InputError: NaN or inf, max |C - C^T| above :data:`SYMMETRY_TOL` x max |C|, or not positive definite
            (smallest eigenvalue <= :data:`CONDITION_TOL` x the largest).
    """
    if not np.all(np.isfinite(C)):
        raise InputError(path, row, f"{what} contains NaN or inf: re-compute the covariance of this camera pose "
                         "or delete the station")
    asym = np.abs(C - C.T)
    scale = float(np.abs(C).max())
    if float(asym.max()) > SYMMETRY_TOL * max(scale, 1e-300):
        i, j = np.unravel_index(int(np.argmax(asym)), asym.shape)
        raise InputError(path, row, f"{what} is not symmetric (entry ({i + 1}, {j + 1}) = {C[i, j]:.6g} but "
                         f"({j + 1}, {i + 1}) = {C[j, i]:.6g}): write a symmetric 6x6 matrix with enough digits "
                         "(%.17g)")
    S = 0.5 * (C + C.T)
    eig = np.linalg.eigvalsh(S)
    if eig[0] <= CONDITION_TOL * max(float(eig[-1]), 0.0):
        raise InputError(path, row, f"{what} is not positive definite (eigenvalues {eig[0]:.3g} to {eig[-1]:.3g}): "
                         "give a full-rank covariance (rotation first, rad^2; translation m^2, or mm^2 with "
                         "`units='mm'`) with positive variances, or delete the station")
    return S


# ---------------------------------------------------------------------------------------------------------------
# CSV
# ---------------------------------------------------------------------------------------------------------------


def _layout(path: Path, row: int, header: list[str], index: dict[str, int]) -> tuple[str, tuple[str, ...], int | None]:
    """(format, value columns, stamp column) of a covariance CSV header."""
    stamps = [n for n in _STAMP_NAMES if n in index]
    if len(stamps) > 1:
        raise InputError(path, row, f"the header has both {' and '.join(stamps)}: keep one of these columns")
    has_std = [c for c in STD_COLUMNS if c in index]
    has_upper = [c for c in UPPER_COLUMNS if c in index]
    if has_std and has_upper:
        raise InputError(path, row, "the header has both standard deviation (std_rx, ...) and upper-triangle "
                         "(c11, ...) columns: keep one kind (or rename the other columns)")
    if has_upper:
        fmt, names = "csv-upper", UPPER_COLUMNS
    elif has_std:
        fmt, names = "csv-std", STD_COLUMNS
    else:
        raise InputError(path, row, f"the header has no covariance columns: it has "
                         f"{', '.join(repr(h) for h in header)}; {_CSV_HELP}: rename the columns")
    missing = [c for c in names if c not in index]
    if missing:
        raise InputError(path, row, f"the header is missing column(s) {', '.join(missing)}; {_CSV_HELP}: add them")
    return fmt, names, index[stamps[0]] if stamps else None


def read_csv(path: Path, divisor: float) -> CovarianceTable:
    """Read a covariance CSV file (see the module docstring).

    Args:
        path: the file.
        divisor: file translation / divisor = metres (1 or 1000); applied to the standard deviations
            (or rows and columns) of the translation.

    Returns:
        The table, format ``csv-std`` or ``csv-upper``.

    Raises:
        InputError: an empty file, a bad header or a bad row (with its line number): a non-numeric,
            empty or non-finite cell, a standard deviation <= 0, a covariance that is not positive definite.
    """
    lines = content_lines(read_text(path))
    if not lines:
        raise InputError(path, None, f"the file is empty: write a header line ('{','.join(STD_COLUMNS)}') and "
                         "one row per camera pose")
    head_row, head_line = lines[0]
    header, index = csv_header(path, head_row, head_line, f"'stamp,{','.join(STD_COLUMNS)}' ({_CSV_HELP})")
    fmt, names, stamp_col = _layout(path, head_row, header, index)
    if len(lines) == 1:
        raise InputError(path, None, "no data rows after the header: add one row per camera pose")
    fix = "fix or delete the row"
    covs, stamps, rows = [], [], []
    for row, line in lines[1:]:
        cells = csv_cells(path, row, line)
        if len(cells) != len(header):
            raise InputError(path, row, f"the row has {len(cells)} cells but the header has {len(header)} columns: "
                             "fix the row (a missing or extra comma, or a decimal comma? use '.') or delete it")
        v = np.array([cell(path, row, cells[index[n]], n, fix) for n in names])
        if fmt == "csv-std":
            bad = [(n, x) for n, x in zip(names, v) if x <= 0.0]
            if bad:
                n, x = bad[0]
                raise InputError(path, row, f"{n} = {x:g} is not positive: a standard deviation must be > 0 (rad for "
                                 "rotation; m for translation, or mm with `units='mm'`): fix or delete the row")
            C = np.diag(v**2)
        else:
            C = np.zeros((6, 6))
            C[np.triu_indices(6)] = v
            C = C + np.triu(C, 1).T
            C = check_covariance(path, row, C, "the covariance of this row")
        covs.append(to_metres(C, divisor))
        if stamp_col is not None:
            stamps.append(cell(path, row, cells[stamp_col], header[stamp_col], fix))
        rows.append(row)
    return CovarianceTable(np.array(covs), np.array(stamps) if stamp_col is not None else None, tuple(rows),
                           str(path), fmt)


# ---------------------------------------------------------------------------------------------------------------
# JSON / YAML / NPY
# ---------------------------------------------------------------------------------------------------------------


def _matrix(path: Path, k: int, m: Any) -> np.ndarray:
    """Covariance ``k`` (1-based) of a document as a checked (6, 6) array."""
    what = f"covariance {k}"
    if not isinstance(m, (list, tuple)) or len(m) != 6 or \
            not all(isinstance(r, (list, tuple)) and len(r) == 6 for r in m):
        flat = " (a flat list? nest it as 6 rows of 6 numbers)" if isinstance(m, (list, tuple)) and len(m) == 36 else ""
        raise InputError(path, k, f"{what} is not a 6x6 matrix (a list of 6 rows of 6 numbers){flat}: fix or "
                         "delete it")
    C = np.empty((6, 6))
    for i, r in enumerate(m):
        for j, value in enumerate(r):
            x = number(value)
            if x is None:
                raise InputError(path, k, f"entry {clip(value)} (row {i + 1}, column {j + 1}) of {what} is not a "
                                 "number: fix or delete it")
            C[i, j] = x
    return check_covariance(path, k, C, what)


def _stamps(path: Path, raw: Any, n: int) -> np.ndarray:
    if not isinstance(raw, list) or len(raw) != n:
        count = len(raw) if isinstance(raw, list) else type(raw).__name__
        raise InputError(path, None, f"'stamps' has {count} entries for {n} covariances: give one stamp [s] per "
                         "covariance, or leave 'stamps' out")
    out = np.empty(n)
    for k, value in enumerate(raw, 1):
        x = number(value)
        if x is None or not math.isfinite(x):
            raise InputError(path, k, f"stamp {clip(value)} of covariance {k} is not a finite number: fix it")
        out[k - 1] = x
    return out


def _from_document(path: Path, data: Any, fmt: str, divisor: float) -> CovarianceTable:
    """The table of a parsed JSON / YAML document."""
    kind = "JSON" if fmt.startswith("json") else "YAML"
    stamps_raw = None
    if isinstance(data, dict):
        if "covariances" not in data:
            keys = clip(", ".join(repr(str(k)) for k in data))[1:-1] or "none"
            raise InputError(path, None, f"the {kind} object has keys {keys} but no 'covariances': {_DOC_HELP}")
        raw, stamps_raw = data["covariances"], data.get("stamps")
    elif isinstance(data, list):
        raw = data
    else:
        raise InputError(path, None, f"the file holds a {type(data).__name__}, not covariances: {_DOC_HELP}")
    if not isinstance(raw, list) or not raw:
        raise InputError(path, None, f"'covariances' is {'empty' if raw == [] else type(raw).__name__}: {_DOC_HELP}")
    covs = to_metres(np.array([_matrix(path, k, m) for k, m in enumerate(raw, 1)]), divisor)
    stamps = None if stamps_raw is None else _stamps(path, stamps_raw, len(covs))
    return CovarianceTable(covs, stamps, tuple(range(1, len(covs) + 1)), str(path), fmt)


def read_json(path: Path, divisor: float) -> CovarianceTable:
    """Read a JSON covariance file (``divisor``: file translation / divisor = metres).

    Raises:
        InputError: empty file, syntax error (with its line), or bad content (with the covariance index).
    """
    text = read_text(path)
    if not text.strip():
        raise InputError(path, None, f"the file is empty: {_DOC_HELP}")
    return _from_document(path, parse_json(path, text), "json-covariances", divisor)


def read_yaml(path: Path, divisor: float) -> CovarianceTable:
    """Read a YAML covariance file (``divisor``: file translation / divisor = metres).

    Raises:
        InputError: empty file, syntax error (with its line), or bad content (with the covariance index).
    """
    if not read_text(path).strip():
        raise InputError(path, None, f"the file is empty: {_DOC_HELP}")
    return _from_document(path, read_yaml_document(path), "yaml-covariances", divisor)


def read_npy(path: Path, divisor: float) -> CovarianceTable:
    """Read an (N, 6, 6) float ``.npy`` array (no pickles; ``divisor``: file translation / divisor = metres).

    Raises:
        InputError: not an ``.npy`` file, a pickled or non-numeric array, a wrong shape or a bad covariance.
    """
    arr = load_npy(path, "the covariances as a float array (N, 6, 6)")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(path, None, f"the array has dtype {arr.dtype}: save a float array of shape (N, 6, 6)")
    if arr.ndim != 3 or arr.shape[1:] != (6, 6) or len(arr) == 0:
        hint = " (one 6x6 matrix: save it as shape (1, 6, 6))" if arr.shape == (6, 6) else ""
        raise InputError(path, None, f"the array has shape {arr.shape}, expected (N, 6, 6) with N >= 1{hint}: save "
                         "one 6x6 covariance per camera pose")
    covs = np.array([check_covariance(path, k, C, f"covariance {k}") for k, C in enumerate(arr.astype(float), 1)])
    return CovarianceTable(to_metres(covs, divisor), None, tuple(range(1, len(covs) + 1)), str(path),
                           "npy-covariances")


# ---------------------------------------------------------------------------------------------------------------
# writing (floats at round-trip precision: the readers get the same matrices back)
# ---------------------------------------------------------------------------------------------------------------


def _csv(columns: tuple[str, ...], values: np.ndarray, stamps: np.ndarray | None) -> bytes:
    lines = [",".join((["stamp"] if stamps is not None else []) + list(columns))]
    for k, v in enumerate(values):
        lines.append(",".join(float_text(x) for x in ([stamps[k]] if stamps is not None else []) + list(v)))
    return ("\n".join(lines) + "\n").encode("utf-8")


def encode_csv_std(covs: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """``csv-std`` text of diagonal covariances (N, 6, 6) [rad^2, m^2]: their standard deviations.

    Raises:
        ValueError: a covariance with a non-zero off-diagonal entry (write ``csv-upper`` instead).
    """
    if np.any(covs * (1.0 - np.eye(6)) != 0.0):
        raise ValueError("the covariances are not diagonal: write the csv-upper format")
    return _csv(STD_COLUMNS, np.sqrt(np.diagonal(covs, axis1=1, axis2=2)), stamps)


def encode_csv_upper(covs: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """``csv-upper`` text of covariances (N, 6, 6) [rad^2, m^2]: the row-major upper triangle c11 ... c66."""
    return _csv(UPPER_COLUMNS, covs[:, np.triu_indices(6)[0], np.triu_indices(6)[1]], stamps)


def encode_json(covs: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """JSON ``{"covariances": [...], "stamps": [...]}`` of covariances (N, 6, 6), stamps (N,) [s] or None."""
    mats = ",\n".join("    [" + ",\n     ".join(float_list(r) for r in C) + "]" for C in covs)
    lines = ["{", '  "covariances": [', mats, "  ]" + ("," if stamps is not None else "")]
    if stamps is not None:
        lines.append('  "stamps": ' + float_list(stamps))
    return ("\n".join(lines + ["}"]) + "\n").encode("utf-8")


def encode_yaml(covs: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """YAML ``covariances:`` (a block list of 6 flow rows each) and optional ``stamps`` [s]."""
    return yaml_matrices("covariances", covs, stamps)


def encode_npy(covs: np.ndarray, stamps: np.ndarray | None) -> bytes:
    """The ``numpy.save`` bytes of covariances (N, 6, 6); an ``.npy`` file holds no stamps."""
    return npy_matrices(covs, stamps)
