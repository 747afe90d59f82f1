"""Results files: summaries as strict JSON (`ff_gym.files.write_json`), CSV tables and
markdown tables, each written whole, and the one statistic of finite values."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from ff_gym.files import strict_json, write_json, write_text_whole


def write_summary(out: Path, summary: dict[str, Any]) -> Path:
    """Write ``out/summary.json`` (`write_json`), creating `out`."""
    out.mkdir(parents=True, exist_ok=True)
    return write_json(out / "summary.json", summary)


def with_files(out: Path, summary: dict[str, Any], write: Callable[[], list[Path]]) -> None:
    """Write `summary`, then the files `write` writes (figures and CSVs), then `summary`
    again with their paths under "figures" (PNG, PDF) and "data" (CSV)."""
    write_summary(out, summary)
    files = write()
    summary["figures"] = [str(path) for path in files if path.suffix != ".csv"]
    summary["data"] = [str(path) for path in files if path.suffix == ".csv"]
    write_summary(out, summary)


def write_table(path: Path, columns: Sequence[str], rows: Iterable[dict[str, Any]]) -> Path:
    """`rows` as CSV with a header of `columns`, written whole; a missing, None or NaN value
    is an empty field."""
    text = io.StringIO(newline="")
    writer = csv.writer(text)
    writer.writerow(columns)
    for row in rows:
        values = [strict_json(row.get(column)) for column in columns]
        writer.writerow(["" if value is None else value for value in values])
    return write_text_whole(path, text.getvalue())


def statistic(values: Iterable[float], reduce: Callable[[list[float]], Any]) -> float:
    """`reduce` of the finite `values` as a float; NaN when there is none (a NaN is written
    as null by `strict_json` and as an empty field by `write_table`)."""
    finite = [float(v) for v in values if math.isfinite(v)]
    return float(reduce(finite)) if finite else math.nan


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


def markdown_table(
    header: Sequence[str], rows: Iterable[Sequence[Any]], format_cell: Callable[[Any], str] = cell
) -> list[str]:
    """Markdown lines of a table; the rows' values go through `format_cell`."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(format_cell(value) for value in row) + " |" for row in rows]
    return lines
