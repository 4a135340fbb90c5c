"""Wall time of the full ``gtsam_handeye.calibrate()`` (closed-form start, automatic weighting, covariances).

Measured, eye-in-hand, noise model #1 (pose noise on ``base_T_tcp``, the paper's 0.15 deg / 0.35 mm):

* the default ``calibrate()`` (Gaussian noise model, model choice, robust pipeline), AX=ZB on the paper's
  18 stations (Sec. IV, ``simulate(seed, 1)``): median over ``--repeats`` calls, cycling over ``--seeds``
  data sets. Target: <= 10 ms.
* the paper's estimator (``noise="paper"``) on the same stations. Target: <= 25 ms.
* AX=XB on the same 18 stations (consecutive motions), default: median likewise; reported, no target.
* the default, AX=ZB on 10,000 stations with exactly Gaussian robot noise (``noise_cases``, case
  robot_isotropic on the cap geometry): median over ``--repeats-large`` calls, one data set per call.
  Target: <= 0.5 s.
* the same on 10,000 random stations with noise model #1 (``verification_stations``, ``perturb_pose``):
  reported, no target. That noise is not Gaussian in the tangent (its tails put about 2 % of the stations
  beyond the chi-square bound), so the robust pipeline rejects them and refits.

One untimed warm-up call per formulation comes first. The data are built before timing starts. The
targets are for an idle 2-core machine with one BLAS thread (``--blas-threads``, default 1: the limit is set
with ``threadpoolctl`` for the whole run; 0 leaves BLAS's own threads). Exit code 1 when a target fails.

Run from the repository root::

    python benchmarks/bench_speed.py [--repeats 50] [--blas-threads 1] [--json out/bench_speed.json]
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from threadpoolctl import ThreadpoolController  # type: ignore[import-untyped]

from _common import format_table, run_calibrate, verdict, write_json
from gtsam_handeye.geometry.poses import se3_inv
from gtsam_handeye.paper import geometries, noise_cases, simulation

TARGET_18_S = 0.010
TARGET_18_PAPER_S = 0.025
TARGET_LARGE_S = 0.5


@dataclass(frozen=True)
class Case:
    """One timed configuration: a formulation on a list of data sets ``(base_T_tcp, cam_T_target)``."""

    name: str
    formulation: str
    data: list[tuple[np.ndarray, np.ndarray]]
    calls: int
    target_s: float | None
    noise: str = "auto"


def paper_data(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The paper's 18-station set-up with noise model #1: ``(base_T_tcp, cam_T_target)``."""
    d = simulation.simulate(seed, 1)
    return d.base_T_tcp, d.cam_T_target


def many_stations_data(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random stations, random hand-eye and robot-world (|t| = 30 cm), noise model #1 on each reading."""
    rng = np.random.default_rng(seed)
    tcp_T_cam = simulation.random_hand_eye(rng)
    base_T_target = simulation.random_hand_eye(rng)
    target_T_cam = simulation.verification_stations(rng, n)
    truth = simulation.true_robot_poses(tcp_T_cam, base_T_target, target_T_cam)
    base_T_tcp = np.array([
        simulation.perturb_pose(T, rng, simulation.PAPER_SIGMA_ROT_RAD, simulation.PAPER_SIGMA_TRA_M) for T in truth
    ])
    return base_T_tcp, se3_inv(target_T_cam)


def gaussian_stations_data(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` stations of the cap geometry with exactly Gaussian robot noise (case robot_isotropic)."""
    truth = geometries.cap_geometry(np.random.default_rng(seed), n)
    d = noise_cases.simulate_measurements(truth, noise_cases.CASES["robot_isotropic"],
                                          np.random.default_rng([seed, 1]))
    return d.base_T_tcp, d.cam_T_target


def median_time(case: Case) -> tuple[float, list[float], float]:
    """Median and all wall times [s] of ``case.calls`` calls, cycling over the case's data sets, and the
    median process (CPU) time [s] of a call (less sensitive to other processes on a shared machine)."""
    times, cpu = [], []
    for k in range(case.calls):
        wall, start = time.perf_counter(), time.process_time()
        run_calibrate(*case.data[k % len(case.data)], case.formulation, case.noise)
        cpu.append(time.process_time() - start)
        times.append(time.perf_counter() - wall)
    return statistics.median(times), times, statistics.median(cpu)


def blas_limit(threads: int) -> contextlib.AbstractContextManager[object]:
    """A context with ``threads`` BLAS threads (threadpoolctl), or a no-op for 0 (BLAS's own threads)."""
    if threads <= 0:
        return contextlib.nullcontext()
    return ThreadpoolController().limit(limits=threads, user_api="blas")


def run_cases(cases: list[Case]) -> tuple[list[list[object]], list[dict[str, object]], bool]:
    """Time every case: the table's rows, the JSON results, and whether every target was met."""
    rows: list[list[object]] = []
    results: list[dict[str, object]] = []
    ok = True
    for case in cases:
        median, times, cpu = median_time(case)
        passed = case.target_s is None or median <= case.target_s
        ok &= passed
        target = "-" if case.target_s is None else f"<= {case.target_s * 1e3:g}"
        rows.append([case.name, case.calls, f"{median * 1e3:.1f}", f"{min(times) * 1e3:.1f}",
                     f"{max(times) * 1e3:.1f}", f"{cpu * 1e3:.1f}", target,
                     verdict(passed) if case.target_s else "info"])
        results.append({"case": case.name, "formulation": case.formulation, "stations": len(case.data[0][0]),
                        "calls": case.calls, "median_s": median, "times_s": times, "median_cpu_s": cpu,
                        "target_s": case.target_s, "passed": passed})
    return rows, results, ok


def main(argv: Sequence[str] | None = None) -> int:
    """Run the timings, print the table; return 0 if every target is met, else 1."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=50, help="calls per 18-station case (default 50)")
    parser.add_argument("--seeds", type=int, default=10, help="18-station data sets, seeds 0..N-1 (default 10)")
    parser.add_argument("--repeats-large", type=int, default=3, help="calls on the large case (default 3)")
    parser.add_argument("--stations-large", type=int, default=10000, help="size of the large case (default 10000)")
    parser.add_argument("--blas-threads", type=int, default=1,
                        help="BLAS threads during the run (default 1, as the targets; 0: BLAS's own)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)

    small = [paper_data(seed) for seed in range(args.seeds)]
    large = [gaussian_stations_data(1000 + k, args.stations_large) for k in range(args.repeats_large)]
    tails = [many_stations_data(1000 + k, args.stations_large) for k in range(args.repeats_large)]
    cases = [
        Case("default, AX=ZB, 18 stations", "AX=ZB", small, args.repeats, TARGET_18_S),
        Case("noise='paper', AX=ZB, 18 stations", "AX=ZB", small, args.repeats, TARGET_18_PAPER_S, "paper"),
        Case("default, AX=XB, 18 stations", "AX=XB", small, args.repeats, None),
        Case(f"default, AX=ZB, {args.stations_large} stations", "AX=ZB", large, args.repeats_large, TARGET_LARGE_S),
        Case(f"default, AX=ZB, {args.stations_large} stations, noise #1", "AX=ZB", tails, args.repeats_large, None),
    ]
    with blas_limit(args.blas_threads):
        for formulation in ("AX=ZB", "AX=XB"):
            for noise in ("auto", "paper"):
                run_calibrate(*small[0], formulation, noise)  # warm-up, untimed
        rows, results, ok = run_cases(cases)
    print(format_table(["case", "calls", "median ms", "min ms", "max ms", "median cpu ms", "target ms", "result"],
                       rows))
    print(f"overall: {verdict(ok)} (BLAS threads: {args.blas_threads or 'default'})")
    if args.json:
        write_json(args.json, {"benchmark": "speed", "blas_threads": args.blas_threads, "results": results,
                               "passed": ok})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
