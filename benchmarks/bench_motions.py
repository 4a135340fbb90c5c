"""Wall and CPU time of the default AX=XB ``calibrate()`` on 100 / 1,000 / 10,000 stations.

AX=XB forms the consecutive motions of the stations; neighbouring motions share a station, so their
residuals are correlated and the hand-eye's covariance is propagated from the stations
(:func:`gtsam_handeye.covariance.overlap.motion_uncertainty`, O(M + N)). Data: the cap geometry with exactly
Gaussian robot noise (``noise_cases``, case robot_isotropic), eye-in-hand, the same data as bench_speed.py's large case.
Each size: one untimed warm-up call on 18 stations first, then ``--repeats`` calls on one data set per call;
median wall and median process (CPU) time are reported (CPU is less sensitive to other processes on a
shared machine). One BLAS thread by default (``threadpoolctl``). No targets: reported only.

Measured at load 2-3 (2 cores), median CPU of 3 calls: 100 stations 0.06 s, 1,000 stations 1.1 s,
10,000 stations 6.5 s; before the covariance was formed by blocks, 1,000 stations took 24 s of CPU
(55 s wall) and 10,000 did not fit in memory (a dense (6M, 6N) map of 29 GB).

Run from the repository root::

    python benchmarks/bench_motions.py [--sizes 100 1000 10000] [--repeats 3] [--json out/bench_motions.json]
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
import time
from collections.abc import Sequence

import numpy as np
from threadpoolctl import ThreadpoolController  # type: ignore[import-untyped]

from _common import format_table, run_calibrate, write_json
from gtsam_handeye.paper import geometries, noise_cases


def gaussian_stations_data(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` stations of the cap geometry with exactly Gaussian robot noise (case robot_isotropic)."""
    truth = geometries.cap_geometry(np.random.default_rng(seed), n)
    d = noise_cases.simulate_measurements(truth, noise_cases.CASES["robot_isotropic"],
                                          np.random.default_rng([seed, 1]))
    return d.base_T_tcp, d.cam_T_target


def blas_limit(threads: int) -> contextlib.AbstractContextManager[object]:
    """A context with ``threads`` BLAS threads (threadpoolctl), or a no-op for 0 (BLAS's own threads)."""
    if threads <= 0:
        return contextlib.nullcontext()
    return ThreadpoolController().limit(limits=threads, user_api="blas")


def time_size(n: int, repeats: int) -> dict[str, object]:
    """Median wall and CPU time [s] of ``repeats`` default AX=XB calls on ``n`` stations (data sets 1000+k)."""
    data = [gaussian_stations_data(1000 + k, n) for k in range(repeats)]
    wall, cpu = [], []
    for B, C in data:
        w, c = time.perf_counter(), time.process_time()
        result = run_calibrate(B, C, "AX=XB")
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
        if not np.all(np.isfinite(result.covariance_hand_eye)):
            raise RuntimeError(f"{n} stations: the hand-eye covariance is not finite")
    return {"stations": n, "calls": repeats, "median_s": statistics.median(wall), "times_s": wall,
            "median_cpu_s": statistics.median(cpu), "cpu_s": cpu}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the timings and print the table; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000], help="numbers of stations")
    parser.add_argument("--repeats", type=int, default=3, help="calls per size (default 3)")
    parser.add_argument("--blas-threads", type=int, default=1,
                        help="BLAS threads during the run (default 1; 0: BLAS's own)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)

    warm = gaussian_stations_data(999, 18)
    with blas_limit(args.blas_threads):
        run_calibrate(*warm, "AX=XB")  # warm-up, untimed
        results = [time_size(n, args.repeats) for n in args.sizes]
    rows = [[f"default, AX=XB, {r['stations']} stations", r["calls"], f"{r['median_s']:.3f}",
             f"{r['median_cpu_s']:.3f}"] for r in results]
    print(format_table(["case", "calls", "median wall s", "median cpu s"], rows))
    print(f"BLAS threads: {args.blas_threads or 'default'}")
    if args.json:
        write_json(args.json, {"benchmark": "motions", "blas_threads": args.blas_threads, "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
