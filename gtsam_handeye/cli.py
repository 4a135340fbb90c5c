"""The ``gtsam-handeye`` command::

    gtsam-handeye demo [--formulation AX=ZB|AX=XB] [--robust huber|cauchy] [--json]
    gtsam-handeye paper [--trials N] [--ratios K] [--out DIR] [--json FILE] [--seed S] [--workers W]
    gtsam-handeye calibrate ROBOT CAMERA [-o OUT.json] [--formulation ...] [--setup ...] [--units m|mm]
                            [--robust none|auto|huber|cauchy] [--camera-covariances COV] [--report REPORT.png]
                            [--scale metric|estimate] [--time-offset estimate|SECONDS] [--max-offset SECONDS]
                            [--stride K] [--force] [--json] [-q]
    gtsam-handeye verify RESULT.json ROBOT CAMERA [--stride K] [--json]

``paper`` regenerates the paper's figures and tables (:mod:`gtsam_handeye.paper.reproduction`).
``demo`` calibrates the sample data shipped with the package (18 stations of the paper's set-up, see
:mod:`gtsam_handeye.paper.sample_data`) and prints the result, its 1-sigma uncertainty, the automatic
weighting rounds and the per-station residuals in degrees and millimetres, next to the known truth.

Errors are one line on stderr, ``error: <file/row/option>: what is wrong: what to do``, and nothing is
written: bad input, options or outputs exit with status 2 (argument errors too, ``...: see gtsam-handeye
COMMAND --help``), any other failure with status 1 (a bug: ``error: internal error: TYPE: message: please
report this``; ``GTSAM_HANDEYE_DEBUG=1`` shows its traceback). numpy's floating-point warnings are silenced
inside a command (the input checks name what is wrong with the data) unless debugging.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import re
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from gtsam_handeye.conventions import DEG, MM
from gtsam_handeye.geometry.poses import pose_difference
from gtsam_handeye.paper.sample_data import load_sample
from gtsam_handeye.pipeline.calibration import (
    FORMULATIONS,
    NOISE_MODELS,
    SCALES,
    calibrate,
)
from gtsam_handeye.results import format_result


def demo(args: argparse.Namespace) -> int:
    """Calibrate the shipped sample and print the report (or JSON with ``--json``)."""
    sample = load_sample()
    result = calibrate(sample.base_T_tcp, sample.cam_T_target, formulation=args.formulation, robust=args.robust,
                       noise=args.noise)
    err_x = pose_difference(result.hand_eye, sample.tcp_T_cam)
    err_z = pose_difference(result.robot_world, sample.base_T_target)
    if args.json:
        out = result.to_dict()
        out["error_vs_truth"] = {"hand_eye_deg_mm": [err_x[0] * DEG, err_x[1] * MM],
                                 "robot_world_deg_mm": [err_z[0] * DEG, err_z[1] * MM]}
        json.dump(out, sys.stdout, indent=2)
        print()
        return 0
    print(f"sample data: {len(sample.base_T_tcp)} stations of the paper's set-up, robot noise "
          f"{sample.sigma_rot_rad * DEG:.2f} deg / {sample.sigma_tra_m * MM:.2f} mm (noise model #1)\n")
    print(format_result(result))
    print("\nerror vs the known truth:")
    print(f"  hand-eye     {err_x[0] * DEG:.4f} deg  {err_x[1] * MM:.4f} mm")
    print(f"  robot-world  {err_z[0] * DEG:.4f} deg  {err_z[1] * MM:.4f} mm")
    return 0


def paper_command(args: argparse.Namespace) -> int:
    """Run the paper reproduction; print the headline numbers and the checks."""
    from gtsam_handeye.paper import montecarlo, reproduction

    out, json_path = Path(args.out), Path(args.json) if args.json else None
    try:
        reproduction.check_options(args.trials, args.ratios, out, json_path, args.workers)
    except ValueError as exc:
        print(f"error: {cli_flags(str(exc))}", file=sys.stderr)
        return 2
    report = reproduction.run_paper(
        trials=args.trials, ratios=args.ratios, out=out, json_path=json_path, seed=args.seed, workers=args.workers,
        opencv=not args.no_opencv, progress=None if args.quiet else montecarlo.progress_bar,
        log=(lambda _m: None) if args.quiet else (lambda m: print(m, file=sys.stderr)),
    )
    print(reproduction.format_report(report))
    print(f"wrote figures, tables and {args.json or out / 'paper.json'} to {args.out}/")
    return 0


CONVENTIONS_HELP = """\
conventions (a_T_b = pose of frame b in frame a, p_a = a_T_b @ p_b, metres):
  ROBOT   base_T_tcp per station: the tool flange in the robot base, as the controller reports it
          (ROS tf: lookup_transform(base, tool0); OpenCV: R_gripper2base, t_gripper2base).
          If your file holds the base in the flange (tcp_T_base, OpenCV's base2gripper), pass --robot-inverse.
  CAMERA  cam_T_target per station: the target in the camera, what solvePnP returns
          (OpenCV: R_target2cam / rvec,tvec; ViSP: cPo; ROS tf: lookup_transform(camera, target)).
          If your file holds the camera in the target (target_T_cam, ViSP oPc), pass --camera-inverse.
  Quaternions are read by column name (qx,qy,qz,qw in any order); rotation vectors rx,ry,rz in radians.
  Eye-to-hand (camera fixed, target on the flange): --setup eye_to_hand, same two files.
file formats: .csv (header), .json/.yaml (list of 4x4), .npy (N,4,4), .tum/.txt (TUM), ViSP pose_*.yaml
  (a folder or a glob). Time-stamped files are paired by stamp (nearest within --tolerance, or --interpolate).
exit status: 0 ok, 2 bad input (one line 'error: ...' on stderr, nothing written), 1 a failure that is not
  the input's (one line 'error: ...'; set GTSAM_HANDEYE_DEBUG=1 for the traceback of an internal error).
stations are numbered from 1 in the text ("station 3 (robot row 4, camera row 4)": the rows of the two files);
  the JSON's "station" is the 0-based index, its "robot_row" / "camera_row" the rows."""

#: The epilog of ``gtsam-handeye --help``: the exit statuses and the debugging switch.
MAIN_HELP = """\
exit status: 0 ok, 2 bad input or options (one line 'error: ...' on stderr, nothing written), 1 a failure
  that is not the input's, e.g. an internal error (one line 'error: internal error: ...: please report this').
environment: GTSAM_HANDEYE_DEBUG=1 shows the traceback of an internal error, and numpy's floating-point
  warnings (silenced otherwise: the input checks say what is wrong with the data)."""

COVARIANCES_HELP = """\
camera covariances (--camera-covariances COV; AX=ZB, not --noise paper): one 6x6 covariance per CAMERA pose
  (matched by stamp if COV has a stamp column, else in order), of cam_T_target_meas = Exp(e) @ cam_T_target,
  e in the camera axes, rotation first [rad; m, or mm with --units mm]:
  .csv with std_rx,std_ry,std_rz,std_tx,std_ty,std_tz (diagonal) or c11,c12,...,c66 (upper triangle), optional
  stamp; .npy (N,6,6); .json/.yaml {"covariances": [6x6, ...]}. With --camera-inverse COV refers to the file's
  target_T_cam (e in the target axes) and is transformed: Ad(inv(P)) C Ad(inv(P))^T."""


NOISE_HELP = ("noise model: 'auto' (default: a Gaussian model of the robot's errors in its two frames, with the "
              "camera's errors, symmetric about the tool or optical axis, about the target or per axis when the data "
              "support it: the lowest BIC), 'paper' (the paper's metric and weighting as published), or one model "
              "by name: 'isotropic', 'tool', 'camera', 'target', 'sight', 'planar', 'axial', 'anisotropic'")

#: The flag of each keyword argument that library messages name in backticks (`force=True`, `robust='cauchy'`).
CLI_FLAGS = {"force": "--force", "robot_inverse": "--robot-inverse", "camera_inverse": "--camera-inverse",
             "robust": "--robust", "noise": "--noise", "units": "--units", "tolerance_s": "--tolerance",
             "interpolate": "--interpolate", "stride": "--stride", "scale": "--scale", "time_offset": "--time-offset",
             "max_offset": "--max-offset", "setup": "--setup", "formulation": "--formulation", "pairs": "--pairs",
             "camera_covariances_path": "--camera-covariances", "camera_covariances": "--camera-covariances",
             "accept_convention": "--accept-convention",
             "trials": "--trials", "ratios": "--ratios", "workers": "--workers", "out": "--out", "json_path": "--json"}
#: Set to 1 for tracebacks of internal errors and numpy's floating-point warnings.
DEBUG_ENV = "GTSAM_HANDEYE_DEBUG"
_API_OPTION = re.compile(r"`(\w+)=([^`]*)`")


def cli_flags(message: str) -> str:
    """A library message with its API options as this command's flags.

    `force=True` -> --force, `robust='cauchy'` -> --robust cauchy, `robust=None` -> --robust none,
    `tolerance_s=...` -> --tolerance; options without a flag (see :data:`CLI_FLAGS`) are left as they are.
    """

    def flag(m: re.Match[str]) -> str:
        name, value = m.group(1), m.group(2).strip("'\"")
        if name not in CLI_FLAGS:
            return m.group(0)
        if value in ("True", "..."):
            return CLI_FLAGS[name]
        return f"{CLI_FLAGS[name]} {'none' if value == 'None' else value}"

    return _API_OPTION.sub(flag, message)


def _tool_error(func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Run a file command; bad input -> 'error: ...' on stderr and exit status 2, no traceback."""

    def run(args: argparse.Namespace) -> int:
        from gtsam_handeye.files.errors import ToolError

        try:
            return func(args)
        except ToolError as exc:
            print(f"error: {cli_flags(str(exc))}", file=sys.stderr)
            return 2

    return run


def _warn(messages: Sequence[str]) -> None:
    """Print each warning as ``warning: ...`` on stderr, its API options as flags."""
    for w in messages:
        print(f"warning: {cli_flags(w)}", file=sys.stderr)


@_tool_error
def calibrate_command(args: argparse.Namespace) -> int:
    """Calibrate from two files, write the result / report (all or nothing), print the summary.

    Every output is checked before the calibration (folder, name, force, distinct); both are written to
    temporary files and moved into place only when both are complete (:func:`~.files.atomic.write_all`).
    """
    from gtsam_handeye.files import atomic, errors, report

    # The readers' warnings come back in the result's warnings (printed once, below): not via the log.
    logging.getLogger("gtsam_handeye.files").addHandler(logging.NullHandler())
    from gtsam_handeye.files import session as tool

    out, png = tool.check_outputs([("-o", args.output), ("--report", args.report)], args.force,
                                  inputs=[args.robot, args.camera, args.camera_covariances])
    progress = None if args.quiet or args.json else tool.Progress()
    payload, result, st = tool.calibrate_files(
        args.robot, args.camera, formulation=args.formulation, setup=args.setup, noise=args.noise,
        robust=_robust(args.robust), pairs=args.pairs, scale=args.scale, time_offset=args.time_offset,
        max_offset=args.max_offset, progress=progress, **_files(args),
        camera_covariances_path=args.camera_covariances, accept_convention=args.accept_convention)
    if progress:
        progress.done()
    payload["warnings"] = [cli_flags(w) for w in payload["warnings"]]
    items: list[tuple[Path, Callable[[Path], object]]] = []
    if out is not None:
        data = atomic.result_text(out, payload).encode("utf-8")
        items.append((out, lambda tmp: tmp.write_bytes(data)))
    if png is not None:
        items.append((png, lambda tmp: report.write_report(tmp, result, st.base_T_tcp, st.cam_T_target,
                                                           result.outliers)))
    try:
        atomic.write_all(items, args.force)
    except errors.OutputError as exc:
        raise tool.ToolError(str(exc)) from None
    except FileExistsError as exc:
        raise tool.ToolError(f"{exc}, or choose another name") from None
    except OSError as exc:
        where = exc.filename or ", ".join(str(p) for p, _ in items)
        raise tool.ToolError(f"{where}: cannot write it ({exc.strerror or exc}): check the free space and the "
                             "folder's permissions (nothing was written)") from None
    _warn(payload["warnings"])
    if args.json:
        print(json.dumps(payload, indent=2))
    else:
        print(tool.format_calibration(payload, result, st))
        for path in (out, png):
            if path is not None:
                print(f"wrote {path}")
    return 0


@_tool_error
def verify_command(args: argparse.Namespace) -> int:
    """Predict further stations from a saved result and report the errors."""
    from gtsam_handeye.files import session as tool

    v = tool.verify_files(args.result, args.robot, args.camera, **_files(args))
    print(json.dumps(v, indent=2) if args.json else tool.format_verification(v))
    return 0


def _robust(name: str | None) -> str | None:
    """``--robust``: None (default) and "none" are no outlier handling, the others the library's names."""
    return None if name in (None, "none") else name


def _files(args: argparse.Namespace) -> dict[str, Any]:
    """The reading and pairing options of ``calibrate`` and ``verify`` (:class:`~.files.stations.FileOptions`)."""
    return {"units": args.units, "robot_inverse": args.robot_inverse, "camera_inverse": args.camera_inverse,
            "tolerance_s": args.tolerance, "interpolate": args.interpolate, "stride": args.stride}


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are the tool's one line: ``error: ...: see PROG --help``, status 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``error: {message}: see {prog} --help`` on stderr and exit with status 2 (no usage block)."""
        self.exit(2, f"error: {message}: see {self.prog} --help\n")


def _positive_seconds(text: str) -> float:
    """A ``--tolerance`` value: a positive, finite number of seconds."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds: give e.g. 0.01") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive, finite number of seconds: give the largest "
                                         "stamp difference of one station's robot and camera poses, e.g. 0.01")
    return value


def _positive_seconds_of(what: str) -> Callable[[str], float]:
    """A positive, finite number of seconds: ``what`` says what it is."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds ({what}): give e.g. 1.0") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"{text!r} is not a positive, finite number of seconds ({what})")
        return value

    parse.__name__ = "seconds"
    return parse


def _int_at_least(low: int, what: str) -> Callable[[str], int]:
    """An integer option's type: at least ``low``; ``what`` says what the number counts."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of {what}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} {what}: give {low} or more")
        return value

    parse.__name__ = f"int>={low}"
    return parse


def _time_offset(text: str) -> str | float:
    """``--time-offset``: "estimate" or a finite number of seconds."""
    if text == "estimate":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'estimate' or seconds (e.g. 0.05), got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds, got {text!r}")
    return value


def _file_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--units", choices=("m", "mm"), default="m", help="translation unit of both files (default m)")
    p.add_argument("--robot-inverse", action="store_true", help="ROBOT holds tcp_T_base (inverted): invert it")
    p.add_argument("--camera-inverse", action="store_true", help="CAMERA holds target_T_cam (inverted): invert it")
    p.add_argument("--tolerance", type=_positive_seconds, default=None,
                   help="stamp pairing tolerance [s], positive (default 0.01; not with --time-offset)")
    p.add_argument("--interpolate", action="store_true",
                   help="interpolate robot poses at the camera stamps (not with --time-offset)")
    p.add_argument("--stride", metavar="K", type=_int_at_least(1, "stations"), default=1,
                   help="use every K-th station (with --time-offset every K-th camera frame; default 1: all)")
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="gtsam-handeye",
        description="Optimal hand-eye calibration (Strobl & Hirzinger 2006) with GTSAM.",
        epilog=MAIN_HELP, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="calibrate the shipped sample data set and print the result")
    p.add_argument("--formulation", choices=("AX=ZB", "AX=XB"), default="AX=ZB")
    p.add_argument("--robust", choices=("huber", "cauchy"), default=None)
    p.add_argument("--noise", choices=NOISE_MODELS, default="auto", help=NOISE_HELP)
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    p.set_defaults(func=demo)
    p = sub.add_parser("paper", help="regenerate the paper's Monte Carlo figures and Table I")
    p.add_argument("--trials", type=_int_at_least(1, "trials"), default=100,
                   help="Monte Carlo runs per noise model (default 100)")
    p.add_argument("--ratios", type=_int_at_least(0, "ratios"), default=21,
                   help="weighting ratios of the sweeps (default 21); 0 skips the sweeps")
    p.add_argument("--out", default="paper_out", help="output folder (default paper_out)")
    p.add_argument("--json", default=None, help="JSON report file (default OUT/paper.json)")
    p.add_argument("--seed", type=int, default=0, help="first simulation seed (default 0)")
    p.add_argument("--workers", type=_int_at_least(1, "worker processes"), default=None,
                   help="processes, 1 or more (default: all cores)")
    p.add_argument("--no-opencv", action="store_true", help="leave OpenCV's methods out even if installed")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=paper_command)

    p = sub.add_parser("calibrate", help="calibrate from a robot pose file and a camera pose file",
                       description="Hand-eye calibration from files (Strobl & Hirzinger 2006, automatic weighting).",
                       epilog=CONVENTIONS_HELP + "\n" + COVARIANCES_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("robot", metavar="ROBOT", help="robot poses base_T_tcp per station")
    p.add_argument("camera", metavar="CAMERA", help="camera poses cam_T_target per station")
    p.add_argument("-o", "--output", default=None, help="result file (.json or .yaml)")
    p.add_argument("--formulation", choices=FORMULATIONS, default="AX=ZB",
                   help="AX=ZB (stations), AX=XB (motions), drift (a camera world drifting against the base, e.g. "
                        "visual odometry) or auto (chosen from the data; the result says why)")
    p.add_argument("--setup", choices=("eye_in_hand", "eye_to_hand"), default="eye_in_hand")
    p.add_argument("--robust", choices=("none", "auto", "huber", "cauchy"), default=None,
                   help="outliers: none (default: every station used as it is), auto (a consensus start and "
                        "chi-square rejection, the library's default) or a robust kernel per station (huber, cauchy)")
    p.add_argument("--scale", choices=SCALES, default="metric",
                   help="metric (CAMERA in metres) or estimate (CAMERA known up to one scale, e.g. monocular VO)")
    p.add_argument("--time-offset", metavar="estimate|SECONDS", type=_time_offset, default=None,
                   help="both files are stamped streams on different clocks: estimate the offset (camera clock minus "
                        "robot clock) or give it in seconds; every CAMERA pose is a station")
    p.add_argument("--max-offset", metavar="SECONDS", type=_positive_seconds_of("the widest offset searched"),
                   default=None, help="with --time-offset estimate: the widest offset searched [s] (default 0.5)")
    p.add_argument("--noise", choices=NOISE_MODELS, default="auto", help=NOISE_HELP)
    p.add_argument("--pairs", choices=("consecutive", "all"), default="consecutive", help="AX=XB motions")
    p.add_argument("--camera-covariances", metavar="COV", default=None,
                   help="camera pose covariances, one 6x6 per CAMERA pose (.csv, .npy, .json, .yaml; AX=ZB)")
    p.add_argument("--report", default=None, help="write a one-page PNG report")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    p.add_argument("--accept-convention", action="store_true", help="keep the poses as given if inverted fit better")
    _file_options(p)
    p.set_defaults(func=calibrate_command)

    p = sub.add_parser("verify", help="predict further stations from a saved result (the paper's Table I check)",
                       epilog=CONVENTIONS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("result", metavar="RESULT", help="result written by 'calibrate -o'")
    p.add_argument("robot", metavar="ROBOT")
    p.add_argument("camera", metavar="CAMERA")
    _file_options(p)
    p.set_defaults(func=verify_command)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; return its exit status (0 ok, 2 bad input, 1 another failure; see :data:`MAIN_HELP`)."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # name the command whose options these are not
        commands = next(a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        commands.get(args.command, parser).error(f"unrecognized arguments: {' '.join(extra)}")
    debug = os.environ.get(DEBUG_ENV, "") not in ("", "0")
    try:
        with _quiet_numerics(debug):
            return int(args.func(args))
    except KeyboardInterrupt:
        print("error: interrupted: nothing was written", file=sys.stderr)
        return 130
    except OSError as exc:
        if debug:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc}: check the path, its permissions and the free space",
              file=sys.stderr)
        return 1
    except Exception as exc:
        if debug:
            raise
        text = " ".join(str(exc).split()) or "(no message)"
        print(f"error: internal error: {type(exc).__name__}: {text}: please report this (run with "
              f"{DEBUG_ENV}=1 for the traceback)", file=sys.stderr)
        return 1


@contextlib.contextmanager
def _quiet_numerics(debug: bool) -> Iterator[None]:
    """Silence numpy's floating-point warnings (overflow, invalid values) inside a command, unless ``debug``.

    The input checks say what is wrong with data that overflow (e.g. a translation of 1e200 m); numpy's
    warnings would only print source lines before the ``error:`` line.
    """
    if debug:
        yield
        return
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


if __name__ == "__main__":
    sys.exit(main())
