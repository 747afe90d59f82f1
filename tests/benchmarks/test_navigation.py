"""benchmarks.navigation: the platform variants differ from their shipped files in the pose
table only; a one-episode run through a held 20 s outage with the IMU gives the results'
structure, holds while the std is past the bound and ends the outage within 3 sigma; the
docs' blocks render from its record."""

from __future__ import annotations

import dataclasses
import json

import pytest

from benchmarks import navigation, publish
from ff_gym.files import strict_json
from ff_gym.params import load_platform


@pytest.mark.parametrize("imu", [True, False])
def test_a_variant_changes_the_pose_table_only(imu):
    shipped = load_platform(navigation.IMU_FILE if imu else navigation.POSE_ONLY_FILE)
    variant = navigation.variant(imu, navigation.pose_table(1.0, 20.0, hold=True))
    pose = variant.sensors.pose
    assert (pose.rate_hz, pose.latency_s, pose.dropout_probability) == (1.0, 0.0, 0.0)
    assert [(o.start_s, o.duration_s) for o in pose.outages] == [(navigation.OUTAGE_START_S, 20.0)]
    assert pose.occlusion_zones == () and pose.hold_position_std_m == navigation.HOLD_STD_M
    assert (variant.sensors.imu is not None) == imu
    sensors = dataclasses.replace(variant.sensors, pose=shipped.sensors.pose)
    assert dataclasses.replace(variant, sensors=sensors) == shipped


def test_every_cell_is_named_once_and_only_outage_cells_hold():
    cells = navigation.cells()
    assert len({cell["name"] for cell in cells}) == len(cells) == 2 * (4 + 4 * 2)
    assert all(cell["kind"] == "outage" for cell in cells if cell["hold"])


def test_a_summary_judges_only_the_episodes_that_reached_the_outage_end():
    def record(success, mahalanobis):
        return {
            "success": success,
            "errors": {"tracking_error_m": 0.01, "final_position_error_m": 0.02},
            "estimate_error_m_mean": 0.001,
            "estimate_error_m_max": 0.01,
            "outage_end_mahalanobis": mahalanobis,
            "held_s": None,
        }

    summary = navigation.cell_summary(
        [record(True, 1.0), record(False, 2.0), record(True, 4.0), record(True, None)]
    )
    assert summary["reached_outage_end"] == 3
    assert summary["within_3_sigma_share"] == pytest.approx(2 / 3)
    assert summary["success_within_3_sigma_share"] == pytest.approx(1 / 4)
    assert summary["held_s_max"] is None


def test_a_held_outage_with_the_imu_runs_holds_and_ends_within_3_sigma(tmp_path):
    setting = next(
        cell
        for cell in navigation.cells((), (20.0,))
        if cell["imu"] and cell["hold"] and cell["outage_s"] == 20.0
    )
    results, figures = navigation.measure(1, navigation.SEED, 1, tmp_path, [setting], ("tvlqr",))
    results = json.loads(json.dumps(strict_json(results)))
    (row,) = results["rows"]
    assert row["stack"] == "tvlqr" and row["hold"] and row["episodes"] == 1
    for key, _ in navigation.COLUMNS:
        assert key in row
    (run,) = row["runs"]
    assert row["held_s_max"] > 0  # the std passed the bound during the outage
    assert row["reached_outage_end"] == 1 and run["outage_end_mahalanobis"] <= navigation.SIGMAS
    assert row["estimate_error_m_max"] >= row["estimate_error_m_mean"] > 0
    assert figures == []  # the figure is of the unheld 20 s outage, not run here
    record = publish.record("navigation", results, argv=["--episodes", "1"])
    table = navigation.table(record).splitlines()
    assert table[-1].startswith(
        "| TVLQR + Sigma-Delta (paper) | 20 s outage at 100 Hz | yes | yes |"
    )
    assert "20 s outage, with the hold" in navigation.targets(record)
    assert "motion capture only: pose rate: not run" in navigation.limits(record)


def test_the_agent_flies_no_held_row_and_is_judged_on_its_success_alone(tmp_path):
    held = next(cell for cell in navigation.cells((), (5.0,)) if cell["hold"])
    results, _ = navigation.measure(1, navigation.SEED, 1, tmp_path, [held], ("agent",))
    assert results["rows"] == []  # the hold is the stack's uncertainty bound
    row = {"stack": "agent", "success_rate": 1.0, "tracking_error_m_mean": None}
    assert navigation.enough(row)  # no plan, no tracking error
    assert not navigation.enough({**row, "success_rate": 0.9})
    assert not navigation.enough({**row, "stack": "tvlqr"})  # a stack needs its tracking


def test_an_episode_that_succeeds_before_the_outage_end_runs_on_and_is_judged_there(tmp_path):
    rate_cell = next(c for c in navigation.cells((100.0,), ()) if not c["imu"])
    platform = str(navigation.write_variant(tmp_path, rate_cell))
    end_s = 75.0  # past this scenario's success (about 55 s)
    record = navigation.episode(platform, False, "tvlqr", navigation.SEED, end_s)
    assert record["success"] and record["time_to_success_s"] < end_s
    assert record["outage_end_mahalanobis"] is not None  # judged at end_s, not at success
    hold = record["success_hold"]  # the hold ran on to end_s and stopped there
    assert hold["end_reason"] == "stopped" and hold["held_s"] < hold["window_s"] == end_s
