"""FloatingPlatform env: Gymnasium and SB3 contracts, seeding, episode ends, info, options."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import ff_gym
from ff_gym.actions import ActionError
from ff_gym.disturbances import ImpulseDisturbance
from ff_gym.env import FloatingPlatformEnv, RewardWeights
from ff_gym.floor import HeightmapError
from ff_gym.tasks import TaskError

ENV_IDS = ["FloatingPlatform-v0", "FloatingPlatformStabilize-v0", "FloatingPlatformTracking-v0"]
ACTION_TYPES = ["continuous", "multibinary", "multidiscrete"]
INFO_KEYS = {
    "time_s",
    "state",
    "valves_open",
    "valve_thrust_n",
    "valve_open_time_s",
    "valve_impulse_n_s",
    "commanded_input",
    "wheel_torque_nm",
    "position_error_m",
    "speed_error_m_s",
    "yaw_error_rad",
    "yaw_rate_error_rad_s",
    "is_success",
    "off_floor",
    "measurement_fresh",
    "slot_phase",
    "safety_stop",
    "success_time_s",
    "success_hold_s",
    "success_sets",
    "targets_passed",
    "clearance_m",
}


def hold_action(valves=(), torque=0.0):
    """Continuous action: these valves open, wheel torque fraction `torque`."""
    action = -np.ones(9, dtype=np.float32)
    action[0] = torque
    for valve in valves:
        action[1 + valve] = 1.0
    return action


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_gymnasium_and_sb3_checkers_pass(env_id, action_type):
    env = gym.make(env_id, action_type=action_type)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(gym.make(env_id, action_type=action_type).unwrapped, warn=True)


def test_registered_ids_have_time_limits_in_seconds():
    for env_id in ENV_IDS:
        env = gym.make(env_id)
        base = env.unwrapped
        limit_s = min(base.max_episode_s, base.task.end_time_s())
        assert 75.0 <= limit_s <= 150.0, env_id  # tracking: its default line's end + 15 s
        assert env.spec.max_episode_steps is None  # the env's own limit, not a step count


def test_the_time_limit_truncates_at_max_episode_s():
    env = FloatingPlatformEnv(task="stabilize", floor="flat", max_episode_s=0.5)
    env.reset(seed=0)
    ends = [env.step(hold_action())[2:4] for _ in range(50)]
    assert ends[-1] == (False, True) and all(end == (False, False) for end in ends[:-1])
    with pytest.raises(ValueError, match="max_episode_s must be > 0"):
        FloatingPlatformEnv(max_episode_s=0.0)


def test_simulation_options_are_refused_with_another_plant():
    with pytest.raises(ValueError, match="'floor' is a simulation option"):
        FloatingPlatformEnv(plant=lambda params: None, floor="flat")


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_steps_every_copy(mode):
    envs = gym.make_vec("FloatingPlatform-v0", num_envs=2, vectorization_mode=mode)
    observations, _ = envs.reset(seed=[1, 2])
    assert observations.shape == (2, 11)
    assert not np.allclose(observations[0], observations[1])
    for _ in range(20):
        observations, rewards, _, _, infos = envs.step(envs.action_space.sample())
    assert observations.shape == (2, 11) and rewards.shape == (2,)
    assert infos["state"].shape == (2, 7)
    envs.close()


def rollout(seed, steps=400, **kwargs):
    env = gym.make("FloatingPlatform-v0", thrust_spread=True, sensor_dropout=0.05, **kwargs)
    env.action_space.seed(seed)
    observation, info = env.reset(seed=seed)
    trace = [observation, info["state"]]
    for _ in range(steps):
        observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
        trace += [observation, np.array([reward]), info["state"], info["valve_impulse_n_s"]]
        if terminated or truncated:
            break
    return np.concatenate([np.ravel(t) for t in trace])


def test_seeded_episode_is_reproduced_bit_for_bit():
    first, second = rollout(11), rollout(11)
    assert first.shape == second.shape
    assert first.tobytes() == second.tobytes()
    assert rollout(12).tobytes() != first.tobytes()


def test_default_floor_is_the_same_map_for_every_env_and_seed():
    a, b = FloatingPlatformEnv(), FloatingPlatformEnv(floor_seed=1)
    a.reset(seed=1)
    b.reset(seed=1)
    assert np.array_equal(a.heightmap.heights_m, FloatingPlatformEnv().heightmap.heights_m)
    assert not np.array_equal(a.heightmap.heights_m, b.heightmap.heights_m)


def test_start_distribution_is_the_papers():
    env = FloatingPlatformEnv(sensor_noise=False)
    starts = np.array([env.reset(seed=s)[1]["state"] for s in range(300)])
    assert np.all(np.abs(starts[:, 0]) <= 2) and np.all(np.abs(starts[:, 1]) <= 4)
    assert np.all(np.abs(starts[:, 2]) <= math.pi)
    assert starts[:, 0].std() == pytest.approx(4 / math.sqrt(12), rel=0.15)
    assert starts[:, 1].std() == pytest.approx(8 / math.sqrt(12), rel=0.15)
    np.testing.assert_array_equal(starts[:, 3:6], 0.0)
    np.testing.assert_array_equal(starts[:, 6], 27.2)


def test_leaving_the_floor_terminates_as_failure():
    env = gym.make("FloatingPlatform-v0", floor="flat")
    env.reset(seed=0, options={"start_state": [2.0, 0.0, 0.0, 0.5, 0.0, 0.0, 27.2]})
    steps, terminated = 0, False
    while not terminated and steps < 100:
        _, reward, terminated, truncated, info = env.step(hold_action())
        steps += 1
    assert terminated and not truncated and info["off_floor"]
    assert steps == 11  # 0.05 m of margin at 0.5 m/s: the 11th step crosses
    assert reward < -5  # the failure penalty
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.step(hold_action())


def test_entering_the_success_set_terminates_with_the_bonus():
    env = gym.make("FloatingPlatform-v0", floor="flat", sensor_noise=False)
    _, info = env.reset(seed=0, options={"start_state": [0.03, 0.0, 0.02]})
    assert info["is_success"]
    _, reward, terminated, truncated, info = env.step(hold_action())
    assert terminated and not truncated and info["is_success"] and not info["off_floor"]
    assert reward > 9


def test_overspeed_costs_each_metre_travelled_above_the_speed_limit():
    start = {"start_state": [0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 27.2]}
    rewards = {}
    for overspeed_per_m in (0.0, 10.0):
        weights = RewardWeights(overspeed_per_m=overspeed_per_m, speed_limit_m_s=0.1)
        env = gym.make("FloatingPlatform-v0", floor="flat", reward_weights=weights)
        env.reset(seed=0, options=start)
        steps = [env.step(hold_action()) for _ in range(20)]
        rewards[overspeed_per_m] = np.array([step[1] for step in steps])
        speeds = np.array([step[4]["speed_error_m_s"] for step in steps])
    dt = env.unwrapped.dt
    assert speeds.min() > 0.25  # coasting well above the limit
    np.testing.assert_allclose(rewards[0.0] - rewards[10.0], 10.0 * (speeds - 0.1) * dt, rtol=1e-9)


def test_success_needs_every_threshold():
    env = FloatingPlatformEnv(floor="flat", sensor_noise=False)
    for start in (
        [0.06, 0, 0],
        [0, 0, 0.06],
        [0, 0, 0, 0.06, 0, 0, 27.2],
        [0, 0, 0, 0, 0, 0.06, 27.2],
    ):
        _, info = env.reset(seed=0, options={"start_state": start})
        assert not info["is_success"], start


def test_stabilize_task_is_truncated_by_its_time_limit_not_terminated():
    env = gym.make("FloatingPlatformStabilize-v0", max_episode_steps=300, floor="flat")
    _, info = env.reset(seed=0)
    np.testing.assert_allclose(info["state"][:6], 0.0)
    for _ in range(300):
        _, _, terminated, truncated, info = env.step(hold_action())
        assert not terminated
    assert truncated
    # The paper's impulse at t = 0: 5 N s on 221.67 kg in x and y, 1 N m s on the yaw.
    assert info["state"][3] == pytest.approx(5.0 / 221.67, rel=1e-6)
    assert info["state"][5] == pytest.approx(1.0 / 12.223, rel=1e-6)


def test_tracking_task_follows_its_reference_and_ends_after_settling():
    times = np.array([0.0, 1.0, 2.0])
    states = np.zeros((3, 7))
    states[:, 0] = [0.0, 0.1, 0.2]
    states[:, 3] = [0.1, 0.1, 0.0]
    states[:, 6] = 27.2
    env = FloatingPlatformEnv(
        task="tracking", reference={"times_s": times, "states": states}, floor="flat"
    )
    observation, _ = env.reset(seed=0)
    np.testing.assert_allclose(observation[4:], states[0])
    steps = 0
    truncated = terminated = False
    while not (terminated or truncated):
        observation, _, terminated, truncated, info = env.step(hold_action())
        steps += 1
        if steps == 100:
            np.testing.assert_allclose(observation[4:], states[1], atol=1e-12)
    assert truncated and not terminated
    assert info["time_s"] == pytest.approx(2.0 + env.task.settle_s)


def test_info_reports_valves_and_propellant():
    env = FloatingPlatformEnv(floor="flat")
    _, info = env.reset(seed=0)
    assert set(info) == INFO_KEYS
    for _ in range(25):  # slots 0, 1 and half of 2 with valves 0 and 5 open
        _, _, _, _, info = env.step(hold_action(valves=(0, 5), torque=0.5))
    assert set(info) == INFO_KEYS
    np.testing.assert_array_equal(info["valves_open"], [1, 0, 0, 0, 0, 1, 0, 0])
    np.testing.assert_allclose(info["valve_open_time_s"], [0.25, 0, 0, 0, 0, 0.25, 0, 0])
    np.testing.assert_allclose(info["valve_impulse_n_s"], [2.5, 0, 0, 0, 0, 2.5, 0, 0])
    np.testing.assert_allclose(info["commanded_input"], [0.25, 10, 0, 0, 0, 0, 10, 0, 0])
    assert info["wheel_torque_nm"] == pytest.approx(0.25)
    assert info["slot_phase"] == 5
    # The info arrays are copies: a later step must not change what was returned.
    before = info["valve_open_time_s"].copy()
    env.step(hold_action(valves=(0, 5)))
    np.testing.assert_array_equal(info["valve_open_time_s"], before)


def test_valve_command_is_sampled_at_slot_starts_only():
    env = FloatingPlatformEnv(floor="flat")
    env.reset(seed=0)
    env.step(hold_action())  # step 0: slot 0 closed
    for _ in range(9):
        _, _, _, _, info = env.step(hold_action(valves=(2,)))  # ignored until step 10
    assert info["valve_open_time_s"].sum() == 0
    _, _, _, _, info = env.step(hold_action(valves=(2,)))
    assert info["valve_open_time_s"][2] == pytest.approx(0.01)


def test_thrust_spread_is_drawn_per_episode_from_the_seed():
    """Every episode draws each valve's thrust around the file's 10 N with the spread
    (0.7 N): a seed repeats its draws, another seed gives others, and the thrusts of 100
    episodes (800 draws, each from a 0.1 s slot's impulse with every valve open) have the
    spread's statistics. The sample std of 800 normal draws has a relative standard error
    of 1 / sqrt(2 * 799) = 2.5%, so it lies within 10% of 0.7 N (4 standard errors) with
    probability 1 - 6e-5; the mean lies within 0.1 N of 10 N (4 standard errors of 0.025 N)
    likewise. Seed 0 gives 0.665 N and 10.019 N."""
    env = FloatingPlatformEnv(floor="flat", thrust_spread=True)
    spread = env.params.thrusters.thrust_spread_n
    assert spread == 0.7

    def slot_thrust(seed: int | None) -> np.ndarray:
        """Each valve's thrust (N) over the first slot of an episode, all valves open."""
        env.reset(seed=seed)
        for _ in range(10):
            _, _, _, _, info = env.step(hold_action(valves=range(8)))
        return info["valve_impulse_n_s"] / 0.1

    np.testing.assert_array_equal(slot_thrust(3), slot_thrust(3))
    assert not np.array_equal(slot_thrust(3), slot_thrust(4))
    thrusts = np.array([slot_thrust(0)] + [slot_thrust(None) for _ in range(99)])
    assert len(np.unique(thrusts)) == 800  # a new draw for every valve of every episode
    assert thrusts.std(ddof=1) == pytest.approx(spread, rel=0.1)
    assert thrusts.mean() == pytest.approx(10.0, abs=0.1)


CALIBRATION = {
    "thrusters.valve_thrust_n": [8.0, 12.0, 9.0, 11.0, 10.5, 9.5, 7.0, 13.0],
    "thrusters.valve_delay_s": 0.015,
}


def test_thrust_spread_is_drawn_around_the_files_valve_thrusts():
    """Same seed, same draws: with the spread on, a calibrated file's valves differ from
    the nominal file's by exactly the calibration."""
    drawn = []
    for overrides in (None, CALIBRATION):
        env = FloatingPlatformEnv(floor="flat", thrust_spread=True, platform_overrides=overrides)
        env.reset(seed=3)
        drawn.append(env.plant.physics.valves.thrust_n.copy())
    np.testing.assert_allclose(
        drawn[1] - drawn[0], np.array(CALIBRATION["thrusters.valve_thrust_n"]) - 10.0, atol=1e-12
    )
    assert np.std(drawn[0] - 10.0) > 0.1  # the spread was drawn


def test_a_calibrated_file_thrusts_and_reports_each_valve_as_calibrated():
    """Valves 1 and 6 open from step 0, 15 ms file delay plus 10 ms extra (option): the
    plant's thrust starts half a step into step 2 and holds each valve's own thrust;
    ``commanded_input`` (the estimator's input) knows only the file: 1.5 steps late."""
    env = FloatingPlatformEnv(floor="flat", valve_delay_s=0.01, platform_overrides=CALIBRATION)
    env.reset(seed=0)
    delivered, commanded = [], []
    for _ in range(20):
        _, _, _, _, info = env.step(hold_action(valves=(1, 6) if len(delivered) < 10 else ()))
        delivered.append(info["valve_thrust_n"][[1, 6]])
        commanded.append(info["commanded_input"][[2, 7]])
    own = np.array([12.0, 7.0])
    np.testing.assert_allclose(delivered[:2], 0.0)
    np.testing.assert_allclose(delivered[2], own / 2)
    np.testing.assert_allclose(delivered[3:12], np.tile(own, (9, 1)))
    np.testing.assert_allclose(delivered[12], own / 2)
    np.testing.assert_allclose(commanded[0], 0.0)
    np.testing.assert_allclose(commanded[1], own / 2)
    np.testing.assert_allclose(commanded[2:11], np.tile(own, (9, 1)))
    np.testing.assert_allclose(commanded[11], own / 2)
    np.testing.assert_allclose(commanded[12:], 0.0)
    np.testing.assert_allclose(info["valve_impulse_n_s"][[1, 6]], own * 0.1)


@pytest.mark.parametrize(
    ("floor", "expected_drift"),
    [("flat", 0.0), ({"tilt": (1e-3, 0.0)}, -9.81e-3)],
)
def test_reset_option_floor(floor, expected_drift):
    env = FloatingPlatformEnv(sensor_noise=False)
    env.reset(seed=0, options={"start_state": [1.0, 0, 0], "floor": floor})
    for _ in range(100):
        _, _, _, _, info = env.step(hold_action())
    assert info["state"][3] == pytest.approx(expected_drift * 1.0, abs=1e-12)


def test_reset_option_floor_from_file_and_random(tmp_path):
    heights = np.outer(np.ones(100), np.linspace(0, 0.005, 60))  # 1 mm/m along x at 0.1 m
    np.save(tmp_path / "floor.npy", heights)
    env = FloatingPlatformEnv(sensor_noise=False)
    env.reset(seed=0, options={"floor": {"path": str(tmp_path / "floor.npy"), "spacing_m": 0.1}})
    assert env.heightmap.heights_m.shape == (100, 60)
    default = env.heightmap
    env.reset(seed=5, options={"floor": "random"})
    first = env.heightmap.heights_m
    env.reset(seed=5, options={"floor": "random"})
    np.testing.assert_array_equal(env.heightmap.heights_m, first)
    assert not np.array_equal(first, default.heights_m)


def test_reset_option_disturbances_replace_the_defaults():
    env = FloatingPlatformEnv(floor="flat", sensor_noise=False)
    push = ImpulseDisturbance((100.0, 0.0), 0.0, start_s=0.0, duration_s=0.01)
    env.reset(seed=0, options={"start_state": [1.0, 0, 0], "disturbances": [push]})
    _, _, _, _, info = env.step(hold_action())
    assert info["state"][3] == pytest.approx(1.0 / 221.67)


def snapshot(env):
    physics = env.unwrapped.plant.physics
    return (
        physics.state,
        physics.time_s,
        env.unwrapped._step_index,
        env.unwrapped.heightmap,
        env.unwrapped.course,
    )


@pytest.mark.parametrize(
    ("options", "error", "message"),
    [
        ({"start": [0, 0, 0]}, ValueError, "unknown reset option 'start'"),
        ({"start_state": [0, 0]}, TaskError, "start_state must have 3"),
        ({"start_state": [0, 0, math.nan]}, TaskError, "NaN"),
        ({"start_state": [5.0, 0, 0]}, ValueError, "off the floor"),
        ({"goal_state": [0, 9.0, 0]}, ValueError, "goal_state .* off the floor"),
        ({"start_state": [0, 0, 0, 0, 0, 0, 99.0]}, ValueError, "exceeds the rated"),
        ({"floor": "bumpy"}, HeightmapError, "floor must be"),
        ({"floor": {"tilt": (1.0,)}}, HeightmapError, "tilt must be 2"),
        ({"floor": {"path": "/nonexistent.npy", "spacing_m": 0.1}}, HeightmapError, "cannot read"),
        (
            {"reference": {"times_s": [0, 1], "states": np.zeros((2, 7))}},
            ValueError,
            "needs the tracking task",
        ),
        ({"disturbances": [42]}, ValueError, "no impulse"),
        ({"goal_state": [0, 0, 0, 3.0, 0, 0, 27.2]}, ValueError, "goal_state speed exceeds"),
        ({"success_hold_s": -1.0}, ValueError, "success_hold_s must be a number of seconds >= 0"),
        ({"success_hold_s": math.inf}, ValueError, "success_hold_s must be finite"),
    ],
)
def test_bad_reset_options_raise_and_change_nothing(options, error, message):
    env = FloatingPlatformEnv()
    env.reset(seed=3)
    for _ in range(5):
        env.step(hold_action(valves=(1,)))
    before = snapshot(env)
    with pytest.raises(error, match=message):
        env.reset(seed=4, options=options)
    assert snapshot(env) == before
    env.step(hold_action())  # the episode goes on


def test_bad_tracking_reference_raises():
    env = FloatingPlatformEnv(task="tracking")
    with pytest.raises(TaskError, match="strictly increasing"):
        env.reset(options={"reference": {"times_s": [0, 1, 1], "states": np.zeros((3, 7))}})
    with pytest.raises(TaskError, match="shape"):
        env.reset(options={"reference": {"times_s": [0, 1], "states": np.zeros((2, 6))}})


@pytest.mark.parametrize(
    ("action_type", "action", "message"),
    [
        ("continuous", np.full(9, np.nan, dtype=np.float32), "NaN"),
        ("continuous", np.zeros(8, dtype=np.float32), r"shape \(9,\)"),
        ("continuous", np.zeros((1, 9), dtype=np.float32), r"shape \(9,\)"),
        (
            "continuous",
            np.array([0, 0, 0, 1.5, 0, 0, 0, 0, 0], dtype=np.float32),
            r"action\[3\] = 1.5 is outside",
        ),
        ("continuous", np.array([-np.inf] + [0] * 8), "outside"),
        ("continuous", ["a"] * 9, "numeric"),
        (
            "multibinary",
            np.array([0, 1, 0, 0, 0, 0, 0, 0, 2, 0]),
            r"action\[8\] = 2 is outside \[0, 1\]",
        ),
        ("multibinary", np.zeros(9, dtype=np.int8), r"shape \(10,\)"),
        (
            "multidiscrete",
            np.array([5, 0, 0, 0, 0, 0, 0, 0, 0]),
            r"action\[0\] = 5 is outside \[0, 4\]",
        ),
        ("multidiscrete", np.array([0.5, 0, 0, 0, 0, 0, 0, 0, 0]), "not an integer"),
    ],
)
def test_bad_actions_raise_and_change_nothing(action_type, action, message):
    env = FloatingPlatformEnv(action_type=action_type)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    before = snapshot(env)
    with pytest.raises(ActionError, match=message):
        env.step(action)
    assert snapshot(env) == before


def test_multibinary_and_multidiscrete_decode_to_torque_and_valves():
    env = FloatingPlatformEnv(action_type="multibinary", floor="flat")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1, 0, 0, 0, 0, 0, 0, 1, 0, 1], dtype=np.int8))
    np.testing.assert_allclose(info["commanded_input"], [-0.5, 10, 0, 0, 0, 0, 0, 0, 10])
    env = FloatingPlatformEnv(action_type="multidiscrete", wheel_levels=5, floor="flat")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([3, 0, 1, 0, 0, 0, 0, 0, 0]))
    np.testing.assert_allclose(info["commanded_input"], [0.25, 0, 10, 0, 0, 0, 0, 0, 0])


def test_observations_stay_in_the_observation_space():
    env = gym.make("FloatingPlatform-v0")
    observation, _ = env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(3000):
        assert env.observation_space.contains(observation)
        observation, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            observation, _ = env.reset()


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    actions=st.lists(
        st.lists(st.floats(-1.0, 1.0, width=32), min_size=9, max_size=9), min_size=1, max_size=300
    ),
    options=st.fixed_dictionaries(
        {
            "thrust_spread": st.booleans(),
            "thrust_decay": st.booleans(),
            "wheel_friction": st.booleans(),
            "valve_delay_s": st.sampled_from([0.0, 0.015, 0.03]),
        }
    ),
)
def test_random_action_sequences_never_give_a_nan_state(seed, actions, options):
    env = FloatingPlatformEnv(**options)
    env.reset(seed=seed)
    for action in actions:
        observation, reward, terminated, truncated, info = env.step(
            np.array(action, dtype=np.float32)
        )
        assert np.all(np.isfinite(observation)) and np.all(np.isfinite(info["state"]))
        assert math.isfinite(reward)
        assert abs(info["state"][6]) <= 54.5
        if terminated or truncated:
            env.reset()


@pytest.mark.parametrize("algorithm", ["PPO", "SAC"])
def test_stable_baselines3_trains_on_the_unwrapped_default_spaces(algorithm):
    """PPO and SAC accept the default spaces as they are: a few updates run end to end."""
    import stable_baselines3

    env = FloatingPlatformEnv()
    cls = getattr(stable_baselines3, algorithm)
    extra = (
        {"n_steps": 32, "batch_size": 32}
        if algorithm == "PPO"
        else {"learning_starts": 16, "batch_size": 16}
    )
    model = cls("MlpPolicy", env, seed=0, device="cpu", **extra)
    model.learn(total_timesteps=64)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)
    env.step(action)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"action_type": "joystick"}, "action_type must be one of"),
        ({"task": "dance"}, "task must be"),
        ({"valve_delay_s": -0.01}, "valve_delay_s"),
        ({"sensor_dropout": 1.5}, "dropout_probability"),
        ({"render_mode": "ascii"}, "render_mode must be one of"),
        ({"floor": "bumpy"}, "floor must be"),
        ({"platform_overrides": {"body.mass_kg": 0.0}}, "body.mass_kg: must be positive"),
        ({"action_type": "multidiscrete", "wheel_levels": 1}, "wheel_levels"),
        (
            {"task": "tracking", "reference": {"times_s": [0, 1], "states": np.full((2, 7), 9.0)}},
            "off the floor",
        ),
        ({"success_hold_s": -0.5}, "success_hold_s must be a number of seconds >= 0"),
        ({"task": "stabilize", "success_hold_s": 1.0}, "the 'stabilize' task never ends on"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("FloatingPlatform-v0", **kwargs)


def test_tasks_come_from_one_registry_with_their_own_time_limits():
    from ff_gym.tasks import TASKS

    ids = ff_gym.TASK_IDS.items()  # the dock task's REACSA carries a probe (its id's kwargs)
    limits = {name: gym.make(env_id).unwrapped.max_episode_s for env_id, name in ids}
    assert set(limits) == set(TASKS)
    assert limits == {
        "goal": 150.0,
        "position": 150.0,
        "stabilize": 120.0,
        "hold": 600.0,
        "waypoints": math.inf,  # each course sets its own
        "poses": math.inf,
        "obstacles": 200.0,
        "tracking": math.inf,
        "velocity": math.inf,
        "dock": 120.0,
        "debris": 120.0,
    }
    with pytest.raises(ValueError, match=r"task must be one of \('goal', 'position', "):
        FloatingPlatformEnv(task="orbit")


def test_a_tracking_episode_ends_at_its_references_end_plus_settling_however_long():
    times = np.array([0.0, 100.0, 200.0])
    states = np.zeros((3, 7))
    states[:, 6] = 27.2
    env = gym.make("FloatingPlatformTracking-v0", floor="flat", sensor_noise=False)
    env.reset(seed=0, options={"reference": {"times_s": times, "states": states}})
    truncated, steps = False, 0
    while not truncated:
        *_, terminated, truncated, info = env.step(hold_action())
        assert not terminated
        steps += 1
    assert info["time_s"] == pytest.approx(215.0) and steps == 21_500


def test_a_goal_episode_holds_after_first_entering_the_success_set():
    """Reset at the goal (inside the success set): without a hold the first step ends the
    episode; with ``success_hold_s`` 0.25 s it runs 25 steps more, ``success_time_s`` the
    first entry's time, the success bonus paid once; 0 is the paper's episode."""
    dt = FloatingPlatformEnv().dt
    ends = {}
    for hold_s in (None, 0.0, 0.25):
        env = FloatingPlatformEnv(floor="flat", sensor_noise=False)
        options = {"start_state": (0.0, 0.0, 0.0)}
        if hold_s is not None:
            options["success_hold_s"] = hold_s
        _, info = env.reset(seed=0, options=options)
        assert info["success_time_s"] is None and info["success_hold_s"] == (hold_s or 0.0)
        rewards, terminated, steps = [], False, 0
        while not terminated:
            _, reward, terminated, truncated, info = env.step(hold_action())
            rewards.append(reward)
            steps += 1
            assert not truncated
        assert info["success_time_s"] == pytest.approx(dt)
        assert sum(r > 5.0 for r in rewards) == 1 and rewards[0] > 9.0
        ends[hold_s] = (steps, rewards[0])
    assert ends[None] == ends[0.0] and ends[None][0] == 1
    assert ends[0.25][0] == 1 + 25


def test_the_wheel_band_price_is_paid_each_step_the_wheel_is_outside_its_band():
    rated = 54.5
    rewards = {}
    for price in (0.0, 2.0):
        for fraction in (0.5, 0.9):
            env = FloatingPlatformEnv(
                floor="flat",
                sensor_noise=False,
                reward_weights=RewardWeights(wheel_band_per_s=price),
            )
            state = (1.0, 1.0, 0.0, 0.0, 0.0, 0.0, fraction * rated)
            env.reset(seed=0, options={"start_state": state})
            rewards[price, fraction] = env.step(hold_action())[1]
    assert rewards[2.0, 0.5] == rewards[0.0, 0.5]  # inside 25-75% of rated: no price
    assert rewards[2.0, 0.9] == pytest.approx(rewards[0.0, 0.9] - 2.0 * 0.01, abs=1e-12)
