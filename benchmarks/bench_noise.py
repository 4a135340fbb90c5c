"""``gtsam_handeye.calibrate()`` and OpenCV against the Cramer-Rao bound (CRB) on realistic noise.

Noise: :mod:`gtsam_handeye.paper.noise_cases` (robot readings ``Exp(e_B) base_T_tcp Exp(e_T)``, camera
readings ``Exp(e_C) cam_T_target``, each error Gaussian in the SE(3) tangent); geometries:
:mod:`gtsam_handeye.paper.geometries`; the CRB (from the numerically differentiated loop residuals) and the
oracle: :mod:`gtsam_handeye.paper.crb`. Everything is eye-in-hand; the error of an estimate is that of
``tcp_T_cam``: rotation angle [deg] and translation distance [mm]
(``poses.pose_difference``), RMS over the trials. "x CRB" is ``RMS(error) / sqrt(mean(CRB trace))`` over
the same trials (rotation and translation blocks of the CRB's hand-eye marginal, rad^2 and m^2); an
efficient estimator has 1. Each ratio is printed with its Monte-Carlo standard error (delta method; about
3 % at 300 trials), and "x oracle" is the RMS error ratio to the oracle on the same trials, paired and so
far less noisy than the ratio to the CRB.

Parts:

1. **Gaussian**: each geometry (``paper``: the paper's 18 stations; ``cap``: 30 stations on a spherical
   cap, 0.3-0.7 m, tilts up to 65 deg) x each of the four cases of ``noise_cases.GAUSSIAN_CASES``:
   ``calibrate()`` default; ``calibrate(noise="paper")`` if that keyword is accepted (skipped otherwise);
   every OpenCV method of ``OPENCV_METHODS``; the oracle (ML with the true residual covariances, from
   Shah's closed form). Also the mean NEES ``xi^T inv(C) xi`` of ``result.covariance_hand_eye`` ``C``,
   with ``xi = Log(inv(estimate) @ truth)`` (GTSAM's tangent of the estimate, rotation first; equal to
   ``estimate.localCoordinates(truth)``), for the calibrate variants, and of the oracle's own
   Gauss-Newton covariance. ``--trials`` trials (default 300); trial k draws the geometry from
   ``default_rng([seed, k])`` (so every case and part sees the same geometries) and the noise from
   ``default_rng([seed, k, 1 + case index])``.
2. **Outliers**: ``robot_camera`` (case 3), paper geometry (``--outlier-geometry``), 0-50 % of the
   stations with a wrong camera pose, planar-target flips and gross errors separately
   (``noise_cases.simulate_measurements``; noise and outlier stations from ``default_rng([seed, k, 100])``,
   so all fractions and both kinds share the Gaussian noise and a larger fraction's outliers include a
   smaller one's). Methods: ``calibrate()``
   default, ``calibrate(robust="cauchy")``, and RANSAC + Park-Martin (:func:`ransac_park_martin`).
   Median and RMS errors over ``--outlier-trials`` trials (default ``--trials / 6``). On the paper
   geometry every camera is aimed at the target origin, which makes flipped stations mutually consistent
   (they agree with ``X Rz(pi)``, ``Z Rz(pi)``; see ``noise_cases``): from 50 % flips on, the two
   fronto-parallel stations (whose flip is a no-op) tip the balance and a consensus method is *expected*
   to pick the wrong solution (a 180 deg error); the cap geometry's off-origin aim points break this.
3. **Heavy tails**: case 3 with multivariate Student-t noise (nu = 3, the same covariances) on both
   geometries, ``--heavy-trials`` trials (default ``--trials / 3``), noise from
   ``default_rng([seed, k, 200])``; the Part 1 methods plus ``calibrate(robust="cauchy")``. The CRB shown
   is the Gaussian one of the same covariances (Student-t noise carries more information, so an estimator
   that exploits the tails can go below it).

Targets (each PASS/FAIL, about ``calibrate()`` default):

* in every geometry and Gaussian case: RMS rotation and translation error <= 1.05 x CRB, and <= the RMS
  error of every OpenCV method;
* with 40 % outliers (flips, and gross errors): RMS errors <= 1.2 x those without outliers;
* in every geometry and Gaussian case: mean NEES within 6 +- 15 % ([5.1, 6.9]).

The oracle's ratios (0.9-1.1 expected) validate the CRB and are reported as a self-check. The same
criteria are printed for the other calibrate variants for information. The exit code is 0 whether or not
the targets are met; it is non-zero only for an internal error (an exception outside a compared method;
a method that raises is counted as a failed trial of that method).

Run from the repository root (OpenCV is the optional extra ``bench``; without it the OpenCV columns and
the comparison with them are skipped)::

    python benchmarks/bench_noise.py [--trials 300] [--outlier-trials 50] [--heavy-trials 100] [--seed 0]
                                     [--workers 2] [--outlier-geometry paper|cap] [--quick] [--json FILE]

The default run took 9.3 min wall with 2 workers on a 2-core machine shared with another test run (60
outlier trials then; about 1100 s of worker time: Gaussian 440 s, outliers 585 s, heavy tails 77 s); with
the default of 50 outlier trials and idle cores it is less. The outlier part's cost is almost all
``calibrate(robust="cauchy")`` (0.15-0.4 s per call). The worker time of each part is printed at the end.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import gtsam_handeye as ghe
from _common import Verdicts, format_table, parallel_map, write_json
from gtsam_handeye.geometry.poses import pose_difference, se3_inv
from gtsam_handeye.paper import crb as cramer_rao
from gtsam_handeye.paper import geometries as geo
from gtsam_handeye.paper import noise_cases as nc
from gtsam_handeye.paper import opencv as opencv_methods
from gtsam_handeye.paper import simulation
from gtsam_handeye.paper.opencv import OPENCV_METHODS
from gtsam_handeye.start import initialization

TARGET_CRB_RATIO = 1.05
TARGET_OUTLIER_RATIO = 1.2
TARGET_OUTLIER_FRACTION = 0.4
TARGET_NEES = 6.0
TARGET_NEES_TOLERANCE = 0.15
ORACLE_RANGE = (0.9, 1.1)
OUTLIER_FRACTIONS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
OUTLIER_CASE = "robot_camera"
HEAVY_CASE = "robot_camera"
#: Trials per job sent to a worker process.
CHUNK = 10

DEFAULT = "calibrate"
PAPER_NOISE = "calibrate(noise=paper)"
CAUCHY = "calibrate(cauchy)"
ORACLE = "oracle"
RANSAC = "ransac+park"
#: The outlier sweep's reference: the default on the good stations alone (the outliers known and removed).
INLIERS_ONLY = "calibrate(good stations only)"
#: The keyword of the variant PAPER_NOISE (passed as a dict: it type-checks whether or not calibrate has it).
PAPER_NOISE_KWARGS: dict[str, Any] = {"noise": "paper"}

RANSAC_ROT_THRESHOLD_RAD = float(np.deg2rad(1.0))
"""RANSAC inlier threshold on a station's loop-residual rotation angle [rad] (1 deg)."""
RANSAC_TRA_THRESHOLD_M = 0.010
"""RANSAC inlier threshold on a station's loop-residual translation [m] (10 mm)."""
RANSAC_MAX_ITERATIONS = 300
RANSAC_CONFIDENCE = 0.999
RANSAC_REFITS = 3


# ------------------------------------------------------------------------------------------------
# The RANSAC baseline


def loop_errors(
    tcp_T_cam: np.ndarray, base_T_target: np.ndarray, base_T_tcp: np.ndarray, target_T_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per station, the rotation angle [rad] and translation length [m] of ``inv(P_i) @ base_T_tcp[i]``.

    ``P_i = base_T_target @ target_T_cam[i] @ inv(tcp_T_cam)`` is the predicted robot pose.

    Args:
        tcp_T_cam: (4, 4) hand-eye X [m].
        base_T_target: (4, 4) robot-world Z [m].
        base_T_tcp: (N, 4, 4) robot readings [m].
        target_T_cam: (N, 4, 4) camera poses in the target [m].

    Returns:
        ``(angles (N,), lengths (N,))``.
    """
    E = tcp_T_cam @ se3_inv(target_T_cam) @ se3_inv(base_T_target) @ base_T_tcp
    cos = np.clip((np.trace(E[:, :3, :3], axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return np.arccos(cos), np.linalg.norm(E[:, :3, 3], axis=1)


def _park_martin_fit(base_T_tcp: np.ndarray, target_T_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Park-Martin on the motions between all station pairs, then the robot-world pose from the stations."""
    i, j = np.triu_indices(len(base_T_tcp), k=1)
    tcp_motions = se3_inv(base_T_tcp[i]) @ base_T_tcp[j]
    cam_motions = se3_inv(target_T_cam[i]) @ target_T_cam[j]
    X = initialization.park_martin(tcp_motions, cam_motions)
    return X, initialization.robot_world_from_stations(X, base_T_tcp, target_T_cam)


def _ransac_iterations_needed(inlier_ratio: float) -> float:
    """Samples needed to draw 3 inliers at least once with probability ``RANSAC_CONFIDENCE`` (inf if none)."""
    p_good = inlier_ratio**3
    if p_good >= 1.0:
        return 0.0
    if p_good <= 0.0 or math.log1p(-p_good) == 0.0:
        return math.inf
    return math.log(1 - RANSAC_CONFIDENCE) / math.log1p(-p_good)


def ransac_park_martin(
    base_T_tcp: np.ndarray, cam_T_target: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC over minimal sets of 3 stations with Park-Martin, then a refit on the inliers.

    Each iteration fits Park-Martin to the 3 motions of 3 random stations (and the robot-world pose to
    them, :func:`gtsam_handeye.start.initialization.robot_world_from_stations`), and scores every station by
    MSAC: ``min(angle^2 / a^2, 1) + min(length^2 / l^2, 1)`` of its loop error (:func:`loop_errors`), with
    ``a`` = 1 deg and ``l`` = 10 mm; the inliers have both below the thresholds. It stops after
    ``RANSAC_MAX_ITERATIONS`` or once a sample of inliers has been drawn with probability 0.999 (from the
    best inlier ratio). The best model's inliers are then refitted (Park-Martin on all their pairs), the
    inliers recomputed and refitted again, up to 3 times until they stop changing.

    Args:
        base_T_tcp: (N, 4, 4) robot readings [m].
        cam_T_target: (N, 4, 4) camera readings [m].
        rng: source of the random samples.

    Returns:
        ``(tcp_T_cam (4, 4), base_T_target (4, 4), inliers (N,) bool)``.

    Raises:
        RuntimeError: no sample gave a model with at least 3 inliers.
    """
    target_T_cam = se3_inv(cam_T_target)
    n = len(base_T_tcp)
    best: tuple[float, np.ndarray] | None = None
    needed, iteration = float(RANSAC_MAX_ITERATIONS), 0

    def score(X: np.ndarray, Z: np.ndarray) -> tuple[float, np.ndarray]:
        rot, tra = loop_errors(X, Z, base_T_tcp, target_T_cam)
        a, b = (rot / RANSAC_ROT_THRESHOLD_RAD) ** 2, (tra / RANSAC_TRA_THRESHOLD_M) ** 2
        return float(np.sum(np.minimum(a, 1.0) + np.minimum(b, 1.0))), (a < 1.0) & (b < 1.0)

    while iteration < min(needed, RANSAC_MAX_ITERATIONS):
        iteration += 1
        sample = rng.choice(n, 3, replace=False)
        try:
            X, Z = _park_martin_fit(base_T_tcp[sample], target_T_cam[sample])
        except (ValueError, np.linalg.LinAlgError):
            continue
        cost, inliers = score(X, Z)
        if best is None or cost < best[0]:
            best = (cost, inliers)
            needed = _ransac_iterations_needed(float(inliers.mean()))
    if best is None or best[1].sum() < 3:
        raise RuntimeError("RANSAC: no model with at least 3 inliers")
    inliers = best[1]
    for _ in range(RANSAC_REFITS):
        X, Z = _park_martin_fit(base_T_tcp[inliers], target_T_cam[inliers])
        _, new = score(X, Z)
        if new.sum() < 3 or np.array_equal(new, inliers):
            break
        inliers = new
    return X, Z, inliers


# ------------------------------------------------------------------------------------------------
# One trial


@dataclass(frozen=True)
class Job:
    """A batch of trials for one worker: one part, geometry, case and (outliers) fraction and kind."""

    part: str  # "gaussian", "outliers" or "heavy"
    geometry: str
    case: str
    seed: int
    ks: tuple[int, ...]
    paper_noise: bool
    opencv: bool
    fraction: float = 0.0
    kind: str | None = None


def _calibrate_runs(job: Job) -> dict[str, Callable[[np.ndarray, np.ndarray], Any]]:
    """The calibrate variants of a part by name: ``f(base_T_tcp, cam_T_target) -> CalibrationResult``."""
    runs: dict[str, Callable[[np.ndarray, np.ndarray], Any]] = {DEFAULT: ghe.calibrate}
    if job.part != "outliers" and job.paper_noise:
        runs[PAPER_NOISE] = lambda A, C: ghe.calibrate(A, C, **PAPER_NOISE_KWARGS)
    if job.part != "gaussian":
        runs[CAUCHY] = lambda A, C: ghe.calibrate(A, C, robust="cauchy")
    return runs


def _record(out: dict[str, Any], name: str, fn: Callable[[], tuple[np.ndarray, np.ndarray | None]],
            truth: np.ndarray) -> None:
    """Run one method; store its errors [rad, m] and NEES (if it returns a covariance), or its failure."""
    try:
        estimate, covariance = fn()
        rot, tra = pose_difference(estimate, truth)
        if not (np.all(np.isfinite(estimate)) and math.isfinite(rot) and math.isfinite(tra)):
            raise FloatingPointError("non-finite result")
    except Exception as exc:  # a compared method failing is a result, not an internal error
        out["failures"][name] = f"{type(exc).__name__}: {exc}"
        return
    out["rot"][name], out["tra"][name] = rot, tra
    if covariance is not None:
        out["nees"][name] = cramer_rao.nees(estimate, truth, covariance)


def run_trial(job: Job, k: int) -> dict[str, Any]:
    """One trial of ``job``: its CRB and every method's errors (plain, picklable values)."""
    truth = geo.GEOMETRIES[job.geometry](np.random.default_rng([job.seed, k]))
    case = nc.CASES[job.case]
    if job.part == "heavy":
        case = nc.heavy_tailed(case)
    noise_stream = {"gaussian": 1 + nc.GAUSSIAN_CASES.index(job.case), "outliers": 100, "heavy": 200}[job.part]
    data = nc.simulate_measurements(truth, case, np.random.default_rng([job.seed, k, noise_stream]),
                                    job.fraction, job.kind)
    X_true = truth.tcp_T_mounted
    out: dict[str, Any] = {"k": k, "rot": {}, "tra": {}, "nees": {}, "failures": {}}
    start = time.perf_counter()
    A, C = data.base_T_tcp, data.cam_T_target
    for name, run in _calibrate_runs(job).items():
        def calibrated(run: Callable[[np.ndarray, np.ndarray], Any] = run) -> tuple[np.ndarray, np.ndarray]:
            r = run(A, C)
            return r.hand_eye.matrix(), np.asarray(r.covariance_hand_eye)

        _record(out, name, calibrated, X_true)
    if job.part == "outliers":
        good = ~data.outliers

        def inliers_only() -> tuple[np.ndarray, np.ndarray]:
            r = ghe.calibrate(A[good], C[good])
            return r.hand_eye.matrix(), np.asarray(r.covariance_hand_eye)

        _record(out, INLIERS_ONLY, inliers_only, X_true)
        rng = np.random.default_rng([job.seed, k, 300])
        _record(out, RANSAC, lambda: (ransac_park_martin(A, C, rng)[0], None), X_true)
        out["seconds"] = time.perf_counter() - start
        return out
    covs = cramer_rao.residual_covariances(truth, case)
    crb = cramer_rao.cramer_rao_bound(truth, covs)
    out["crb_rot"], out["crb_tra"] = crb.rot_rms_rad, crb.tra_rms_m
    if job.opencv:
        for name, method in OPENCV_METHODS.items():
            def solved(method: Any = method) -> tuple[np.ndarray, None]:
                return method(A, C).tcp_T_cam, None

            _record(out, name, solved, X_true)

    def oracle() -> tuple[np.ndarray, np.ndarray]:
        o = cramer_rao.oracle_ml(A, C, covs)
        return o.tcp_T_mounted, o.covariance[:6, :6]

    _record(out, ORACLE, oracle, X_true)
    out["seconds"] = time.perf_counter() - start
    return out


def run_job(job: Job) -> list[dict[str, Any]]:
    """All trials of a job (the function the worker processes run)."""
    return [run_trial(job, k) for k in job.ks]


# ------------------------------------------------------------------------------------------------
# Statistics and tables


@dataclass
class Stats:
    """One method's results over the trials of one configuration (errors in rad and m)."""

    ks: list[int] = field(default_factory=list)
    rot: list[float] = field(default_factory=list)
    tra: list[float] = field(default_factory=list)
    crb_rot: list[float] = field(default_factory=list)
    crb_tra: list[float] = field(default_factory=list)
    nees: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)

    def rms(self) -> tuple[float, float]:
        """RMS rotation [rad] and translation [m] error (NaN without successful trials)."""
        if not self.rot:
            return math.nan, math.nan
        return float(np.sqrt(np.mean(np.square(self.rot)))), float(np.sqrt(np.mean(np.square(self.tra))))

    def median(self) -> tuple[float, float]:
        """Median rotation [rad] and translation [m] error."""
        if not self.rot:
            return math.nan, math.nan
        return float(np.median(self.rot)), float(np.median(self.tra))

    def ratios(self) -> tuple[float, float]:
        """``RMS(error) / sqrt(mean(CRB trace))`` for rotation and translation, over the successful trials."""
        if not self.rot or not self.crb_rot:
            return math.nan, math.nan
        return (float(np.sqrt(np.sum(np.square(self.rot)) / np.sum(np.square(self.crb_rot)))),
                float(np.sqrt(np.sum(np.square(self.tra)) / np.sum(np.square(self.crb_tra)))))

    def ratio_errors(self) -> tuple[float, float]:
        """Monte-Carlo standard errors of :meth:`ratios` (delta method on the ratio of the mean squares)."""
        if len(self.rot) < 2 or not self.crb_rot:
            return math.nan, math.nan
        out = []
        for e, c, r in ((self.rot, self.crb_rot, self.ratios()[0]), (self.tra, self.crb_tra, self.ratios()[1])):
            e2, c2 = np.square(e), np.square(c)
            se_r2 = np.std(e2 - r**2 * c2, ddof=1) / (np.sqrt(len(e2)) * np.mean(c2))
            out.append(float(se_r2 / (2 * r)))
        return out[0], out[1]

    def paired(self, other: Stats) -> tuple[float, float]:
        """RMS error ratio to ``other`` (rotation, translation) over the trials both succeeded on."""
        mine = {k: (r, t) for k, r, t in zip(self.ks, self.rot, self.tra)}
        theirs = {k: (r, t) for k, r, t in zip(other.ks, other.rot, other.tra)}
        common = [k for k in mine if k in theirs]
        if not common:
            return math.nan, math.nan
        a, b = np.array([mine[k] for k in common]), np.array([theirs[k] for k in common])
        return (float(np.sqrt(np.sum(a[:, 0] ** 2) / np.sum(b[:, 0] ** 2))),
                float(np.sqrt(np.sum(a[:, 1] ** 2) / np.sum(b[:, 1] ** 2))))

    def mean_nees(self) -> float:
        """Mean NEES (NaN if none)."""
        return float(np.mean(self.nees)) if self.nees else math.nan

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary and the per-trial errors [rad, m]."""
        rms, med, ratio, se = self.rms(), self.median(), self.ratios(), self.ratio_errors()
        return {"rms_rot_deg": math.degrees(rms[0]), "rms_tra_mm": 1e3 * rms[1],
                "median_rot_deg": math.degrees(med[0]), "median_tra_mm": 1e3 * med[1],
                "rot_over_crb": ratio[0], "tra_over_crb": ratio[1], "rot_over_crb_se": se[0],
                "tra_over_crb_se": se[1], "mean_nees": self.mean_nees(), "trials": len(self.rot),
                "failures": self.failures, "trial": self.ks, "rot_rad": self.rot, "tra_m": self.tra}


def collect(trials: Sequence[dict[str, Any]]) -> dict[str, Stats]:
    """Per-method :class:`Stats` from the trial records, methods in first-seen order."""
    stats: dict[str, Stats] = {}
    for t in trials:
        for name in list(t["rot"]) + list(t["failures"]):
            s = stats.setdefault(name, Stats())
            if name in t["failures"]:
                s.failures.append(f"trial {t['k']}: {t['failures'][name]}")
                continue
            s.ks.append(t["k"])
            s.rot.append(t["rot"][name])
            s.tra.append(t["tra"][name])
            if "crb_rot" in t:
                s.crb_rot.append(t["crb_rot"])
                s.crb_tra.append(t["crb_tra"])
            if name in t["nees"]:
                s.nees.append(t["nees"][name])
    order = [DEFAULT, INLIERS_ONLY, PAPER_NOISE, CAUCHY, RANSAC, *OPENCV_METHODS, ORACLE]
    return {name: stats[name] for name in order if name in stats}


def crb_rms(trials: Sequence[dict[str, Any]]) -> tuple[float, float]:
    """``sqrt(mean(CRB trace))`` over all trials: rotation [rad], translation [m]."""
    return (float(np.sqrt(np.mean([t["crb_rot"] ** 2 for t in trials]))),
            float(np.sqrt(np.mean([t["crb_tra"] ** 2 for t in trials]))))


def _f(x: float, digits: int = 4) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def _pm(x: float, se: float) -> str:
    return f"{_f(x, 3)} +-{_f(se, 3)}"


def crb_table(stats: dict[str, Stats]) -> str:
    """Rows per method: RMS errors, their ratio to the CRB (+- Monte-Carlo SE), to the oracle, NEES, failures."""
    rows = []
    oracle = stats.get(ORACLE)
    for name, s in stats.items():
        rms, ratio, se = s.rms(), s.ratios(), s.ratio_errors()
        vs = s.paired(oracle) if oracle is not None else (math.nan, math.nan)
        rows.append([name, _f(math.degrees(rms[0])), _pm(ratio[0], se[0]), _f(1e3 * rms[1]), _pm(ratio[1], se[1]),
                     f"{_f(vs[0], 3)} / {_f(vs[1], 3)}", _f(s.mean_nees(), 2), len(s.failures)])
    return format_table(["method", "RMS rot deg", "rot x CRB", "RMS tra mm", "tra x CRB", "x oracle rot / tra",
                         "mean NEES", "failed"], rows)


def ratio_summary(results: dict[tuple[str, str], dict[str, Stats]], geometry: str, cases: Sequence[str]) -> str:
    """One geometry: rows per method, columns ``rot/tra x CRB`` per case."""
    names: list[str] = []
    for case in cases:
        names += [n for n in results[(geometry, case)] if n not in names]
    rows = []
    for name in names:
        row = [name]
        for case in cases:
            s = results[(geometry, case)].get(name)
            r = s.ratios() if s else (math.nan, math.nan)
            row.append(f"{_f(r[0], 2)} / {_f(r[1], 2)}")
        rows.append(row)
    return format_table(["x CRB (rot / tra)", *[f"({i + 1}) {c}" for i, c in enumerate(cases)]], rows)


def outlier_table(sweep: dict[float, dict[str, Stats]]) -> str:
    """Rows per fraction, per method ``median / RMS`` rotation [deg] and translation [mm]."""
    names = [n for n in (DEFAULT, INLIERS_ONLY, CAUCHY, RANSAC) if any(n in s for s in sweep.values())]
    headers = ["outliers"] + [f"{n} {q}" for n in names for q in ("rot deg med/RMS", "tra mm med/RMS")]
    rows = []
    for fraction, stats in sweep.items():
        row = [f"{round(100 * fraction)} %"]
        for n in names:
            s = stats.get(n, Stats())
            (mr, mt), (rr, rt) = s.median(), s.rms()
            fail = f" ({len(s.failures)} failed)" if s.failures else ""
            row += [f"{_f(math.degrees(mr), 3)}/{_f(math.degrees(rr), 3)}{fail}",
                    f"{_f(1e3 * mt, 3)}/{_f(1e3 * rt, 3)}"]
        rows.append(row)
    return format_table(headers, rows)


# ------------------------------------------------------------------------------------------------
# Targets


def crb_verdicts(v: Verdicts, label: str, stats: dict[str, Stats], opencv: bool) -> None:
    """Part 1 targets of one geometry and case (and the same checks of the other variants for information)."""
    cv = {n: s.rms() for n, s in stats.items() if n in OPENCV_METHODS and s.rot}
    for name in (DEFAULT, PAPER_NOISE):
        if name not in stats:
            continue
        s, target = stats[name], name == DEFAULT
        (rr, rt), (rms_rot, rms_tra) = s.ratios(), s.rms()
        ok = not s.failures and rr <= TARGET_CRB_RATIO and rt <= TARGET_CRB_RATIO
        sr, st = s.ratio_errors()
        v.add(ok, f"{label}: {name} within {TARGET_CRB_RATIO} x CRB: rot {_pm(rr, sr)}, tra {_pm(rt, st)}", target)
        if opencv and cv:
            best_rot, best_tra = min(cv, key=lambda n: cv[n][0]), min(cv, key=lambda n: cv[n][1])
            ok = not s.failures and rms_rot <= cv[best_rot][0] and rms_tra <= cv[best_tra][1]
            v.add(ok, f"{label}: {name} <= every OpenCV method: rot {_f(math.degrees(rms_rot))} vs {best_rot} "
                      f"{_f(math.degrees(cv[best_rot][0]))} deg, tra {_f(1e3 * rms_tra)} vs {best_tra} "
                      f"{_f(1e3 * cv[best_tra][1])} mm", target)
        lo, hi = TARGET_NEES * (1 - TARGET_NEES_TOLERANCE), TARGET_NEES * (1 + TARGET_NEES_TOLERANCE)
        v.add(lo <= s.mean_nees() <= hi, f"{label}: {name} mean NEES {_f(s.mean_nees(), 2)} in [{lo:.1f}, {hi:.1f}]",
              target)
    if ORACLE in stats:
        (rr, rt), (sr, st) = stats[ORACLE].ratios(), stats[ORACLE].ratio_errors()
        ok = all(ORACLE_RANGE[0] <= r <= ORACLE_RANGE[1] for r in (rr, rt))
        v.add(ok, f"{label}: self-check, oracle / CRB in {list(ORACLE_RANGE)}: rot {_pm(rr, sr)}, "
                  f"tra {_pm(rt, st)}", False)


def outlier_verdicts(v: Verdicts, kind: str, sweep: dict[float, dict[str, Stats]]) -> None:
    """Part 2 targets: RMS errors at 40 % outliers within 1.2 x the clean ones."""
    for name in (DEFAULT, CAUCHY, RANSAC):
        clean, dirty = sweep[0.0].get(name), sweep[TARGET_OUTLIER_FRACTION].get(name)
        if clean is None or dirty is None:
            continue
        (cr, ct), (dr, dt) = clean.rms(), dirty.rms()
        ok = not dirty.failures and dr <= TARGET_OUTLIER_RATIO * cr and dt <= TARGET_OUTLIER_RATIO * ct
        v.add(ok, f"{kind}, {round(100 * TARGET_OUTLIER_FRACTION)} % outliers: {name} RMS <= {TARGET_OUTLIER_RATIO} x "
                  f"clean: rot {_f(dr / cr, 2)} x, tra {_f(dt / ct, 2)} x", name == DEFAULT)
    # The clean error is of all stations; at 40 % outliers only 60 % of them carry information, so the
    # bound itself grows by about 1/sqrt(0.6) = 1.29: the achievable reference is the good stations alone.
    dirty, good = sweep[TARGET_OUTLIER_FRACTION].get(DEFAULT), sweep[TARGET_OUTLIER_FRACTION].get(INLIERS_ONLY)
    if dirty is not None and good is not None:
        (gr, gt), (dr, dt) = good.rms(), dirty.rms()
        ok = not dirty.failures and dr <= TARGET_OUTLIER_RATIO * gr and dt <= TARGET_OUTLIER_RATIO * gt
        v.add(ok, f"{kind}, {round(100 * TARGET_OUTLIER_FRACTION)} % outliers: {DEFAULT} RMS <= "
                  f"{TARGET_OUTLIER_RATIO} x the same on the good stations alone: rot {_f(dr / gr, 2)} x, "
                  f"tra {_f(dt / gt, 2)} x", False)


# ------------------------------------------------------------------------------------------------
# Main


def paper_noise_supported() -> tuple[bool, str]:
    """Whether ``calibrate(noise="paper")`` runs, and why not."""
    d = simulation.simulate(0, 1)
    try:
        ghe.calibrate(d.base_T_tcp, d.cam_T_target, **PAPER_NOISE_KWARGS)
    except TypeError as exc:
        return False, f"calibrate() does not accept noise= ({exc})"
    except Exception as exc:
        return False, f"calibrate(noise='paper') fails: {type(exc).__name__}: {exc}"
    return True, ""


def jobs_for(part: str, geometry: str, case: str, seed: int, trials: int, paper_noise: bool, opencv: bool,
             fraction: float = 0.0, kind: str | None = None) -> list[Job]:
    """The trials 0..trials-1 of one configuration, in chunks of :data:`CHUNK`."""
    return [Job(part, geometry, case, seed, tuple(range(lo, min(lo + CHUNK, trials))), paper_noise, opencv,
                fraction, kind) for lo in range(0, trials, CHUNK)]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the three parts, print the tables and the verdicts; return 0 (targets are reported, not enforced)."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=300, help="trials per geometry and case (default 300)")
    parser.add_argument("--outlier-trials", type=int, default=None,
                        help="trials per outlier fraction and kind (default: trials / 6)")
    parser.add_argument("--heavy-trials", type=int, default=None,
                        help="trials per geometry of the heavy-tailed part (default: trials / 3)")
    parser.add_argument("--outlier-geometry", choices=list(geo.GEOMETRIES), default="paper",
                        help="geometry of the outlier sweep (default paper)")
    parser.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2; 1 = in this process)")
    parser.add_argument("--quick", action="store_true",
                        help="a smoke run: 20 trials, 10 per outlier fraction and heavy-tailed geometry")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    trials = 20 if args.quick else args.trials
    outlier_trials = 10 if args.quick else (args.outlier_trials or max(1, trials // 6))
    heavy_trials = 10 if args.quick else (args.heavy_trials or max(1, trials // 3))
    start = time.perf_counter()

    opencv = opencv_methods.available()
    if opencv:
        import cv2

        worst = opencv_methods.check_conventions()
        print(f"OpenCV {cv2.__version__}: frame conventions checked on noise-free data (largest error {worst:.1e})")
    else:
        print("OpenCV not installed (pip install '.[bench]'): its methods and the comparison are skipped")
    paper_noise, why = paper_noise_supported()
    print(f"calibrate(noise='paper'): {'measured' if paper_noise else 'skipped: ' + why}")
    print(f"{trials} trials per geometry and Gaussian case, {outlier_trials} per outlier fraction and kind, "
          f"{heavy_trials} per heavy-tailed geometry; seed {args.seed}; {args.workers} workers")
    print("\ncases (per-axis std; noise_cases.CASES):")
    for name in (*nc.GAUSSIAN_CASES,):
        print(f"  ({nc.GAUSSIAN_CASES.index(name) + 1}) {name}: {nc.CASES[name].description}")

    # Every job of all three parts in one pool.
    configs: list[tuple[str, tuple[Any, ...], list[Job]]] = []
    for geometry in geo.GEOMETRIES:
        for case in nc.GAUSSIAN_CASES:
            configs.append(("gaussian", (geometry, case),
                            jobs_for("gaussian", geometry, case, args.seed, trials, paper_noise, opencv)))
    for kind in nc.OUTLIER_KINDS:
        for fraction in OUTLIER_FRACTIONS:
            if fraction == 0.0 and kind != nc.OUTLIER_KINDS[0]:
                continue  # no outliers: the same data for both kinds
            configs.append(("outliers", (kind, fraction),
                            jobs_for("outliers", args.outlier_geometry, OUTLIER_CASE, args.seed, outlier_trials,
                                     paper_noise, opencv, fraction, kind if fraction else None)))
    for geometry in geo.GEOMETRIES:
        configs.append(("heavy", (geometry,), jobs_for("heavy", geometry, HEAVY_CASE, args.seed, heavy_trials,
                                                       paper_noise, opencv)))
    all_jobs = [job for _, _, jobs in configs for job in jobs]
    outputs = iter(parallel_map(run_job, all_jobs, args.workers))
    records: dict[tuple[str, tuple[Any, ...]], list[dict[str, Any]]] = {}
    for part, key, jobs in configs:
        records[(part, key)] = [t for _ in jobs for t in next(outputs)]

    verdicts = Verdicts()
    payload: dict[str, Any] = {
        "benchmark": "noise", "trials": trials, "outlier_trials": outlier_trials, "heavy_trials": heavy_trials,
        "seed": args.seed, "outlier_geometry": args.outlier_geometry,
        "opencv": opencv, "paper_noise": paper_noise,
        "cases": {name: c.description for name, c in nc.CASES.items()}, "gaussian": {}, "outliers": {}, "heavy": {}}

    print("\n== Part 1: Gaussian noise, error of tcp_T_cam against the CRB ==")
    gaussian: dict[tuple[str, str], dict[str, Stats]] = {}
    for geometry in geo.GEOMETRIES:
        for i, case in enumerate(nc.GAUSSIAN_CASES):
            trial_records = records[("gaussian", (geometry, case))]
            stats = gaussian[(geometry, case)] = collect(trial_records)
            crb_rot, crb_tra = crb_rms(trial_records)
            print(f"\n{geometry} geometry, ({i + 1}) {case}: CRB RMS rot {math.degrees(crb_rot):.4f} deg, "
                  f"tra {1e3 * crb_tra:.4f} mm")
            print(crb_table(stats))
            crb_verdicts(verdicts, f"{geometry} ({i + 1}) {case}", stats, opencv)
            payload["gaussian"][f"{geometry}/{case}"] = {
                "crb_rms_rot_deg": math.degrees(crb_rot), "crb_rms_tra_mm": 1e3 * crb_tra,
                "methods": {n: s.summary() for n, s in stats.items()}}
    for geometry in geo.GEOMETRIES:
        print(f"\n{geometry} geometry, ratio to the CRB (rotation / translation):")
        print(ratio_summary(gaussian, geometry, nc.GAUSSIAN_CASES))

    print(f"\n== Part 2: outliers, {OUTLIER_CASE} on the {args.outlier_geometry} geometry, error of tcp_T_cam ==")
    for kind in nc.OUTLIER_KINDS:
        sweep = {fraction: collect(records[("outliers", (kind if fraction else nc.OUTLIER_KINDS[0], fraction))])
                 for fraction in OUTLIER_FRACTIONS}
        print(f"\n{kind} outliers (median / RMS over {outlier_trials} trials):")
        print(outlier_table(sweep))
        for stats in sweep.values():
            for name, s in stats.items():
                for failure in s.failures[:3]:
                    print(f"  {name} failed: {failure}")
        outlier_verdicts(verdicts, kind, sweep)
        payload["outliers"][kind] = {f"{round(100 * f)}": {n: s.summary() for n, s in st.items()}
                                     for f, st in sweep.items()}

    print(f"\n== Part 3: heavy tails, {HEAVY_CASE} with Student-t noise (nu = {nc.DEFAULT_NU:g}) ==")
    for geometry in geo.GEOMETRIES:
        trial_records = records[("heavy", (geometry,))]
        stats = collect(trial_records)
        crb_rot, crb_tra = crb_rms(trial_records)
        print(f"\n{geometry} geometry: Gaussian CRB of the same covariances: rot {math.degrees(crb_rot):.4f} deg, "
              f"tra {1e3 * crb_tra:.4f} mm")
        print(crb_table(stats))
        payload["heavy"][geometry] = {"crb_rms_rot_deg": math.degrees(crb_rot), "crb_rms_tra_mm": 1e3 * crb_tra,
                                      "methods": {n: s.summary() for n, s in stats.items()}}

    verdicts.print()
    worker_s = {part: sum(t.get("seconds", 0.0) for (p, _), ts in records.items() if p == part for t in ts)
                for part in ("gaussian", "outliers", "heavy")}
    print("worker time: " + ", ".join(f"{part} {s:.0f} s" for part, s in worker_s.items()))
    payload["worker_seconds"] = worker_s
    payload["verdicts"] = verdicts.json()
    elapsed = time.perf_counter() - start
    print(f"wall time {elapsed:.0f} s")
    payload["wall_time_s"] = elapsed
    if args.json:
        write_json(args.json, payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
