"""The batched simulator held against the pymunk env it batches.

Noise off, both are driven by the same seeded valve and wheel inputs on the same floor map
with the same disturbances, and their states are compared over 60 s. Both move the body
with the exact step of `ff_gym.rigid_body` (math on floats, numpy on arrays), so what
separates them is rounding: numpy's and libm's cos/sin differ in the last bit, and the
batched valve wrench is a matrix product summed in another order. Grown over 6000 steps
that stays below 1e-9 m and 1e-9 rad; the bound is set there, five orders of magnitude
under the 0.1 mm both are held to against eq. 3 (tests/ff_gym/test_physics.py).
"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

import ff_gym  # noqa: F401  (registers the envs)
from ff_gym.disturbances import ImpulseDisturbance, WrenchProfile
from ff_gym.env import RewardWeights
from ff_gym.floor import random_heightmap
from ff_gym.params import load_platform
from ff_gym.vector import FloatingPlatformVectorEnv
from ff_gym.vector.learning import LearningVectorEnv
from ff_gym.wrappers import make_learning_env

PARAMS = load_platform()
SLOT = PARAMS.rates.steps_per_valve_slot
BOUND = 1e-9
STARTS = [(0.3, -1.0, 0.4), (-0.8, 2.0, -2.5), (1.2, 0.5, 3.0)]
FIDELITY = {"valve_delay_s": 0.025, "thrust_decay": True, "wheel_friction": True}


def random_inputs(seed: int, steps: int, count: int, duty: float = 0.3) -> np.ndarray:
    """Continuous actions (steps, count, 9): valve bits held per slot, wheel torque per step."""
    rng = np.random.default_rng(seed)
    actions = np.empty((steps, count, 9), dtype=np.float32)
    actions[:, :, 0] = rng.uniform(-1, 1, (steps, count))
    valves = rng.random((steps // SLOT + 1, count, 8)) < duty
    actions[:, :, 1:] = np.where(np.repeat(valves, SLOT, axis=0)[:steps], 1.0, -1.0)
    return actions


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
    actions = random_inputs(0, steps, len(STARTS))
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
    actions = random_inputs(3, steps, 1, duty=0.5)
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


def test_with_noise_on_the_statistics_agree():
    """Sensor noise, dropouts and latency on: the dropout rate and the measurement error's
    spread of 32 batched platforms against 32 pymunk envs, same inputs."""
    count, steps = 32, 500
    kwargs = {"sensor_dropout": 0.2, "sensor_latency_s": 0.02, "floor": "flat"}
    actions = random_inputs(1, steps, count)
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
    push[:, [1, 2]] = 1.0  # two valves pushing the same way (body +y)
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
    the same observations, rewards and episode ends decision by decision, shield on; on a
    calibrated file too (the estimator's input and the shield use its valves)."""
    heightmap = random_heightmap(PARAMS.floor, np.random.default_rng(8))
    options = {"start_state": STARTS[1], "floor": heightmap}
    decisions = 300
    actions = random_inputs(2, decisions, 1, duty=0.4)[:, 0]
    kwargs = {
        "speed_limit_m_s": 0.05,
        "sensor_noise": False,
        "platform": platform,
        "reward_weights": RewardWeights(shielded_per_valve_s=1.0),  # its charge too
    }
    batched_env = LearningVectorEnv(num_envs=1, **kwargs)
    env = make_learning_env(**kwargs)
    batched, _ = batched_env.reset(seed=0, options=options)
    single, _ = env.reset(seed=0, options=options)
    shielded = 0
    for k in range(decisions):
        np.testing.assert_allclose(batched[0], single, atol=1e-5)
        batched, batched_reward, batched_end, _, batched_info = batched_env.step(actions[k : k + 1])
        single, reward, end, _, info = env.step(actions[k])
        assert batched_reward[0] == pytest.approx(reward, abs=1e-6)
        assert batched_end[0] == end
        assert np.array_equal(batched_info["valves_shielded"][0], info["valves_shielded"])
        shielded += int(info["valves_shielded"].sum())
    assert shielded > 0  # the shield was exercised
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


def test_every_platform_gets_its_own_floor_map_each_episode():
    envs = LearningVectorEnv(num_envs=3)
    envs.reset(seed=0)
    floors = envs.simulation.physics.floors
    gradients = [floors.gradient(np.full(3, x), np.full(3, 0.5)) for x in (-1.0, 0.3)]
    assert len({float(g) for g in gradients[0][0]}) == 3  # three different maps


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
    with pytest.raises(ValueError, match="pose tasks"):
        FloatingPlatformVectorEnv(num_envs=2, task="tracking")
    with pytest.raises(ValueError, match="num_envs"):
        FloatingPlatformVectorEnv(num_envs=0)
