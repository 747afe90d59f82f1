"""A campaign's tables (baselines/campaigns/table.py): a torn last row is dropped, the
columns are the grid's cell keys and evaluate's metrics."""

from __future__ import annotations

import dataclasses

import pytest

from baselines.campaigns.grid import Cell
from baselines.campaigns.table import CELL_KEYS, FAILURES, TABLE, Table, read_table, row_key
from baselines.evaluation.montecarlo import EPISODE_COLUMNS


def test_a_torn_last_row_is_dropped_and_the_table_goes_on(tmp_path):
    path = tmp_path / "table.csv"
    table = Table.open(path, ("a", "b"))
    table.append({"a": 1, "b": 0.1 + 0.2})
    with path.open("a") as file:
        file.write("2,0.")  # a crash mid-row
    table = Table.open(path, ("a", "b"))
    assert table.rows == [{"a": "1", "b": "0.30000000000000004"}]
    table.append({"a": 3})
    assert read_table(path) == [{"a": "1", "b": "0.30000000000000004"}, {"a": "3", "b": ""}]
    with pytest.raises(ValueError, match="columns"):
        Table.open(path, ("a", "c"))


def test_a_cells_keys_are_the_tables_and_a_rows_key_is_the_cells():
    assert tuple(field.name for field in dataclasses.fields(Cell)) == CELL_KEYS
    cell = Cell("reference", "goal", "paper", 1, "seed=5", 0, "", False)
    row = dict(zip(TABLE, ("",) * len(TABLE))) | dict(zip((*CELL_KEYS, "episode"), cell.key(3)))
    key = ("reference", "goal", "paper", "1", "seed=5", "0", "", "False", "3")
    assert row_key(row) == cell.key(3) == key
    assert set(EPISODE_COLUMNS) <= set(TABLE) and set(CELL_KEYS) <= set(FAILURES)
