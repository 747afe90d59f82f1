"""`load_policy`: one loader resolves every policy name."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from baselines.learning import SHIPPED_AGENTS
from baselines.planning.trajectory import Trajectory
from baselines.policies.agent import AgentPolicy
from baselines.policies.base import Policy
from baselines.policies.docking import DockingPolicy
from baselines.policies.reference import PAPER_STACK, StackConfig
from ff_gym.tasks.docking import DockTask


def load_policy(
    spec: str, env: Any, stack: StackConfig | None = None, trajectory: Trajectory | None = None
) -> Policy:
    """The policy `spec` names, on `env`:

    - ``reference``: the reference stack, assembled as `stack` (default the paper's),
      following `trajectory` in every episode if given (a tracking task's plan) instead of
      planning;
    - ``reference:FOLLOWER``: the reference stack with that follower (`stack` may set the
      feed-forward and modulation);
    - on a docking task, either of those is the docking stack with that follower
      (`baselines.policies.docking.DockingPolicy`);
    - a shipped agent's name (a directory under ``baselines/learning/agents``), or the directory
      of an agent written by ``ff-gym train``: an `AgentPolicy`.

    Raises one ValueError or FileNotFoundError line naming the problem.
    """
    name, _, follower = spec.partition(":")
    if name == "reference":
        stack = stack or PAPER_STACK
        if follower:
            stack = dataclasses.replace(stack, follower=follower)
        if isinstance(env.unwrapped.task, DockTask):
            if trajectory is not None:
                raise ValueError(
                    "the docking stack plans its own approach: it follows no given trajectory"
                )
            return DockingPolicy(env, stack)
        return stack.policy(env, trajectory)
    if trajectory is not None:
        raise ValueError(f"policy {spec!r} is an agent: it follows no given trajectory")
    if stack is not None and stack != PAPER_STACK:
        raise ValueError(
            f"policy {spec!r} is an agent: the follower, feed-forward, modulation and "
            "warm-start options apply to the reference policy"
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
    return AgentPolicy.load(directory, env, name=spec)
