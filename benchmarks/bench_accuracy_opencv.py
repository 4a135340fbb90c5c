"""Accuracy of ``gtsam_handeye.calibrate()`` against OpenCV's hand-eye solvers on the paper's simulation.

Set-up (Strobl & Hirzinger 2006, Sec. IV): 18 eye-in-hand stations, random ``tcp_T_cam`` and
``base_T_target`` with |t| = 30 cm, robot readings perturbed with noise model #1 (independent pose noise
per station) or #2 (noise on each consecutive motion, the pose error accumulates); trial k uses
``simulate(seed + k, noise_model)``, so both noise models see the same geometries.

Methods, all eye-in-hand, every one run on both noise models:

* ``SE``: ``ghe.calibrate(..., formulation="AX=ZB")``, the paper's metric with automatic weighting;
* ``se``: ``ghe.calibrate(..., formulation="AX=XB")`` (consecutive motions), likewise;
* ``cv2.calibrateHandEye`` (AX=XB): TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS;
* ``cv2.calibrateRobotWorldHandEye`` (AX=ZB): SHAH, LI.

Measured per method and noise model: RMS over the trials of the ``tcp_T_cam`` rotation error [deg] and
translation error [mm] (``poses.pose_difference(estimate, truth)``), the worst trial, and the mean wall time
per call [ms]. Verdict: ``SE`` under noise #1 and ``se`` under noise #2 must each have a lower RMS rotation
*and* a lower RMS translation error than the best OpenCV method for that quantity; exit code 1 if not.

Before anything else the script checks every frame convention on noise-free data (noise model 0): each
method must recover ``tcp_T_cam`` (and, where it estimates it, ``base_T_target``) to
:data:`SELF_CHECK_TOL`, else it stops with an AssertionError. OpenCV is the optional extra ``bench``.

Run from the repository root::

    pip install '.[bench]'
    PYTHONPATH=. python benchmarks/bench_accuracy_opencv.py [--trials 100] [--seed 0] [--json FILE]
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from _common import PAPER_NAMES, error_deg_mm, format_table, run_calibrate, timed, verdict, write_json
from gtsam_handeye import simulation
from gtsam_handeye.poses import pose_difference, se3, se3_inv

try:
    import cv2
except ImportError:  # reported by main()
    cv2 = None

#: A method: ``(base_T_tcp (N,4,4), cam_T_target (N,4,4)) -> (tcp_T_cam (4,4), base_T_target (4,4) or None)``.
Method = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, Optional[np.ndarray]]]

#: Largest rotation [rad] and translation [m] error allowed on noise-free data.
SELF_CHECK_TOL = 1e-7
SELF_CHECK_SEEDS = (0, 1, 2)
NOISE_MODELS = {1: "noise #1 (pose)", 2: "noise #2 (motion)"}
#: The package's method that each noise model favours (paper, Sec. V).
CHAMPION = {1: "SE", 2: "se"}


def ghe_method(formulation: str) -> Method:
    """``ghe.calibrate`` with automatic weighting in ``formulation``, as a :data:`Method`."""

    def run(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> tuple[np.ndarray, Optional[np.ndarray]]:
        r = run_calibrate(base_T_tcp, cam_T_target, formulation)
        return r.hand_eye.matrix(), r.robot_world.matrix()

    return run


def _r_t(T: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """OpenCV's per-station inputs: lists of (3, 3) rotations and (3, 1) translations of a stack (N, 4, 4)."""
    return list(T[:, :3, :3]), list(T[:, :3, 3:4])


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(4, 4) pose from OpenCV's (3, 3) rotation and (3, 1) translation."""
    return se3(np.asarray(R, dtype=float), np.asarray(t, dtype=float).reshape(3))


def cv2_hand_eye(method: int) -> Method:
    """``cv2.calibrateHandEye`` (AX=XB) as a :data:`Method`.

    OpenCV names: gripper2base = ``base_T_tcp``, target2cam = ``cam_T_target``, cam2gripper = ``tcp_T_cam``.
    """

    def run(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> tuple[np.ndarray, Optional[np.ndarray]]:
        R, t = cv2.calibrateHandEye(*_r_t(base_T_tcp), *_r_t(cam_T_target), method=method)
        return _pose(R, t), None

    return run


def cv2_robot_world_hand_eye(method: int) -> Method:
    """``cv2.calibrateRobotWorldHandEye`` (AX=ZB) as a :data:`Method`.

    OpenCV names, with world = target: world2cam = ``cam_T_target``, base2gripper = ``tcp_T_base``
    (= inv(``base_T_tcp``)); outputs base2world = ``target_T_base`` and gripper2cam = ``cam_T_tcp``,
    inverted here to ``base_T_target`` and ``tcp_T_cam``.
    """

    def run(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> tuple[np.ndarray, Optional[np.ndarray]]:
        R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(
            *_r_t(cam_T_target), *_r_t(se3_inv(base_T_tcp)), method=method)
        return se3_inv(_pose(R_gc, t_gc)), se3_inv(_pose(R_bw, t_bw))

    return run


def methods() -> dict[str, Method]:
    """Every compared method by name: the package's two, then OpenCV's seven."""
    out: dict[str, Method] = {PAPER_NAMES[f]: ghe_method(f) for f in ("AX=ZB", "AX=XB")}
    for name in ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS"):
        out[name] = cv2_hand_eye(getattr(cv2, f"CALIB_HAND_EYE_{name}"))
    for name in ("SHAH", "LI"):
        out[name] = cv2_robot_world_hand_eye(getattr(cv2, f"CALIB_ROBOT_WORLD_HAND_EYE_{name}"))
    return out


def kind(name: str) -> str:
    """Short description of a method: its formulation and source."""
    if name in ("SE", "se"):
        return ("AX=ZB" if name == "SE" else "AX=XB") + " ghe"
    return ("AX=ZB" if name in ("SHAH", "LI") else "AX=XB") + " cv2"


def check_conventions(all_methods: dict[str, Method]) -> float:
    """Assert that every method recovers the truth from noise-free data; return the largest error seen.

    Raises:
        AssertionError: a method's ``tcp_T_cam`` or ``base_T_target`` error exceeds :data:`SELF_CHECK_TOL`
            (a wrong frame convention or inversion), naming the method, seed and errors.
    """
    worst = 0.0
    for seed in SELF_CHECK_SEEDS:
        d = simulation.simulate(seed, 0)
        for name, method in all_methods.items():
            X, Z = method(d.base_T_tcp, d.cam_T_target)
            checks = [("tcp_T_cam", X, d.tcp_T_cam)] + ([("base_T_target", Z, d.base_T_target)] if Z is not None else [])
            for what, estimate, truth in checks:
                rot, tra = pose_difference(estimate, truth)
                worst = max(worst, rot, tra)
                if not (rot <= SELF_CHECK_TOL and tra <= SELF_CHECK_TOL):  # also catches NaN
                    raise AssertionError(f"convention self-check failed: {name} {what} on noise-free seed {seed}: "
                                         f"rotation {rot:.3g} rad, translation {tra:.3g} m (tol {SELF_CHECK_TOL:g})")
    return worst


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


def run_trials(all_methods: dict[str, Method], noise_model: int, seed: int, trials: int) -> dict[str, Stats]:
    """Every method on ``trials`` simulated data sets ``simulate(seed + k, noise_model)``.

    A method that raises or returns a non-finite pose is recorded as a failure of that trial (seed and error).
    """
    stats = {name: Stats() for name in all_methods}
    for k in range(trials):
        d = simulation.simulate(seed + k, noise_model)
        for name, method in all_methods.items():
            try:
                (X, _), elapsed = timed(lambda: method(d.base_T_tcp, d.cam_T_target))
            except Exception as exc:  # noqa: BLE001 - every failure is reported, none stops the benchmark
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
    opencv = {name: s.rms() for name, s in stats.items() if name not in PAPER_NAMES.values()}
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


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Self-check, run the trials, print the tables and verdicts; return 0, 1 (a verdict fails) or 2 (no cv2)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=100, help="Monte Carlo trials per noise model (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="trial k uses seed + k (default 0)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if cv2 is None:
        print("OpenCV is needed for this benchmark: pip install '.[bench]' (or opencv-python-headless)",
              file=sys.stderr)
        return 2

    all_methods = methods()
    worst = check_conventions(all_methods)
    print(f"convention self-check on noise-free data (seeds {list(SELF_CHECK_SEEDS)}): all {len(all_methods)} "
          f"methods recover the truth, largest error {worst:.2e} (rad or m)")
    print(f"OpenCV {cv2.__version__}; {args.trials} trials per noise model, seeds {args.seed}..{args.seed + args.trials - 1}")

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
