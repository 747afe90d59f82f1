"""benchmarks.docking without its episodes: the summary's rates and figures follow the
episodes, and the table renders every row."""

from __future__ import annotations

import pytest

from benchmarks import docking
from ff_gym.params import load_platform
from ff_gym.tasks.docking import (
    AWAY_FROM_PORTS,
    PROBE_OVERRIDES,
    STACK_LEFT_FLOOR,
    DockTask,
    outside_envelope,
)


def run(captured: bool, failure: str | None = None, **fields) -> dict:
    capture = None
    if captured:
        capture = {key: fields.pop(key, 0.01) for key in docking.CAPTURE_KEYS}
    return {
        "seed": 1,
        "captured": captured,
        "capture": capture,
        "success": fields.pop("success", False),
        "failure": failure,
        "collision": docking.failure_kind(failure) == "collision",
        "outside_envelope": docking.failure_kind(failure) == "outside_envelope",
        "off_floor": False,
        "target_left_floor": fields.pop("target_left", False),
        "time_to_capture_s": 20.0 if captured else None,
        "time_to_success_s": None,
        "valve_open_time_s": fields.pop("valve_s", 10.0),
        "replan_times_s": fields.pop("replans", [0.1, 0.3]),
        "replans_failed": fields.pop("failed", 0),
    }


def test_the_summary_counts_each_ending_and_takes_the_captures_figures():
    episodes = [
        run(True, success=True, lateral_m=0.004, closing_speed_m_s=0.02),
        run(True, lateral_m=0.012, closing_speed_m_s=0.01, failed=2),
        run(False, f"{docking.AWAY_FROM_PORTS} at 3.00 s (closing at 0.100 m/s)"),
        run(False, f"{docking.OUTSIDE_ENVELOPE}: lateral offset 0.030 m > 0.020"),
        run(False, target_left=True, replans=[]),
    ]
    summary = docking.summary(episodes, loop_s=0.1)
    assert summary["capture_rate"] == 0.4 and summary["success_rate"] == 0.2
    assert summary["collision_rate"] == 0.2 and summary["outside_envelope_rate"] == 0.2
    assert summary["target_left_floor_rate"] == 0.2
    assert summary["capture_lateral_m_max"] == pytest.approx(0.012)
    assert summary["capture_closing_speed_m_s_median"] == pytest.approx(0.015)
    assert summary["replans"] == 8 and summary["replans_failed"] == 2
    assert summary["replan_ms_median"] == pytest.approx(200.0)
    assert summary["replan_loops_median"] == pytest.approx(2.0)


def test_each_failure_line_of_the_task_has_its_kind():
    event = {
        "lateral_m": 0.03,
        "misalignment_rad": 0.0,
        "closing_speed_m_s": 0.01,
        "yaw_rate_rad_s": 0.0,
    }
    envelope = DockTask.for_platform(load_platform(None, PROBE_OVERRIDES)).target.capture
    assert docking.failure_kind(outside_envelope(event, envelope)) == "outside_envelope"
    assert docking.failure_kind(f"{AWAY_FROM_PORTS} at 3.00 s") == "collision"
    assert docking.failure_kind(f"{STACK_LEFT_FLOOR}: the target left the floor") == "off_floor"
    assert docking.failure_kind(None) is None


def test_a_row_without_captures_has_no_capture_figures():
    summary = docking.summary([run(False, docking.AWAY_FROM_PORTS)], loop_s=0.1)
    assert summary["capture_rate"] == 0.0 and summary["capture_lateral_m_max"] is None
    assert summary["time_to_capture_s_median"] is None


def test_the_table_has_a_line_per_row():
    rows = [
        {"task": "dock", "policy": policy, **docking.summary([run(True)], loop_s=0.1)}
        for policy in ("reference", "reference:mpc")
    ]
    record = {
        "command": "python -m benchmarks.docking --episodes 1",
        "version": "0",
        "commit": "abc",
        "date": "2026-12-25",
        "cpu_count": 2,
        "cpu": "x",
        "modified": False,
        "results": {"seed": docking.SEED, "reference_loop_s": 0.1, "rows": rows},
    }
    lines = docking.table(record).splitlines()
    assert lines[-2].startswith("| dock | reference |") and lines[-1].startswith(
        "| dock | reference:mpc |"
    )
    cells = lines[-1].strip("|").split("|")
    assert len(cells) == 2 + len(docking.COLUMNS)
    assert "-" not in (cell.strip() for cell in cells)  # every column names a summary key
