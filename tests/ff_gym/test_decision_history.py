"""The decision history: what a step pushes, how an episode starts, and that the pymunk
stack and the batched env (autoreset included) compute the same observation."""

import numpy as np
import pytest

from ff_gym.decision_history import DecisionHistory, applied_command
from ff_gym.params import PLATFORMS_DIR
from ff_gym.valve_timing import RULES
from ff_gym.vector.learning import LearningVectorEnv
from ff_gym.wrappers import GOAL_RELATIVE_SCALES, make_learning_env

SIZE = len(GOAL_RELATIVE_SCALES)
IDLE = [0.0] + [-1.0] * 8


def test_a_push_shifts_the_observations_and_commands_newest_first():
    history = DecisionHistory(count=2, length=2, observation_size=3, command_size=3)
    first = history.start(np.arange(2), np.array([[1.0, 1, 1], [2.0, 2, 2]]))
    idle = [0.0, -1.0, -1.0]
    np.testing.assert_array_equal(first[0], [1, 1, 1] * 3 + idle * 2)
    command = applied_command(np.array([0.5, -0.25]), np.array([[True, False], [False, True]]))
    pushed = history.push(np.array([[3.0, 3, 3], [4.0, 4, 4]]), command)
    np.testing.assert_array_equal(pushed[0], [3, 3, 3, 1, 1, 1, 1, 1, 1, 0.5, 1, -1, *idle])
    np.testing.assert_array_equal(pushed[1], [4, 4, 4, 2, 2, 2, 2, 2, 2, -0.25, -1, 1, *idle])
    restarted = history.start(np.array([1]), np.array([[9.0, 9, 9]]))  # platform 0 untouched
    np.testing.assert_array_equal(restarted[0], [9, 9, 9] * 3 + idle * 2)
    again = history.push(np.zeros((2, 3)), command)
    np.testing.assert_array_equal(again[0, 3:9], [3, 3, 3, 1, 1, 1])


@pytest.mark.parametrize("length", [0, -1, 1.5, True])
def test_a_bad_history_length_is_refused(length):
    with pytest.raises(ValueError, match="history length"):
        DecisionHistory(1, length, 3, 3)


def test_a_valve_the_shield_closed_is_recorded_closed():
    env = make_learning_env(speed_limit_m_s=0.02, sensor_noise=False, history=1)
    assert env.observation_space.shape == (2 * SIZE + 9,)
    env.reset(seed=3, options={"start_state": (0.0, -3.0, 0.0), "floor": "flat"})
    push = np.full(9, -1.0, dtype=np.float32)
    push[0], push[[1, 6]] = 0.02, 1.0  # valves 0 and 5 push body +y: past the limit soon
    for _ in range(30):
        observation, *_, info = env.step(push)
        command = observation[2 * SIZE :]
        assert command[0] == pytest.approx(0.02)
        np.testing.assert_array_equal(command[1:] > 0, (push[1:] > 0) & ~info["valves_shielded"])
        if info["valves_shielded"].any():
            break
    assert info["valves_shielded"].any()  # the shield closed one and it shows
    env.close()


def test_the_batched_history_is_the_wrappers_and_restarts_with_each_episode():
    """Noise off, one start: the batched env's history observation is the wrapper stack's
    decision by decision; after its autoreset the new episode's history is its first
    observation and idle commands, and the final observation carries the last command."""
    options = {"start_state": (1.9, 0.0, 0.0), "floor": "flat"}
    kwargs = {"sensor_noise": False, "history": 2, "max_episode_s": 2.0}
    batched_env = LearningVectorEnv(num_envs=1, **kwargs)
    env = make_learning_env(**kwargs)
    batched, _ = batched_env.reset(seed=0, options=options)
    single, _ = env.reset(seed=0, options=options)
    rng = np.random.default_rng(5)
    for _ in range(20):
        np.testing.assert_allclose(batched[0], single, atol=1e-5)
        action = np.where(rng.random(9) < 0.3, 1.0, -1.0).astype(np.float32)
        action[0] = rng.uniform(-1, 1)
        batched, *_, info = batched_env.step(action[None])
        single, *_, truncated, _ = env.step(action)
    assert truncated and info["_final_obs"][0]  # the 20 s limit ended both
    final = info["final_obs"][0]
    np.testing.assert_allclose(final, single, atol=1e-5)
    np.testing.assert_allclose(
        final[3 * SIZE : 3 * SIZE + 9], applied_command(action[0], action[1:] > 0)
    )
    restarted = batched[0]
    np.testing.assert_array_equal(restarted[SIZE : 2 * SIZE], restarted[:SIZE])
    np.testing.assert_array_equal(restarted[3 * SIZE :], IDLE * 2)
    env.close()


def test_under_valve_timing_limits_both_backends_record_the_valves_that_opened():
    """DFKI's limits with a two-slot minimum on-time (every rule binds on random commands),
    shield on: the learning stack sends the plant legal valves on both backends (the plant
    changes none), the history records them (not the commands), and the batched history
    is the wrappers' decision by decision."""
    kwargs = {
        "sensor_noise": False,
        "history": 1,
        "speed_limit_m_s": 0.05,
        "platform": PLATFORMS_DIR / "reacsa_dfki.toml",
        "platform_overrides": {"thrusters.min_on_time_s": 0.2},
    }
    options = {"start_state": (0.5, -1.0, 0.3), "floor": "flat"}
    batched_env = LearningVectorEnv(num_envs=1, **kwargs)
    env = make_learning_env(**kwargs)
    batched, _ = batched_env.reset(seed=0, options=options)
    single, _ = env.reset(seed=0, options=options)
    rng = np.random.default_rng(5)
    overruled = 0
    for _ in range(80):
        np.testing.assert_allclose(batched[0], single, atol=1e-5)
        action = np.where(rng.random(9) < 0.5, 1.0, -1.0).astype(np.float32)
        action[0] = rng.uniform(-1, 1)
        batched, *_, batched_info = batched_env.step(action[None])
        single, *_, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated)
        opened = single[2 * SIZE + 1 :] > 0
        np.testing.assert_array_equal(opened, info["valves_open"])
        np.testing.assert_array_equal(batched_info["valves_shielded"][0], info["valves_shielded"])
        overruled += int(np.sum(opened != ((action[1:] > 0) & ~info["valves_shielded"])))
    assert overruled > 10  # the rule did bind, and the history shows what it left
    assert info["valve_timing_episode"] == dict.fromkeys(RULES, 0)
    assert not batched_env.simulation.physics.valves.timer.episode_changes.any()
    env.close()
