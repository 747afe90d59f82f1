"""The batched simulator held against the pymunk env it batches.

Noise off, both are driven by the same seeded valve and wheel inputs on the same floor map
with the same disturbances, and their states are compared over 60 s, and over episodes
that end (success, off the floor, the time limit; the stabilize task). Both move the body
with the exact step of `ff_gym.rigid_body` (math on floats, numpy on arrays), so what
separates them is rounding: numpy's and libm's cos/sin differ in the last bit, and the
batched valve wrench is a matrix product summed in another order. Grown over the 6000
steps of the 60 s test that reaches 7.5e-14 m and 5.7e-14 rad (the ending episodes:
3e-17); the bound is 1e-11, two orders above.
"""

from typing import NamedTuple

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from vector_support import random_inputs

import ff_gym  # noqa: F401  (registers the envs)
from ff_gym.disturbances import ImpulseDisturbance, WrenchProfile
from ff_gym.env import RewardWeights
from ff_gym.floor import random_heightmap
from ff_gym.params import PLATFORMS_DIR, load_platform
from ff_gym.tasks import SuccessThresholds
from ff_gym.vector import FloatingPlatformVectorEnv
from ff_gym.vector.env import platform_info
from ff_gym.vector.learning import LearningVectorEnv
from ff_gym.wrappers import make_learning_env

PARAMS = load_platform()
SLOT = PARAMS.rates.steps_per_valve_slot
BOUND = 1e-11
STARTS = [(0.3, -1.0, 0.4), (-0.8, 2.0, -2.5), (1.2, 0.5, 3.0)]
FIDELITY = {"valve_delay_s": 0.025, "thrust_decay": True, "wheel_friction": True}


def disturbances():
    push = ImpulseDisturbance(force_n=(40.0, -25.0), torque_nm=6.0, start_s=12.0, duration_s=0.5)
    profile = WrenchProfile(
        np.array([20.0, 30.0, 40.0]), np.array([[0, 0, 0], [3.0, 2.0, -0.4], [0, 0, 0]])
    )
    return [push, profile]


def test_sixty_seconds_of_the_same_inputs_give_the_same_motion():
    steps = 6000
    # A floor large enough that a minute of random thrust stays on it.
    params = load_platform(overrides={"floor.size_m": [30.0, 30.0]})
    heightmap = random_heightmap(params.floor, np.random.default_rng(42))
    thrust = np.array([9.4, 10.3, 10.0, 9.8, 10.6, 9.9, 10.1, 0.0])  # spread, one failed
    kwargs = {"platform": params, "sensor_noise": False, "floor": heightmap}
    kwargs["disturbances"] = disturbances()
    kwargs |= {"max_episode_s": 1000.0, **FIDELITY}
    actions = random_inputs(0, steps, len(STARTS), SLOT)
    vector = FloatingPlatformVectorEnv(num_envs=len(STARTS), **kwargs)
    vector.reset(seed=0, options={"start_state": STARTS, "valve_thrust_n": thrust})
    batched = np.empty((steps, len(STARTS), 7))
    rewards = np.empty((steps, len(STARTS)))
    for k in range(steps):
        _, rewards[k], terminated, truncated, info = vector.step(actions[k])
        assert not (terminated.any() or truncated.any())
        batched[k] = info["state"]
    batched_impulse = info["valve_impulse_n_s"]
    for env_index, start in enumerate(STARTS):
        env = gym.make("FloatingPlatform-v0", **kwargs)
        env.reset(seed=0, options={"start_state": start, "valve_thrust_n": thrust})
        for k in range(steps):
            _, reward, *_, info = env.step(actions[k, env_index])
            state = info["state"]
            assert np.max(np.abs(state[:2] - batched[k, env_index, :2])) < BOUND, k
            assert abs(state[2] - batched[k, env_index, 2]) < BOUND, k
            assert np.max(np.abs(state[3:] - batched[k, env_index, 3:])) < BOUND, k
            assert reward == pytest.approx(rewards[k, env_index], abs=1e-9)
        np.testing.assert_allclose(info["valve_impulse_n_s"], batched_impulse[env_index])
        env.close()
    # The inputs moved every platform: metres, turns, the wheel.
    assert np.all(np.ptp(batched[:, :, 0], axis=0) > 0.3)
    assert np.all(np.ptp(batched[:, :, 2], axis=0) > 1.0)


CALIBRATED = load_platform(
    overrides={
        "thrusters.valve_thrust_n": [8.0, 12.0, 9.0, 11.0, 10.5, 9.5, 7.0, 13.0],
        "thrusters.valve_delay_s": 0.015,
    }
)


def test_a_calibrated_file_gives_the_same_motion_and_estimator_input():
    """A platform file with each valve's thrust and a delay (plus 10 ms extra, the spread
    drawn around the file's thrusts from the same seed): the batched platform delivers
    the pymunk env's thrusts, moves as it does, and reports the same commanded input."""
    steps = 1000
    kwargs = {"platform": CALIBRATED, "sensor_noise": False, "floor": "flat"}
    kwargs |= {"valve_delay_s": 0.01, "thrust_spread": True}
    actions = random_inputs(3, steps, 1, SLOT, duty=0.5)
    vector = FloatingPlatformVectorEnv(num_envs=1, **kwargs)
    env = gym.make("FloatingPlatform-v0", **kwargs)
    vector.reset(seed=5, options={"start_state": STARTS[0]})
    env.reset(seed=5, options={"start_state": STARTS[0]})
    drawn = vector.unwrapped.simulation.physics.valves.thrust_n[0]
    np.testing.assert_array_equal(drawn, env.unwrapped.plant.physics.valves.thrust_n)
    assert np.abs(drawn - CALIBRATED.thrusters.valve_thrust_n).max() < 3.0  # around the file
    for k in range(steps):
        *_, batched = vector.step(actions[k])
        *_, info = env.step(actions[k, 0])
        np.testing.assert_allclose(batched["valve_thrust_n"][0], info["valve_thrust_n"])
        np.testing.assert_allclose(batched["commanded_input"][0], info["commanded_input"])
        assert np.max(np.abs(batched["state"][0] - info["state"])) < BOUND, k
    assert info["valve_impulse_n_s"].min() > 1.0  # every valve fired
    env.close()


def test_valve_timing_limits_give_the_same_valves_motion_and_counts():
    """REACSA with DFKI's valve limits (minimum on-time raised to two slots, so that every
    rule binds) under random commands, with delay, decay and friction: every step the
    batched platforms open the pymunk env's valves, count the same changes per rule and
    move as it does."""
    steps = 3000
    overrides = {"thrusters.min_on_time_s": 0.2, "floor.size_m": [30.0, 30.0]}
    params = load_platform(PLATFORMS_DIR / "reacsa_dfki.toml", overrides)
    kwargs = {"platform": params, "sensor_noise": False, "floor": "flat"}
    kwargs |= {"max_episode_s": 1000.0, **FIDELITY}
    actions = random_inputs(6, steps, len(STARTS), SLOT, duty=0.5)
    vector = FloatingPlatformVectorEnv(num_envs=len(STARTS), **kwargs)
    vector.reset(seed=0, options={"start_state": STARTS})
    batched = [vector.step(actions[k])[-1] for k in range(steps)]
    for env_index, start in enumerate(STARTS):
        env = gym.make("FloatingPlatform-v0", **kwargs)
        env.reset(seed=0, options={"start_state": start})
        for k in range(steps):
            *_, info = env.step(actions[k, env_index])
            mine = platform_info(batched[k], env_index)
            np.testing.assert_array_equal(mine["valves_open"], info["valves_open"], err_msg=k)
            assert mine["valve_timing"] == info["valve_timing"], k
            np.testing.assert_array_equal(mine["commanded_input"], info["commanded_input"])
            assert np.max(np.abs(mine["state"] - info["state"])) < BOUND, k
        assert mine["valve_timing_episode"] == info["valve_timing_episode"]
        assert min(info["valve_timing_episode"].values()) > 10  # every rule changed commands
        env.close()


class Episode(NamedTuple):
    """One platform's first episode, step by step, and how it ended."""

    rewards: np.ndarray  # (steps,)
    states: np.ndarray  # (steps, 7): the true state after each step
    successes: np.ndarray  # (steps,) bool: inside the success set after each step
    terminated: bool
    truncated: bool
    info: dict  # the last step's info
    observation: np.ndarray  # the last step's observation


def batched_episodes(vector: FloatingPlatformVectorEnv, actions: np.ndarray) -> list[Episode]:
    """Step `vector` (reset) with `actions` (steps, num_envs, 9) until every platform's
    first episode has ended; what each does after its autoreset is not kept."""
    steps, count = actions.shape[:2]
    rewards, successes = np.empty((steps, count)), np.empty((steps, count), dtype=bool)
    states = np.empty((steps, count, 7))
    episodes: dict[int, Episode] = {}
    for k, action in enumerate(actions):
        _, rewards[k], terminated, truncated, info = vector.step(action)
        last = info.get("final_info", info)  # where a platform ended: before its autoreset
        states[k], successes[k] = last["state"], last["is_success"]
        for env in sorted(set(np.flatnonzero(terminated | truncated)) - set(episodes)):
            episodes[env] = Episode(
                rewards[: k + 1, env].copy(),
                states[: k + 1, env].copy(),
                successes[: k + 1, env].copy(),
                bool(terminated[env]),
                bool(truncated[env]),
                platform_info(last, env),
                info["final_obs"][env],
            )
        if len(episodes) == count:
            return [episodes[env] for env in range(count)]
    raise AssertionError(f"platforms {sorted(set(range(count)) - set(episodes))} never ended")


def pymunk_episode(kwargs: dict, options: dict, actions: np.ndarray) -> Episode:
    """One episode of the pymunk env, reset with `options`, stepped with `actions` (steps,
    9) until it ends."""
    env = gym.make("FloatingPlatform-v0", **kwargs)
    env.reset(seed=0, options=options)
    rewards, states, successes = [], [], []
    for action in actions:
        observation, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        states.append(info["state"])
        successes.append(info["is_success"])
        if terminated or truncated:
            env.close()
            return Episode(
                np.array(rewards),
                np.array(states),
                np.array(successes),
                terminated,
                truncated,
                info,
                observation,
            )
    raise AssertionError("the pymunk episode never ended")


def assert_same_episode(batched: Episode, pymunk: Episode) -> None:
    """The same motion, success and reward every step, the same end at the same step,
    and the same last observation and info (``safety_stop``: None on both, which no
    simulation sets)."""
    assert len(batched.rewards) == len(pymunk.rewards)
    assert (batched.terminated, batched.truncated) == (pymunk.terminated, pymunk.truncated)
    np.testing.assert_allclose(batched.states, pymunk.states, rtol=0, atol=BOUND)
    np.testing.assert_array_equal(batched.successes, pymunk.successes)
    np.testing.assert_allclose(batched.rewards, pymunk.rewards, rtol=0, atol=1e-9)
    np.testing.assert_allclose(batched.observation, pymunk.observation, rtol=0, atol=BOUND)
    assert set(batched.info) == set(pymunk.info)
    assert batched.info.pop("safety_stop") is pymunk.info["safety_stop"] is None
    for key, value in batched.info.items():
        expected = pymunk.info[key]
        if key == "success_time_s" and expected is None:  # not entered: NaN in an array
            expected = np.nan
        if isinstance(expected, dict):  # success_sets, targets_passed: {set name: value}
            assert value == expected, key
        else:
            np.testing.assert_allclose(value, expected, rtol=0, atol=BOUND, err_msg=key)


def hold(steps: int, valves: tuple[int, ...] = ()) -> np.ndarray:
    """Continuous actions (steps, 9): these valves open, no wheel torque."""
    actions = np.full((steps, 9), -1.0, dtype=np.float32)
    actions[:, 0] = 0.0
    actions[:, [1 + valve for valve in valves]] = 1.0
    return actions


ENDINGS_FLOOR = random_heightmap(PARAMS.floor, np.random.default_rng(42))


def test_success_off_floor_and_time_limit_end_as_on_pymunk():
    """Three goal-task episodes, noise off, on one floor map with delay, decay and wheel
    friction, a 5 s limit: one brakes (valves 3 and 6: +x) and coasts into the success set,
    one is pushed (valves 0 and 5: +y) over the floor's edge, one runs random inputs to the
    limit. Each ends at the same step with the same flags, rewards, last observation and
    last info (``final_obs``, ``final_info``) on both backends."""
    steps = 500
    wheel = PARAMS.wheel.start_speed_rad_s
    starts = [
        (0.2, 0.05, 0.0, -0.1, 0.0, 0.0, wheel),  # 0.2 m from the goal at 0.1 m/s
        (0.5, 3.95, 0.0, 0.0, 0.0, 0.0, wheel),  # 0.2 m from the edge (|y| <= 4.15 m)
        (-0.5, -1.0, 0.5, 0.0, 0.0, 0.0, wheel),
    ]
    actions = random_inputs(4, steps, 3, SLOT)
    actions[:, 0] = np.concatenate((hold(90, (3, 6)), hold(steps - 90)))
    actions[:, 1] = hold(steps, (0, 5))
    kwargs = {"sensor_noise": False, "floor": ENDINGS_FLOOR, "max_episode_s": 5.0, **FIDELITY}
    vector = FloatingPlatformVectorEnv(num_envs=3, **kwargs)
    vector.reset(seed=0, options={"start_state": starts})
    batched = batched_episodes(vector, actions)
    for env, start in enumerate(starts):
        assert_same_episode(
            batched[env], pymunk_episode(kwargs, {"start_state": start}, actions[:, env])
        )
    success, off_floor, limit = batched
    # Success at 3.58 s: terminated, the bonus (10) in the last step's reward.
    assert len(success.rewards) == 358 and success.terminated and not success.truncated
    assert success.info["is_success"] and success.rewards[-1] > 9.0
    # Off the floor at 2.25 s (0.2 m at 20 N on 221.67 kg takes 2.1 s; then the valve
    # delay and the decay): terminated, the penalty (-10) in the last step's reward.
    assert len(off_floor.rewards) == 225 and off_floor.terminated and not off_floor.truncated
    assert off_floor.info["off_floor"] and off_floor.rewards[-1] < -9.0
    # The limit: truncated after step 500 (5 s), neither success nor off the floor.
    assert len(limit.rewards) == 500 and limit.truncated and not limit.terminated
    assert not (limit.info["is_success"] or limit.info["off_floor"])
    assert limit.info["time_s"] == pytest.approx(5.0)
    assert limit.info["wheel_torque_nm"] != 0.0  # the last step's torque, not the reset's


def test_a_hold_window_after_success_ends_as_on_pymunk():
    """The braking start of the test above reaches the success set at 3.58 s; with a hold
    window (``success_hold_s``) it runs on: 0.5 s ends it terminated at 4.08 s (out of the
    set by then), 3 s is cut by the 5 s limit (truncated). Both backends agree step by
    step (motion, rewards: the success bonus once, at the first entry) and in the last
    info, ``success_time_s`` and ``success_hold_s`` included; the window given to the
    constructor is every episode's, as the reset option's is one episode's."""
    steps = 500
    wheel = PARAMS.wheel.start_speed_rad_s
    start = (0.2, 0.05, 0.0, -0.1, 0.0, 0.0, wheel)
    actions = np.stack([np.concatenate((hold(90, (3, 6)), hold(steps - 90)))] * 2, axis=1)
    kwargs = {"sensor_noise": False, "floor": ENDINGS_FLOOR, "max_episode_s": 5.0, **FIDELITY}
    vector = FloatingPlatformVectorEnv(num_envs=2, **kwargs)
    vector.reset(seed=0, options={"start_state": start, "success_hold_s": [0.5, 3.0]})
    batched = batched_episodes(vector, actions)
    for env, hold_s in enumerate((0.5, 3.0)):
        options = {"start_state": start, "success_hold_s": hold_s}
        assert_same_episode(batched[env], pymunk_episode(kwargs, options, actions[:, env]))
    held, cut = batched
    assert len(held.rewards) == 408 and held.terminated and not held.truncated
    assert len(cut.rewards) == 500 and cut.truncated and not cut.terminated
    for episode, hold_s in zip(batched, (0.5, 3.0)):
        assert episode.info["success_time_s"] == pytest.approx(3.58)
        assert episode.info["success_hold_s"] == hold_s
        assert np.count_nonzero(episode.rewards > 5.0) == 1  # the bonus once, at step 358
        assert episode.rewards[357] > 9.0 and episode.successes[357]
    assert not held.info["is_success"]  # at the hold's end, outside the set
    # The constructor's window: every episode's (here the first), as on pymunk.
    every = {**kwargs, "success_hold_s": 0.5}
    vector = FloatingPlatformVectorEnv(num_envs=1, **every)
    vector.reset(seed=0, options={"start_state": start})
    (batched_held,) = batched_episodes(vector, actions[:, :1])
    assert_same_episode(batched_held, pymunk_episode(every, {"start_state": start}, actions[:, 0]))
    assert len(batched_held.rewards) == 408
    # Bad windows: one line naming the problem.
    with pytest.raises(ValueError, match="success_hold_s must be a number of seconds >= 0"):
        vector.reset(options={"success_hold_s": -1.0})
    stabilize = FloatingPlatformVectorEnv(num_envs=1, task="stabilize")
    with pytest.raises(ValueError, match="needs a task that ends on success"):
        stabilize.reset(options={"success_hold_s": 1.0})


def test_the_stabilize_task_runs_batched_as_on_pymunk():
    """The stabilize task (the paper's impulse at t = 0) on both backends, noise off, same
    floor and inputs for 10 s (its limit here): one platform left to drift, one on random
    inputs. A success set wider than the paper's (0.3 m, 0.1 m/s, 0.3 rad, 0.1 rad/s) lets
    both collect the hold reward and leave: motion, success and rewards agree step by step,
    and both episodes are truncated at 10 s."""
    steps = 1000
    kwargs = {"task": "stabilize", "sensor_noise": False, "floor": ENDINGS_FLOOR}
    kwargs |= {"max_episode_s": 10.0, "success": SuccessThresholds(0.3, 0.1, 0.3, 0.1)}
    kwargs |= FIDELITY
    actions = random_inputs(5, steps, 2, SLOT, duty=0.2)
    actions[:, 0] = hold(steps)
    vector = FloatingPlatformVectorEnv(num_envs=2, **kwargs)
    vector.reset(seed=0)
    batched = batched_episodes(vector, actions)
    for env in range(2):
        assert_same_episode(batched[env], pymunk_episode(kwargs, {}, actions[:, env]))
    drifting, driven = batched
    for episode in batched:
        assert len(episode.rewards) == steps and episode.truncated and not episode.terminated
    # The impulse (5 N s in x and y on 221.67 kg) moved it; the yaw error (at 0.08 rad/s)
    # passes 0.3 rad after 3.67 s and it leaves the set for good.
    np.testing.assert_allclose(drifting.states[0, 3:5], 5.0 / 221.67, atol=1e-4)  # + slope
    assert drifting.successes[:367].all() and not drifting.successes[367:].any()
    # The inputs move the other one 0.27 m; it crosses the set's border five times.
    assert np.ptp(driven.states[:, 0]) > 0.2
    assert np.count_nonzero(np.diff(driven.successes)) == 5


def test_with_noise_on_the_statistics_agree():
    """Sensor noise, dropouts and latency on: the dropout rate and the measurement error's
    spread of 32 batched platforms against 32 pymunk envs, same inputs."""
    count, steps = 32, 500
    kwargs = {"sensor_dropout": 0.2, "sensor_latency_s": 0.02, "floor": "flat"}
    actions = random_inputs(1, steps, count, SLOT)
    vector = FloatingPlatformVectorEnv(num_envs=count, **kwargs)
    vector.reset(seed=3, options={"start_state": STARTS[0]})
    errors, fresh = [], []
    for k in range(steps):
        observation, _, _, _, info = vector.step(actions[k])
        errors.append(observation[:, :4] - info["state"][:, [0, 1, 2, 6]])
        fresh.append(info["measurement_fresh"])
    batched_errors, batched_fresh = np.array(errors), np.array(fresh)
    errors, fresh = [], []
    for env_index in range(count):
        env = gym.make("FloatingPlatform-v0", **kwargs)
        env.reset(seed=100 + env_index, options={"start_state": STARTS[0]})
        for k in range(steps):
            observation, _, _, _, info = env.step(actions[k, env_index])
            errors.append(observation[:4] - info["state"][[0, 1, 2, 6]])
            fresh.append(info["measurement_fresh"])
        env.close()
    errors, fresh = np.array(errors), np.array(fresh)
    # Dropout rate: 16,000 draws each, binomial std 0.003.
    assert batched_fresh.mean() == pytest.approx(fresh.mean(), abs=0.015)
    assert batched_fresh.mean() == pytest.approx(0.8, abs=0.015)
    # Fresh samples: white noise of the platform's std (2 steps late: the latency's share).
    std = np.sqrt(
        [
            PARAMS.sensors.pose_position_variance_m2,
            PARAMS.sensors.pose_yaw_variance_rad2,
            PARAMS.sensors.wheel_speed_variance_rad2_s2,
        ]
    )
    for channel, expected in ((0, std[0]), (2, std[1]), (3, std[2])):
        batched_std = batched_errors[batched_fresh][:, channel].std()
        pymunk_std = errors[fresh][:, channel].std()
        assert batched_std == pytest.approx(pymunk_std, rel=0.1)
        assert batched_std > 0.8 * expected


def test_make_vec_gives_the_batched_env_with_same_step_autoreset():
    envs = gym.make_vec("FloatingPlatform-v0", num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(envs.unwrapped, FloatingPlatformVectorEnv)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    single = gym.make("FloatingPlatform-v0")
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    observation, _ = envs.reset(seed=0)
    assert envs.observation_space.contains(observation)
    # Leave the floor at full thrust: the episode ends and the platform restarts at once.
    push = np.ones((4, 9), dtype=np.float32)
    push[:, 0] = 0.0
    push[:, 1:] = -1.0
    push[:, [1, 6]] = 1.0  # valves 0 and 5: both push body +y, their torques cancel
    for _ in range(3000):
        observation, reward, terminated, _, info = envs.step(push)
        if terminated.any():
            break
    assert terminated.any()
    env = int(np.flatnonzero(terminated)[0])
    assert info["_final_obs"][env] and info["final_info"]["off_floor"][env]
    assert reward[env] < -5.0  # the failure penalty
    assert not np.array_equal(observation[env], info["final_obs"][env])
    assert abs(observation[env, 0]) < 2.01 and abs(observation[env, 1]) < 4.01  # a new start
    single.close()


def test_a_seed_reproduces_the_batched_run_bit_for_bit():
    runs = []
    for _ in range(2):
        envs = LearningVectorEnv(num_envs=8, level=3, speed_limit_m_s=0.1)
        observations = [envs.reset(seed=7)[0]]
        actions = np.random.default_rng(1).uniform(-1, 1, (200, 8, 9)).astype(np.float32)
        for action in actions:
            observations.append(envs.step(action)[0])
        runs.append(np.array(observations))
    assert data_equivalence(runs[0], runs[1], exact=True)


@pytest.mark.parametrize("platform", [PARAMS, CALIBRATED], ids=["reacsa", "calibrated"])
def test_the_learning_stack_runs_batched_with_the_same_semantics(platform):
    """Noise off, one floor and start: the batched learning env and `make_learning_env` give
    the same observations, rewards and episode ends decision by decision, shield on, to
    the 25 s limit; on a calibrated file too (the estimator's input and the shield use its
    valves)."""
    heightmap = random_heightmap(PARAMS.floor, np.random.default_rng(8))
    options = {"start_state": STARTS[1], "floor": heightmap}
    decisions = 300
    actions = random_inputs(2, decisions, 1, SLOT, duty=0.4)[:, 0]
    kwargs = {
        "speed_limit_m_s": 0.05,
        "sensor_noise": False,
        "platform": platform,
        "reward_weights": RewardWeights(shielded_per_valve_s=1.0),  # its charge too
        "max_episode_s": 25.0,
    }
    batched_env = LearningVectorEnv(num_envs=1, **kwargs)
    env = make_learning_env(**kwargs)
    batched, _ = batched_env.reset(seed=0, options=options)
    single, _ = env.reset(seed=0, options=options)
    shielded = 0
    for k in range(decisions):
        np.testing.assert_allclose(batched[0], single, atol=1e-5)
        batched, batched_reward, batched_end, batched_cut, batched_info = batched_env.step(
            actions[k : k + 1]
        )
        single, reward, end, cut, info = env.step(actions[k])
        assert batched_reward[0] == pytest.approx(reward, abs=1e-6)
        assert (batched_end[0], batched_cut[0]) == (end, cut)
        assert np.array_equal(batched_info["valves_shielded"][0], info["valves_shielded"])
        shielded += int(info["valves_shielded"].sum())
        if end or cut:
            break
    assert k + 1 == 250 and cut and not end  # the limit, at decision 250
    np.testing.assert_allclose(batched_info["final_obs"][0], single, atol=1e-5)
    assert shielded > 0  # the shield was exercised
    env.close()


def test_the_learning_stack_ends_mid_decision_as_on_pymunk():
    """Pushed over the floor's edge (valves 0 and 5: +y, from 0.2 m inside), the platform
    leaves at physics step 225, halfway through decision 23: the batched learning env and
    `make_learning_env` end that decision there, with the same reward (its steps up to
    the edge, and the penalty) and the same last observation."""
    kwargs = {"sensor_noise": False, **FIDELITY}
    options = {"start_state": (0.5, 3.95, 0.0), "floor": ENDINGS_FLOOR}
    push = hold(1, (0, 5))
    batched_env = LearningVectorEnv(num_envs=1, **kwargs)
    env = make_learning_env(**kwargs)
    batched_env.reset(seed=0, options=options)
    env.reset(seed=0, options=options)
    ended_at = None
    for decision in range(1, 40):
        _, batched_reward, batched_end, batched_cut, batched_info = batched_env.step(push)
        single, reward, end, cut, info = env.step(push[0])
        assert batched_reward[0] == pytest.approx(reward, abs=1e-6)
        assert (batched_end[0], batched_cut[0]) == (end, cut)
        if end or cut:
            ended_at = decision
            break
    assert ended_at == 23 and end and info["off_floor"] and batched_info["off_floor"][0]
    assert reward < -9.0  # the penalty
    np.testing.assert_allclose(batched_info["final_obs"][0], single, atol=1e-5)
    env.close()


@pytest.mark.parametrize("level", [1, 2, 3])
def test_randomization_levels_draw_per_platform(level):
    envs = LearningVectorEnv(num_envs=64, level=level)
    envs.reset(seed=0)
    physics = envs.simulation.physics
    thrust = physics.valves.thrust_n
    assert np.std(thrust[thrust > 0]) == pytest.approx(PARAMS.thrusters.thrust_spread_n, rel=0.25)
    mass_ratio = physics.mass_kg / PARAMS.body.mass_kg
    if level >= 2:
        assert 0.9 <= mass_ratio.min() < 0.95 and 1.05 < mass_ratio.max() <= 1.1
    else:
        assert np.all(mass_ratio == 1.0)
    failed = (thrust == 0).sum(axis=1)
    assert np.all(failed == (1 if level == 3 else 0))
    noise = envs.simulation.sensors.std[:, 0] ** 2 / PARAMS.sensors.pose_position_variance_m2
    assert 0.5 <= noise.min() < 0.7 and 1.8 < noise.max() <= 2.0


@pytest.mark.parametrize("level", [0, 1])
def test_randomization_draws_around_the_files_valve_thrusts(level):
    envs = LearningVectorEnv(num_envs=256, level=level, platform=CALIBRATED)
    envs.reset(seed=0)
    thrust = envs.simulation.physics.valves.thrust_n
    calibrated = np.array(CALIBRATED.thrusters.valve_thrust_n)
    if level == 0:
        np.testing.assert_array_equal(thrust, np.tile(calibrated, (256, 1)))
    else:  # the mean of 256 draws of spread 0.7 N: within 0.2 N of each valve's own
        np.testing.assert_allclose(thrust.mean(axis=0), calibrated, atol=0.2)
        assert thrust.std(axis=0).min() > 0.5


FLOOR_POINTS = [(x, y) for x in (-1.5, 0.0, 1.5) for y in (-3.0, 0.0, 3.0)]


def floor_slopes(envs) -> np.ndarray:
    """Each platform's floor slope (num_envs, 18) at nine points: a print of its map."""
    floors, count = envs.simulation.physics.floors, envs.num_envs
    slopes = [floors.gradient(np.full(count, x), np.full(count, y)) for x, y in FLOOR_POINTS]
    return np.concatenate([np.column_stack(slope) for slope in slopes], axis=1)


def map_slopes(heightmap) -> np.ndarray:
    """`floor_slopes` of one `Heightmap`."""
    return np.concatenate([heightmap.gradient(x, y) for x, y in FLOOR_POINTS])


def test_every_platform_gets_its_own_floor_map_each_episode():
    """Three platforms over four episodes each (the first reset, two autoresets at the
    0.3 s limit, another reset): twelve different maps, each kept for its episode."""
    envs = LearningVectorEnv(num_envs=3, max_episode_s=0.3)
    envs.reset(seed=0)
    maps = [floor_slopes(envs)]
    for decision in range(1, 7):
        _, _, terminated, truncated, _ = envs.step(np.zeros((3, 9), dtype=np.float32))
        assert not terminated.any() and truncated.all() == (decision % 3 == 0)
        if decision % 3:  # within an episode: the same map
            np.testing.assert_array_equal(floor_slopes(envs), maps[-1])
        else:
            maps.append(floor_slopes(envs))
    envs.reset()
    maps.append(floor_slopes(envs))
    every_map = np.concatenate(maps)
    assert len(np.unique(every_map, axis=0)) == 12


def test_a_floor_given_at_reset_stays_for_the_next_episodes_as_on_pymunk():
    """A map given to ``reset`` is the floor of every later episode (the autoreset's too)
    until another is given, on the pymunk env and the batched one; so is each platform's
    own ``"random"`` map."""
    heightmap = random_heightmap(PARAMS.floor, np.random.default_rng(8))
    kwargs = {"max_episode_s": 0.1}
    env = gym.make("FloatingPlatform-v0", **kwargs)
    assert not np.array_equal(map_slopes(env.unwrapped.heightmap), map_slopes(heightmap))
    env.reset(seed=0, options={"floor": heightmap})
    env.reset()
    assert env.unwrapped.heightmap is heightmap
    env.close()
    idle = np.zeros((2, 9), dtype=np.float32)
    envs = FloatingPlatformVectorEnv(num_envs=2, **kwargs)
    for floor in (heightmap, "random"):
        envs.reset(seed=0, options={"floor": floor})
        given = floor_slopes(envs)
        for _ in range(10):  # to the limit and its autoreset
            *_, truncated, _ = envs.step(idle)
        assert truncated.all()
        np.testing.assert_array_equal(floor_slopes(envs), given)
        envs.reset()
        np.testing.assert_array_equal(floor_slopes(envs), given)
        if floor is heightmap:
            np.testing.assert_allclose(given, [map_slopes(heightmap)] * 2, rtol=1e-12)
    assert not np.any(given[0] == given[1])  # "random": a map of its own for each


def test_bad_actions_and_options_raise_one_clear_error():
    envs = FloatingPlatformVectorEnv(num_envs=2)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(num_envs, 9\) = \(2, 9\)"):
        envs.step(np.zeros((3, 9)))
    bad = np.zeros((2, 9), dtype=np.float32)
    bad[1, 4] = np.nan
    with pytest.raises(ValueError, match="env 1: entry 4 is nan"):
        envs.step(bad)
    with pytest.raises(ValueError, match="off the floor"):
        envs.reset(options={"start_state": [(0, 0, 0), (9.0, 0, 0)]})
    with pytest.raises(ValueError, match="unknown reset option 'platform'"):
        envs.reset(options={"platform": None})
    with pytest.raises(ValueError, match="unknown reset option 'reference'"):
        FloatingPlatformVectorEnv(num_envs=2, task="tracking").reset(options={"reference": {}})
    with pytest.raises(ValueError, match="num_envs"):
        FloatingPlatformVectorEnv(num_envs=0)
