"""``calibrate_streams()``: the clock offset between a robot stream and a camera stream, and its cost.

The issue's target: "50 ms offset, 2 ms jitter, 10 % dropped frames, camera 30 Hz, robot 100-500 Hz:
offset error at most 1 ms; hand-eye error at most 1.1x the error with the true offset."

Data: :func:`gtsam_handeye.paper.recordings.simulate_recording` (eye-in-hand, smooth motion, 4 s, camera 30 Hz:
121 frames less 10 % dropped), a metric camera (scale 1, no drift), camera clock = robot clock + 50 ms,
camera stamps with 2 ms jitter (a stamp error only), camera noise 0.05 deg and 0.2 mm per axis (camera
frame), robot noise 0.02 deg and 0.05 mm per axis (tcp frame), robot rate 100, 200 and 500 Hz
(``--rates``). Trial k is ``simulate_recording(seed + k, ...)``; the rates of one seed share the trajectory
and the camera's noise.

Methods, each ``ghe.calibrate_streams(rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps,
rec.cam_T_target, time_offset=...)``:

* ``estimate``: the default, the offset coarsely by cross-correlation, then a variable of the graph
  (with the stamps' jitter a variance component);
* ``true offset``: ``time_offset=0.05`` (the robot stream interpolated at the true offset; the jitter is
  left to the station noise);
* ``offset ignored``: ``time_offset=0.0``, for reference.

Columns: RMS and mean (the bias) offset error [ms], the mean reported std [ms], the mean of
``(error / time_offset_std)^2`` (an offset NEES, about 1 for a calibrated std), RMS errors of ``tcp_T_cam``
vs ``rec.tcp_T_cam`` (rotation [deg], translation [mm], ``poses.pose_difference``), their ratios to the
true-offset run (paired: the same recordings), mean time per call [s] and how many results say
``converged=False``.

Second part, "no offset cost": recordings with offset 0 and no jitter (the same noise, drop and rates):
``time_offset=0.0`` (the standard calibration of the interpolated pairs) vs ``"estimate"``: the ratio of
the latter's RMS errors to the former's, target <= 1.02.

Targets (printed "met" / "missed"), per robot rate: the estimate's RMS offset error <= 1 ms; its RMS
hand-eye rotation and translation errors <= 1.1 x those with the true offset; without an offset, the
estimate's RMS errors <= 1.02 x those of ``time_offset=0.0``. The exit code is 0 whether or not they are met.

Run from the repository root::

    python benchmarks/bench_streams.py [--trials 20] [--rates 100 200 500] [--seed 0] [--workers 2]
                                       [--quick] [--json FILE]

Each call takes 0.1-1 s; the default run took 25 s wall with 2 workers (49 s of worker time) on a 2-core
machine (47 s while another process shared it), ``--quick`` (3 trials) 4 s.

Measured (default run, 20 trials): RMS offset error 0.23-0.25 ms at every robot rate (a bias of +0.1 ms;
offset NEES 1.5-2.1: the reported std is about 0.7 of the scatter); hand-eye error 0.66-0.74 x that with
the true offset (the estimate models the 2 ms stamp jitter, the given offset leaves it to the station
noise); targets met. Without offset and jitter, estimating the offset costs 2-4 % in rotation and 3-9 %
in translation: the 1.02 target is missed at every rate.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

import gtsam_handeye as ghe
from _common import error_deg_mm, fmt, format_table, mark, rms, run_jobs, write_json
from gtsam_handeye.paper.recordings import simulate_recording

OFFSET_S = 0.05
JITTER_S = 2e-3
DROP = 0.1
DURATION_S = 4.0
RATES_HZ = (100.0, 200.0, 500.0)
NOISE: dict[str, float] = {
    "vo_sigma_rot": float(np.deg2rad(0.05)),
    "vo_sigma_tra": 0.2e-3,
    "robot_sigma_rot": float(np.deg2rad(0.02)),
    "robot_sigma_tra": 0.05e-3,
}

TARGET_OFFSET_S = 1e-3
TARGET_RATIO = 1.1
TARGET_COST_RATIO = 1.02

ESTIMATE = "estimate"
TRUE = "true offset"
IGNORED = "offset ignored"
NO_OFFSET_GIVEN = "time_offset=0.0"


def recording(seed: int, rate: float, offset: float, jitter: float) -> Any:
    """The trial's recording (module docstring)."""
    return simulate_recording(seed, duration=DURATION_S, robot_rate=rate, time_offset=offset, jitter=jitter,
                              drop=DROP, **NOISE)


def measure(rec: Any, time_offset: str | float, true_offset: float) -> dict[str, Any]:
    """One ``calibrate_streams`` call: hand-eye errors, the offset and its error, time (or the failure)."""
    start = time.perf_counter()
    try:
        out = ghe.calibrate_streams(rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps, rec.cam_T_target,
                                    time_offset=time_offset)
    except Exception as exc:  # a method that raises is a failed trial of that method
        return {"failure": f"{type(exc).__name__}: {exc}"}
    seconds = time.perf_counter() - start
    rot, tra = error_deg_mm(out.hand_eye, rec.tcp_T_cam)
    return {"rot_deg": rot, "tra_mm": tra, "offset": out.time_offset, "offset_std": out.time_offset_std,
            "offset_err": out.time_offset - true_offset, "converged": bool(out.converged), "seconds": seconds,
            "stations": len(out.residuals), "warnings": list(out.warnings)}


def job(task: tuple[int, float]) -> dict[str, Any]:
    """Both parts on one seed and robot rate."""
    seed, rate = task
    start = time.perf_counter()
    rec = recording(seed, rate, OFFSET_S, JITTER_S)
    offset = {ESTIMATE: measure(rec, "estimate", OFFSET_S), TRUE: measure(rec, OFFSET_S, OFFSET_S),
              IGNORED: measure(rec, 0.0, OFFSET_S)}
    rec0 = recording(seed, rate, 0.0, 0.0)
    none = {NO_OFFSET_GIVEN: measure(rec0, 0.0, 0.0), ESTIMATE: measure(rec0, "estimate", 0.0)}
    return {"seed": seed, "rate": rate, "frames": rec.n, "offset": offset, "no_offset": none,
            "seconds": time.perf_counter() - start}


# ------------------------------------------------------------------------------------------------
# Statistics


def _progress(count: int, total: int, out: dict[str, Any]) -> str | None:
    """Every 10th completed job."""
    if count % 10 and count != total:
        return None
    return f"  {count}/{total} done (last: seed {out['seed']}, {out['rate']:g} Hz, {out['seconds']:.1f} s)"


def summarise(runs: Sequence[dict[str, Any]], reference_runs: Sequence[dict[str, Any]] | None = None) -> dict[str, Any]:
    """RMS errors, offset NEES, time, failures and not-converged of one method; ratios to ``reference_runs``."""
    pairs = list(zip(runs, reference_runs if reference_runs is not None else runs))
    ok = [m for m in runs if "failure" not in m]
    estimated = [m for m in ok if m["offset_std"]]
    both = [(m, r) for m, r in pairs if "failure" not in m and "failure" not in r]
    s = {
        "trials": len(ok), "failures": [m["failure"] for m in runs if "failure" in m],
        "rms_offset_ms": 1e3 * rms([m["offset_err"] for m in ok]),
        "mean_offset_ms": 1e3 * float(np.mean([m["offset_err"] for m in ok])) if ok else math.nan,
        "offset_nees": float(np.mean([(m["offset_err"] / m["offset_std"]) ** 2 for m in estimated]))
        if estimated else math.nan,
        "mean_std_ms": 1e3 * float(np.mean([m["offset_std"] for m in estimated])) if estimated else math.nan,
        "rms_rot_deg": rms([m["rot_deg"] for m in ok]),
        "rms_tra_mm": rms([m["tra_mm"] for m in ok]),
        "mean_seconds": float(np.mean([m["seconds"] for m in ok])) if ok else math.nan,
        "not_converged": sum(not m["converged"] for m in ok),
    }
    if reference_runs is not None and both:
        s["ratio_rot"] = rms([m["rot_deg"] for m, _ in both]) / rms([r["rot_deg"] for _, r in both])
        s["ratio_tra"] = rms([m["tra_mm"] for m, _ in both]) / rms([r["tra_mm"] for _, r in both])
    else:
        s["ratio_rot"] = s["ratio_tra"] = math.nan
    return s


def table(stats: dict[str, dict[str, Any]], reference: str) -> str:
    """One row per method."""
    rows = []
    for name, s in stats.items():
        given = math.isnan(s["offset_nees"])
        rows.append([name, "(given)" if given else fmt(s["rms_offset_ms"], 3),
                     "-" if given else fmt(s["mean_offset_ms"], 3), fmt(s["mean_std_ms"], 3),
                     fmt(s["offset_nees"], 2), fmt(s["rms_rot_deg"], 4), fmt(s["rms_tra_mm"], 3),
                     f"{fmt(s['ratio_rot'], 3)} / {fmt(s['ratio_tra'], 3)}", fmt(s["mean_seconds"], 2),
                     s["not_converged"], len(s["failures"])])
    return format_table(["method", "RMS offset err ms", "mean err ms", "mean std ms", "offset NEES", "RMS rot deg",
                         "RMS tra mm", f"x {reference} rot / tra", "s / call", "not conv.", "failed"], rows)


# ------------------------------------------------------------------------------------------------
# Main


def main(argv: Sequence[str] | None = None) -> int:
    """Run both parts, print the tables and the targets; return 0 (the targets are reported, not enforced)."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=20, help="recordings per robot rate (default 20)")
    parser.add_argument("--rates", type=float, nargs="+", default=list(RATES_HZ),
                        help="robot rates [Hz] (default 100 200 500)")
    parser.add_argument("--seed", type=int, default=0, help="trial k uses seed + k (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2; 1 = in this process)")
    parser.add_argument("--quick", action="store_true", help="3 trials")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    trials = 3 if args.quick else args.trials
    seeds = [args.seed + k for k in range(trials)]
    start = time.perf_counter()
    print(f"{trials} trials per robot rate (seeds {seeds[0]}..{seeds[-1]}); offset {OFFSET_S * 1e3:g} ms, jitter "
          f"{JITTER_S * 1e3:g} ms, {100 * DROP:g} % frames dropped, camera 30 Hz over {DURATION_S:g} s; camera noise "
          f"{np.rad2deg(NOISE['vo_sigma_rot']):g} deg, {NOISE['vo_sigma_tra'] * 1e3:g} mm; robot noise "
          f"{np.rad2deg(NOISE['robot_sigma_rot']):g} deg, {NOISE['robot_sigma_tra'] * 1e3:g} mm; robot rates "
          f"{', '.join(f'{r:g}' for r in args.rates)} Hz; {args.workers} workers", flush=True)
    records = run_jobs(job, [(s, r) for r in args.rates for s in seeds], args.workers, _progress)

    lines: list[tuple[bool, str]] = []
    payload: dict[str, Any] = {"benchmark": "streams", "trials": trials, "seed": args.seed, "offset_s": OFFSET_S,
                               "jitter_s": JITTER_S, "drop": DROP, "noise": NOISE, "rates": {}, "records": records}
    print(f"\n== Part 1: {OFFSET_S * 1e3:g} ms offset, {JITTER_S * 1e3:g} ms jitter, {100 * DROP:g} % dropped ==")
    for rate in args.rates:
        rs = [r for r in records if r["rate"] == rate]
        true_runs = [r["offset"][TRUE] for r in rs]
        stats = {name: summarise([r["offset"][name] for r in rs], reference_runs=true_runs)
                 for name in (ESTIMATE, TRUE, IGNORED)}
        print(f"\nrobot {rate:g} Hz ({np.mean([r['frames'] for r in rs]):.0f} camera frames per recording):")
        print(table(stats, TRUE))
        for name, s in stats.items():
            for failure in s["failures"][:3]:
                print(f"  {name} failed: {failure}")
        est = stats[ESTIMATE]
        lines.append((not est["failures"] and est["rms_offset_ms"] <= 1e3 * TARGET_OFFSET_S,
                      f"{rate:g} Hz: RMS offset error {fmt(est['rms_offset_ms'], 3)} ms <= "
                      f"{1e3 * TARGET_OFFSET_S:g} ms"))
        lines.append((not est["failures"] and est["ratio_rot"] <= TARGET_RATIO and est["ratio_tra"] <= TARGET_RATIO,
                      f"{rate:g} Hz: hand-eye RMS error <= {TARGET_RATIO:g} x with the true offset: rotation "
                      f"{fmt(est['ratio_rot'], 3)} x, translation {fmt(est['ratio_tra'], 3)} x"))
        payload["rates"][f"{rate:g}"] = {"offset": stats}

    print("\n== Part 2: no offset, no jitter (the same noise and drop): the cost of estimating the offset ==")
    for rate in args.rates:
        rs = [r for r in records if r["rate"] == rate]
        given = [r["no_offset"][NO_OFFSET_GIVEN] for r in rs]
        stats = {name: summarise([r["no_offset"][name] for r in rs], reference_runs=given)
                 for name in (NO_OFFSET_GIVEN, ESTIMATE)}
        print(f"\nrobot {rate:g} Hz:")
        print(table(stats, NO_OFFSET_GIVEN))
        est = stats[ESTIMATE]
        lines.append((not est["failures"] and est["ratio_rot"] <= TARGET_COST_RATIO
                      and est["ratio_tra"] <= TARGET_COST_RATIO,
                      f"{rate:g} Hz, no offset: estimating it costs <= {TARGET_COST_RATIO:g} x the RMS error of "
                      f"{NO_OFFSET_GIVEN}: rotation {fmt(est['ratio_rot'], 4)} x, translation "
                      f"{fmt(est['ratio_tra'], 4)} x"))
        payload["rates"][f"{rate:g}"]["no_offset"] = stats

    print("\ntargets:")
    for ok, text in lines:
        print(f"  {mark(ok)}  {text}")
    print(f"\n{sum(ok for ok, _ in lines)} of {len(lines)} targets met")
    payload["targets"] = [{"met": ok, "text": text} for ok, text in lines]
    worker = sum(r["seconds"] for r in records)
    elapsed = time.perf_counter() - start
    print(f"worker time {worker:.0f} s, wall time {elapsed:.0f} s")
    payload["worker_seconds"], payload["wall_seconds"] = worker, elapsed
    if args.json:
        write_json(args.json, payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
