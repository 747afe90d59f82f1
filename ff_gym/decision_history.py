"""A memory of the last decisions for the learning stack: what was seen and what was done.

The current estimate alone does not say what the agent's last commands did (whether a
valve it opened pushed, or has failed); the history puts them beside it. With
``length`` k > 0 the observation of a decision is the current goal-relative observation,
followed by those of the k decisions before it, then the commands applied in those k
decisions (newest first): ``[o_t, o_t-1, ..., o_t-k, c_t-1, ..., c_t-k]``. A command is
the wheel torque as a fraction of its limit, then +1 for each valve that opened and -1 for
each that did not: the valves the plant held in the decision's slot, after a speed shield
(a valve the shield closed is -1) and the platform file's valve timing limits (a valve
the rule kept open is +1). An episode
starts with every past observation equal to the first and every past command idle (no
torque, valves closed).

`DecisionHistory` keeps it for N platforms at once (``ff_gym.vector.learning`` uses it with
N > 1, `DecisionHistoryObservation` and `baselines.policies.AgentPolicy` with N = 1), so the
three compute the same observation.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


def applied_command(torque_fraction: np.ndarray, valves: np.ndarray) -> np.ndarray:
    """Commands (..., 1 + n) float32 of torque fractions (...,) and valves (..., n) bool."""
    return np.concatenate(
        (np.asarray(torque_fraction)[..., None], np.where(valves, 1.0, -1.0)), axis=-1
    ).astype(np.float32)


def history_space(observation_space: spaces.Box, command_size: int, length: int) -> spaces.Box:
    """The observation space of `length` decisions of history on `observation_space`."""
    size = observation_space.shape[0] * (length + 1) + command_size * length
    low = min(float(observation_space.low.min()), -1.0)
    high = max(float(observation_space.high.max()), 1.0)
    return spaces.Box(low, high, (size,), np.float32)


class DecisionHistory:
    """The last `length` observations and commands of `count` platforms (module docstring)."""

    def __init__(self, count: int, length: int, observation_size: int, command_size: int):
        if isinstance(length, bool) or int(length) != length or length < 1:
            raise ValueError(f"history length must be an integer >= 1, got {length!r}")
        self.length = int(length)
        self._observations = np.zeros((count, self.length + 1, observation_size), np.float32)
        self._commands = np.zeros((count, self.length, command_size), np.float32)
        self._idle = applied_command(np.zeros(1), np.zeros((1, command_size - 1), bool))[0]

    def start(self, index: np.ndarray, observation: np.ndarray) -> np.ndarray:
        """Begin episodes on platforms `index` with their first observations (len, size);
        returns their observations with history (len, total)."""
        self._observations[index] = observation[:, None, :]
        self._commands[index] = self._idle
        return self._stacked(index)

    def push(self, observation: np.ndarray, command: np.ndarray) -> np.ndarray:
        """Every platform's new observation (count, size) after it applied `command`
        (count, 1 + n); returns all observations with history (count, total)."""
        self._observations = np.roll(self._observations, 1, axis=1)
        self._observations[:, 0] = observation
        self._commands = np.roll(self._commands, 1, axis=1)
        self._commands[:, 0] = command
        return self._stacked(slice(None))

    def _stacked(self, index: Any) -> np.ndarray:
        observations, commands = self._observations[index], self._commands[index]
        return np.concatenate(
            (observations.reshape(len(observations), -1), commands.reshape(len(commands), -1)),
            axis=1,
        )


class DecisionHistoryObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """`GoalRelativeObservation` with the last `length` decisions (module docstring).

    Wraps the learning stack at its outside (``make_learning_env(history=length)``): its
    actions are the env's continuous actions (entry 0: the torque fraction recorded), and
    the env's ``info["valves_open"]`` says which valves opened.
    """

    def __init__(self, env: gym.Env, length: int):
        gym.utils.RecordConstructorArgs.__init__(self, length=length)
        super().__init__(env)
        command_size = env.action_space.shape[0]
        self.history = DecisionHistory(1, length, env.observation_space.shape[0], command_size)
        self.observation_space = history_space(env.observation_space, command_size, length)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        return self.history.start(np.arange(1), observation[None])[0], info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        command = applied_command(np.float64(np.asarray(action)[0]), info["valves_open"])
        observation = self.history.push(observation[None], command[None])[0]
        return observation, reward, terminated, truncated, info
