"""Monte Carlo runner for the paper's comparison (Sec. IV): every method on the same simulated data.

One trial = one :func:`gtsam_handeye.simulation.simulate` draw (random ``tcp_T_cam``, ``base_T_target``,
the 18 stations, noise model #1 or #2). Every method of :mod:`gtsam_handeye.methods` runs on it at its
default weighting; the weighted methods also run at each ratio of a sweep (Figs. 3-6). Trials are spread
over worker processes; results are plain dicts (one row per trial, method and ratio), easy to dump
as JSON or CSV.

Row keys:
    noise_model (1 | 2), seed, method, ratio (float, or None for the method's default weighting),
    x_rot_deg, x_tra_mm       error of tcp_T_cam against the truth (angle, distance)
    z_rot_deg, z_tra_mm       error of base_T_target (None when the method does not estimate it)
    theta_rms_deg, o_tra_rms_mm   RMS of the paper's metrics over the calibration stations (AX=ZB
                              prediction of base_T_tcp with the estimate), Figs. 5 and 6
    theta_motion_rms_deg, o_tra_motion_rms_mm   the same over the consecutive motions (AX=XB prediction
                              of tcp_i_T_tcp_j), Figs. 5 and 6
    rounds                    re-weighting solves of the automatic weighting (None otherwise)
    ratio_used                the ratio the method ended with (the automatic one for SE/se)
"""

from __future__ import annotations

import os
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterable, Optional, Sequence

import numpy as np

from .. import residuals

from . import methods, simulation
from ..poses import pose_difference, se3_inv

#: sigma_tra / sigma_rot of the paper's noise [m/rad]: the centre of the default sweep.
PAPER_RATIO = simulation.PAPER_SIGMA_TRA_M / simulation.PAPER_SIGMA_ROT_RAD


def ratio_sweep(k: int = 21, decades: float = 2.0, centre: float = PAPER_RATIO) -> np.ndarray:
    """``k`` weighting ratios [m/rad], log-spaced over +-``decades`` around ``centre`` (the paper uses 21)."""
    if k == 0:
        return np.zeros(0)
    return centre * np.logspace(-decades, decades, k)


def _row(noise_model: int, seed: int, name: str, ratio: Optional[float], d, est) -> dict:
    x_rot, x_tra = pose_difference(est.tcp_T_cam, d.tcp_T_cam)
    z = pose_difference(est.base_T_target, d.base_T_target) if est.base_T_target is not None else (None, None)
    row = {
        "noise_model": noise_model,
        "seed": seed,
        "method": name,
        "ratio": ratio,
        "x_rot_deg": float(np.rad2deg(x_rot)),
        "x_tra_mm": float(x_tra * 1e3),
        "z_rot_deg": None if z[0] is None else float(np.rad2deg(z[0])),
        "z_tra_mm": None if z[1] is None else float(z[1] * 1e3),
        "theta_rms_deg": None,
        "o_tra_rms_mm": None,
        "rounds": est.rounds,
        "ratio_used": est.ratio,
    }
    if est.base_T_target is not None:
        P = residuals.predict_base_T_tcp(est.tcp_T_cam, est.base_T_target, se3_inv(d.cam_T_target))
        row["theta_rms_deg"], row["o_tra_rms_mm"] = _rms_deg_mm(residuals.metric_errors(P, d.base_T_tcp))
    cam_motions = d.cam_T_target[:-1] @ se3_inv(d.cam_T_target[1:])
    tcp_motions = se3_inv(d.base_T_tcp[:-1]) @ d.base_T_tcp[1:]
    P = residuals.predict_tcp_motion(est.tcp_T_cam, cam_motions)
    row["theta_motion_rms_deg"], row["o_tra_motion_rms_mm"] = _rms_deg_mm(residuals.metric_errors(P, tcp_motions))
    return row


def _rms_deg_mm(errors: np.ndarray) -> tuple[float, float]:
    """RMS of (n, 2) metric errors [rad, m] as (deg, mm)."""
    rms = np.sqrt(np.mean(errors**2, axis=0))
    return float(np.rad2deg(rms[0])), float(rms[1] * 1e3)


def run_trial(args: tuple[int, int, Sequence[str], Sequence[float]]) -> list[dict]:
    """All methods (and the ratio sweep of the weighted ones) on one simulated data set.

    Args:
        args: ``(noise_model, seed, method names, ratios)``; a tuple so that it can be mapped over a pool.

    Returns:
        One row per (method, ratio); see the module docstring.
    """
    noise_model, seed, names, ratios = args
    d = simulation.simulate(seed, noise_model=noise_model)
    rows = []
    for name in names:
        f = lookup(name)
        sweep: Iterable[Optional[float]] = [None, *ratios] if name in methods.WEIGHTED else [None]
        for ratio in sweep:
            rows.append(_row(noise_model, seed, name, ratio, d, f(d.base_T_tcp, d.cam_T_target, ratio)))
    return rows


def lookup(name: str) -> methods.Method:
    """A method by name: the paper's (:data:`methods.METHODS`) or OpenCV's (``cv_*``, when installed)."""
    if name in methods.METHODS:
        return methods.METHODS[name]
    from . import opencv as opencv_methods

    return opencv_methods.OPENCV_METHODS[name]


def progress_bar(done: int, total: int, stream=None) -> None:
    """A text progress bar on stderr (or ``stream``), redrawn in place."""
    stream = stream or sys.stderr
    width = 30
    filled = int(width * done / max(total, 1))
    stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} trials")
    if done == total:
        stream.write("\n")
    stream.flush()


def run_monte_carlo(
    trials: int = 100,
    noise_models: Sequence[int] = (1, 2),
    ratios: Sequence[float] = tuple(ratio_sweep()),
    names: Sequence[str] = tuple(methods.METHODS),
    seed: int = 0,
    workers: Optional[int] = None,
    progress: Optional[Callable[[int, int], None]] = progress_bar,
) -> list[dict]:
    """Run the paper's Monte Carlo comparison.

    Args:
        trials: Monte Carlo runs per noise model (the paper: 100).
        noise_models: which of the paper's noise models (1, 2).
        ratios: weighting ratios [m/rad] for the weighted methods' sweep (empty: defaults only).
        names: methods to run (keys of :data:`gtsam_handeye.methods.METHODS`).
        seed: trial t uses simulation seed ``seed + t`` (the same data for every method).
        workers: processes (default: the machine's cores); 1 runs in this process.
        progress: ``f(done, total)`` called after each trial (default: a bar on stderr); None: quiet.

    Returns:
        Rows as described in the module docstring, ordered by noise model, trial, method, ratio.
    """
    jobs = [(nm, seed + t, tuple(names), tuple(float(r) for r in ratios)) for nm in noise_models for t in range(trials)]
    workers = workers or os.cpu_count() or 1
    rows: list[dict] = []
    if workers == 1:
        for k, job in enumerate(jobs):
            rows += run_trial(job)
            if progress:
                progress(k + 1, len(jobs))
        return rows
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for k, result in enumerate(pool.map(run_trial, jobs, chunksize=max(1, len(jobs) // (8 * workers)))):
            rows += result
            if progress:
                progress(k + 1, len(jobs))
    return rows


def summarize(rows: Sequence[dict]) -> list[dict]:
    """Per (noise model, method, ratio): the std over trials of each error, like the paper's figures.

    The "std" of an error that is an angle or a distance (never negative) is its RMS over the trials,
    i.e. the second moment the paper reports (Sec. IV-A: the biases are negligible).
    """
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["noise_model"], r["method"], r["ratio"]), []).append(r)
    out = []
    for (nm, name, ratio), g in groups.items():
        entry = {"noise_model": nm, "method": name, "ratio": ratio, "trials": len(g)}
        for key in ("x_rot_deg", "x_tra_mm", "z_rot_deg", "z_tra_mm", "theta_rms_deg", "o_tra_rms_mm",
                    "theta_motion_rms_deg", "o_tra_motion_rms_mm"):
            vals = [r[key] for r in g if r[key] is not None]
            entry[key] = float(np.sqrt(np.mean(np.square(vals)))) if vals else None
        out.append(entry)
    return out
