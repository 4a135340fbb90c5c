"""Statistical checks too slow for the test suite, at full size: each one a claim over many trials, PASS/FAIL.

The test suite keeps a fast test of each code path (fewer trials, with the margin in the same number of
Monte-Carlo standard deviations, or the code run on a tiny case); the checks here are the suite's former
tests with their assertions unchanged. Every check uses fixed seeds, so its numbers are deterministic.

Checks (``--only`` selects groups):

* ``paper``: the paper's claims (``reproduction.checks``) on 30 Monte Carlo trials at the default
  weighting: noise model #1, SE has the lowest ``tcp_T_cam`` std (rotation and translation) of the
  seven methods; noise model #2, se; the automatic weighting settles within 5 rounds (margins measured
  10-25 % over the runner-up). Fast test: ``tests/test_paper.py`` (3 trials; ``checks`` on made-up reports).
* ``oracle``: the ML estimate with the true covariances (``crb.oracle_ml``) has the Cramer-Rao bound's
  RMS errors: ``RMS(error) / sqrt(mean(CRB trace))`` in [0.9, 1.1] for the hand-eye rotation angle and
  translation, and the mean 12-dimensional NEES of (X, Z) with the CRB's information within 10 % of 12;
  paper geometry with case robot_camera (150 trials) and cap geometry with robot_anisotropic (100 trials).
  The Monte-Carlo standard deviation of each ratio is 3.5-4 % at 150 trials and 4-5 % at 100 (bootstrap),
  so the margin of 10 % is 2-3 of them; the NEES's is 3-3.5 %. Trial k draws its geometry and noise from
  ``default_rng([2024, k])``. Eye-to-hand (paper geometry, robot_camera, 60 trials from
  ``default_rng([77, k])``): mean NEES within 15 % of 12 (Monte-Carlo std 6 %). Fast test:
  ``tests/test_noise_cases.py`` (40 and 20 trials).

Run from the repository root::

    python benchmarks/bench_statistics.py [--only paper oracle] [--workers 2] [--json out/bench_statistics.json]

Exit code 1 when a check fails.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from _common import format_table, verdict, write_json
from gtsam_handeye.geometry.poses import pose_difference
from gtsam_handeye.paper import crb as cramer_rao
from gtsam_handeye.paper import geometries as geo
from gtsam_handeye.paper import noise_cases as nc
from gtsam_handeye.paper import reproduction

#: One checked claim: (group, claim, measured value as text, target as text, passed).
Check = tuple[str, str, str, str, bool]


def paper_checks(workers: int) -> list[Check]:
    """The reproduction's own claims on 30 trials at the default weighting (no sweep, no OpenCV)."""
    with tempfile.TemporaryDirectory(prefix="bench_statistics_") as out:
        report = reproduction.run_paper(trials=30, ratios=0, out=Path(out), workers=workers, opencv=False,
                                        progress=None, log=lambda _m: None)
    return [("paper", claim, {True: "holds", False: "fails"}.get(held, "no data"), "holds", held is True)
            for claim, held in report["checks"].items()]


def oracle_statistics(geometry: str, case: str, trials: int, seed: int, setup: str) -> dict[str, float]:
    """The oracle's RMS errors over the CRB's and its mean NEES over 12, on ``trials`` draws.

    Trial k draws a geometry (``geometries.GEOMETRIES[geometry]``, eye-to-hand: the paper's eye-to-hand
    one) and the noise from ``default_rng([seed, k])`` and runs the oracle from Shah's closed form.

    Returns:
        ``{"rot": RMS(angle error) / sqrt(mean(CRB rotation trace)), "tra": the same for the translation,
        "nees": mean NEES / 12}``.
    """
    sq = np.zeros(4)
    nees = []
    for k in range(trials):
        rng = np.random.default_rng([seed, k])
        truth = geo.GEOMETRIES[geometry](rng) if setup == "eye_in_hand" else geo.paper_geometry_eye_to_hand(rng)
        covs = cramer_rao.residual_covariances(truth, nc.CASES[case])
        crb = cramer_rao.cramer_rao_bound(truth, covs)
        data = nc.simulate_measurements(truth, nc.CASES[case], rng)
        oracle = cramer_rao.oracle_ml(data.base_T_tcp, data.cam_T_target, covs, setup=setup)
        rot, tra = pose_difference(oracle.tcp_T_mounted, truth.tcp_T_mounted)
        sq += [rot**2, tra**2, crb.rot_rms_rad**2, crb.tra_rms_m**2]
        xi = np.concatenate([cramer_rao.tangent_error(oracle.tcp_T_mounted, truth.tcp_T_mounted),
                             cramer_rao.tangent_error(oracle.base_T_fixed, truth.base_T_fixed)])
        nees.append(xi @ crb.information @ xi)
    return {"rot": float(np.sqrt(sq[0] / sq[2])), "tra": float(np.sqrt(sq[1] / sq[3])),
            "nees": float(np.mean(nees) / 12)}


def oracle_checks() -> list[Check]:
    """The oracle against the CRB: eye-in-hand on two geometries, and eye-to-hand."""
    checks: list[Check] = []
    for geometry, case, trials in (("paper", "robot_camera", 150), ("cap", "robot_anisotropic", 100)):
        s = oracle_statistics(geometry, case, trials, 2024, "eye_in_hand")
        name = f"{geometry} geometry, {case}, {trials} trials"
        checks += [("oracle", f"{name}: RMS rotation error / CRB", f"{s['rot']:.3f}", "[0.9, 1.1]",
                    0.9 <= s["rot"] <= 1.1),
                   ("oracle", f"{name}: RMS translation error / CRB", f"{s['tra']:.3f}", "[0.9, 1.1]",
                    0.9 <= s["tra"] <= 1.1),
                   ("oracle", f"{name}: mean NEES / 12", f"{s['nees']:.3f}", "1 +- 0.1", abs(s["nees"] - 1) < 0.1)]
    s = oracle_statistics("paper", "robot_camera", 60, 77, "eye_to_hand")
    checks.append(("oracle", "eye-to-hand, paper geometry, robot_camera, 60 trials: mean NEES / 12",
                   f"{s['nees']:.3f}", "1 +- 0.15", abs(s["nees"] - 1) < 0.15))
    return checks


def main(argv: Sequence[str] | None = None) -> int:
    """Run the selected checks, print the table; return 0 if every check passes, else 1."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--only", nargs="+", choices=("paper", "oracle"), default=["paper", "oracle"],
                        help="the groups to run (default: all)")
    parser.add_argument("--workers", type=int, default=2, help="processes of the paper's Monte Carlo (default 2)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    checks: list[Check] = []
    if "paper" in args.only:
        checks += paper_checks(args.workers)
    if "oracle" in args.only:
        checks += oracle_checks()
    passed = all(c[4] for c in checks)
    print(format_table(["check", "measured", "target", "result"],
                       [[f"{g}: {claim}", value, target, verdict(ok)] for g, claim, value, target, ok in checks]))
    print(f"overall: {verdict(passed)} ({time.perf_counter() - start:.0f} s)")
    if args.json:
        payload: dict[str, Any] = {"benchmark": "statistics", "passed": passed, "checks": [
            {"group": g, "claim": claim, "measured": value, "target": target, "passed": ok}
            for g, claim, value, target, ok in checks]}
        write_json(args.json, payload)
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
