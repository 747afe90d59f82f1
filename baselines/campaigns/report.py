"""A campaign's report, from its tables alone (``episodes.csv``, ``failures.csv``).

`write_report(out)` writes to ``out``:

- ``cells.csv``: one row per cell (`baselines.campaigns.campaign.CELL_KEYS`) with its episodes,
  success rate, median time to success (s), mean final position error (m), median valve
  open time (s), median propellant ratio (followed / planned valve time), longest wheel
  saturation (s), planning failures, and the failures still without a result with the
  last one's error;
- ``report.md``: that table in markdown, then the figures;
- ``success_rate.png``, ``valve_open_time.png``, ``time_to_success.png``: per floor, each
  policy at each randomization level (episodes pooled over the cell's seeds).

Means and medians are over the episodes that have the metric (a failed episode has no
time to success); the success rate counts every finished episode.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.campaigns.campaign import CELL_KEYS, FAILURES, TABLE, row_key
from baselines.campaigns.table import csv_line, read_table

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
FIGURES = (  # file stem: (the column shown, its axis label, bars of a rate or boxes)
    ("success_rate", "success", "success rate", "rate"),
    ("valve_open_time", "valve_open_time_s", "valve open time (s)", "box"),
    ("time_to_success", "time_to_success_s", "time to success (s)", "box"),
)


def _numbers(rows: Sequence[dict[str, str]], column: str) -> list[float]:
    """The finite numbers of `column` (empty fields and NaN left out)."""
    values = [float(row[column]) for row in rows if row[column] not in ("", "nan")]
    return [value for value in values if math.isfinite(value)]


def _stat(values: list[float], reduce: Callable[[list[float]], Any]) -> float | None:
    return float(reduce(values)) if values else None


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
                "success_rate": _stat([row["success"] == "True" for row in episodes], np.mean),
                "time_to_success_s_median": _stat(
                    _numbers(episodes, "time_to_success_s"), np.median
                ),
                "final_position_error_m_mean": _stat(
                    _numbers(episodes, "final_position_error_m"), np.mean
                ),
                "valve_open_time_s_median": _stat(
                    _numbers(episodes, "valve_open_time_s"), np.median
                ),
                "propellant_ratio_median": _stat(_numbers(episodes, "propellant_ratio"), np.median),
                "wheel_saturated_s_max": _stat(_numbers(episodes, "wheel_saturated_s"), max),
                "planning_failures": sum(row["planning_error"] != "" for row in episodes),
                "failures": len(failed),
                "last_error": next(reversed(failed.values()), ""),
            }
        )
    return summaries


def _markdown(summaries: list[dict[str, Any]]) -> str:
    header = ["policy", "level", "floor", "seed", "episodes", "success", "t success (s)"]
    header += ["final error (m)", "valve time (s)", "propellant ratio", "failures"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

    def number(value: float | None, digits: str) -> str:
        return "" if value is None else format(value, digits)

    for cell in summaries:
        rate = "" if cell["success_rate"] is None else f"{cell['success_rate']:.0%}"
        values = [cell[key] for key in ("policy", "level", "floor", "base_seed", "episodes")]
        values += [
            rate,
            number(cell["time_to_success_s_median"], ".1f"),
            number(cell["final_position_error_m_mean"], ".4f"),
            number(cell["valve_open_time_s_median"], ".1f"),
            number(cell["propellant_ratio_median"], ".2f"),
            cell["failures"],
        ]
        lines.append("| " + " | ".join(str(value) for value in values) + " |")
    return "\n".join(lines)


def _figure(rows: list[dict[str, str]], column: str, label: str, kind: str, path: Path) -> Path:
    """Per floor (a panel each), every policy at every level: the rate of `column` (bars)
    or its distribution (boxes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    floors = list(dict.fromkeys(row["floor"] for row in rows))
    policies = list(dict.fromkeys(row["policy"] for row in rows))
    levels = sorted({int(row["level"]) for row in rows})
    figure, axes = plt.subplots(
        1, len(floors), figsize=(4.5 * len(floors), 3.6), squeeze=False, sharey=True
    )
    width = 0.8 / len(policies)
    cells: dict[tuple[str, str, int], list[dict[str, str]]] = {}
    for row in rows:
        cells.setdefault((row["floor"], row["policy"], int(row["level"])), []).append(row)
    for axis, floor in zip(axes[0], floors):
        for index, policy in enumerate(policies):
            positions = np.arange(len(levels)) + (index - (len(policies) - 1) / 2) * width
            groups = [cells.get((floor, policy, level), []) for level in levels]
            color = f"C{index}"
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
                    )
                    for box in boxes["boxes"]:
                        box.set_facecolor(color)
                axis.plot([], [], "s", color=color, label=policy)
        axis.set_xticks(np.arange(len(levels)), [str(level) for level in levels])
        axis.set_xlabel("randomization level")
        axis.set_title(f"floor {floor}")
        axis.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel(label)
    axes[0][-1].legend(fontsize="small")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def write_report(out: Path) -> list[Path]:
    """Write ``cells.csv``, ``report.md`` and the figures of the campaign in `out` from its
    tables; the paths written (no figure without a finished episode)."""
    summaries = cell_summaries(out)
    rows = read_table(out / "episodes.csv")
    cells = out / "cells.csv"
    cells.write_text(
        csv_line(CELL_COLUMNS)
        + "".join(csv_line([cell[key] for key in CELL_COLUMNS]) for cell in summaries)
    )
    figures = [
        _figure(rows, column, label, kind, out / f"{stem}.png")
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
            f"- {cell['policy']}, level {cell['level']}, floor {cell['floor']}, seed "
            f"{cell['base_seed']}: {cell['failures']} episodes, last error: {cell['last_error']}"
            for cell in errors
        ]
        lines.append("")
    lines += [f"![{path.stem}]({path.name})" for path in figures]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    return [cells, report, *figures]
