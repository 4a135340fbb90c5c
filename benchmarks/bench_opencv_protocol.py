"""OpenCV's own hand-eye accuracy protocol, and a PnP case, against a maximum-likelihood oracle and the CRLB.

Data (:mod:`gtsam_handeye.paper.protocols`, which gives every range and the source):

1. **OpenCV's protocol**, re-implemented from ``modules/calib3d/test/test_calibration_hand_eye.cpp``
   (``regression_eye_in_hand`` / ``regression_eye_to_hand``): ``--tests`` tests (OpenCV: 100) of 10 stations
   with OpenCV's random poses; the camera's ``cam_T_target`` gets rvec noise 2 mrad and translation noise
   5 mm per component. Eye-in-hand the robot is exact (OpenCV's test draws robot noise but discards it);
   eye-to-hand OpenCV adds 1 mrad / 1 mm per component to the rvec and translation of ``tcp_T_base``, and
   so does this script.
2. **PnP**: 15 stations on a spherical cap (0.3-0.7 m), a 9 x 6 chessboard of 30 mm squares seen by a
   1280 x 960 camera with f = 1000 px, 0.3 px corner noise, the camera poses from ``cv2.solvePnP``;
   eye-in-hand, the robot exact, and with robot noise (0.1 deg / 0.2 mm per axis in the base and the tcp
   frame). ``--pnp-tests`` trials (default ``--tests``).

Methods: ``ghe.calibrate()`` (the default), ``calibrate(noise=...)`` for each model of the ladder (paper,
isotropic, anisotropic, camera, target, sight, planar, auto), in the PnP cases ``default + pnp_covariance``
(the default given ``camera_covariances`` from :func:`gtsam_handeye.camera.pnp_covariances` of the detected
corners at the solvePnP poses, sigma estimated from their residuals: what a user with corners can do), every OpenCV
method (eye-to-hand fed ``inv(base_T_tcp)``, as OpenCV's test does), and the ORACLE
(:mod:`gtsam_handeye.paper.oracles`): the maximum-likelihood estimate that knows the exact noise model,
solved by GTSAM from Shah's closed form on the measured poses (truth-free): in OpenCV's protocol its
residuals are the camera reading's rvec and translation errors with their true sigmas (eye-to-hand also the
robot readings', the true robot poses being nuisance variables); in the PnP case the corners themselves
(bundle adjustment of the hand-eye and robot-world poses through the robot poses; with robot noise those are
nuisance variables with their true covariance). The CRLB is the inverse Fisher information of the same
residuals at the truth, per test.

Errors: rotation angle [deg] and translation distance [mm] (``pose_difference``) of the hand-eye X
(``tcp_T_cam``; eye-to-hand ``tcp_T_target``) and the robot-world Z (``base_T_target``; eye-to-hand
``base_T_cam``). "x oracle" is the ratio of the mean errors over the same tests (paired); "x CRLB" is
``RMS(error) / sqrt(mean CRLB trace)``. "pass" counts the tests within OpenCV's thresholds with noise
(``|rvec_true - rvec_est|`` and ``|t_true - t_est|`` of cam2gripper eye-in-hand, cam2base eye-to-hand: each
OpenCV method its own, every other method the strictest, 0.01 rad and 50 mm). NEES: mean
``xi^T inv(C) xi`` of ``result.covariance_hand_eye`` (and ``covariance_robot_world``), 6 if consistent.

Targets (issue 16), about the default ``calibrate()``, each PASS/FAIL:

* OpenCV's protocol, eye-in-hand and eye-to-hand: mean rotation and translation errors <= 1.05 x the
  oracle's, of the hand-eye X, and eye-to-hand also of base_T_cam (the pose OpenCV's test measures);
* every test within OpenCV's pass thresholds, and in OpenCV's noise-free sub-test (a noise-free data set per
  test, drawn apart) within its 1e-8;
* mean NEES of the hand-eye covariance within 6 +- 15 %;
* PnP, robot exact and noisy: mean errors of X <= 1.05 x the pixel-level oracle's.

For information, the same ratio of ``default + pnp_covariance`` (the way to the bound for PnP poses).

Exit status 1 if a target fails (0 if all pass). Run from the repository root (needs OpenCV, the ``bench``
extra)::

    python benchmarks/bench_opencv_protocol.py [--tests 100] [--pnp-tests N] [--seed 0] [--workers 2]
                                               [--part all|protocol|pnp] [--json FILE] [--compare FILE]

To compare an estimator change: run with ``--json before.json`` on the old code, then with
``--compare before.json`` on the new (the same seed and counts): each method's mean errors now / then.
The full run (4 cases x 100 tests) takes about 100 s of worker time.

Test k of a case draws from ``default_rng([seed, k, case index])``; every method sees the same data.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

import gtsam_handeye as ghe
from _common import Verdicts, format_table, run_jobs, write_json
from gtsam_handeye.camera import pnp_covariances
from gtsam_handeye.geometry.poses import adjoint, pose_difference, se3_inv
from gtsam_handeye.paper import crb
from gtsam_handeye.paper import oracles as orc
from gtsam_handeye.paper import protocols as pr
from gtsam_handeye.paper.crb import nees
from gtsam_handeye.paper.geometries import Truth
from gtsam_handeye.paper.noise_cases import CASES as CASES_NOISE
from gtsam_handeye.paper.opencv import OPENCV_METHODS, check_conventions

TARGET_RATIO = 1.05
TARGET_NEES = 6.0
TARGET_NEES_TOLERANCE = 0.15
#: OpenCV's threshold without noise (its eps_rvec / eps_tvec): rvec difference [rad] and translation [m].
NOISE_FREE_THRESHOLD = 1e-8
NOISE_MODELS: tuple[str, ...] = ("paper", "isotropic", "anisotropic", "camera", "target", "sight", "planar", "auto")
DEFAULT = "calibrate"
ORACLE = "oracle"
LOOP_ORACLE = "oracle(loop residuals)"
PNP_COVARIANCE = "default + pnp_covariance"

#: The cases: name -> (part, set-up, robot noise).
CASES: dict[str, tuple[str, str, bool]] = {
    "opencv eye_in_hand": ("protocol", "eye_in_hand", False),
    "opencv eye_to_hand": ("protocol", "eye_to_hand", True),
    "pnp robot exact": ("pnp", "eye_in_hand", False),
    "pnp robot noisy": ("pnp", "eye_in_hand", True),
}


@dataclass(frozen=True)
class Job:
    """Tests ``ks`` of one case."""

    case: str
    seed: int
    ks: tuple[int, ...]


# ------------------------------------------------------------------------------------------------
# One test


def _dataset(case: str, rng: np.random.Generator) -> pr.Dataset:
    part, setup, robot_noise = CASES[case]
    return pr.opencv_dataset(rng, setup) if part == "protocol" else pr.pnp_dataset(rng, robot_noise)


def _robot_model(case: str, d: pr.Dataset) -> orc.RobotNoise:
    part, _, robot_noise = CASES[case]
    if not robot_noise:
        return orc.EXACT_ROBOT
    if part == "protocol":
        return orc.RobotNoise(rvec=pr.ROBOT_RVEC_NOISE, inverse=True)
    return orc.RobotNoise(covariances=pr.robot_noise_covariances(d.base_T_tcp_true))


def _graph(case: str, base_T_tcp: np.ndarray, d: pr.Dataset, camera_readings: np.ndarray | None,
           robot: orc.RobotNoise) -> Any:
    """The oracle's graph on the given robot readings and camera readings (pixels for PnP)."""
    part, setup, _ = CASES[case]
    if part == "protocol":
        return orc.rvec_graph(base_T_tcp, camera_readings, setup, pr.CAMERA_RVEC_NOISE, robot)
    return orc.pixel_graph(base_T_tcp, camera_readings, setup, pr.PNP_CAMERA, robot)


def _oracle_and_bound(case: str, d: pr.Dataset) -> tuple[orc.OracleEstimate, orc.Bound]:
    part, setup, _ = CASES[case]
    robot = _robot_model(case, d)
    measured = d.cam_T_target if part == "protocol" else d.corners_px
    start = orc.closed_form_start(d.base_T_tcp, d.cam_T_target, setup)
    estimate = orc.oracle(_graph(case, d.base_T_tcp, d, measured, robot), d.base_T_tcp, start, robot)
    # The Fisher information does not depend on the measurements: the graph of the noise-free readings.
    true_readings = d.cam_T_target_true if part == "protocol" else np.array(
        [orc.project(pr.PNP_CAMERA.K, C, pr.PNP_CAMERA.corners) for C in d.cam_T_target_true])
    crlb = orc.bound(_graph(case, d.base_T_tcp_true, d, true_readings, robot), d.tcp_T_mounted, d.base_T_fixed,
                     None if robot.exact else d.base_T_tcp_true)
    return estimate, crlb


def _camera_covariances(case: str, d: pr.Dataset) -> np.ndarray:
    """(N, 6, 6) first-order covariances of the camera readings' errors ``e_C`` (``Exp(e_C) cam_T_target``)."""
    if CASES[case][0] == "protocol":
        return np.array([pr.rvec_tangent_covariance(C, pr.CAMERA_RVEC_NOISE) for C in d.cam_T_target_true])
    out = []
    for C in d.cam_T_target_true:  # PnP: the pixel Fisher information of one pose, in its right tangent
        P = gtsam.Pose3(C)
        _, J = orc.pixel_residual_of_pose(P, orc.project(pr.PNP_K, C, pr.PNP_CAMERA.corners), pr.PNP_CAMERA.corners,
                                          pr.PNP_K)
        right = pr.PNP_PIXEL_STD**2 * np.linalg.inv(J.T @ J)
        A = adjoint(C)
        out.append(A @ right @ A.T)
    return np.array(out)


def _loop_oracle(case: str, d: pr.Dataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ML on the loop residuals with their true first-order covariances per station (:func:`crb.oracle_ml`).

    What a station-level estimator reaches when it knows each camera reading's error covariance where it
    arises (and the robot's): ``Cov_i = D_B C_B D_B^T + D_T C_T,i D_T^T + D_C C_C,i D_C^T``.
    """
    part, setup, robot_noise = CASES[case]
    truth = Truth("protocol", setup, d.tcp_T_mounted, d.base_T_fixed, d.base_T_tcp_true, d.cam_T_target_true)
    D_B, D_T, D_C = crb.residual_noise_jacobians(truth)
    cov = np.einsum("nij,njk,nlk->nil", D_C, _camera_covariances(case, d), D_C)
    if robot_noise and part == "protocol":
        cov_T = np.array([pr.rvec_tangent_covariance(B, pr.ROBOT_RVEC_NOISE, "right", inverse=True)
                          for B in d.base_T_tcp_true])
        cov = cov + np.einsum("nij,njk,nlk->nil", D_T, cov_T, D_T)
    elif robot_noise:
        case_noise = CASES_NOISE["robot_isotropic"]
        cov = cov + np.einsum("nij,jk,nlk->nil", D_B, case_noise.cov_base, D_B)
        cov = cov + np.einsum("nij,jk,nlk->nil", D_T, case_noise.cov_tcp, D_T)
    start = orc.closed_form_start(d.base_T_tcp, d.cam_T_target, setup)
    est = crb.oracle_ml(d.base_T_tcp, d.cam_T_target, 0.5 * (cov + np.swapaxes(cov, 1, 2)), setup, start)
    return est.tcp_T_mounted, est.base_T_fixed, est.covariance


def _methods(setup: str) -> dict[str, Callable[..., tuple[Any, Any, Any, Any]]]:
    """name -> f(base_T_tcp, cam_T_target) -> (X, Z, cov X or None, cov Z or None)."""

    def calibrate(**kwargs: Any) -> Callable[..., tuple[Any, Any, Any, Any]]:
        def run(B: np.ndarray, C: np.ndarray, **more: Any) -> tuple[Any, Any, Any, Any]:
            r = ghe.calibrate(B, C, setup=setup, **kwargs, **more)
            return r.hand_eye.matrix(), r.robot_world.matrix(), r.covariance_hand_eye, r.covariance_robot_world
        return run

    def opencv(name: str) -> Callable[[np.ndarray, np.ndarray], tuple[Any, Any, Any, Any]]:
        def run(B: np.ndarray, C: np.ndarray) -> tuple[Any, Any, Any, Any]:
            if setup == "eye_in_hand":
                r = OPENCV_METHODS[name](B, C)
                return r.tcp_T_cam, r.base_T_target, None, None
            r = OPENCV_METHODS[name](se3_inv(B), C)  # OpenCV's eye-to-hand: X slot = base_T_cam
            return r.base_T_target, r.tcp_T_cam, None, None
        return run

    out = {DEFAULT: calibrate()}
    out.update({f"noise={m}": calibrate(noise=m) for m in NOISE_MODELS})
    out.update({name: opencv(name) for name in OPENCV_METHODS})
    return out


def _record(d: pr.Dataset, X: np.ndarray, Z: np.ndarray, cov_X: Any, cov_Z: Any) -> dict[str, float]:
    rx, tx = pose_difference(X, d.tcp_T_mounted)
    rz, tz = pose_difference(Z, d.base_T_fixed)
    # OpenCV's metric on the pose its test measures: cam2gripper (X) eye-in-hand, cam2base (Z) eye-to-hand.
    cv_rvec, cv_t = pr.rvec_difference(X, d.tcp_T_mounted) if d.setup == "eye_in_hand" else \
        pr.rvec_difference(Z, d.base_T_fixed)
    out = {"rot_x": rx, "tra_x": tx, "rot_z": rz, "tra_z": tz, "cv_rvec": cv_rvec, "cv_t": cv_t}
    if cov_X is not None:
        out["nees_x"] = nees(X, d.tcp_T_mounted, cov_X)
        out["nees_z"] = nees(Z, d.base_T_fixed, cov_Z)
    return out


def run_test(case: str, seed: int, k: int) -> dict[str, Any]:
    """All methods on test k of a case: per method the errors (rad, m), OpenCV's metric, NEES; the CRLB."""
    part, setup, _ = CASES[case]
    d = _dataset(case, np.random.default_rng([seed, k, list(CASES).index(case)]))
    out: dict[str, Any] = {"k": k, "methods": {}, "failures": {}}
    methods = _methods(setup)
    if part == "pnp":  # the covariances from the detected corners alone (no truth), sigma estimated
        methods[PNP_COVARIANCE] = lambda B, C: methods[DEFAULT](
            B, C, camera_covariances=pnp_covariances(pr.PNP_CAMERA.corners, d.corners_px, pr.PNP_K, C))
    for name, method in methods.items():
        try:
            out["methods"][name] = _record(d, *method(d.base_T_tcp, d.cam_T_target))
        except (ValueError, RuntimeError) as exc:
            out["failures"][name] = f"{type(exc).__name__}: {exc}"
    estimate, crlb = _oracle_and_bound(case, d)
    out["methods"][ORACLE] = _record(d, estimate.tcp_T_mounted, estimate.base_T_fixed,
                                     estimate.covariance[:6, :6], estimate.covariance[6:, 6:])
    X, Z, cov = _loop_oracle(case, d)
    out["methods"][LOOP_ORACLE] = _record(d, X, Z, cov[:6, :6], cov[6:, 6:])
    out["oracle_cost_per_dof"] = estimate.cost / estimate.dof
    (out["crlb_rot_x"], out["crlb_tra_x"]), (out["crlb_rot_z"], out["crlb_tra_z"]) = crlb.rms(0), crlb.rms(1)
    out["coupling"] = _coupling(case, d)
    if part == "protocol":  # OpenCV's noise-free sub-test of the same test: the default only
        clean = pr.opencv_dataset(np.random.default_rng([seed, k, list(CASES).index(case), 1]), setup, noise=False)
        try:
            out["noise_free"] = _record(clean, *_methods(setup)[DEFAULT](clean.base_T_tcp, clean.cam_T_target))
        except (ValueError, RuntimeError) as exc:
            out["failures"]["noise-free"] = f"{type(exc).__name__}: {exc}"
    return out


def run_job(job: Job) -> dict[str, Any]:
    """The tests of a job (the function the worker processes run)."""
    start = time.process_time()
    tests = [run_test(job.case, job.seed, k) for k in job.ks]
    return {"case": job.case, "tests": tests, "seconds": time.process_time() - start}


# ------------------------------------------------------------------------------------------------
# Statistics


def _threshold(setup: str, name: str) -> tuple[float, float]:
    return pr.OPENCV_THRESHOLDS[setup].get(name, pr.STRICTEST_THRESHOLD)


def method_stats(tests: Sequence[dict[str, Any]], setup: str, name: str, pose: str) -> dict[str, Any]:
    """One method, one pose ("x" or "z"): mean / RMS errors, paired ratios to the oracle, x CRLB, passes, NEES."""
    mine = [t for t in tests if name in t["methods"]]
    if not mine:
        return {"tests": 0, "failures": len(tests)}
    m = [t["methods"][name] for t in mine]
    o = [t["methods"][ORACLE] for t in mine]
    rot, tra = np.array([r[f"rot_{pose}"] for r in m]), np.array([r[f"tra_{pose}"] for r in m])
    o_rot, o_tra = np.array([r[f"rot_{pose}"] for r in o]), np.array([r[f"tra_{pose}"] for r in o])
    c_rot = np.array([t[f"crlb_rot_{pose}"] for t in mine])
    c_tra = np.array([t[f"crlb_tra_{pose}"] for t in mine])
    eps_r, eps_t = _threshold(setup, name)
    passed = sum(r["cv_rvec"] <= eps_r and r["cv_t"] <= eps_t for r in m)
    nees_key = f"nees_{pose}"
    return {
        "tests": len(m), "failures": len(tests) - len(m),
        "mean_rot_deg": math.degrees(float(np.mean(rot))), "mean_tra_mm": 1e3 * float(np.mean(tra)),
        "rms_rot_deg": math.degrees(float(np.sqrt(np.mean(rot**2)))),
        "rms_tra_mm": 1e3 * float(np.sqrt(np.mean(tra**2))),
        "oracle_mean_ratio_rot": float(np.mean(rot) / np.mean(o_rot)),
        "oracle_mean_ratio_tra": float(np.mean(tra) / np.mean(o_tra)),
        "oracle_rms_ratio_rot": float(np.sqrt(np.sum(rot**2) / np.sum(o_rot**2))),
        "oracle_rms_ratio_tra": float(np.sqrt(np.sum(tra**2) / np.sum(o_tra**2))),
        "crlb_ratio_rot": float(np.sqrt(np.sum(rot**2) / np.sum(c_rot**2))),
        "crlb_ratio_tra": float(np.sqrt(np.sum(tra**2) / np.sum(c_tra**2))),
        "passed": int(passed), "threshold": [eps_r, eps_t],
        "worst_cv_rvec": max(r["cv_rvec"] for r in m), "worst_cv_t_mm": 1e3 * max(r["cv_t"] for r in m),
        "mean_nees": float(np.mean([r[nees_key] for r in m])) if nees_key in m[0] else math.nan,
        "rot_rad": rot.tolist(), "tra_m": tra.tolist(),
    }


def _f(x: float, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def table(stats: dict[str, dict[str, Any]], opencv_thresholds: bool) -> str:
    """Rows per method of one case and pose (``opencv_thresholds``: with the pass columns)."""
    rows = []
    for name, s in stats.items():
        if not s.get("tests"):
            rows.append([name, *["-"] * 8, s.get("failures", 0)])
            continue
        rows.append([
            name, f"{_f(s['mean_rot_deg'], 4)} / {_f(s['mean_tra_mm'], 2)}",
            f"{_f(s['rms_rot_deg'], 4)} / {_f(s['rms_tra_mm'], 2)}",
            f"{_f(s['oracle_mean_ratio_rot'])} / {_f(s['oracle_mean_ratio_tra'])}",
            f"{_f(s['oracle_rms_ratio_rot'])} / {_f(s['oracle_rms_ratio_tra'])}",
            f"{_f(s['crlb_ratio_rot'])} / {_f(s['crlb_ratio_tra'])}",
            f"{s['passed']}/{s['tests']}" if opencv_thresholds else "-",
            f"{_f(s['worst_cv_rvec'], 4)} / {_f(s['worst_cv_t_mm'], 1)}" if opencv_thresholds else "-",
            _f(s["mean_nees"], 2), s["failures"]])
    return format_table(["method", "mean rot deg / tra mm", "RMS rot deg / tra mm", "x oracle mean rot / tra",
                         "x oracle RMS rot / tra", "x CRLB (RMS) rot / tra", "pass", "worst rvec / t mm",
                         "NEES", "failed"], rows)


def camera_frame_coupling(tests: Sequence[dict[str, Any]]) -> str:
    """Where the camera's errors arise: medians over the stations of :func:`_coupling`'s numbers."""
    c = {key: float(np.median([t["coupling"][key] for t in tests])) for key in tests[0]["coupling"]}
    return (f"camera errors (first order, medians over stations): distance {c['distance_m']:.2f} m; lateral "
            f"translation std {c['lateral_cam_mm']:.3f} mm in the camera frame (Exp(e) cam_T_target) but "
            f"{c['lateral_target_mm']:.3f} mm for the target's origin (cam_T_target Exp(e)); largest |corr(rotation, "
            f"translation)| {c['corr_cam']:.2f} in the camera frame, {c['corr_target']:.2f} about the target's origin")


def _coupling(case: str, d: pr.Dataset) -> dict[str, float]:
    """Per test: the camera error's lateral translation std in the camera frame and for the target's origin [mm],
    and the largest rotation-translation correlation in each (medians over the stations)."""
    out: dict[str, list[float]] = {k: [] for k in ("lateral_cam_mm", "lateral_target_mm", "corr_cam", "corr_target")}
    for C, left in zip(d.cam_T_target_true, _camera_covariances(case, d)):
        A = adjoint(se3_inv(C))
        right = A @ left @ A.T  # cam_T_target Exp(e'): the error about the target's origin
        R = C[:3, :3]
        position = R @ right[3:, 3:] @ R.T  # the target origin's position error, camera axes
        out["lateral_cam_mm"].append(1e3 * float(np.sqrt(np.mean(np.diag(left)[3:5]))))
        out["lateral_target_mm"].append(1e3 * float(np.sqrt(np.mean(np.diag(position)[:2]))))
        for key, S in (("corr_cam", left), ("corr_target", right)):
            sd = np.sqrt(np.diag(S))
            out[key].append(float(np.abs(S[:3, 3:] / np.outer(sd[:3], sd[3:])).max()))
    result = {k: float(np.median(v)) for k, v in out.items()}
    result["distance_m"] = float(np.median(np.linalg.norm(d.cam_T_target_true[:, :3, 3], axis=1)))
    return result


def compare(payload: dict[str, Any], path: str) -> str:
    """Per case and calibrate() variant, the mean errors of this run over an earlier one's (``--json`` output).

    Paired: both runs must hold the same tests of a case (the same ``--seed`` and test count); a case or
    method missing from either, or with other tests, is skipped.
    """
    import json
    from pathlib import Path

    then = json.loads(Path(path).read_text())
    if then.get("seed") != payload["seed"]:
        return f"\n--compare {path}: seed {then.get('seed')} differs from {payload['seed']}: not paired, skipped"
    rows = []
    for case, now_case in payload["cases"].items():
        old_case = then.get("cases", {}).get(case)
        if old_case is None or old_case["tests"] != now_case["tests"]:
            continue
        for pose in ("x", "z"):
            for name, s in now_case["stats"][pose].items():
                o = old_case["stats"][pose].get(name)
                if name not in (DEFAULT, PNP_COVARIANCE) and not name.startswith("noise="):
                    continue  # OpenCV's methods and the oracles do not change with the estimator
                if not s.get("tests") or not o or not o.get("tests") or o["tests"] != s["tests"]:
                    continue
                rows.append([case, pose.upper(), name, f"{_f(s['mean_rot_deg'] / o['mean_rot_deg'])} / "
                                                       f"{_f(s['mean_tra_mm'] / o['mean_tra_mm'])}",
                             f"{_f(s['oracle_mean_ratio_rot'])} / {_f(s['oracle_mean_ratio_tra'])}",
                             f"{_f(o['oracle_mean_ratio_rot'])} / {_f(o['oracle_mean_ratio_tra'])}"])
    return f"\ncompared with {path}:\n" + format_table(
        ["case", "pose", "method", "now / then mean rot / tra", "x oracle now", "x oracle then"], rows)


# ------------------------------------------------------------------------------------------------
# Targets and main


def case_verdicts(v: Verdicts, case: str, stats: dict[str, dict[str, dict[str, Any]]],
                  tests: Sequence[dict[str, Any]]) -> None:
    """The targets of one case (stats: pose -> method -> method_stats; tests: the per-test records)."""
    part, setup, _ = CASES[case]
    poses = ["x", "z"] if part == "protocol" and setup == "eye_to_hand" else ["x"]
    names = {"x": "hand-eye", "z": "base_T_cam"}
    for pose in poses:
        s = stats[pose][DEFAULT]
        if not s.get("tests"):
            v.add(False, f"{case}: {DEFAULT} failed on every test")
            continue
        rr, rt = s["oracle_mean_ratio_rot"], s["oracle_mean_ratio_tra"]
        v.add(not s["failures"] and rr <= TARGET_RATIO and rt <= TARGET_RATIO,
              f"{case}: {names[pose]} mean errors <= {TARGET_RATIO} x oracle: rot {_f(rr)} x, tra {_f(rt)} x "
              f"({_f(s['mean_rot_deg'], 4)} deg, {_f(s['mean_tra_mm'], 2)} mm)")
    s = stats["x"][DEFAULT]
    if part == "protocol" and s.get("tests"):
        v.add(s["passed"] == s["tests"] and not s["failures"],
              f"{case}: every test within OpenCV's thresholds (rvec {s['threshold'][0]} rad, t "
              f"{1e3 * s['threshold'][1]:.0f} mm): {s['passed']}/{s['tests'] + s['failures']}")
        lo, hi = TARGET_NEES * (1 - TARGET_NEES_TOLERANCE), TARGET_NEES * (1 + TARGET_NEES_TOLERANCE)
        v.add(lo <= s["mean_nees"] <= hi, f"{case}: mean NEES of covariance_hand_eye {_f(s['mean_nees'], 2)} "
                                          f"in [{lo:.1f}, {hi:.1f}]")
    if part == "protocol":
        clean = [t.get("noise_free") for t in tests]
        worst = max((max(c["cv_rvec"], c["cv_t"]) if c else math.inf) for c in clean)
        v.add(worst <= NOISE_FREE_THRESHOLD, f"{case}: OpenCV's noise-free sub-test, every test within "
                                             f"{NOISE_FREE_THRESHOLD:g} rad / m: largest {worst:.1e}")
    p = stats["x"].get(PNP_COVARIANCE, {})
    if p.get("tests"):
        rr, rt = p["oracle_mean_ratio_rot"], p["oracle_mean_ratio_tra"]
        v.add(not p["failures"] and rr <= TARGET_RATIO and rt <= TARGET_RATIO,
              f"{case}: {PNP_COVARIANCE} mean errors <= {TARGET_RATIO} x oracle: rot {_f(rr)} x, tra {_f(rt)} x "
              f"(NEES {_f(p['mean_nees'], 2)})", False)
    o = stats["x"][ORACLE]
    v.add(0.9 <= o["crlb_ratio_rot"] <= 1.1 and 0.9 <= o["crlb_ratio_tra"] <= 1.1,
          f"{case}: self-check, oracle RMS / CRLB in [0.9, 1.1]: rot {_f(o['crlb_ratio_rot'])}, "
          f"tra {_f(o['crlb_ratio_tra'])}", False)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the cases, print the tables and the verdicts; return 1 if a target fails."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--tests", type=int, default=pr.OPENCV_TESTS, help="tests per protocol case (default 100)")
    parser.add_argument("--pnp-tests", type=int, default=None, help="tests per PnP case (default: --tests)")
    parser.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2; 1 = in this process)")
    parser.add_argument("--part", choices=["all", "protocol", "pnp"], default="all", help="which cases to run")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    parser.add_argument("--compare", metavar="FILE",
                        help="a JSON file of an earlier run (--json, same --seed and tests): print each method's "
                             "mean errors now / then, paired on the same tests")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    import cv2

    print(f"OpenCV {cv2.__version__}: conventions checked (largest error {check_conventions():.1e}); "
          f"gtsam_handeye {ghe.__version__}; seed {args.seed}; {args.workers} workers")
    cases = [c for c in CASES if args.part in ("all", CASES[c][0])]
    jobs = []
    for case in cases:
        n = args.tests if CASES[case][0] == "protocol" else (args.pnp_tests or args.tests)
        jobs += [Job(case, args.seed, tuple(range(lo, min(lo + 5, n)))) for lo in range(0, n, 5)]
    outputs = run_jobs(run_job, jobs, args.workers, lambda c, n, _: f"  {c}/{n} jobs" if c % 10 == 0 else None)
    verdicts = Verdicts()
    payload: dict[str, Any] = {"benchmark": "opencv_protocol", "seed": args.seed, "cases": {}}
    for case in cases:
        tests = sorted((t for o in outputs if o["case"] == case for t in o["tests"]), key=lambda t: t["k"])
        part, setup, _ = CASES[case]
        names = [DEFAULT, *([PNP_COVARIANCE] if part == "pnp" else []), *[f"noise={m}" for m in NOISE_MODELS],
                 *OPENCV_METHODS, LOOP_ORACLE, ORACLE]
        stats = {pose: {n: method_stats(tests, setup, n, pose) for n in names} for pose in ("x", "z")}
        crlb = [math.degrees(math.sqrt(np.mean([t["crlb_rot_x"] ** 2 for t in tests]))),
                1e3 * math.sqrt(np.mean([t["crlb_tra_x"] ** 2 for t in tests]))]
        print(f"\n== {case}: {len(tests)} tests; CRLB of the hand-eye RMS {crlb[0]:.4f} deg, {crlb[1]:.2f} mm ==")
        cost = [t["oracle_cost_per_dof"] for t in tests]
        print(f"oracle: cost / degrees of freedom {np.mean(cost):.3f} mean (1 at the ML solution of a correct model)")
        print(camera_frame_coupling(tests))
        for pose, label in (("x", "hand-eye X (tcp_T_cam / tcp_T_target)"),
                            ("z", "robot-world Z (base_T_target / base_T_cam)")):
            print(f"\n{case}, {label}:")
            print(table(stats[pose], part == "protocol"))
        case_verdicts(verdicts, case, stats, tests)
        payload["cases"][case] = {"tests": len(tests), "crlb_rms_hand_eye": crlb, "stats": stats}
    verdicts.print()
    if args.compare:
        print(compare(payload, args.compare))
    payload["verdicts"] = verdicts.json()
    payload["worker_seconds"] = sum(o["seconds"] for o in outputs)
    payload["wall_time_s"] = time.perf_counter() - start
    print(f"worker time {payload['worker_seconds']:.0f} s, wall time {payload['wall_time_s']:.0f} s")
    if args.json:
        write_json(args.json, payload)
    return 0 if verdicts.passed else 1


if __name__ == "__main__":
    sys.exit(main())
