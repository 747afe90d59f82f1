"""The two-stage collocation planner: defects, forward simulation, bounds, errors, files."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from baselines.planner import (
    GoalOffFloorError,
    InfeasibleBoundsError,
    PlannerSettings,
    PlanningError,
    SolverError,
    TrajectoryPlanner,
    cached_planner,
    plan_trajectory,
)
from baselines.trajectory import Trajectory, TrajectoryError
from ff_gym.model import PlatformModel
from ff_gym.params import load_platform

PARAMS = load_platform()
MODEL = PlatformModel(PARAMS)
WHEEL = PARAMS.wheel.start_speed_rad_s
GOAL = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, WHEEL])
STARTS = [
    np.array([1.5, -3.0, 2.5, 0.0, 0.0, 0.0, WHEEL]),
    np.array([-2.0, 4.0, -3.1, 0.0, 0.0, 0.0, WHEEL]),
]


@pytest.fixture(scope="module")
def planner():
    return cached_planner(PARAMS, PlannerSettings())


@pytest.fixture(scope="module", params=range(len(STARTS)))
def plan(request, planner):
    return planner.plan(STARTS[request.param], GOAL)


def hermite_simpson_defects(trajectory: Trajectory) -> np.ndarray:
    """The paper's eq. 4 defects, recomputed here with numpy and the model."""
    x, u, t = trajectory.states, trajectory.inputs, trajectory.times
    f = np.array([MODEL.f(xk, uk) for xk, uk in zip(x, u)])
    defects = []
    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        x_mid = (x[k] + x[k + 1]) / 2 + h / 8 * (f[k] - f[k + 1])
        f_mid = MODEL.f(x_mid, (u[k] + u[k + 1]) / 2)
        defects.append(x[k + 1] - x[k] - h / 6 * (f[k] + 4 * f_mid + f[k + 1]))
    return np.array(defects)


def test_plan_satisfies_the_hermite_simpson_defects(plan):
    assert plan.knots == 100
    assert np.max(np.abs(hermite_simpson_defects(plan))) <= 1e-6


def test_plan_simulated_forward_with_its_own_inputs_ends_at_the_goal(plan):
    result = solve_ivp(
        lambda t, x: MODEL.f(x, plan.input_at(t)),
        (0.0, plan.duration_s),
        plan.states[0],
        max_step=0.05,
        rtol=1e-10,
        atol=1e-10,
    )
    final = result.y[:, -1]
    goal = plan.states[-1]
    assert np.hypot(*(final[:2] - goal[:2])) < 0.01
    assert abs(final[2] - goal[2]) < 0.01
    assert np.hypot(*final[3:5]) < 2e-3 and abs(final[5]) < 2e-3
    assert abs(final[6] - goal[6]) < 0.05
    assert math.isclose(math.cos(goal[2]), 1.0) and np.allclose(goal[:2], 0.0, atol=1e-9)


def test_plan_respects_its_bounds_and_time_scaling(plan):
    settings = PlannerSettings(**plan.settings)
    thrust = plan.inputs[:, 1:]
    assert thrust.min() >= 0.0 and thrust.max() <= settings.thrust_max_n
    assert np.abs(plan.inputs[:, 0]).max() <= settings.wheel_torque_limit_nm
    assert np.abs(plan.states[:, 3:5]).max() <= settings.max_speed_m_s + 1e-6
    assert np.abs(plan.states[:, 5]).max() <= settings.max_yaw_rate_rad_s + 1e-6
    wheel = plan.states[:, 6]
    assert settings.wheel_speed_min_rad_s - 1e-6 <= wheel.min()
    assert wheel.max() <= settings.wheel_speed_max_rad_s + 1e-6
    assert plan.duration_s == pytest.approx(settings.alpha * plan.min_time_s, rel=1e-9)
    assert (
        plan.solver_stats["min_time"]["converged"] and plan.solver_stats["min_effort"]["converged"]
    )


def test_time_optimal_stage_is_bang_bang(planner):
    fastest = planner.plan_min_time(STARTS[0], GOAL)
    thrust = fastest.inputs[:, 1:]
    at_a_bound = (thrust < 0.05 * 10.0) | (thrust > 0.95 * 10.0)
    assert np.mean(at_a_bound) > 0.8
    # Full thrust while speeding up to the speed limit and braking from it at the end.
    assert np.all(thrust[:3].max(axis=1) > 9.5) and np.all(thrust[-3:].max(axis=1) > 9.5)
    # Stage two is smooth instead: many intermediate thrust values.
    slower = planner.plan(STARTS[0], GOAL)
    assert slower.min_time_s == pytest.approx(fastest.duration_s)
    assert np.mean((slower.inputs[:, 1:] > 0.5) & (slower.inputs[:, 1:] < 9.5)) > 0.1


def test_min_time_regularization_barely_changes_the_minimum_time():
    loose = PlannerSettings(knots=40)
    exact = TrajectoryPlanner(PARAMS, PlannerSettings(knots=40, min_time_regularization_s=0.0))
    regularized = cached_planner(PARAMS, loose).plan_min_time(STARTS[0], GOAL).duration_s
    assert regularized == pytest.approx(exact.plan_min_time(STARTS[0], GOAL).duration_s, rel=0.01)


def test_interpolation_matches_the_knots_and_the_cubic(plan):
    for k in (0, 17, 99):
        assert np.allclose(plan.state_at(plan.times[k]), plan.states[k], atol=1e-12)
        assert np.allclose(plan.input_at(plan.times[k]), plan.inputs[k], atol=1e-12)
    # The cubic's slope at a knot is the model's f there: central difference.
    t, dt = plan.times[40], 1e-6
    slope = (plan.state_at(t + dt) - plan.state_at(t - dt)) / (2 * dt)
    assert np.allclose(slope, plan.state_derivatives[40], atol=1e-5)
    middle = (plan.times[40] + plan.times[41]) / 2
    assert np.allclose(plan.input_at(middle), (plan.inputs[40] + plan.inputs[41]) / 2)
    after = plan.state_at(plan.duration_s + 5.0)
    assert np.allclose(after[3:6], 0.0) and np.allclose(after[:3], plan.states[-1, :3])
    assert not np.any(plan.input_at(plan.duration_s + 1.0))


def test_save_load_and_resolve_from_the_recorded_settings(tmp_path, plan):
    loaded = Trajectory.load(plan.save(tmp_path / "plan.npz"))
    for name in ("times", "states", "inputs", "state_derivatives"):
        assert np.array_equal(getattr(loaded, name), getattr(plan, name))
    assert loaded.settings == plan.settings and loaded.min_time_s == plan.min_time_s
    again = plan_trajectory(
        plan.states[0], plan.states[-1], PARAMS, PlannerSettings(**plan.settings)
    )
    assert np.allclose(again.states, plan.states, atol=1e-6)


def test_goal_yaw_is_reached_the_short_way_round(planner):
    start = np.array([0.5, 0.5, 3.0, 0.0, 0.0, 0.0, WHEEL])
    goal = np.array([0.0, 0.0, -3.0, 0.0, 0.0, 0.0, WHEEL])
    plan = planner.plan(start, goal)
    assert plan.states[-1, 2] == pytest.approx(3.0 + (2 * math.pi - 6.0))
    assert np.ptp(plan.states[:, 2]) < 0.3


@pytest.mark.parametrize(
    ("start", "goal", "error", "message"),
    [
        ([0, 0, 0, 0, 0, 0, WHEEL], [3.0, 0, 0, 0, 0, 0, WHEEL], GoalOffFloorError, "goal x"),
        ([0, 4.5, 0, 0, 0, 0, WHEEL], [0] * 6 + [WHEEL], GoalOffFloorError, "start y"),
        ([0, 0, 0, 0.5, 0, 0, WHEEL], [1] + [0] * 5 + [WHEEL], InfeasibleBoundsError, "xdot"),
        ([0, 0, 0, 0, 0, 0, 60.0], [1] + [0] * 5 + [WHEEL], InfeasibleBoundsError, "omega_rw"),
        ([0, 0, math.nan, 0, 0, 0, WHEEL], [0] * 7, PlanningError, "theta"),
        ([0, 0, 0], [0] * 7, PlanningError, "shape"),
    ],
)
def test_unsolvable_problems_raise_their_error(planner, start, goal, error, message):
    with pytest.raises(error, match=message):
        planner.plan(start, goal)


def test_contradicting_settings_raise():
    with pytest.raises(InfeasibleBoundsError, match="wheel_speed_min_rad_s"):
        TrajectoryPlanner(
            PARAMS, PlannerSettings(wheel_speed_min_rad_s=40.0, wheel_speed_max_rad_s=30.0)
        )
    with pytest.raises(InfeasibleBoundsError, match="nominal thrust"):
        TrajectoryPlanner(PARAMS, PlannerSettings(thrust_max_n=12.0))
    with pytest.raises(InfeasibleBoundsError, match="within the floor"):
        TrajectoryPlanner(PARAMS, PlannerSettings(position_bounds_m=(3.0, 4.0)))
    with pytest.raises(InfeasibleBoundsError, match="alpha"):
        PlannerSettings(alpha=0.5)
    with pytest.raises(InfeasibleBoundsError, match="knots"):
        PlannerSettings(knots=2)


def test_unconverged_solver_raises_and_returns_nothing():
    planner = TrajectoryPlanner(PARAMS, PlannerSettings(knots=20, max_iterations=3))
    with pytest.raises(SolverError, match="did not converge"):
        planner.plan([1.0, 1.0, 0, 0, 0, 0, WHEEL], [0] * 6 + [WHEEL])


def test_malformed_trajectories_raise(tmp_path):
    n = 5
    good = dict(
        times=np.linspace(0, 1, n),
        states=np.zeros((n, 7)),
        inputs=np.zeros((n, 9)),
        state_derivatives=np.zeros((n, 7)),
    )
    with pytest.raises(TrajectoryError, match="states"):
        Trajectory(**{**good, "states": np.zeros((n, 6))})
    with pytest.raises(TrajectoryError, match="increase"):
        Trajectory(**{**good, "times": np.array([0, 1, 1, 2, 3.0])})
    with pytest.raises(TrajectoryError, match="finite"):
        Trajectory(**{**good, "inputs": np.full((n, 9), np.nan)})
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"not a trajectory")
    with pytest.raises(TrajectoryError, match="cannot read"):
        Trajectory.load(broken)
