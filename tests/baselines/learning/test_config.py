"""Training configs (baselines/learning/config.py): a bad setting is refused when the config is
made; the training success set and hold window reach both backends' envs."""

import numpy as np
import pytest

from baselines.learning.config import TrainConfig
from baselines.learning.train import _vector_env
from ff_gym.wrappers import make_learning_env


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"reward_weights": {"propellant": 1.0}}, "unknown reward weights"),
        ({"reward_weights": {"success_bonus": float("nan")}}, "finite"),
        ({"gamma": 1.0}, "gamma"),
        ({"max_wall_s": 0.0}, "max_wall_s"),
        ({"max_wall_s": float("nan")}, "max_wall_s"),
        ({"speed_limit_m_s": 0.0}, "speed_limit_m_s"),
        ({"speed_limit_m_s": float("inf")}, "speed_limit_m_s"),
        ({"backend": "gpu"}, "backend must be one of"),
        ({"n_steps": 0}, "n_steps must be an integer"),
        ({"algo": "sac", "n_epochs": 4}, "PPO's; SAC has neither"),
        ({"history": -1}, "history must be an integer >= 0"),
        ({"success_thresholds": {"distance_m": 0.03}}, "unknown success thresholds"),
        ({"success_thresholds": {"position_m": 0.0}}, "success threshold position_m must be > 0"),
        ({"success_thresholds": {"yaw_rad": "x"}}, "yaw_rad must be a finite number"),
        ({"history": 1.5}, "history must be an integer >= 0"),
        ({"success_hold_s": -1.0}, "success_hold_s must be a finite number of seconds >= 0"),
        ({"success_hold_s": float("inf")}, "success_hold_s must be a finite number"),
        ({"success_hold_s": "5"}, "success_hold_s must be a number of seconds"),
        (
            {"success_hold_s": 5.0, "env_id": "FloatingPlatformStabilize-v0"},
            "success_hold_s needs a task that ends on success",
        ),
        ({"processes": 0}, "processes must be an integer >= 1"),
        ({"env_id": "CartPole-v1"}, "env_id must be one of"),
        ({"processes": 2}, "PPO on the vector backend only"),
        ({"processes": 2, "backend": "vector", "algo": "sac"}, "PPO on the vector backend"),
        ({"processes": 2, "backend": "vector"}, "needs batch_size"),
        (
            {"processes": 2, "backend": "vector", "batch_size": 64, "envs": 3},
            "envs 3 does not split over 2 processes",
        ),
        (
            {"processes": 2, "backend": "vector", "batch_size": 63, "envs": 4},
            "batch_size 63 does not split",
        ),
    ],
)
def test_bad_training_configs_are_refused(overrides, message):
    with pytest.raises(ValueError, match=message) as refused:
        TrainConfig(**overrides)
    assert "\n" not in str(refused.value)  # one line


def test_training_success_thresholds_reach_both_backends():
    """A training run may aim inside a tighter success set than the paper's; both training
    envs are built with it (evaluation builds its own env with the paper's)."""
    from ff_gym.vector.learning import LearningVectorEnv

    config = TrainConfig(success_thresholds={"position_m": 0.035, "yaw_rad": 0.03})
    batched = LearningVectorEnv(2, **config.env_kwargs())
    single = make_learning_env(**config.env_kwargs())
    for success in (batched.simulation.success, single.unwrapped.success):
        assert (success.position_m, success.yaw_rad, success.speed_m_s) == (0.035, 0.03, 0.05)
    assert make_learning_env().unwrapped.success.position_m == 0.05
    single.close()


@pytest.mark.parametrize("backend", ["vector", "pymunk"])
@pytest.mark.parametrize(("hold_s", "decisions"), [(0.0, 1), (1.0, 11)])
def test_training_episodes_run_the_hold_window(backend, hold_s, decisions):
    """A training episode that enters the success set at its first physics step (started at
    the goal, at rest) ends then without a hold window; with one of 1 s it runs on for 100
    more steps, ending in the 11th 0.1 s decision, on both backends' training envs."""
    config = TrainConfig(backend=backend, envs=1, success_hold_s=hold_s)
    training = _vector_env(config, 1, 0, backend)
    inner = training.venv.envs if backend == "vector" else training.venv.envs[0]
    inner.reset(seed=0, options={"start_state": (0.0, 0.0, 0.0)})  # at the goal, at rest
    idle = -np.ones((1, *training.action_space.shape), dtype=np.float32)  # valves closed,
    idle[0, 0] = 0.0  # no wheel torque
    done, steps = [False], 0
    while not done[0] and steps < 20:
        _, _, done, infos = training.step(idle)
        steps += 1
    assert steps == decisions
    assert infos[0]["is_success"]  # inside the set at the end of the hold
    training.close()


def test_training_thresholds_override_the_tasks_own_set():
    """Overrides start from the task's paper set: the position task's heading stays
    unjudged while its distance tightens; the task reaches the training env."""
    config = TrainConfig(
        env_id="FloatingPlatformPosition-v0", success_thresholds={"position_m": 0.01}
    )
    success = config.success()
    assert success.position_m == 0.01 and np.isinf(success.yaw_rad)
    assert TrainConfig(success_thresholds={"position_m": 0.01}).success().yaw_rad == 0.05
    env = make_learning_env(config.env_id, **config.env_kwargs())
    assert env.unwrapped.task.name == "position"
    assert env.unwrapped.success_sets[0].final == success
