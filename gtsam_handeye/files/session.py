"""The file-based calibration tool behind ``gtsam-handeye calibrate`` and ``gtsam-handeye verify``.

    calibrate ROBOT CAMERA -> result (JSON / YAML), report (PNG), text or --json on stdout
    verify RESULT ROBOT CAMERA -> prediction errors of further stations (the paper's Table I check)

ROBOT holds ``base_T_tcp`` per station (the robot's tool flange in its base), CAMERA ``cam_T_target``
per station (the target in the camera, what PnP returns), in any format of :mod:`gtsam_handeye.files.registry`;
optionally a camera covariance file with one 6x6 covariance per camera pose (:mod:`gtsam_handeye.files.covariances`).
:func:`calibrate_files` is a front door of the pipeline: it builds the checked
:class:`~gtsam_handeye.pipeline.options.CalibrationOptions` and the :class:`~gtsam_handeye.files.stations.FileOptions`
(reading and pairing) once, reads the stations (:mod:`gtsam_handeye.files.stations`) and calibrates them; two
stamped streams on different clocks go to :mod:`gtsam_handeye.files.stream_session`.
Bad input raises :class:`ToolError` with one line naming the file, the row and what to do; the command
layer turns it into ``error: ...`` on stderr and exit status 2. Nothing is written unless everything
succeeded, and nothing existing is overwritten without ``force``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from gtsam_handeye.conventions import DEG, MM
from gtsam_handeye.factors.factories import fixed_T_mounted
from gtsam_handeye.files import diagnostics, stream_session
from gtsam_handeye.files.atomic import (
    RESULT_SUFFIXES,
    atomic_write_with,
    check_name_lengths,
    check_writable,
)
from gtsam_handeye.files.errors import OutputError, ToolError
from gtsam_handeye.files.stations import (
    FILE_FIELDS,
    FileOptions,
    Stations,
    cannot_read,
    check_readable,
    load_stations,
    name_stations,
    payload_of,
    read_tables,
    recorded_options,
    row_text,
    station_labels,
    station_text,
    strided,
)
from gtsam_handeye.geometry.poses import to_matrix
from gtsam_handeye.geometry.residuals import metric_errors, predict_base_T_tcp
from gtsam_handeye.pipeline.calibration import check_stations, run
from gtsam_handeye.pipeline.options import CalibrationOptions, build, refuse_combinations
from gtsam_handeye.results import CalibrationResult, WeightingRound, format_result

__all__ = ["FileOptions", "Progress", "Stations", "ToolError", "calibrate_files", "check_output", "check_outputs",
           "format_calibration", "format_verification", "load_result", "load_stations", "payload_of", "read_tables",
           "row_text", "station_labels", "station_text", "verify_files", "write_png_atomic"]

#: Show progress on stderr from this many stations on.
PROGRESS_FROM = 200
#: The calibration options the file tool takes (the others need Python objects: sigmas, initial, ...).
CALIBRATION_SETTINGS = ("formulation", "setup", "noise", "robust", "pairs", "scale", "time_offset", "max_offset",
                        "progress")
#: The file tool's default calibration options, where they differ from ``calibrate()``'s: no outlier handling.
SESSION_DEFAULTS: dict[str, Any] = {"robust": None}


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


def session_options(options: CalibrationOptions | None, files: FileOptions | None,
                    settings: dict[str, Any]) -> tuple[CalibrationOptions, FileOptions]:
    """The checked calibration and file options of :func:`calibrate_files`; raise :class:`ToolError`.

    ``settings``: keyword options, each a field of either (they replace those of ``options`` / ``files``).
    """
    unknown = sorted(set(settings) - set(CALIBRATION_SETTINGS) - set(FILE_FIELDS))
    if unknown:
        raise ToolError(f"calibrate_files() got an unexpected keyword argument {unknown[0]!r}: its options are "
                        f"{', '.join(CALIBRATION_SETTINGS + FILE_FIELDS)}")
    file_settings = {k: v for k, v in settings.items() if k in FILE_FIELDS}
    calibration = {k: v for k, v in settings.items() if k not in FILE_FIELDS}
    if options is None:
        calibration = {**SESSION_DEFAULTS, **calibration}
    try:
        opts = build("calibrate_files", CALIBRATION_SETTINGS, options, calibration)
    except ValueError as exc:
        raise ToolError(str(exc)) from None
    fopts = _file_options(files, file_settings, "calibrate_files")
    _refuse_file_combinations(opts, fopts)
    return opts, fopts


def _file_options(files: FileOptions | None, settings: dict[str, Any], owner: str) -> FileOptions:
    """``files`` (or the defaults) with the keyword ``settings``; raise :class:`ToolError` for anything else."""
    if files is not None and not isinstance(files, FileOptions):
        raise ToolError(f"{owner}: files must be None or a FileOptions, got {type(files).__name__}")
    unknown = sorted(set(settings) - set(FILE_FIELDS))
    if unknown:
        raise ToolError(f"{owner}() got an unexpected keyword argument {unknown[0]!r}: its options are "
                        f"{', '.join(FILE_FIELDS)}")
    return FileOptions(**{**(vars(files) if files is not None else {}), **settings})


def _refuse_file_combinations(options: CalibrationOptions, files: FileOptions) -> None:
    """Refuse file options that the calibration options leave unused (before any file is read)."""
    if options.time_offset is not None:
        for name, given in (("tolerance_s", files.tolerance_s is not None), ("interpolate", files.interpolate)):
            if given:
                raise ToolError(f"`{name}=...` pairs the files by stamp; with `time_offset=...` every camera pose "
                                f"is a station and the robot stream is interpolated at it: leave out `{name}=...`, "
                                "or `time_offset=...`")
    if files.camera_covariances_path is not None:
        try:
            refuse_combinations(options, also_given=("camera_covariances",))
        except ValueError as exc:
            raise ToolError(f"{files.camera_covariances_path}: {exc}") from None


def calibrate_files(
    robot_path: str,
    camera_path: str,
    options: CalibrationOptions | None = None,
    files: FileOptions | None = None,
    **settings: Any,
) -> tuple[dict[str, Any], CalibrationResult, Stations]:
    """Calibrate from two files; return the result payload (JSON-ready), the result and the stations.

    The payload is :meth:`~gtsam_handeye.results.CalibrationResult.to_dict` (the one result schema) with
    the source rows of every residual and the file tool's ``inputs``, ``options`` and
    ``convention_check``; its ``warnings`` hold the data's and the tool's warnings.

    Args:
        robot_path: the robot pose file (``base_T_tcp`` per station, or a stamped stream).
        camera_path: the camera pose file (``cam_T_target`` per station, or a stamped stream).
        options: the calibration's options (:class:`~gtsam_handeye.pipeline.options.CalibrationOptions`;
            default: ``calibrate()``'s, but without outlier handling, ``robust=None``). The file tool takes
            ``formulation``, ``setup``, ``noise``, ``robust``, ``pairs``, ``scale``, ``time_offset`` (None:
            pair the files by stamp or index; "estimate" or the offset [s], camera clock minus robot
            clock: both files are streams with stamps, calibrated by
            :func:`~gtsam_handeye.pipeline.streams.calibrate_streams`, every camera pose a station),
            ``max_offset`` and ``progress``; the camera covariances come from ``files``.
        files: how the files are read and paired (:class:`~gtsam_handeye.files.stations.FileOptions`: units,
            inverted poses, the stamp tolerance, interpolation, the camera covariance file, the convention
            check, the stride).
        **settings: keyword options, fields of either object (they replace theirs), e.g.
            ``calibrate_files(robot, camera, formulation="AX=XB", units="mm")``.

    The camera covariance file (``camera_covariances_path``, :mod:`gtsam_handeye.files.covariances`) holds
    one 6x6 covariance per camera-file pose, rotation first [rad, m; mm with ``units="mm"``], passed to the
    calibration as ``camera_covariances`` (AX=ZB and a Gaussian noise model only); recorded in
    ``inputs["camera_covariances"]`` (None without): ``path``, ``format``, ``covariances`` (count),
    ``matched`` ("stamp" or "index") and ``transformed_to_cam_T_target`` (``camera_inverse``). With
    ``accept_convention`` the poses are kept as given (with a warning) when another reading, robot and / or
    camera poses inverted, fits much better (:func:`~gtsam_handeye.files.diagnostics.check_convention`); by
    default such data are refused.

    Raises:
        ToolError: any problem with the input or the options, as one line naming file, row and remedy; also
            when another reading fits much better and ``accept_convention`` is false (the line names the
            options to change and both fits).
    """
    opts, fopts = session_options(options, files, settings)
    if opts.time_offset is not None:
        return stream_session.calibrate_stream_files(robot_path, camera_path, opts, fopts)
    st = strided(load_stations(robot_path, camera_path, fopts.units, fopts.robot_inverse, fopts.camera_inverse,
                               fopts.tolerance, fopts.interpolate, fopts.camera_covariances_path), fopts.stride)
    warnings = [*st.robot.warnings, *st.camera.warnings]  # e.g. rotations re-orthonormalised
    warnings += diagnostics.unit_warnings(st.base_T_tcp, st.cam_T_target, st.robot.path, st.camera.path)
    warnings += diagnostics.data_warnings(st.base_T_tcp)
    check = diagnostics.check_convention(st.base_T_tcp, st.cam_T_target, opts.formulation, opts.setup,
                                         fopts.robot_inverse, fopts.camera_inverse)
    if check.suspicious and not fopts.accept_convention:
        raise ToolError(f"{st.robot.path}, {st.camera.path}: {check.message}; nothing written: rerun with that "
                        "option if a file holds the inverse poses, or pass `accept_convention=True` to keep the "
                        "poses as given")
    changes: dict[str, Any] = {"camera_covariances": st.camera_covariances}
    if len(st.base_T_tcp) < PROGRESS_FROM:
        changes["progress"] = None  # quick: no display
    try:
        calibration = dataclasses.replace(opts, **changes)  # the covariances checked with the other options
        B, C = check_stations(st.base_T_tcp, st.cam_T_target, calibration)
        result = run(B, C, calibration)
    except ValueError as exc:
        raise ToolError(f"{st.robot.path}, {st.camera.path}: {name_stations(str(exc), st)}") from None
    conv = [f"{check.message} (kept as given: `accept_convention=True`)"] if check.suspicious else []
    return payload_of(result, st, warnings + conv, check.fits, recorded_options(opts, fopts)), result, st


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


def verify_files(result_path: str, robot_path: str, camera_path: str, files: FileOptions | None = None,
                 worst: int = 5, **settings: Any) -> dict[str, Any]:
    """Predict ``base_T_tcp`` at further stations from a saved result; statistics of theta and O_tra.

    Args:
        result_path: a result file of :func:`calibrate_files` (or ``demo --json``).
        robot_path: the robot pose file of the further stations.
        camera_path: the camera pose file of the further stations.
        files: how the files are read and paired (:class:`~gtsam_handeye.files.stations.FileOptions`).
        worst: how many of the worst stations to list.
        **settings: fields of :class:`~gtsam_handeye.files.stations.FileOptions` (they replace those of
            ``files``), e.g. ``units="mm"``.

    Returns:
        ``{"stations", "theta_deg": {rms, mean, max}, "o_tra_mm": {...}, "worst": [...], "per_station": [...],
        "calibration_sigmas": {...}, "ratio_to_calibration": {...}}``.
    """
    fopts = _file_options(files, settings, "verify_files")
    saved = load_result(result_path)
    st = strided(load_stations(robot_path, camera_path, fopts.units, fopts.robot_inverse, fopts.camera_inverse,
                               fopts.tolerance, fopts.interpolate), fopts.stride)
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
    check_readable(path)
    try:
        is_file = p.is_file()
    except OSError as exc:
        raise ToolError(cannot_read(exc, path)) from None
    if not is_file:
        raise ToolError(f"{p}: no such file: pass a result file written by calibrate_files")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ToolError(cannot_read(exc, path)) from None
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
