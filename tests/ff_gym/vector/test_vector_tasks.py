"""Every task on the batched simulator held against the pymunk env.

For each task, platforms with their own starts and courses (drawn, or given with the
``course`` option) step the same actions on both backends, noise off: the same states
(within 1e-11 m and rad, the bound of test_vector.py), rewards (1e-9), the same step ends
each episode the same way, the same observations (the task's extra entries included) and
the same ``success_sets``, ``targets_passed``, ``clearance_m``, ``is_success`` and
``success_time_s``, step by step. The events the tasks are about happen in these runs and
are asserted: waypoints passed (each set at its own threshold) with their bonus, a disc
touched, RoboRAN's hold met, a velocity fraction judged.

Drawn courses: the batched reset draws, after the starts, the first samples (num_envs x
4 normals) and then each platform's course from the vector env's generator; a pymunk env
given a generator in that state (``env.unwrapped.np_random``) and reset without a seed
draws the same course (noise off, a start given: it draws nothing else), so the pymunk
twins of one batch share one generator, reset in platform order.
"""

import itertools
import math
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import (
    check_reset_options,
    check_reset_return_type,
    check_reset_seed_determinism,
)
from gymnasium.utils.passive_env_checker import (
    check_action_space,
    check_observation_space,
    data_shares_objects,
)
from gymnasium.vector.utils import batch_space

import ff_gym
from ff_gym.env import RewardWeights
from ff_gym.floor import random_heightmap
from ff_gym.params import load_platform
from ff_gym.tasks.success import ROBORAN_HOLD_S
from ff_gym.vector import FloatingPlatformVectorEnv
from ff_gym.vector.env import platform_info
from ff_gym.vector.learning import LearningVectorEnv
from ff_gym.wrappers import make_learning_env

PARAMS = load_platform()
BOUND = 1e-11
FLOOR = random_heightmap(PARAMS.floor, np.random.default_rng(42))
QUIET = {"sensor_noise": False, "floor": "flat"}
IDS = {task: env_id for env_id, task in ff_gym.TASK_IDS.items()}
BATCHED_IDS = [i for i, task in ff_gym.TASK_IDS.items() if task not in ff_gym.UNBATCHED_TASKS]
CLOSED = np.array([0.0] + [-1.0] * 8, dtype=np.float32)  # no torque, every valve closed
PUSH_X = CLOSED.copy()
PUSH_X[[4, 7]] = 1.0  # valves 3 and 6: body +x, their torques cancel


def quiet_for(max_episode_s: float) -> dict:
    """`QUIET` with a time limit (s)."""
    return {**QUIET, "max_episode_s": max_episode_s}


def task_kwargs(task: str) -> tuple[str, dict[str, Any]]:
    """The Gymnasium id of `task` and the constructor arguments that judge every success
    set it has."""
    env_id = IDS[task]
    return env_id, {"success_sets": tuple(gym.make(env_id).unwrapped.task.success_sets)}


def random_actions(seed: int, shape: tuple[int, int], duty: float) -> np.ndarray:
    """Continuous actions (steps, platforms, 9): a uniform wheel torque, each valve open
    with probability `duty`."""
    rng = np.random.default_rng(seed)
    actions = np.where(rng.random((*shape, 9)) < duty, 1.0, -1.0).astype(np.float32)
    actions[..., 0] = rng.uniform(-1, 1, shape)
    return actions


class Run(NamedTuple):
    """One platform's first episode, step by step."""

    course: Any  # the course the reset drew or was given (`ff_gym.tasks.Course`)
    first: np.ndarray  # the reset's observation
    observations: list  # after each step (the last: before any autoreset)
    rewards: list
    ends: list  # (terminated, truncated) after each step
    infos: list  # after each step: this platform's entries


def batched_runs(
    envs: FloatingPlatformVectorEnv, seed: int, options: dict, actions: np.ndarray
) -> list[Run]:
    """Each platform's first episode of `envs` reset with `seed` and `options`, stepped
    with `actions` (steps, num_envs, 9) until every one has ended (or the actions end)."""
    first, _ = envs.reset(seed=seed, options=options)
    courses = envs.unwrapped.simulation.courses.courses
    runs = [Run(courses[env], first[env], [], [], [], []) for env in range(envs.num_envs)]
    done = np.zeros(envs.num_envs, dtype=bool)
    for action in actions:
        observation, reward, terminated, truncated, info = envs.step(action)
        ended = terminated | truncated
        for env in np.flatnonzero(~done):
            run = runs[env]
            run.observations.append(info["final_obs"][env] if ended[env] else observation[env])
            run.rewards.append(reward[env])
            run.ends.append((bool(terminated[env]), bool(truncated[env])))
            run.infos.append(platform_info(info, env))
        done |= ended
        if done.all():
            break
    return runs


def pymunk_runs(
    env_id: str, kwargs: dict, seed: int, options: list[dict], actions: np.ndarray
) -> tuple[list[Run], list[gym.Env]]:
    """The pymunk twins of `batched_runs` (one env per platform, `options` each), their
    courses drawn as the batch draws them (see the module docstring)."""
    rng = np.random.default_rng(seed)
    rng.standard_normal((len(options), 4))  # the batched reset's first samples
    envs, runs = [], []
    for platform_options in options:
        env = gym.make(env_id, **kwargs)
        env.unwrapped.np_random = rng
        first, _ = env.reset(options=platform_options)
        envs.append(env)
        runs.append(Run(env.unwrapped.course, first, [], [], [], []))
    for env, run, platform_actions in zip(envs, runs, np.swapaxes(actions, 0, 1)):
        for action in platform_actions:
            observation, reward, terminated, truncated, info = env.step(action)
            run.observations.append(observation)
            run.rewards.append(reward)
            run.ends.append((terminated, truncated))
            run.infos.append(info)
            if terminated or truncated:
                break
    return runs, envs


def column(run: Run, key: str) -> Any:
    """`key` of every step's info: an array, or {set name: array}."""
    if isinstance(run.infos[0][key], dict):
        return {
            name: np.array([info[key][name] for info in run.infos]) for name in run.infos[0][key]
        }
    values = [np.nan if info[key] is None else info[key] for info in run.infos]
    return np.array(values, dtype=float if key in ("success_time_s", "clearance_m") else None)


def assert_same_runs(batched: list[Run], pymunk: list[Run]) -> None:
    """The same episodes, step by step (see the module docstring)."""
    for env, (b, p) in enumerate(zip(batched, pymunk)):
        message = f"platform {env}"
        np.testing.assert_array_equal(b.course.targets, p.course.targets, err_msg=message)
        np.testing.assert_array_equal(b.course.discs, p.course.discs, err_msg=message)
        np.testing.assert_allclose(b.first, p.first, rtol=0, atol=BOUND, err_msg=message)
        assert len(b.ends) == len(p.ends) and b.ends == p.ends, message
        np.testing.assert_allclose(b.observations, p.observations, rtol=0, atol=BOUND)
        np.testing.assert_allclose(b.rewards, p.rewards, rtol=0, atol=1e-9, err_msg=message)
        for key in ("state", "clearance_m", "success_time_s", "position_error_m"):
            np.testing.assert_allclose(column(b, key), column(p, key), rtol=0, atol=BOUND)
        for key in ("success_sets", "targets_passed"):
            expected = column(p, key)
            assert list(column(b, key)) == list(expected), key
            for name, values in column(b, key).items():
                np.testing.assert_array_equal(values, expected[name], err_msg=f"{key} {name}")
        for key in ("is_success", "off_floor"):
            np.testing.assert_array_equal(column(b, key), column(p, key), err_msg=key)


def compare(
    task: str,
    starts: list,
    actions: np.ndarray,
    seed: int = 0,
    kwargs: dict | None = None,
    courses: list | None = None,
) -> tuple[list[Run], list[gym.Env]]:
    """`task` (constructor arguments `kwargs`, default `QUIET`) on both backends from
    `starts` (one a platform), on `courses` (one a platform; None: drawn) with `actions`.
    Asserts the same runs; returns the batched runs and the pymunk envs."""
    env_id, task_arguments = task_kwargs(task)
    kwargs = {**task_arguments, **(QUIET if kwargs is None else kwargs)}
    envs = gym.make_vec(env_id, len(starts), vectorization_mode="vector_entry_point", **kwargs)
    given = {} if courses is None else {"course": courses}
    batched = batched_runs(envs, seed, {"start_state": starts, **given}, actions)
    per_platform = [
        {"start_state": start, **({} if courses is None else {"course": courses[env]})}
        for env, start in enumerate(starts)
    ]
    pymunk, pymunk_envs = pymunk_runs(env_id, kwargs, seed, per_platform, actions)
    assert_same_runs(batched, pymunk)
    return batched, pymunk_envs


STARTS = {
    "goal": [(0.3, -1.0, 0.4), (-0.8, 2.0, -2.5), (1.2, 0.5, 3.0)],
    "stabilize": [(0.0, 0.0, 0.0), (0.1, -0.2, 0.3), (0.0, 0.0, 0.0)],
    "tracking": [(-1.1, 0.0, 0.0), (-1.0, 0.1, 0.2), (-1.1, 0.0, 0.0)],
    "velocity": [(0.0, 0.0, 0.5), (0.0, 0.0, -2.0), (0.0, 0.0, 3.0)],
}
STARTS |= {"position": STARTS["goal"], "waypoints": STARTS["goal"], "poses": STARTS["goal"]}
STARTS |= {"obstacles": STARTS["goal"], "hold": STARTS["stabilize"]}


@pytest.mark.parametrize("task", [ff_gym.TASK_IDS[env_id] for env_id in BATCHED_IDS])
def test_every_task_runs_batched_as_on_pymunk(task):
    """Drawn courses, random inputs for 12 s on an uneven floor with valve delay, thrust
    decay and wheel friction, every reward term priced: every episode the same on both
    backends (the obstacle task's discs and the waypoint tasks' targets included)."""
    kwargs = {"sensor_noise": False, "floor": FLOOR, "max_episode_s": 12.0}
    kwargs |= {"valve_delay_s": 0.025, "thrust_decay": True, "wheel_friction": True}
    kwargs["reward_weights"] = RewardWeights(
        overspeed_per_m=1.0,
        wheel_band_per_s=0.5,
        wheel_band_low_fraction=0.48,  # a band that random torques leave
        wheel_band_high_fraction=0.52,
    )
    actions = random_actions(7, (1200, 3), duty=0.3)
    batched, _ = compare(task, STARTS[task], actions, seed=11, kwargs=kwargs)
    moved = np.ptp(column(batched[0], "state")[:, :2], axis=0).max()
    assert moved > 0.05  # the inputs moved the platform


def test_waypoints_are_passed_with_their_bonus_each_set_at_its_own_threshold():
    """From its first target, pushed along +x through the next (0.5 m on): the first
    step passes target 0; RoboRAN's set (0.10 m) passes target 1 before the paper's
    (0.05 m), and each set is judged against its own target meanwhile; the observation
    shows the next target and the count after it; each pass pays the bonus."""
    steps = 600
    course = {"targets": [(0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (1.5, 0.0, 0.0)]}
    pose_course = {"targets": [(0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (1.5, 0.0, 1.0)]}
    actions = np.stack([np.tile(PUSH_X, (steps, 1)), np.tile(CLOSED, (steps, 1))], axis=1)
    for task, given in (("waypoints", course), ("poses", pose_course)):
        batched, _ = compare(
            task, [(0.0, 0.0, 0.0)] * 2, actions, kwargs=quiet_for(6.0), courses=[given] * 2
        )
        pushed, idle = batched
        passed = column(pushed, "targets_passed")
        paper, roboran = passed["paper"], passed["roboran"]
        assert paper[0] == roboran[0] == 1 and column(idle, "targets_passed")["paper"][-1] == 1
        assert paper.max() == roboran.max() == 2
        first_paper, first_roboran = np.argmax(paper == 2), np.argmax(roboran == 2)
        assert first_roboran < first_paper  # 0.10 m before 0.05 m
        x = column(pushed, "state")[:, 0]
        assert 0.39 < x[first_roboran] < 0.41 and 0.44 < x[first_paper] < 0.46
        bonus = 2.0  # RewardWeights().waypoint_bonus, paid when the first set passes
        rewards = np.array(pushed.rewards)
        assert rewards[0] > bonus - 0.01 and rewards[first_paper] > bonus - 0.01
        assert np.count_nonzero(rewards > 1.0) == 2
        observation = pushed.observations[first_paper]
        np.testing.assert_allclose(observation[4:6], (1.5, 0.0))  # the last target
        assert observation[-1] == 0.0  # no target after it
        assert pushed.ends[-1] == (False, True)  # on past the goal, to the limit


def test_touching_a_disc_ends_the_episode_as_on_pymunk():
    """A disc 1 cm ahead of the rim along +x: pushed into it, the platform's episode is
    terminated (the failure penalty, ``clearance_m`` < 0); its twin pushed the other way
    keeps its clearance (growing from 1 cm, the least so far: 1 cm) to the limit."""
    radius = PARAMS.body.radius_m
    course = {"targets": [(-1.5, 0.0, 0.0)], "discs": [(radius + 0.3 + 0.01, 0.0, 0.3)]}
    away = CLOSED.copy()
    away[[3, 8]] = 1.0  # valves 2 and 7: body -x
    actions = np.stack([np.tile(PUSH_X, (400, 1)), np.tile(away, (400, 1))], axis=1)
    batched, _ = compare(
        "obstacles", [(0.0, 0.0, 0.0)] * 2, actions, kwargs=quiet_for(3.0), courses=[course] * 2
    )
    hit, clear = batched
    assert hit.ends[-1] == (True, False) and len(hit.ends) < 100
    assert column(hit, "clearance_m")[-1] < 0 and hit.rewards[-1] < -9.0
    assert clear.ends[-1] == (False, True) and len(clear.ends) == 300
    np.testing.assert_allclose(column(clear, "clearance_m"), 0.01, atol=1e-12)
    assert hit.observations[0][11:14].tolist() == list(course["discs"][0])  # its disc row
    assert not hit.observations[0][14:].any()  # no second disc


@pytest.mark.parametrize("task", ["goal", "position"])
def test_roborans_hold_ends_the_episode_when_every_set_is_met(task):
    """At rest on the goal and 9 mm from it (the position task: heading 2 rad off, free):
    the paper's set is met at the first step (its bonus), RoboRAN's (0.01 m) after its hold
    of 10.1 s, which ends the episode; with RoboRAN's set first, its success is the bonus
    and the end."""
    steps = round(ROBORAN_HOLD_S / PARAMS.rates.physics_dt_s)  # 1010
    heading = 0.0 if task == "goal" else 2.0
    starts = [(0.0, 0.0, heading), (0.008, -0.004, heading)]
    actions = np.tile(CLOSED, (steps + 10, 2, 1))
    batched, _ = compare(task, starts, actions)
    for run in batched:
        sets = column(run, "success_sets")
        assert len(run.ends) == steps and run.ends[-1] == (True, False)
        assert sets["paper"].all() and not sets["roboran"][:-1].any() and sets["roboran"][-1]
        assert run.rewards[0] > 9.0 and np.count_nonzero(np.array(run.rewards) > 5.0) == 1
        assert column(run, "success_time_s")[-1] == pytest.approx(0.01)
    roboran_first = {**QUIET, "success_sets": ("roboran", "paper")}
    batched, _ = compare(task, starts, actions, kwargs=roboran_first)
    for run in batched:
        assert len(run.ends) == steps and run.rewards[-1] > 9.0
        assert np.count_nonzero(np.array(run.rewards) > 5.0) == 1
        assert column(run, "success_time_s")[-1] == pytest.approx(ROBORAN_HOLD_S)


def test_a_velocity_profile_is_judged_on_the_fraction_of_steps_inside():
    """Idle through two drawn profiles (60 s): each set's success is the share of steps so
    far inside its velocity bounds, met while the commands are small, lost when they
    grow, the same on both backends step by step; the tighter RoboRAN set (0.01 m/s) is
    inside less often."""
    actions = np.tile(CLOSED, (6000, 2, 1))
    batched, envs = compare("velocity", STARTS["velocity"][:2], actions, seed=3)
    for run, env in zip(batched, envs):
        sets = column(run, "success_sets")
        assert run.ends[-1] == (False, True) and len(run.ends) == 6000
        assert sets["paper"][0] and sets["roboran"][0]  # at rest, the commands start at 0
        assert not sets["paper"][-1]
        paper, roboran = env.unwrapped._judges  # the pymunk twin's counts
        assert 0 < roboran.inside_steps < paper.inside_steps < 0.7 * 6000
        inside = column(run, "is_success")  # the first (paper) set, step by step
        steps = np.arange(1, len(inside) + 1)
        np.testing.assert_array_equal(sets["paper"], np.cumsum(inside) >= 0.7 * steps)


def test_the_tracking_reference_runs_batched_as_on_pymunk():
    """The paper's line (the task's reference, every platform's): one platform waits at its
    start to the line's end plus settling (75 s), one on random inputs from beside it runs
    until the limit or the floor's edge ends it."""
    steps = 7500
    actions = random_actions(2, (steps, 2), duty=0.1)
    actions[:, 0] = CLOSED
    batched, _ = compare("tracking", STARTS["tracking"][:2], actions)
    idle, driven = batched
    assert len(idle.ends) == steps and idle.ends[-1] == (False, True)
    reference = np.array(idle.observations)[:, 4:11]
    assert reference[100, 0] > -1.1 and reference[-1, 0] == pytest.approx(1.1)
    assert reference[-1, 2] == pytest.approx(-math.pi)  # the turn by pi, wrapped
    inside = column(idle, "is_success")
    assert inside[:50].all() and not inside[-1]  # at the start while the line starts slowly
    assert np.ptp(column(driven, "state")[:, 0]) > 0.1


def test_each_drawn_waypoint_course_ends_at_its_own_time_limit():
    """Two platforms wait where they start: each is truncated at its own course's time
    limit (60 s plus 30 s per metre of its polyline: 245.1 s and 229.8 s on this seed),
    as on pymunk."""
    steps = 24520
    batched, _ = compare("waypoints", STARTS["goal"][:2], np.tile(CLOSED, (steps, 2, 1)), seed=22)
    limits = [run.course.time_limit_s for run in batched]
    assert limits == pytest.approx([245.1017626, 229.7699981])
    for run, limit in zip(batched, limits):
        assert run.ends[-1] == (False, True)
        assert len(run.ends) == math.ceil(limit / PARAMS.rates.physics_dt_s)


def test_a_given_tracking_reference_on_an_uneven_time_grid_runs_as_on_pymunk():
    """The tracking task on a reference of the constructor's: samples 0.5 s to 1.5 s apart,
    the wheel speed changing between them (linear in time), a turn; then its last pose
    held at rest for the 15 s of settling."""
    times = np.array([0.0, 0.5, 2.0, 2.5, 4.0])
    states = np.zeros((5, 7))
    states[:, 0] = [-0.5, -0.45, -0.1, 0.0, 0.2]
    states[:, 2] = [0.0, 0.1, 0.6, 0.7, 0.9]
    states[:, 3] = [0.0, 0.15, 0.25, 0.15, 0.0]
    states[:, 5] = [0.0, 0.3, 0.2, 0.2, 0.0]
    states[:, 6] = [27.2, 30.0, 20.0, 25.0, 27.2]
    reference = {"times_s": times, "states": states}
    actions = random_actions(4, (1900, 2), duty=0.1)
    batched, _ = compare(
        "tracking", [(-0.5, 0.0, 0.0)] * 2, actions, kwargs={**QUIET, "reference": reference}
    )
    observed = np.array(batched[0].observations)[:, 4:11]  # the reference, after each step
    assert len(observed) == 1900 and batched[0].ends[-1] == (False, True)
    assert observed[99, 6] == pytest.approx(30.0 + (0.5 / 1.5) * (20.0 - 30.0))  # at 1 s
    np.testing.assert_allclose(observed[-1], (0.2, 0.0, 0.9, 0.0, 0.0, 0.0, 27.2))


@pytest.mark.parametrize("env_id", BATCHED_IDS)
def test_every_id_makes_a_batched_env_with_its_spaces_and_contract(env_id):
    """``gym.make_vec`` with every success set: the single env's spaces, batched; Gymnasium's
    reset checks; observations in their space with the task's extra entries; step outputs
    of the right shape and dtype; the new info keys per platform; no data shared between
    calls."""
    count = 3
    _, kwargs = task_kwargs(ff_gym.TASK_IDS[env_id])
    envs = gym.make_vec(env_id, count, vectorization_mode="vector_entry_point", **kwargs)
    single = gym.make(env_id, **kwargs)
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space == batch_space(single.observation_space, count)
    assert envs.action_space == batch_space(single.action_space, count)
    check_observation_space(envs.single_observation_space)
    check_action_space(envs.single_action_space)
    for check in (check_reset_seed_determinism, check_reset_options, check_reset_return_type):
        check(envs)
    size = 11 + single.unwrapped.task.extra_observation_size
    observation, info = envs.reset(seed=0)
    assert observation.shape == (count, size) and observation.dtype == np.float64
    assert envs.observation_space.contains(observation) and info == {}
    envs.action_space.seed(0)
    calls = []
    for _ in range(3):
        calls.append(envs.step(envs.action_space.sample()))
        observation, reward, terminated, truncated, info = calls[-1]
        assert envs.observation_space.contains(observation)
        assert reward.shape == (count,) and reward.dtype == np.float64
        assert terminated.dtype == truncated.dtype == bool and terminated.shape == (count,)
        assert (
            set(info["success_sets"]) == set(info["targets_passed"]) == set(kwargs["success_sets"])
        )
        for name in kwargs["success_sets"]:
            assert info["success_sets"][name].shape == (count,)
            assert info["success_sets"][name].dtype == bool
            assert info["targets_passed"][name].dtype.kind == "i"
        assert info["clearance_m"].shape == (count,) and info["clearance_m"].dtype == np.float64
    for one, other in itertools.pairwise(calls):
        assert not data_shares_objects(one, other)


def test_course_options_are_checked_as_on_pymunk():
    envs = FloatingPlatformVectorEnv(num_envs=2, task="waypoints")
    with pytest.raises(ValueError, match=r"course target .* is off the floor"):
        envs.reset(options={"course": {"targets": [(9.0, 0.0, 0.0)]}})
    with pytest.raises(ValueError, match="either course or goal_state"):
        envs.reset(options={"course": {"targets": [(0, 0, 0)]}, "goal_state": (0, 0, 0)})
    with pytest.raises(ValueError, match=r"one per reset env \(2\), got 3"):
        envs.reset(options={"course": [{"targets": [(0, 0, 0)]}] * 3})
    with pytest.raises(ValueError, match="draws its targets"):
        envs.reset(options={"goal_state": (0.0, 0.0, 0.0)})
    with pytest.raises(RuntimeError, match="call reset"):  # the failed reset left no episode
        envs.step(np.zeros((2, 9), dtype=np.float32))
    velocity = FloatingPlatformVectorEnv(num_envs=2, task="velocity")
    with pytest.raises(ValueError, match="follows a reference"):
        velocity.reset(options={"course": {"targets": [(0, 0, 0)]}})
    given = {"targets": [(0.5, 0.5, 0.0), (1.0, 1.0, 0.0)], "discs": [(0.0, 2.0, 0.2)]}
    observation, _ = envs.reset(seed=0, options={"course": given})
    np.testing.assert_array_equal(observation[:, 4:6], [(0.5, 0.5)] * 2)
    assert envs.simulation.courses.courses[1].discs.tolist() == [[0.0, 2.0, 0.2]]
    assert math.isinf(envs.simulation.end_time_s[0])  # a given course has no time limit
    goals = [(0.5, 0.5, 1.0), (-0.5, 0.2, 4.0)]  # one per platform
    observation, _ = FloatingPlatformVectorEnv(num_envs=2).reset(options={"goal_state": goals})
    np.testing.assert_allclose(observation[:, 4:7], [goals[0], (-0.5, 0.2, 4.0 - 2 * math.pi)])


GIVEN_COURSES = {
    "waypoints": {"targets": [(0.5, -0.5, 0.0), (1.0, 1.0, 0.0), (0.0, 0.0, 0.0)]},
    "poses": {"targets": [(0.5, -0.5, 1.0), (-0.5, 1.0, -2.0), (0.0, 0.0, 0.0)]},
    "obstacles": {"targets": [(0.0, 0.0, 0.0)], "discs": [(1.0, 0.0, 0.2), (-0.6, 1.0, 0.3)]},
}


@pytest.mark.parametrize(
    "task", ["position", "waypoints", "poses", "obstacles", "tracking", "velocity"]
)
def test_the_learning_stack_runs_every_task_batched_as_on_pymunk(task):
    """`LearningVectorEnv` and `make_learning_env` on each task (a given course, or the
    one drawn as `pymunk_runs` draws it): the same observations (the task's entries seen from
    the body included), rewards and ends decision by decision, over 40 s of random
    inputs; the task's entries are in the observation and they change as the platform
    moves."""
    env_id = IDS[task]
    kwargs = {"sensor_noise": False, "max_episode_s": 40.0}
    options = {"start_state": STARTS[task][0], "floor": FLOOR}
    if task in GIVEN_COURSES:
        options["course"] = GIVEN_COURSES[task]
    batched_env = LearningVectorEnv(num_envs=1, task=task, **kwargs)
    env = make_learning_env(env_id, **kwargs)
    batched, _ = batched_env.reset(seed=3, options=options)
    rng = np.random.default_rng(3)  # as `pymunk_runs` draws the batch's course
    rng.standard_normal((1, 4))
    env.unwrapped.np_random = rng
    single, _ = env.reset(options=options)
    extra = env.unwrapped.task.extra_observation_size
    assert single.shape == (8 + extra,) == batched_env.single_observation_space.shape
    actions = random_actions(5, (400, 1), duty=0.2)
    seen = [single]
    for k, action in enumerate(actions):
        np.testing.assert_allclose(batched[0], single, atol=1e-5, err_msg=f"decision {k}")
        batched, batched_reward, batched_end, batched_cut, batched_info = batched_env.step(action)
        single, reward, end, cut, _ = env.step(action[0])
        assert batched_reward[0] == pytest.approx(reward, abs=1e-6)
        assert (batched_end[0], batched_cut[0]) == (end, cut)
        seen.append(single)
        if end or cut:
            np.testing.assert_allclose(batched_info["final_obs"][0], single, atol=1e-5)
            break
    assert len(seen) > 50
    if extra:  # the entries after the goal-relative eight move with the platform
        assert np.ptp(np.array(seen)[:, 8:], axis=0).max() > 0.05
    env.close()
