"""A trained agent as a policy, behind everything it was trained behind."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.learning.agent import SavedAgent
from baselines.policies.slot import SlotPolicy, estimator_loop
from ff_gym import TASK_IDS
from ff_gym.actions import ContinuousActions
from ff_gym.decision_history import DecisionHistory, applied_command
from ff_gym.estimation import StateEstimator
from ff_gym.wrappers import (
    ValveShield,
    estimate_bounds,
    estimated_observation,
    fused_sensor_entries,
    goal_relative_observation,
    goal_relative_space,
)


class ShieldStats:
    """Per-episode counter of an agent's speed shield: the commanded valve time (s) it
    closed (valves closed times the slot length, per decision)."""

    def __init__(self, valve_time_shielded_s: float = 0.0):
        self.valve_time_shielded_s = valve_time_shielded_s

    def summary(self) -> dict[str, float]:
        return {"valve_time_shielded_s": self.valve_time_shielded_s}

    @classmethod
    def pooled(cls, stats: Sequence[ShieldStats]) -> ShieldStats:
        return cls(sum(s.valve_time_shielded_s for s in stats))


class AgentPolicy(SlotPolicy):
    """A saved agent (`baselines.learning.agent.SavedAgent`) on the env's own observation,
    behind the pipeline it was trained behind (`ff_gym.wrappers.make_learning_env`), computed
    by the same functions as those wrappers:

    the `StateEstimator` on the nominal platform, kept by `baselines.policies.slot.SlotPolicy`
    (the torque as the env's action form decodes it, the valves it opened as the platform
    file models them, as the env's ``info["commanded_input"]``), or on a platform file
    with an IMU the inertial filter (`baselines.policies.slot.estimator_loop`: the env must
    observe its sensors, `ff_gym.wrappers.fused_sensor_entries`), fed from the
    ``observe_sensors`` entries, which the agent's observation drops, as
    `ff_gym.wrappers.EstimatedState` and `ff_gym.vector.learning.LearningVectorEnv` do
    (an agent of the default observation runs there unchanged); one decision at every
    valve slot's start, held for the slot, from the
    clipped estimated observation, relative to the goal, normalized, deterministic; the
    `ValveShield` when the agent was trained with a speed limit; the valves made legal
    under the platform file's timing limits (`SlotPolicy`); the history of the decisions
    and the valves that opened.
    """

    def __init__(self, agent: SavedAgent, env: Any, name: str):
        base = env.unwrapped
        self.agent, self.config, self.name = agent, agent.config, name
        if not isinstance(base.action_form, ContinuousActions):
            raise ValueError(f"agent {name} needs the env's continuous actions")
        if agent.model.action_space.shape != env.action_space.shape:
            raise ValueError(
                f"agent {name} acts on {agent.model.action_space.shape} actions; the env has "
                f"{env.action_space.shape} (another platform's valve count?)"
            )
        trained_on = TASK_IDS.get(self.config.env_id)
        if trained_on is not None and trained_on != base.task.name:
            raise ValueError(
                f"agent {name} was trained on the {trained_on!r} task ({self.config.env_id}); "
                f"this env runs the {base.task.name!r} task"
            )
        nominal = base.nominal_params
        sensors = fused_sensor_entries(nominal, base.observe_sensors)
        loop = estimator_loop(env, nominal, lambda: StateEstimator(nominal))
        super().__init__(env, nominal, loop=loop)
        self._kept = slice(0, env.observation_space.shape[0] - sensors)  # before the sensors'
        self._low, self._high = estimate_bounds(env.observation_space)
        limit = self.config.speed_limit_m_s
        self._shield = None if limit is None else ValveShield(nominal, limit)
        self._stats = ShieldStats()
        self._task = base.task
        self._observation_size = goal_relative_space(base.task).shape[0]
        self._history = None
        if self.config.history:
            self._history = DecisionHistory(
                1, self.config.history, self._observation_size, env.action_space.shape[0]
            )

    @classmethod
    def load(cls, directory: str | Path, env: Any, name: str | None = None) -> AgentPolicy:
        """The agent saved in `directory` (see `SavedAgent.load`) on `env`, named `name`
        (default: the directory as given)."""
        return cls(SavedAgent.load(directory), env, name or str(directory))

    def describe(self) -> dict[str, Any]:
        """JSON-ready: the agent's name (a shipped agent's, or its directory as given),
        algorithm, shield and training level."""
        return {
            "policy": self.name,
            "algo": self.config.algo,
            "speed_limit_m_s": self.config.speed_limit_m_s,
            "trained_level": self.config.level,
        }

    def episode_stats(self) -> dict[str, Any]:
        return {"shield": self._stats}

    def reset(self, observation: np.ndarray, info: dict[str, Any] | None = None) -> None:
        super().reset(observation, info)
        self._stats = ShieldStats()

    def _decide(
        self, observation: np.ndarray, time_s: float
    ) -> tuple[float, tuple[bool, ...], np.ndarray]:
        estimated = estimated_observation(
            self.estimator.state, observation[self._kept], self._low, self._high
        )
        relative = goal_relative_observation(estimated, self._task)[None]
        if self._history is not None:
            if self._slot:  # the last decision: its torque and the valves that opened
                command = applied_command(np.float64(self._action[0]), np.array(self._valves))
                relative = self._history.push(relative, command[None])
            else:
                relative = self._history.start(np.arange(1), relative)
        action = self.agent.decide(relative[0])
        if self._shield is not None:
            action, shielded = self._shield.apply(self.action_form, action, estimated)
            self._stats.valve_time_shielded_s += self._slot_s * int(np.sum(shielded))
        torque_nm, valves = self.action_form.decode(action)
        return torque_nm, valves, action
