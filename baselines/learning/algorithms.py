"""The stable-baselines3 algorithms `train` runs: one `ALGORITHMS` entry each.

An entry holds everything that differs between algorithms: the SB3 class (an import
string, so that this module imports no SB3), the `TrainConfig` settings of
`ALGORITHM_SETTINGS` it takes, whether its rewards are normalized and whether it can train
over processes (`baselines.learning.data_parallel`). Adding an SB3 algorithm is one entry.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

ALGORITHM_SETTINGS = ("n_steps", "n_epochs")  # TrainConfig fields only some algorithms take


@dataclass(frozen=True)
class Algorithm:
    """One SB3 algorithm as `train` runs it (``MlpPolicy``, on CPU)."""

    sb3_class: str  # its class's import path, e.g. "stable_baselines3.PPO"
    settings: tuple[str, ...] = ()  # the ALGORITHM_SETTINGS it takes
    normalize_reward: bool = False  # VecNormalize scales its rewards too (on-policy returns)
    data_parallel: bool = False  # processes > 1 can split it (one averaged gradient per minibatch)

    @property
    def label(self) -> str:
        """Its SB3 name, e.g. ``PPO`` (also the TensorBoard run's prefix)."""
        return self.sb3_class.rpartition(".")[2]

    def load_class(self) -> Any:
        """The SB3 class; ImportError without the rl extra."""
        module, _, name = self.sb3_class.rpartition(".")
        return getattr(importlib.import_module(module), name)


ALGORITHMS: dict[str, Algorithm] = {  # TrainConfig.algo -> its entry
    "ppo": Algorithm(
        "stable_baselines3.PPO",
        settings=ALGORITHM_SETTINGS,
        normalize_reward=True,
        data_parallel=True,
    ),
    "sac": Algorithm("stable_baselines3.SAC"),
}
