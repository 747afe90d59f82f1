"""The evaluation engine on every task: records, columns and summary of the task's metrics
(each judged set's success, time and targets passed, a velocity set's share of steps
inside, the path length, the clearance from the keep-out discs), a collision counted as a
failure, and the goal task at its defaults exactly as before (no new key, no new column)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import gymnasium as gym
import pytest

import ff_gym  # noqa: F401
from baselines.evaluation import montecarlo
from baselines.evaluation.episode import run_episode
from baselines.evaluation.montecarlo import (
    EPISODE_TABLE,
    PolicyTaskError,
    Scenario,
    evaluate,
    montecarlo_seeds,
)
from baselines.policies import load_policy
from ff_gym.params import load_platform
from ff_gym.tasks import TASKS
from ff_gym.wrappers import DomainRandomization

# The policy each task is evaluated with: the reference stack where it runs the task,
# the test's push toward the reference elsewhere (tests/baselines/conftest.py).
RUNS = {
    "goal": ("reference", 1),
    "position": ("push", 1),
    "stabilize": ("reference", 1),
    "hold": ("reference", 1),
    "waypoints": ("push", 2),
    "poses": ("push", 1),
    "obstacles": ("push", 2),
    "tracking": ("push", 1),
    "velocity": ("push", 2),
    "dock": ("push", 1),
    "debris": ("push", 1),
}
# The goal task's summary and record keys, and its CSV's columns, before tasks had metrics.
GOAL_SUMMARY_KEYS = [
    "scenario", "floor", "level", "seed", "policy", "follower", "disturbance_feedforward",
    "modulation", "floor_feedforward", "thrust_spread", "tvlqr", "episodes", "success_rate",
    "time_to_success_s", "final_position_error_m_mean", "final_yaw_error_rad_mean",
    "valve_open_time_s_median", "wheel_saturated_s_max", "planning_failures",
    "time_after_plan_end_s_max", "tracking_error_m_mean", "tracking_error_rad_mean",
    "propellant_ratio_median", "propellant", "plan_time_s_median", "plan_time_s_max",
    "workers", "wall_s", "episodes_detail", "figures", "data",
]  # fmt: skip
GOAL_RECORD_KEYS = [
    "seed", "start", "plan_duration_s", "plan_time_s", "time_to_success_s", "success",
    "off_floor", "end_reason", "errors", "propellant", "wheel_saturated_s",
    "wheel_speed_max_rad_s", "simulated_s", "wall_s", "tvlqr", "slope_valve_time_s",
]  # fmt: skip
GOAL_COLUMNS = (
    "policy,episode,seed,start_x_m,start_y_m,start_yaw_rad,success,end_reason,"
    "time_to_success_s,plan_duration_s,tracking_error_m,tracking_error_rad,"
    "final_position_error_m,final_yaw_error_rad,valve_open_time_s,valve_impulse_n_s,"
    "propellant_ratio,wheel_saturated_s,simulated_s,planning_error"
)
TIMING = ("wall_s", "plan_time_s", "riccati_time_ms")


def _without_timing(value):
    if isinstance(value, dict):
        return {k: _without_timing(v) for k, v in value.items() if k not in TIMING}
    return value


def _same(a: float, b: float) -> bool:
    """Equal, or both NaN."""
    return a == b or (math.isnan(a) and math.isnan(b))


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


@pytest.fixture(scope="module")
def evaluated(module_test_policies, tmp_path_factory):
    """`evaluated(task)`: the task's evaluation of RUNS with every set it has, run once
    for the module: its summary and folder."""
    done: dict[str, tuple[dict, Path]] = {}

    def run(task: str) -> tuple[dict, Path]:
        if task not in done:
            policy, episodes = RUNS[task]
            sets = tuple(TASKS[task](load_platform(), None).success_sets)
            scenario = Scenario(policy=policy, task=task, success_sets=sets)
            out = tmp_path_factory.mktemp(task)
            done[task] = (evaluate(out, 0, episodes, scenario, workers=1).summary, out)
        return done[task]

    return run


def test_every_registered_task_is_evaluated_here():
    assert set(RUNS) == set(TASKS)


@pytest.mark.parametrize("task", list(RUNS))
def test_every_task_evaluates_with_its_metrics_and_every_set_it_has(task, evaluated):
    """Each task with all of its success sets, through `evaluate`: the summary names the
    task, its Gymnasium id and each set with its source and success rate; each record has
    each set's outcome, its success and time of success are the first set's; the CSV has
    each set's columns."""
    summary, out = evaluated(task)
    episodes = RUNS[task][1]
    sets = TASKS[task](load_platform(), None).success_sets
    entry = summary["task"]
    assert entry["name"] == task and entry["id"].startswith("FloatingPlatform")
    assert {name: value["source"] for name, value in entry["success_sets"].items()} == {
        name: judged.source for name, judged in sets.items()
    }
    records = summary["episodes_detail"]
    assert len(records) == episodes
    for record in records:
        outcomes = record["task"]["sets"]
        assert list(outcomes) == list(sets)
        first = outcomes[next(iter(sets))]
        assert record["success"] == first["success"]
        assert _same(record["time_to_success_s"], first["success_time_s"])
        for name, outcome in outcomes.items():
            assert 0 <= outcome["targets_passed"] <= record["task"]["targets"]
            if sets[name].fraction is not None:
                assert 0.0 <= outcome["inside_fraction"] <= 1.0
                assert outcome["success"] == (outcome["inside_fraction"] >= sets[name].fraction)
                assert math.isnan(outcome["success_time_s"])  # judged on the whole episode
            elif outcome["success"]:
                assert 0.0 < outcome["success_time_s"] <= record["simulated_s"]
        assert record["task"]["path_length_m"] > 0.0
    for name, value in entry["success_sets"].items():
        met = [record["task"]["sets"][name]["success"] for record in records]
        assert value["success_rate"] == sum(met) / episodes
    header = (out / "episodes.csv").read_text().splitlines()[0].split(",")
    assert header[: len(EPISODE_TABLE)] == list(EPISODE_TABLE)
    for name in sets:
        assert {f"{name}_success", f"{name}_success_time_s", f"{name}_targets_passed"} <= set(
            header
        )
    assert header[-3:] == ["targets", "path_length_m", "clearance_m"]


def test_waypoints_are_passed_in_order_and_counted(evaluated):
    """The push reaches the first waypoints of a course (each set judges its own)."""
    summary, out = evaluated("waypoints")
    records = summary["episodes_detail"]
    passed = [r["task"]["sets"]["roboran"]["targets_passed"] for r in records]
    assert max(passed) >= 1 and all(r["task"]["targets"] >= 3 for r in records)
    rows = _rows(out / "episodes.csv")
    assert [int(row["roboran_targets_passed"]) for row in rows] == passed
    mean = summary["task"]["success_sets"]["roboran"]["targets_passed_mean"]
    assert mean == pytest.approx(sum(passed) / len(passed))


def test_a_collision_with_a_keep_out_disc_is_a_failure_with_a_negative_clearance(evaluated):
    """The push heads straight for the goal, through the disc drawn across its path."""
    summary, out = evaluated("obstacles")
    collided = [r for r in summary["episodes_detail"] if r["end_reason"] == "collision"]
    assert collided and summary["task"]["collisions"] == len(collided)
    for record in collided:
        assert not record["success"] and record["task"]["clearance_m"] < 0.0
        assert record["task"]["discs"] >= 1
    assert summary["task"]["clearance_m_min"] < 0.0
    assert summary["success_rate"] < 1.0
    rows = _rows(out / "episodes.csv")
    assert any(row["end_reason"] == "collision" and float(row["clearance_m"]) < 0 for row in rows)


def test_a_task_without_discs_has_no_clearance(evaluated):
    summary, out = evaluated("tracking")
    (record,) = summary["episodes_detail"]
    assert record["task"]["clearance_m"] == math.inf and record["task"]["discs"] == 0
    assert math.isnan(summary["task"]["clearance_m_min"])
    assert _rows(out / "episodes.csv")[0]["clearance_m"] == ""


def test_a_policy_that_cannot_run_the_task_is_one_error_naming_both(test_policies, tmp_path):
    out = tmp_path / "out"
    scenario = Scenario(policy="refuses", task="waypoints", success_sets=("paper",))
    with pytest.raises(PolicyTaskError) as raised:
        evaluate(out, 0, 2, scenario, workers=1)
    message = str(raised.value)
    assert message.startswith("policy 'refuses' cannot run the 'waypoints' task: ")
    assert "\n" not in message and not out.exists()


def test_an_unknown_task_or_success_set_fails_before_any_folder(tmp_path):
    with pytest.raises(ValueError, match="task must be one of"):
        evaluate(tmp_path / "a", 0, 1, Scenario(task="nope"), workers=1)
    with pytest.raises(ValueError, match="has no success set 'roboran'"):
        evaluate(tmp_path / "b", 0, 1, Scenario(task="stabilize", success_sets=("roboran",)))
    assert not list(tmp_path.iterdir())


def test_the_goal_task_at_its_defaults_is_the_papers_monte_carlo_as_before(tmp_path):
    """Two episodes of the default scenario (and of the goal task named, with the paper's
    set): the summary's, records' and CSV's keys are those before tasks had metrics, and
    each record's values are those of the same seed's episode run by hand."""
    plain = evaluate(tmp_path / "plain", 0, 2, Scenario(), workers=1).summary
    named = Scenario(task="goal", success_sets=("paper",))
    assert named == Scenario() and not named.reports_task
    assert list(plain) == GOAL_SUMMARY_KEYS and "task" not in plain
    assert plain["scenario"].startswith("paper Monte Carlo: start x~U[-2,2], y~U[-4,4]")
    header = (tmp_path / "plain" / "episodes.csv").read_text().splitlines()[0]
    assert header == GOAL_COLUMNS
    env = DomainRandomization(gym.make("FloatingPlatform-v0", floor="random"), 0)
    policy = load_policy("reference", env)
    for record, seed in zip(plain["episodes_detail"], montecarlo_seeds(2, 0)):
        assert list(record) == GOAL_RECORD_KEYS
        log = run_episode(env, policy, seed=seed)
        assert log.task is None
        by_hand = {"seed": seed, **log.summary()}
        by_hand["slope_valve_time_s"] = montecarlo.slope_valve_time_s(log, env)
        assert _without_timing(record) == _without_timing(by_hand)
    env.close()
