"""The shipped agents' training, as each agent's ``train_summary.json`` records it.

Nothing is trained here: the training ran when the agent was made, and its summary holds
the measurement. For each shipped agent (``--agents``, default every one in
`baselines.policies.SHIPPED_AGENTS`) and each run of its lineage, first to last: the
decisions done, wall time (min), decisions/s and its settings (`SETTINGS`: algorithm,
backend, level, rollout, reward, ...); and the totals of the lineage. With ``--doc`` the
record feeds docs/benchmarks.md and README.md.

Run: ``python -m benchmarks.agent_training [--doc]`` (a second).
"""

from __future__ import annotations

import argparse
from typing import Any

from baselines.learning.agent import training_lineage, training_totals
from baselines.policies import SHIPPED_AGENTS
from benchmarks.publish import add_doc_option, publish

SETTINGS = (
    "algo", "backend", "level", "envs", "n_steps", "batch_size", "n_epochs", "history", "gamma",
    "learning_rate", "reward_weights", "success_thresholds", "processes", "seed",
)  # fmt: skip


def runs(agent: str) -> list[dict[str, Any]]:
    """Each run of a shipped agent's lineage: its settings, decisions, wall time, rate."""
    table = []
    for run in training_lineage(SHIPPED_AGENTS / agent):
        decisions = run.get("timesteps_done", run["config"]["timesteps"])
        table.append(
            {key: run["config"].get(key) for key in SETTINGS}
            | {
                "decisions": decisions,
                "wall_min": run["wall_s"] / 60.0,
                "decisions_per_s": decisions / run["wall_s"],
            }
        )
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    shipped = sorted(path.name for path in SHIPPED_AGENTS.iterdir() if path.is_dir())
    parser.add_argument("--agents", nargs="+", default=shipped, choices=shipped)
    add_doc_option(parser)
    args = parser.parse_args()
    results = {}
    for agent in args.agents:
        decisions, wall_s = training_totals(SHIPPED_AGENTS / agent)
        results[agent] = {
            "runs": runs(agent),
            "decisions": decisions,
            "wall_min": wall_s / 60.0,
            "decisions_per_s": decisions / wall_s,
        }
    publish("agent_training", results, args.doc)


if __name__ == "__main__":
    main()
