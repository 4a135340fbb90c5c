"""Monte Carlo runner for the paper's comparison (Sec. IV): every method on the same simulated data.

One trial = one :func:`gtsam_handeye.paper.simulation.simulate` draw (random X = ``tcp_T_cam``, Z =
``base_T_target``, the 18 stations, noise model #1 or #2). Every method asked for (registry entries of
:data:`gtsam_handeye.paper.methods.METHODS` or :data:`gtsam_handeye.paper.opencv.OPENCV_METHODS`, see
:func:`lookup`) runs on it at its default weighting; the weighted ones (``Method.weighted``) also run at
each ratio of a sweep (Figs. 3-6). Trials are spread over worker processes; results are plain dicts (one
row per trial, method and ratio), easy to dump as JSON or CSV. Frames: ``docs/frames.md``.

Row keys::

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
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TextIO

import numpy as np

from gtsam_handeye.conventions import MM
from gtsam_handeye.factors.factories import fixed_T_mounted, tcp_motion
from gtsam_handeye.geometry import residuals
from gtsam_handeye.geometry.poses import pose_difference, se3_inv
from gtsam_handeye.paper import simulation
from gtsam_handeye.paper.methods import METHODS, Method, MethodResult

#: sigma_tra / sigma_rot of the paper's noise [m/rad]: the centre of the default sweep.
PAPER_RATIO = simulation.PAPER_SIGMA_TRA_M / simulation.PAPER_SIGMA_ROT_RAD


def ratio_sweep(k: int = 21, decades: float = 2.0, centre: float = PAPER_RATIO) -> np.ndarray:
    """Weighting ratios for the sweep of the weighted methods, log-spaced around ``centre``.

    Args:
        k: number of ratios (the paper uses 21); 0 for none.
        decades: half-width of the sweep in decades.
        centre: the middle ratio [m/rad].

    Returns:
        (k,) ratios [m/rad], ``centre * logspace(-decades, decades, k)``.
    """
    if k == 0:
        return np.zeros(0)
    return centre * np.logspace(-decades, decades, k)


#: The default sweep: the paper's 21 ratios [m/rad] over +-2 decades around :data:`PAPER_RATIO`.
DEFAULT_RATIOS: tuple[float, ...] = tuple(float(r) for r in ratio_sweep())


def _row(
    noise_model: int,
    seed: int,
    name: str,
    ratio: float | None,
    d: simulation.SimulatedCalibration,
    est: MethodResult,
) -> dict[str, Any]:
    """One row of the module docstring: the errors of the estimate ``est`` of method ``name`` on data ``d``."""
    x_rot, x_tra = pose_difference(est.tcp_T_cam, d.tcp_T_cam)
    z = pose_difference(est.base_T_target, d.base_T_target) if est.base_T_target is not None else (None, None)
    row = {
        "noise_model": noise_model,
        "seed": seed,
        "method": name,
        "ratio": ratio,
        "x_rot_deg": float(np.rad2deg(x_rot)),
        "x_tra_mm": float(x_tra * MM),
        "z_rot_deg": None if z[0] is None else float(np.rad2deg(z[0])),
        "z_tra_mm": None if z[1] is None else float(z[1] * MM),
        "theta_rms_deg": None,
        "o_tra_rms_mm": None,
        "rounds": est.rounds,
        "ratio_used": est.ratio,
    }
    if est.base_T_target is not None:
        target_T_cam = fixed_T_mounted(d.cam_T_target, "eye_in_hand")
        P = residuals.predict_base_T_tcp(est.tcp_T_cam, est.base_T_target, target_T_cam)
        row["theta_rms_deg"], row["o_tra_rms_mm"] = _rms_deg_mm(residuals.metric_errors(P, d.base_T_tcp))
    # The consecutive motions, cam_i_T_cam_j = cam_T_target[i] @ inv(cam_T_target[j]) and tcp_i_T_tcp_j.
    cam_motions = d.cam_T_target[:-1] @ se3_inv(d.cam_T_target[1:])
    tcp_motions = tcp_motion(d.base_T_tcp[:-1], d.base_T_tcp[1:])
    P = residuals.predict_tcp_motion(est.tcp_T_cam, cam_motions)
    row["theta_motion_rms_deg"], row["o_tra_motion_rms_mm"] = _rms_deg_mm(residuals.metric_errors(P, tcp_motions))
    return row


def _rms_deg_mm(errors: np.ndarray) -> tuple[float, float]:
    """RMS of (n, 2) metric errors [rad, m] as (deg, mm)."""
    rms = np.sqrt(np.mean(errors**2, axis=0))
    return float(np.rad2deg(rms[0])), float(rms[1] * MM)


def run_trial(args: tuple[int, int, Sequence[str], Sequence[float]]) -> list[dict[str, Any]]:
    """All methods (and the ratio sweep of the weighted ones) on one simulated data set.

    Args:
        args: ``(noise_model, seed, method names, ratios [m/rad])``; a tuple so that it can be mapped over
            a pool (the methods are looked up by name in the worker, :func:`lookup`).

    Returns:
        One row per (method, ratio); see the module docstring.
    """
    noise_model, seed, names, ratios = args
    d = simulation.simulate(seed, noise_model=noise_model)
    rows = []
    for name in names:
        method = lookup(name)
        sweep: Iterable[float | None] = [None, *ratios] if method.weighted else [None]
        for ratio in sweep:
            rows.append(_row(noise_model, seed, name, ratio, d, method(d.base_T_tcp, d.cam_T_target, ratio)))
    return rows


def lookup(name: str) -> Method:
    """A registered method by name: the paper's (:data:`~.methods.METHODS`) or OpenCV's (``cv_*``).

    Args:
        name: e.g. ``"SE"`` or ``"cv_TSAI"`` (OpenCV's need OpenCV installed only when called).

    Returns:
        The registry entry.

    Raises:
        KeyError: an unknown name.
    """
    if name in METHODS:
        return METHODS[name]
    from gtsam_handeye.paper.opencv import OPENCV_METHODS

    if name not in OPENCV_METHODS:
        raise KeyError(f"unknown method {name!r}; known: {', '.join([*METHODS, *OPENCV_METHODS])}")
    return OPENCV_METHODS[name]


def progress_bar(done: int, total: int, stream: TextIO | None = None) -> None:
    """A text progress bar, redrawn in place.

    Args:
        done: trials done.
        total: trials in all.
        stream: where to draw it; None for ``sys.stderr``.
    """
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
    ratios: Sequence[float] | np.ndarray = DEFAULT_RATIOS,
    names: Sequence[str] = tuple(METHODS),
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = progress_bar,
) -> list[dict[str, Any]]:
    """Run the paper's Monte Carlo comparison.

    Args:
        trials: Monte Carlo runs per noise model (the paper: 100), at least 1.
        noise_models: which of the paper's noise models (1, 2).
        ratios: weighting ratios [m/rad] for the weighted methods' sweep (empty: defaults only).
        names: methods to run, by registry name (:func:`lookup`).
        seed: trial t uses simulation seed ``seed + t`` (the same data for every method).
        workers: processes (default: the machine's cores); 1 runs in this process.
        progress: ``f(done, total)`` called after each trial (default: a bar on stderr); None: quiet.

    Returns:
        Rows as described in the module docstring, ordered by noise model, trial, method, ratio.

    Raises:
        ValueError: ``trials`` or ``workers`` below 1.
        KeyError: an unknown method name.
    """
    if trials < 1:
        raise ValueError(f"trials must be at least 1, got {trials!r}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be at least 1 (or None for all cores), got {workers!r}")
    for name in names:
        lookup(name)  # unknown names fail here, not in a worker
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


def summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (noise model, method, ratio): the std over trials of each error, like the paper's figures.

    The "std" of an error that is an angle or a distance (never negative) is its RMS over the trials,
    i.e. the second moment the paper reports (Sec. IV-A: the biases are negligible).

    Args:
        rows: rows of :func:`run_monte_carlo`.

    Returns:
        One entry per (noise model, method, ratio), in order of first appearance: ``noise_model``,
        ``method``, ``ratio``, ``trials`` and the RMS of each error key of the rows (deg, mm; None when no
        trial has the error).
    """
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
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
