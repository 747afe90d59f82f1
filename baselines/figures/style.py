"""The figures' look: print sizes of a two-column paper, fonts at printed size, colours,
legends and time axes, and the one way a figure is made (`new_figure`) and written
(`save_figure`).

Every plot function of the wing draws one figure and writes it as ``STEM.png`` (at DPI)
and ``STEM.pdf`` (vector, TrueType fonts embedded), each written whole or not at all, and
returns both paths, PNG first (a ``.png`` or ``.pdf`` suffix given with the stem is
dropped). A figure is ``FIGURE_SIZES_IN[name]`` inches wide and high, its width a paper's
single column (3.5 in) or both columns (7 in), so the 7-8 pt fonts of PAPER_STYLE are
their printed size. Figures are built on `matplotlib.figure.Figure` directly, not pyplot:
no display is needed, none stays open. A legend lists exactly what is drawn (`legend`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ff_gym.files import written_whole

SINGLE_COLUMN_IN, DOUBLE_COLUMN_IN = 3.5, 7.0  # a two-column paper's widths
DPI = 300
FORMATS = ("png", "pdf")
FIGURE_SIZES_IN: dict[str, tuple[float, float]] = {  # (width, height) at print size
    "ground_track": (SINGLE_COLUMN_IN, 3.6),
    "coordinates": (SINGLE_COLUMN_IN, 3.6),
    "velocities": (SINGLE_COLUMN_IN, 3.6),
    "actuation": (DOUBLE_COLUMN_IN, 3.6),
    "montecarlo": (DOUBLE_COLUMN_IN, 3.8),
    "stabilize": (DOUBLE_COLUMN_IN, 6.4),
    "compare": (DOUBLE_COLUMN_IN, 4.2),
    "compare_hold": (DOUBLE_COLUMN_IN, 6.0),  # `plot_compare` with a hold window's row
    "replay_track": (SINGLE_COLUMN_IN, 3.5),
    "replay_series": (DOUBLE_COLUMN_IN, 5.5),
    "floor_fit": (DOUBLE_COLUMN_IN, 4.4),
    "docking": (DOUBLE_COLUMN_IN, 3.6),
    "navigation_outage": (SINGLE_COLUMN_IN, 3.4),
    "allan_deviation": (SINGLE_COLUMN_IN, 4.6),
}
PAPER_STYLE: dict[str, Any] = {  # fonts in pt at print size
    "font.size": 8,
    "axes.labelsize": 8,
    "axes.titlesize": 8,
    "figure.titlesize": 9,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7,
    "legend.framealpha": 0.85,
    "lines.linewidth": 1.0,
    "lines.markersize": 4.0,
    "axes.linewidth": 0.6,
    "grid.linewidth": 0.4,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "pdf.fonttype": 42,  # TrueType in the PDF, as publishers ask (no Type 3)
    "mathtext.fontset": "dejavusans",
}


def new_figure(name: str) -> Figure:
    """A figure of FIGURE_SIZES_IN[name], laid out to fit its labels at print size."""
    return Figure(figsize=FIGURE_SIZES_IN[name], layout="constrained")


def save_figure(figure: Figure, stem: str | Path) -> list[Path]:
    """Write `figure` as ``stem.png`` (at DPI) and ``stem.pdf``, each whole or not at all,
    release its artists and return the paths (PNG first)."""
    stem = Path(stem)
    if stem.suffix in (".png", ".pdf"):
        stem = stem.with_suffix("")
    paths = []
    for form in FORMATS:
        path = stem.with_name(f"{stem.name}.{form}")
        with written_whole(path) as partial:
            figure.savefig(partial, format=form, dpi=DPI)
        paths.append(path)
        figure.set_layout_engine("none")  # laid out once: the next format keeps it
    figure.clear()
    return paths


def distinct_colors(count: int) -> list:
    """`count` distinct colours: tab10 up to ten, a continuous map beyond."""
    if count <= 10:
        return [colormaps["tab10"](i) for i in range(count)]
    return [colormaps["turbo"](v) for v in np.linspace(0.05, 0.95, count)]


def legend(
    ax: Axes,
    *others: Axes,
    on: Axes | Figure | None = None,
    marks: Mapping[str, tuple[str, dict]] | None = None,
    **placement: Any,
) -> None:
    """A legend on `on` (default `ax`) of what `ax` and `others` (its twins) draw: every
    labelled artist, then for each gid of `marks` (gid -> label, `Line2D` properties of its
    key) that an artist of theirs carries, its key; no legend when there is neither."""
    handles, labels = [], []
    for axes in (ax, *others):
        found = axes.get_legend_handles_labels()
        handles += found[0]
        labels += found[1]
    drawn = {artist.get_gid() for axes in (ax, *others) for artist in axes.get_children()}
    for gid, (label, key) in (marks or {}).items():
        if gid in drawn:
            handles.append(Line2D([], [], **key))
            labels.append(label)
    if handles:
        (on or ax).legend(handles, labels, **placement)


def time_axis(ax: Axes, start_s: float, end_s: float) -> None:
    """Time limits (when the span is not empty) and a grid."""
    if end_s > start_s:
        ax.set_xlim(start_s, end_s)
    ax.grid(True, alpha=0.3)
