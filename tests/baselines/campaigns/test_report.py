"""A campaign's report (baselines/campaigns/report.py) from its tables alone: a cell with no
finished episode has empty statistics, the figures are PNG and PDF, every file is whole."""

from __future__ import annotations

import math

from baselines.campaigns.report import CELL_COLUMNS, write_report
from baselines.campaigns.table import FAILURES, TABLE, Table, read_table

CELL = {"task": "goal", "success_sets": "paper", "level": 0, "floor": "random", "base_seed": 0}
CELL |= {"platform": "", "thrust_spread": False}


def test_the_report_of_finished_and_failed_cells(tmp_path):
    table = Table.open(tmp_path / "episodes.csv", TABLE)
    for episode, (success, time_s) in enumerate(((True, 40.0), (False, math.nan), (True, 60.0))):
        table.append(
            {
                **CELL,
                "policy": "reference",
                "episode": episode,
                "success": success,
                "time_to_success_s": time_s,
                "valve_open_time_s": 10.0 + episode,
                "final_position_error_m": 0.01,
                "wheel_saturated_s": 0.0,
                "planning_error": "",
            }
        )
    failures = Table.open(tmp_path / "failures.csv", FAILURES)
    failures.append({**CELL, "policy": "broken", "episode": 0, "seed": 1, "error": "OSError: x"})
    paths = write_report(tmp_path)
    stems = ("success_rate", "valve_open_time", "time_to_success")
    figures = [tmp_path / f"{stem}.{form}" for stem in stems for form in ("png", "pdf")]
    assert paths == [tmp_path / "cells.csv", tmp_path / "report.md", *figures]
    assert all(path.stat().st_size > 1000 for path in figures)
    assert not list(tmp_path.glob("*.partial*"))
    finished, failed = read_table(tmp_path / "cells.csv")
    assert list(finished) == list(CELL_COLUMNS)
    assert (finished["episodes"], finished["success_rate"]) == ("3", "0.6666666666666666")
    assert finished["time_to_success_s_median"] == "50.0"  # the failed episode has none
    assert finished["propellant_ratio_median"] == ""  # no episode has it
    assert (failed["policy"], failed["episodes"], failed["failures"]) == ("broken", "0", "1")
    assert failed["success_rate"] == failed["time_to_success_s_median"] == ""
    assert failed["last_error"] == "OSError: x"
    report = (tmp_path / "report.md").read_text()
    assert "| reference | goal | 0 | random | 0 | 3 | 67% | 50.0 | 0.0100 | 11.0 |  | 0 |" in report
    assert "| broken | goal | 0 | random | 0 | 0 |  |  |  |  |  | 1 |" in report
    line = "- broken, task goal, level 0, floor random, seed 0: 1 episodes, last error: OSError: x"
    assert line in report
    assert report.endswith("\n".join(f"![{stem}]({stem}.png)" for stem in stems) + "\n")
