"""Warm starts from a table of solved stage ones: the file round trip and its atomic write,
keys refused by name, the same plan warm as cold, and the cold plan wherever the table
does not apply or its entry fails; the reference policy's problems (a measured start, a
float32 goal) from a table named by file."""

import copy
import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import ff_gym  # noqa: F401  (registers the envs)
from baselines.planning import planner as planner_module
from baselines.planning.planner import PlannerSettings, TrajectoryPlanner, cached_planner
from baselines.planning.warm_start import (
    Grid,
    WarmStartKeyError,
    WarmStartTable,
    build_table,
    cached_table,
    table_for,
    task_goal,
)
from baselines.policies.reference import StackConfig
from ff_gym.params import load_platform

PARAMS = load_platform()
WHEEL = PARAMS.wheel.start_speed_rad_s
GOAL = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, WHEEL])
GRID = Grid(low=(1.0, 1.0, 0.5), step=(0.5, 0.5, 0.5), counts=(2, 2, 1))
START = np.array([1.1, 1.4, 0.6, 0.0, 0.0, 0.0, WHEEL])  # nearest grid point (1.0, 1.5, 0.5)


@pytest.fixture(scope="module")
def cold():
    return cached_planner(PARAMS, PlannerSettings())


@pytest.fixture(scope="module")
def table(cold):
    return build_table(cold, GOAL, GRID)


@pytest.fixture(scope="module")
def warm(table):
    return TrajectoryPlanner(PARAMS, warm_starts=table)


@pytest.fixture(scope="module")
def cold_plan(cold):
    """The cold plan of (START, GOAL), which several tests compare a warm one with."""
    return cold.plan(START, GOAL)


@pytest.fixture
def warm_with(warm, monkeypatch):
    """`warm` (its NLPs and warm solvers built once) planning from another table of the
    same key, e.g. one with failing entries: what a planner built with that table does."""

    def planner(table: WarmStartTable) -> TrajectoryPlanner:
        assert table.key == warm.warm_starts.key
        monkeypatch.setattr(warm, "warm_starts", table)
        return warm

    return planner


def test_grid_for_the_floor_covers_the_start_box():
    grid = Grid.for_floor(PARAMS.floor)
    half_x, half_y = PARAMS.floor.start_half_extent_m
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    assert all(grid.nearest(sign * [half_x, half_y, np.pi]) is not None for sign in signs)
    assert grid.nearest(np.array([half_x + 0.3, 0.0, 0.0])) is None
    assert grid.points()[grid.nearest(np.array([0.2, -0.4, 0.1]))].tolist() == [0.0, -0.5, 0.0]


def test_table_round_trips_through_its_file(cold, table, tmp_path):
    assert table.unsolved == 0 and table.x.dtype == np.float32
    path = table.save(tmp_path)
    assert path.name == table.file_name and [p.name for p in tmp_path.iterdir()] == [path.name]
    loaded = WarmStartTable.load(path, table.key)
    for field in dataclasses.fields(table):
        assert np.array_equal(getattr(loaded, field.name), getattr(table, field.name))
    assert cached_table(cold, GOAL, GRID, tmp_path).build_s == table.build_s  # not rebuilt


def test_a_table_of_another_key_is_refused_by_name(table, tmp_path, monkeypatch):
    path = table.save(tmp_path)
    with pytest.raises(WarmStartKeyError, match=table.key[:16]):
        WarmStartTable.load(path, "0" * 64)

    def transcribe(*args, **kwargs):
        raise AssertionError("an NLP was built before the table's key was checked")

    monkeypatch.setattr(planner_module, "transcribe", transcribe)  # refused before building
    with pytest.raises(WarmStartKeyError, match=table.file_name):
        TrajectoryPlanner(PARAMS, PlannerSettings(alpha=1.4), warm_starts=table)
    with pytest.raises(WarmStartKeyError):
        TrajectoryPlanner(PARAMS, ipopt_options={"ipopt.tol": 1e-7}, warm_starts=table)


def test_the_save_is_atomic(table, tmp_path, monkeypatch):
    path = table.save(tmp_path)
    before = path.read_bytes()

    def broken(handle, **arrays):
        handle.write(b"half a table")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        table.save(tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]
    assert path.read_bytes() == before


def test_a_plan_from_the_table_is_the_cold_plan(cold_plan, warm):
    plan, reference = warm.plan(START, GOAL), cold_plan
    for stage in ("min_time", "min_effort"):
        used = plan.solver_stats[stage]["warm_start"]
        assert used["converged"] and used["pose"] == [1.0, 1.5, 0.5] and used["entries"] == 4
        assert used["iterations"] < reference.solver_stats[stage]["iterations"]
        assert reference.solver_stats[stage]["warm_start"] is None
    assert plan.min_time_s == pytest.approx(reference.min_time_s, rel=1e-3)
    assert plan.cost == pytest.approx(reference.cost, rel=1e-3)


@pytest.mark.parametrize(
    "start, waypoints",
    [
        (np.array([1.1, 0.4, 0.6, 0.0, 0.0, 0.0, WHEEL]), None),  # off the grid
        (np.array([1.1, 1.4, 0.6, 0.01, 0.0, 0.0, WHEEL]), None),  # moving
        (np.array([1.1, 1.4, 0.6, 0.0, 0.0, 0.0, WHEEL + 1.0]), None),  # another wheel speed
        (START, [[0.5, 0.5]]),  # through a waypoint
    ],
)
def test_problems_the_table_does_not_cover_are_planned_cold(cold, warm, start, waypoints):
    plan, reference = warm.plan(start, GOAL, waypoints), cold.plan(start, GOAL, waypoints)
    assert plan.solver_stats["min_time"]["warm_start"] is None
    assert np.array_equal(plan.states, reference.states)
    assert np.array_equal(plan.inputs, reference.inputs)


def test_another_goal_is_planned_cold(warm):
    goal = GOAL.copy()
    goal[0] = 0.5
    assert warm.plan(START, goal).solver_stats["min_time"]["warm_start"] is None


def test_failing_entries_fall_back_to_the_cold_plan(cold_plan, table, warm_with):
    nan = {name: np.full_like(getattr(table, name), np.nan) for name in ("x", "effort_x")}
    plan = warm_with(dataclasses.replace(table, **nan)).plan(START, GOAL)
    reference = cold_plan
    stats = plan.solver_stats["min_time"]
    assert not stats["warm_start"]["converged"] and stats["attempts"] == 2
    assert not plan.solver_stats["min_effort"]["warm_start"]["converged"]
    assert np.array_equal(plan.states, reference.states)
    assert np.array_equal(plan.inputs, reference.inputs)


def test_stage_two_falls_back_alone(cold_plan, table, warm_with):
    broken = dataclasses.replace(table, effort_x=np.full_like(table.effort_x, np.nan))
    plan = warm_with(broken).plan(START, GOAL)
    reference = cold_plan
    assert plan.solver_stats["min_time"]["warm_start"]["converged"]
    assert not plan.solver_stats["min_effort"]["warm_start"]["converged"]
    assert plan.min_time_s == pytest.approx(reference.min_time_s, rel=1e-3)
    assert plan.cost == pytest.approx(reference.cost, rel=1e-3)


def test_the_entries_are_moved_onto_the_start_and_end_at_the_goal(warm, table):
    start = START.copy()
    start[6] += 0.02  # a measured wheel speed
    problem = warm._problem(start, GOAL, None, None)
    neighbours = table.neighbours(problem.start, problem.goal)
    assert sum(weight for weight, _ in neighbours) == pytest.approx(1.0)
    collocation = problem.min_time.collocation
    blend = [(w, entry.pose, entry.x, (entry.lam_x, entry.lam_g)) for w, entry in neighbours]
    for entries in (blend, [(1.0, *blend[0][1:])]):  # all four, the heaviest alone
        guess, _ = warm._blended(entries, problem.start, collocation)
        states = guess[: collocation.knots * 7].reshape(collocation.knots, 7)
        assert np.allclose(states[0], start) and np.allclose(states[-1, :6], GOAL[:6], atol=1e-6)


def test_the_corners_of_a_pose_and_their_weights():
    grid = Grid(low=(0.0, 0.0, 0.0), step=(0.5, 0.5, 0.5), counts=(3, 3, 1))
    corners = dict(grid.corners(np.array([0.6, 0.25, 0.1])))
    assert sum(corners.values()) == pytest.approx(1.0)
    at = {tuple(grid.points()[index]): weight for index, weight in corners.items()}
    assert at == pytest.approx(
        {(0.5, 0.0, 0.0): 0.4, (0.5, 0.5, 0.0): 0.4, (1.0, 0.0, 0.0): 0.1, (1.0, 0.5, 0.0): 0.1}
    )
    assert grid.corners(np.array([1.0, 0.5, 0.0])) == [(grid.nearest([1.0, 0.5, 0.0]), 1.0)]
    edge = grid.corners(np.array([1.2, 1.2, 0.2]))  # past the grid's corner, within half a step
    assert edge == [(grid.nearest([1.0, 1.0, 0.0]), 1.0)]
    assert grid.corners(np.array([1.3, 0.0, 0.0])) is None


def test_a_measured_start_and_a_float32_goal_use_the_table(cold, warm):
    """The reference policy's problem: the start's wheel speed as the sensor measured it,
    the goal as the observation's float32 reference gives it."""
    start = START.copy()
    start[6] += 0.02  # two standard deviations of REACSA's wheel-speed noise
    goal = GOAL.astype(np.float32).astype(float)
    plan, reference = warm.plan(start, goal), cold.plan(start, goal)
    used = plan.solver_stats["min_time"]["warm_start"]
    assert used["converged"] and used["pose"] == [1.0, 1.5, 0.5]
    assert plan.min_time_s == pytest.approx(reference.min_time_s, rel=1e-3)
    assert plan.cost == pytest.approx(reference.cost, rel=1e-3)


def test_table_for_finds_a_file_or_the_cache_and_builds_none(cold, table, tmp_path, monkeypatch):
    path = table.save(tmp_path)
    assert table_for(cold, path).key == table.key
    # A planner of other settings: what table_for reads of one (warm_start.Planner) and
    # a key hashes, without building its NLPs again.
    other = copy.copy(cold)
    other.settings = PlannerSettings(alpha=1.4).resolved(PARAMS)
    with pytest.raises(WarmStartKeyError):
        table_for(other, path)
    with pytest.raises(FileNotFoundError, match="ff-gym warm-starts --folder"):
        table_for(cold, tmp_path / "none.npz")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with pytest.raises(FileNotFoundError, match="build it once with `ff-gym warm-starts`"):
        table_for(cold, "cached")
    assert not (tmp_path / "cache").exists()


def test_the_reference_policy_plans_from_a_table_within_the_promise(cold, tmp_path):
    env = gym.make("FloatingPlatform-v0")
    observation, info = env.reset(seed=0)  # starts near (0.55, -1.84, -2.89)
    grid = Grid(low=(0.6, -1.9, -2.8), step=(0.5, 0.5, 0.5), counts=(1, 1, 1))
    path = build_table(cold, task_goal(PARAMS), grid).save(tmp_path)
    plans = []
    for stack in (StackConfig(), StackConfig(warm_starts=str(path))):
        policy = stack.policy(env)
        policy.reset(observation, info)
        plans.append(policy.trajectory)
    reference, plan = plans
    assert reference.solver_stats["min_time"]["warm_start"] is None
    assert plan.solver_stats["min_time"]["warm_start"]["converged"]
    assert plan.min_time_s == pytest.approx(reference.min_time_s, rel=1e-3)
    assert plan.cost == pytest.approx(reference.cost, rel=1e-3)
    assert StackConfig(warm_starts=str(path)).describe()["warm_starts"] == str(path)
    assert "warm_starts" not in StackConfig().describe()
