"""The shipped agents' training, as each agent's ``train_summary.json`` records it.

Nothing is trained here: the training ran when the agent was made, and its summary holds
the measurement. For each shipped agent (``--agents``, default every one in
`baselines.policies.SHIPPED_AGENTS`) and each run of its lineage, first to last: the
decisions done, wall time (min), decisions/s and its settings (`SETTINGS`: algorithm,
backend, level, rollout, reward, the platform file where not REACSA's, ...); and the
totals of the lineage. With ``--doc`` the record feeds docs/benchmarks.md and README.md.

Run: ``python -m benchmarks.agent_training [--doc]``.
"""

from __future__ import annotations

import argparse
from typing import Any

from baselines.evaluation.results import markdown_table
from baselines.learning.agent import training_lineage, training_totals
from baselines.policies import SHIPPED_AGENTS
from benchmarks.publish import add_doc_option, publish
from ff_gym import TASK_IDS

SETTINGS = (
    "env_id", "algo", "backend", "level", "envs", "n_steps", "batch_size", "n_epochs",
    "history", "gamma", "learning_rate", "reward_weights", "success_thresholds",
    "success_hold_s", "processes", "seed", "platform",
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


def _settings(mapping: dict | None) -> str:
    return ", ".join(f"{key}={value}" for key, value in (mapping or {}).items()) or "-"


def stages(record: dict[str, Any]) -> str:
    """docs/benchmarks.md's table: every run of every shipped agent, then its total."""
    rows = []
    for agent, training in record["results"].items():
        for number, run in enumerate(training["runs"], start=1):
            rollout = f"{run['envs']} x {run['n_steps']}" if run["n_steps"] else run["envs"]
            rows.append(
                [
                    agent, number, TASK_IDS[run["env_id"]], run.get("platform") or "REACSA",
                    run["algo"], run["backend"], run["level"], run["seed"], rollout,
                    run["batch_size"], run["n_epochs"], run["history"], run["gamma"],
                    run["learning_rate"],
                    _settings(run["reward_weights"]), _settings(run["success_thresholds"]),
                    run["success_hold_s"] or "-", run["decisions"], run["wall_min"],
                    run["decisions_per_s"],
                ]
            )  # fmt: skip
        rows.append(
            [f"{agent}, all", *["-"] * 16, training["decisions"], training["wall_min"],
             training["decisions_per_s"]]
        )  # fmt: skip
    header = [
        "agent", "run", "task", "platform file", "algorithm", "backend", "level", "seed",
        "platforms x decisions per rollout", "minibatch", "epochs", "history", "gamma",
        "learning rate", "reward weights", "training success set", "hold (s)", "decisions",
        "wall (min)", "decisions/s",
    ]  # fmt: skip
    return "\n".join(markdown_table(header, rows))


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
