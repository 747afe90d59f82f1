"""The policy seam: every controller of the platform has one shape, and one loader names them.

A `Policy` acts on the env's own observation at the env rate (``Box(11,)``: measured x,
y, yaw, wheel speed, then the reference's 7 numbers): ``reset(observation, info)`` at the
start of an episode, then ``action = policy(observation)`` every step, ``describe()`` for
summaries and ``episode_stats()`` for its own per-episode counters (a name -> stats with
``summary()`` and ``pooled``, e.g. a follower's solve times). It may also have
``trajectory`` and ``plan_time_s`` (a plan it follows) and ``estimator`` (whose
``state`` is its estimate); `baselines.episode.run_episode` records them when present.

- `baselines.reference_policy.ReferencePolicy`: the paper's stack, with any follower;
- `AgentPolicy`: a trained agent behind everything it was trained behind;
- `ScriptedPolicy`: replays given actions, then holds the valves closed (tests, the
  uncontrolled run of the stabilize experiment).

`load_policy(spec, env, stack)` resolves ``reference``, ``reference:FOLLOWER``, a shipped
agent's name (a directory under ``baselines/agents``) or an agent directory.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from baselines.reference_policy import PAPER_STACK, StackConfig
from baselines.rl import SavedAgent
from baselines.slot_policy import SlotPolicy
from baselines.trajectory import Trajectory
from ff_gym.actions import ContinuousActions
from ff_gym.decision_history import DecisionHistory, applied_command
from ff_gym.wrappers import (
    GOAL_RELATIVE_SCALES,
    ValveShield,
    estimate_bounds,
    estimated_observation,
    goal_relative_observation,
)

SHIPPED_AGENTS = Path(__file__).parent / "agents"  # name/ -> model.zip, vecnormalize.pkl, ...


class Policy(Protocol):
    """A controller on the env's observation (see the module docstring)."""

    def reset(self, observation: np.ndarray, info: dict[str, Any]) -> None: ...

    def __call__(self, observation: np.ndarray) -> np.ndarray: ...

    def describe(self) -> dict[str, Any]: ...

    def episode_stats(self) -> dict[str, Any]: ...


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
    """A saved agent (`baselines.rl.SavedAgent`) on the env's own observation, behind the
    pipeline it was trained behind (`ff_gym.wrappers.make_learning_env`), computed by the
    same functions as those wrappers:

    the `StateEstimator` on the nominal platform, kept by `baselines.slot_policy.SlotPolicy`
    (the torque as the env's action form decodes it, the valves it opened as the platform
    file models them, as the env's ``info["commanded_input"]``); one decision at every
    valve slot's start, held for the slot, from the
    clipped estimated observation, relative to the goal, normalized, deterministic; the
    `ValveShield` when the agent was trained with a speed limit.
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
        nominal = base.nominal_params
        super().__init__(env, nominal)
        self._low, self._high = estimate_bounds(env.observation_space)
        limit = self.config.speed_limit_m_s
        self._shield = None if limit is None else ValveShield(nominal, limit)
        self._stats = ShieldStats()
        self._history = None
        if self.config.history:
            self._history = DecisionHistory(
                1, self.config.history, len(GOAL_RELATIVE_SCALES), env.action_space.shape[0]
            )

    @classmethod
    def load(cls, directory: str | Path, env: Any) -> AgentPolicy:
        """The agent saved in `directory` (see `SavedAgent.load`) on `env`."""
        return cls(SavedAgent.load(directory), env, str(directory))

    def describe(self) -> dict[str, Any]:
        """JSON-ready: the agent's directory, algorithm, shield and training level."""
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
        estimated = estimated_observation(self.estimator.state, observation, self._low, self._high)
        relative = goal_relative_observation(estimated)[None]
        if self._history is not None:
            relative = (
                self._history.push(relative, self._command[None])
                if self._slot
                else self._history.start(np.arange(1), relative)
            )
        action = self.agent.decide(relative[0])
        if self._shield is not None:
            action, shielded = self._shield.apply(self.action_form, action, estimated)
            self._stats.valve_time_shielded_s += self._slot_s * int(np.sum(shielded))
        torque_nm, valves = self.action_form.decode(action)
        self._command = applied_command(np.float64(action[0]), np.array(valves))
        return torque_nm, valves, action


def load_policy(
    spec: str, env: Any, stack: StackConfig | None = None, trajectory: Trajectory | None = None
) -> Policy:
    """The policy `spec` names, on `env`:

    - ``reference``: the reference stack, assembled as `stack` (default the paper's),
      following `trajectory` in every episode if given (a tracking task's plan) instead of
      planning;
    - ``reference:FOLLOWER``: the reference stack with that follower (`stack` may set the
      feed-forward and modulation);
    - a shipped agent's name (a directory under ``baselines/agents``), or the directory
      of an agent written by ``ff-gym train``: an `AgentPolicy`.

    Raises one ValueError or FileNotFoundError line naming the problem.
    """
    name, _, follower = spec.partition(":")
    if name == "reference":
        stack = stack or PAPER_STACK
        if follower:
            stack = dataclasses.replace(stack, follower=follower)
        return stack.policy(env, trajectory)
    if trajectory is not None:
        raise ValueError(f"policy {spec!r} is an agent: it follows no given trajectory")
    if stack is not None and stack != PAPER_STACK:
        raise ValueError(
            f"policy {spec!r} is an agent: the follower, feed-forward and modulation "
            "options apply to the reference policy"
        )
    shipped = SHIPPED_AGENTS / spec
    directory = shipped if spec and shipped.is_dir() else Path(spec)
    if not directory.exists():
        names = sorted(p.name for p in SHIPPED_AGENTS.iterdir() if p.is_dir())
        raise FileNotFoundError(
            f"policy {spec!r} is neither 'reference', 'reference:FOLLOWER', a shipped agent "
            f"{names}, nor a directory written by `ff-gym train`"
        )
    if not directory.is_dir():
        raise ValueError(f"policy {spec!r} is not a directory (an agent is a directory)")
    return AgentPolicy.load(directory, env)
