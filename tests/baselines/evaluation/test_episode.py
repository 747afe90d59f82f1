"""The episode runner on a scripted policy: actions, callbacks, how an episode ends."""

import gymnasium as gym
import numpy as np
import pytest

import ff_gym  # noqa: F401
from baselines.evaluation.episode import run_episode
from baselines.policies import ScriptedPolicy


@pytest.fixture
def env():
    env = gym.make("FloatingPlatform-v0", max_episode_steps=50, floor="flat")
    yield env
    env.close()


def open_valve(env, valve: int):
    form = env.unwrapped.action_form
    count = env.unwrapped.params.thrusters.count
    return form.encode(0.0, tuple(i == valve for i in range(count)))


def test_a_scripted_policy_runs_to_the_time_limit(env):
    steps_per_slot = env.unwrapped.params.rates.steps_per_valve_slot
    actions = [open_valve(env, 2)] * steps_per_slot  # one slot of valve 2, then idle
    seen = []
    log = run_episode(env, ScriptedPolicy(env, actions), seed=0, on_step=seen.append)
    assert log.end_reason == "time_limit" and log.truncated
    assert len(seen) == 50 == len(log.times_s) - 1
    slot_s = steps_per_slot * env.unwrapped.dt
    expected = np.zeros(env.unwrapped.params.thrusters.count)
    expected[2] = slot_s
    np.testing.assert_allclose(log.valve_open_time_s, expected)
    assert log.valves[:steps_per_slot, 2].all() and not log.valves[steps_per_slot:].any()
    summary = log.summary()
    assert summary["end_reason"] == "time_limit" and not summary["success"]
    assert summary["propellant"]["propellant_ratio"] != summary["propellant"]["propellant_ratio"]
    assert log.policy == {"policy": "scripted", "actions": steps_per_slot}


def test_should_stop_ends_the_episode_cleanly(env):
    calls = []

    def should_stop() -> bool:
        calls.append(1)
        return len(calls) > 7

    log = run_episode(env, ScriptedPolicy(env), seed=0, should_stop=should_stop)
    assert log.end_reason == "stopped" and not (log.terminated or log.truncated)
    assert len(log.times_s) == 8  # the reset and seven steps
    assert log.summary()["simulated_s"] == pytest.approx(7 * env.unwrapped.dt)


def test_leaving_the_floor_and_success_are_end_reasons():
    env = gym.make("FloatingPlatform-v0", max_episode_steps=3000, floor="flat")
    fence_x = env.unwrapped.params.floor.size_m[0] / 2 - env.unwrapped.params.body.radius_m
    start = (fence_x - 0.01, 0.0, 0.0, 0.2, 0.0, 0.0, env.unwrapped.params.wheel.start_speed_rad_s)
    log = run_episode(env, ScriptedPolicy(env), seed=0, options={"start_state": start})
    assert log.end_reason == "off_floor" and log.off_floor
    goal = (0.0, 0.0, 0.0)
    log = run_episode(env, ScriptedPolicy(env), seed=0, options={"start_state": goal})
    assert log.end_reason == "success" and log.time_to_success_s > 0
    env.close()


def test_wheel_saturation_counts_the_100_hz_states(env):
    """A wheel started at rest stays at rest with no torque: saturated all episode."""
    start = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    log = run_episode(env, ScriptedPolicy(env), seed=0, options={"start_state": start})
    assert log.wheel_saturated_s() == pytest.approx(len(log.times_s) * env.unwrapped.dt)


def test_the_time_series_is_written_as_csv_with_named_columns(tmp_path):
    env = gym.make("FloatingPlatform-v0", floor="flat", max_episode_steps=30)
    open_valve_0 = np.array([0.0, 1.0] + [-1.0] * 7, dtype=np.float32)
    log = run_episode(env, ScriptedPolicy(env, [open_valve_0] * 30), seed=3)
    path = log.write_csv(tmp_path / "run.csv")
    header = path.read_text().splitlines()[0].split(",")
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    assert header[:2] == ["time_s", "true_x_m"] and header[-1] == "wheel_torque_nm"
    assert table.shape == (31, len(header)) and "valve_7" in header
    np.testing.assert_allclose(table[:, 0], log.times_s)
    np.testing.assert_allclose(table[:, header.index("true_vx_m_s")], log.states[:, 3], rtol=1e-8)
    assert table[:, header.index("valve_0")].max() == 1.0
    assert not list(tmp_path.glob("*.partial*"))
