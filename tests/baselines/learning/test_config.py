"""Training configs (baselines/learning/config.py): a bad setting is refused when the config is
made; the training success set reaches both backends' envs."""

import pytest

from baselines.learning.config import TrainConfig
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
        ({"processes": 0}, "processes must be an integer >= 1"),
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
    with pytest.raises(ValueError, match=message):
        TrainConfig(**overrides)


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
