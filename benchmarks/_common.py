"""Helpers shared by the benchmark scripts in this folder (timing, errors, tables, JSON output).

Not a public module: the scripts import it as ``_common`` (run them as ``python benchmarks/<script>.py``,
which puts this folder on ``sys.path``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import pose_difference

T = TypeVar("T")

#: The package's formulations with the paper's names: "SE" (stations, AX=ZB), "se" (motions, AX=XB).
PAPER_NAMES: dict[str, str] = {"AX=ZB": "SE", "AX=XB": "se"}


def run_calibrate(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, formulation: str,
                  noise: str = "auto") -> ghe.CalibrationResult:
    """``ghe.calibrate`` eye-in-hand with automatic weighting.

    Args:
        base_T_tcp: (N, 4, 4) robot readings [m].
        cam_T_target: (N, 4, 4) camera poses of the target [m].
        formulation: "AX=ZB" or "AX=XB".
        noise: "auto" (the default estimator: Gaussian noise model, robust) or "paper" (the published one).

    Returns:
        The calibration result.
    """
    return ghe.calibrate(base_T_tcp, cam_T_target, formulation=formulation, setup="eye_in_hand", noise=noise)


def timed(fn: Callable[[], T]) -> tuple[T, float]:
    """Call ``fn()`` once and return ``(its result, wall time [s])``."""
    start = time.perf_counter()
    result = fn()
    return result, time.perf_counter() - start


def error_deg_mm(estimate: Any, truth: np.ndarray) -> tuple[float, float]:
    """Rotation error [deg] and translation error [mm] of an estimated pose (Pose3 or (4, 4)) against the truth."""
    rot_rad, tra_m = pose_difference(estimate, truth)
    return float(np.rad2deg(rot_rad)), tra_m * 1e3


def format_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain-text table: left-aligned first column, right-aligned others, floats printed as given (str)."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[k]) for r in cells) for k in range(len(headers))]

    def line(row: list[str]) -> str:
        return "  ".join(c.ljust(w) if k == 0 else c.rjust(w) for k, (c, w) in enumerate(zip(row, widths)))

    return "\n".join([line(cells[0]), "  ".join("-" * w for w in widths)] + [line(r) for r in cells[1:]])


def verdict(ok: bool) -> str:
    """``"PASS"`` or ``"FAIL"``."""
    return "PASS" if ok else "FAIL"


def write_json(path: str, payload: dict[str, Any]) -> None:
    """Write ``payload`` as indented JSON to ``path`` (parent folders are created)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out}")


def parallel_map(fn: Callable[[Any], T], jobs: Sequence[Any], workers: int) -> list[T]:
    """``[fn(job) for job in jobs]``, in ``workers`` processes (``concurrent.futures.ProcessPoolExecutor``).

    ``workers <= 1`` runs in this process (no pickling, easier debugging). ``fn`` must be a module-level
    function and the jobs and results picklable. Results keep the order of ``jobs``; an exception in a job
    propagates.
    """
    if workers <= 1 or len(jobs) <= 1:
        return [fn(job) for job in jobs]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(fn, jobs))


def run_jobs(fn: Callable[[Any], dict[str, Any]], jobs: Sequence[Any], workers: int,
             describe: Callable[[int, int, dict[str, Any]], str | None]) -> list[dict[str, Any]]:
    """``[fn(job) for job in jobs]`` in ``workers`` processes, in the order of ``jobs``, with progress.

    ``describe(count, total, result)`` gives the line to print as the ``count``-th job completes (None: none).
    """
    done: list[dict[str, Any] | None] = [None] * len(jobs)

    def report(k: int, out: dict[str, Any]) -> None:
        done[k] = out
        line = describe(sum(d is not None for d in done), len(jobs), out)
        if line is not None:
            print(line, flush=True)

    if workers <= 1 or len(jobs) <= 1:
        for k, job in enumerate(jobs):
            report(k, fn(job))
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(fn, job): k for k, job in enumerate(jobs)}
            for future in as_completed(futures):
                report(futures[future], future.result())
    return [d for d in done if d is not None]


def rms(x: Sequence[float]) -> float:
    """Root mean square of ``x`` (NaN when empty)."""
    return math.sqrt(float(np.mean(np.square(x)))) if len(x) else math.nan


def fmt(x: float | None, digits: int = 3) -> str:
    """``x`` with ``digits`` decimals, or "-" for None / NaN / inf."""
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def mark(ok: bool) -> str:
    """``"met"`` or ``"missed"`` (a target reported, not enforced)."""
    return "met   " if ok else "missed"



@dataclass
class Verdicts:
    """A benchmark's PASS/FAIL lines: its targets and informational ones."""

    lines: list[tuple[bool, str, bool]] = field(default_factory=list)  # (passed, text, is_target)

    def add(self, passed: bool, text: str, target: bool = True) -> None:
        """Record one verdict (``target=False``: for information only)."""
        self.lines.append((passed, text, target))

    @property
    def passed(self) -> bool:
        """Whether every target passed."""
        return all(p for p, _, target in self.lines if target)

    def print(self) -> None:
        """Print the targets, then the informational verdicts, then the count."""
        for want, title in ((True, "targets (calibrate() default)"), (False, "for information")):
            chosen = [(p, t) for p, t, target in self.lines if target == want]
            if chosen:
                print(f"\n{title}:")
                for passed, text in chosen:
                    print(f"  {verdict(passed)}  {text}")
        targets = [p for p, _, target in self.lines if target]
        print(f"\n{sum(targets)} of {len(targets)} targets met: {verdict(self.passed)}")

    def json(self) -> list[dict[str, Any]]:
        """The lines as JSON records."""
        return [{"passed": p, "text": t, "target": target} for p, t, target in self.lines]
