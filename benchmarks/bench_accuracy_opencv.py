"""Accuracy of ``gtsam_handeye.calibrate()`` against OpenCV's hand-eye solvers on the paper's simulation.

Set-up (Strobl & Hirzinger 2006, Sec. IV): 18 eye-in-hand stations, random ``tcp_T_cam`` and
``base_T_target`` with |t| = 30 cm, robot readings perturbed with noise model #1 (independent pose noise
per station) or #2 (noise on each consecutive motion, the pose error accumulates); trial k uses
``simulate(seed + k, noise_model)``, so both noise models see the same geometries.

Methods, all eye-in-hand, every one run on both noise models:

* ``SE``: ``ghe.calibrate(..., formulation="AX=ZB", noise="paper")``, the paper's metric with automatic weighting;
* ``se``: ``ghe.calibrate(..., formulation="AX=XB", noise="paper")`` (consecutive motions), likewise;
* ``SE+``, ``se+``: the same formulations with the package's default (``noise="auto"``: the Gaussian noise
  model with re-estimated variance components, ``robust="auto"``);
* ``cv2.calibrateHandEye`` (AX=XB): TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS;
* ``cv2.calibrateRobotWorldHandEye`` (AX=ZB): SHAH, LI.

Measured per method and noise model: RMS over the trials of the ``tcp_T_cam`` rotation error [deg] and
translation error [mm] (``poses.pose_difference(estimate, truth)``), the worst trial, and the mean wall time
per call [ms]. Verdict: ``SE`` under noise #1 and ``se`` under noise #2 must each have a lower RMS rotation
*and* a lower RMS translation error than the best OpenCV method for that quantity; exit code 1 if not.

The OpenCV wrappers are the registry entries :data:`gtsam_handeye.paper.opencv.OPENCV_METHODS` (named
here without their ``cv_`` prefix). Before anything else the script checks every frame convention on
noise-free data (noise model 0) with :func:`gtsam_handeye.paper.opencv.check_conventions`: each method must recover
``tcp_T_cam`` and ``base_T_target`` to :data:`SELF_CHECK_TOL`, else it stops with an AssertionError
(``ConventionCheckError``). OpenCV is the optional extra ``bench``.

Run from the repository root::

    pip install '.[bench]'
    python benchmarks/bench_accuracy_opencv.py [--trials 100] [--seed 0] [--json FILE]
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from _common import PAPER_NAMES, error_deg_mm, format_table, run_calibrate, timed, verdict, write_json
from gtsam_handeye.paper import opencv as opencv_methods
from gtsam_handeye.paper import simulation
from gtsam_handeye.paper.methods import MethodFunction, MethodResult
from gtsam_handeye.paper.opencv import OPENCV_METHODS, SELF_CHECK_TOL

#: OpenCV method names as printed here (without the package's ``cv_`` prefix) -> the package's names.
OPENCV_NAMES = {name.removeprefix("cv_"): name for name in OPENCV_METHODS}
SELF_CHECK_SEEDS = (0, 1, 2)
NOISE_MODELS = {1: "noise #1 (pose)", 2: "noise #2 (motion)"}
#: The package's method that each noise model favours (paper, Sec. V).
CHAMPION = {1: "SE", 2: "se"}


def ghe_method(formulation: str, noise: str = "paper") -> MethodFunction:
    """``ghe.calibrate`` with automatic weighting in ``formulation``, as a method function (``ratio`` ignored).

    ``base_T_target`` is the one ``calibrate`` returns (for AX=XB refined with the paper's metric).
    """

    def run(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None) -> MethodResult:
        r = run_calibrate(base_T_tcp, cam_T_target, formulation, noise)
        return MethodResult(r.hand_eye.matrix(), r.robot_world.matrix(), r.sigma_tra / r.sigma_rot)

    return run


def methods() -> dict[str, MethodFunction]:
    """Every compared method by name: the package's two, then OpenCV's seven (registry entries)."""
    out: dict[str, MethodFunction] = {PAPER_NAMES[f]: ghe_method(f) for f in ("AX=ZB", "AX=XB")}
    out.update({PAPER_NAMES[f] + "+": ghe_method(f, "auto") for f in ("AX=ZB", "AX=XB")})
    out.update({short: OPENCV_METHODS[name] for short, name in OPENCV_NAMES.items()})
    return out


def kind(name: str) -> str:
    """Short description of a method: its formulation and source."""
    if name.rstrip("+") in ("SE", "se"):
        return ("AX=ZB" if name.startswith("SE") else "AX=XB") + " ghe" + (" default" if name.endswith("+") else "")
    return OPENCV_METHODS[OPENCV_NAMES[name]].formulation + " cv2"


@dataclass
class Stats:
    """Errors and times of one method over the trials of one noise model."""

    rot_deg: list[float] = field(default_factory=list)
    tra_mm: list[float] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    times_s: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)

    def add(self, seed: int, rot_deg: float, tra_mm: float, time_s: float) -> None:
        """Record one successful trial."""
        self.seeds.append(seed)
        self.rot_deg.append(rot_deg)
        self.tra_mm.append(tra_mm)
        self.times_s.append(time_s)

    def rms(self) -> tuple[float, float]:
        """RMS rotation [deg] and translation [mm] error over the successful trials (NaN if none)."""
        if not self.seeds:
            return math.nan, math.nan
        return float(np.sqrt(np.mean(np.square(self.rot_deg)))), float(np.sqrt(np.mean(np.square(self.tra_mm))))

    def worst(self) -> tuple[float, int, float, int]:
        """Largest rotation error [deg] and its seed, largest translation error [mm] and its seed."""
        i, j = int(np.argmax(self.rot_deg)), int(np.argmax(self.tra_mm))
        return self.rot_deg[i], self.seeds[i], self.tra_mm[j], self.seeds[j]


def run_trials(all_methods: dict[str, MethodFunction], noise_model: int, seed: int, trials: int) -> dict[str, Stats]:
    """Every method on ``trials`` simulated data sets ``simulate(seed + k, noise_model)``.

    A method that raises or returns a non-finite pose is recorded as a failure of that trial (seed and error).
    """
    stats = {name: Stats() for name in all_methods}
    for k in range(trials):
        d = simulation.simulate(seed + k, noise_model)
        for name, method in all_methods.items():
            try:
                result, elapsed = timed(functools.partial(method, d.base_T_tcp, d.cam_T_target))
                X = result.tcp_T_cam
            except Exception as exc:
                stats[name].failures.append(f"seed {seed + k}: {type(exc).__name__}: {exc}")
                continue
            rot, tra = error_deg_mm(X, d.tcp_T_cam)
            if not (np.all(np.isfinite(X)) and math.isfinite(rot) and math.isfinite(tra)):
                stats[name].failures.append(f"seed {seed + k}: non-finite result")
                continue
            stats[name].add(seed + k, rot, tra, elapsed)
    return stats


def compare(stats: dict[str, Stats], champion: str) -> tuple[bool, str]:
    """Whether ``champion`` beats the best OpenCV method in RMS rotation and in RMS translation, and a summary."""
    opencv = {name: s.rms() for name, s in stats.items() if name.rstrip("+") not in PAPER_NAMES.values()}
    best_rot = min(opencv, key=lambda n: opencv[n][0])
    best_tra = min(opencv, key=lambda n: opencv[n][1])
    rot, tra = stats[champion].rms()
    ok = not stats[champion].failures and rot < opencv[best_rot][0] and tra < opencv[best_tra][1]
    text = (f"{champion}: {rot:.4f} deg / {tra:.4f} mm vs OpenCV best rotation {best_rot} {opencv[best_rot][0]:.4f} "
            f"deg, best translation {best_tra} {opencv[best_tra][1]:.4f} mm -> {verdict(ok)}")
    return ok, text


def table(stats: dict[str, Stats]) -> str:
    """The per-method table of one noise model."""
    rows = []
    for name, s in stats.items():
        rms_rot, rms_tra = s.rms()
        worst = s.worst() if s.seeds else (math.nan, -1, math.nan, -1)
        rows.append([name, kind(name), f"{rms_rot:.4f}", f"{rms_tra:.4f}", f"{worst[0]:.4f} ({worst[1]})",
                     f"{worst[2]:.4f} ({worst[3]})", f"{1e3 * np.mean(s.times_s):.2f}" if s.times_s else "-",
                     len(s.failures)])
    headers = ["method", "kind", "RMS rot deg", "RMS tra mm", "max rot deg (seed)", "max tra mm (seed)",
               "mean ms", "failed"]
    return format_table(headers, rows)


def main(argv: Sequence[str] | None = None) -> int:
    """Self-check, run the trials, print the tables and verdicts; return 0, 1 (a verdict fails) or 2 (no cv2)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=100, help="Monte Carlo trials per noise model (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="trial k uses seed + k (default 0)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if not opencv_methods.available():
        print("OpenCV is needed for this benchmark: pip install '.[bench]' (or opencv-python-headless)",
              file=sys.stderr)
        return 2

    import cv2  # available, checked above

    all_methods = methods()
    worst = opencv_methods.check_conventions(SELF_CHECK_SEEDS, all_methods, SELF_CHECK_TOL)
    print(f"convention self-check on noise-free data (seeds {list(SELF_CHECK_SEEDS)}): all {len(all_methods)} "
          f"methods recover the truth, largest error {worst:.2e} (rad or m)")
    print(f"OpenCV {cv2.__version__}; {args.trials} trials per noise model, "
          f"seeds {args.seed}..{args.seed + args.trials - 1}")

    ok, payload = True, {"benchmark": "accuracy_opencv", "opencv": cv2.__version__, "trials": args.trials,
                         "seed": args.seed, "self_check_max_error": worst, "noise_models": {}}
    for noise_model, title in NOISE_MODELS.items():
        stats = run_trials(all_methods, noise_model, args.seed, args.trials)
        print(f"\n{title}: error of tcp_T_cam")
        print(table(stats))
        for name, s in stats.items():
            for failure in s.failures:
                print(f"  {name} failed: {failure}")
        passed, text = compare(stats, CHAMPION[noise_model])
        ok &= passed
        print(text)
        passed_default, text = compare(stats, CHAMPION[noise_model] + "+")
        ok &= passed_default
        print(text)
        payload["noise_models"][str(noise_model)] = {
            "champion": CHAMPION[noise_model], "passed": passed,
            "methods": {name: {"rms_rot_deg": s.rms()[0], "rms_tra_mm": s.rms()[1],
                               "mean_ms": 1e3 * float(np.mean(s.times_s)) if s.times_s else None,
                               "rot_deg": s.rot_deg, "tra_mm": s.tra_mm, "seeds": s.seeds,
                               "failures": s.failures} for name, s in stats.items()}}
    print(f"\noverall: {verdict(ok)}: SE under noise #1 and se under noise #2 "
          f"{'beat' if ok else 'do not both beat'} OpenCV's best method in rotation and translation")
    payload["passed"] = ok
    if args.json:
        write_json(args.json, payload)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
