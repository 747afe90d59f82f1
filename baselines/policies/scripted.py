"""A policy that replays given actions, then holds the valves closed."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


class ScriptedPolicy:
    """Replays `actions` (one per env step), then commands zero torque and closed valves."""

    def __init__(self, env: Any, actions: Sequence[Any] = ()):
        base = env.unwrapped
        self._actions = list(actions)
        self._idle = base.action_form.encode(0.0, (False,) * base.params.thrusters.count)
        self._step = 0

    def reset(self, observation: np.ndarray, info: dict[str, Any] | None = None) -> None:
        self._step = 0

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        step, self._step = self._step, self._step + 1
        return self._actions[step] if step < len(self._actions) else self._idle

    def describe(self) -> dict[str, Any]:
        return {"policy": "scripted", "actions": len(self._actions)}

    def episode_stats(self) -> dict[str, Any]:
        return {}
