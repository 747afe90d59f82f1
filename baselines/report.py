"""Markdown tables of experiment summaries, for the docs the benchmarks write."""

from __future__ import annotations

import math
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
