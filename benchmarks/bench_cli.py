"""Wall time of ``gtsam-handeye calibrate`` end to end on 10,000 stations (read, check, calibrate, report, JSON).

The data: 10,000 stations of the cap geometry (``geometries.cap_geometry``) with exactly Gaussian robot noise
(``noise_cases``, case robot_isotropic), written as two CSV files (``robot.csv`` with ``base_T_tcp``,
``camera.csv`` with ``cam_T_target``) in a temporary folder. Each run is a fresh process::

    python -m gtsam_handeye.cli calibrate robot.csv camera.csv -o result.json --report report.png -q

timed from the start of the process to its exit (interpreter start-up and imports included), so it measures
what a user waits for. The files are written before timing starts; every run writes new outputs. A run
counts only if it exits 0 and wrote a result with one residual per station and a PNG. The package's
bytecode is compiled first (``compileall``), as ``pip install`` does: an environment that sets
``PYTHONDONTWRITEBYTECODE`` with an editable install would otherwise recompile the package in every run
(about 0.5 s).
Target: median <= 3 s. Exit code 1 when the target fails (or a run fails).

Run from the repository root::

    python benchmarks/bench_cli.py [--repeats 3] [--stations 10000] [--json out/bench_cli.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from _common import format_table, verdict, write_json
from gtsam_handeye.files import write_poses
from gtsam_handeye.paper import geometries, noise_cases

TARGET_S = 3.0


def write_station_files(folder: Path, n: int, seed: int) -> tuple[Path, Path]:
    """Write ``n`` stations of the cap geometry with Gaussian robot noise as ``robot.csv`` / ``camera.csv``.

    Args:
        folder: where to write the two files.
        n: number of stations.
        seed: seed of the geometry and of the noise.

    Returns:
        ``(robot file, camera file)``.
    """
    truth = geometries.cap_geometry(np.random.default_rng(seed), n)
    d = noise_cases.simulate_measurements(truth, noise_cases.CASES["robot_isotropic"],
                                          np.random.default_rng([seed, 1]))
    robot, camera = folder / "robot.csv", folder / "camera.csv"
    write_poses(robot, d.base_T_tcp)
    write_poses(camera, d.cam_T_target)
    return robot, camera


def run_cli(robot: Path, camera: Path, out: Path, k: int) -> tuple[float, str]:
    """One end-to-end ``calibrate`` in a new process; ``(wall time [s], "" or what went wrong)``.

    Args:
        robot: the robot pose file.
        camera: the camera pose file.
        out: folder of the outputs (``result_k.json``, ``report_k.png``).
        k: run number (names the outputs).
    """
    result, png = out / f"result_{k}.json", out / f"report_{k}.png"
    cmd = [sys.executable, "-m", "gtsam_handeye.cli", "calibrate", str(robot), str(camera), "-o", str(result),
           "--report", str(png), "-q"]
    start = time.perf_counter()
    done = subprocess.run(cmd, check=False, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        return wall, f"exit {done.returncode}: {done.stderr.strip()[-300:]}"
    if not result.is_file() or not png.is_file():
        return wall, "no result or no report written"
    return wall, ""


def main(argv: Sequence[str] | None = None) -> int:
    """Write the files, run the command, print the table; return 0 if the target is met, else 1."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of the command (default 3)")
    parser.add_argument("--stations", type=int, default=10000, help="stations in the files (default 10000)")
    parser.add_argument("--seed", type=int, default=1000, help="seed of the data (default 1000)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)

    import compileall

    import gtsam_handeye

    compileall.compile_dir(str(Path(gtsam_handeye.__file__).parent), quiet=1)
    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        folder = Path(tmp)
        robot, camera = write_station_files(folder, args.stations, args.seed)
        times, problems = [], []
        for k in range(args.repeats):
            wall, problem = run_cli(robot, camera, folder, k)
            times.append(wall)
            if problem:
                problems.append(f"run {k}: {problem}")
            elif len(json.loads((folder / f"result_{k}.json").read_text())["residuals"]) != args.stations:
                problems.append(f"run {k}: the result does not have one residual per station")

    median = statistics.median(times)
    passed = median <= TARGET_S and not problems
    rows = [[f"calibrate -o -report, {args.stations} stations (CSV)", args.repeats, f"{median:.2f}",
             f"{min(times):.2f}", f"{max(times):.2f}", f"<= {TARGET_S:g}", verdict(passed)]]
    print(format_table(["case", "runs", "median s", "min s", "max s", "target s", "result"], rows))
    for problem in problems:
        print(f"failed: {problem}")
    print(f"overall: {verdict(passed)}")
    if args.json:
        write_json(args.json, {"benchmark": "cli", "stations": args.stations, "times_s": times, "median_s": median,
                               "target_s": TARGET_S, "problems": problems, "passed": passed})
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
