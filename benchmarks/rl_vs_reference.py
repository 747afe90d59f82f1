"""RL agents against the reference stack on the same seeded Monte Carlo scenarios.

For each randomization level: train PPO and SAC (or load them with ``--agents DIR``, where
DIR/<algo>_level<L>/ holds saved agents), then evaluate every agent and the reference
stack on the same ``--episodes`` scenarios (``--seed``, one the training never used) and
write ``docs/benchmarks.md``'s results section (between its ``results`` markers): every
metric, training steps and wall time (of the agent's whole lineage, when it continued
another), and the learning curves (``docs/benchmarks_learning_curves.png``). Prints the
table rows as JSON.

Long: training takes up to ``--timesteps`` per agent (``--no-train`` evaluates only the
agents present). Example (what docs/benchmarks.md reports)::

    python benchmarks/rl_vs_reference.py --levels 0 1 2 3 --algos ppo sac --no-train \\
        --agents /work/runs/agents --seed 777
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from baselines.experiments import run_montecarlo
from baselines.report import cell, lookup, replace_results
from baselines.rl import TrainConfig, train, training_lineage, training_totals

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = (
    ("speed_limit_m_s", "speed shield (m/s)"),
    ("success_rate", "success"),
    ("time_to_success_s.median", "time to success, median (s)"),
    ("final_position_error_m_mean", "final position error (m)"),
    ("final_yaw_error_rad_mean", "final yaw error (rad)"),
    ("valve_open_time_s_median", "valve time, median (s)"),
    ("wheel_saturated_s_max", "wheel saturated, max (s)"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[0])
    parser.add_argument("--algos", nargs="+", default=["ppo", "sac"])
    parser.add_argument("--timesteps", type=int, default=1_500_000)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=777)
    parser.add_argument("--agents", type=Path, default=ROOT / "out" / "agents")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "rl_vs_reference")
    parser.add_argument(
        "--no-train", action="store_true", help="skip agents missing from --agents (listed as such)"
    )
    args = parser.parse_args()
    rows, curves = [], {}
    for level in args.levels:
        reference = run_montecarlo(
            args.episodes, args.seed, args.out / f"reference_level{level}", level=level
        )
        rows.append({"policy": "reference", "level": level, "summary": reference})
        for algo in args.algos:
            directory = args.agents / f"{algo}_level{level}"
            if not (directory / "model.zip").exists():
                if args.no_train:
                    rows.append({"policy": f"{algo} (not trained)", "level": level, "summary": {}})
                    continue
                config = TrainConfig(algo=algo, timesteps=args.timesteps, level=level, seed=1)
                train(config, directory)
            totals = training_totals(directory)  # with the runs it continued
            result = run_montecarlo(
                args.episodes,
                args.seed,
                args.out / f"{algo}_level{level}",
                level=level,
                policy=str(directory),
            )
            result["propellant_vs_reference"] = (
                result["valve_open_time_s_median"] / reference["valve_open_time_s_median"]
            )
            rows.append({"policy": algo, "level": level, "summary": result, "training": totals})
            evaluations = np.load(directory / "evaluations.npz")
            stage = (
                " (last stage of a continued run)" if len(training_lineage(directory)) > 1 else ""
            )
            curves[f"{algo}, level {level}{stage}"] = (
                evaluations["timesteps"],
                evaluations["results"].mean(axis=1),
            )
    _write_markdown(rows, curves, args)
    for row in rows:
        print(
            json.dumps(
                {k: lookup(row["summary"], k) for k, _ in COLUMNS}
                | {"policy": row["policy"], "level": row["level"]}
            )
        )


def _write_markdown(rows: list[dict], curves: dict, args: argparse.Namespace) -> None:
    figure = Figure(figsize=(7, 4))
    axes = figure.add_subplot()
    for label, (steps, rewards) in curves.items():
        axes.plot(steps, rewards, label=label)
    axes.set_xlabel("training steps of the run (10 Hz decisions)")
    axes.set_ylabel("mean evaluation return")
    axes.grid(alpha=0.3)
    if curves:
        axes.legend()
    figure.savefig(ROOT / "docs" / "benchmarks_learning_curves.png", dpi=110)
    header = "| policy | level | " + " | ".join(name for _, name in COLUMNS)
    header += " | valve time vs reference | training steps | training wall (min) |"
    levels = " ".join(map(str, args.levels))
    lines = [
        f"Generated by `python benchmarks/rl_vs_reference.py --levels {levels}"
        f" --algos {' '.join(args.algos)} --episodes {args.episodes} --seed {args.seed}"
        f"{' --no-train' if args.no_train else ''}`: "
        f"{args.episodes} Monte Carlo scenarios per level (seed {args.seed}, never used in "
        "training), uneven floor, sensor noise on.",
        "",
        header,
        "|" + "---|" * (len(COLUMNS) + 5),
    ]
    for row in rows:
        summary, training = row["summary"], row.get("training")
        cells = [cell(lookup(summary, key)) for key, _ in COLUMNS]
        ratio = cell(summary.get("propellant_vs_reference"))
        steps, wall = (cell(training[0]), cell(training[1] / 60.0)) if training else ("-", "-")
        lines.append(
            f"| {row['policy']} | {row['level']} | "
            + " | ".join(cells)
            + f" | {ratio} | {steps} | {wall} |"
        )
    lines += ["", "![learning curves](benchmarks_learning_curves.png)"]
    replace_results(ROOT / "docs" / "benchmarks.md", "\n".join(lines))


if __name__ == "__main__":
    main()
