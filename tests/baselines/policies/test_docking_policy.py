"""The reference stack on the docking task (`baselines.policies.docking`): the geometry of its
approach, the target's prediction, the joined plan, replanning to a moved goal, and one
seeded episode flown from the start to the capture and into the stack's hold, on the real
planner (IPOPT) and the pymunk plant."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import ff_gym  # noqa: F401  (registers the ids)
from baselines.control.rest_hold import RestHoldSettings
from baselines.planning.planner import PlannerSettings, TrajectoryPlanner
from baselines.planning.trajectory import TrajectoryError
from baselines.policies import load_policy
from baselines.policies.docking import (
    DockingPolicy,
    DockingSettings,
    StackHold,
    closing_schedule,
    final_approach,
    on_axis,
    predicted,
)
from baselines.policies.reference import ReferencePolicy
from ff_gym.model import PlatformModel
from ff_gym.params import PLATFORMS_DIR, load_platform
from ff_gym.tasks.docking import PROBE_OVERRIDES, DockTask, docked_pose

PLATFORM = load_platform(None, PROBE_OVERRIDES)
TASK = DockTask.for_platform(PLATFORM)
TURNING = np.array([0.8, -0.4, 0.6, 0.01, -0.015, 0.03])  # x, y, yaw, rates of a target


def probe_tip(state: np.ndarray) -> np.ndarray:
    x, y, yaw = state[:3]
    px, py = TASK.probe.position_m
    return np.array(
        [x + math.cos(yaw) * px - math.sin(yaw) * py, y + math.sin(yaw) * px + math.cos(yaw) * py]
    )


def mouth_and_axis(target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mx, my = TASK.receptacle.position_m
    yaw = target[2]
    mouth = target[:2] + np.array(
        [
            math.cos(yaw) * mx - math.sin(yaw) * my,
            math.sin(yaw) * mx + math.cos(yaw) * my,
        ]
    )
    axis = yaw + TASK.receptacle.axis_rad
    return mouth, np.array([math.cos(axis), math.sin(axis)])


def test_on_axis_puts_the_probe_tip_out_of_the_mouth_on_the_axis_facing_it():
    state = on_axis(TURNING, TASK.receptacle, TASK.probe, 0.3, 0.0, 20.0)
    mouth, axis = mouth_and_axis(TURNING)
    assert probe_tip(state) == pytest.approx(mouth + 0.3 * axis, abs=1e-12)
    probe_axis = state[2] + TASK.probe.axis_rad
    assert np.dot([math.cos(probe_axis), math.sin(probe_axis)], axis) == pytest.approx(-1.0)
    assert state[5] == TURNING[5] and state[6] == 20.0
    assert on_axis(TURNING, TASK.receptacle, TASK.probe, -0.005, 0.0, 0.0)[:3] == pytest.approx(
        docked_pose(TURNING, TASK.receptacle, TASK.probe)
    )


def test_on_axis_velocity_is_the_derivative_of_its_pose_along_the_prediction():
    """Moving with the turning target and closing at 2 cm/s: the state's rates are the
    pose's time derivative (central differences)."""
    acceleration = np.array([0.004, -0.003])
    h = 1e-4

    def pose(t: float) -> np.ndarray:
        there = predicted(TURNING, t, acceleration)
        return on_axis(there, TASK.receptacle, TASK.probe, 0.3 - 0.02 * t, -0.02, 0.0)

    rates = (pose(1.0 + h)[:3] - pose(1.0 - h)[:3]) / (2 * h)
    assert pose(1.0)[3:6] == pytest.approx(rates, abs=1e-7)


def test_the_prediction_moves_the_target_at_its_rates_and_acceleration():
    acceleration = np.array([0.004, -0.003])
    later = predicted(TURNING, 10.0, acceleration)
    assert later[:2] == pytest.approx(TURNING[:2] + 10.0 * TURNING[3:5] + 50.0 * acceleration)
    assert later[2] == pytest.approx(TURNING[2] + 10.0 * TURNING[5])
    assert later[3:5] == pytest.approx(TURNING[3:5] + 10.0 * acceleration)
    assert predicted(TURNING, 10.0)[3:] == pytest.approx(TURNING[3:])


def test_the_closing_schedule_is_fast_then_slow_to_past_the_mouth():
    settings = DockingSettings()
    corners, outs = closing_schedule(0.2, settings)
    fast_s = (0.2 - settings.contact_m) / settings.closing_speed_m_s
    slow_s = (settings.contact_m + settings.past_m) / settings.contact_speed_m_s
    assert corners == pytest.approx([0.0, fast_s, fast_s + slow_s])
    assert outs == pytest.approx([0.2, settings.contact_m, -settings.past_m])
    corners, outs = closing_schedule(0.01, settings)  # already inside the slow stretch
    assert corners == pytest.approx([0.0, (0.01 + settings.past_m) / settings.contact_speed_m_s])
    assert outs == pytest.approx([0.01, -settings.past_m])


def test_the_final_approach_follows_its_schedule_along_the_moving_axis_and_stays_there():
    settings = DockingSettings()
    model = PlatformModel(PLATFORM)
    plan = final_approach(
        TURNING, 0.0, TASK.receptacle, TASK.probe, 0.2, settings, 20.0, model, 0.0
    )
    corners, outs = closing_schedule(0.2, settings)
    for t in (0.0, corners[1] / 2, corners[1], (corners[1] + corners[2]) / 2, corners[2] + 5.0):
        out = np.interp(t, corners, outs)
        mouth, axis = mouth_and_axis(predicted(TURNING, t))
        assert probe_tip(plan.state_at(t)) == pytest.approx(mouth + out * axis, abs=2e-4), t


@pytest.mark.parametrize("turns", [-2, 1])
def test_the_final_approach_starts_on_the_yaw_branch_it_is_given(turns):
    """Joined to a plan whose yaw is a turn or two away, the approach's yaw continues it
    (a 2 pi jump between knots would be a spinning reference)."""
    model = PlatformModel(PLATFORM)
    docked_yaw = docked_pose(TURNING, TASK.receptacle, TASK.probe)[2]
    near = docked_yaw + 2 * math.pi * turns + 0.3
    plan = final_approach(
        TURNING, 0.0, TASK.receptacle, TASK.probe, 0.1, DockingSettings(), 20.0, model, near
    )
    assert abs(plan.states[0, 2] - near) < math.pi
    assert np.all(np.abs(np.diff(plan.states[:, 2])) < 0.1)


def test_a_plan_then_another_is_one_plan_from_the_first_ones_end():
    """The final approach, then another from where it ends: one plan; a plan that starts
    elsewhere is refused."""
    model, settings = PlatformModel(PLATFORM), DockingSettings()
    first = final_approach(
        TURNING, 0.0, TASK.receptacle, TASK.probe, 0.1, settings, 20.0, model, 0.0
    )
    end_yaw = first.states[-1, 2]
    second = final_approach(
        TURNING,
        first.duration_s,
        TASK.receptacle,
        TASK.probe,
        -settings.past_m,
        settings,
        20.0,
        model,
        end_yaw,
    )
    joined = first.then(second)
    assert joined.duration_s == pytest.approx(first.duration_s + second.duration_s)
    assert joined.knots == first.knots + second.knots - 1
    assert joined.state_at(first.duration_s + 3.0) == pytest.approx(second.state_at(3.0))
    assert joined.state_at(1.0) == pytest.approx(first.state_at(1.0))
    with pytest.raises(TrajectoryError, match="away from this plan's end"):
        first.then(first)


def test_a_replan_to_a_moved_goal_arrives_there_when_the_plan_did():
    planner = TrajectoryPlanner(PLATFORM, PlannerSettings(knots=40))
    start = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 20.0])
    goal = np.array([0.8, 0.3, 0.4, 0.0, 0.0, 0.0, 20.0])
    plan = planner.plan(start, goal)
    moved = goal + np.array([0.05, -0.04, 0.02 + 2 * math.pi, 0.01, 0.0, 0.0, 0.0])
    again = planner.replan(plan, 2.0, plan.state_at(2.0), goal_state=moved)
    assert again.duration_s == pytest.approx(plan.duration_s - 2.0)
    expected = moved.copy()
    expected[2] -= 2 * math.pi  # the moved goal's yaw on the plan's branch
    assert again.states[-1] == pytest.approx(expected, abs=1e-6)
    assert planner.replan(plan, 2.0, plan.state_at(2.0)).states[-1] == pytest.approx(goal, abs=1e-6)


def test_the_hold_starts_at_the_stacks_motion_and_decides_at_once():
    """`StackHold` reset at a capture's rates: its estimate holds them at the stack's centre
    and its first call decides the slot (valves to brake the stack's 5 cm/s)."""
    env = gym.make("FloatingPlatformDock-v0")
    policy = load_policy("reference:mpc", env)
    observation, _ = env.reset(seed=2)
    frame, hold = policy._frame, policy._hold
    rates = frame.rates(np.array([*observation[:3], 0.05, 0.0, 0.0]))
    hold.reset(frame.measurement(observation), rates=rates)
    assert hold.estimator.state[3:6] == pytest.approx(rates)
    action = hold(frame.measurement(observation))
    assert env.unwrapped.action_form.decode(action)[1] != (False,) * 8
    json.dumps(policy.describe())  # the settings, the hold's included, are JSON


def test_the_plain_reference_policy_leaves_the_moving_port_to_the_docking_policy():
    env = gym.make("FloatingPlatformDock-v0")
    observation, info = env.reset(seed=2)
    assert isinstance(load_policy("reference:mpc", env), DockingPolicy)
    with pytest.raises(ValueError, match="DockingPolicy"):
        ReferencePolicy(env).reset(observation, info)
    plan = final_approach(
        TURNING,
        0.0,
        TASK.receptacle,
        TASK.probe,
        0.1,
        DockingSettings(),
        20.0,
        PlatformModel(PLATFORM),
        0.0,
    )
    with pytest.raises(ValueError, match="follows no given trajectory"):
        load_policy("reference", env, trajectory=plan)


def test_the_stack_captures_the_drifting_target_inside_the_envelope_then_holds_the_stack():
    """Seed 2 of the dock task with the MPC follower: planned, replanned once a second,
    captured, and the latched pair held at rest for the task's 10 s (its success)."""
    env = gym.make("FloatingPlatformDock-v0")
    policy = load_policy("reference:mpc", env)
    observation, info = env.reset(seed=2)
    policy.reset(observation, info)
    course = env.unwrapped.course
    captured_s, terminated, truncated = None, False, False
    while not (terminated or truncated):
        observation, _, terminated, truncated, info = env.step(policy(observation))
        if captured_s is None and course.live.get("capture") is not None:
            captured_s = info["time_s"]
    assert terminated and info["is_success"], info["docking"]
    assert info["success_time_s"] - captured_s < 15.0  # 10 s at rest, after the braking
    capture = course.live["capture"]
    envelope = TASK.target.capture
    assert capture["captured"] and capture["lateral_m"] <= envelope.lateral_m
    assert capture["closing_speed_m_s"] <= envelope.closing_speed_m_s
    stats = policy.episode_stats()
    assert stats["replanning"].solves >= 3
    assert stats["replanning"].fallbacks < stats["replanning"].solves
    assert policy.estimator.params.body.mass_kg == pytest.approx(
        PLATFORM.body.mass_kg + TASK.target.mass_kg
    )  # the hold's: the latched pair's


def test_a_first_plan_that_fails_holds_the_platform_until_a_plan_works():
    """Seed 9 draws the target so near the floor's edge that the standoff lies past the
    planner's bounds at the start: the stack holds, then plans once the target's way
    brings the standoff back (a renewal's plan of its own time)."""
    env = gym.make("FloatingPlatformDock-v0")
    policy = load_policy("reference:mpc", env)
    observation, info = env.reset(seed=9)
    policy.reset(observation, info)
    assert policy._approach_plan is None and policy.replanning.fallbacks == 1
    start = np.array(observation[:2])
    for _ in range(200):
        observation, *_ = env.step(policy(observation))
        if policy._approach_plan is not None:
            break
    assert policy._approach_plan is not None
    assert np.hypot(*(observation[:2] - start)) < 0.05  # it held while it waited


def test_a_target_coming_to_where_the_platform_is_drops_its_last_disc_not_the_plan():
    """The target (at the origin, its mouth facing -x) drifts 2 cm/s along +y; the
    platform waits at (-0.5, 0.9) m, clear of it now but within the margin of where it
    will be in 30 s. The disc there would hold for the whole plan and make it infeasible:
    it is dropped, the earlier one kept, and the planner plans from there."""
    env = gym.make("FloatingPlatformDock-v0")
    policy = load_policy("reference:mpc", env)
    policy._acceleration, policy._wheel_rad_s = np.zeros(2), PLATFORM.wheel.rated_speed_rad_s / 2
    target = np.array([0.0, 0.0, 0.0, 0.0, 0.02, 0.0])
    start = np.array([-0.5, 0.9, 0.0, 0.0, 0.0, 0.0, policy._wheel_rad_s])
    goal, discs = policy._standoff(target, 30.0, start[:2])
    margin_m = policy.settings.planner.obstacle_margin_m
    clear_m = TASK.target.radius_m + PLATFORM.body.radius_m + margin_m
    end = predicted(target, 30.0, np.zeros(2))[:2]
    assert np.hypot(*(end - start[:2])) <= clear_m  # the case: the start in the end's margin
    assert len(discs) == 1 and np.allclose(discs[0, :2], [0.0, 0.2])
    assert np.hypot(*(discs[0, :2] - start[:2])) > clear_m
    plan = policy.planner.plan(start, goal, obstacles=discs)
    assert np.allclose(plan.states[-1, :2], goal[:2], atol=1e-6)


def test_the_hold_goes_on_from_the_valves_the_approach_left_under_timing_limits():
    """DFKI's limits: a valve once open stays open a slot at least, once closed stays
    closed two slots. The approach opens valve 0 for a slot, then closes it; the hold
    that takes over must neither reopen it at once nor forget a command in flight."""
    platform = load_platform(PLATFORMS_DIR / "reacsa_dfki.toml", PROBE_OVERRIDES)
    env = gym.make("FloatingPlatform-v0", platform=platform)
    approach = ReferencePolicy(env)
    observation, info = env.reset(seed=0)
    approach.reset(observation, info)
    loop = approach.estimator_loop
    opened = (True,) + (False,) * (platform.thrusters.count - 1)
    for valves in (opened, (False,) * platform.thrusters.count):  # two slots
        for step in range(platform.rates.steps_per_valve_slot):
            loop.observe(observation)
            loop.commanded(0.0, valves if step == 0 else None)
    hold = StackHold(env, platform, RestHoldSettings())
    hold.reset(observation)
    assert hold._planned.bounds()[1][0]  # closed long enough to open: the default start
    hold.continue_valves(loop)
    must_open, may_open = hold._planned.bounds()
    assert not may_open[0] and may_open[1:].all() and not must_open.any()
    assert np.array_equal(hold._loop.commanded_input, loop.commanded_input)
