"""The calibration result, its one versioned file schema, and its one text form.

Frames: see docs/frames.md. :class:`CalibrationResult` is what :func:`gtsam_handeye.calibrate` returns;
:meth:`CalibrationResult.to_dict` gives the JSON-ready dictionary (schema :data:`SCHEMA`, version
:data:`SCHEMA_VERSION`) that ``gtsam-handeye demo --json`` prints and ``calibrate -o`` writes, and
:meth:`CalibrationResult.from_dict` reads it back (extra keys, such as a file tool's ``inputs``, are
ignored). :func:`format_result` is the human-readable text of a result.

Schema, version 2 (version 1 files are read too; angles in the ``*_rad`` / ``*_deg`` fields, lengths in
``*_m`` / ``*_mm``; the SI fields are the ones read back, the others are for people)::

    schema, schema_version, tool, convention, formulation, setup,
    hand_eye, robot_world:  {name, matrix (4x4, m), translation_m, quaternion_xyzw, rpy_deg,
                             rpy_convention, std {rotation_deg, translation_mm}, covariance (6x6,
                             GTSAM tangent [rot; trans], rad and m), covariance_convention}
    robot_noise:            {sigma_rot_rad, sigma_tra_m, sigma_rot_deg, sigma_tra_mm, estimated, model,
                             components {name: sigma}, model_selection {model: BIC}}
    residuals:              [{station: k} or {motion: [i, j]}, theta_rad, o_tra_m, theta_deg, o_tra_mm,
                             outlier], one per station (AX=ZB, drift) or motion (AX=XB)
    outlier_rule:           {sigmas, theta_deg, o_tra_mm}
    weighting_history:      [{round, sigma_rot_rad, sigma_tra_m, ratio_m_per_rad, rms_theta_rad,
                             rms_tra_m, cost, iterations, sigma_rot_deg, sigma_tra_mm, ratio_mm_per_deg}]
    initializer, initial_costs, converged, warnings
    camera_scale:           {scale_m_per_unit, std (None: metric camera), estimated}           (version 2)
    time_offset:            None or {offset_s, std_s, meaning: camera clock minus robot clock}  (version 2)
    formulation_reason:     why formulation "auto" chose the formulation ("" otherwise)          (version 2)
    covariance_check:       which covariance is reported ("model" / "model+sandwich") and the station
                            sandwich's test per pose ({} when not checked)                     (optional)

Version 2 added the last three and the formulation "drift".
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import gtsam
import numpy as np

from gtsam_handeye.conventions import (
    CONVENTION,
    DEG,
    FRAME_NAMES,
    MM,
    OUTLIER_SIGMAS,
    outlier_mask,
)
from gtsam_handeye.geometry.poses import matrix_to_quat_xyzw, to_matrix, to_pose3

#: The ``"schema"`` of a result's dictionary (:meth:`CalibrationResult.to_dict`), checked when read back.
SCHEMA = "gtsam_handeye.calibration_result"
#: The formulations a result may name (those of :func:`gtsam_handeye.calibrate`).
_FORMULATIONS = ("AX=ZB", "AX=XB", "drift")
#: The number fields of a weighting_history entry.
_ROUND_NUMBERS = ("sigma_rot_rad", "sigma_tra_m", "ratio_m_per_rad", "rms_theta_rad", "rms_tra_m", "cost")
#: The ``"schema_version"`` written; :meth:`CalibrationResult.from_dict` reads every version up to it.
SCHEMA_VERSION = 2
RPY_CONVENTION = "roll, pitch, yaw about x, y, z: R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (as ROS)"
COVARIANCE_CONVENTION = (
    "GTSAM Pose3 tangent, right perturbation T @ Exp(xi), xi = [rot x, y, z (rad); trans x, y, z (m)]"
)


def tool_version() -> str:
    """``"gtsam-handeye X.Y.Z"`` from the installed package's metadata."""
    try:
        return f"gtsam-handeye {metadata.version('gtsam-handeye')}"
    except metadata.PackageNotFoundError:  # running from a source tree that was never installed
        return "gtsam-handeye (not installed)"


@dataclass(frozen=True)
class WeightingRound:
    """One round of the automatic weighting.

    Attributes:
        index: round number, 0 for the first solve.
        sigma_rot: sigma of theta used in this round's solve [rad].
        sigma_tra: sigma of O_tra used in this round's solve [m].
        ratio: ``sigma_tra / sigma_rot`` of this solve [m/rad] (Fig. 2's weighting ratio).
        rms_theta: RMS (or robust scale) of theta at this round's solution [rad]: the next sigma_rot.
        rms_tra: the same for O_tra [m]: the next sigma_tra.
        cost: the paper's cost sum_i O_i of the hand-eye factors at the solution, with this round's sigmas.
        iterations: optimizer iterations of this round (None when unknown, e.g. ISAM2).
        variances: a Gaussian noise model's re-estimated variance components by name (per-axis
            [rad^2], [m^2]; empty for the paper's metric): see :mod:`gtsam_handeye.weighting.variance`.
    """

    index: int
    sigma_rot: float
    sigma_tra: float
    ratio: float
    rms_theta: float
    rms_tra: float
    cost: float
    iterations: int | None
    variances: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class CalibrationResult:
    """The result of :func:`gtsam_handeye.calibrate`.

    Attributes:
        hand_eye: ``tcp_T_cam`` (eye-in-hand) or ``tcp_T_target`` (eye-to-hand).
        robot_world: ``base_T_target`` (eye-in-hand) or ``base_T_cam`` (eye-to-hand); for AX=XB estimated
            after the hand-eye from every station.
        sigma_rot: estimated (or the given fixed) sigma of the robot's rotation error theta [rad].
        sigma_tra: estimated (or given) sigma of the translation error O_tra [m].
        weighting_history: one :class:`WeightingRound` per solve.
        covariance_hand_eye: (6, 6) covariance of ``hand_eye`` in GTSAM's Pose3 tangent (rotation first,
            [rad, m], right perturbation), from ``gtsam.Marginals``.
        covariance_robot_world: (6, 6) likewise for ``robot_world``.
        residuals: (n, 2) ``[theta (rad), O_tra (m)]`` per station (AX=ZB) or motion (AX=XB).
        formulation: "AX=ZB", "AX=XB" or "drift" (a drifting camera world: one robot-world pose per station).
        setup: "eye_in_hand" or "eye_to_hand".
        initializer: the closed-form method the solver started from ("given" for a caller's start).
        initial_costs: the paper's cost of each closed-form candidate, with the sigmas used to rank them.
        motion_pairs: the station pairs (i, j) of the AX=XB motions (empty for AX=ZB).
        converged: whether the automatic weighting settled within its round limit.
        warnings: messages about weakly determined data.
        sigmas_estimated: whether the sigmas were estimated (automatic weighting) or given.
        noise_model: "paper" (the paper's metric and its two sigmas) or the Gaussian noise model used
            ("isotropic", "anisotropic", ...; see :mod:`gtsam_handeye.weighting.variance`).
        noise_components: the Gaussian model's sigma per variance component (per axis [rad], [m]; a scale
            for given camera covariances); empty for "paper".
        model_selection: the Bayesian information criterion of each candidate noise model tried by
            ``noise="auto"`` (the lowest was chosen); empty otherwise.
        inliers: (n,) bool per row of :attr:`residuals`: the stations (motions) the final solve used
            (all true unless the robust pipeline rejected some).
        scale: the camera's scale [m per camera unit] (1 for a metric camera, ``scale="metric"``).
        scale_std: its 1-sigma when estimated (``scale="estimate"``), else None.
        time_offset: the clock offset d = camera clock minus robot clock [s] (a frame stamped t was taken at
            robot time t - d), for stamped streams (:func:`gtsam_handeye.calibrate_streams`), else None.
        time_offset_std: its 1-sigma [s] (0 when the offset was given), else None.
        formulation_reason: why ``formulation="auto"`` chose :attr:`formulation` (empty otherwise).
        robot_world_track: (n, 4, 4) the drift model's robot-world pose at each station kept (formulation
            "drift"; ``robot_world`` is the first), else (0, 4, 4).
        station_frames: (n,) for :func:`gtsam_handeye.calibrate_streams`: the index of each station's camera
            frame in the camera stream (frames outside the robot stream are left out), else empty.
        covariance_check: the covariances against the station sandwich (AX=ZB, estimated Gaussian model; empty
            otherwise): ``"reported"`` ("model" / "model+sandwich") and per pose the test's numbers or a
            ``"reason"`` (:func:`gtsam_handeye.covariance.sandwich.station_check`).
    """

    hand_eye: gtsam.Pose3
    robot_world: gtsam.Pose3
    sigma_rot: float
    sigma_tra: float
    weighting_history: list[WeightingRound]
    covariance_hand_eye: np.ndarray
    covariance_robot_world: np.ndarray
    residuals: np.ndarray
    formulation: str
    setup: str
    initializer: str
    initial_costs: dict[str, float]
    motion_pairs: list[tuple[int, int]] = field(default_factory=list)
    converged: bool = True
    warnings: list[str] = field(default_factory=list)
    sigmas_estimated: bool = True
    noise_model: str = "paper"
    noise_components: dict[str, float] = field(default_factory=dict)
    model_selection: dict[str, float] = field(default_factory=dict)
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    scale: float = 1.0
    scale_std: float | None = None
    time_offset: float | None = None
    time_offset_std: float | None = None
    formulation_reason: str = ""
    robot_world_track: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    station_frames: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    covariance_check: dict[str, Any] = field(default_factory=dict)

    @property
    def hand_eye_std(self) -> np.ndarray:
        """1-sigma uncertainty of ``hand_eye``, (6,): rotation about x, y, z [rad], translation [m]."""
        return np.sqrt(np.diag(self.covariance_hand_eye))

    @property
    def robot_world_std(self) -> np.ndarray:
        """1-sigma uncertainty of ``robot_world``, (6,), as :attr:`hand_eye_std`."""
        return np.sqrt(np.diag(self.covariance_robot_world))

    @property
    def frame_names(self) -> tuple[str, str]:
        """The names of (hand_eye, robot_world) for this set-up, e.g. ``("tcp_T_cam", "base_T_target")``."""
        return FRAME_NAMES[self.setup]

    @property
    def outliers(self) -> np.ndarray:
        """(n,) bool: rows of :attr:`residuals` left out as outliers by the robust pipeline, or, when none
        was left out, above :data:`~gtsam_handeye.conventions.OUTLIER_SIGMAS` sigmas (to check by hand)."""
        if self.inliers.size == len(self.residuals) and not self.inliers.all():
            return ~self.inliers
        return outlier_mask(self.residuals, self.sigma_rot, self.sigma_tra)

    # ---- the file schema ----------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The result as a JSON-ready dictionary of schema :data:`SCHEMA` version :data:`SCHEMA_VERSION`."""
        names = self.frame_names
        rows = []
        for k, ((theta, o_tra), bad) in enumerate(zip(self.residuals, self.outliers)):
            where: dict[str, Any] = {"motion": list(self.motion_pairs[k])} if self.motion_pairs else {"station": k}
            used = bool(self.inliers[k]) if self.inliers.size == len(self.residuals) else True
            rows.append({**where, "theta_rad": float(theta), "o_tra_m": float(o_tra), "theta_deg": float(theta * DEG),
                         "o_tra_mm": float(o_tra * MM), "outlier": bool(bad), "inlier": used})
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "tool": tool_version(),
            "convention": CONVENTION,
            "formulation": self.formulation,
            "setup": self.setup,
            "hand_eye": pose_entry(names[0], self.hand_eye, self.covariance_hand_eye),
            "robot_world": pose_entry(names[1], self.robot_world, self.covariance_robot_world),
            "robot_noise": {"sigma_rot_rad": self.sigma_rot, "sigma_tra_m": self.sigma_tra,
                            "sigma_rot_deg": self.sigma_rot * DEG, "sigma_tra_mm": self.sigma_tra * MM,
                            "estimated": self.sigmas_estimated, "model": self.noise_model,
                            "components": dict(self.noise_components),
                            "model_selection": dict(self.model_selection)},
            "residuals": rows,
            "outlier_rule": {"sigmas": OUTLIER_SIGMAS, "theta_deg": OUTLIER_SIGMAS * self.sigma_rot * DEG,
                             "o_tra_mm": OUTLIER_SIGMAS * self.sigma_tra * MM},
            "weighting_history": [
                {"round": r.index, "sigma_rot_rad": r.sigma_rot, "sigma_tra_m": r.sigma_tra,
                 "ratio_m_per_rad": r.ratio, "rms_theta_rad": r.rms_theta, "rms_tra_m": r.rms_tra, "cost": r.cost,
                 "iterations": r.iterations, "variances": dict(r.variances), "sigma_rot_deg": r.sigma_rot * DEG,
                 "sigma_tra_mm": r.sigma_tra * MM, "ratio_mm_per_deg": r.ratio * MM / DEG}
                for r in self.weighting_history
            ],
            "initializer": self.initializer,
            "initial_costs": dict(self.initial_costs),
            "converged": self.converged,
            "warnings": list(self.warnings),
            "camera_scale": {"scale_m_per_unit": self.scale, "std": self.scale_std,
                             "estimated": self.scale_std is not None},
            "time_offset": (None if self.time_offset is None else
                            {"offset_s": self.time_offset, "std_s": self.time_offset_std,
                             "meaning": "camera clock minus robot clock"}),
            "formulation_reason": self.formulation_reason,
            "covariance_check": copy.deepcopy(self.covariance_check),  # plain floats, bools, strings
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CalibrationResult:
        """A result from :meth:`to_dict`'s dictionary (e.g. a loaded result file).

        Raises:
            ValueError: not a result of this schema, a newer schema version, or a missing / malformed
                field (the message names it).
        """
        _check_schema(data)
        where, fix = _WHERE, _FIX
        try:
            setup = data["setup"]
            if setup not in FRAME_NAMES:
                raise ValueError(f"{where}: setup must be one of {tuple(FRAME_NAMES)}, got {setup!r}: {fix}")
            if data["formulation"] not in _FORMULATIONS:
                raise ValueError(f"{where}: formulation must be one of {_FORMULATIONS}, got "
                                 f"{data['formulation']!r}: {fix}")
            noise = data["robot_noise"]
            sigma_rot, sigma_tra = _read_sigmas(noise)
            hand_eye, cov_x = _read_pose_entry(data["hand_eye"], "hand_eye")
            robot_world, cov_z = _read_pose_entry(data["robot_world"], "robot_world")
            rows = data["residuals"]
            residuals = np.array([[_number(r["theta_rad"], f"residuals[{i}].theta_rad"),
                                   _number(r["o_tra_m"], f"residuals[{i}].o_tra_m")]
                                  for i, r in enumerate(rows)]).reshape(-1, 2)
            pairs = [(int(r["motion"][0]), int(r["motion"][1])) for r in rows if "motion" in r]
            return cls(
                hand_eye=hand_eye, robot_world=robot_world, sigma_rot=sigma_rot, sigma_tra=sigma_tra,
                weighting_history=_read_history(data["weighting_history"]), covariance_hand_eye=cov_x,
                covariance_robot_world=cov_z,
                residuals=residuals, formulation=str(data["formulation"]), setup=setup,
                initializer=str(data["initializer"]),
                initial_costs={str(k): _number(v, f"initial_costs.{k}") for k, v in data["initial_costs"].items()},
                motion_pairs=pairs, converged=bool(data["converged"]), warnings=[str(w) for w in data["warnings"]],
                sigmas_estimated=bool(noise["estimated"]), noise_model=str(noise.get("model", "paper")),
                inliers=np.array([bool(r.get("inlier", True)) for r in rows], dtype=bool),
                noise_components={str(k): _number(v, f"robot_noise.components.{k}")
                                  for k, v in noise.get("components", {}).items()},
                model_selection={str(k): _number(v, f"robot_noise.model_selection.{k}")
                                 for k, v in noise.get("model_selection", {}).items()},
                **_read_extensions(data),
            )
        except KeyError as exc:
            raise ValueError(f"{where}: the field {exc} is missing: {fix}") from None
        except ValueError as exc:
            if str(exc).startswith(where):
                raise
            raise ValueError(f"{where}: {exc}: {fix}") from None
        except (TypeError, AttributeError, IndexError) as exc:
            raise ValueError(f"{where}: a field has the wrong type ({exc}): {fix}") from None


#: The prefix of every message about a malformed result dictionary, and its remedy.
_WHERE = "calibration result"
_FIX = "fix the field or recalibrate"


def _check_schema(data: Any) -> None:
    """Raise unless ``data`` is a result dictionary of a schema version this version reads."""
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise ValueError(f"not a calibration result: expected \"schema\": \"{SCHEMA}\"")
    version = data.get("schema_version")
    if not isinstance(version, int) or not 1 <= version <= SCHEMA_VERSION:
        raise ValueError(
            f"calibration result schema_version {version!r} is not supported (this version reads 1 to "
            f"{SCHEMA_VERSION}): upgrade gtsam-handeye or recalibrate"
        )


def _read_sigmas(noise: Any) -> tuple[float, float]:
    """``(sigma_rot [rad], sigma_tra [m])`` of the ``robot_noise`` entry, both positive and finite."""
    if not isinstance(noise, dict):
        raise ValueError(f"{_WHERE}: robot_noise must be a mapping with sigma_rot_rad and sigma_tra_m: {_FIX}")
    sigmas = []
    for name, unit in (("sigma_rot_rad", "rad"), ("sigma_tra_m", "m")):
        value = noise[name]
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not (ok and np.isfinite(value) and value > 0):
            raise ValueError(f"{_WHERE}: robot_noise.{name} must be a positive finite number [{unit}], "
                             f"got {value!r}: {_FIX}")
        sigmas.append(float(value))
    return sigmas[0], sigmas[1]


def _read_history(rows: Any) -> list[WeightingRound]:
    """The ``weighting_history`` entries as :class:`WeightingRound` records."""
    history = []
    for i, r in enumerate(rows):
        num = {k: _number(r[k], f"weighting_history[{i}].{k}") for k in _ROUND_NUMBERS}
        history.append(WeightingRound(
            int(r["round"]), num["sigma_rot_rad"], num["sigma_tra_m"], num["ratio_m_per_rad"],
            num["rms_theta_rad"], num["rms_tra_m"], num["cost"],
            None if r["iterations"] is None else int(r["iterations"]),
            {str(k): _number(v, f"weighting_history[{i}].variances.{k}")
             for k, v in r.get("variances", {}).items()}))
    return history


def _read_extensions(data: dict[str, Any]) -> dict[str, Any]:
    """The optional camera-scale, time-offset and formulation-reason fields of a result dictionary."""
    out: dict[str, Any] = {"formulation_reason": str(data.get("formulation_reason", ""))}
    check = data.get("covariance_check", {})
    if not isinstance(check, dict):
        raise ValueError(f"covariance_check must be a mapping, got {type(check).__name__}")
    out["covariance_check"] = dict(check)
    scale = data.get("camera_scale")
    if scale is not None:
        out["scale"] = _number(scale["scale_m_per_unit"], "camera_scale.scale_m_per_unit")
        if out["scale"] <= 0:
            raise ValueError(f"camera_scale.scale_m_per_unit must be positive, got {out['scale']}")
        if scale.get("std") is not None:
            out["scale_std"] = _number(scale["std"], "camera_scale.std")
    offset = data.get("time_offset")
    if offset is not None:
        out["time_offset"] = _number(offset["offset_s"], "time_offset.offset_s")
        out["time_offset_std"] = None if offset.get("std_s") is None else _number(offset["std_s"], "time_offset.std_s")
    return out


def pose_entry(name: str, pose: gtsam.Pose3, covariance: np.ndarray) -> dict[str, Any]:
    """A pose in every form a user may need: matrix, translation, quaternion (xyzw), RPY, 1-sigma, covariance.

    Args:
        name: the pose's frame name, e.g. "tcp_T_cam".
        pose: the pose [m].
        covariance: its (6, 6) covariance in GTSAM's tangent (rotation first) [rad, m].
    """
    T = to_matrix(pose)
    std = np.sqrt(np.diag(covariance))
    rpy = np.asarray(pose.rotation().rpy())
    return {
        "name": name,
        "matrix": T.tolist(),
        "translation_m": T[:3, 3].tolist(),
        "quaternion_xyzw": matrix_to_quat_xyzw(T[:3, :3]).tolist(),
        "rpy_deg": (rpy * DEG).tolist(),
        "rpy_convention": RPY_CONVENTION,
        "std": {"rotation_deg": (std[:3] * DEG).tolist(), "translation_mm": (std[3:] * MM).tolist()},
        "covariance": np.asarray(covariance).tolist(),
        "covariance_convention": COVARIANCE_CONVENTION,
    }


def _number(value: Any, field: str) -> float:
    """``float(value)``, or a ValueError naming the result file's ``field``."""
    if isinstance(value, bool):
        raise ValueError(f"{field} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a number, got {value!r}") from None


def _array(value: Any, field: str) -> np.ndarray:
    """``value`` as a float array, or a ValueError naming the result file's ``field``."""
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a matrix of numbers") from None


def _read_pose_entry(entry: dict[str, Any], name: str) -> tuple[gtsam.Pose3, np.ndarray]:
    """The pose and covariance of a :func:`pose_entry`, checked (a rigid 4x4, a finite 6x6)."""
    T = _array(entry["matrix"], f"{name}.matrix")
    cov = _array(entry["covariance"], f"{name}.covariance")
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{name}.matrix must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) <= 0 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise ValueError(f"{name}.matrix is not a rigid transform (rotation block not orthonormal or bad last row)")
    if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
        raise ValueError(f"{name}.covariance must be a finite 6x6 matrix, got shape {cov.shape}")
    return to_pose3(T), cov


# ---- text --------------------------------------------------------------------------------------------


def _pose_lines(title: str, pose: gtsam.Pose3, std: np.ndarray) -> list[str]:
    T = to_matrix(pose)
    rpy = np.asarray(pose.rotation().rpy()) * DEG
    return [
        f"{title}:",
        "  translation [mm]  " + "  ".join(f"{v:10.3f}" for v in T[:3, 3] * MM)
        + "   1-sigma " + " ".join(f"{v:.3f}" for v in std[3:] * MM),
        "  rpy [deg]         " + "  ".join(f"{v:10.4f}" for v in rpy)
        + "   1-sigma " + " ".join(f"{v:.4f}" for v in std[:3] * DEG),
        "  quaternion xyzw   " + "  ".join(f"{v:10.6f}" for v in matrix_to_quat_xyzw(T[:3, :3])),
    ]


#: :func:`format_result` lists at most this many stations (motions): the outliers and the largest residuals.
MAX_LISTED = 50


def _check_lines(check: dict[str, Any]) -> list[str]:
    """The report's line on which covariance is reported (:attr:`CalibrationResult.covariance_check`)."""
    tests = {k: v for k, v in check.items() if isinstance(v, dict)}
    if not tests:
        return []
    return [f"covariance reported: {check['reported']} (station sandwich / model: " + ", ".join(
        f"{k.replace('_', '-')} {v['ratio']:.2f}, p {v['p_value']:.3f}, weight {v['weight']:.2f}"
        for k, v in tests.items()) + ")"]


def format_result(result: CalibrationResult, labels: Sequence[str] | None = None) -> str:
    """A human-readable report of a calibration (degrees and millimetres).

    Args:
        result: the calibration.
        labels: how to name each row of ``result.residuals`` (default: the station index, or "i-j"
            for a motion).
    """
    names = result.frame_names
    lines = [f"{result.formulation} {result.setup}, started from '{result.initializer}'"]
    lines += _pose_lines(f"hand-eye {names[0]}", result.hand_eye, result.hand_eye_std)
    lines += _pose_lines(f"robot-world {names[1]}", result.robot_world, result.robot_world_std)
    how = "estimated" if result.sigmas_estimated else "given"
    if result.formulation_reason:
        lines.append(f"formulation chosen: {result.formulation_reason}")
    if result.scale_std is not None:
        lines.append(f"camera scale: {result.scale:.6g} m per camera unit +- {result.scale_std:.2g} (1 sigma)")
    if result.time_offset is not None:
        lines.append(f"clock offset (camera minus robot): {result.time_offset * 1e3:.3f} ms +- "
                     f"{(result.time_offset_std or 0.0) * 1e3:.3f} ms (1 sigma)")
    lines.append(f"robot noise ({how}, model '{result.noise_model}'): sigma_rot {result.sigma_rot * DEG:.4f} deg, "
                 f"sigma_tra {result.sigma_tra * MM:.4f} mm")
    if result.model_selection:
        lines.append("  noise model chosen by BIC: " + ", ".join(
            f"{name} {bic:.1f}" for name, bic in sorted(result.model_selection.items(), key=lambda kv: kv[1])))
    for label, sigma in result.noise_components.items():
        value, unit = (sigma * DEG, "deg") if ".r" in label else (sigma * MM, "mm") if ".t" in label else (sigma, "")
        lines.append(f"  {label:<20} {value:10.4f} {unit}")
    lines += _check_lines(result.covariance_check)
    lines.append("automatic weighting (sigmas of each solve):")
    lines.append("  round  sigma_rot [deg]  sigma_tra [mm]  ratio [mm/deg]  iterations")
    for r in result.weighting_history:
        lines.append(
            f"  {r.index:5d}  {r.sigma_rot * DEG:15.4f}  {r.sigma_tra * MM:14.4f}  "
            f"{r.ratio * MM / DEG:14.4f}  {r.iterations if r.iterations is not None else '-':>10}"
        )
    unit = "motion" if result.formulation == "AX=XB" else "station"
    if labels is None:
        labels = [f"{i}-{j}" for i, j in result.motion_pairs] or [str(k) for k in range(len(result.residuals))]
    width = max([len(unit)] + [len(label) for label in labels])
    rows = np.arange(len(result.residuals))
    if len(rows) > MAX_LISTED:  # the outliers, then the largest residuals (relative to their RMS), in order
        res = np.asarray(result.residuals, dtype=float)
        score = np.sum(res**2 / np.maximum(np.mean(res**2, axis=0), 1e-300), axis=1)
        rows = np.sort(np.lexsort((-score, ~np.asarray(result.outliers, dtype=bool)))[:MAX_LISTED])
        lines.append(f"per-{unit} residuals ({MAX_LISTED} of {len(result.residuals)}: the outliers and the "
                     "largest; every one is in the result file):")
    else:
        lines.append(f"per-{unit} residuals:")
    lines.append(f"  {unit:>{width}}  theta [deg]  O_tra [mm]")
    for k in (int(i) for i in rows):
        (theta, o_tra), bad = result.residuals[k], result.outliers[k]
        lines.append(f"  {labels[k]:>{width}}  {theta * DEG:11.4f}  {o_tra * MM:10.4f}{'   OUTLIER' if bad else ''}")
    lines += [f"warning: {w}" for w in result.warnings]
    return "\n".join(lines)
