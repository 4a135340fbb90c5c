"""Honest uncertainty on real data: the reported 1-sigma of the hand-eye against its jackknife spread.

Real sets (images and robot poses; the target detected with OpenCV in :mod:`_realdata`, ``cam_T_target``
from ``cv2.solvePnP`` with the sets' intrinsics): ViSP's Franka eye-in-hand (chessboard, 8 stations) and
eye-to-hand (AprilTag 36h11, 8), Koide's ``calib_a`` (22) and ``calib_b`` (19, chessboard 9 x 11) and
``20231006`` (7, ChArUco). Frames: ``docs/frames.md``; the hand-eye is ``tcp_T_cam`` (eye-in-hand) or
``tcp_T_target`` (eye-to-hand).

Per set and estimator (``ghe.calibrate()`` default, ``formulation="AX=ZB"``, ``formulation="AX=XB"``,
``robust=None`` and ``noise="paper"`` for comparison, and OpenCV's methods of
:data:`gtsam_handeye.paper.opencv.OPENCV_METHODS`, eye-to-hand through the inverted robot poses):

* the estimate (translation [mm], roll-pitch-yaw [deg] as in the result file);
* ``rep``: the reported 1-sigma from ``result.covariance_hand_eye`` ``C`` (GTSAM tangent of the estimate,
  rotation first): ``sigma_rot = sqrt(trace C_rr)`` [deg] and ``sigma_tra = sqrt(trace C_tt)`` [mm], the RMS
  length of the error vector (the per-axis 1-sigmas go to the JSON);
* ``jk``: the same quantities of the delete-one jackknife covariance
  ``(n-1)/n sum_i (d_i - mean d)(d_i - mean d)^T``, ``d_i = x.localCoordinates(x_(i))`` the estimate without
  station i in the tangent of the full-set estimate ``x``; with n stations the jackknife sigma is itself
  uncertain by about ``1 / sqrt(2 (n - 1))`` (printed as ``+-``);
* ``rep/jk``: their ratio. **Target** (the default only): both ratios in [0.7, 1.3] on every set.
* the control (``--control-trials``, default 20): the same ratio for the default on simulated stations of
  the set's own geometry (its robot poses, the estimated hand-eye and robot-world, exact camera poses,
  isotropic Gaussian robot noise at the fitted sigmas; :func:`simulate_like`), where the noise model is
  right, with the reported sigma against the simulated estimates' actual error. The jackknife runs large
  on few stations even then (about 0.6-0.85 on 7-8 stations, 0.9-1 on 19-22), so the real ratio relative
  to the control's is what shows a covariance that is too small or too large.

The default's line ``default covariance`` says which covariance it reports (``result.covariance_check``: the
model's, or the model grown by the station sandwich's excess, with the test's ratio, p-value and weight), and a
note after the summary names the sets where the control shows the jackknife's own bias (its rep/jk below 0.85
though the reported sigma matches the actual error): there rep/jk cannot judge, real/control is the
bias-corrected ratio; the verdict is not changed by it.

Also the sets' detection (stations with a pose, reprojection RMS), the package's convention check
(:func:`gtsam_handeye.files.diagnostics.check_convention`: the data as read against the robot / camera poses
inverted), OpenCV's wrappers' own convention self-check, the largest leave-one-out shift of the translation
(an influential station; ``#k`` the k-th detected station in image order), the split-halves disagreement
for sets with at least 19 stations (``--splits`` random halves, fixed seed; RMS over the splits of the
angle and distance between the two halves' hand-eyes; the default and every OpenCV method; the default's
reported covariances predict ``sqrt(mean tr(C_1 + C_2))``) and, for ViSP's sets, the distance to ViSP's
published result.

Run from the repository root (OpenCV >= 4.7)::

    python benchmarks/bench_realdata.py [--data DIR] [--sets NAME ...] [--splits 30] [--seed 0] [--json FILE]

Exit status: 0 when every set passes or the data are absent (a message says so), 1 when a set fails.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import _realdata as rd
import gtsam
import numpy as np

import gtsam_handeye as ghe
from _common import format_table, verdict, write_json
from gtsam_handeye.conventions import DEG, MM
from gtsam_handeye.geometry.poses import pose_difference, se3_inv

#: The target: the reported 1-sigma within this factor range of the jackknife's.
RATIO_RANGE = (0.7, 1.3)
#: Split halves only for sets with at least this many stations.
SPLIT_MIN_STATIONS = 19
#: The benchmark's own estimators (the rest are OpenCV's).
DEFAULT = "default"


@dataclass(frozen=True)
class Estimate:
    """One estimator's hand-eye.

    Attributes:
        hand_eye: (4, 4) ``tcp_T_mounted`` [m].
        covariance: (6, 6) its reported covariance (GTSAM tangent, rotation first, rad^2 / m^2), or None.
        inliers: stations the estimator kept, or None when it keeps all.
        robot_world: (4, 4) ``base_T_fixed`` [m], or None.
        sigmas: the package's ``(sigma_rot [rad], sigma_tra [m])``: RMS error angle and length per station.
        check: the package's ``result.covariance_check`` (which covariance is reported, the sandwich test).
    """

    hand_eye: np.ndarray
    covariance: np.ndarray | None = None
    inliers: np.ndarray | None = None
    robot_world: np.ndarray | None = None
    sigmas: tuple[float, float] | None = None
    check: dict[str, Any] | None = None


#: ``estimator(base_T_tcp (n, 4, 4), cam_T_target (n, 4, 4), setup) -> Estimate``.
Estimator = Callable[[np.ndarray, np.ndarray, str], Estimate]


def ghe_estimator(**options: Any) -> Estimator:
    """``ghe.calibrate(B, C, setup=setup, **options)`` as an :data:`Estimator`."""

    def run(B: np.ndarray, C: np.ndarray, setup: str) -> Estimate:
        r = ghe.calibrate(B, C, setup=setup, **options)
        return Estimate(np.asarray(r.hand_eye.matrix()), np.asarray(r.covariance_hand_eye), np.asarray(r.inliers),
                        np.asarray(r.robot_world.matrix()), (float(r.sigma_rot), float(r.sigma_tra)),
                        dict(r.covariance_check))

    return run


def opencv_estimator(name: str) -> Estimator:
    """OpenCV's method ``name`` as an :data:`Estimator`.

    Eye-to-hand, ``inv(base_T_tcp[i]) @ base_T_cam = tcp_T_target @ inv(cam_T_target[i])`` is the eye-in-hand
    loop with the robot poses inverted: the method's robot-world is then ``tcp_T_target``.
    """
    from gtsam_handeye.paper.opencv import OPENCV_METHODS

    method = OPENCV_METHODS[name]

    def run(B: np.ndarray, C: np.ndarray, setup: str) -> Estimate:
        if setup == "eye_in_hand":
            return Estimate(method(B, C).tcp_T_cam)
        out = method(se3_inv(B), C).base_T_target
        if out is None:
            raise RuntimeError(f"{name} gives no robot-world pose: no eye-to-hand hand-eye")
        return Estimate(out)

    return run


def estimators() -> dict[str, Estimator]:
    """The compared estimators by name: the package's three, then OpenCV's."""
    from gtsam_handeye.paper.opencv import OPENCV_METHODS

    out: dict[str, Estimator] = {DEFAULT: ghe_estimator(), "AX=ZB": ghe_estimator(formulation="AX=ZB"),
                                 "AX=XB": ghe_estimator(formulation="AX=XB"),
                                 "robust=None": ghe_estimator(robust=None), "noise=paper": ghe_estimator(noise="paper")}
    out.update({name: opencv_estimator(name) for name in OPENCV_METHODS})
    return out


# ------------------------------------------------------------------------------------------------------
# Statistics (pure functions)


def tangent(full: np.ndarray, other: np.ndarray) -> np.ndarray:
    """(6,) ``Pose3(full).localCoordinates(Pose3(other))``: ``other`` in the tangent of ``full`` [rad, m]."""
    return np.asarray(gtsam.Pose3(np.asarray(full, float)).localCoordinates(gtsam.Pose3(np.asarray(other, float))))


def jackknife_covariance(deltas: np.ndarray) -> np.ndarray:
    """Delete-one jackknife covariance ``(n-1)/n sum_i (d_i - mean d)(d_i - mean d)^T``.

    Args:
        deltas: (n, k) the estimates without station i, each as a vector (e.g. in the tangent of the
            full-set estimate; any offset common to all rows cancels).

    Returns:
        (k, k) covariance of the full-set estimate, in the units of ``deltas`` squared.

    Raises:
        ValueError: fewer than 2 rows.
    """
    d = np.asarray(deltas, dtype=float)
    if d.ndim != 2 or len(d) < 2:
        raise ValueError(f"the jackknife needs an (n, k) array with n >= 2, got shape {d.shape}")
    n = len(d)
    dc = d - d.mean(axis=0)
    return (n - 1) / n * dc.T @ dc


def block_sigmas(covariance: np.ndarray) -> tuple[float, float]:
    """``(sqrt(trace C_rr) [rad], sqrt(trace C_tt) [m])`` of a (6, 6) pose covariance (rotation first)."""
    C = np.asarray(covariance, dtype=float)
    return math.sqrt(max(np.trace(C[:3, :3]), 0.0)), math.sqrt(max(np.trace(C[3:, 3:]), 0.0))


def jackknife_relative_error(n: int) -> float:
    """About the relative standard error of a jackknife sigma from n stations, ``1 / sqrt(2 (n - 1))``."""
    return 1.0 / math.sqrt(2.0 * (n - 1))


def leave_one_out(estimator: Estimator, B: np.ndarray, C: np.ndarray, setup: str) -> tuple[Estimate, np.ndarray]:
    """The full-set estimate and (n, 6) tangents ``d_i`` of the estimates without station i [rad, m]."""
    full = estimator(B, C, setup)
    n = len(B)
    keep = np.ones(n, dtype=bool)
    d = np.zeros((n, 6))
    for i in range(n):
        keep[i] = False
        d[i] = tangent(full.hand_eye, estimator(B[keep], C[keep], setup).hand_eye)
        keep[i] = True
    return full, d


def random_halves(n: int, splits: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``splits`` random partitions of ``range(n)`` into halves (sizes ``n // 2`` and ``n - n // 2``)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(splits):
        p = rng.permutation(n)
        out.append((np.sort(p[: n // 2]), np.sort(p[n // 2:])))
    return out


def split_disagreement(estimator: Estimator, B: np.ndarray, C: np.ndarray, setup: str,
                       halves: Sequence[tuple[np.ndarray, np.ndarray]]) -> dict[str, float]:
    """RMS over the splits of the two halves' hand-eye disagreement, and what their covariances predict.

    Returns:
        ``rot_deg``, ``tra_mm``: RMS angle and distance between the halves' hand-eyes; ``pred_rot_deg``,
        ``pred_tra_mm``: ``sqrt(mean tr(C_1 + C_2))`` of their reported covariances (NaN without).
    """
    rot, tra, pred_rot, pred_tra = [], [], [], []
    for a, b in halves:
        ea, eb = estimator(B[a], C[a], setup), estimator(B[b], C[b], setup)
        r, t = pose_difference(ea.hand_eye, eb.hand_eye)
        rot.append(r)
        tra.append(t)
        if ea.covariance is not None and eb.covariance is not None:
            sr, st = block_sigmas(ea.covariance + eb.covariance)
            pred_rot.append(sr)
            pred_tra.append(st)

    def rms(v: list[float], scale: float) -> float:
        return float(np.sqrt(np.mean(np.square(v))) * scale) if v else float("nan")

    return {"rot_deg": rms(rot, DEG), "tra_mm": rms(tra, MM), "pred_rot_deg": rms(pred_rot, DEG),
            "pred_tra_mm": rms(pred_tra, MM)}


def simulate_like(B: np.ndarray, full: Estimate, setup: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Stations of a real set's geometry whose noise the package models exactly.

    The camera readings are exact for the estimated hand-eye X and robot-world Z (``fixed_T_mounted[i] =
    inv(Z) B_i X``); the robot readings are ``B_i Exp(e_i)``, ``e_i`` Gaussian in the tcp frame with
    ``sigma_rot^2 / 3`` and ``sigma_tra^2 / 3`` per axis (the fitted sigmas, isotropic).

    Args:
        B: (n, 4, 4) the set's robot readings [m].
        full: the estimate on the set (with ``robot_world`` and ``sigmas``).
        setup: "eye_in_hand" or "eye_to_hand".
        rng: the noise.

    Returns:
        ((n, 4, 4) noisy ``base_T_tcp``, (n, 4, 4) exact ``cam_T_target``).
    """
    if full.robot_world is None or full.sigmas is None:
        raise ValueError("simulate_like needs an estimate with robot_world and sigmas (a ghe estimator)")
    F = np.einsum("ij,njk,kl->nil", se3_inv(full.robot_world), B, full.hand_eye)
    C = se3_inv(F) if setup == "eye_in_hand" else F
    scale = np.r_[[full.sigmas[0]] * 3, [full.sigmas[1]] * 3] / math.sqrt(3.0)
    noisy = np.array([b @ gtsam.Pose3.Expmap(rng.normal(size=6) * scale).matrix() for b in B])
    return noisy, C


def control_ratios(estimator: Estimator, B: np.ndarray, full: Estimate, setup: str, trials: int,
                   seed: int) -> dict[str, float]:
    """What rep/jk is when the noise model is right: the set's geometry simulated ``trials`` times.

    Returns:
        ``ratio_rot``, ``ratio_tra``: ``sqrt(mean rep^2 / mean jk^2)`` over the trials; ``honest_rot``,
        ``honest_tra``: ``sqrt(mean rep^2 / mean err^2)``, the reported sigma against the actual error of the
        simulated estimates (1 for an honest covariance).
    """
    rng = np.random.default_rng(seed)
    rep, jk, err = np.zeros((trials, 2)), np.zeros((trials, 2)), np.zeros((trials, 2))
    for k in range(trials):
        Bk, Ck = simulate_like(B, full, setup, rng)
        est, d = leave_one_out(estimator, Bk, Ck, setup)
        if est.covariance is None:
            raise ValueError("control_ratios needs an estimator that reports a covariance")
        rep[k] = block_sigmas(est.covariance)
        jk[k] = block_sigmas(jackknife_covariance(d))
        xi = tangent(full.hand_eye, est.hand_eye)  # the simulation's truth is the set's estimate
        err[k] = np.linalg.norm(xi[:3]), np.linalg.norm(xi[3:])
    ms = lambda a: np.mean(a**2, axis=0)
    r, h = np.sqrt(ms(rep) / ms(jk)), np.sqrt(ms(rep) / ms(err))
    return {"ratio_rot": float(r[0]), "ratio_tra": float(r[1]), "honest_rot": float(h[0]), "honest_tra": float(h[1])}


def ratio_ok(ratio: float) -> bool:
    """Whether a ratio lies in :data:`RATIO_RANGE`."""
    return RATIO_RANGE[0] <= ratio <= RATIO_RANGE[1]


# ------------------------------------------------------------------------------------------------------
# One set


def _estimate_text(T: np.ndarray) -> str:
    """``t [mm] | rpy [deg]`` of a pose (roll-pitch-yaw as in the result file, ``R = Rz Ry Rx``)."""
    t, r = T[:3, 3] * MM, np.asarray(gtsam.Rot3(T[:3, :3]).rpy()) * DEG
    return " ".join(f"{v:7.1f}" for v in t) + " | " + " ".join(f"{v:7.2f}" for v in r)


def evaluate_method(name: str, estimator: Estimator, B: np.ndarray, C: np.ndarray, setup: str) -> dict[str, Any]:
    """The estimate, the reported and jackknife sigmas and their ratios of one estimator on one set."""
    full, d = leave_one_out(estimator, B, C, setup)
    jk = jackknife_covariance(d)
    jk_rot, jk_tra = block_sigmas(jk)
    out: dict[str, Any] = {
        "method": name, "hand_eye": full.hand_eye.tolist(), "jk_rot_deg": jk_rot * DEG, "jk_tra_mm": jk_tra * MM,
        "jk_std_axes": (np.sqrt(np.diag(jk)) * np.r_[[DEG] * 3, [MM] * 3]).tolist(),
        "influential_station": int(np.argmax(np.linalg.norm(d[:, 3:], axis=1))),
        "influence_mm": float(np.max(np.linalg.norm(d[:, 3:], axis=1)) * MM),
        "outliers": None if full.inliers is None else np.flatnonzero(~full.inliers.astype(bool)).tolist(),
        "covariance_check": full.check,
    }
    if full.covariance is not None:
        rep_rot, rep_tra = block_sigmas(full.covariance)
        out.update(rep_rot_deg=rep_rot * DEG, rep_tra_mm=rep_tra * MM,
                   rep_std_axes=(np.sqrt(np.diag(full.covariance)) * np.r_[[DEG] * 3, [MM] * 3]).tolist(),
                   ratio_rot=rep_rot / jk_rot, ratio_tra=rep_tra / jk_tra)
    return out


def _row(m: dict[str, Any], reference: np.ndarray | None) -> list[str]:
    """One table row of :func:`evaluate_method`'s result."""
    f = lambda key, fmt: format(m[key], fmt) if key in m else "-"
    ref = "-"
    if reference is not None:
        r, t = pose_difference(np.asarray(m["hand_eye"]), reference)
        ref = f"{r * DEG:.2f} / {t * MM:.1f}"
    return [m["method"], _estimate_text(np.asarray(m["hand_eye"])), f("rep_rot_deg", ".3f"), f("jk_rot_deg", ".3f"),
            f("ratio_rot", ".2f"), f("rep_tra_mm", ".2f"), f("jk_tra_mm", ".2f"), f("ratio_tra", ".2f"),
            f"{m['influence_mm']:.2f} (#{m['influential_station'] + 1})", ref]


def _check_text(check: dict[str, Any] | None) -> str:
    """One line on which covariance the default reports (``result.covariance_check``)."""
    if not check:
        return "default covariance: not checked against the sandwich"
    if "reason" in check:
        return f"default covariance: {check['reported']} ({check['reason']})"
    parts = [f"{k} sandwich/model {v['ratio']:.2f} (p {v['p_value']:.3f}, weight {v['weight']:.2f})"
             for k, v in check.items() if isinstance(v, dict)]
    return f"default covariance: {check['reported']}; " + ", ".join(parts)


def _detection_text(data: rd.RealSet, st: rd.Stations) -> str:
    """One line on the set's detection."""
    rms = [d.rms_px for d in st.detections]
    kinds = [f"{sum(d.detector == k for d in st.detections)} {k}" for k in
             sorted({d.detector for d in st.detections})]
    missing = [int(k) + 1 for k in np.flatnonzero(~st.kept)]
    flipped = [int(k) + 1 for k in np.flatnonzero(st.flipped)]
    return (f"detected {len(st.detections)}/{len(data.images)} images ({', '.join(kinds)}); reprojection RMS "
            f"{min(rms):.2f}-{max(rms):.2f} px" + (f"; no target in image(s) {missing}" if missing else "")
            + (f"; symmetric board renumbered in station(s) {flipped}" if flipped else ""))


def _convention_text(B: np.ndarray, C: np.ndarray, setup: str) -> tuple[str, bool]:
    """The package's convention check on the set (as read vs inverted readings) and whether it is suspicious."""
    from gtsam_handeye.files.diagnostics import check_convention

    check = check_convention(B, C, "AX=ZB", setup)
    fits = "; ".join(f"{k} {v[0]:.3f} deg / {v[1]:.2f} mm" if v else f"{k} -" for k, v in check.fits.items())
    return f"convention check (RMS theta / O_tra): {fits}" + (f"\n  SUSPICIOUS: {check.message}"
                                                              if check.suspicious else ""), check.suspicious


def evaluate_set(data: rd.RealSet, methods: dict[str, Estimator], splits: int, seed: int,
                 control_trials: int) -> dict[str, Any]:
    """Detect, check the conventions, evaluate every method, the simulated control and (>= 19 stations)
    split halves; print it all."""
    t0 = time.perf_counter()
    st = rd.detect_stations(data)
    B, C, n = st.base_T_tcp, st.cam_T_target, len(st.base_T_tcp)
    print(f"\n== {data.name} ({data.setup}, {data.target.kind}): {n} stations")
    print("  " + _detection_text(data, st) + f" [{time.perf_counter() - t0:.1f} s]")
    text, suspicious = _convention_text(B, C, data.setup)
    print("  " + text)
    rows = [evaluate_method(name, est, B, C, data.setup) for name, est in methods.items()]
    headers = ["method", "t [mm] | rpy [deg]", "rep deg", "jk deg", "r/j", "rep mm", "jk mm", "r/j",
               "max shift mm", "vs ref deg/mm"]
    print(format_table(headers, [_row(m, data.reference) for m in rows]))
    default = next(m for m in rows if m["method"] == DEFAULT)
    ok = ratio_ok(default["ratio_rot"]) and ratio_ok(default["ratio_tra"])
    rel = jackknife_relative_error(n)
    print("  " + _check_text(default["covariance_check"]))
    print(f"  jackknife sigma +- {100 * rel:.0f} % (n = {n}); default rep/jk rotation {default['ratio_rot']:.2f}, "
          f"translation {default['ratio_tra']:.2f}: {verdict(ok)}"
          + ("" if not default["outliers"] else f"; default drops station(s) {[k + 1 for k in default['outliers']]}"))
    out: dict[str, Any] = {"name": data.name, "setup": data.setup, "stations": n, "images": len(data.images),
                           "detection_rms_px": [d.rms_px for d in st.detections], "convention_suspicious": suspicious,
                           "methods": rows, "pass": ok, "jackknife_relative_error": rel}
    if control_trials > 0:
        out["control"] = _control(methods[DEFAULT], B, C, data.setup, control_trials, seed, default)
    if data.reference is not None:
        out["reference"] = data.reference_label
    if n >= SPLIT_MIN_STATIONS:
        out["split_halves"] = _split_halves(methods, B, C, data.setup, splits, seed)
    return out


def _control(estimator: Estimator, B: np.ndarray, C: np.ndarray, setup: str, trials: int, seed: int,
             default: dict[str, Any]) -> dict[str, float]:
    """:func:`control_ratios` of the default on the set's geometry, printed with the real ratios relative to it."""
    ctl = control_ratios(estimator, B, estimator(B, C, setup), setup, trials, seed)
    ctl["relative_rot"] = default["ratio_rot"] / ctl["ratio_rot"]
    ctl["relative_tra"] = default["ratio_tra"] / ctl["ratio_tra"]
    print(f"  control ({trials} simulations of this geometry, isotropic robot noise at the fitted sigmas): rep/jk "
          f"rotation {ctl['ratio_rot']:.2f}, translation {ctl['ratio_tra']:.2f}; rep/actual error "
          f"{ctl['honest_rot']:.2f} / {ctl['honest_tra']:.2f}; the real rep/jk relative to the control: "
          f"{ctl['relative_rot']:.2f} / {ctl['relative_tra']:.2f}")
    return ctl


def _split_halves(methods: dict[str, Estimator], B: np.ndarray, C: np.ndarray, setup: str, splits: int,
                  seed: int) -> dict[str, dict[str, float]]:
    """Split-halves disagreement of the default and OpenCV's methods, printed with default / best OpenCV."""
    halves = random_halves(len(B), splits, seed)
    names = [DEFAULT] + [m for m in methods if m.startswith("cv_")]
    res = {name: split_disagreement(methods[name], B, C, setup, halves) for name in names}
    f = lambda v, fmt: "-" if math.isnan(v) else format(v, fmt)
    rows = [[name, f"{r['rot_deg']:.3f}", f"{r['tra_mm']:.2f}", f(r["pred_rot_deg"], ".3f"),
             f(r["pred_rot_deg"] / r["rot_deg"], ".2f"), f(r["pred_tra_mm"], ".2f"),
             f(r["pred_tra_mm"] / r["tra_mm"], ".2f")] for name, r in res.items()]
    print(f"  split halves ({splits} random splits, seed {seed}, halves of {len(B) // 2} / {len(B) - len(B) // 2}):")
    print(format_table(["method", "RMS deg", "RMS mm", "predicted deg", "pred/RMS", "predicted mm", "pred/RMS"],
                       rows))
    cv = {k: v for k, v in res.items() if k != DEFAULT}
    if cv:
        best_rot = min(cv, key=lambda k: cv[k]["rot_deg"])
        best_tra = min(cv, key=lambda k: cv[k]["tra_mm"])
        d = res[DEFAULT]
        print(f"  default / OpenCV's best: rotation {d['rot_deg'] / cv[best_rot]['rot_deg']:.2f}x ({best_rot}), "
              f"translation {d['tra_mm'] / cv[best_tra]['tra_mm']:.2f}x ({best_tra})")
    return res


def _jackknife_bias_note(results: Sequence[dict[str, Any]]) -> str:
    """Where the control shows the delete-one jackknife's own bias (its rep/jk below the target with the model
    right and the reported sigma honest against the actual error): a note naming those sets (the verdict stays)."""
    biased = [r for r in results if "control" in r and min(r["control"]["ratio_rot"], r["control"]["ratio_tra"])
              < RATIO_RANGE[0] + 0.15 and min(r["control"]["honest_rot"], r["control"]["honest_tra"]) >= 0.85]
    if not biased:
        return ""
    names = ", ".join(f"{r['name']} (n = {r['stations']}: control rep/jk {r['control']['ratio_rot']:.2f} / "
                      f"{r['control']['ratio_tra']:.2f}, rep/actual {r['control']['honest_rot']:.2f} / "
                      f"{r['control']['honest_tra']:.2f})" for r in biased)
    return ("note: with the noise model right (the control), the delete-one jackknife exceeds the actual spread on "
            f"{names}: there rep/jk cannot judge the covariance (the jackknife is biased high at these n); "
            "real/control is the bias-corrected ratio. The verdict above is unchanged.")


# ------------------------------------------------------------------------------------------------------


def parser() -> argparse.ArgumentParser:
    """The command line (``--data`` defaults to the data folder beside the repository)."""
    root = Path(__file__).resolve().parent.parent
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--data", type=Path, default=root / "../shared/realdata",
                   help="folder holding visp_franka/ and koide_st_handeye/")
    p.add_argument("--sets", nargs="*", default=None, help="only these sets (names as printed)")
    p.add_argument("--splits", type=int, default=30, help="random split-halves partitions (default 30)")
    p.add_argument("--seed", type=int, default=0, help="seed of the split halves and the control (default 0)")
    p.add_argument("--control-trials", type=int, default=20,
                   help="simulations of each set's geometry for the control (default 20; 0: none)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; return the exit status (0 pass or no data, 1 a set fails)."""
    args = parser().parse_args(argv)
    data_dir = Path(args.data)
    if not data_dir.is_dir():
        print(f"no real data at {data_dir}: skipped (pass --data DIR)")
        return 0
    sets = [s for s in rd.load_sets(data_dir) if args.sets is None or s.name in args.sets]
    if not sets:
        print(f"no known set under {data_dir}: skipped")
        return 0
    from gtsam_handeye.paper.opencv import check_conventions

    print(f"OpenCV wrappers' convention self-check: largest error {check_conventions():.1e} on noise-free data")
    methods = estimators()
    results = [evaluate_set(s, methods, args.splits, args.seed, args.control_trials) for s in sets]
    ctl = lambda r, key: f"{r['control'][key]:.2f}" if "control" in r else "-"
    print("\n" + format_table(
        ["set", "n", "reported", "rep/jk rot", "rep/jk tra", "target [0.7, 1.3]", "control rot", "control tra",
         "real/control rot", "real/control tra"],
        [[r["name"], r["stations"], (r["methods"][0]["covariance_check"] or {}).get("reported", "-"),
          f"{r['methods'][0]['ratio_rot']:.2f}", f"{r['methods'][0]['ratio_tra']:.2f}",
          verdict(r["pass"]), ctl(r, "ratio_rot"), ctl(r, "ratio_tra"), ctl(r, "relative_rot"),
          ctl(r, "relative_tra")] for r in results]))
    note = _jackknife_bias_note(results)
    if note:
        print(note)
    overall = all(r["pass"] for r in results)
    print(f"overall: {verdict(overall)}")
    if args.json:
        write_json(args.json, {"sets": results, "pass": overall})
    return 0 if overall else 1


if __name__ == "__main__":
    sys.exit(main())
