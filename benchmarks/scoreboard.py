"""The scoreboard: every policy on every task of the field, judged by both success sets.

For each task of ``--tasks`` (default the scoreboard's six: position, goal, waypoints,
poses, obstacles, velocity) every policy runs `ff-gym evaluate`'s Monte Carlo on the same
``--episodes`` scenarios, the task's reserved scenario seed (`TASK_SEEDS`) on the uneven map
of ``--floor-seed``, level 0, sensor noise on, with every success set the task has judged
(the paper's and RoboRAN's, `ff_gym.tasks.SuccessSet`): the reference stack as the paper
assembles it (``reference``), the same with the disturbance feed-forward (``reference+ff``),
the MPC follower (``reference:mpc``), and each shipped agent trained on the task (its
``config.json``'s ``env_id``). A row has each set's success rate and median time to
success, the median valve open time (and against the paper's stack), the median path
length and simulated time, the smallest clearance from the discs and the collisions.

Per task, a figure of the policies' ground tracks on the first scenario over the floor map,
its waypoints and discs drawn (``scoreboard_TASK.png`` in ``--out``; with ``--doc`` in
docs/scoreboard/). Writes each evaluation to ``--out`` and prints the rows as JSON; with
``--doc`` also ``docs/results/scoreboard.json`` (docs/scoreboard.md and README.md render it
through `table`)::

    python -m benchmarks.scoreboard --episodes 100 --doc
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

from baselines.evaluation.episode import run_episode
from baselines.evaluation.montecarlo import (
    Scenario,
    evaluate,
    known_floor,
    montecarlo_seeds,
    scenario_env,
)
from baselines.evaluation.results import lookup, markdown_table
from baselines.figures.episodes import plot_policy_tracks
from baselines.learning import SHIPPED_AGENTS
from baselines.policies import load_policy
from baselines.policies.reference import PAPER_STACK, StackConfig
from benchmarks.publish import add_doc_option, publish
from benchmarks.regenerate import source
from ff_gym import TASK_IDS

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "scoreboard"
# The scoreboard's tasks, each with its reserved scenario seed: no choice was made on them.
TASK_SEEDS = {
    "position": 9401,
    "goal": 9402,
    "waypoints": 9403,
    "poses": 9404,
    "obstacles": 9405,
    "velocity": 9406,
}
FLOOR_SEED = 9500
STACKS = {  # the reference policies: label -> (load_policy spec, stack)
    "reference": ("reference", PAPER_STACK),
    "reference+ff": ("reference", StackConfig(disturbance_feedforward=True)),
    "reference:mpc": ("reference:mpc", PAPER_STACK),
}
COLUMNS = (  # (key in a row, header)
    ("paper.success_rate", "success (paper)"),
    ("roboran.success_rate", "success (RoboRAN)"),
    ("paper.time_to_success_s", "time to success, median (s)"),
    ("roboran.time_to_success_s", "RoboRAN's, median (s)"),
    ("valve_open_time_s", "valve time, median (s)"),
    ("propellant_vs_reference", "vs the paper's stack"),
    ("path_length_m", "path, median (m)"),
    ("clearance_m_min", "smallest clearance (m)"),
    ("collisions", "collisions"),
)


def task_agents(task: str) -> list[str]:
    """The shipped agents trained on `task` (their config's ``env_id``), by name."""
    names = []
    for directory in sorted(p for p in SHIPPED_AGENTS.iterdir() if p.is_dir()):
        config = json.loads((directory / "config.json").read_text())
        if TASK_IDS.get(config.get("env_id")) == task:
            names.append(directory.name)
    return names


def row(policy: str, task: str, summary: dict[str, Any]) -> dict[str, Any]:
    """The scoreboard's figures of one evaluation's ``summary``."""
    metrics = summary["task"]
    sets = metrics["success_sets"]
    result: dict[str, Any] = {"policy": policy, "task": task}
    for name, judged in sets.items():
        result[name] = {
            "success_rate": judged["success_rate"],
            "time_to_success_s": lookup(judged, "time_to_success_s.median"),
            "source": judged["source"],
        }
        if "inside_fraction" in judged:
            result[name]["inside_fraction"] = judged["inside_fraction"]["median"]
    result["valve_open_time_s"] = metrics["valve_open_time_s"]["median"]
    result["path_length_m"] = metrics["path_length_m"]["median"]
    result["simulated_s"] = metrics["simulated_s"]["median"]
    result["clearance_m_min"] = metrics["clearance_m_min"]
    result["collisions"] = metrics["collisions"]
    result["episodes"] = summary["episodes"]
    return result


def scenario(policy: str, task: str, floor: dict[str, int], sets: tuple[str, ...]) -> Scenario:
    """The scenario of `policy` (a `STACKS` label or an agent) on `task`."""
    spec, stack = STACKS.get(policy, (policy, PAPER_STACK))
    return Scenario(policy=spec, stack=stack, floor=floor, level=0, task=task, success_sets=sets)


def tracks_figure(task: str, scenarios: dict[str, Scenario], seed: int, out: Path) -> list[Path]:
    """``out/scoreboard_TASK.png``: every policy's ground track on the task's first scenario."""
    first = next(iter(scenarios.values()))
    env = scenario_env(first)
    logs = {}
    for policy, each in scenarios.items():
        spec, stack = each.policy, each.stack
        logs[policy] = run_episode(env, load_policy(spec, env, stack), seed=seed)
    base = env.unwrapped
    title = f"{task}: the first scenario (seed {seed})"
    files = plot_policy_tracks(
        logs,
        out / f"scoreboard_{task}",
        base.params.floor.size_m,
        known_floor(env, first.floor, 0),
        title,
    )
    env.close()
    return files


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", choices=list(TASK_SEEDS), default=list(TASK_SEEDS))
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--floor-seed", type=int, default=FLOOR_SEED)
    parser.add_argument("--workers", type=int, default=None, help="default: the CPU count")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "scoreboard")
    add_doc_option(parser)
    args = parser.parse_args()
    floor = {"seed": args.floor_seed}
    rows, figures = [], []
    for task in args.tasks:
        seed = TASK_SEEDS[task]
        env = scenario_env(Scenario(task=task))
        sets = tuple(env.unwrapped.task.success_sets)
        env.close()
        policies = [*STACKS, *task_agents(task)]
        scenarios = {p: scenario(p, task, floor, sets) for p in policies}
        print(f"{task}: {', '.join(policies)}", file=sys.stderr, flush=True)
        reference_valve_s = None
        for policy, each in scenarios.items():
            out = args.out / task / policy.replace(":", "-").replace("+", "-")
            summary = evaluate(out, seed, args.episodes, each, args.workers).summary
            result = row(policy, task, summary)
            if policy == "reference":
                reference_valve_s = result["valve_open_time_s"]
            result["propellant_vs_reference"] = result["valve_open_time_s"] / reference_valve_s
            rows.append(result)
        first_seed = montecarlo_seeds(1, seed)[0]
        figures += tracks_figure(task, scenarios, first_seed, args.out)
    if args.doc:
        FIGURES.mkdir(parents=True, exist_ok=True)
        for figure in figures:
            if figure.suffix == ".png":
                shutil.copyfile(figure, FIGURES / figure.name)
    results = {
        "episodes": args.episodes,
        "floor_seed": args.floor_seed,
        "seeds": {task: TASK_SEEDS[task] for task in args.tasks},
        "rows": rows,
    }
    publish("scoreboard", results, args.doc)


def table(record: dict) -> str:
    """The scoreboard: task x policy, both success sets, time, propellant, path, clearance."""
    results = record["results"]
    header = ["task", "policy", *(name for _, name in COLUMNS)]
    lines = [
        f"{results['episodes']} scenarios per task (each task's reserved seed, docs/"
        f"benchmarks.md), level 0, on the uneven map of floor seed {results['floor_seed']}, "
        f"sensor noise on; from {source(record)}.",
        "",
    ]
    lines += markdown_table(
        header,
        [
            [r["task"], r["policy"], *(lookup(r, key) for key, _ in COLUMNS)]
            for r in results["rows"]
        ],
    )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
