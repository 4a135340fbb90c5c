"""How the drift model and ``calibrate_streams`` scale with the length of a recording.

The issue's targets (idle 2-core machine, one BLAS thread): the drift model with scale, 1,000 VO keyframes
<= 4 s, 3,000 <= 12 s, growth from 300 to 3,000 <= 15 x, peak memory <= 1.5 GB, 10,000 keyframes <= 40 s;
``calibrate_streams`` with ``time_offset="estimate"`` on 60 s (robot 200 Hz, camera 30 Hz) <= 3 s, 10 min
<= 30 s.

Data: :func:`gtsam_handeye.paper.recordings.simulate_recording`, eye-in-hand, smooth motion, camera 30 Hz,
robot 200 Hz, seed 0.

* Drift model: ``calibrate(B, C, scale="estimate", formulation="drift")`` on ``rec.stations()`` of a
  recording of n frames (``duration = (n - 1) / 30`` s), with ``bench_vo.py``'s set-up: scale 2 (metres per
  camera unit), the VO map a random walk of 1 mm and 0.02 deg per frame and axis, VO noise 0.05 deg and
  0.2 mm, robot noise 0.02 deg and 0.05 mm per axis. Accuracy: the relative scale error, the hand-eye's
  rotation [deg] and translation [mm] errors (``poses.pose_difference``) and the scale's z-score
  ``(scale - 2) / scale_std``.
* Streams: ``calibrate_streams(rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps, rec.cam_T_target,
  time_offset="estimate")`` with ``bench_streams.py``'s set-up: a metric camera, camera clock 50 ms ahead,
  2 ms stamp jitter, 10 % of the frames dropped, the same noise. Accuracy: the offset error [ms] and its
  z-score, the hand-eye errors.

Each case runs in its own process (``--case``), so that its peak memory (``resource.getrusage``'s maximum
resident set size: the interpreter, numpy and gtsam included, about 0.15 GB) and its time do not depend on
the cases before it; the time is the wall time of the one call, with one BLAS thread (threadpoolctl).

Run from the repository root::

    python benchmarks/bench_scaling.py [--sizes 300 1000 3000 10000] [--streams 60 600] [--quick] [--json FILE]

``--quick``: sizes 300 and 1,000, streams 60 s. Targets are printed "met" / "missed"; the exit code is 0
whether or not they are met.

Measured (this branch, a 2-core machine shared with other jobs, so the times are upper bounds): see the
report printed at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from _common import error_deg_mm, fmt, format_table, mark, write_json

SIZES = (300, 1000, 3000, 10000)
STREAM_SECONDS = (60.0, 600.0)
CAMERA_RATE_HZ = 30.0
ROBOT_RATE_HZ = 200.0
SCALE = 2.0
DRIFT_TRA_M = 1e-3
DRIFT_ROT_RAD = float(np.deg2rad(0.02))
OFFSET_S = 0.05
JITTER_S = 2e-3
DROP = 0.1
NOISE: dict[str, float] = {
    "vo_sigma_rot": float(np.deg2rad(0.05)),
    "vo_sigma_tra": 0.2e-3,
    "robot_sigma_rot": float(np.deg2rad(0.02)),
    "robot_sigma_tra": 0.05e-3,
}

#: Targets: seconds per size of the drift model, its growth 300 -> 3,000, peak memory, streams' seconds.
TARGET_DRIFT_S = {1000: 4.0, 3000: 12.0, 10000: 40.0}
TARGET_GROWTH = 15.0
TARGET_MEMORY_GB = 1.5
TARGET_STREAMS_S = {60.0: 3.0, 600.0: 30.0}


# ------------------------------------------------------------------------------------------------
# One case, in its own process


def drift_case(n: int) -> dict[str, Any]:
    """The drift model with scale on a recording of n frames."""
    import gtsam_handeye as ghe
    from gtsam_handeye.paper.recordings import simulate_recording

    rec = simulate_recording(0, duration=(n - 1) / CAMERA_RATE_HZ, camera_rate=CAMERA_RATE_HZ,
                             robot_rate=ROBOT_RATE_HZ, scale=SCALE, drift_tra=DRIFT_TRA_M, drift_rot=DRIFT_ROT_RAD,
                             **NOISE)
    B, C = rec.stations()
    start = time.perf_counter()
    result = ghe.calibrate(B, C, scale="estimate", formulation="drift")
    seconds = time.perf_counter() - start
    rot, tra = error_deg_mm(result.hand_eye, rec.tcp_T_cam)
    return {"kind": "drift", "size": len(B), "seconds": seconds, "rot_deg": rot, "tra_mm": tra,
            "scale_rel": result.scale / SCALE - 1.0, "scale_z": (result.scale - SCALE) / result.scale_std,
            "converged": result.converged, "rounds": len(result.weighting_history)}


def streams_case(duration: float) -> dict[str, Any]:
    """``calibrate_streams`` with the offset estimated on ``duration`` seconds of recording."""
    import gtsam_handeye as ghe
    from gtsam_handeye.paper.recordings import simulate_recording

    rec = simulate_recording(0, duration=duration, camera_rate=CAMERA_RATE_HZ, robot_rate=ROBOT_RATE_HZ,
                             time_offset=OFFSET_S, jitter=JITTER_S, drop=DROP, **NOISE)
    start = time.perf_counter()
    result = ghe.calibrate_streams(rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps, rec.cam_T_target,
                                   time_offset="estimate")
    seconds = time.perf_counter() - start
    rot, tra = error_deg_mm(result.hand_eye, rec.tcp_T_cam)
    assert result.time_offset is not None and result.time_offset_std is not None
    error = result.time_offset - OFFSET_S
    return {"kind": "streams", "size": len(rec.camera_stamps), "duration": duration, "seconds": seconds,
            "rot_deg": rot, "tra_mm": tra, "offset_err_ms": error * 1e3,
            "offset_z": error / max(result.time_offset_std, 1e-300), "converged": result.converged,
            "rounds": len(result.weighting_history)}


def run_case(case: str) -> dict[str, Any]:
    """``drift:<frames>`` or ``streams:<seconds>``, with one BLAS thread; adds the process's peak memory."""
    from threadpoolctl import threadpool_limits

    kind, value = case.split(":")
    with threadpool_limits(1):
        out = drift_case(int(value)) if kind == "drift" else streams_case(float(value))
    out["peak_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # kB on Linux
    return out


def in_subprocess(case: str) -> dict[str, Any]:
    """:func:`run_case` in a new interpreter (its own peak memory); a failure is returned as such."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, __file__, "--case", case], capture_output=True, text=True, env=env,
                          check=False)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        return {"case": case, "failure": (proc.stderr.strip().splitlines() or ["no output"])[-1]}
    return {"case": case, **json.loads(lines[-1])}


# ------------------------------------------------------------------------------------------------
# Report


def _targets(drift: dict[int, dict[str, Any]], streams: dict[float, dict[str, Any]]) -> list[tuple[bool, str]]:
    """The issue's targets that the measured cases allow to check."""
    out = []
    for n, limit in TARGET_DRIFT_S.items():
        if n in drift and "seconds" in drift[n]:
            out.append((drift[n]["seconds"] <= limit, f"drift model, {n} keyframes: {drift[n]['seconds']:.1f} s "
                                                      f"<= {limit:g} s"))
    if 300 in drift and 3000 in drift and "seconds" in drift[300] and "seconds" in drift[3000]:
        growth = drift[3000]["seconds"] / drift[300]["seconds"]
        out.append((growth <= TARGET_GROWTH, f"drift model, growth 300 -> 3,000 keyframes: {growth:.1f} x "
                                             f"<= {TARGET_GROWTH:g} x"))
    peaks = [d["peak_gb"] for d in drift.values() if "peak_gb" in d]
    if peaks:
        out.append((max(peaks) <= TARGET_MEMORY_GB, f"drift model, peak memory: {max(peaks):.2f} GB <= "
                                                    f"{TARGET_MEMORY_GB:g} GB"))
    for duration, limit in TARGET_STREAMS_S.items():
        if duration in streams and "seconds" in streams[duration]:
            s = streams[duration]["seconds"]
            out.append((s <= limit, f"calibrate_streams, {duration:g} s of recording: {s:.1f} s <= {limit:g} s"))
    failures = [d for d in [*drift.values(), *streams.values()] if "failure" in d]
    out.extend((False, f"{d['case']} failed: {d['failure']}") for d in failures)
    return out


def _tables(drift: dict[int, dict[str, Any]], streams: dict[float, dict[str, Any]]) -> str:
    rows = [[n, fmt(d.get("seconds"), 2), fmt(d.get("peak_gb"), 2),
             fmt(100 * d["scale_rel"], 3) if "scale_rel" in d else "-", fmt(d.get("scale_z"), 2),
             fmt(d.get("rot_deg"), 4), fmt(d.get("tra_mm"), 3), d.get("rounds", "-"), d.get("converged", "-")]
            for n, d in drift.items()]
    text = format_table(["keyframes", "s", "peak GB", "scale err %", "scale z", "rot deg", "tra mm", "rounds",
                         "converged"], rows)
    rows = [[f"{duration:g} s", d.get("size", "-"), fmt(d.get("seconds"), 2), fmt(d.get("peak_gb"), 2),
             fmt(d.get("offset_err_ms"), 3), fmt(d.get("offset_z"), 2), fmt(d.get("rot_deg"), 4),
             fmt(d.get("tra_mm"), 3), d.get("rounds", "-")] for duration, d in streams.items()]
    return text + "\n\n" + format_table(["recording", "frames", "s", "peak GB", "offset err ms", "offset z",
                                         "rot deg", "tra mm", "rounds"], rows)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the cases (each in a subprocess), print the tables and the targets; return 0."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=list(SIZES), help="drift model keyframes")
    parser.add_argument("--streams", type=float, nargs="*", default=list(STREAM_SECONDS),
                        help="calibrate_streams recording lengths [s]")
    parser.add_argument("--quick", action="store_true", help="sizes 300 and 1000, streams 60 s")
    parser.add_argument("--case", help=argparse.SUPPRESS)  # one case, in this process (the subprocesses)
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if args.case:
        print(json.dumps(run_case(args.case)))
        return 0
    sizes, durations = ((300, 1000), (60.0,)) if args.quick else (args.sizes, args.streams)
    start = time.perf_counter()
    drift: dict[int, dict[str, Any]] = {}
    for n in sizes:
        drift[n] = in_subprocess(f"drift:{n}")
        print(f"  drift model, {n} keyframes: {fmt(drift[n].get('seconds'), 1)} s", flush=True)
    streams: dict[float, dict[str, Any]] = {}
    for duration in durations:
        streams[duration] = in_subprocess(f"streams:{duration:g}")
        print(f"  calibrate_streams, {duration:g} s: {fmt(streams[duration].get('seconds'), 1)} s", flush=True)
    print("\n" + _tables(drift, streams))
    targets = _targets(drift, streams)
    print("\ntargets:")
    for ok, text in targets:
        print(f"  {mark(ok)}  {text}")
    print(f"\n{sum(ok for ok, _ in targets)} of {len(targets)} targets met; wall time "
          f"{time.perf_counter() - start:.0f} s")
    if args.json:
        write_json(args.json, {"benchmark": "scaling", "drift": {str(k): v for k, v in drift.items()},
                               "streams": {f"{k:g}": v for k, v in streams.items()},
                               "targets": [{"met": ok, "text": text} for ok, text in targets]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
