"""The policy seam: every controller of the platform has one shape, and one loader names them.

A `Policy` acts on the env's own observation at the env rate (``Box(11,)``: measured x,
y, yaw, wheel speed, then the reference's 7 numbers): ``reset(observation, info)`` at the
start of an episode, then ``action = policy(observation)`` every step, ``describe()`` for
summaries and ``episode_stats()`` for its own per-episode counters (a name -> stats with
``summary()`` and ``pooled``, e.g. a follower's solve times). It may also have
``trajectory`` and ``plan_time_s`` (a plan it follows) and ``estimator`` (whose
``state`` is its estimate); `baselines.evaluation.episode.run_episode` records them when present.

- `baselines.policies.reference.ReferencePolicy`: the paper's stack, with any follower;
- `AgentPolicy`: a trained agent behind everything it was trained behind;
- `ScriptedPolicy`: replays given actions, then holds the valves closed (tests, the
  uncontrolled run of the stabilize experiment).

`load_policy(spec, env, stack)` resolves ``reference``, ``reference:FOLLOWER``, a shipped
agent's name (a directory under ``baselines/learning/agents``) or an agent directory.
"""

from baselines.learning import SHIPPED_AGENTS
from baselines.policies.agent import AgentPolicy, ShieldStats
from baselines.policies.base import Policy
from baselines.policies.loader import load_policy
from baselines.policies.scripted import ScriptedPolicy

__all__ = [
    "SHIPPED_AGENTS",
    "AgentPolicy",
    "Policy",
    "ScriptedPolicy",
    "ShieldStats",
    "load_policy",
]
