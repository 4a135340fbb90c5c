"""Figures of the paper's comparison, drawn from plain result data (matplotlib, written as PNG).

Each function takes the data of :mod:`gtsam_handeye.paper.reproduction` /
:func:`gtsam_handeye.paper.montecarlo.summarize` and a path, and writes one PNG; nothing here computes
results. matplotlib (with the non-interactive Agg backend) is imported only when a figure is drawn, so
importing this module does not need it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from gtsam_handeye.conventions import MM

#: Matplotlib marker / colour per method, stable across figures.
_STYLE = {
    "SE": ("C0", "o"), "FN": ("C1", "s"), "LI": ("C2", "^"),
    "se": ("C3", "o"), "nl": ("C4", "s"), "dq": ("C5", "v"), "li": ("C6", "^"),
    "cv_TSAI": ("C7", "x"), "cv_PARK": ("C8", "x"), "cv_HORAUD": ("C9", "x"), "cv_ANDREFF": ("0.6", "x"),
    "cv_DANIILIDIS": ("0.3", "x"), "cv_SHAH": ("k", "x"), "cv_LI": ("0.45", "x"),
}


def _style(name: str) -> tuple[str, str]:
    """(colour, marker) of a method."""
    return _STYLE.get(name, ("0.5", "x"))


def _pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the Agg backend (files only, no display), imported on first use."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def weighting_rounds(curves: dict[str, dict[str, list[float]]], path: Path) -> None:
    """Fig. 2: the weighting ratio sigma_tra/sigma_rot over the automatic re-weighting rounds.

    Args:
        curves: ``{panel title: {"start ratio": [ratio per round, ...], ...}}`` (ratios in m/rad).
        path: PNG file to write.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(curves), figsize=(5.5 * len(curves), 4), squeeze=False)
    for ax, (title, per_start) in zip(axes[0], curves.items()):
        for start, ratios in per_start.items():
            ax.semilogy(range(len(ratios)), [r * MM for r in ratios], "o-", ms=4,
                        label=f"start {float(start) * MM:.3g}")
        ax.set_xlabel("re-weighting round")
        ax.set_ylabel("ratio sigma_tra / sigma_rot [mm/rad]")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Fig. 2 analogue: weighting ratio adaption")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def sweep_panels(
    summary: Sequence[dict[str, Any]],
    panels: Sequence[tuple[str, str]],
    title: str,
    path: Path,
) -> None:
    """Figs. 3-6: error statistics against the weighting ratio, optimal ratio marked with '*'.

    Weighted methods are drawn as curves over the sweep (their default / automatic weighting as a dashed
    line of the same colour); unweighted ones as dotted horizontal lines.

    Args:
        summary: rows of :func:`gtsam_handeye.paper.montecarlo.summarize` for one noise model.
        panels: ``(summary key, axis label)`` per panel, e.g. ``("x_tra_mm", "tcp_T_cam position [mm]")``.
        title: figure title.
        path: PNG file to write.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.8), squeeze=False)
    names = list(dict.fromkeys(s["method"] for s in summary))
    for ax, (key, label) in zip(axes[0], panels):
        for name in names:
            rows = [s for s in summary if s["method"] == name and s[key] is not None]
            if not rows:
                continue
            colour, marker = _style(name)
            sweep = sorted((s["ratio"], s[key]) for s in rows if s["ratio"] is not None)
            default = [s[key] for s in rows if s["ratio"] is None]
            if sweep:
                x, y = zip(*sweep)
                ax.loglog([v * MM for v in x], y, "-", color=colour, marker=marker, ms=3, label=name)
                k = min(range(len(y)), key=y.__getitem__)
                ax.plot(x[k] * MM, y[k], "*", color=colour, ms=13, mec="k")
                if default:
                    ax.axhline(default[0], color=colour, ls="--", lw=1)
            elif default:
                opencv = name.startswith("cv_")
                ax.axhline(default[0], color=colour, ls=":" if not opencv else (0, (1, 3)), lw=1.5 if not opencv else 1,
                           alpha=1.0 if not opencv else 0.7, label=name)
        ax.set_xscale("log")
        ax.set_xlabel("weighting ratio [mm/rad]")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 7), fontsize=8)
    fig.suptitle(title + "\ndashed: default / automatic weighting; dotted: unweighted methods; "
                 "*: best ratio of the sweep",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
