"""Robot errors where they arise: joint-encoder noise and DH errors through a 6-axis arm's kinematics.

The issue's target: "Robot errors from joint noise and DH errors through the kinematics of a 6-axis arm: the
default within 1.02x of the better of AX=ZB and the model auto keeps".

Data (:func:`gtsam_handeye.paper.kinematics.simulate_robot_errors`, eye-in-hand): a UR10 (Universal Robots'
published DH parameters) whose true parameters are off the nominal by 0.1-0.5 mm and 0.01-0.05 deg per
parameter (24 parameters, fixed per robot, i.e. per trial), encoders read with 0.015 deg of noise per joint,
the robot's readings computed with the nominal parameters from the encoders' angles; a camera on the flange
(10 cm off, its axis within 15 deg of the flange's), ``--stations`` stations (default 20) looking at a target
on the table from 0.3-0.8 m with tilts up to 45 deg, reached by inverse kinematics, visited in a
nearest-neighbour tour of joint space (neighbouring stations have similar configurations, so similar
systematic errors); camera noise 0.05 deg, 0.2/0.2/0.8 mm per axis (camera frame). The robot's errors are
about 0.1-0.2 deg and 1-2 mm, mostly systematic. Trial k is ``simulate_robot_errors(default_rng([seed, k]))``.

Cases: ``dh+encoders`` (the target's) and ``encoders`` (no DH errors: white joint noise only, for reference).

Methods (the error of ``tcp_T_cam``: rotation angle [deg], translation distance [mm],
``poses.pose_difference``; RMS and median over the trials): ``calibrate()`` (the default: AX=ZB, like the
CLI's), ``formulation="AX=ZB"``, ``formulation="auto"`` (the formulations it keeps are counted),
``formulation="AX=XB"``, ``formulation="drift"``, ``noise="paper"``, every OpenCV method of
``OPENCV_METHODS`` (skipped without OpenCV). CPU time per call (``time.process_time``) is the mean.

Target (PASS/FAIL, the ``dh+encoders`` case): the RMS rotation and translation errors of the default and of
``auto`` each <= 1.02 x the smaller of those of ``AX=ZB`` and ``auto`` (the model auto keeps: its result).
The exit code is 1 when a target fails.

Measured (100 trials, seed 0, 2 workers on a shared 2-core machine, 81 s wall): ``dh+encoders``, RMS
0.0722 deg / 0.673 mm for the default (= ``AX=ZB``), ``auto`` 0.0718 / 0.673 (AX=ZB kept 90 times, the drift
model 10), ``drift`` 0.0709 / 0.673, ``AX=XB`` 0.0762 / 0.749, ``noise="paper"`` 0.0704 / 0.693, OpenCV's best
0.0734 deg (Andreff) and 0.695 mm (Park, Horaud): the default at 1.006 / 1.000 x and ``auto`` at 1.000 / 1.000 x
the better of AX=ZB and auto (PASS). ``encoders``: every calibrate variant but ``AX=XB`` (1.50 / 1.59 x) and
``drift`` (1.06 / 1.05 x) at 0.0237 deg / 0.210 mm, ``auto`` keeps AX=ZB on all 100. With ``--stations 60``
(40 trials) the drift model, kept 18 of 40 times, wins: the default 1.013 / 1.066 x (FAIL), ``auto`` 1.000 x.

Run from the repository root::

    python benchmarks/bench_robot_errors.py [--trials 100] [--stations 20] [--seed 0] [--workers 2] [--quick]
                                            [--json FILE]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import gtsam_handeye as ghe
from _common import fmt, format_table, rms, run_jobs, verdict, write_json
from gtsam_handeye.geometry.poses import pose_difference
from gtsam_handeye.paper import kinematics
from gtsam_handeye.paper import opencv as opencv_methods
from gtsam_handeye.paper.opencv import OPENCV_METHODS

TARGET_RATIO = 1.02
#: The cases: name -> whether the true kinematics has DH errors.
CASES: dict[str, bool] = {"dh+encoders": True, "encoders": False}
TARGET_CASE = "dh+encoders"
DEFAULT = "calibrate()"
AUTO = "auto"
ZB = "AX=ZB"
#: The calibrate variants: name -> keyword arguments.
VARIANTS: dict[str, dict[str, Any]] = {
    DEFAULT: {}, ZB: {"formulation": "AX=ZB"}, AUTO: {"formulation": "auto"}, "AX=XB": {"formulation": "AX=XB"},
    "drift": {"formulation": "drift"}, "noise=paper": {"noise": "paper"},
}
#: Trials per job sent to a worker.
CHUNK = 5


@dataclass(frozen=True)
class Job:
    """Trials ``trials`` of case ``case`` (seed ``default_rng([seed, k])``), ``stations`` stations each."""

    case: str
    seed: int
    stations: int
    trials: tuple[int, ...]
    opencv: bool


def _methods(opencv: bool) -> dict[str, Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, str]]]:
    """name -> f(base_T_tcp, cam_T_target) -> (tcp_T_cam (4, 4), the formulation kept or "")."""

    def calibrate(kwargs: dict[str, Any]) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, str]]:
        def run(B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, str]:
            r = ghe.calibrate(B, C, **kwargs)
            return r.hand_eye.matrix(), f"{r.formulation}/{r.noise_model}"
        return run

    def cv(name: str) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, str]]:
        def run(B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, str]:
            return OPENCV_METHODS[name](B, C).tcp_T_cam, ""
        return run

    out = {name: calibrate(kwargs) for name, kwargs in VARIANTS.items()}
    if opencv:
        out.update({name: cv(name) for name in OPENCV_METHODS})
    return out


def run_job(job: Job) -> dict[str, Any]:
    """The job's trials: per trial and method the errors [deg, mm], the CPU time [s] and the model kept."""
    methods = _methods(job.opencv)
    trials = []
    for k in job.trials:
        d = kinematics.simulate_robot_errors(np.random.default_rng([job.seed, k]), job.stations,
                                             dh_errors=CASES[job.case])
        out: dict[str, Any] = {"k": k}
        for name, method in methods.items():
            start = time.process_time()
            try:
                X, kept = method(d.base_T_tcp, d.cam_T_target)
            except (ValueError, RuntimeError) as exc:
                out[name] = {"failed": str(exc)}
                continue
            rot, tra = pose_difference(X, d.tcp_T_cam)
            out[name] = {"rot": math.degrees(rot), "tra": 1e3 * tra, "cpu": time.process_time() - start, "kept": kept}
        trials.append(out)
    return {"case": job.case, "trials": trials}


def method_stats(trials: list[dict[str, Any]], name: str) -> dict[str, Any]:
    """RMS and median errors [deg, mm], the mean CPU time [s], failures and the models kept of one method."""
    ok = [t[name] for t in trials if name in t and "failed" not in t[name]]
    rot, tra = [o["rot"] for o in ok], [o["tra"] for o in ok]
    return {"rms_rot": rms(rot), "rms_tra": rms(tra), "median_rot": float(np.median(rot)) if ok else math.nan,
            "median_tra": float(np.median(tra)) if ok else math.nan,
            "cpu": float(np.mean([o["cpu"] for o in ok])) if ok else math.nan,
            "failed": len(trials) - len(ok), "kept": dict(Counter(o["kept"] for o in ok if o["kept"]))}


def ratios(stats: dict[str, dict[str, Any]], name: str) -> tuple[float, float]:
    """``name``'s RMS errors (rotation, translation) over the better of AX=ZB's and auto's."""
    return tuple(stats[name][f"rms_{c}"] / min(stats[ZB][f"rms_{c}"], stats[AUTO][f"rms_{c}"])  # type: ignore[return-value]
                 for c in ("rot", "tra"))


def table(stats: dict[str, dict[str, Any]]) -> str:
    """The case's table: errors, the ratios to the better of AX=ZB and auto, CPU time, failures."""
    rows = []
    for name, s in stats.items():
        r = ratios(stats, name)
        rows.append([name, fmt(s["rms_rot"], 4), fmt(s["rms_tra"], 3), fmt(s["median_rot"], 4), fmt(s["median_tra"], 3),
                     fmt(r[0], 3), fmt(r[1], 3), fmt(s["cpu"], 3), s["failed"]])
    headers = ["method", "RMS deg", "RMS mm", "median deg", "median mm", "rot / best", "tra / best", "cpu s",
               "failed"]
    return format_table(headers, rows)


def kept_line(stats: dict[str, dict[str, Any]]) -> str:
    """Which formulation and noise model auto kept, and the default's noise models."""
    def counts(name: str) -> str:
        return ", ".join(f"{k} {v}" for k, v in sorted(stats[name]["kept"].items()))
    return f"auto kept: {counts(AUTO)}; the default's models: {counts(DEFAULT)}"


def verdicts(stats: dict[str, dict[str, Any]]) -> list[tuple[bool, str]]:
    """The target's lines: the default and auto within :data:`TARGET_RATIO` of the better of AX=ZB and auto."""
    out = []
    for name in (DEFAULT, AUTO):
        r = ratios(stats, name)
        ok = all(x <= TARGET_RATIO for x in r) and stats[name]["failed"] == 0
        out.append((ok, f"{TARGET_CASE}: {name} RMS {r[0]:.3f} x (rotation), {r[1]:.3f} x (translation) the better "
                        f"of AX=ZB and auto <= {TARGET_RATIO}"))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the cases, print the tables and the verdicts; return 1 if a target fails."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=100, help="trials per case (default 100)")
    parser.add_argument("--stations", type=int, default=20, help="stations per trial (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2; 1 = in this process)")
    parser.add_argument("--quick", action="store_true", help="20 trials, the target's case only")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    trials = 20 if args.quick else args.trials
    cases = [TARGET_CASE] if args.quick else list(CASES)
    opencv = opencv_methods.available()
    print(f"gtsam_handeye {ghe.__version__}; {trials} trials of {args.stations} stations; seed {args.seed}; "
          f"{args.workers} workers; OpenCV {'yes' if opencv else 'not installed: its methods skipped'}")
    start = time.perf_counter()
    jobs = [Job(case, args.seed, args.stations, tuple(range(lo, min(lo + CHUNK, trials))), opencv)
            for case in cases for lo in range(0, trials, CHUNK)]
    outputs = run_jobs(run_job, jobs, args.workers, lambda c, n, _: f"  {c}/{n} jobs")
    payload: dict[str, Any] = {"benchmark": "robot_errors", "seed": args.seed, "stations": args.stations,
                               "trials": trials, "cases": {}}
    lines: list[tuple[bool, str]] = []
    for case in cases:
        case_trials = sorted((t for o in outputs if o["case"] == case for t in o["trials"]), key=lambda t: t["k"])
        stats = {name: method_stats(case_trials, name) for name in _methods(opencv)}
        print(f"\n== {case}: {len(case_trials)} trials ==\n{table(stats)}\n{kept_line(stats)}")
        payload["cases"][case] = {"stats": stats, "trials": case_trials}
        if case == TARGET_CASE:
            lines = verdicts(stats)
    print()
    for ok, text in lines:
        print(f"{verdict(ok)}  {text}")
    payload["verdicts"] = [{"passed": ok, "text": text} for ok, text in lines]
    payload["wall_time_s"] = time.perf_counter() - start
    print(f"wall time {payload['wall_time_s']:.0f} s")
    if args.json:
        write_json(args.json, payload)
    return 0 if all(ok for ok, _ in lines) else 1


if __name__ == "__main__":
    sys.exit(main())
