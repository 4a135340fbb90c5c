"""Monocular visual odometry (unknown scale, a drifting map) against the scale-aware closed form.

The issue's target: "Scale 2, VO random-walk drift of 1-2 mm per frame, 4 s of smooth motion at 30 Hz:
scale within 0.5 %, hand-eye translation error at most half that of the scale-aware closed form."

Data: :func:`gtsam_handeye.paper.recordings.simulate_recording` (eye-in-hand, smooth motion, camera 30 Hz, robot
200 Hz, 4 s: 121 frames), scale 2 (metres per camera unit), the VO map a random walk of ``drift_tra`` per
frame and axis (``--drift``, default 1 and 2 mm) and 0.02 deg per frame and axis, white VO noise 0.05 deg
and 0.2 mm per axis (camera frame), robot noise 0.02 deg and 0.05 mm per axis (tcp frame). The stations
are ``rec.stations()``: the robot stream interpolated at the true capture times (no clock offset here;
see ``bench_streams.py``). Trial k is ``simulate_recording(seed + k, ...)``; for one seed the drifts share
the trajectory and every noise realisation (only the size of the drift differs).

Methods (eye-in-hand; the error of ``tcp_T_cam`` vs ``rec.tcp_T_cam``: rotation angle [deg], translation
distance [mm], ``poses.pose_difference``; RMS over the trials):

* ``andreff_scaled``: the scale-aware closed form (Andreff et al. 2001,
  :func:`gtsam_handeye.start.initialization_scale.andreff_scaled`) on the consecutive motions: the comparator
  the target names.
* ``drift``: ``calibrate(B, C, scale="estimate", formulation="drift")``.
* ``auto``: ``calibrate(B, C, scale="estimate", formulation="auto")`` (the formulations it chose are counted).
* ``AX=ZB+scale``: ``calibrate(B, C, scale="estimate")`` (one world, scale estimated), for reference.
* ``AX=ZB metric``, ``AX=XB metric``: ``calibrate(B, C)`` and ``formulation="AX=XB"``, ignoring the scale
  (the camera's units taken as metres), for reference.

Columns: RMS relative scale error [%], the mean of ``((scale - 2) / scale_std)^2`` (a scale NEES: about 1
for a calibrated ``scale_std``), RMS rotation [deg] and translation [mm] errors, mean time per call [s],
and how many results say ``converged=False``.

Second part, the issue's "With no drift, no scale and no offset, the new options cost at most 2 %
accuracy": the same recordings with scale 1 and no drift (the same VO and robot noise);
``calibrate(B, C)`` vs ``calibrate(B, C, scale="estimate")`` vs ``calibrate(B, C, formulation="auto")``:
the ratios of their RMS hand-eye errors to the first (paired: the same recordings), target <= 1.02.

Targets (printed "met" / "missed"): per drift, the drift model's RMS relative scale error <= 0.5 % and its
RMS hand-eye translation error <= 0.5 x that of ``andreff_scaled`` (paired: on the trials both solved);
without drift and scale, both ratios (rotation and translation) of both new options <= 1.02. A method that
raises on a recording is counted as failed there and misses its targets. The exit code is 0 whether or not
they are met.

Run from the repository root::

    python benchmarks/bench_vo.py [--trials 10] [--drift 1e-3 2e-3] [--seed 0] [--workers 2] [--quick]
                                  [--json FILE]
    python benchmarks/bench_vo.py --mode auto [--trials 3] [--frames 100 200 300] [--workers 2] [--quick]

``--mode auto``: the issue's target "``formulation="auto"`` <= 1.5x the time of the model it keeps". On
recordings of 100-300 camera frames (``--frames``, the set-up above) without drift (metric, and scale 2
with ``scale="estimate"``) and with a drift (1 mm per frame and axis, scale 2 estimated; 2 mm, metric):
the CPU time (``time.process_time``, one BLAS thread per worker) of ``calibrate(..., formulation="auto")``
over that of ``calibrate(..., formulation=<the formulation auto kept>)`` with the same scale option, per
recording; the table gives the formulations kept and the median and largest ratio per case (target: the
median <= 1.5 in every case). Each worker calibrates a small data set first (imports, thread pools).
Measured (``--mode auto``, 3 trials, 1 worker on a shared 2-core machine, about 5 min): 15 of 15 met;
no drift 1.11-1.28x, the drift model kept 1.07-1.16x (largest 1.36x), AX=XB kept 1.01-1.12x (largest 5.0x:
a recording of 200 frames whose moment estimates exceed the margin at the closed form's hand-eye but fall
short of it, by 0.1 %, at the AX=XB start's, so the score test and both models follow, and the drift
model costs 3x the AX=XB calibration); the model kept is the same on every recording as before these
shortcuts, when 10 of 15 were met (the drift model kept 1.26-1.95x: the richer noise models of the AX=ZB
stations were fitted on a drifting world); docs/streams.md has the table.

A drift-model call (``drift``, and ``auto``, which fits the drift model too) takes 0.4-0.9 s of CPU on
these recordings (median 0.63 s, ``auto`` 0.70 s: ``time.process_time``, one BLAS thread, seeds 0-2 and
both drifts); the tables' "s / call" is wall time (``time.perf_counter``) and grows with the machine's
load. The default run (10 trials, 2 drifts) took 536 s wall with 1 worker on a 2-core machine shared
with other jobs (load 8), ``--quick`` (3 trials) about a third of that; progress is printed per recording.

Measured (default run): drift 1 mm: the drift model's scale RMS error 1.09 % (scale NEES 1.3), hand-eye
11.4 mm vs ``andreff_scaled`` 21.0 mm (paired ratio 0.54); drift 2 mm: 2.10 % (NEES 1.3), 22.8 vs 57.8 mm
(paired 0.39); ``auto`` chose the drift model every time and returned its result. The scale target is out
of reach of these data: the estimator's own ``scale_std`` is 1-3 % and its NEES is close to 1. No
recording is refused (seed 8, whose consecutive motions rotate about one axis to within 0.5 deg, once
was). Without drift and scale: ``scale="estimate"`` 0.99 / 1.01 x, ``auto`` 1.00 / 1.00 x (AX=ZB every
time). Against the code before the sparse re-estimation (the same seeds, paired): within 0.3 % or better, but
the 2 mm drift's hand-eye translation, 22.4 -> 22.8 mm (per recording -1.3 to +1.3 mm, mean +0.4, within
the Monte-Carlo noise of the fixed point), and 1 of 10 drift-model calls per drift no longer reported as
not converged.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

import gtsam_handeye as ghe
from _common import error_deg_mm, fmt, format_table, mark, rms, run_jobs, write_json
from gtsam_handeye.paper.recordings import simulate_recording, stride_motions
from gtsam_handeye.start.initialization_scale import andreff_scaled

SCALE = 2.0
DURATION_S = 4.0
CAMERA_RATE_HZ = 30.0
ROBOT_RATE_HZ = 200.0
DRIFTS_M = (1e-3, 2e-3)
DRIFT_ROT_RAD = float(np.deg2rad(0.02))
NOISE: dict[str, float] = {
    "vo_sigma_rot": float(np.deg2rad(0.05)),
    "vo_sigma_tra": 0.2e-3,
    "robot_sigma_rot": float(np.deg2rad(0.02)),
    "robot_sigma_tra": 0.05e-3,
}

TARGET_SCALE_REL = 0.005
TARGET_TRA_RATIO = 0.5
TARGET_COST_RATIO = 1.02

ANDREFF = "andreff_scaled"
DRIFT = "drift"
AUTO = "auto"
ZB_SCALE = "AX=ZB+scale"
ZB_METRIC = "AX=ZB metric"
XB_METRIC = "AX=XB metric"
VO_METHODS = (ANDREFF, DRIFT, AUTO, ZB_SCALE, ZB_METRIC, XB_METRIC)

PLAIN = "calibrate(B, C)"
PLAIN_SCALE = 'scale="estimate"'
PLAIN_AUTO = 'formulation="auto"'
PLAIN_METHODS = (PLAIN, PLAIN_SCALE, PLAIN_AUTO)


def recording(seed: int, scale: float, drift_tra: float) -> Any:
    """The trial's recording (module docstring): scale 1 and no drift for the second part."""
    return simulate_recording(seed, duration=DURATION_S, camera_rate=CAMERA_RATE_HZ, robot_rate=ROBOT_RATE_HZ,
                              scale=scale, drift_tra=drift_tra, drift_rot=DRIFT_ROT_RAD if drift_tra > 0 else 0.0,
                              **NOISE)


def measure(fn: Callable[[], Any], truth: np.ndarray, true_scale: float) -> dict[str, Any]:
    """One method's call: errors, scale, its std, formulation, converged flag and wall time (or the failure)."""
    start = time.perf_counter()
    try:
        out = fn()
    except Exception as exc:  # a method that raises is a failed trial of that method
        return {"failure": f"{type(exc).__name__}: {exc}"}
    seconds = time.perf_counter() - start
    if isinstance(out, tuple):  # andreff_scaled: (tcp_T_cam, scale)
        X, scale, std, formulation, converged = out[0], out[1], None, "closed form", True
    else:
        X, scale, std, formulation, converged = (out.hand_eye, out.scale, out.scale_std, out.formulation,
                                                 out.converged)
    rot, tra = error_deg_mm(X, truth)
    return {"rot_deg": rot, "tra_mm": tra, "scale": float(scale), "scale_std": std,
            "scale_rel": float(scale) / true_scale - 1.0, "scale_err": float(scale) - true_scale,
            "formulation": formulation, "converged": bool(converged), "seconds": seconds}


def vo_job(job: tuple[int, float]) -> dict[str, Any]:
    """Every method of the first part on the recording of one seed and drift."""
    seed, drift = job
    start = time.perf_counter()
    rec = recording(seed, SCALE, drift)
    B, C = rec.stations()
    calls: dict[str, Callable[[], Any]] = {
        ANDREFF: lambda: andreff_scaled(*stride_motions(B, C)),
        DRIFT: lambda: ghe.calibrate(B, C, scale="estimate", formulation="drift"),
        AUTO: lambda: ghe.calibrate(B, C, scale="estimate", formulation="auto"),
        ZB_SCALE: lambda: ghe.calibrate(B, C, scale="estimate"),
        ZB_METRIC: lambda: ghe.calibrate(B, C),
        XB_METRIC: lambda: ghe.calibrate(B, C, formulation="AX=XB"),
    }
    methods = {name: measure(fn, rec.tcp_T_cam, SCALE) for name, fn in calls.items()}
    return {"seed": seed, "drift": drift, "n": rec.n, "methods": methods, "seconds": time.perf_counter() - start}


#: ``--mode auto``'s recordings: (name, scale, drift per frame and axis [m] and [rad], the calibrations' scale
#: option). The last drifts by more per step than a station's noise: "auto" keeps AX=XB there.
AUTO_CASES: tuple[tuple[str, float, float, float, str], ...] = (
    ("no drift, metric", 1.0, 0.0, 0.0, "metric"),
    ("no drift, scale 2", SCALE, 0.0, 0.0, "estimate"),
    ("drift 1 mm, scale 2", SCALE, 1e-3, DRIFT_ROT_RAD, "estimate"),
    ("drift 2 mm, metric", 1.0, 2e-3, DRIFT_ROT_RAD, "metric"),
    ("drift 5 mm 0.1 deg, metric", 1.0, 5e-3, float(np.deg2rad(0.1)), "metric"),
)
AUTO_FRAMES = (100, 200, 300)
TARGET_AUTO_RATIO = 1.5
#: A worker's state: whether it has calibrated once (imports, thread pools) before its first timed call.
_WORKER = {"warm": False}


def auto_job(job: tuple[int, int, int]) -> dict[str, Any]:
    """One recording of ``--mode auto``: ``formulation="auto"`` and the formulation it kept, CPU-timed."""
    case, frames, seed = job
    name, scale, drift, drift_rot, scale_option = AUTO_CASES[case]
    if not _WORKER["warm"]:  # imports, thread pools and caches before the first timed call
        ghe.calibrate(*recording(seed, 1.0, 0.0).stations())
        _WORKER["warm"] = True
    rec = simulate_recording(seed, duration=(frames - 1) / CAMERA_RATE_HZ, camera_rate=CAMERA_RATE_HZ,
                             robot_rate=ROBOT_RATE_HZ, scale=scale, drift_tra=drift, drift_rot=drift_rot, **NOISE)
    B, C = rec.stations()
    out: dict[str, Any] = {"case": name, "frames": rec.n, "seed": seed}
    try:
        start = time.process_time()
        auto = ghe.calibrate(B, C, formulation="auto", scale=scale_option)
        out["auto_s"] = time.process_time() - start
        start = time.process_time()
        ghe.calibrate(B, C, formulation=auto.formulation, scale=scale_option)
        out["kept_s"] = time.process_time() - start
    except ValueError as exc:  # refused data: counted as failed
        out["failure"] = f"{type(exc).__name__}: {exc}"
        return out
    out.update(kept=auto.formulation, ratio=out["auto_s"] / out["kept_s"], reason=auto.formulation_reason)
    return out


def run_auto(args: argparse.Namespace) -> int:
    """``--mode auto``: the time of ``formulation="auto"`` over that of the model it keeps."""
    trials = 1 if args.quick else args.trials
    frames = args.frames[:2] if args.quick else args.frames
    jobs = [(c, f, args.seed + k) for c in range(len(AUTO_CASES)) for f in frames for k in range(trials)]
    print(f"--mode auto: {trials} trials per case and length ({', '.join(map(str, frames))} frames), "
          f"{args.workers} workers", flush=True)
    records = run_jobs(auto_job, jobs, args.workers,
                       lambda count, total, r: f"  {count}/{total}: {r['case']}, {r['frames']} frames, seed "
                                               f"{r['seed']}: " + (f"{r['kept']} {r['ratio']:.2f}x "
                                                                   f"({r['auto_s']:.2f} s / {r['kept_s']:.2f} s)"
                                                                   if "ratio" in r else "failed"))
    rows, lines = [], []
    for name, *_ in AUTO_CASES:
        for n in frames:
            mine = [r for r in records if r["case"] == name and abs(r["frames"] - n) <= 1]
            ok = [r for r in mine if "ratio" in r]
            kept: dict[str, int] = {}
            for r in ok:
                kept[r["kept"]] = kept.get(r["kept"], 0) + 1
            ratios = [r["ratio"] for r in ok]
            median = float(np.median(ratios)) if ratios else math.nan
            rows.append([name, n, ", ".join(f"{k} {v}" for k, v in sorted(kept.items())),
                         fmt(float(np.mean([r["auto_s"] for r in ok])) if ok else math.nan, 2),
                         fmt(float(np.mean([r["kept_s"] for r in ok])) if ok else math.nan, 2),
                         fmt(median, 2), fmt(max(ratios) if ratios else math.nan, 2), len(mine) - len(ok)])
            lines.append((len(ok) == len(mine) and median <= TARGET_AUTO_RATIO,
                          f"{name}, {n} frames: auto / kept median {fmt(median, 2)} x <= {TARGET_AUTO_RATIO:g}"))
    print("\n" + format_table(["case", "frames", "kept", "auto s", "kept s", "ratio median", "ratio max", "failed"],
                              rows))
    print("\ntargets:")
    for ok, text in lines:
        print(f"  {mark(ok)}  {text}")
    print(f"\n{sum(ok for ok, _ in lines)} of {len(lines)} targets met")
    if args.json:
        write_json(args.json, {"benchmark": "vo-auto", "records": records,
                               "targets": [{"met": ok, "text": text} for ok, text in lines]})
    return 0


def plain_job(job: tuple[int, float]) -> dict[str, Any]:
    """The second part on the recording of one seed: scale 1, no drift."""
    seed, _ = job
    start = time.perf_counter()
    rec = recording(seed, 1.0, 0.0)
    B, C = rec.stations()
    calls: dict[str, Callable[[], Any]] = {
        PLAIN: lambda: ghe.calibrate(B, C),
        PLAIN_SCALE: lambda: ghe.calibrate(B, C, scale="estimate"),
        PLAIN_AUTO: lambda: ghe.calibrate(B, C, formulation="auto"),
    }
    methods = {name: measure(fn, rec.tcp_T_cam, 1.0) for name, fn in calls.items()}
    return {"seed": seed, "drift": 0.0, "n": rec.n, "methods": methods, "seconds": time.perf_counter() - start}


# ------------------------------------------------------------------------------------------------
# Statistics


def _progress(label: str) -> Callable[[int, int, dict[str, Any]], str]:
    """Each completed job's line."""
    return lambda count, total, out: (f"  {label} {count}/{total}: seed {out['seed']}, drift "
                                      f"{out['drift'] * 1e3:g} mm, {out['seconds']:.1f} s")


def summarise(records: Sequence[dict[str, Any]], name: str) -> dict[str, Any]:
    """RMS errors, scale NEES, mean time, failures, not-converged and formulation counts of one method."""
    ok = [r["methods"][name] for r in records if "failure" not in r["methods"][name]]
    failures = [r["methods"][name]["failure"] for r in records if "failure" in r["methods"][name]]
    with_std = [m for m in ok if m["scale_std"]]
    formulations: dict[str, int] = {}
    for m in ok:
        formulations[m["formulation"]] = formulations.get(m["formulation"], 0) + 1
    return {
        "trials": len(ok), "failures": failures,
        "rms_scale_rel": rms([m["scale_rel"] for m in ok]),
        "scale_nees": float(np.mean([(m["scale_err"] / m["scale_std"]) ** 2 for m in with_std])) if with_std
        else math.nan,
        "rms_rot_deg": rms([m["rot_deg"] for m in ok]),
        "rms_tra_mm": rms([m["tra_mm"] for m in ok]),
        "mean_seconds": float(np.mean([m["seconds"] for m in ok])) if ok else math.nan,
        "not_converged": sum(not m["converged"] for m in ok),
        "formulations": formulations,
    }


def table(stats: dict[str, dict[str, Any]], metric: Sequence[str]) -> str:
    """One row per method."""
    rows = []
    for name, s in stats.items():
        scale = "(1 assumed)" if name in metric else fmt(100 * s["rms_scale_rel"], 3)
        chosen = ", ".join(f"{k} {v}" for k, v in sorted(s["formulations"].items()))
        rows.append([name, scale, fmt(s["scale_nees"], 2), fmt(s["rms_rot_deg"], 4), fmt(s["rms_tra_mm"], 3),
                     fmt(s["mean_seconds"], 2), s["not_converged"], len(s["failures"]), chosen])
    return format_table(["method", "RMS scale err %", "scale NEES", "RMS rot deg", "RMS tra mm", "s / call",
                         "not conv.", "failed", "formulation chosen"], rows)


def paired_ratio(records: Sequence[dict[str, Any]], name: str, reference: str) -> tuple[float, float]:
    """RMS rotation and translation error of ``name`` over those of ``reference``, on the trials both solved."""
    both = [r["methods"] for r in records if "failure" not in r["methods"][name]
            and "failure" not in r["methods"][reference]]
    if not both:
        return math.nan, math.nan
    return (rms([m[name]["rot_deg"] for m in both]) / rms([m[reference]["rot_deg"] for m in both]),
            rms([m[name]["tra_mm"] for m in both]) / rms([m[reference]["tra_mm"] for m in both]))


# ------------------------------------------------------------------------------------------------
# Main


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=10, help="recordings per drift (default 10; --mode auto 3)")
    parser.add_argument("--drift", type=float, nargs="+", default=list(DRIFTS_M),
                        help="VO drift per frame and axis [m] (default 1e-3 2e-3)")
    parser.add_argument("--seed", type=int, default=0, help="trial k uses seed + k (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2; 1 = in this process)")
    parser.add_argument("--quick", action="store_true", help="3 trials (--mode auto: 1, and 100 and 200 frames)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    parser.add_argument("--mode", choices=("accuracy", "auto"), default="accuracy",
                        help="accuracy (default: the two parts above) or auto (its time over the kept model's)")
    parser.add_argument("--frames", type=int, nargs="+", default=list(AUTO_FRAMES),
                        help="--mode auto: camera frames per recording (default 100 200 300)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run both parts (or ``--mode auto``), print the tables and the targets; return 0 (the targets are
    reported, not enforced)."""
    args = _parser().parse_args(argv)
    if args.mode == "auto":
        if "--trials" not in (argv if argv is not None else sys.argv[1:]):
            args.trials = 3
        return run_auto(args)
    return run_accuracy(args)


def _part1(vo_records: Sequence[dict[str, Any]], drifts: Sequence[float], payload: dict[str, Any],
           lines: list[tuple[bool, str]], info: list[tuple[bool, str]]) -> None:
    """Part 1's tables and targets (``lines``: the drift model's, ``info``: auto's, for information)."""
    print("\n== Part 1: scale 2 and a drifting VO map, error of tcp_T_cam ==")
    for drift in drifts:
        records = [r for r in vo_records if r["drift"] == drift]
        stats = {name: summarise(records, name) for name in VO_METHODS}
        print(f"\ndrift {drift * 1e3:g} mm per frame and axis ({records[0]['n']} frames per recording):")
        print(table(stats, (ZB_METRIC, XB_METRIC)))
        for name, s in stats.items():
            for failure in s["failures"][:3]:
                print(f"  {name} failed: {failure}")
        payload["drift"][f"{drift:g}"] = {"methods": stats, "records": records}
        for name, target in ((DRIFT, True), (AUTO, False)):
            s = stats[name]
            dest = lines if target else info
            failed = f" ({len(s['failures'])} failed)" if s["failures"] else ""
            ok = not s["failures"] and s["rms_scale_rel"] <= TARGET_SCALE_REL
            dest.append((ok, f"drift {drift * 1e3:g} mm: {name} RMS scale error {fmt(100 * s['rms_scale_rel'], 3)} % "
                             f"<= {100 * TARGET_SCALE_REL:g} %{failed}"))
            ratio = paired_ratio(records, name, ANDREFF)[1]
            ok = not s["failures"] and ratio <= TARGET_TRA_RATIO
            dest.append((ok, f"drift {drift * 1e3:g} mm: {name} RMS hand-eye translation <= {TARGET_TRA_RATIO:g} x "
                             f"{ANDREFF}'s (paired): ratio {fmt(ratio, 3)}{failed}"))


def _part2(plain_records: Sequence[dict[str, Any]], payload: dict[str, Any], lines: list[tuple[bool, str]]) -> None:
    """Part 2's table and targets."""
    print("\n== Part 2: no drift, no scale (scale 1, drift 0), error of tcp_T_cam ==\n")
    stats = {name: summarise(plain_records, name) for name in PLAIN_METHODS}
    print(table(stats, (PLAIN, PLAIN_AUTO)))
    payload["no_drift"] = {"methods": stats, "records": plain_records}
    print(f"\nratio of RMS errors to {PLAIN} (paired, rotation / translation):")
    for name in (PLAIN_SCALE, PLAIN_AUTO):
        rr, rt = paired_ratio(plain_records, name, PLAIN)
        print(f"  {name:<20} {fmt(rr, 4)} / {fmt(rt, 4)}")
        ok = not stats[name]["failures"] and rr <= TARGET_COST_RATIO and rt <= TARGET_COST_RATIO
        lines.append((ok, f"no drift, no scale: {name} RMS error <= {TARGET_COST_RATIO:g} x {PLAIN}'s: rotation "
                          f"{fmt(rr, 4)} x, translation {fmt(rt, 4)} x"))
        payload["no_drift"][f"ratio {name}"] = [rr, rt]


def run_accuracy(args: argparse.Namespace) -> int:
    """Both parts: the recordings, the tables and the targets."""
    trials = 3 if args.quick else args.trials
    seeds = [args.seed + k for k in range(trials)]
    start = time.perf_counter()
    print(f"{trials} trials (seeds {seeds[0]}..{seeds[-1]}), scale {SCALE:g}, {DURATION_S:g} s at "
          f"{CAMERA_RATE_HZ:g} Hz (robot {ROBOT_RATE_HZ:g} Hz), drift "
          f"{', '.join(f'{d * 1e3:g}' for d in args.drift)} mm and {np.rad2deg(DRIFT_ROT_RAD):g} deg per frame and "
          f"axis; VO noise {np.rad2deg(NOISE['vo_sigma_rot']):g} deg, {NOISE['vo_sigma_tra'] * 1e3:g} mm; robot "
          f"noise {np.rad2deg(NOISE['robot_sigma_rot']):g} deg, {NOISE['robot_sigma_tra'] * 1e3:g} mm; "
          f"{args.workers} workers")
    print("\nrunning part 1 (scale and drift):", flush=True)
    vo_records = run_jobs(vo_job, [(s, d) for d in args.drift for s in seeds], args.workers, _progress("part 1"))
    print("running part 2 (no drift, no scale):", flush=True)
    plain_records = run_jobs(plain_job, [(s, 0.0) for s in seeds], args.workers, _progress("part 2"))
    lines: list[tuple[bool, str]] = []
    info: list[tuple[bool, str]] = []
    payload: dict[str, Any] = {"benchmark": "vo", "trials": trials, "seed": args.seed, "scale": SCALE,
                               "drifts_m": list(args.drift), "noise": NOISE, "drift": {}, "no_drift": {}}
    _part1(vo_records, args.drift, payload, lines, info)
    _part2(plain_records, payload, lines)
    print("\ntargets:")
    for ok, text in lines:
        print(f"  {mark(ok)}  {text}")
    print("for information (formulation='auto' against the drift model's targets):")
    for ok, text in info:
        print(f"  {mark(ok)}  {text}")
    print(f"\n{sum(ok for ok, _ in lines)} of {len(lines)} targets met")
    payload["targets"] = [{"met": ok, "text": text} for ok, text in lines]
    worker = sum(r["seconds"] for r in vo_records + plain_records)
    elapsed = time.perf_counter() - start
    print(f"worker time {worker:.0f} s, wall time {elapsed:.0f} s")
    payload["worker_seconds"], payload["wall_seconds"] = worker, elapsed
    if args.json:
        write_json(args.json, payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
