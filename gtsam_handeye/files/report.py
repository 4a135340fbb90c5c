"""A one-page PNG report of a calibration: residuals, weighting rounds, 3D frames and the result.

Layout of the figure (14 x 9 in, 100 dpi, i.e. 1400 x 900 px)::

    +-------------------------------+---------------------------+
    | (a) theta per station [deg]   |                           |
    +-------------------------------+  (d) 3D view of frames    |
    | (b) O_tra per station [mm]    |      (base, tcp, camera,  |
    +-------------------------------+       target) [m]         |
    | (c) weighting rounds          +---------------------------+
    |                               |  (e) result text          |
    +-------------------------------+---------------------------+

Frames: see docs/frames.md (``hand_eye`` is ``tcp_T_mounted``, ``robot_world`` is ``base_T_fixed``).
The figure is drawn with matplotlib's object API on its own :class:`~matplotlib.figure.Figure` (no pyplot
state is touched).

Cost is O(N) in the stations, the drawing bounded for large N: up to :data:`MAX_BARS` residual rows are
bars, more are one outline of at most :data:`MAX_COLUMNS` columns; at most :data:`MAX_OUTLIER_LABELS`
outliers are labelled (the largest); the 3D view draws the frames of at most :data:`MAX_FRAME_STATIONS`
evenly spread stations.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import gtsam
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d import Axes3D
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from gtsam_handeye.conventions import DEG, MM, OUTLIER_SIGMAS
from gtsam_handeye.factors.factories import fixed_T_mounted
from gtsam_handeye.geometry.poses import matrix_to_quat_xyzw, se3_inv, to_matrix
from gtsam_handeye.results import CalibrationResult
from gtsam_handeye.validation import as_pose_stack, check_station_pair

FIGSIZE = (14.0, 9.0)
DPI = 100
#: Residual panels: at most this many rows are drawn as bars (one patch each); more as one outline.
MAX_BARS = 500
#: Residual panels: the outline of more than :data:`MAX_BARS` rows has at most this many columns.
MAX_COLUMNS = 2000
#: Residual panels: at most this many outliers get their label (the largest).
MAX_OUTLIER_LABELS = 40
#: 3D view: the frames and lines of at most this many stations, evenly spread, are drawn.
MAX_FRAME_STATIONS = 200

_AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")  # x, y, z
_BAR_COLOUR = "tab:blue"
_OUTLIER_COLOUR = "red"
_MAX_TICK_LABELS = 40
_LABEL_CHARS = 120  # characters of horizontal tick labels (and gaps) that fit a residual panel's width


def write_report(
    path: Path,
    result: CalibrationResult,
    base_T_tcp: np.ndarray,
    cam_T_target: np.ndarray,
    outliers: np.ndarray | None = None,
    title: str = "",
) -> None:
    """Write a one-page PNG report of ``result`` to ``path``.

    Args:
        path: PNG file to write (written directly; for an atomic write draw through
            :func:`gtsam_handeye.files.atomic.atomic_write_with`).
        result: the calibration, from :func:`gtsam_handeye.calibrate`.
        base_T_tcp: (N, 4, 4) robot readings the calibration used [m].
        cam_T_target: (N, 4, 4) camera poses of the target the calibration used [m].
        outliers: optional bool mask, one per row of ``result.residuals`` (station for AX=ZB,
            motion for AX=XB); default: rows whose theta or O_tra exceeds 3 estimated sigmas.
        title: figure title; default names the formulation and set-up.

    Raises:
        ValueError: ``outliers`` does not have one entry per residual row, or the poses are malformed.
    """
    B = as_pose_stack(base_T_tcp, "base_T_tcp")
    C = as_pose_stack(cam_T_target, "cam_T_target")
    check_station_pair(B, C)
    mask = _outlier_mask(result, outliers)

    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    grid = fig.add_gridspec(3, 2, width_ratios=(1.2, 1.0), left=0.06, right=0.985, bottom=0.06, top=0.92,
                            hspace=0.48, wspace=0.12)
    ax_theta = fig.add_subplot(grid[0, 0])
    ax_tra = fig.add_subplot(grid[1, 0], sharex=ax_theta)
    ax_rounds = fig.add_subplot(grid[2, 0])
    ax_frames = fig.add_subplot(grid[0:2, 1], projection="3d")
    ax_text = fig.add_subplot(grid[2, 1])

    labels = _residual_labels(result)
    unit = "motion" if result.formulation == "AX=XB" else "station"
    _residual_panel(ax_theta, result.residuals[:, 0] * DEG, result.sigma_rot * DEG, labels, mask,
                    "theta [deg]", f"(a) rotation residual theta per {unit}")
    _residual_panel(ax_tra, result.residuals[:, 1] * MM, result.sigma_tra * MM, labels, mask,
                    "O_tra [mm]", f"(b) translation residual O_tra per {unit}")
    ax_tra.set_xlabel(unit + (" (i-j)" if unit == "motion" else " index"))
    _weighting_panel(ax_rounds, result)
    _frames_panel(ax_frames, result, B, C)
    _text_panel(ax_text, result, n_stations=len(B), n_outliers=int(mask.sum()))

    fig.suptitle(title or f"Hand-eye calibration report: {result.formulation}, {result.setup}",
                 fontsize=15, fontweight="bold")
    fig.savefig(path, format="png", dpi=DPI)


def _outlier_mask(result: CalibrationResult, outliers: np.ndarray | None) -> np.ndarray:
    """The bool outlier mask per residual row: the caller's, or the 3-sigma rule."""
    n = len(result.residuals)
    if outliers is None:
        return result.outliers
    mask = np.asarray(outliers, dtype=bool).reshape(-1)
    if mask.shape != (n,):
        raise ValueError(f"outliers must have one entry per residual row ({n}), got shape {np.shape(outliers)}")
    return mask


def _residual_labels(result: CalibrationResult) -> list[str]:
    """Tick label per residual row: the station index (AX=ZB) or the motion's station pair "i-j" (AX=XB)."""
    if result.motion_pairs:
        return [f"{i}-{j}" for i, j in result.motion_pairs]
    return [str(i) for i in range(len(result.residuals))]


def _residual_panel(
    ax: Axes,
    values: np.ndarray,
    sigma: float,
    labels: Sequence[str],
    outliers: np.ndarray,
    ylabel: str,
    title: str,
) -> None:
    """Bars of one residual (display units) with the sigma and 3-sigma lines; outliers red and labelled.

    Up to :data:`MAX_BARS` rows are bars (a bar is one patch, slow by the thousand). More rows are one
    filled outline: the rows binned into at most :data:`MAX_COLUMNS` columns, each as high as its largest
    value (what the bars of a pixel column show), and the outliers as red lines on top. The largest
    :data:`MAX_OUTLIER_LABELS` outliers get their label.
    """
    x = np.arange(len(values))
    if len(values) <= MAX_BARS:
        ax.bar(x, values, color=np.where(outliers, _OUTLIER_COLOUR, _BAR_COLOUR), width=0.75)
    else:
        per = -(-len(values) // MAX_COLUMNS)  # rows per column
        tops = np.concatenate([values, np.zeros(-len(values) % per)]).reshape(-1, per).max(axis=1)
        ax.stairs(tops, np.arange(len(tops) + 1) * per - 0.5, fill=True, color=_BAR_COLOUR)
        xs = np.repeat(x[outliers], 3).astype(float)
        ys = np.zeros_like(xs)
        ys[1::3] = values[outliers]
        xs[2::3] = ys[2::3] = np.nan
        ax.plot(xs, ys, color=_OUTLIER_COLOUR, lw=0.8)
    limit = OUTLIER_SIGMAS * sigma
    ax.axhline(sigma, color="k", ls="--", lw=1.2, label=f"sigma = {sigma:.3g}")
    ax.axhline(limit, color=_OUTLIER_COLOUR, ls=":", lw=1.5, label=f"{OUTLIER_SIGMAS:g} sigma = {limit:.3g}")
    top = max(float(np.max(values, initial=0.0)), limit) * 1.18
    marked = np.flatnonzero(outliers)
    if len(marked) > MAX_OUTLIER_LABELS:
        marked = np.sort(marked[np.argsort(-values[marked], kind="stable")[:MAX_OUTLIER_LABELS]])
    for k in marked:
        ax.annotate(labels[int(k)], (x[k], values[k]), xytext=(0, 2), textcoords="offset points", ha="center",
                    va="bottom", color=_OUTLIER_COLOUR, fontsize=9, fontweight="bold")
    ax.set_ylim(0.0, top)
    ax.set_xlim(-0.6, len(values) - 0.4)
    vertical = bool(labels) and "-" in labels[0]
    step = _tick_step(len(values), 0 if vertical else max((len(label) for label in labels), default=0))
    ax.set_xticks(x[::step])
    ax.set_xticklabels(labels[::step], fontsize=8, rotation=90 if vertical else 0)
    ax.set_ylabel(ylabel, fontsize=10)
    ax.set_title(title, fontsize=11, loc="left")
    ax.grid(True, axis="y", alpha=0.3)
    handles, names = ax.get_legend_handles_labels()
    if outliers.any():
        handles.append(Line2D([], [], color=_OUTLIER_COLOUR, lw=6))
        names.append(f"outlier ({int(outliers.sum())})")
    ax.legend(handles, names, fontsize=8, loc="upper right", ncol=3, framealpha=0.9)


def _tick_step(n: int, width: int) -> int:
    """Label every ``step``-th of ``n`` rows: at most :data:`_MAX_TICK_LABELS`, fewer for labels of ``width``.

    Horizontal labels of 3 or more characters (``width``; 0 for vertical ones) share the axis width: at
    most ``_LABEL_CHARS // (width + 1)`` of them, every 1, 2 or 5 times a power of ten rows.
    """
    if width < 3:
        return max(1, int(np.ceil(n / _MAX_TICK_LABELS)))
    least = max(1, int(np.ceil(n / min(_MAX_TICK_LABELS, _LABEL_CHARS // (width + 1)))))
    power = 10 ** (len(str(least)) - 1)
    return next(m * power for m in (1, 2, 5, 10) if m * power >= least)


def _weighting_panel(ax: Axes, result: CalibrationResult) -> None:
    """The weighting ratio per round [mm/deg] and, on a twin axis, the sigmas of each solve.

    The ratio is drawn in the upper part of the panel and the sigmas in the lower part, so the legend
    fits in the band between them whatever the values.
    """
    rounds = result.weighting_history
    idx = [r.index for r in rounds]
    ratio = np.array([r.ratio * MM / DEG for r in rounds])
    ax.plot(idx, ratio, "o-", color="k", lw=2, ms=6, label="ratio sigma_tra / sigma_rot [mm/deg]")
    ax.set_ylim(*_band(ratio, 0.58, 0.95))
    ax.ticklabel_format(axis="y", useOffset=False)
    ax.set_ylabel("ratio [mm/deg]", fontsize=10)
    ax.set_xlabel("weighting round (solve)")
    ax.set_xlim(-0.3, max(idx) + 0.3)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(True, alpha=0.3)
    twin = ax.twinx()
    sig_rot = np.array([r.sigma_rot * DEG for r in rounds])
    sig_tra = np.array([r.sigma_tra * MM for r in rounds])
    twin.plot(idx, sig_rot, "s--", color="tab:purple", ms=5, label="sigma_rot [deg]")
    twin.plot(idx, sig_tra, "^--", color="tab:orange", ms=5, label="sigma_tra [mm]")
    twin.set_ylim(0.0, 2.6 * max(sig_rot.max(), sig_tra.max()))
    twin.set_ylabel("sigma_rot [deg], sigma_tra [mm]", fontsize=10)
    state = "converged" if result.converged else "NOT converged"
    ax.set_title(f"(c) automatic weighting: {len(rounds)} solves, {state}", fontsize=11, loc="left")
    handles = ax.get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
    ax.legend(handles, [str(h.get_label()) for h in handles], fontsize=8, loc="center", ncol=3, framealpha=0.9)


def _band(values: np.ndarray, low: float, high: float) -> tuple[float, float]:
    """Axis limits that put ``values`` between the fractions ``low`` and ``high`` of the axis height."""
    vmin, vmax = float(values.min()), float(values.max())
    span = max(vmax - vmin, 0.02 * max(abs(vmax), 1e-12))
    scale = span / (high - low)
    return vmin - low * scale, vmin + (1.0 - low) * scale


def _frames_panel(ax: Axes3D, result: CalibrationResult, base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> None:
    """3D view: base at the origin, tcp and the mounted frame per station, the fixed frame large.

    The dotted line of each station runs from its mounted frame to the fixed frame as that station's
    camera measurement places it (``base_T_tcp[i] @ tcp_T_mounted @ inv(fixed_T_mounted[i])``). With more
    than :data:`MAX_FRAME_STATIONS` stations, those of evenly spread stations are drawn (the title says
    how many); the axis limits hold every station.
    """
    n = len(base_T_tcp)
    points_all = np.concatenate([base_T_tcp[:, :3, 3], (base_T_tcp @ to_matrix(result.hand_eye))[:, :3, 3]])
    shown = np.unique(np.linspace(0, n - 1, min(n, MAX_FRAME_STATIONS)).round().astype(int))
    base_T_tcp, cam_T_target = base_T_tcp[shown], cam_T_target[shown]
    tcp_T_mounted, base_T_fixed = to_matrix(result.hand_eye), to_matrix(result.robot_world)
    base_T_mounted = base_T_tcp @ tcp_T_mounted  # per station
    base_T_fixed_seen = base_T_mounted @ se3_inv(fixed_T_mounted(cam_T_target, result.setup))  # per station
    hand_name, fixed_name = ("camera", "target") if result.setup == "eye_in_hand" else ("target", "camera")
    points = np.concatenate([np.zeros((1, 3)), points_all, base_T_fixed[None, :3, 3]])
    size = float(np.ptp(points, axis=0).max()) or 1.0
    small, large = 0.06 * size, 0.15 * size

    _draw_triads(ax, np.eye(4)[None], large, lw=3.0)
    _draw_triads(ax, base_T_fixed[None], large, lw=3.0)
    _draw_triads(ax, base_T_tcp, small, lw=1.2)
    _draw_triads(ax, base_T_mounted, small, lw=1.2)
    _draw_segments(ax, base_T_tcp[:, :3, 3], base_T_mounted[:, :3, 3], color="0.45", lw=0.8, ls="-")
    _draw_segments(ax, base_T_mounted[:, :3, 3], base_T_fixed_seen[:, :3, 3], color="0.6", lw=0.6, ls=":")
    ax.scatter(*base_T_tcp[:, :3, 3].T, color="k", s=10, depthshade=False)
    ax.scatter(*base_T_mounted[:, :3, 3].T, color="tab:purple", marker="s", s=14, depthshade=False)
    for name, T in (("base", np.eye(4)), (fixed_name, base_T_fixed)):
        ax.text(*(T[:3, 3] + [0.0, 0.0, 1.2 * large]), name, fontsize=10, fontweight="bold", ha="center",
                zorder=1000,
                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none", "alpha": 0.8})

    _set_equal_aspect(ax, points, pad=large)
    ax.set_xlabel("x [m]", fontsize=9)
    ax.set_ylabel("y [m]", fontsize=9)
    ax.set_zlabel("z [m]", fontsize=9)
    ax.tick_params(labelsize=8)
    subset = f" ({len(shown)} of {n} stations)" if len(shown) < n else ""
    ax.set_title(f"(d) frames in the robot base [m]: {result.setup}{subset}", fontsize=11, loc="left")
    legend = [
        Line2D([], [], color="k", marker="o", ls="", ms=4, label="tcp per station"),
        Line2D([], [], color="tab:purple", marker="s", ls="", ms=4, label=f"{hand_name} per station"),
        Line2D([], [], color="0.45", lw=0.8, label=f"tcp - {hand_name} (hand-eye)"),
        Line2D([], [], color="0.6", lw=0.8, ls=":", label=f"{hand_name} - {fixed_name}"),
    ] + [Line2D([], [], color=c, lw=2, label=f"{a} axis of a frame") for c, a in zip(_AXIS_COLOURS, "xyz")]
    ax.legend(handles=legend, fontsize=8, loc="upper left", bbox_to_anchor=(-0.08, 1.0), ncol=1, framealpha=0.9)


def _draw_triads(ax: Axes3D, poses: np.ndarray, length: float, lw: float) -> None:
    """Axes triads (x, y, z = red, green, blue) of ``length`` at each pose (n, 4, 4)."""
    origins = poses[:, :3, 3]
    for k, colour in enumerate(_AXIS_COLOURS):
        _draw_segments(ax, origins, origins + length * poses[:, :3, k], color=colour, lw=lw, ls="-")


def _draw_segments(ax: Axes3D, starts: np.ndarray, ends: np.ndarray, color: str, lw: float, ls: str) -> None:
    """Straight 3D segments from ``starts`` (n, 3) to ``ends`` (n, 3)."""
    ax.add_collection3d(Line3DCollection(np.stack([starts, ends], axis=1), colors=color, linewidths=lw,
                                         linestyles=ls))


def _set_equal_aspect(ax: Axes3D, points: np.ndarray, pad: float) -> None:
    """Cube limits around ``points`` (n, 3) plus ``pad`` and a cubic box: metres look alike on every axis."""
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    half = 0.5 * float(np.ptp(points, axis=0).max()) + pad
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=1.15)


def _text_panel(ax: Axes, result: CalibrationResult, n_stations: int, n_outliers: int) -> None:
    """The numbers of the result (mm, deg) in a monospaced box."""
    ax.axis("off")
    ax.set_title("(e) result", fontsize=11, loc="left")
    ax.text(0.0, 1.0, _result_text(result, n_stations, n_outliers), transform=ax.transAxes, va="top", ha="left",
            family="monospace", fontsize=9.2, linespacing=1.25,
            bbox={"boxstyle": "round,pad=0.5", "facecolor": "whitesmoke", "edgecolor": "0.6"})


def _result_text(result: CalibrationResult, n_stations: int, n_outliers: int) -> str:
    """The lines of the result box."""
    names = result.frame_names
    unit = "motion" if result.formulation == "AX=XB" else "station"
    lines = [
        f"{result.formulation}, {result.setup}, started from {result.initializer}",
        f"{n_stations} stations, {len(result.residuals)} {unit} residuals, {n_outliers} outlier(s)",
        f"sigma_rot {result.sigma_rot * DEG:.4f} deg   sigma_tra {result.sigma_tra * MM:.4f} mm",
        "",
        f"{'':12}{_row(('x/roll', 'y/pitch', 'z/yaw'), 's')}     1-sigma x, y, z",
    ]
    lines += _pose_lines(f"hand-eye {names[0]}", result.hand_eye, result.hand_eye_std)
    lines += _pose_lines(f"robot-world {names[1]}", result.robot_world, result.robot_world_std)
    lines.append("(rotation 1-sigma: about the frame's x, y, z axes)")
    for warning in result.warnings:
        lines += textwrap.wrap(f"warning: {warning}", width=66)
    return "\n".join(lines)


def _pose_lines(name: str, pose: gtsam.Pose3, std: np.ndarray) -> list[str]:
    """Translation [mm], roll-pitch-yaw [deg] and quaternion xyzw of ``pose``, with the 1-sigma ``std``.

    Args:
        name: heading line.
        pose: the estimate.
        std: (6,) 1-sigma in the Pose3 tangent: rotation about x, y, z [rad], then translation [m].
    """
    T = to_matrix(pose)
    rpy = np.asarray(pose.rotation().rpy()) * DEG
    return [
        name,
        f"  t [mm]    {_row(T[:3, 3] * MM, '.2f')}   ± {_row(std[3:] * MM, '.3f', 6)}",
        f"  rpy [deg] {_row(rpy, '.3f')}   ± {_row(std[:3] * DEG, '.4f', 6)}",
        f"  q xyzw    {_row(matrix_to_quat_xyzw(T[:3, :3]), '.5f')}",
    ]


def _row(values: Sequence[float] | Sequence[str] | np.ndarray, fmt: str, width: int = 8) -> str:
    """Numbers formatted with ``fmt``, right-aligned in ``width`` columns, one space apart."""
    return " ".join(f"{v:{width}{fmt}}" for v in values)
