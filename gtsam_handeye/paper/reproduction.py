"""Regenerate the paper's evidence (Strobl & Hirzinger 2006, Secs. IV-V) from the package.

``run_paper()`` (the ``gtsam-handeye paper`` command) produces, in an output folder:

    fig2_weighting.png          Fig. 2: the weighting ratio over the automatic re-weighting rounds
    fig3_parameters_nm1.png     Fig. 3: std of the errors of tcp_T_cam and base_T_target vs the ratio, noise #1
    fig4_parameters_nm2.png     Fig. 4: the same, noise #2
    fig5_metrics_nm1.png        Fig. 5: std of the metrics theta and O_tra (stations and motions) vs the ratio, noise #1
    fig6_metrics_nm2.png        Fig. 6: the same, noise #2
    table1.csv                  Table I: calibrate on 10 / 37 stations, predict base_T_tcp on 27 more
    summary.csv, trials.csv     every (noise model, method, ratio) statistic, and every single run
    paper.json                  all of it as JSON (see :func:`run_paper`)

"std" of an error that is an angle or a distance is its RMS over the Monte Carlo trials (the second
moment the paper reports; its Sec. IV-A finds the biases negligible). Ratios are sigma_tra/sigma_rot
[m/rad] in the methods' own sense (:mod:`gtsam_handeye.paper.methods`). X is ``tcp_T_cam``, Z
``base_T_target``; frames: ``docs/frames.md``.
"""

from __future__ import annotations

import csv
import json
import os
import secrets
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gtsam_handeye.conventions import MM
from gtsam_handeye.geometry import residuals
from gtsam_handeye.geometry.poses import se3_inv
from gtsam_handeye.paper import montecarlo, plots, simulation
from gtsam_handeye.paper.methods import METHODS
from gtsam_handeye.paper.opencv import OPENCV_METHODS
from gtsam_handeye.paper.opencv import available as opencv_available
from gtsam_handeye.pipeline.calibration import calibrate

#: Start ratios [m/rad] of the Fig. 2 curves: four decades around the paper's noise ratio.
FIG2_START_RATIOS = tuple(montecarlo.PAPER_RATIO * np.logspace(-2, 2, 5))
#: Table I: calibration set sizes (stations) and the number of verification stations.
TABLE1_SIZES = (10, 37)
TABLE1_VERIFICATION = 27


def all_method_names(opencv: bool = True) -> list[str]:
    """Registry names of the methods to compare.

    Args:
        opencv: also OpenCV's seven (when OpenCV is installed).

    Returns:
        The paper's seven (:data:`~.methods.METHODS`), then OpenCV's (:data:`~.opencv.OPENCV_METHODS`).
    """
    names = list(METHODS)
    if opencv and opencv_available():
        names += list(OPENCV_METHODS)
    return names


def weighting_curves(
    seed: int = 0, start_ratios: Sequence[float] = FIG2_START_RATIOS
) -> dict[str, dict[str, list[float]]]:
    """Fig. 2 data: the ratio used in each solve of the automatic weighting, from several start ratios.

    Noise #1 with SE (AX=ZB) and noise #2 with se (AX=XB), one simulated data set each.

    Args:
        seed: simulation seed.
        start_ratios: start ratios ``sigma_tra / sigma_rot`` [m/rad] (``start_sigmas=(1, ratio)``).

    Returns:
        ``{panel: {start ratio (str): [ratio of solve 0, 1, ...]}}`` [m/rad]; the last entry is the final
        tight solve at the settled ratio.
    """
    out: dict[str, dict[str, list[float]]] = {}
    for nm, formulation, name in ((1, "AX=ZB", "SE"), (2, "AX=XB", "se")):
        d = simulation.simulate(seed, noise_model=nm)
        panel: dict[str, list[float]] = {}
        for r0 in start_ratios:
            res = calibrate(d.base_T_tcp, d.cam_T_target, formulation, start_sigmas=(1.0, float(r0)), noise="paper")
            panel[f"{r0:.6g}"] = [h.ratio for h in res.weighting_history]
        out[f"{name}, noise model #{nm}"] = panel
    return out


def table_one_trial(seed: int, names: Sequence[str]) -> list[dict[str, Any]]:
    """One trial of Table I: calibrate on 10 and on 37 stations, predict 27 verification stations.

    The stations are random in the working volume (:func:`~.simulation.verification_stations`), noise
    model #1 on every robot reading (the paper's real system showed noise model #1, Sec. V-A).

    Args:
        seed: seed of the trial's random generator (truth, stations, noise).
        names: registry names of the methods (:func:`~.montecarlo.lookup`).

    Returns:
        Rows ``{seed, method, stations, theta_deg: [27 values], o_tra_mm: [27 values]}`` [deg, mm].

    Raises:
        ValueError: a method that gives no ``base_T_target``.
    """
    rng = np.random.default_rng(seed)
    tcp_T_cam, base_T_target = simulation.random_hand_eye(rng), simulation.random_hand_eye(rng)
    target_T_cam_verify = simulation.verification_stations(rng, TABLE1_VERIFICATION)
    base_T_tcp_verify = simulation.simulate_stations(rng, tcp_T_cam, base_T_target, target_T_cam_verify, 1)
    rows = []
    for n in TABLE1_SIZES:
        target_T_cam = simulation.verification_stations(rng, n)
        base_T_tcp = simulation.simulate_stations(rng, tcp_T_cam, base_T_target, target_T_cam, 1)
        for name in names:
            est = montecarlo.lookup(name)(base_T_tcp, se3_inv(target_T_cam))
            if est.base_T_target is None:
                raise ValueError(f"{name} gives no base_T_target; Table I predicts the robot readings with it")
            P = residuals.predict_base_T_tcp(est.tcp_T_cam, est.base_T_target, target_T_cam_verify)
            e = residuals.metric_errors(P, base_T_tcp_verify)
            rows.append({"seed": seed, "method": name, "stations": n,
                         "theta_deg": np.rad2deg(e[:, 0]).tolist(), "o_tra_mm": (e[:, 1] * MM).tolist()})
    return rows


def table_one(trials: int, seed: int, names: Sequence[str],
              progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Table I: per method and calibration size, the std (RMS) of theta and O_tra over all verification
    stations of all trials.

    Args:
        trials: trials (at least 1); trial t uses seed ``seed + 10000 + t``.
        seed: first seed.
        names: registry names of the methods.
        progress: ``f(done, total)`` after each trial; None for quiet.

    Returns:
        Rows ``{method, stations, sigma_theta_deg, sigma_t_mm}``.
    """
    rows = []
    for t in range(trials):
        rows += table_one_trial(seed + 10_000 + t, names)
        if progress:
            progress(t + 1, trials)
    out = []
    for n in TABLE1_SIZES:
        for name in names:
            g = [r for r in rows if r["method"] == name and r["stations"] == n]
            theta = np.concatenate([r["theta_deg"] for r in g])
            o_tra = np.concatenate([r["o_tra_mm"] for r in g])
            out.append({"method": name, "stations": n, "sigma_theta_deg": float(np.sqrt(np.mean(theta**2))),
                        "sigma_t_mm": float(np.sqrt(np.mean(o_tra**2)))})
    return out


def _entry(summary: Sequence[dict[str, Any]], name: str) -> dict[str, Any]:
    """The JSON entry of one method for one noise model: default weighting, plus the sweep's best point."""
    rows = [s for s in summary if s["method"] == name]
    default = next(s for s in rows if s["ratio"] is None)

    def stats(s: dict[str, Any]) -> dict[str, Any]:
        return {
            "tcp_T_cam": {"rot_std_deg": s["x_rot_deg"], "tra_std_mm": s["x_tra_mm"]},
            "base_T_target": None if s["z_rot_deg"] is None else {"rot_std_deg": s["z_rot_deg"],
                                                                   "tra_std_mm": s["z_tra_mm"]},
            "theta_std_deg": s["theta_rms_deg"],
            "o_tra_std_mm": s["o_tra_rms_mm"],
            "motion_theta_std_deg": s["theta_motion_rms_deg"],
            "motion_o_tra_std_mm": s["o_tra_motion_rms_mm"],
        }

    entry = {**stats(default), "ratio": default.get("mean_ratio"),
             "weighting": montecarlo.lookup(name).default_weighting}
    if default.get("max_rounds") is not None:
        entry["rounds_max"] = default["max_rounds"]
    sweep = [s for s in rows if s["ratio"] is not None]
    if sweep:
        best = min(sweep, key=lambda s: s["x_tra_mm"])
        entry["best_sweep"] = {**stats(best), "ratio": best["ratio"]}
        entry["sweep"] = [{"ratio": s["ratio"], **stats(s)} for s in sorted(sweep, key=lambda s: s["ratio"])]
    return entry


def checks(report: dict[str, Any]) -> dict[str, bool | None]:
    """The claims the reproduction must show, evaluated on its own numbers.

    Args:
        report: the report of :func:`run_paper` (its ``noise_model_1`` and ``noise_model_2`` entries).

    Returns:
        ``{claim: True / False, or None when the data to judge it are missing}``.
    """
    out: dict[str, bool | None] = {}
    for nm, champion in (("noise_model_1", "SE"), ("noise_model_2", "se")):
        entries = report[nm]
        best = entries[champion]["tcp_T_cam"]
        others = [e["tcp_T_cam"] for n, e in entries.items() if n != champion]
        out[f"{nm}: {champion} has the lowest tcp_T_cam std (rotation and translation) of all methods"] = bool(
            all(best["rot_std_deg"] <= o["rot_std_deg"] and best["tra_std_mm"] <= o["tra_std_mm"] for o in others))
        sweep = entries[champion].get("sweep")
        if sweep:
            for key in ("rot_std_deg", "tra_std_mm"):
                lowest = min(s["tcp_T_cam"][key] for s in sweep)
                out[f"{nm}: {champion} automatic weighting within 5 % of the sweep's best ({key})"] = bool(
                    best[key] <= 1.05 * lowest)
        rounds = entries[champion].get("rounds_max")
        out[f"{nm}: {champion} automatic weighting settles within 5 rounds (max over trials: {rounds})"] = (
            None if rounds is None else bool(rounds <= 5))
    return out


def _summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """montecarlo.summarize plus, for the default weighting, the mean final ratio and the most rounds."""
    summary = montecarlo.summarize(rows)
    for s in summary:
        if s["ratio"] is None:
            key = (s["noise_model"], s["method"], None)
            g = [r for r in rows if (r["noise_model"], r["method"], r["ratio"]) == key]
            used = [r["ratio_used"] for r in g if r.get("ratio_used") is not None]
            s["mean_ratio"] = float(np.mean(used)) if used else None
            rounds = [r["rounds"] for r in g if r.get("rounds") is not None]
            s["max_rounds"] = max(rounds) if rounds else None
    return summary


def _write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Write rows as CSV, the columns in order of first appearance."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def check_options(trials: int, ratios: int, out: Path, json_path: Path | None = None,
                  workers: int | None = None) -> None:
    """Refuse, before any work, options :func:`run_paper` could not finish with.

    The output folder ``out`` may exist (its figures and tables are replaced) or will be created: it must
    not be a file, and its nearest existing folder must be writable; the JSON file's folder must exist
    (or be ``out``) and the JSON file must not be a folder; no name may be longer than the file system takes.

    Raises:
        ValueError: the first option refused, naming it (as `name=value`) and what to do.
    """
    _check_counts(trials, ratios, workers)
    out = Path(out)
    _check_out(out)
    if json_path is not None:
        _check_json_path(Path(json_path), out)


def _check_counts(trials: int, ratios: int, workers: int | None) -> None:
    if not (isinstance(trials, int) and trials >= 1):
        raise ValueError(f"`trials={trials!r}`: at least 1 trial is needed: pass `trials=100` (the paper's), or "
                         "fewer for a quick run")
    if not (isinstance(ratios, int) and ratios >= 0):
        raise ValueError(f"`ratios={ratios!r}`: the number of weighting ratios cannot be negative: pass "
                         "`ratios=21` (the paper's), or `ratios=0` to skip the sweeps")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"`workers={workers!r}`: at least 1 process is needed: pass `workers=1` to run in this "
                         "process, or leave it out to use all cores")


def _check_out(out: Path) -> None:
    """The output folder: not a file, its nearest existing folder writable."""
    _check_names(out, "out")
    try:
        if out.exists() and not out.is_dir():
            raise ValueError(f"`out={out}`: {out} exists and is not a folder: choose a folder name (it is created)")
        existing = next(d for d in (out, *out.parents) if d.exists())
        if not existing.is_dir():
            raise ValueError(f"`out={out}`: {existing} is a file, not a folder: choose another output folder")
    except OSError as exc:
        raise ValueError(f"`out={out}`: cannot look at it ({exc.strerror or exc}): choose another folder") from None
    if not _writable(existing):
        raise ValueError(f"`out={out}`: cannot create files in {existing}: choose a folder you can write to")


def _check_json_path(json_path: Path, out: Path) -> None:
    """The JSON file: not a folder, in an existing writable folder or in ``out`` (created)."""
    _check_names(json_path, "json_path")
    folder = json_path.parent
    try:
        will_exist = folder.resolve() == out.resolve()
        if json_path.is_dir():
            raise ValueError(f"`json_path={json_path}`: {json_path} is a folder: give a file name, e.g. "
                             f"{json_path / 'paper.json'}")
        if not will_exist and not folder.is_dir():
            raise ValueError(f"`json_path={json_path}`: the folder {folder} does not exist: create it first, or "
                             "leave the option out to write OUT/paper.json")
        if not will_exist and not _writable(folder):
            raise ValueError(f"`json_path={json_path}`: cannot create files in {folder}: choose a folder you can "
                             "write to")
    except OSError as exc:
        raise ValueError(f"`json_path={json_path}`: cannot look at it ({exc.strerror or exc}): choose another "
                         "path") from None


def _writable(folder: Path) -> bool:
    """Whether a file can be created in ``folder`` (tried: an empty probe file, removed at once)."""
    probe = folder / f".gtsam_handeye_probe_{secrets.token_hex(4)}"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    except OSError:
        return False
    os.unlink(probe)
    return True


def _check_names(path: Path, option: str) -> None:
    """Refuse a path with a file or folder name over 255 bytes (the limit of common file systems)."""
    for part in path.parts:
        if len(os.fsencode(part)) > 255:
            raise ValueError(f"`{option}=...`: the name {part[:20]}... is {len(os.fsencode(part))} bytes long, over "
                             "the file system's limit of 255: choose a shorter name")


def run_paper(  # noqa: PLR0913 - the nine options of `gtsam-handeye paper`, each a keyword with a default
    trials: int = 100,
    ratios: int = 21,
    out: Path = Path("paper_out"),
    json_path: Path | None = None,
    seed: int = 0,
    workers: int | None = None,
    opencv: bool = True,
    progress: Callable[[int, int], None] | None = montecarlo.progress_bar,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the whole reproduction and write figures, tables and JSON.

    Args:
        trials: Monte Carlo runs per noise model (the paper: 100), also used for Table I; at least 1.
        ratios: number of weighting ratios of the weighted methods' sweep (the paper: 21); 0 skips the
            sweeps (the methods at their default or automatic weighting only).
        out: output folder (created).
        json_path: JSON file (default ``out/paper.json``).
        seed: first simulation seed.
        workers: processes for the Monte Carlo (default: all cores).
        opencv: include OpenCV's methods when installed.
        progress: progress callback ``f(done, total)``; None for quiet.
        log: where status lines go.

    Returns:
        The JSON report: ``{"noise_model_1": {method: entry}, "noise_model_2": {...}, "table_1": [...],
        "weighting_rounds": {...}, "checks": {...}, "config": {...}, "seconds": ...}`` with entries
        ``{"tcp_T_cam": {"rot_std_deg", "tra_std_mm"}, "base_T_target": {...} or None, "ratio", ...}``.

    Raises:
        ValueError: an option refused by :func:`check_options` (before any work).
    """
    check_options(trials, ratios, out, json_path, workers)
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = all_method_names(opencv)
    sweep = montecarlo.ratio_sweep(ratios)
    log(f"Monte Carlo: {trials} trials x 2 noise models, methods {', '.join(names)}, {len(sweep)} ratios")
    rows = montecarlo.run_monte_carlo(trials, (1, 2), sweep, names, seed, workers, progress)
    summary = _summarize(rows)
    log(f"Table I: {trials} trials, calibrate on {TABLE1_SIZES} stations, verify on {TABLE1_VERIFICATION}")
    table = table_one(trials, seed, names, progress)
    log("Fig. 2: automatic weighting from several start ratios")
    curves = weighting_curves(seed)

    report: dict[str, Any] = {}
    for nm in (1, 2):
        sub = [s for s in summary if s["noise_model"] == nm]
        report[f"noise_model_{nm}"] = {name: _entry(sub, name) for name in names}
    report["table_1"] = table
    report["weighting_rounds"] = curves
    report["checks"] = checks(report)
    report["config"] = {"trials": trials, "ratios": [float(r) for r in sweep], "seed": seed,
                        "methods": names, "noise": {"sigma_rot_deg": float(np.rad2deg(simulation.PAPER_SIGMA_ROT_RAD)),
                                                    "sigma_tra_mm": simulation.PAPER_SIGMA_TRA_M * MM}}

    plots.weighting_rounds(curves, out / "fig2_weighting.png")
    for nm, (fig_p, fig_m) in {1: ("fig3", "fig5"), 2: ("fig4", "fig6")}.items():
        sub = [s for s in summary if s["noise_model"] == nm]
        plots.sweep_panels(sub, [("x_tra_mm", "tcp_T_cam position [mm]"),
                                 ("x_rot_deg", "tcp_T_cam orientation [deg]"),
                                 ("z_tra_mm", "base_T_target position [mm]"),
                                 ("z_rot_deg", "base_T_target orientation [deg]")],
                           f"Fig. {fig_p[-1]} analogue: std of the parameter errors, noise model #{nm}",
                           out / f"{fig_p}_parameters_nm{nm}.png")
        plots.sweep_panels(sub, [("theta_rms_deg", "stations (AX=ZB): std of theta [deg]"),
                                 ("o_tra_rms_mm", "stations (AX=ZB): std of O_tra [mm]"),
                                 ("theta_motion_rms_deg", "motions (AX=XB): std of theta [deg]"),
                                 ("o_tra_motion_rms_mm", "motions (AX=XB): std of O_tra [mm]")],
                           f"Fig. {fig_m[-1]} analogue: std of the error metrics, noise model #{nm}",
                           out / f"{fig_m}_metrics_nm{nm}.png")
    _write_csv(out / "table1.csv", table)
    _write_csv(out / "summary.csv", summary)
    _write_csv(out / "trials.csv", rows)
    report["seconds"] = time.perf_counter() - start
    Path(json_path or out / "paper.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def format_report(report: dict[str, Any]) -> str:
    """The headline numbers as text: the per-method table of both noise models, Table I and the checks.

    Args:
        report: the report of :func:`run_paper`.

    Returns:
        Lines of text (no final newline).
    """
    lines = []
    for nm in ("noise_model_1", "noise_model_2"):
        lines.append(f"{nm.replace('_', ' ')}: std of the tcp_T_cam / base_T_target errors (default weighting)")
        lines.append(f"  {'method':<14} {'X rot deg':>9} {'X tra mm':>9} {'Z rot deg':>9} {'Z tra mm':>9}  ratio")
        for name, e in report[nm].items():
            z = e["base_T_target"]
            ratio = "-" if e["ratio"] is None else f"{e['ratio'] * MM:.3g} mm/rad"
            z_rot, z_tra = (z["rot_std_deg"], z["tra_std_mm"]) if z else (float("nan"), float("nan"))
            lines.append(f"  {name:<14} {e['tcp_T_cam']['rot_std_deg']:9.4f} {e['tcp_T_cam']['tra_std_mm']:9.4f} "
                         f"{z_rot:9.4f} {z_tra:9.4f}  {ratio}")
    lines.append("Table I: std of theta [deg] / O_tra [mm] on 27 verification stations")
    for n in TABLE1_SIZES:
        cells = [f"{r['method']} {r['sigma_theta_deg']:.4f}/{r['sigma_t_mm']:.3f}" for r in report["table_1"]
                 if r["stations"] == n]
        lines.append(f"  {n:2d} stations: " + ", ".join(cells))
    lines.append("checks:")
    lines += [f"  [{'ok' if v else ('--' if v is None else 'FAIL')}] {k}" for k, v in report["checks"].items()]
    lines.append(f"took {report['seconds']:.1f} s")
    return "\n".join(lines)
