"""Markdown tables of experiment summaries, for the docs the benchmarks write."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any


def lookup(summary: dict[str, Any], dotted: str) -> Any:
    """``summary[a][b]...`` for ``dotted = "a.b..."``; None where a key is missing."""
    value: Any = summary
    for key in dotted.split("."):
        value = value.get(key) if isinstance(value, dict) else None
    return value


def cell(value: Any) -> str:
    """A table cell: 3 significant digits for floats, "-" for a missing or NaN value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def table(header: list[str], rows: list[list[Any]]) -> list[str]:
    """Markdown lines of a table; the rows' values go through `cell`."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(value) for value in row) + " |" for row in rows]
    return lines


BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"


def replace_results(path: Path, results: str) -> None:
    """Write `results` between the ``results`` markers of the Markdown file at `path`,
    keeping the hand-written text around them (a new file gets just the markers)."""
    text = path.read_text() if path.exists() else f"{BEGIN}\n{END}\n"
    pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    if not pattern.search(text):
        raise ValueError(f"{path} has no {BEGIN} ... {END} section to replace")
    path.write_text(pattern.sub(lambda _: f"{BEGIN}\n{results}\n{END}", text))
