"""The tasks on the pymunk env: their ids, courses, success sets, waypoints, discs, velocity."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import ff_gym
from ff_gym.model import PlatformModel
from ff_gym.tasks import TASKS, SetJudge, SuccessSet, SuccessThresholds, TaskErrors
from ff_gym.tasks.course import CourseError, draw_discs, draw_waypoints
from ff_gym.tasks.obstacles import MAX_DISCS
from ff_gym.tasks.success import ROBORAN_HOLD_S

NEW_IDS = [
    "FloatingPlatformPosition-v0",
    "FloatingPlatformWaypoints-v0",
    "FloatingPlatformPoses-v0",
    "FloatingPlatformObstacles-v0",
    "FloatingPlatformVelocity-v0",
]
CLOSED = np.array([0.0] + [-1.0] * 8, dtype=np.float32)  # no wheel torque, every valve closed
WHEEL = 27.2


def both_sets(env_id):
    return tuple(gym.make(env_id).unwrapped.task.success_sets)


def test_every_task_has_one_id_and_every_id_a_task():
    assert sorted(ff_gym.TASK_IDS.values()) == sorted(TASKS)
    for env_id, task in ff_gym.TASK_IDS.items():
        assert gym.make(env_id).unwrapped.task.name == task


@pytest.mark.parametrize("env_id", NEW_IDS)
def test_gymnasium_and_sb3_checkers_pass_on_every_new_task(env_id):
    env = gym.make(env_id, success_sets=both_sets(env_id))
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(gym.make(env_id).unwrapped, warn=True)


@pytest.mark.parametrize("env_id", NEW_IDS)
def test_a_seed_draws_the_same_course_and_another_seed_another(env_id):
    env = gym.make(env_id)
    first, _ = env.reset(seed=11)
    course = env.unwrapped.course
    again, _ = env.reset(seed=11)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(course.targets, env.unwrapped.course.targets)
    np.testing.assert_array_equal(course.discs, env.unwrapped.course.discs)
    other, _ = env.reset(seed=12)
    assert not np.array_equal(first, other)


def test_waypoint_courses_keep_their_count_spacing_and_region():
    env = gym.make("FloatingPlatformPoses-v0")
    counts = set()
    for seed in range(40):
        env.reset(seed=seed)
        course, start = env.unwrapped.course, env.unwrapped._state
        points = np.vstack([start[:2], course.targets[:, :2]])
        gaps = np.hypot(*np.diff(points, axis=0).T)
        counts.add(len(course.targets))
        assert np.all((gaps >= 1.0) & (gaps <= 5.0))
        assert np.all(np.abs(course.targets[:, 0]) <= 1.8)
        assert np.all(np.abs(course.targets[:, 1]) <= 3.9)
        assert np.all(course.targets[:, 3:6] == 0.0) and np.all(course.targets[:, 6] == WHEEL)
        assert np.all(np.abs(course.targets[:, 2]) <= math.pi)
    assert counts == set(range(3, 9))


def test_disc_courses_keep_clear_of_start_goal_and_each_other():
    env = gym.make("FloatingPlatformObstacles-v0")
    radius = env.unwrapped.params.body.radius_m
    counts = set()
    for seed in range(40):
        env.reset(seed=seed)
        course, start = env.unwrapped.course, env.unwrapped._state
        discs = course.discs
        counts.add(len(discs))
        assert 1 <= len(discs) <= MAX_DISCS
        for point in (start[:2], course.targets[-1, :2]):
            edge = np.hypot(*(discs[:, :2] - point).T) - discs[:, 2]
            assert np.all(edge >= radius + 0.3 - 1e-12)
        for i in range(len(discs)):
            for j in range(i):
                gap = np.hypot(*(discs[i, :2] - discs[j, :2])) - discs[i, 2] - discs[j, 2]
                assert gap >= 2 * radius + 0.3 - 1e-12
    assert counts == set(range(1, 6))


def test_layouts_that_cannot_be_drawn_say_why():
    rng = np.random.default_rng(0)
    with pytest.raises(CourseError, match="no waypoint"):
        draw_waypoints(rng, (0.0, 0.0), 3, (5.0, 6.0), (1.0, 1.0))
    # A disc that cannot keep clear of start and goal is left out.
    assert len(draw_discs(rng, 3, (0.2, 0.3), (0.0, 0.0), (0.1, 0.0), (0.3, 0.3), 1.0, 1.0)) == 0


def test_velocity_references_stay_in_the_region_and_within_the_commanded_bounds():
    env = gym.make("FloatingPlatformVelocity-v0")
    for seed in range(10):
        env.reset(seed=seed)
        reference = env.unwrapped.course.reference
        states = reference.states
        assert np.all(np.abs(states[:, 0]) <= 1.8) and np.all(np.abs(states[:, 1]) <= 3.9)
        assert np.all(np.hypot(states[:, 3], states[:, 4]) <= 0.08 + 1e-12)
        assert np.all(np.abs(states[:, 5]) <= 0.08 + 1e-12)
        assert reference.duration_s == pytest.approx(60.0)
        # Positions are the integral of the velocities (the spline's slopes).
        step = np.diff(states[:, :2], axis=0)
        mean_velocity = (states[1:, 3:5] + states[:-1, 3:5]) / 2 * 0.1
        np.testing.assert_allclose(step, mean_velocity, atol=2e-5)
    assert env.unwrapped.max_episode_s == math.inf and env.unwrapped._end_time_s == 60.0


def test_the_waypoint_observation_shows_the_current_and_the_next_target():
    env = gym.make("FloatingPlatformWaypoints-v0", floor="flat", sensor_noise=False)
    targets = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.5, 0.0)]
    observation, info = env.reset(
        seed=0, options={"start_state": (0.0, 0.0, 0.3), "course": {"targets": targets}}
    )
    # The start lies on the first target: the first step passes it.
    assert tuple(observation[4:6]) == (0.0, 0.0)
    assert tuple(observation[11:15]) == (1.0, 0.0, 0.0, 2.0)
    observation, reward, *_, info = env.step(CLOSED)
    assert info["targets_passed"] == {"paper": 1}
    assert tuple(observation[4:6]) == (1.0, 0.0)
    assert tuple(observation[11:15]) == (1.0, 1.5, 0.0, 1.0)
    # The bonus, and the progress term restarted toward the next target: no drop of 1 m.
    assert reward == pytest.approx(env.unwrapped.reward_weights.waypoint_bonus, abs=1e-3)
    assert not info["is_success"] and info["success_sets"] == {"paper": False}


def test_a_pose_waypoint_is_passed_only_at_its_heading():
    env = gym.make("FloatingPlatformPoses-v0", floor="flat", sensor_noise=False)
    course = {"targets": [(0.0, 0.0, 1.0), (1.0, 0.0, 0.0)]}
    env.reset(seed=0, options={"start_state": (0.0, 0.0, 0.0), "course": course})
    *_, info = env.step(CLOSED)
    assert info["targets_passed"] == {"paper": 0}  # 1 rad off the waypoint's heading
    env.reset(seed=0, options={"start_state": (0.0, 0.0, 0.99), "course": course})
    *_, info = env.step(CLOSED)
    assert info["targets_passed"] == {"paper": 1}


def test_a_course_given_at_reset_is_checked():
    env = gym.make("FloatingPlatformWaypoints-v0")
    with pytest.raises(ValueError, match=r"course target .* is off the floor"):
        env.reset(options={"course": {"targets": [(9.0, 0.0, 0.0)]}})
    with pytest.raises(ValueError, match="radius must be > 0"):
        env.reset(options={"course": {"targets": [(0.0, 0.0, 0.0)], "discs": [(1, 1, 0)]}})
    with pytest.raises(ValueError, match="either course or goal_state"):
        env.reset(options={"course": {"targets": [(0, 0, 0)]}, "goal_state": (0, 0, 0)})
    with pytest.raises(ValueError, match="follows a reference"):
        gym.make("FloatingPlatformVelocity-v0").reset(options={"course": {"targets": [(0, 0, 0)]}})
    with pytest.raises(ValueError, match="draws its targets"):
        env.reset(options={"goal_state": (0.0, 0.0, 0.0)})


def test_touching_a_disc_fails_the_episode():
    env = gym.make("FloatingPlatformObstacles-v0", floor="flat", sensor_noise=False)
    radius = env.unwrapped.params.body.radius_m
    disc = (radius + 0.3 + 0.01, 0.0, 0.3)  # 1 cm ahead of the rim along +x
    course = {"targets": [(-1.5, 0.0, 0.0)], "discs": [disc]}
    _, info = env.reset(seed=0, options={"start_state": (0.0, 0.0, 0.0), "course": course})
    assert info["clearance_m"] == pytest.approx(0.01)
    push = CLOSED.copy()
    directions = PlatformModel(env.unwrapped.params).thruster_directions
    push[1:] = [1 if d[0] > 0.5 else -1 for d in directions]
    terminated = False
    while not terminated:
        _, reward, terminated, truncated, info = env.step(push)
        assert not truncated
    assert info["clearance_m"] < 0 and not info["off_floor"]
    assert reward < -env.unwrapped.reward_weights.failure_penalty + 1
    assert info["success_sets"] == {"paper": False}


def test_both_success_sets_are_judged_and_the_episode_ends_when_both_are_met():
    env = gym.make(
        "FloatingPlatform-v0", floor="flat", sensor_noise=False, success_sets=("paper", "roboran")
    )
    _, info = env.reset(seed=0, options={"start_state": (0.0, 0.0, 0.0)})
    steps, terminated = 0, False
    while not terminated:
        *_, terminated, _, info = env.step(CLOSED)
        steps += 1
        if steps == 1:
            assert info["success_sets"] == {"paper": True, "roboran": False}
            assert info["success_time_s"] == pytest.approx(0.01)
    # At rest on the goal, RoboRAN's hold of more than 100 steps of 0.1 s ends it.
    assert steps == round(ROBORAN_HOLD_S / 0.01)
    assert info["success_sets"] == {"paper": True, "roboran": True} and info["is_success"]


def test_the_first_success_set_judges_the_episode():
    env = gym.make(
        "FloatingPlatform-v0", floor="flat", sensor_noise=False, success_sets=("roboran",)
    )
    env.reset(seed=0, options={"start_state": (0.0, 0.0, 0.0)})
    *_, terminated, _, info = env.step(CLOSED)
    assert not terminated and info["success_time_s"] is None
    with pytest.raises(ValueError, match="no success set 'roboran'; it has \\['paper'\\]"):
        gym.make("FloatingPlatformStabilize-v0", success_sets=("roboran",))
    with pytest.raises(ValueError, match="names a set twice"):
        gym.make("FloatingPlatform-v0", success_sets=("paper", "paper"))


def test_the_position_task_does_not_judge_heading_and_its_reward_has_no_heading_term():
    env = gym.make("FloatingPlatformPosition-v0", floor="flat", sensor_noise=False)
    env.reset(seed=0, options={"start_state": (0.0, 0.0, 2.0)})
    *_, terminated, _, info = env.step(CLOSED)
    assert terminated and info["is_success"] and abs(info["yaw_error_rad"]) > 1.9
    goal = gym.make("FloatingPlatform-v0", floor="flat", sensor_noise=False)
    goal.reset(seed=0, options={"start_state": (0.0, 0.0, 2.0)})
    *_, terminated, _, _ = goal.step(CLOSED)
    assert not terminated


def test_a_velocity_episode_is_judged_on_the_fraction_of_steps_inside():
    env = gym.make(
        "FloatingPlatformVelocity-v0",
        floor="flat",
        sensor_noise=False,
        success_sets=("paper", "roboran"),
    )
    env.reset(seed=3)
    judges = env.unwrapped._judges
    truncated = False
    while not truncated:
        *_, terminated, truncated, info = env.step(CLOSED)
        assert not terminated
    # Idle, the platform rests while the commands move: inside only while they are small.
    for judge in judges:
        assert judge.steps == 6000 and 0 < judge.inside_steps < 0.7 * judge.steps
    assert info["success_sets"] == {"paper": False, "roboran": False}
    assert judges[1].inside_steps <= judges[0].inside_steps  # 0.01 m/s is the tighter bound


def errors(position=0.0, yaw=0.0):
    return TaskErrors(position, 0.0, yaw, 0.0)


def test_the_judge_passes_waypoints_in_order_then_holds_the_last():
    judged = SuccessSet(
        "test",
        SuccessThresholds(0.1, math.inf, math.inf, math.inf),
        hold_s=0.03,
        waypoint=SuccessThresholds(0.2, math.inf, math.inf, math.inf),
    )
    judge = SetJudge(judged, target_count=3, dt=0.01)
    assert not judge.step(errors(0.3), 0.01) and judge.target == 0
    assert judge.step(errors(0.15), 0.02) and judge.target == 1
    assert judge.step(errors(0.0), 0.03) and judge.target == 2  # one step a waypoint
    for time_s, position in ((0.04, 0.05), (0.05, 0.05), (0.06, 0.5), (0.07, 0.0), (0.08, 0.0)):
        judge.step(errors(position), time_s)
        assert not judge.succeeded  # the hold restarts at 0.06
    judge.step(errors(0.0), 0.09)
    assert judge.succeeded and judge.success_time_s == 0.09 and judge.passed_s == [0.02, 0.03]


def test_the_learning_observation_sees_the_next_target_and_the_discs_from_the_body():
    """`body_frame_extra`: a platform at (1, 2) facing +y sees the next target (1, 3) one
    metre ahead (body +x) with its heading relative to its own; a disc at (0, 2) one metre
    to its left (body +y), its radius as it is, a missing disc as zeros; two platforms at
    once."""
    params = ff_gym.params.load_platform()
    pose = np.array([[1.0, 2.0, math.pi / 2], [0.0, 0.0, 0.0]])
    waypoints = TASKS["poses"](params, None)
    extra = np.array([[1.0, 3.0, math.pi / 2 + 0.1, 2.0], [0.5, 0.0, -3.0, 0.0]])
    seen = waypoints.body_frame_extra(extra, pose)
    np.testing.assert_allclose(seen, [[1.0, 0.0, 0.1, 2.0], [0.5, 0.0, -3.0, 0.0]], atol=1e-12)
    obstacles = TASKS["obstacles"](params, None)
    discs = np.zeros((2, 3 * MAX_DISCS))
    discs[:, :3] = (0.0, 2.0, 0.3)
    seen = obstacles.body_frame_extra(discs, pose).reshape(2, MAX_DISCS, 3)
    np.testing.assert_allclose(seen[0, 0], (0.0, 1.0, 0.3), atol=1e-12)
    np.testing.assert_allclose(seen[1, 0], (0.0, 2.0, 0.3), atol=1e-12)
    assert not seen[:, 1:].any()
    goal = TASKS["goal"](params, None)
    assert goal.body_frame_extra(np.zeros((2, 0)), pose).shape == (2, 0)
