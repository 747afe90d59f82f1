"""Trained agents against the reference stack on the same seeded scenarios and unseen floors.

For each randomization level, the reference stack and every agent of ``--agents`` (shipped
names, e.g. ``ppo-goal``, or agent directories) run `ff-gym evaluate`'s Monte Carlo on the
same ``--episodes`` scenarios (``--seed``) on the uneven map drawn from ``--floor-seed``,
at every level (levels >= 1 randomize the platform on that one map): a scenario seed and
a map no training used. Each row has every metric `evaluate` reports, the median
propellant against the reference's, the commanded valve time the agent's speed shield
closed (as a share of what the agent commanded), and the agent's training: decisions,
wall time and decisions/s of its whole lineage, and its backend.

Writes ``results.md`` and the learning curves (``learning_curves.png``, from each agent's
``evaluations.npz`` where it has one) to ``--out``; with ``--doc`` also replaces the
results section of ``docs/benchmarks.md`` and its figure. Prints the rows as JSON, one per
line. What docs/benchmarks.md reports::

    python benchmarks/rl_vs_reference.py --levels 0 1 2 3 --agents ppo-goal sac-goal \\
        --episodes 100 --seed 777 --floor-seed 4242 --doc
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from baselines.evaluation.montecarlo import Scenario
from baselines.evaluation.results import lookup, markdown_table, replace_results
from baselines.experiments import run_montecarlo
from baselines.learning.agent import training_lineage, training_totals
from baselines.policies import SHIPPED_AGENTS

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = (
    ("speed_limit_m_s", "speed shield (m/s)"),
    ("success_rate", "success"),
    ("time_to_success_s.median", "time to success, median (s)"),
    ("final_position_error_m_mean", "final position error (m)"),
    ("final_yaw_error_rad_mean", "final yaw error (rad)"),
    ("valve_open_time_s_median", "valve time, median (s)"),
    ("propellant_vs_reference", "valve time vs reference"),
    ("shield_share", "commanded valve time shielded"),
    ("wheel_saturated_s_max", "wheel saturated, max (s)"),
)
TRAINING = ("backend", "decisions", "wall (min)", "decisions/s")


def agent_directory(spec: str) -> Path:
    """A shipped agent's directory by name, or the directory given."""
    shipped = SHIPPED_AGENTS / spec
    return shipped if shipped.is_dir() else Path(spec)


def shield_share(summary: dict) -> float | None:
    """Valve time the shield closed over the valve time the agent commanded (closed plus
    opened), summed over the episodes; None without a shield."""
    closed = opened = 0.0
    for episode in summary.get("episodes_detail", []):
        shield = episode.get("shield")
        if not shield or "propellant" not in episode:
            return None
        closed += shield["valve_time_shielded_s"]
        opened += episode["propellant"]["valve_open_time_total_s"]
    return closed / (closed + opened) if closed + opened else None


def training_cells(directory: Path) -> list:
    lineage = training_lineage(directory)
    decisions, wall_s = training_totals(directory)
    backends = sorted({run["config"].get("backend", "pymunk") for run in lineage})
    return ["+".join(backends), decisions, wall_s / 60.0, decisions / wall_s]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[0])
    parser.add_argument("--agents", nargs="+", default=["ppo-goal"])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=777)
    parser.add_argument("--floor-seed", type=int, default=4242)
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "rl_vs_reference")
    parser.add_argument("--doc", action="store_true", help="also write docs/benchmarks.md")
    args = parser.parse_args()
    directories = {spec: agent_directory(spec) for spec in args.agents}
    for directory in directories.values():
        training_totals(directory)  # a missing or foreign agent fails here, before any work
    floor = {"seed": args.floor_seed}
    rows, curves = [], {}
    for level in args.levels:
        print(f"level {level}: reference, {', '.join(directories)}", file=sys.stderr, flush=True)
        reference = run_montecarlo(
            args.out / f"reference_level{level}",
            args.seed,
            args.episodes,
            Scenario(floor=floor, level=level),
        )
        rows.append({"policy": "reference", "level": level, "summary": reference})
        for spec, directory in directories.items():
            result = run_montecarlo(
                args.out / f"{Path(spec).name}_level{level}",
                args.seed,
                args.episodes,
                Scenario(policy=str(directory), floor=floor, level=level),
            )
            result["propellant_vs_reference"] = (
                result["valve_open_time_s_median"] / reference["valve_open_time_s_median"]
            )
            result["shield_share"] = shield_share(result)
            rows.append(
                {
                    "policy": Path(spec).name,
                    "level": level,
                    "summary": result,
                    "training": training_cells(directory),
                }
            )
            if (directory / "evaluations.npz").exists():
                evaluations = np.load(directory / "evaluations.npz")
                curves[Path(spec).name] = (evaluations["timesteps"], evaluations["results"])
    results = _markdown(rows, curves, args)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.md").write_text(results + "\n")
    if args.doc:
        shutil.copyfile(
            args.out / "learning_curves.png", ROOT / "docs" / "benchmarks_learning_curves.png"
        )
        replace_results(ROOT / "docs" / "benchmarks.md", results)
    for row in rows:
        values = {key: lookup(row["summary"], key) for key, _ in COLUMNS}
        print(json.dumps(values | {"policy": row["policy"], "level": row["level"]}))


def _markdown(rows: list[dict], curves: dict, args: argparse.Namespace) -> str:
    figure = Figure(figsize=(7, 4))
    axes = figure.add_subplot()
    for label, (steps, returns) in curves.items():
        axes.plot(steps, returns.mean(axis=1), label=label)
    axes.set_xlabel("training decisions of the agent's last run (10 Hz)")
    axes.set_ylabel("mean evaluation return")
    axes.grid(alpha=0.3)
    if curves:
        axes.legend()
    args.out.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out / "learning_curves.png", dpi=110)
    header = [
        "policy",
        "level",
        *(name for _, name in COLUMNS),
        *(f"training {t}" for t in TRAINING),
    ]
    lines = [
        f"Generated by `python benchmarks/rl_vs_reference.py --levels "
        f"{' '.join(map(str, args.levels))} --agents {' '.join(args.agents)} --episodes "
        f"{args.episodes} --seed {args.seed} --floor-seed {args.floor_seed} --doc`: "
        f"{args.episodes} Monte Carlo scenarios per level (seed {args.seed}), on the uneven "
        f"map of floor seed {args.floor_seed} at every level (one map for all episodes, "
        "not used in training), sensor noise on.",
        "",
    ]
    lines += markdown_table(
        header,
        [
            [
                row["policy"],
                row["level"],
                *(lookup(row["summary"], key) for key, _ in COLUMNS),
                *row.get("training", ["-"] * len(TRAINING)),
            ]
            for row in rows
        ],
    )
    lines += ["", "![learning curves](benchmarks_learning_curves.png)"]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
