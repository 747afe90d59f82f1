"""What the figure tests read from a saved figure: its PNG's and PDF's sizes, its colours,
and what it showed (`Drawn`: legends, top views, texts and their sizes)."""

from __future__ import annotations

import dataclasses
import re
import struct
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.text import Text

from baselines.figures import style, tracks

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def expected_size(kind: str) -> tuple[int, int]:
    """(width, height) px of figure `kind`: its size in inches times the DPI."""
    width_in, height_in = style.FIGURE_SIZES_IN[kind]
    return round(width_in * style.DPI), round(height_in * style.DPI)


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) px from a PNG's IHDR chunk, after checking its signature."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def pdf_size_in(path: Path) -> tuple[float, float]:
    """(width, height) in of a one-page PDF's media box, after checking that it is a
    whole PDF with no Type 3 (bitmap) fonts."""
    data = path.read_bytes()
    assert data.startswith(b"%PDF-") and data.rstrip().endswith(b"%%EOF")
    assert b"/Type3" not in data
    (box,) = re.findall(rb"/MediaBox \[ *0 0 ([\d.]+) ([\d.]+) *\]", data)
    return float(box[0]) / 72, float(box[1]) / 72


def colour_count(path: Path) -> int:
    """Number of distinct RGB colours in a PNG."""
    rgb = (matplotlib.image.imread(path)[..., :3] * 255).round().astype(np.uint32)
    return len(np.unique(rgb[..., 0] << 16 | rgb[..., 1] << 8 | rgb[..., 2]))


def is_top_view(ax) -> bool:
    return ax.get_xlabel() == "x (m)"


@dataclasses.dataclass
class Drawn:
    """What one saved figure showed, read before it is released: per legend its labels and
    the labels it should have (every labelled artist and the key of every track mark of
    the axes it describes: its twins, or the whole figure for a figure legend); per top
    view (by title) its x and y limits and whether it has a locator; the unlabelled lines
    of top views; every visible text and its size (pt)."""

    legends: list[tuple[list[str], set[str]]]
    views: dict[str, tuple[tuple[float, float], tuple[float, float], bool]]
    unlabelled_track_lines: int
    texts: dict[str, float]

    @property
    def font_sizes_pt(self) -> list[float]:
        return list(self.texts.values())

    @classmethod
    def of(cls, figure: Figure) -> Drawn:
        def expected(axes_group) -> set[str]:
            names = {label for ax in axes_group for label in ax.get_legend_handles_labels()[1]}
            gids = {a.get_gid() for ax in axes_group for a in ax.get_children()}
            return names | {label for gid, (label, _) in tracks.TRACK_MARKS.items() if gid in gids}

        legends = []
        for ax in figure.axes:
            if ax.get_legend() is not None:
                twins = [
                    a for a in figure.axes if a.get_position().bounds == ax.get_position().bounds
                ]
                legends.append(([t.get_text() for t in ax.get_legend().texts], expected(twins)))
        for legend in figure.legends:
            legends.append(([t.get_text() for t in legend.texts], expected(figure.axes)))
        views = {
            ax.get_title(): (
                ax.get_xlim(),
                ax.get_ylim(),
                any(not child.axison for child in ax.child_axes),  # a colorbar has axes on
            )
            for ax in figure.axes
            if is_top_view(ax)
        }
        unlabelled = sum(
            1
            for ax in figure.axes
            if is_top_view(ax)
            for line in ax.get_lines()
            if line.get_label().startswith("_") and line.get_gid() not in tracks.TRACK_MARKS
        )
        texts = {
            text.get_text(): text.get_fontsize()
            for text in figure.findobj(Text)
            if text.get_visible() and text.get_text().strip()
        }
        return cls(legends, views, unlabelled, texts)


def record_drawn(monkeypatch: pytest.MonkeyPatch) -> list[Drawn]:
    """What each figure saved from now on showed (`Drawn`), in order."""
    seen: list[Drawn] = []
    save = style.save_figure

    def keep(figure: Figure, stem):
        seen.append(Drawn.of(figure))
        return save(figure, stem)

    monkeypatch.setattr(style, "save_figure", keep)
    return seen
