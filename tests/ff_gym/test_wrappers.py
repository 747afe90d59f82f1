"""Wrappers for learning: 10 Hz decisions, goal-relative observations, domain randomization."""

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import ff_gym  # noqa: F401
from ff_gym.params import PLATFORMS_DIR
from ff_gym.wrappers import (
    DomainRandomization,
    EstimatedState,
    GoalRelativeObservation,
    SpeedShield,
    ValveRateDecisions,
    make_learning_env,
)

ALL_OPEN = np.ones(9, dtype=np.float32)
ALL_OPEN[0] = 0.0


@pytest.mark.parametrize(("level", "speed_limit_m_s"), [(0, None), (1, None), (2, None), (3, 0.1)])
def test_every_level_passes_both_env_checkers(level, speed_limit_m_s):
    env = make_learning_env(level=level, speed_limit_m_s=speed_limit_m_s)
    check_env(env, skip_render_check=True)
    sb3_check_env(env)
    env.close()


@pytest.mark.parametrize("level", [0, 3])
def test_a_seed_reproduces_a_randomized_episode(level):
    runs = []
    for _ in range(2):
        env = make_learning_env(level=level)
        env.action_space.seed(4)
        observations = [env.reset(seed=11)[0]]
        for _ in range(20):
            observations.append(env.step(env.action_space.sample())[0])
        runs.append(np.array(observations))
        env.close()
    assert np.array_equal(runs[0], runs[1])


@pytest.mark.parametrize("level", [0, 3])
def test_every_level_draws_a_new_floor_map_each_episode(level):
    env = make_learning_env(level=level)
    maps = []
    for seed in (5, None, None):
        env.reset(seed=seed)
        maps.append(env.unwrapped.heightmap.heights_m)
    assert not np.array_equal(maps[0], maps[1]) and not np.array_equal(maps[1], maps[2])
    env.close()


def test_one_decision_is_one_valve_slot_and_sums_the_rewards():
    inner = gym.make("FloatingPlatform-v0")
    env = ValveRateDecisions(inner)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(ALL_OPEN)
    assert info["time_s"] == pytest.approx(0.1)
    assert info["valves_open"].all()  # the action reached the slot start
    assert math.isfinite(reward)


def test_decisions_on_a_file_with_valve_timing_limits_need_the_continuous_actions():
    """The slot decisions make their valves legal by re-encoding the action, which only the
    continuous form can; the other forms are refused on such a file, not on the shipped."""
    dfki = PLATFORMS_DIR / "reacsa_dfki.toml"
    with pytest.raises(ValueError, match="valve timing limits needs the env's continuous"):
        ValveRateDecisions(
            gym.make("FloatingPlatform-v0", platform=dfki, action_type="multibinary")
        )
    ValveRateDecisions(gym.make("FloatingPlatform-v0", action_type="multibinary")).close()


def test_goal_relative_observation_is_in_the_body_frame():
    env = GoalRelativeObservation(
        EstimatedState(gym.make("FloatingPlatform-v0", sensor_noise=False))
    )
    observation, _ = env.reset(seed=0, options={"start_state": (1.0, 0.0, math.pi / 2)})
    # The goal (origin) is 1 m along world -x: with the body turned +90 deg, that is body +y.
    assert observation[:2] == pytest.approx([0.0, 1.0], abs=1e-6)
    assert observation[2:4] == pytest.approx([math.sin(-math.pi / 2), math.cos(-math.pi / 2)])
    assert np.all(np.abs(observation[4:7]) < 1e-6)


def test_randomization_levels_change_what_they_say():
    nominal = gym.make("FloatingPlatform-v0").unwrapped.nominal_params
    seen = {}
    for level in (0, 1, 2, 3):
        env = DomainRandomization(gym.make("FloatingPlatform-v0"), level)
        env.reset(seed=5)
        *_, info = env.step(ALL_OPEN)
        base = env.unwrapped
        seen[level] = (base.params, info["valve_thrust_n"])
        env.close()
    params, thrust = seen[0]
    assert params == nominal and np.allclose(thrust, 10.0)
    params, thrust = seen[1]
    assert params.body == nominal.body and not np.allclose(thrust, 10.0)
    assert params.sensors != nominal.sensors
    params, thrust = seen[2]
    assert params.body.mass_kg != nominal.body.mass_kg
    assert 0.9 <= params.body.mass_kg / nominal.body.mass_kg <= 1.1
    params, thrust = seen[3]
    assert np.sum(thrust == 0.0) == 1  # one failed valve


def test_platform_reset_option_is_checked_and_not_sticky():
    env = gym.make("FloatingPlatform-v0")
    base = env.unwrapped
    heavier = dataclasses.replace(
        base.nominal_params, body=dataclasses.replace(base.nominal_params.body, mass_kg=300.0)
    )
    env.reset(seed=0, options={"platform": heavier})
    assert base.params.body.mass_kg == 300.0
    env.reset(seed=0)
    assert base.params is base.nominal_params
    smaller_floor = dataclasses.replace(
        base.nominal_params,
        floor=dataclasses.replace(
            base.nominal_params.floor, size_m=(3.0, 3.0), start_half_extent_m=(1.0, 1.0)
        ),
    )
    with pytest.raises(ValueError, match="floor differs"):
        env.reset(options={"platform": smaller_floor})
    with pytest.raises(ValueError, match="valve_thrust_n"):
        env.reset(options={"valve_thrust_n": [10.0] * 7})
    with pytest.raises(ValueError, match="level"):
        DomainRandomization(env, 7)


# Valves 0 and 5 both push along body +y, with opposite torque arms: a pure push.
PUSH_BODY_Y = -np.ones(9, dtype=np.float32)
PUSH_BODY_Y[[0, 1, 6]] = (0.0, 1.0, 1.0)
BRAKE_BODY_Y = -np.ones(9, dtype=np.float32)
BRAKE_BODY_Y[[0, 2, 5]] = (0.0, 1.0, 1.0)  # valves 1 and 4: body -y


def _shielded_env(speed_limit_m_s: float | None) -> gym.Env:
    return make_learning_env(speed_limit_m_s=speed_limit_m_s, sensor_noise=False)


FLAT_START = {"start_state": (0.0, -3.0, 0.0), "floor": "flat"}  # overrides the floor draw


def test_the_speed_shield_holds_the_speed_at_its_limit_and_lets_braking_through():
    speeds = {}
    for limit in (None, 0.1):
        env = _shielded_env(limit)
        env.reset(seed=1, options=FLAT_START)
        shielded = 0
        for _ in range(60):  # 6 s of full push: an unshielded platform reaches ~0.5 m/s
            *_, info = env.step(PUSH_BODY_Y)
            shielded += int(info.get("valves_shielded", np.zeros(8)).sum())
        speeds[limit] = float(np.hypot(*info["state"][3:5]))
        if limit is not None:
            assert shielded > 0
            *_, info = env.step(BRAKE_BODY_Y)  # above the limit braking is never blocked
            assert not info["valves_shielded"].any()
            assert np.hypot(*info["state"][3:5]) < speeds[limit]
        env.close()
    assert speeds[None] > 0.4
    # a slot's push is 2 x 10 N x 0.1 s / 221.67 kg = 0.009 m/s past the last check
    assert 0.09 < speeds[0.1] <= 0.1 + 0.01


def test_the_shield_charges_the_valve_time_it_closed_at_its_price():
    """The same pushes with and without a price on shielded valve-seconds: the rewards
    differ by exactly the price times the slot times the valves closed."""
    from ff_gym.env import RewardWeights

    rewards, closed = {}, []
    for price in (0.0, 2.0):
        env = make_learning_env(
            speed_limit_m_s=0.1,
            sensor_noise=False,
            reward_weights=RewardWeights(shielded_per_valve_s=price),
        )
        env.reset(seed=1, options=FLAT_START)
        rewards[price] = []
        for _ in range(60):
            _, reward, *_, info = env.step(PUSH_BODY_Y)
            rewards[price].append(reward)
            if price:
                closed.append(int(info["valves_shielded"].sum()))
        env.close()
    assert sum(closed) > 0
    charged = np.subtract(rewards[0.0], rewards[2.0])
    np.testing.assert_allclose(charged, 2.0 * 0.1 * np.array(closed), atol=1e-12)


def test_the_speed_shield_passes_an_action_through_below_its_limit():
    for limit in (None, 0.5):
        env = _shielded_env(limit)
        env.reset(seed=1, options=FLAT_START)
        for _ in range(20):
            observation, *_ = env.step(PUSH_BODY_Y)
        if limit is None:
            unshielded = observation
        env.close()
    assert np.array_equal(observation, unshielded)


def test_the_speed_shield_refuses_a_bad_limit_or_env():
    inner = ValveRateDecisions(EstimatedState(gym.make("FloatingPlatform-v0")))
    for limit in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="speed_limit_m_s"):
            SpeedShield(inner, limit)
    binary = ValveRateDecisions(
        EstimatedState(gym.make("FloatingPlatform-v0", action_type="multibinary"))
    )
    with pytest.raises(ValueError, match="continuous actions"):
        SpeedShield(binary, 0.1)
    with pytest.raises(ValueError, match="EstimatedState"):
        SpeedShield(gym.make("FloatingPlatform-v0"), 0.1)
    env = SpeedShield(inner, 0.1)
    env.reset(seed=0)
    bad = PUSH_BODY_Y.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(bad)
