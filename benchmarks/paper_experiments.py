"""The paper's simulation experiments (section IV-A) with the reference stack, as
docs/results.md reports them.

- the Monte Carlo of random starts to the origin (`baselines.experiments.run_montecarlo`,
  as ``ff-gym montecarlo --episodes N --seed S``): scenario seed ``--seed`` on the uneven
  floor (the env's default seeded map) and on the flat floor, and seed ``--seed + 1`` on
  the uneven floor; with the valve-seconds the floor cost (uneven minus flat, from the
  same starts) and their share of the plan's;
- the impulse at the origin, controlled and uncontrolled (`run_stabilize`, as
  ``ff-gym stabilize``);
- the 2.2 m line with a 180 deg turn on the uneven and the flat floor (`run_line`, as
  ``ff-gym line``), with the flat floor's valve time over the optimal and the valve-seconds
  (and their share) that the uneven floor adds;
- the quantization feedback: the first ``--feedback-episodes`` flat-floor Monte Carlo
  starts of seed ``--seed`` followed by ``ReferencePolicy(quantization_feedback=False)``
  and by the default, each episode run by `baselines.evaluation.episode.run_episode` on the
  env the Monte Carlo builds (the default's episodes are checked to equal the Monte
  Carlo's);
- the default floor's steepest slope and its force on the platform.

Every run writes its summary, figures and time series under ``--out``. Scenario seeds 0
and 1 are development seeds (the reference stack was tuned on them). With ``--doc`` writes
``docs/results/paper_experiments.json``, rendered into docs/results.md by
`montecarlo_table`, `stabilize_table`, `line_on_time`, `line_table` and the figure
markers::

    python -m benchmarks.paper_experiments --episodes 100 --seed 0 --doc
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

from baselines.evaluation.episode import run_episode
from baselines.evaluation.montecarlo import Scenario, make_env, montecarlo_seeds
from baselines.evaluation.results import cell, markdown_table
from baselines.experiments import run_line, run_montecarlo, run_stabilize
from baselines.policies.reference import ReferencePolicy
from benchmarks.publish import add_doc_option, publish
from ff_gym.wrappers import DomainRandomization

ROOT = Path(__file__).resolve().parents[1]
DETAIL = ("episodes_detail", "figures", "data")  # per-episode and file lists: not in the record
# the paper's simulation figures (Bredenbeck et al., section IV-A; table III from the real
# platform) and the project's own targets, beside the measured ones
PAPER_ON_TIME = {  # thrusters 0-7 and the sum (s)
    "paper: optimal": "0.499 0.004 0.061 0.296 0.004 0.499 0.296 0.061 1.72",
    "paper: real": "0.30 3.40 0.70 1.30 3.40 0.30 1.30 0.70 11.40",
}


def _kept(summary: dict) -> dict:
    return {key: value for key, value in summary.items() if key not in DETAIL}


def montecarlo_run(out: Path, seed: int, episodes: int, floor: str) -> tuple[dict, list[dict]]:
    """A Monte Carlo's summary (without its per-episode list), with the spans between
    success and plan end and the plans' durations; and its per-episode records."""
    summary = run_montecarlo(out, seed, episodes, Scenario(floor=floor))
    records = summary["episodes_detail"]
    followed = [r for r in records if "errors" in r]
    before = [r["plan_duration_s"] - r["time_to_success_s"] for r in followed if r["success"]]
    durations = [r["plan_duration_s"] for r in followed]
    kept = _kept(summary)
    kept["success_before_plan_end_s"] = {
        "min": min(before, default=None),
        "median": statistics.median(before) if before else None,
        "max": max(before, default=None),
    }
    kept["plan_duration_s"] = {"median": statistics.median(durations), "max": max(durations)}
    return kept, records


def feedback_runs(seed: int, episodes: int, floor: str) -> dict[bool, list[dict]]:
    """The first `episodes` Monte Carlo starts of `seed` on `floor`, followed with the
    quantization feedback on (True) and off: each episode's record (`EpisodeLog.summary`),
    on the env and the reset seeds the Monte Carlo uses."""
    env = DomainRandomization(make_env(floor=floor), 0)
    runs: dict[bool, list[dict]] = {True: [], False: []}
    for feedback, records in runs.items():
        print(f"quantization feedback {'on' if feedback else 'off'}", file=sys.stderr, flush=True)
        policy = ReferencePolicy(env, quantization_feedback=feedback)
        for reset_seed in montecarlo_seeds(episodes, seed):
            records.append(run_episode(env, policy, seed=reset_seed).summary())
    env.close()
    return runs


def feedback_summary(records: list[dict]) -> dict:
    """The figures docs/results.md compares, over a list of episode records."""
    return {
        "episodes": len(records),
        "success_rate": float(np.mean([r["success"] for r in records])),
        "propellant_ratio_median": float(
            np.median([r["propellant"]["propellant_ratio"] for r in records])
        ),
        "tracking_error_m_mean": float(np.mean([r["errors"]["tracking_error_m"] for r in records])),
        "tracking_error_rad_mean": float(
            np.mean([r["errors"]["tracking_error_rad"] for r in records])
        ),
    }


def same_episodes(a: list[dict], b: list[dict]) -> bool:
    """Whether two lists of records hold the same episodes (start, outcome, valve time)."""
    keys = ("start", "time_to_success_s", "success")
    return len(a) == len(b) and all(
        all(x[k] == y[k] for k in keys)
        and x["propellant"]["valve_open_time_total_s"] == y["propellant"]["valve_open_time_total_s"]
        for x, y in zip(a, b)
    )


def default_floor() -> dict:
    """The env's default floor (seeded map 0): its steepest node slope and that slope's
    force on the platform (m g |grad h|, N)."""
    env = make_env()
    base = env.unwrapped
    slope = base.heightmap.max_slope
    weight = base.params.body.mass_kg * base.params.floor.gravity_m_s2
    env.close()
    return {"max_slope": slope, "max_slope_force_n": weight * slope}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100, help="Monte Carlo episodes")
    parser.add_argument("--seed", type=int, default=0, help="scenario seed (and seed + 1)")
    parser.add_argument(
        "--feedback-episodes", type=int, default=20, help="flat-floor starts, feedback on/off"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "paper_experiments")
    add_doc_option(parser)
    args = parser.parse_args()
    if args.feedback_episodes > args.episodes:
        parser.error("--feedback-episodes must not exceed --episodes")
    out, seed = args.out, args.seed
    runs: dict[str, Any] = {}
    flat_records: list[dict] = []
    for name, run_seed, floor in (
        ("uneven", seed, "random"),
        ("flat", seed, "flat"),
        ("uneven_second_seed", seed + 1, "random"),
    ):
        print(f"Monte Carlo {name}: seed {run_seed}", file=sys.stderr, flush=True)
        folder = out / f"montecarlo_{name}"
        runs[name], records = montecarlo_run(folder, run_seed, args.episodes, floor)
        if name == "flat":
            flat_records = records
    uneven, flat = runs["uneven"]["propellant"], runs["flat"]["propellant"]
    floor_cost = uneven["followed_valve_time_s"] - flat["followed_valve_time_s"]
    runs["floor_cost"] = {
        "valve_s": floor_cost,
        "share_of_plan": floor_cost / uneven["planned_valve_time_s"],
    }

    print("stabilize", file=sys.stderr, flush=True)
    stabilize = _kept(run_stabilize(out / "stabilize", 0))
    line = {}
    for name, floor in (("uneven", "random"), ("flat", "flat")):
        print(f"line, {name} floor", file=sys.stderr, flush=True)
        line[name] = _kept(run_line(out / f"line_{name}", 0, Scenario(floor=floor)))
    on_uneven, on_flat = line["uneven"]["valve_on_time_s"], line["flat"]["valve_on_time_s"]
    slope_s = on_uneven["followed_total"] - on_flat["followed_total"]
    line["flat_over_optimal"] = on_flat["followed_total"] / on_flat["optimal_total"]
    line["slope_valve_s"] = slope_s
    line["slope_share"] = slope_s / on_uneven["followed_total"]

    feedback = feedback_runs(seed, args.feedback_episodes, "flat")
    quantization = {
        "episodes": args.feedback_episodes,
        "seed": seed,
        "floor": "flat",
        "on": feedback_summary(feedback[True]),
        "off": feedback_summary(feedback[False]),
        "on_matches_montecarlo": same_episodes(
            feedback[True], flat_records[: args.feedback_episodes]
        ),
    }
    results = {
        "episodes": args.episodes,
        "seed": seed,
        "floor": default_floor(),
        "montecarlo": runs,
        "stabilize": stabilize,
        "line": line,
        "quantization_feedback": quantization,
    }
    publish("paper_experiments", results, args.doc)


# ------------------------------------------------------------------- docs/results.md


def _s(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f} s"


def _after_plan(value: float | None) -> str:
    if value is None:
        return "-"
    return f"{-value:.1f} s *before*" if value < 0 else f"{value:.1f} s after"


def montecarlo_table(record: dict) -> str:
    """docs/results.md's Monte Carlo table: uneven and flat floor, target, paper."""
    results = record["results"]
    runs = results["montecarlo"]
    uneven, flat = runs["uneven"], runs["flat"]

    def both(metric) -> list[str]:
        return [metric(uneven), metric(flat)]

    rows = [
        ["success rate", *both(lambda r: f"{r['success_rate']:.0%}"), "100%", "100%"],
        [
            "time to success, median / max",
            *both(
                lambda r: (
                    f"{_s(r['time_to_success_s']['median'])} / {_s(r['time_to_success_s']['max'])}"
                )
            ),
            "max <= 140 s",
            "< 140 s",
        ],
        [
            "latest success after its plan ends",
            *both(lambda r: _after_plan(r["time_after_plan_end_s_max"])),
            "<= 15 s after",
            "-",
        ],
        [
            "mean tracking error, position",
            *both(lambda r: f"{cell(r['tracking_error_m_mean'])} m"),
            "<= 0.025 m",
            "0.16 m",
        ],
        [
            "mean tracking error, yaw",
            *both(lambda r: f"{cell(r['tracking_error_rad_mean'])} rad"),
            "<= 0.01 rad",
            "5 deg (0.087 rad)",
        ],
        [
            "propellant ratio (followed / planned valve time), median",
            *both(lambda r: f"{r['propellant_ratio_median']:.2f}"),
            "flat <= 1.2",
            "-",
        ],
        [
            "wheel saturated, longest",
            *both(lambda r: f"{r['wheel_saturated_s_max']:.3g} s"),
            "-",
            "-",
        ],
    ]
    header = ["metric", "uneven floor", "flat floor", "target (ours)", "paper (simulation)"]
    return "\n".join(markdown_table(header, rows, str))


def stabilize_table(record: dict) -> str:
    """docs/results.md's stabilization table: controlled, uncontrolled, target, paper."""
    runs = record["results"]["stabilize"]
    controlled, uncontrolled = runs["controlled"], runs["uncontrolled"]
    rows = [
        [
            "largest distance from the origin",
            f"{cell(controlled['hold_radius_m'])} m",
            f"{uncontrolled['hold_radius_m']:.3g} m",
            "<= 0.03 m",
            "0.10 m",
        ],
        [
            "largest yaw error",
            f"{controlled['hold_yaw_error_deg']:.3g} deg",
            f"{uncontrolled['hold_yaw_error_deg']:.3g} deg",
            "<= 2 deg",
            "6 deg",
        ],
        [
            "valve open time, whole run",
            f"{controlled['valve_open_time_total_s']:.3g} s",
            f"{uncontrolled['valve_open_time_total_s']:.3g} s",
            "-",
            "-",
        ],
        [
            "wheel saturated",
            f"{controlled['wheel_saturated_s']:.3g} s",
            "-",
            "-",
            "saturated after the push",
        ],
    ]
    header = [
        f"metric (over the last {runs['hold_window_s']:g} s)",
        "controlled",
        "uncontrolled",
        "target (ours)",
        "paper (simulation)",
    ]
    return "\n".join(markdown_table(header, rows, str))


def line_on_time(record: dict) -> str:
    """docs/results.md's table III: optimal and followed on-time per thruster (uneven
    floor), beside the paper's."""
    times = record["results"]["line"]["uneven"]["valve_on_time_s"]
    header = ["thruster", *map(str, range(len(times["optimal"]))), "sum"]
    rows = [
        ["optimal on-time", *(f"{v:.2f} s" for v in [*times["optimal"], times["optimal_total"]])],
        [
            "followed on-time",
            *(f"{v:.2f} s" for v in [*times["followed"], times["followed_total"]]),
        ],
    ]
    rows += [
        [name, *(f"{value} s" for value in values.split())]
        for name, values in PAPER_ON_TIME.items()
    ]
    return "\n".join(markdown_table(header, rows, str))


def line_table(record: dict) -> str:
    """docs/results.md's line metrics (uneven floor): measured, target, paper (real)."""
    line = record["results"]["line"]["uneven"]
    rows = [
        [
            "mean tracking error, position",
            f"{cell(line['tracking_error_m_mean'])} m",
            "<= 0.025 m",
            "0.325 m",
        ],
        [
            "mean tracking error, yaw",
            f"{cell(line['tracking_error_rad_mean'])} rad",
            "<= 0.01 rad",
            "23.8 deg",
        ],
        ["wheel saturated", f"{line['wheel_saturated_s']:.3g} s", "-", "at both ends of its range"],
    ]
    header = ["metric", "measured", "target (ours)", "paper (real platform)"]
    return "\n".join(markdown_table(header, rows, str))


if __name__ == "__main__":
    main()
