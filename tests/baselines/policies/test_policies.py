"""The policy seam: the shipped agent behind its pipeline, the loader and its errors."""

import shutil
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import ff_gym  # noqa: F401
from baselines.evaluation.episode import run_episode
from baselines.learning.agent import SavedAgent
from baselines.learning.config import TrainConfig
from baselines.learning.train import train
from baselines.policies import SHIPPED_AGENTS, AgentPolicy, load_policy
from baselines.policies.reference import ReferencePolicy, StackConfig
from ff_gym.decision_history import DecisionHistoryObservation
from ff_gym.inertial_estimation import InertialEstimator
from ff_gym.params import PLATFORMS_DIR
from ff_gym.wrappers import (
    DomainRandomization,
    EstimatedState,
    GoalRelativeObservation,
    SpeedShield,
    ValveRateDecisions,
)

AGENT = SHIPPED_AGENTS / "ppo-goal"


class ActionRecorder(gym.Wrapper):
    """Records every action that reaches the env, and the plant's valve timing changes."""

    def __init__(self, env):
        super().__init__(env)
        self.actions = []
        self.timing_changes = 0

    def step(self, action):
        self.actions.append(np.array(action, dtype=np.float64))
        result = self.env.step(action)
        self.timing_changes += sum(result[-1].get("valve_timing", {}).values())
        return result


@pytest.fixture(scope="module")
def shielded_agent(tmp_path_factory):
    """A briefly trained agent behind a 0.1 m/s speed shield (the shipped one has none),
    seeing the last two decisions as the shipped one does. Rollouts of 64 steps, one epoch:
    256 decisions trained, not SB3's default first rollout of 2,048 and its ten epochs."""
    directory = tmp_path_factory.mktemp("agents") / "shielded"
    config = TrainConfig(
        n_steps=64,
        batch_size=64,
        n_epochs=1,
        timesteps=256,
        envs=1,
        eval_every_steps=256,
        eval_episodes=1,
        speed_limit_m_s=0.1,
        history=2,
    )
    train(config, directory)
    return directory


CALIBRATION = {
    "platform_overrides": {
        "thrusters.valve_thrust_n": [8.0, 12.0, 9.0, 11.0, 10.5, 9.5, 7.0, 13.0],
        "thrusters.valve_delay_s": 0.015,
    }
}
IMU = {"platform": PLATFORMS_DIR / "reacsa_imu.toml", "observe_sensors": True}  # fused
TIMING = {  # DFKI's valve timing limits, the minimum on-time raised so that every rule binds
    "platform": PLATFORMS_DIR / "reacsa_dfki.toml",
    "platform_overrides": {"thrusters.min_on_time_s": 0.2},
}


@pytest.mark.parametrize(
    ("level", "which", "platform"),
    [
        (0, "shipped", {}),
        (0, "shielded", {}),
        (3, "shipped", {}),
        (3, "shielded", {}),
        (3, "shielded", CALIBRATION),
        (0, "shipped", TIMING),
        (3, "shielded", TIMING),
        (0, "shipped", IMU),
    ],
)
def test_the_agent_policy_acts_as_the_wrapper_stack_it_was_trained_behind(
    level, which, platform, shielded_agent
):
    """Same seeded episode: the 100 Hz policy and the learning wrappers (estimator, 10 Hz
    decisions, shield, goal-relative observation, history, normalization) send the env the same
    actions at every step, and the shield closes the same valve time; on a calibrated file
    too (the estimator's input and the shield use its valves' thrusts and delay); on a file
    with valve timing limits both send only legal valves (the plant changes none) and the
    history records those; on a file with an IMU both fly on the inertial filter."""
    directory = AGENT if which == "shipped" else shielded_agent
    agent = SavedAgent.load(directory)
    limit = agent.config.speed_limit_m_s
    assert (limit is None) == (which == "shipped")
    kwargs = {"max_episode_steps": 3000, **platform}
    stack_env = ActionRecorder(gym.make("FloatingPlatform-v0", **kwargs))
    estimated = EstimatedState(DomainRandomization(stack_env, level))
    stack = ValveRateDecisions(estimated)
    stack = GoalRelativeObservation(stack if limit is None else SpeedShield(stack, limit))
    if agent.config.history:
        stack = DecisionHistoryObservation(stack, agent.config.history)
    observation, _ = stack.reset(seed=11)
    shielded_s, overruled, done = 0.0, 0, False
    while not done:
        action = agent.decide(observation)
        observation, _, terminated, truncated, info = stack.step(action)
        shielded = info.get("valves_shielded", False)
        shielded_s += 0.1 * int(np.sum(shielded))
        overruled += int(np.sum(info["valves_open"] != ((action[1:] > 0) & ~shielded)))
        done = terminated or truncated
    assert (overruled > 0) == (platform is TIMING)  # the limits bound on the agent's valves

    policy_env = ActionRecorder(gym.make("FloatingPlatform-v0", **kwargs))
    env = DomainRandomization(policy_env, level)
    policy = load_policy(str(directory), env)
    assert isinstance(policy, AgentPolicy)
    log = run_episode(env, policy, seed=11)
    assert len(policy_env.actions) == len(stack_env.actions) > 100
    np.testing.assert_array_equal(np.array(policy_env.actions), np.array(stack_env.actions))
    assert policy_env.timing_changes == stack_env.timing_changes == 0
    summary = log.summary()
    if limit is not None:
        assert summary["shield"]["valve_time_shielded_s"] == pytest.approx(shielded_s)
    assert np.all(np.isfinite(log.estimates))  # its estimator is recorded
    inertial = isinstance(policy.estimator, InertialEstimator)
    assert inertial == isinstance(estimated.estimator, InertialEstimator) == (platform is IMU)


def test_the_agent_and_the_reference_give_the_same_metrics_record():
    env = gym.make("FloatingPlatform-v0", max_episode_steps=400)
    options = {"start_state": (0.4, -0.3, 0.5)}
    agent = run_episode(env, load_policy("ppo-goal", env), seed=2, options=options)
    reference = run_episode(env, load_policy("reference", env), seed=2, options=options)
    agent_keys = set(agent.summary()) - {"shield"}
    assert agent_keys == set(reference.summary()) - {"tvlqr"}
    assert agent.summary()["plan_duration_s"] != agent.summary()["plan_duration_s"]  # NaN
    assert agent.policy["policy"].endswith("ppo-goal") and agent.policy["algo"] == "ppo"
    # wheel saturation: the env-rate steps whose true wheel speed is at rated or stopped
    rated = env.unwrapped.params.wheel.rated_speed_rad_s
    for log in (agent, reference):
        speeds = np.abs(log.states[:, 6])
        steps = np.count_nonzero((speeds >= rated - 1e-6) | (speeds <= 1e-6))
        assert log.summary()["wheel_saturated_s"] == pytest.approx(steps * env.unwrapped.dt)
        assert len(speeds) == len(log.times_s) == round(log.times_s[-1] / env.unwrapped.dt) + 1


def test_the_loader_resolves_every_kind_of_name():
    env = gym.make("FloatingPlatform-v0")
    reference = load_policy("reference", env)
    assert isinstance(reference, ReferencePolicy)
    assert reference.describe() == {
        "policy": "reference",
        "follower": "tvlqr",
        "disturbance_feedforward": False,
        "modulation": "valve",
        "floor_feedforward": False,
    }
    mpc = load_policy("reference:mpc", env)
    assert mpc.describe()["follower"] == "mpc" and mpc.describe()["modulation"] == "wrench"
    no_feedforward = load_policy("reference:mpc", env, StackConfig(disturbance_feedforward=False))
    assert no_feedforward.describe()["disturbance_feedforward"] is False
    assert isinstance(load_policy("ppo-goal", env), AgentPolicy)
    assert isinstance(load_policy(str(AGENT), env), AgentPolicy)


def test_bad_policy_specs_fail_with_one_clear_error(tmp_path):
    env = gym.make("FloatingPlatform-v0")
    with pytest.raises(FileNotFoundError, match=r"neither 'reference'.*ppo-goal"):
        load_policy("no-such-agent", env)
    with pytest.raises(ValueError, match="follower must be one of"):
        load_policy("reference:pid", env)
    (tmp_path / "file.zip").write_bytes(b"not an agent")
    with pytest.raises(ValueError, match="not a directory"):
        load_policy(str(tmp_path / "file.zip"), env)
    with pytest.raises(FileNotFoundError, match="not a saved agent: missing"):
        load_policy(str(tmp_path), env)
    truncated = tmp_path / "truncated"
    shutil.copytree(AGENT, truncated)
    data = (truncated / "model.zip").read_bytes()
    (truncated / "model.zip").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"model\.zip is not a readable ppo model"):
        load_policy(str(truncated), env)
    (truncated / "config.json").write_text('{"algo": "dqn"}')
    with pytest.raises(ValueError, match=r"config\.json is not a TrainConfig"):
        load_policy(str(truncated), env)
    with pytest.raises(ValueError, match="apply to the reference policy"):
        load_policy("ppo-goal", env, StackConfig("mpc"))


def test_an_agent_refuses_an_env_it_cannot_drive():
    binary = gym.make("FloatingPlatform-v0", action_type="multibinary")
    with pytest.raises(ValueError, match="continuous actions"):
        load_policy("ppo-goal", binary)


@pytest.mark.parametrize("name", sorted(p.name for p in SHIPPED_AGENTS.iterdir() if p.is_dir()))
def test_a_shipped_agent_pickles_no_project_module(name):
    """The shipped files name only stable-baselines3's and the standard library's classes,
    so that moving a module of this project never breaks loading them, and no folder of the
    machine they were trained on."""
    directory = SHIPPED_AGENTS / name
    pickled = [(directory / "vecnormalize.pkl").read_bytes()]
    with zipfile.ZipFile(directory / "model.zip") as archive:
        pickled += [archive.read(member) for member in archive.namelist()]
    for data in pickled:
        for project in (b"ff_gym.", b"hardware.", b"baselines."):  # not stable_baselines3.
            assert project not in data, (name, project)
        for machine_path in (b'"/work/', b'"/root/', b'"/home/', b'"/tmp/'):  # e.g. a tb folder
            assert machine_path not in data, (name, machine_path)
    env = gym.make(SavedAgent.load(directory).config.env_id)  # on its own task
    assert load_policy(name, env).describe()["policy"]
