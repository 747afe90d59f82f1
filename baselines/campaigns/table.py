"""A campaign's tables: their columns, and append-only CSV files that a crash or Ctrl-C leaves
consistent.

``episodes.csv`` has the columns `TABLE`: the cell's keys (`CELL_KEYS`), the episode's
index, every per-episode metric of ``ff-gym evaluate``'s ``episodes.csv``
(`baselines.evaluation.montecarlo.EPISODE_COLUMNS`), `EXTRA_METRICS` and the worker that ran it;
``failures.csv`` the columns `FAILURES`. A row is known by `row_key`.

A `Table` is a CSV file with a fixed header. `append` writes one row as one ``write``
call on a file opened for appending, then syncs it to disk, so a row is on disk whole or
not at all; `Table.open` drops a torn last line (one without its newline, which only a
power cut can leave) before appending more. Values are written as `write_table` writes
them (`ff_gym.files.strict_json`: floats in full precision, a missing, None or
NaN value as an empty field), so a row of a campaign and a row of ``ff-gym evaluate``'s
``episodes.csv`` hold the same text for the same number.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from baselines.evaluation.montecarlo import EPISODE_COLUMNS
from ff_gym.files import strict_json, write_text_whole

CELL_KEYS = (
    "policy",
    "task",
    "success_sets",
    "level",
    "floor",
    "base_seed",
    "platform",
    "thrust_spread",
)
EXTRA_METRICS = ("slope_valve_time_s", "wheel_speed_max_rad_s", "plan_time_s", "wall_s")
TABLE = (*CELL_KEYS, "episode", *EPISODE_COLUMNS, *EXTRA_METRICS, "worker")
FAILURES = (*CELL_KEYS, "episode", "seed", "error")


def row_key(row: dict[str, str]) -> tuple[str, ...]:
    """The key of a table row: its cell's keys and its episode (`grid.Cell.key`)."""
    return (*(row[key] for key in CELL_KEYS), row["episode"])


def csv_line(values: Sequence[Any]) -> str:
    """One CSV line (with its newline) of `values` as `write_table` formats them."""
    buffer = io.StringIO()
    cleaned = (strict_json(value) for value in values)
    csv.writer(buffer, lineterminator="\n").writerow(["" if v is None else v for v in cleaned])
    return buffer.getvalue()


class Table:
    """An append-only CSV table at ``path`` with header ``columns``."""

    def __init__(self, path: Path, columns: Sequence[str], rows: list[dict[str, str]]):
        self.path, self.columns, self.rows = path, tuple(columns), rows

    @classmethod
    def open(cls, path: Path, columns: Sequence[str]) -> Table:
        """The table at `path` (created with its header when missing), its rows read as
        text. ValueError when the file's header is not `columns`."""
        text = path.read_text() if path.exists() else ""
        if not text.endswith("\n"):  # a torn last row: never written whole
            text = text[: text.rfind("\n") + 1]
        if not text:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_text_whole(path, csv_line(columns))
            return cls(path, columns, [])
        if path.stat().st_size != len(text.encode()):
            with path.open("r+") as file:
                file.truncate(len(text.encode()))
        reader = csv.reader(io.StringIO(text))
        header = next(reader, [])
        if tuple(header) != tuple(columns):
            raise ValueError(
                f"{path} has the columns {header}, not this version's {list(columns)}: "
                "write the campaign to another --out"
            )
        return cls(path, columns, [dict(zip(columns, row)) for row in reader])

    def append(self, row: dict[str, Any]) -> None:
        """Write `row` (a value per column; missing ones empty) whole, and sync it."""
        line = csv_line([row.get(column) for column in self.columns])
        data = line.encode()
        descriptor = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            if os.write(descriptor, data) != len(data):
                raise OSError(f"{self.path}: a row was not written whole (disk full?)")
            os.fsync(descriptor)
        finally:
            os.close(descriptor)
        self.rows.append(dict(zip(self.columns, next(csv.reader([line])))))


def read_table(path: Path) -> list[dict[str, str]]:
    """The rows of a table written by `Table` (none when the file is missing), as text."""
    if not path.exists():
        return []
    with path.open(newline="") as file:
        return list(csv.DictReader(file))
