"""The file-based calibration tool behind ``gtsam-handeye calibrate`` and ``gtsam-handeye verify``.

    calibrate ROBOT CAMERA -> result (JSON / YAML), report (PNG), text or --json on stdout
    verify RESULT ROBOT CAMERA -> prediction errors of further stations (the paper's Table I check)

ROBOT holds ``base_T_tcp`` per station (the robot's tool flange in its base), CAMERA ``cam_T_target``
per station (the target in the camera, what PnP returns), in any format of :mod:`gtsam_handeye.files.registry`;
optionally a camera covariance file with one 6x6 covariance per camera pose (:mod:`gtsam_handeye.files.covariances`).
Bad input raises :class:`ToolError` with one line naming the file, the row and what to do; the command
layer turns it into ``error: ...`` on stderr and exit status 2. Nothing is written unless everything
succeeded, and nothing existing is overwritten without ``force``.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from gtsam_handeye.conventions import DEG, MM, OUTLIER_SIGMAS
from gtsam_handeye.factors.factories import fixed_T_mounted
from gtsam_handeye.files import diagnostics
from gtsam_handeye.files.atomic import (
    RESULT_SUFFIXES,
    atomic_write_with,
    check_name_lengths,
    check_writable,
)
from gtsam_handeye.files.covariances import (
    CovarianceTable,
    covariances_per_pose,
    read_covariances,
    station_covariances,
)
from gtsam_handeye.files.errors import InputError, OutputError, ToolError
from gtsam_handeye.files.pairing import pair_by_stamp
from gtsam_handeye.files.registry import read_poses
from gtsam_handeye.files.table import PoseTable
from gtsam_handeye.geometry.poses import se3_inv, to_matrix
from gtsam_handeye.geometry.residuals import metric_errors, predict_base_T_tcp
from gtsam_handeye.pipeline.calibration import calibrate
from gtsam_handeye.results import CalibrationResult, WeightingRound, format_result
from gtsam_handeye.validation import as_pose_stack, check_station_pair

#: Show progress on stderr from this many stations on.
PROGRESS_FROM = 200
#: A 0-based station index in a library message.
_STATION = re.compile(r"\bstation (\d+)\b")


@dataclass(frozen=True)
class Stations:
    """Paired, checked stations read from two files (and, optionally, the camera covariance file).

    Attributes:
        base_T_tcp: (N, 4, 4) robot poses in the library's convention (after ``robot_inverse``) [m].
        cam_T_target: (N, 4, 4) camera poses in the library's convention (after ``camera_inverse``) [m].
        robot: the robot file as read.
        camera: the camera file as read.
        robot_rows: source row of each station's robot pose ([before, after] when interpolated).
        camera_rows: source row of each station's camera pose.
        pairing: the pairing report (:func:`~gtsam_handeye.files.pairing.pair_by_stamp`).
        covariances: the camera covariance file as read, or None.
        camera_covariances: (N, 6, 6) covariance of each station's ``cam_T_target``, camera axes, rotation
            first [rad^2, m^2] (transformed when ``camera_inverse``), or None.
    """

    base_T_tcp: np.ndarray
    cam_T_target: np.ndarray
    robot: PoseTable
    camera: PoseTable
    robot_rows: list[int]
    camera_rows: list[int]
    pairing: dict
    covariances: CovarianceTable | None = None
    camera_covariances: np.ndarray | None = None


def load_stations(robot_path: str, camera_path: str, units: str = "m", robot_inverse: bool = False,
                  camera_inverse: bool = False, tolerance_s: float = 0.01, interpolate: bool = False,
                  camera_covariances_path: str | None = None) -> Stations:
    """Read, pair and check the files (see the module docstring); raise :class:`ToolError`.

    The camera covariance file (``camera_covariances_path``) gives one covariance per camera-file pose
    (by stamp or by order, :func:`~gtsam_handeye.files.covariances.covariances_per_pose`); each paired
    station takes that of its camera row, transformed to ``cam_T_target`` when ``camera_inverse``.
    """
    if not (isinstance(tolerance_s, (int, float)) and math.isfinite(tolerance_s) and tolerance_s > 0):
        raise ToolError(f"`tolerance_s=...` must be a positive number of seconds, got {tolerance_s!r}: pass the "
                        "largest stamp difference of a robot and a camera pose of one station, e.g. 0.01")
    if camera_covariances_path is not None:
        _check_readable(camera_covariances_path)
    robot, camera = read_tables(robot_path, camera_path, units)
    reading = camera_covariances_path or camera_path
    try:
        table, per_pose = None, None
        if camera_covariances_path is not None:
            table = read_covariances(camera_covariances_path, units)
            per_pose = covariances_per_pose(table, camera)
        B, C, pairing = pair_by_stamp(robot, camera, tolerance_s, interpolate)
    except (InputError, OutputError) as exc:
        raise ToolError(str(exc)) from None
    except OSError as exc:
        raise ToolError(_cannot_read(exc, reading)) from None
    robot_rows, camera_rows = _paired_rows(robot, camera, pairing, len(B))
    try:
        B = as_pose_stack(B, robot.path, [f"row {row_text(r)}" for r in robot_rows])
        C = as_pose_stack(C, camera.path, [f"row {row_text(r)}" for r in camera_rows])
        check_station_pair(B, C)
    except ValueError as exc:
        raise ToolError(f"{robot.path}, {camera.path}: {exc}" if "stations" in str(exc) else str(exc)) from None
    if robot_inverse:
        B = se3_inv(B)
    if camera_inverse:
        C = se3_inv(C)
    cov = None if per_pose is None else station_covariances(per_pose, camera, camera_rows, camera_inverse)
    return Stations(B, C, robot, camera, robot_rows, camera_rows, pairing, table, cov)


def read_tables(robot_path: str, camera_path: str, units: str) -> tuple[PoseTable, PoseTable]:
    """The robot and the camera pose files as read; raise :class:`ToolError` naming the file."""
    for path in (robot_path, camera_path):
        _check_readable(path)
    reading = robot_path
    try:
        robot = read_poses(robot_path, units)
        reading = camera_path
        return robot, read_poses(camera_path, units)
    except (InputError, OutputError) as exc:
        raise ToolError(str(exc)) from None
    except OSError as exc:
        raise ToolError(_cannot_read(exc, reading)) from None


def _paired_rows(robot: PoseTable, camera: PoseTable, pairing: dict, n: int) -> tuple[list, list]:
    """Source rows of each paired station (robot, camera); an interpolated robot pose has [before, after]."""
    return list(pairing.get("robot_rows") or robot.rows[:n]), list(pairing.get("camera_rows") or camera.rows[:n])


def _check_readable(path: str) -> None:
    """Refuse an input file or folder that exists but cannot be read (before the readers look at it)."""
    try:
        p = Path(path)
        if not p.exists():
            return  # a glob pattern, or missing: the readers say which
        mode = os.R_OK | os.X_OK if p.is_dir() else os.R_OK
        readable = os.access(p, mode)
    except (OSError, ValueError) as exc:
        raise ToolError(_cannot_read(exc, path)) from None
    if not readable:
        what = "folder" if p.is_dir() else "file"
        raise ToolError(f"{p}: cannot read the {what} (permission denied): check its permissions (chmod u+r), "
                        "or copy it somewhere readable")


def _cannot_read(exc: BaseException, path: str) -> str:
    """The one-line message of an input that the system refused to read (``exc`` an ``OSError``)."""
    where = getattr(exc, "filename", None) or path
    why = getattr(exc, "strerror", None) or str(exc)
    return f"{where}: cannot read it ({why}): check the path and its permissions"


def check_output(path: str | None, force: bool) -> Path | None:
    """Fail early (before any work) for an output that could not be written (see :func:`check_outputs`)."""
    return check_outputs([("output", path)], force)[0]


def check_outputs(outputs: Sequence[tuple[str, str | None]], force: bool,
                  inputs: Sequence[str | None] = ()) -> list[Path | None]:
    """Refuse, before any work, every output that could not be written; None for an output not asked for.

    Each output's folder must exist and be writable, the name must fit the file system, the path must not
    be a folder or another output or one of ``inputs``, and an existing file needs ``force``. A name
    ending in ``.json``, ``.yaml`` or ``.yml`` is required of the output named ``-o`` / ``output``.

    Args:
        outputs: ``(name, path)`` pairs, ``name`` as the messages give it (e.g. "-o", "--report").
        force: overwrite existing files.
        inputs: the input files (never overwritten).

    Raises:
        ToolError: the first output refused, as one line with what to do.
    """
    seen: dict[str, str] = {os.path.realpath(p): "an input" for p in inputs if p}
    paths: list[Path | None] = []
    for name, path in outputs:
        if path is None:
            paths.append(None)
            continue
        p = Path(path)
        try:
            check_name_lengths(p)
            key = os.path.realpath(p)
            if seen.get(key) == "an input":
                raise ToolError(f"{p}: {name} names an input file: write the output to another file")
            if key in seen:
                raise ToolError(f"{p}: {name} names the same file as {seen[key]}: give each output its own file "
                                "name")
            seen[key] = name
            if p.is_dir():
                example = p / ("result.json" if name in ("-o", "output") else "report.png")
                raise ToolError(f"{p}: {name} names a folder: give a file name, e.g. {example}")
            if name in ("-o", "output") and p.suffix.lower() not in RESULT_SUFFIXES:
                raise ToolError(f"{p}: unknown result file type {p.suffix or '(no extension)'!r}: use .json, .yaml "
                                "or .yml")
            check_writable(p, force)
        except OutputError as exc:
            raise ToolError(f"{exc.path}: {exc.message}") from None
        except FileExistsError:
            raise ToolError(f"{p} exists: pass `force=True` to overwrite it, or choose another name") from None
        except OSError as exc:
            raise ToolError(f"{p}: cannot write it ({exc.strerror or exc}): choose another path") from None
        paths.append(p)
    return paths


def row_text(row: int | Sequence[int]) -> str:
    """A source row as the messages give it: ``"7"``, or ``"7-8"`` for an interpolated robot pose."""
    return str(row) if isinstance(row, int) else "-".join(str(r) for r in row)


def _source_rows(result: CalibrationResult, st: Stations) -> list[dict[str, Any]]:
    """The file rows behind each residual row of ``result``: station (or motion) to robot and camera rows."""
    rows: list[dict[str, Any]] = []
    for k in range(len(result.residuals)):
        if result.motion_pairs:
            i, j = result.motion_pairs[k]
            rows.append({"robot_rows": [st.robot_rows[i], st.robot_rows[j]],
                         "camera_rows": [st.camera_rows[i], st.camera_rows[j]]})
        else:
            rows.append({"robot_row": st.robot_rows[k], "camera_row": st.camera_rows[k]})
    return rows


def station_labels(result: CalibrationResult, st: Stations) -> list[str]:
    """How the text names each residual row: the station (motion), numbered from 1, and its rows in the files.

    E.g. ``"station 3 (robot row 4, camera row 4)"``, ``"motion 3-4 (robot rows 4, 5; camera rows 4, 5)"``;
    an interpolated robot pose has the two rows around it (``"robot row 4-5"``).
    """
    labels = []
    for k, src in enumerate(_source_rows(result, st)):
        if result.motion_pairs:
            i, j = result.motion_pairs[k]
            (ri, rj), (ci, cj) = src["robot_rows"], src["camera_rows"]
            labels.append(f"motion {i + 1}-{j + 1} (robot rows {row_text(ri)}, {row_text(rj)}; camera rows "
                          f"{row_text(ci)}, {row_text(cj)})")
        else:
            labels.append(station_text(k, src["robot_row"], src["camera_row"]))
    return labels


def station_text(k: int, robot_row: int | Sequence[int], camera_row: int | Sequence[int]) -> str:
    """``"station {k + 1} (robot row R, camera row C)"``: station index ``k`` (0-based) as the text numbers it."""
    return f"station {k + 1} (robot row {row_text(robot_row)}, camera row {row_text(camera_row)})"


def _name_stations(message: str, st: Stations) -> str:
    """A library message with its 0-based "station k" as :func:`station_text` (numbered from 1, with the rows)."""

    def name(m: re.Match[str]) -> str:
        k = int(m.group(1))
        if not 0 <= k < len(st.robot_rows):
            return m.group(0)
        return station_text(k, st.robot_rows[k], st.camera_rows[k])

    return _STATION.sub(name, message)


def calibrate_files(
    robot_path: str,
    camera_path: str,
    formulation: str = "AX=ZB",
    setup: str = "eye_in_hand",
    units: str = "m",
    robust: str | None = None,
    robot_inverse: bool = False,
    camera_inverse: bool = False,
    tolerance_s: float = 0.01,
    interpolate: bool = False,
    pairs: str = "consecutive",
    progress: Callable[[WeightingRound], None] | None = None,
    noise: str = "auto",
    camera_covariances_path: str | None = None,
    accept_convention: bool = False,
    scale: str = "metric",
    time_offset: str | float | None = None,
) -> tuple[dict[str, Any], CalibrationResult, Stations]:
    """Calibrate from two files; return the result payload (JSON-ready), the result and the stations.

    The payload is :meth:`~gtsam_handeye.results.CalibrationResult.to_dict` (the one result schema) with
    the source rows of every residual and the file tool's ``inputs``, ``options`` and
    ``convention_check``; its ``warnings`` hold the data's and the tool's warnings.

    The other arguments are those of :func:`~gtsam_handeye.pipeline.calibration.calibrate` and :func:`load_stations`.

    Args:
        camera_covariances_path: optional camera covariance file (:mod:`gtsam_handeye.files.covariances`):
            one 6x6 covariance per camera-file pose, rotation first [rad, m; mm with ``units="mm"``],
            passed to :func:`~gtsam_handeye.pipeline.calibration.calibrate` as ``camera_covariances`` (AX=ZB and a
            Gaussian noise model only); recorded in ``inputs["camera_covariances"]`` (None without):
            ``path``, ``format``, ``covariances`` (count), ``matched`` ("stamp" or "index") and
            ``transformed_to_cam_T_target`` (``camera_inverse``).
        accept_convention: keep the poses as given (with a warning) when another reading, robot and / or
            camera poses inverted, fits much better (:func:`~gtsam_handeye.files.diagnostics.check_convention`);
            by default such data are refused.
        scale: "metric" or "estimate" (a camera known up to scale;
            :func:`~gtsam_handeye.pipeline.calibration.calibrate`).
        time_offset: None (pair the files by stamp or index), or "estimate" / the offset [s] (camera clock
            minus robot clock): both files are streams with stamps, calibrated by
            :func:`~gtsam_handeye.pipeline.streams.calibrate_streams` (every camera pose a station, the robot stream
            interpolated at its stamp minus the offset).

    Raises:
        ToolError: any problem with the input, as one line naming file, row and remedy; also when another
            reading fits much better and ``accept_convention`` is false (the line names the options to
            change and both fits).
    """
    if time_offset is not None:
        if camera_covariances_path is not None:
            raise ToolError(f"{camera_covariances_path}: camera covariances are not used with a time offset: leave out "
                            "`camera_covariances_path=...` or `time_offset=...`")
        from gtsam_handeye.files.stream_session import calibrate_stream_files

        return calibrate_stream_files(robot_path, camera_path, formulation, setup, units, robust, robot_inverse,
                                      camera_inverse, pairs, progress, noise, scale, time_offset, accept_convention)
    if camera_covariances_path is not None and formulation != "AX=ZB":
        raise ToolError(f"{camera_covariances_path}: camera covariances are used by the AX=ZB formulation only: pass "
                        "`formulation='AX=ZB'`, or leave out `camera_covariances_path=...`")
    if camera_covariances_path is not None and noise == "paper":
        raise ToolError(f"{camera_covariances_path}: the paper's noise model takes no camera covariances: pass "
                        "`noise='auto'` (or 'isotropic', 'anisotropic'), or leave out `camera_covariances_path=...`")
    st = load_stations(robot_path, camera_path, units, robot_inverse, camera_inverse, tolerance_s, interpolate,
                       camera_covariances_path)
    warnings = [*st.robot.warnings, *st.camera.warnings]  # e.g. rotations re-orthonormalised
    warnings += diagnostics.unit_warnings(st.base_T_tcp, st.cam_T_target, st.robot.path, st.camera.path)
    warnings += diagnostics.data_warnings(st.base_T_tcp)
    check = diagnostics.check_convention(st.base_T_tcp, st.cam_T_target, formulation, setup, robot_inverse,
                                         camera_inverse)
    if check.suspicious and not accept_convention:
        raise ToolError(f"{st.robot.path}, {st.camera.path}: {check.message}; nothing written: rerun with that "
                        "option if a file holds the inverse poses, or pass `accept_convention=True` to keep the "
                        "poses as given")
    if len(st.base_T_tcp) < PROGRESS_FROM:
        progress = None  # quick: no display
    try:
        result = calibrate(st.base_T_tcp, st.cam_T_target, formulation=formulation, setup=setup, robust=robust,
                           pairs=pairs, progress=progress, noise=noise, camera_covariances=st.camera_covariances,
                           scale=scale)
    except ValueError as exc:
        raise ToolError(f"{st.robot.path}, {st.camera.path}: {_name_stations(str(exc), st)}") from None
    conv = [f"{check.message} (kept as given: `accept_convention=True`)"] if check.suspicious else []
    options = {"formulation": formulation, "setup": setup, "noise": noise, "units": units, "robust": robust,
               "robot_inverse": robot_inverse, "camera_inverse": camera_inverse, "pairs": pairs,
               "tolerance_s": tolerance_s, "interpolate": interpolate, "scale": scale}
    return payload_of(result, st, warnings + conv, check.fits, options), result, st


def payload_of(result: CalibrationResult, st: Stations, warnings: list[str], fits: Any,
             options: dict[str, Any]) -> dict[str, Any]:
    """The result file's payload: the result, the file rows of each residual, inputs, options and warnings."""
    camera_inverse = bool(options["camera_inverse"])
    warnings = warnings + result.warnings
    outliers = result.outliers
    if outliers.any():
        unit = "motions" if result.motion_pairs else "stations"
        warnings.append(f"{int(outliers.sum())} {unit} exceed {OUTLIER_SIGMAS:g} sigma (flagged 'outlier'); "
                        "check them, or try `robust='cauchy'`")
    payload = result.to_dict()
    for row, src in zip(payload["residuals"], _source_rows(result, st)):
        row.update(src)
    payload.update({
        "inputs": {
            "robot": {"path": st.robot.path, "format": st.robot.format, "poses": len(st.robot.poses)},
            "camera": {"path": st.camera.path, "format": st.camera.format, "poses": len(st.camera.poses)},
            "pairing": {k: v for k, v in st.pairing.items() if k not in ("robot_rows", "camera_rows")},
            "stations": len(st.base_T_tcp),
            "camera_covariances": None if st.covariances is None else {
                "path": st.covariances.path, "format": st.covariances.format,
                "covariances": len(st.covariances),
                "matched": "stamp" if st.covariances.stamps is not None else "index",
                "transformed_to_cam_T_target": camera_inverse},
        },
        "options": options,
        "convention_check": fits,
        "warnings": warnings,
    })
    return payload


def write_png_atomic(path: Path, draw: Callable[[Path], None], force: bool) -> None:
    """Let ``draw`` write a temporary file beside ``path``, then move it into place (never a half-written PNG).

    Raises:
        ToolError: the folder is missing, or ``path`` exists and ``force`` is false.
    """
    check_output(str(path), force)
    atomic_write_with(path, draw, force)


def format_calibration(payload: dict[str, Any], result: CalibrationResult, st: Stations) -> str:
    """The human-readable summary printed by ``calibrate``: the inputs, then :func:`format_result`."""
    pairing, inputs = payload["inputs"]["pairing"], payload["inputs"]
    how = {"nearest": "by nearest stamp", "interpolated": "by stamp, robot poses interpolated",
           "index": "by order"}.get(pairing.get("mode"), pairing.get("mode"))
    head = (f"{inputs['stations']} stations: {inputs['robot']['path']} ({inputs['robot']['format']}) and "
            f"{inputs['camera']['path']} ({inputs['camera']['format']}), paired {how}"
            + (f" (max |dt| {pairing['max_dt_s'] * MM:.1f} ms)" if pairing.get("max_dt_s") is not None else "")
            + (f", {len(pairing['unpaired_camera'])} camera poses unpaired" if pairing.get("unpaired_camera") else ""))
    covs = inputs.get("camera_covariances")
    if covs:
        head += f"\ncamera covariances: {covs['path']} ({covs['format']}, matched by {covs['matched']})"
    body = format_result(result, station_labels(result, st)).splitlines()
    return "\n".join([head] + [line for line in body if not line.startswith("warning: ")])


def verify_files(result_path: str, robot_path: str, camera_path: str, units: str = "m",
                 robot_inverse: bool = False, camera_inverse: bool = False, tolerance_s: float = 0.01,
                 interpolate: bool = False, worst: int = 5) -> dict[str, Any]:
    """Predict ``base_T_tcp`` at further stations from a saved result; statistics of theta and O_tra.

    Returns:
        ``{"stations", "theta_deg": {rms, mean, max}, "o_tra_mm": {...}, "worst": [...], "per_station": [...],
        "calibration_sigmas": {...}, "ratio_to_calibration": {...}}``.
    """
    saved = load_result(result_path)
    st = load_stations(robot_path, camera_path, units, robot_inverse, camera_inverse, tolerance_s, interpolate)
    predicted = predict_base_T_tcp(to_matrix(saved.hand_eye), to_matrix(saved.robot_world),
                                   fixed_T_mounted(st.cam_T_target, saved.setup))
    e = metric_errors(predicted, st.base_T_tcp)
    theta, o_tra = e[:, 0] * DEG, e[:, 1] * MM
    stats = lambda v: {"rms": float(np.sqrt(np.mean(v**2))), "mean": float(np.mean(v)), "max": float(np.max(v))}
    per = [{"station": k, "robot_row": st.robot_rows[k], "camera_row": st.camera_rows[k],
            "theta_deg": float(theta[k]), "o_tra_mm": float(o_tra[k])} for k in range(len(e))]
    score = e[:, 0] / saved.sigma_rot + e[:, 1] / saved.sigma_tra
    out: dict[str, Any] = {
           "result": str(result_path), "robot": st.robot.path, "camera": st.camera.path, "stations": len(e),
           "theta_deg": stats(theta), "o_tra_mm": stats(o_tra),
           "worst": [per[k] for k in np.argsort(-score)[:worst]], "per_station": per,
           "calibration_sigmas": {"sigma_rot_deg": saved.sigma_rot * DEG, "sigma_tra_mm": saved.sigma_tra * MM}}
    out["ratio_to_calibration"] = {"theta": out["theta_deg"]["rms"] / (saved.sigma_rot * DEG),
                                   "o_tra": out["o_tra_mm"]["rms"] / (saved.sigma_tra * MM)}
    return out


def load_result(path: str) -> CalibrationResult:
    """Read a result file (JSON or YAML) of the one result schema, e.g. from ``calibrate_files`` or ``demo``.

    Raises:
        ToolError: no such file, not JSON / YAML, or not a calibration result (the message says which field).
    """
    p = Path(path)
    _check_readable(path)
    try:
        is_file = p.is_file()
    except OSError as exc:
        raise ToolError(_cannot_read(exc, path)) from None
    if not is_file:
        raise ToolError(f"{p}: no such file: pass a result file written by calibrate_files")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ToolError(_cannot_read(exc, path)) from None
    try:
        text = raw.decode("utf-8-sig")
        if p.suffix.lower() in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except Exception as exc:
        raise ToolError(f"{p}: not a calibration result ({type(exc).__name__}: {exc})") from None
    try:
        return CalibrationResult.from_dict(data)
    except ValueError as exc:
        raise ToolError(f"{p}: {exc}") from None


def format_verification(v: dict[str, Any]) -> str:
    """The human-readable summary printed by ``verify``."""
    theta, o_tra = v["theta_deg"], v["o_tra_mm"]
    lines = [f"{v['stations']} verification stations ({v['robot']}, {v['camera']}) predicted from {v['result']}:",
             f"  theta [deg]  rms {theta['rms']:.4f}  mean {theta['mean']:.4f}  max {theta['max']:.4f}",
             f"  O_tra [mm]   rms {o_tra['rms']:.4f}  mean {o_tra['mean']:.4f}  max {o_tra['max']:.4f}",
             f"  vs the calibration's robot noise ({v['calibration_sigmas']['sigma_rot_deg']:.4f} deg, "
             f"{v['calibration_sigmas']['sigma_tra_mm']:.4f} mm): {v['ratio_to_calibration']['theta']:.2f}x, "
             f"{v['ratio_to_calibration']['o_tra']:.2f}x",
             "  worst stations:"]
    for w in v["worst"]:
        lines.append(f"    {station_text(w['station'], w['robot_row'], w['camera_row'])}: "
                     f"{w['theta_deg']:.4f} deg, {w['o_tra_mm']:.4f} mm")
    return "\n".join(lines)


class Progress:
    """A one-line display of the weighting rounds on stderr, for long calibrations."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        self.stream = stream or sys.stderr
        self.used = False

    def __call__(self, rnd: WeightingRound) -> None:
        self.used = True
        self.stream.write(f"\rcalibrating: weighting round {rnd.index} (ratio {rnd.ratio * MM / DEG:.3f} mm/deg)  ")
        self.stream.flush()

    def done(self) -> None:
        """End the line, if anything was shown."""
        if self.used:
            self.stream.write("\n")
            self.stream.flush()
