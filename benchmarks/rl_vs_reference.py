"""Trained agents against the reference stack on the same seeded scenarios and unseen floors.

For each randomization level, the reference stack and every agent of ``--agents`` (shipped
names, e.g. ``ppo-goal``, or agent directories) run `ff-gym evaluate`'s Monte Carlo on the
same ``--episodes`` scenarios (``--seed``) on the uneven map drawn from ``--floor-seed``,
at every level (levels >= 1 randomize the platform on that one map): a scenario seed and
a map no training used. Each row has every metric `evaluate` reports, the median
propellant against the reference's, the commanded valve time the agent's speed shield
closed (as a share of what the agent commanded), and the agent's training: decisions,
wall time and decisions/s of its whole lineage, and its backend.

Writes the learning curves (``learning_curves.png``, from each agent's ``evaluations.npz``
where it has one) and each run's summary to ``--out`` and prints the rows as JSON. With
``--hold-s S`` (default 10) every goal episode runs on S seconds after it first enters the
success set (``Scenario.success_hold_s``; the paper's metrics stay those of the first
entry) and the rows add how each policy holds the goal and keeps its wheel in band
(`settling`). With
``--doc`` also writes ``docs/results/rl_vs_reference.json`` (rendered into
docs/benchmarks.md and README.md by `levels` and the figure markers) and the figure
``docs/benchmarks_learning_curves.png``. The defaults are the report set of
docs/benchmarks.md ("Which seeds are for what"): scenario seed 9100, floor seed 9200::

    python -m benchmarks.rl_vs_reference --levels 0 1 2 3 --agents ppo-goal sac-goal \\
        --episodes 100 --hold-s 10 --doc
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from baselines.evaluation.montecarlo import Scenario
from baselines.evaluation.results import lookup, markdown_table
from baselines.experiments import run_montecarlo
from baselines.learning.agent import training_lineage, training_totals
from baselines.policies import SHIPPED_AGENTS
from benchmarks.publish import add_doc_option, publish
from benchmarks.regenerate import source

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
DETAIL = ("episodes_detail", "figures", "data")  # per-episode and file lists: not in the record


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


def training(directory: Path) -> dict:
    """An agent's whole lineage: backends, decisions, wall time (min), decisions/s."""
    lineage = training_lineage(directory)
    decisions, wall_s = training_totals(directory)
    backends = sorted({run["config"].get("backend", "pymunk") for run in lineage})
    return {
        "backend": "+".join(backends),
        "decisions": decisions,
        "wall_min": wall_s / 60.0,
        "decisions_per_s": decisions / wall_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[0])
    parser.add_argument("--agents", nargs="+", default=["ppo-goal"])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=9100, help="scenario seed")
    parser.add_argument("--floor-seed", type=int, default=9200)
    parser.add_argument(
        "--hold-s", type=float, default=10.0, help="hold window after the success set (s)"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "rl_vs_reference")
    add_doc_option(parser)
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
            Scenario(floor=floor, level=level, success_hold_s=args.hold_s),
        )
        rows.append({"policy": "reference", "level": level, "summary": _kept(reference)})
        for spec, directory in directories.items():
            result = run_montecarlo(
                args.out / f"{Path(spec).name}_level{level}",
                args.seed,
                args.episodes,
                Scenario(policy=spec, floor=floor, level=level, success_hold_s=args.hold_s),
            )
            result["propellant_vs_reference"] = (
                result["valve_open_time_s_median"] / reference["valve_open_time_s_median"]
            )
            result["shield_share"] = shield_share(result)
            row = {"policy": Path(spec).name, "level": level, "summary": _kept(result)}
            rows.append(row | {"training": training(directory)})
            if (directory / "evaluations.npz").exists():
                evaluations = np.load(directory / "evaluations.npz")
                curves[Path(spec).name] = (evaluations["timesteps"], evaluations["results"])
    figure = learning_curves(curves, args.out)
    if args.doc:
        shutil.copyfile(figure, ROOT / "docs" / "benchmarks_learning_curves.png")
    results = {
        "episodes": args.episodes,
        "seed": args.seed,
        "floor_seed": args.floor_seed,
        "hold_s": args.hold_s,
        "rows": rows,
    }
    publish("rl_vs_reference", results | {"by": by_policy_and_level(rows)}, args.doc)


def _kept(summary: dict) -> dict:
    return {key: value for key, value in summary.items() if key not in DETAIL}


def by_policy_and_level(rows: list[dict]) -> dict:
    """The rows' summaries as ``{policy: {"level0": summary, ...}}``, for figure markers."""
    by: dict = {}
    for row in rows:
        by.setdefault(row["policy"], {})[f"level{row['level']}"] = row["summary"]
    return by


def learning_curves(curves: dict, out: Path) -> Path:
    """``out/learning_curves.png``: each agent's mean evaluation return over its last run."""
    figure = Figure(figsize=(7, 4))
    axes = figure.add_subplot()
    for label, (steps, returns) in curves.items():
        axes.plot(steps, returns.mean(axis=1), label=label)
    axes.set_xlabel("training decisions of the agent's last run (10 Hz)")
    axes.set_ylabel("mean evaluation return")
    axes.grid(alpha=0.3)
    if curves:
        axes.legend()
    out.mkdir(parents=True, exist_ok=True)
    figure.savefig(out / "learning_curves.png", dpi=110)
    return out / "learning_curves.png"


def levels(record: dict) -> str:
    """docs/benchmarks.md's table: every policy at every level, with its training."""
    results = record["results"]
    header = [
        "policy",
        "level",
        *(name for _, name in COLUMNS),
        *(f"training {t}" for t in TRAINING),
    ]
    lines = [
        f"{results['episodes']} Monte Carlo scenarios per level (scenario seed "
        f"{results['seed']}), on the uneven map of floor seed {results['floor_seed']} at every "
        "level (one map for all episodes), sensor noise on; from "
        f"{source(record)}.",
        "",
    ]
    lines += markdown_table(
        header,
        [
            [
                row["policy"],
                row["level"],
                *(lookup(row["summary"], key) for key, _ in COLUMNS),
                *(row["training"].values() if "training" in row else ["-"] * len(TRAINING)),
            ]
            for row in results["rows"]
        ],
    )
    return "\n".join(lines)


SETTLING = (  # (success_hold key, statistic, header) of the settling tables
    ("final_position_error_m", "median", "position error after the hold, median (m)"),
    ("final_position_error_m", "p95", "p95 (m)"),
    ("max_position_error_m", "p95", "largest during the hold, p95 (m)"),
    ("final_yaw_error_rad", "p95", "yaw error after the hold, p95 (rad)"),
    ("wheel_saturated_s", "p95", "wheel saturated per episode, p95 (s)"),
    ("wheel_outside_band_s", "p95", "wheel outside 25-75% of rated, p95 (s)"),
)


def _settling_table(record: dict, levels: list[int]) -> str:
    results = record["results"]
    rows = []
    for row in results["rows"]:
        hold = row["summary"].get("success_hold")
        if row["level"] in levels and hold:
            rows.append(
                [row["policy"], row["level"], f"{hold['held']} of {hold['episodes']}"]
                + [hold[key][statistic] for key, statistic, _ in SETTLING]
            )
    header = ["policy", "level", "held the whole window", *(name for *_, name in SETTLING)]
    lines = [
        f"Each episode runs on {results['hold_s']:g} s after it first enters the success set; "
        "errors over the episodes that entered it, the wheel's times over whole episodes; "
        f"{results['episodes']} scenarios of seed {results['seed']} on floor seed "
        f"{results['floor_seed']}, from {source(record)}.",
        "",
        *markdown_table(header, rows),
    ]
    return "\n".join(lines)


def settling(record: dict) -> str:
    """docs/benchmarks.md's settling table: how each policy holds the goal, every level."""
    return _settling_table(record, [row["level"] for row in record["results"]["rows"]])


def settling_at_level0(record: dict) -> str:
    """README's settling table: the same at level 0."""
    return _settling_table(record, [0])


if __name__ == "__main__":
    main()
