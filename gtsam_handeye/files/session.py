"""The file-based calibration tool behind ``gtsam-handeye calibrate`` and ``gtsam-handeye verify``.

    calibrate ROBOT CAMERA -> result (JSON / YAML), report (PNG), text or --json on stdout
    verify RESULT ROBOT CAMERA -> prediction errors of further stations (the paper's Table I check)

ROBOT holds ``base_T_tcp`` per station (the robot's tool flange in its base), CAMERA ``cam_T_target``
per station (the target in the camera, what PnP returns), in any format of :mod:`gtsam_handeye.io`.
Bad input raises :class:`ToolError` with one line naming the file, the row and what to do; the command
layer turns it into ``error: ...`` on stderr and exit status 2. Nothing is written unless everything
succeeded, and nothing existing is overwritten without ``force``.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import gtsam
import numpy as np

from .. import __version__

from . import diagnostics, io
from ..calibration import CalibrationResult, calibrate
from ..factors import fixed_T_mounted
from ..poses import matrix_to_quat_xyzw, se3_inv, to_matrix
from ..residuals import metric_errors, predict_base_T_tcp
from ..validation import as_pose_stack, check_station_pair

DEG = 180.0 / np.pi
MM = 1000.0
#: A station is flagged as an outlier when theta or O_tra exceeds this many estimated sigmas.
OUTLIER_SIGMAS = 3.0
#: Show progress on stderr from this many stations on.
PROGRESS_FROM = 200

FRAME_NAMES = {"eye_in_hand": ("tcp_T_cam", "base_T_target"), "eye_to_hand": ("tcp_T_target", "base_T_cam")}
CONVENTION = ("a_T_b is the pose of frame b in frame a: p_a = a_T_b @ p_b, metres; "
              "eye-in-hand: base_T_tcp[i] @ tcp_T_cam = base_T_target @ inv(cam_T_target[i])")


class ToolError(ValueError):
    """A user-facing error: one line, naming the file, the row and what to do."""


@dataclass(frozen=True)
class Stations:
    """Paired, checked stations read from two files."""

    base_T_tcp: np.ndarray  # (N, 4, 4) in the library's convention (after any --*-inverse)
    cam_T_target: np.ndarray  # (N, 4, 4)
    robot: io.PoseTable
    camera: io.PoseTable
    robot_rows: list[int]
    camera_rows: list[int]
    pairing: dict


def load_stations(robot_path: str, camera_path: str, units: str = "m", robot_inverse: bool = False,
                  camera_inverse: bool = False, tolerance_s: float = 0.01, interpolate: bool = False) -> Stations:
    """Read, pair and check the two files (see the module docstring); raise :class:`ToolError`."""
    try:
        robot = io.read_poses(robot_path, units)
        camera = io.read_poses(camera_path, units)
        B, C, pairing = io.pair_by_stamp(robot, camera, tolerance_s, interpolate)
    except (io.InputError, io.OutputError) as exc:
        raise ToolError(str(exc)) from None
    robot_rows, camera_rows = _paired_rows(robot, camera, pairing, len(B))
    try:
        B = as_pose_stack(B, robot.path, [f"row {r}" for r in robot_rows])
        C = as_pose_stack(C, camera.path, [f"row {r}" for r in camera_rows])
        check_station_pair(B, C)
    except ValueError as exc:
        raise ToolError(f"{robot.path}, {camera.path}: {exc}" if "stations" in str(exc) else str(exc)) from None
    if robot_inverse:
        B = se3_inv(B)
    if camera_inverse:
        C = se3_inv(C)
    return Stations(B, C, robot, camera, robot_rows, camera_rows, pairing)


def _paired_rows(robot: io.PoseTable, camera: io.PoseTable, pairing: dict, n: int) -> tuple[list, list]:
    """Source rows of each paired station (robot, camera); an interpolated robot pose has [before, after]."""
    return list(pairing.get("robot_rows") or robot.rows[:n]), list(pairing.get("camera_rows") or camera.rows[:n])


def check_output(path: Optional[str], force: bool) -> Optional[Path]:
    """Fail early (before any work) for an output whose folder is missing or that exists without ``force``."""
    if path is None:
        return None
    p = Path(path)
    if not p.parent.exists() or not p.parent.is_dir():
        raise ToolError(f"{p}: the folder {p.parent} does not exist: create it first or choose another path")
    if p.exists() and not force:
        raise ToolError(f"{p} exists: pass --force to overwrite it, or choose another name")
    return p


def pose_entry(name: str, pose: gtsam.Pose3, covariance: np.ndarray) -> dict:
    """A pose in every form a user may need: matrix, translation, quaternion (xyzw), RPY, 1-sigma, covariance."""
    T = to_matrix(pose)
    std = np.sqrt(np.diag(covariance))
    rpy = np.asarray(pose.rotation().rpy())
    return {
        "name": name,
        "matrix": T.tolist(),
        "translation_m": T[:3, 3].tolist(),
        "quaternion_xyzw": matrix_to_quat_xyzw(T[:3, :3]).tolist(),
        "rpy_deg": (rpy * DEG).tolist(),
        "rpy_convention": "roll, pitch, yaw about x, y, z: R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (as ROS)",
        "std": {"rotation_deg": (std[:3] * DEG).tolist(), "translation_mm": (std[3:] * MM).tolist()},
        "covariance": np.asarray(covariance).tolist(),
        "covariance_convention": "GTSAM Pose3 tangent, right perturbation T @ Exp(xi), xi = [rot x, y, z (rad); "
                                 "trans x, y, z (m)]",
    }


def outlier_mask(result: CalibrationResult) -> np.ndarray:
    """Stations (motions) whose theta or O_tra exceeds :data:`OUTLIER_SIGMAS` estimated sigmas."""
    e = result.residuals
    return (e[:, 0] > OUTLIER_SIGMAS * result.sigma_rot) | (e[:, 1] > OUTLIER_SIGMAS * result.sigma_tra)


def _residual_rows(result: CalibrationResult, st: Stations, outliers: np.ndarray) -> list[dict]:
    rows = []
    for k, ((theta, o_tra), bad) in enumerate(zip(result.residuals, outliers)):
        if result.motion_pairs:
            i, j = result.motion_pairs[k]
            where = {"motion": [i, j], "robot_rows": [st.robot_rows[i], st.robot_rows[j]],
                     "camera_rows": [st.camera_rows[i], st.camera_rows[j]]}
        else:
            where = {"station": k, "robot_row": st.robot_rows[k], "camera_row": st.camera_rows[k]}
        rows.append({**where, "theta_deg": float(theta * DEG), "o_tra_mm": float(o_tra * MM), "outlier": bool(bad)})
    return rows


def calibrate_files(
    robot_path: str,
    camera_path: str,
    formulation: str = "AX=ZB",
    setup: str = "eye_in_hand",
    units: str = "m",
    robust: Optional[str] = None,
    robot_inverse: bool = False,
    camera_inverse: bool = False,
    tolerance_s: float = 0.01,
    interpolate: bool = False,
    pairs: str = "consecutive",
    progress: Optional[Callable] = None,
) -> tuple[dict, CalibrationResult, Stations, np.ndarray]:
    """Calibrate from two files; return the result payload (JSON-ready), the result, the stations, outliers.

    Raises:
        ToolError: any problem with the input, as one line naming file, row and remedy.
    """
    st = load_stations(robot_path, camera_path, units, robot_inverse, camera_inverse, tolerance_s, interpolate)
    warnings = diagnostics.unit_warnings(st.base_T_tcp, st.cam_T_target, st.robot.path, st.camera.path)
    warnings += diagnostics.data_warnings(st.base_T_tcp)
    if len(st.base_T_tcp) < PROGRESS_FROM:
        progress = None  # quick: no display
    try:
        result = calibrate(st.base_T_tcp, st.cam_T_target, formulation=formulation, setup=setup, robust=robust,
                           pairs=pairs, progress=progress)
    except ValueError as exc:
        raise ToolError(f"{st.robot.path}, {st.camera.path}: {exc}") from None
    rms = np.sqrt(np.mean(result.residuals**2, axis=0))
    conv, fits = diagnostics.convention_warnings(st.base_T_tcp, st.cam_T_target, formulation, setup, tuple(rms))
    warnings += result.warnings + conv
    outliers = outlier_mask(result)
    if outliers.any():
        unit = "motions" if result.motion_pairs else "stations"
        warnings.append(f"{int(outliers.sum())} {unit} exceed {OUTLIER_SIGMAS:g} sigma (flagged 'outlier'); "
                        "check them, or try --robust cauchy")
    names = FRAME_NAMES[setup]
    payload = {
        "tool": f"gtsam-handeye {__version__}",
        "convention": CONVENTION,
        "hand_eye": pose_entry(names[0], result.hand_eye, result.covariance_hand_eye),
        "robot_world": pose_entry(names[1], result.robot_world, result.covariance_robot_world),
        "robot_noise": {"sigma_rot_deg": result.sigma_rot * DEG, "sigma_tra_mm": result.sigma_tra * MM,
                        "estimated": True},
        "residuals": _residual_rows(result, st, outliers),
        "outlier_threshold": {"theta_deg": OUTLIER_SIGMAS * result.sigma_rot * DEG,
                              "o_tra_mm": OUTLIER_SIGMAS * result.sigma_tra * MM},
        "weighting_history": [{"round": r.index, "sigma_rot_deg": r.sigma_rot * DEG, "sigma_tra_mm": r.sigma_tra * MM,
                               "ratio_mm_per_deg": r.ratio * MM / DEG, "iterations": r.iterations}
                              for r in result.weighting_history],
        "inputs": {
            "robot": {"path": st.robot.path, "format": st.robot.format, "poses": len(st.robot.poses)},
            "camera": {"path": st.camera.path, "format": st.camera.format, "poses": len(st.camera.poses)},
            "pairing": {k: v for k, v in st.pairing.items() if k not in ("robot_rows", "camera_rows")},
            "stations": len(st.base_T_tcp),
        },
        "options": {"formulation": formulation, "setup": setup, "units": units, "robust": robust,
                    "robot_inverse": robot_inverse, "camera_inverse": camera_inverse, "pairs": pairs,
                    "tolerance_s": tolerance_s, "interpolate": interpolate},
        "convention_check": fits,
        "initializer": result.initializer,
        "converged": result.converged,
        "warnings": warnings,
    }
    return payload, result, st, outliers


def write_png_atomic(path: Path, draw: Callable[[Path], None], force: bool) -> None:
    """Draw into a temporary file beside ``path`` and move it into place (never a half-written PNG)."""
    check_output(str(path), force)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        draw(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def format_calibration(payload: dict) -> str:
    """The human-readable summary printed by ``calibrate`` (degrees and millimetres)."""
    pairing, inputs = payload["inputs"]["pairing"], payload["inputs"]
    how = {"nearest": "by nearest stamp", "interpolated": "by stamp, robot poses interpolated",
           "index": "by order"}.get(pairing.get("mode"), pairing.get("mode"))
    lines = [f"{inputs['stations']} stations: {inputs['robot']['path']} ({inputs['robot']['format']}) and "
             f"{inputs['camera']['path']} ({inputs['camera']['format']}), paired {how}"
             + (f" (max |dt| {pairing['max_dt_s'] * 1e3:.1f} ms)" if pairing.get("max_dt_s") is not None else "")
             + (f", {len(pairing['unpaired_camera'])} camera poses unpaired" if pairing.get("unpaired_camera") else "")]
    for key in ("hand_eye", "robot_world"):
        e = payload[key]
        t, s = np.array(e["translation_m"]) * MM, e["std"]
        lines.append(f"{key.replace('_', '-')} {e['name']}:")
        lines.append("  translation [mm]  " + "  ".join(f"{v:10.3f}" for v in t)
                     + "   1-sigma " + " ".join(f"{v:.3f}" for v in s["translation_mm"]))
        lines.append("  rpy [deg]         " + "  ".join(f"{v:10.4f}" for v in e["rpy_deg"])
                     + "   1-sigma " + " ".join(f"{v:.4f}" for v in s["rotation_deg"]))
        lines.append("  quaternion xyzw   " + "  ".join(f"{v:10.6f}" for v in e["quaternion_xyzw"]))
    n = payload["robot_noise"]
    lines.append(f"robot noise (estimated): sigma_rot {n['sigma_rot_deg']:.4f} deg, sigma_tra {n['sigma_tra_mm']:.4f} mm")
    lines.append("residuals:            theta [deg]  O_tra [mm]")
    for r in payload["residuals"]:
        tag = f"motion {r['motion'][0]}-{r['motion'][1]}" if "motion" in r else \
            f"station {r['station']} (rows {r['robot_row']}/{r['camera_row']})"
        lines.append(f"  {tag:<26} {r['theta_deg']:9.4f}  {r['o_tra_mm']:10.4f}{'   OUTLIER' if r['outlier'] else ''}")
    return "\n".join(lines)


def verify_files(result_path: str, robot_path: str, camera_path: str, units: str = "m",
                 robot_inverse: bool = False, camera_inverse: bool = False, tolerance_s: float = 0.01,
                 interpolate: bool = False, worst: int = 5) -> dict:
    """Predict ``base_T_tcp`` at further stations from a saved result; statistics of theta and O_tra.

    Returns:
        ``{"stations", "theta_deg": {rms, mean, max}, "o_tra_mm": {...}, "worst": [...], "per_station": [...],
        "calibration_sigmas": {...}, "ratio_to_calibration": {...}}``.
    """
    saved = load_result(result_path)
    st = load_stations(robot_path, camera_path, units, robot_inverse, camera_inverse, tolerance_s, interpolate)
    S = fixed_T_mounted(st.cam_T_target, saved["setup"])
    P = predict_base_T_tcp(saved["hand_eye"], saved["robot_world"], S)
    e = metric_errors(P, st.base_T_tcp)
    theta, o_tra = e[:, 0] * DEG, e[:, 1] * MM
    stats = lambda v: {"rms": float(np.sqrt(np.mean(v**2))), "mean": float(np.mean(v)), "max": float(np.max(v))}  # noqa: E731
    per = [{"station": k, "robot_row": st.robot_rows[k], "camera_row": st.camera_rows[k],
            "theta_deg": float(theta[k]), "o_tra_mm": float(o_tra[k])} for k in range(len(e))]
    score = e[:, 0] / saved["sigma_rot"] + e[:, 1] / saved["sigma_tra"]
    out = {"result": str(result_path), "robot": st.robot.path, "camera": st.camera.path, "stations": len(e),
           "theta_deg": stats(theta), "o_tra_mm": stats(o_tra),
           "worst": [per[k] for k in np.argsort(-score)[:worst]], "per_station": per,
           "calibration_sigmas": {"sigma_rot_deg": saved["sigma_rot"] * DEG, "sigma_tra_mm": saved["sigma_tra"] * MM}}
    out["ratio_to_calibration"] = {"theta": out["theta_deg"]["rms"] / (saved["sigma_rot"] * DEG),
                                   "o_tra": out["o_tra_mm"]["rms"] / (saved["sigma_tra"] * MM)}
    return out


def load_result(path: str) -> dict:
    """Read a result written by ``calibrate`` (JSON or YAML): hand-eye, robot-world, setup, sigmas."""
    p = Path(path)
    if not p.is_file():
        raise ToolError(f"{p}: no such file: pass the result written by 'gtsam-handeye calibrate -o'")
    try:
        text = p.read_text()
        if p.suffix.lower() in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
        setup = data["options"]["setup"]
        X = np.array(data["hand_eye"]["matrix"], dtype=float)
        Z = np.array(data["robot_world"]["matrix"], dtype=float)
        sr, stra = data["robot_noise"]["sigma_rot_deg"] / DEG, data["robot_noise"]["sigma_tra_mm"] / MM
    except Exception as exc:  # noqa: BLE001 - any malformed file is the same user error
        raise ToolError(f"{p}: not a result of 'gtsam-handeye calibrate' ({type(exc).__name__}: {exc})") from None
    for name, T in (("hand_eye", X), ("robot_world", Z)):
        try:
            as_pose_stack(T[None], f"{p}: {name}")
        except ValueError as exc:
            raise ToolError(str(exc)) from None
    return {"setup": setup, "hand_eye": X, "robot_world": Z, "sigma_rot": sr, "sigma_tra": stra}


def format_verification(v: dict) -> str:
    """The human-readable summary printed by ``verify``."""
    lines = [f"{v['stations']} verification stations ({v['robot']}, {v['camera']}) predicted from {v['result']}:",
             f"  theta [deg]  rms {v['theta_deg']['rms']:.4f}  mean {v['theta_deg']['mean']:.4f}  max {v['theta_deg']['max']:.4f}",
             f"  O_tra [mm]   rms {v['o_tra_mm']['rms']:.4f}  mean {v['o_tra_mm']['mean']:.4f}  max {v['o_tra_mm']['max']:.4f}",
             f"  vs the calibration's robot noise ({v['calibration_sigmas']['sigma_rot_deg']:.4f} deg, "
             f"{v['calibration_sigmas']['sigma_tra_mm']:.4f} mm): {v['ratio_to_calibration']['theta']:.2f}x, "
             f"{v['ratio_to_calibration']['o_tra']:.2f}x",
             "  worst stations:"]
    for w in v["worst"]:
        lines.append(f"    station {w['station']} (rows {w['robot_row']}/{w['camera_row']}): "
                     f"{w['theta_deg']:.4f} deg, {w['o_tra_mm']:.4f} mm")
    return "\n".join(lines)


class Progress:
    """A one-line display of the weighting rounds on stderr, for long calibrations."""

    def __init__(self, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.used = False

    def __call__(self, rnd) -> None:
        self.used = True
        self.stream.write(f"\rcalibrating: weighting round {rnd.index} (ratio {rnd.ratio * MM / DEG:.3f} mm/deg)  ")
        self.stream.flush()

    def done(self) -> None:
        """End the line, if anything was shown."""
        if self.used:
            self.stream.write("\n")
            self.stream.flush()
