"""The Policy protocol: the shape of every controller of the platform (see `baselines.policies`)."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class Policy(Protocol):
    """A controller on the env's observation (see the module docstring)."""

    def reset(self, observation: np.ndarray, info: dict[str, Any]) -> None: ...

    def __call__(self, observation: np.ndarray) -> np.ndarray: ...

    def describe(self) -> dict[str, Any]: ...

    def episode_stats(self) -> dict[str, Any]: ...
