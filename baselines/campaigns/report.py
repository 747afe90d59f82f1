"""A campaign's report, from its tables alone (``episodes.csv``, ``failures.csv``).

`write_report(out)` writes to ``out``:

- ``cells.csv``: one row per cell (`baselines.campaigns.table.CELL_KEYS`) with its episodes,
  success rate, median time to success (s), mean final position error (m), median valve
  open time (s), median propellant ratio (followed / planned valve time), longest wheel
  saturation (s), planning failures, and the failures still without a result with the
  last one's error;
- ``report.md``: that table in markdown, then the figures;
- ``success_rate``, ``valve_open_time``, ``time_to_success`` (PNG and PDF,
  `baselines.figures.style.save_figure`): per floor (per task and floor when the campaign
  has several tasks), each policy at each randomization level (episodes pooled over the
  cell's seeds).

Every file is written whole (`ff_gym.files`). Means and medians are over the episodes that
have the metric (a failed episode has no time to success), `statistic`'s NaN where none
has it (an empty field in ``cells.csv``, an empty cell in ``report.md``); the success rate
counts every finished episode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import rc_context
from matplotlib.figure import Figure

from baselines.campaigns.table import CELL_KEYS, FAILURES, TABLE, csv_line, read_table, row_key
from baselines.evaluation.results import markdown_table, statistic
from baselines.figures.style import PAPER_STYLE, distinct_colors, save_figure
from ff_gym.files import write_text_whole

CELL_COLUMNS = (
    *CELL_KEYS,
    "episodes",
    "success_rate",
    "time_to_success_s_median",
    "final_position_error_m_mean",
    "valve_open_time_s_median",
    "propellant_ratio_median",
    "wheel_saturated_s_max",
    "planning_failures",
    "failures",
    "last_error",
)
MARKDOWN_COLUMNS = (  # report.md's table: its header, the CELL_COLUMNS entry, the format
    ("policy", "policy", ""),
    ("task", "task", ""),
    ("level", "level", ""),
    ("floor", "floor", ""),
    ("seed", "base_seed", ""),
    ("episodes", "episodes", ""),
    ("success", "success_rate", ".0%"),
    ("t success (s)", "time_to_success_s_median", ".1f"),
    ("final error (m)", "final_position_error_m_mean", ".4f"),
    ("valve time (s)", "valve_open_time_s_median", ".1f"),
    ("propellant ratio", "propellant_ratio_median", ".2f"),
    ("failures", "failures", ""),
)
FIGURES = (  # file stem: (the column shown, its axis label, bars of a rate or boxes)
    ("success_rate", "success", "success rate", "rate"),
    ("valve_open_time", "valve_open_time_s", "valve open time (s)", "box"),
    ("time_to_success", "time_to_success_s", "time to success (s)", "box"),
)


PANEL_IN = (4.5, 3.6)  # (width, height) of a figure's panel, one per floor (not a paper size)


def _numbers(rows: Sequence[dict[str, str]], column: str) -> list[float]:
    """The finite numbers of `column` (empty fields and NaN left out)."""
    values = [float(row[column]) for row in rows if row[column] not in ("", "nan")]
    return [value for value in values if math.isfinite(value)]


def cell_summaries(out: Path) -> list[dict[str, Any]]:
    """One `CELL_COLUMNS` record per cell of the tables in `out`, in the order cells
    first appear (finished episodes first, then cells with only failures)."""
    rows = read_table(out / "episodes.csv")
    finished = {row_key(row) for row in rows}
    open_failures = [
        row for row in read_table(out / "failures.csv") if row_key(row) not in finished
    ]
    cells: dict[tuple[str, ...], dict[str, list[dict[str, str]]]] = {}
    for kind, table in (("rows", rows), ("failures", open_failures)):
        for row in table:
            cell = cells.setdefault(tuple(row[k] for k in CELL_KEYS), {"rows": [], "failures": []})
            cell[kind].append(row)
    summaries = []
    for key, cell in cells.items():
        episodes = cell["rows"]
        failed = {row["episode"]: row["error"] for row in cell["failures"]}
        summaries.append(
            {
                **dict(zip(CELL_KEYS, key)),
                "episodes": len(episodes),
                "success_rate": statistic([row["success"] == "True" for row in episodes], np.mean),
                "time_to_success_s_median": statistic(
                    _numbers(episodes, "time_to_success_s"), np.median
                ),
                "final_position_error_m_mean": statistic(
                    _numbers(episodes, "final_position_error_m"), np.mean
                ),
                "valve_open_time_s_median": statistic(
                    _numbers(episodes, "valve_open_time_s"), np.median
                ),
                "propellant_ratio_median": statistic(
                    _numbers(episodes, "propellant_ratio"), np.median
                ),
                "wheel_saturated_s_max": statistic(_numbers(episodes, "wheel_saturated_s"), max),
                "planning_failures": sum(row["planning_error"] != "" for row in episodes),
                "failures": len(failed),
                "last_error": next(reversed(failed.values()), ""),
            }
        )
    return summaries


def _text(value: Any, spec: str) -> str:
    """`value` formatted by `spec`; a NaN (no data) is empty."""
    return "" if isinstance(value, float) and math.isnan(value) else format(value, spec)


def _markdown(summaries: list[dict[str, Any]]) -> str:
    """The cells as a markdown table (`MARKDOWN_COLUMNS`)."""
    header = [title for title, _, _ in MARKDOWN_COLUMNS]
    rows = [[_text(cell[key], spec) for _, key, spec in MARKDOWN_COLUMNS] for cell in summaries]
    return "\n".join(markdown_table(header, rows, format_cell=str))


@rc_context(PAPER_STYLE)
def _figure(
    rows: list[dict[str, str]], column: str, label: str, kind: str, stem: Path
) -> list[Path]:
    """Per floor (a panel each; per task and floor with several tasks), every policy at
    every level: the rate of `column` (bars) or its distribution (boxes); written as
    ``stem.png`` and ``stem.pdf``."""
    panels = list(dict.fromkeys((row["task"], row["floor"]) for row in rows))
    tasks = {task for task, _ in panels}
    policies = list(dict.fromkeys(row["policy"] for row in rows))
    levels = sorted({int(row["level"]) for row in rows})
    width_in, height_in = PANEL_IN
    figure = Figure(figsize=(width_in * len(panels), height_in), layout="constrained")
    axes = figure.subplots(1, len(panels), squeeze=False, sharey=True)
    width = 0.8 / len(policies)
    cells: dict[tuple[str, str, str, int], list[dict[str, str]]] = {}
    for row in rows:
        key = (row["task"], row["floor"], row["policy"], int(row["level"]))
        cells.setdefault(key, []).append(row)
    colors = distinct_colors(len(policies))
    for axis, (task, floor) in zip(axes[0], panels):
        for index, (policy, color) in enumerate(zip(policies, colors)):
            positions = np.arange(len(levels)) + (index - (len(policies) - 1) / 2) * width
            groups = [cells.get((task, floor, policy, level), []) for level in levels]
            if kind == "rate":
                rates = [np.mean([r[column] == "True" for r in g]) if g else np.nan for g in groups]
                axis.bar(positions, rates, width, color=color, label=policy)
            else:
                data = [_numbers(group, column) for group in groups]
                kept = [(p, d) for p, d in zip(positions, data) if d]
                if kept:
                    boxes = axis.boxplot(
                        [d for _, d in kept],
                        positions=[p for p, _ in kept],
                        widths=width * 0.9,
                        patch_artist=True,
                        manage_ticks=False,
                        medianprops={"color": "black"},  # seen on a box of any colour
                    )
                    for box in boxes["boxes"]:
                        box.set_facecolor(color)
                axis.plot([], [], "s", color=color, label=policy)
        axis.set_xticks(np.arange(len(levels)), [str(level) for level in levels])
        axis.set_xlabel("randomization level")
        axis.set_title(f"floor {floor}" if len(tasks) == 1 else f"{task}, floor {floor}")
        axis.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel(label)
    axes[0][-1].legend()
    return save_figure(figure, stem)


def write_report(out: Path) -> list[Path]:
    """Write ``cells.csv``, ``report.md`` and the figures of the campaign in `out` from its
    tables; the paths written (no figure without a finished episode)."""
    summaries = cell_summaries(out)
    rows = read_table(out / "episodes.csv")
    cells = write_text_whole(
        out / "cells.csv",
        csv_line(CELL_COLUMNS)
        + "".join(csv_line([cell[key] for key in CELL_COLUMNS]) for cell in summaries),
    )
    figures = [
        _figure(rows, column, label, kind, out / stem)
        for stem, column, label, kind in FIGURES
        if rows
    ]
    lines = [
        "# Campaign report",
        "",
        f"{len(rows)} episodes in {len(summaries)} cells, from `episodes.csv` "
        f"({len(TABLE)} columns) and `failures.csv` ({len(FAILURES)} columns). Per cell: "
        "success rate, median time to success, mean final position error, median valve "
        "open time and propellant ratio, episodes that failed without a result since.",
        "",
        _markdown(summaries),
        "",
    ]
    errors = [cell for cell in summaries if cell["failures"]]
    if errors:
        lines += ["## Failures", ""]
        lines += [
            f"- {cell['policy']}, task {cell['task']}, level {cell['level']}, floor "
            f"{cell['floor']}, seed {cell['base_seed']}: {cell['failures']} episodes, last "
            f"error: {cell['last_error']}"
            for cell in errors
        ]
        lines.append("")
    lines += [f"![{png.stem}]({png.name})" for png, *_ in figures]
    report = write_text_whole(out / "report.md", "\n".join(lines) + "\n")
    return [cells, report, *(path for paths in figures for path in paths)]
