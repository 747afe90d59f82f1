"""The paper's TVLQR stack against the MPC follower on the same seeded scenarios.

Both run the paper's three experiments on the uneven floor with the platform file's
per-valve thrust spread (0.7 N) switched on: the Monte Carlo (``--episodes`` random
starts, ``--seed``), the impulse (stabilize) and the 2.2 m / 180 deg line; and, for the
wheel, the paper's discussion case: ``--mismatch-episodes`` Monte Carlo starts where every
pair of valves that should cancel mismatches by 10% (`mismatched_thrusts`), so that each
translation also turns the platform one way and the wheel must absorb it. TVLQR runs as
the paper's stack (no disturbance feed-forward); the MPC with its defaults (feed-forward
on). The MPC's solve times are also given over `reference_loop_s` (measured before and
after the runs, the best of both), the machine's speed in one number.

Prints progress on stderr and the results as JSON (every metric of both followers per
scenario, the MPC's valve time over TVLQR's, and the figures its targets are judged on);
with ``--doc`` also writes ``docs/results/mpc_vs_tvlqr.json``, which docs/mpc.md renders
(`targets`, `tables`). Runs write to ``--out`` (default ``out/mpc_vs_tvlqr``)::

    python -m benchmarks.mpc_vs_tvlqr --episodes 100 --mismatch-episodes 20 --seed 0 --doc
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from baselines import experiments
from baselines.evaluation.montecarlo import Scenario
from baselines.evaluation.results import lookup, markdown_table
from baselines.policies.reference import PAPER_STACK, StackConfig
from benchmarks.publish import add_doc_option, publish, reference_loop_s
from benchmarks.regenerate import source
from ff_gym.params import PlatformParams, load_platform

ROOT = Path(__file__).resolve().parents[1]
STACKS = {"tvlqr": PAPER_STACK, "mpc": StackConfig("mpc")}


def mismatched_thrusts(params: PlatformParams, mismatch: float = 0.10) -> np.ndarray:
    """Per-valve thrusts (N): +mismatch/2 on valves with a positive torque arm, -mismatch/2
    on the others. Two valves that push the same way from opposite sides (a pure force
    when equal) then leave a torque of the same sign for every translation."""
    arms = np.array([unit.torque_arm_m for unit in params.thrusters.units])
    return params.thrusters.nominal_thrust_n * (1.0 + np.sign(arms) * mismatch / 2)


def _per_run_saturation(records: list[dict[str, Any]]) -> list[float]:
    """Each Monte Carlo episode's wheel-saturated time (s); NaN for an unplanned one."""
    return [float(r.get("wheel_saturated_s", np.nan)) for r in records]


def _montecarlo_metrics(summary: dict[str, Any]) -> dict[str, Any]:
    records = summary["episodes_detail"]
    saturated = _per_run_saturation(records)
    fractions = [s / r["simulated_s"] for s, r in zip(saturated, records) if "simulated_s" in r]
    impulse = [lookup(r, "propellant.valve_impulse_total_n_s") for r in records]
    return {
        "success_rate": summary["success_rate"],
        "time_to_success_s_median": summary["time_to_success_s"]["median"],
        "time_to_success_s_max": summary["time_to_success_s"]["max"],
        "tracking_error_m_mean": summary["tracking_error_m_mean"],
        "tracking_error_rad_mean": summary["tracking_error_rad_mean"],
        "valve_open_time_s_total": summary["propellant"]["followed_valve_time_s"],
        "valve_open_time_s_median": summary["valve_open_time_s_median"],
        "valve_impulse_n_s_total": float(np.nansum(np.array(impulse, dtype=float))),
        "wheel_saturated_s_total": float(np.nansum(saturated)),
        "wheel_saturated_fraction_max": float(max(fractions, default=np.nan)),
        "wheel_speed_max_rad_s": float(
            max((r.get("wheel_speed_max_rad_s", np.nan) for r in records), default=np.nan)
        ),
        "saturation_per_episode_s": saturated,
        **_solver(summary),
    }


def _solver(summary: dict[str, Any]) -> dict[str, Any]:
    mpc = summary.get("mpc")
    if mpc is None:
        return {}
    return {
        "solve_time_ms_median": mpc["solve_time_ms_median"],
        "solve_time_ms_p99": mpc["solve_time_ms_p99"],
        "solves": mpc["solves"],
        "fallbacks": mpc["fallbacks"],
    }


def _stabilize_metrics(summary: dict[str, Any]) -> dict[str, Any]:
    controlled = summary["controlled"]
    return {
        "hold_radius_m": controlled["hold_radius_m"],
        "hold_yaw_error_deg": controlled["hold_yaw_error_deg"],
        "valve_open_time_s_total": controlled["valve_open_time_total_s"],
        "valve_impulse_n_s_total": controlled["valve_impulse_total_n_s"],
        "wheel_saturated_s_total": controlled["wheel_saturated_s"],
        "wheel_saturated_fraction_max": controlled["wheel_saturated_s"] / summary["simulated_s"],
        **_solver(summary),
    }


def _line_metrics(summary: dict[str, Any]) -> dict[str, Any]:
    simulated_s = summary["simulated_s"]
    return {
        "tracking_error_m_mean": summary["tracking_error_m_mean"],
        "tracking_error_rad_mean": summary["tracking_error_rad_mean"],
        "valve_open_time_s_total": summary["valve_on_time_s"]["followed_total"],
        "valve_impulse_n_s_total": summary["valve_impulse_total_n_s"],
        "wheel_saturated_s_total": summary["wheel_saturated_s"],
        "wheel_saturated_fraction_max": summary["wheel_saturated_s"] / simulated_s,
        **_solver(summary),
    }


def run(
    episodes: int, mismatch_episodes: int, seed: int, workers: int | None, out: Path
) -> dict[str, Any]:
    """Every scenario with both followers; {scenario: {follower: metrics}}."""
    results: dict[str, dict[str, Any]] = {s: {} for s in ROWS}
    thrusts = mismatched_thrusts(load_platform())
    for name, stack in STACKS.items():
        print(f"{name}: Monte Carlo, mismatch, stabilize, line", file=sys.stderr, flush=True)
        scenario = Scenario(stack=stack, thrust_spread=True)
        montecarlo = experiments.run_montecarlo(
            out / name / "montecarlo", seed, episodes, scenario, workers
        )
        results["montecarlo"][name] = _montecarlo_metrics(montecarlo)
        mismatch = experiments.run_montecarlo(
            out / name / "mismatch",
            seed,
            mismatch_episodes,
            Scenario(stack=stack, valve_thrust_n=thrusts),
            workers,
        )
        results["mismatch"][name] = _montecarlo_metrics(mismatch)
        stabilize = experiments.run_stabilize(out / name / "stabilize", seed, scenario)
        results["stabilize"][name] = _stabilize_metrics(stabilize)
        line = experiments.run_line(out / name / "line", seed, scenario)
        results["line"][name] = _line_metrics(line)
    return results


def derived(results: dict[str, Any], loop_s: float) -> dict[str, Any]:
    """Add to `results` (in place, and returned) what the docs quote beyond the metrics:
    each scenario's MPC valve time over TVLQR's (and the share it saves), its solve times
    over the reference loop (`loop_s`), and ``targets``, the figures the MPC's targets are
    judged on; drop the per-episode saturation lists they are computed from."""
    for scenario in ROWS:
        mpc, tvlqr = results[scenario]["mpc"], results[scenario]["tvlqr"]
        mpc["valve_time_vs_tvlqr"] = (
            mpc["valve_open_time_s_total"] / tvlqr["valve_open_time_s_total"]
        )
        mpc["valve_time_saved_vs_tvlqr"] = 1.0 - mpc["valve_time_vs_tvlqr"]
        for statistic in ("median", "p99"):
            mpc[f"solve_time_{statistic}_vs_loop"] = (
                mpc[f"solve_time_ms_{statistic}"] / 1000.0 / loop_s
            )
    timed = [results[s]["mpc"] for s in ("montecarlo", "stabilize", "line")]
    runs = {
        name: results["montecarlo"][name]["saturation_per_episode_s"]
        + results["mismatch"][name]["saturation_per_episode_s"]
        + [results[s][name]["wheel_saturated_s_total"] for s in ("stabilize", "line")]
        for name in STACKS
    }
    pairs = [  # runs where TVLQR saturated and both have the metric (planned, followed)
        (t, m) for t, m in zip(runs["tvlqr"], runs["mpc"]) if t > 0 and math.isfinite(m)
    ]
    scenarios = ("montecarlo", "mismatch")
    results["targets"] = {
        "solve_time_ms_median_worst": max(r["solve_time_ms_median"] for r in timed),
        "solve_time_ms_p99_worst": max(r["solve_time_ms_p99"] for r in timed),
        "solve_time_median_worst_vs_loop": max(r["solve_time_median_vs_loop"] for r in timed),
        "solve_time_p99_worst_vs_loop": max(r["solve_time_p99_vs_loop"] for r in timed),
        "runs": len(runs["tvlqr"]),
        "tvlqr_saturated_runs": sum(1 for t in runs["tvlqr"] if t > 0),
        "mpc_saturated_runs": sum(1 for m in runs["mpc"] if m > 0),
        "saturation_pairs": len(pairs),
        "wheel_saturated_vs_tvlqr": (
            sum(m for _, m in pairs) / sum(t for t, _ in pairs) if pairs else None
        ),
        "wheel_saturated_fraction_worst": max(
            results[s]["mpc"]["wheel_saturated_fraction_max"] for s in ROWS
        ),
        "valve_time_vs_tvlqr_max": max(
            results[s]["mpc"]["valve_time_vs_tvlqr"] for s in ("montecarlo", "stabilize", "line")
        ),
        **{
            f"{name}_wheel_speed_max_rad_s": max(
                results[s][name]["wheel_speed_max_rad_s"] for s in scenarios
            )
            for name in STACKS
        },
    }
    for scenario in ROWS:
        for metrics in results[scenario].values():
            metrics.pop("saturation_per_episode_s", None)
    return results


def targets(results: dict[str, Any]) -> list[list[Any]]:
    """Rows [target, MPC, met]: each of the MPC's targets against `results`; a timing's
    figure is given with its ratio to the reference loop and no verdict."""
    mc, stab, goal = results["montecarlo"]["mpc"], results["stabilize"]["mpc"], results["targets"]
    ratio = goal["wheel_saturated_vs_tvlqr"]
    propellant = [
        results[s]["mpc"]["valve_time_vs_tvlqr"] for s in ("montecarlo", "stabilize", "line")
    ]
    return [
        _timing("MPC solve median (worst scenario) <= 10 ms", goal, "median"),
        _timing("MPC solve p99 (worst scenario) <= 50 ms", goal, "p99"),
        ["Monte Carlo success 100%", f"{mc['success_rate']:.0%}", mc["success_rate"] == 1.0],
        _at_most("Monte Carlo tracking", mc["tracking_error_m_mean"], 0.01, "{:.4f} m"),
        _at_most("Monte Carlo tracking", mc["tracking_error_rad_mean"], 0.005, "{:.4f} rad"),
        _at_most("impulse hold, last 60 s", stab["hold_radius_m"], 0.01, "{:.4f} m"),
        _at_most("impulse hold, last 60 s", stab["hold_yaw_error_deg"], 1.0, "{:.2f} deg"),
        [
            "wheel saturated <= 0.1 x TVLQR's where TVLQR saturates "
            f"({goal['saturation_pairs']} runs)",
            "-" if ratio is None else f"{ratio:.3f} x",
            None if ratio is None else ratio <= 0.1,
        ],
        [
            "wheel saturated <= 1% of any run",
            f"{goal['wheel_saturated_fraction_worst']:.2%}",
            goal["wheel_saturated_fraction_worst"] <= 0.01,
        ],
        [
            "valve time <= TVLQR + 10% (MC, impulse, line)",
            ", ".join(f"{p:.3f} x" for p in propellant),
            max(propellant) <= 1.1,
        ],
    ]


def _timing(label: str, goal: dict[str, Any], statistic: str) -> list[Any]:
    """A timing's target row: the figure in ms and over the reference loop, no verdict
    (a timing depends on the machine and its load)."""
    milliseconds = goal[f"solve_time_ms_{statistic}_worst"]
    over_loop = goal[f"solve_time_{statistic}_worst_vs_loop"]
    return [label, f"{milliseconds:.2f} ms ({over_loop:.4f} x the reference loop)", "-"]


def _at_most(label: str, value: float, limit: float, text: str) -> list[Any]:
    """A target row: "label <= limit unit", the value in `text`'s format, met or not."""
    unit = text.split()[-1]
    return [f"{label} <= {limit:g} {unit}", text.format(value), value <= limit]


SOLVER_ROWS = [
    ("solve_time_ms_median", "MPC solve, median (ms)"),
    ("solve_time_median_vs_loop", "MPC solve, median / reference loop"),
    ("solve_time_ms_p99", "MPC solve, 99th percentile (ms)"),
    ("solve_time_p99_vs_loop", "MPC solve, 99th percentile / reference loop"),
    ("fallbacks", "fallbacks to TVLQR"),
]
SINGLE_RUN_ROWS = [  # the impulse and the line: one run each
    ("valve_open_time_s_total", "valve open time (s)"),
    ("valve_impulse_n_s_total", "valve impulse (N s)"),
    ("wheel_saturated_s_total", "wheel saturated (s)"),
]
ROWS = {
    "montecarlo": [
        ("success_rate", "success rate"),
        ("time_to_success_s_median", "time to success, median (s)"),
        ("time_to_success_s_max", "time to success, max (s)"),
        ("tracking_error_m_mean", "mean tracking error (m)"),
        ("tracking_error_rad_mean", "mean tracking error (rad)"),
        ("valve_open_time_s_total", "valve open time, all episodes (s)"),
        ("valve_open_time_s_median", "valve open time, median episode (s)"),
        ("valve_impulse_n_s_total", "valve impulse, all episodes (N s)"),
        ("wheel_saturated_s_total", "wheel saturated, all episodes (s)"),
        ("wheel_saturated_fraction_max", "wheel saturated, worst run (fraction)"),
        ("wheel_speed_max_rad_s", "wheel speed, max (rad/s; rated 54.5)"),
        *SOLVER_ROWS,
    ],
    "mismatch": [
        ("success_rate", "success rate"),
        ("tracking_error_m_mean", "mean tracking error (m)"),
        ("tracking_error_rad_mean", "mean tracking error (rad)"),
        ("valve_open_time_s_total", "valve open time, all episodes (s)"),
        ("wheel_saturated_s_total", "wheel saturated, all episodes (s)"),
        ("wheel_speed_max_rad_s", "wheel speed, max (rad/s; rated 54.5)"),
        ("fallbacks", "fallbacks to TVLQR"),
    ],
    "stabilize": [
        ("hold_radius_m", "hold radius, last 60 s (m)"),
        ("hold_yaw_error_deg", "hold yaw error, last 60 s (deg)"),
        *SINGLE_RUN_ROWS,
        *SOLVER_ROWS,
    ],
    "line": [
        ("tracking_error_m_mean", "mean tracking error (m)"),
        ("tracking_error_rad_mean", "mean tracking error (rad)"),
        *SINGLE_RUN_ROWS,
        *SOLVER_ROWS,
    ],
}
TITLES = {
    "montecarlo": "Monte Carlo",
    "mismatch": "Monte Carlo starts with every cancelling valve pair mismatched by 10%",
    "stabilize": "The paper's impulse (stabilize)",
    "line": "The 2.2 m line with a 180 deg turn",
}


def markdown(record: dict[str, Any]) -> str:
    """docs/mpc.md's results: the targets and every scenario's metrics, both followers."""
    results = record["results"]
    lines = [
        f"Generated by {source(record)}: uneven floor, sensor noise, per-valve thrust spread "
        "0.7 N (the mismatch scenario: the given mismatch instead); TVLQR as the paper's "
        "stack, the MPC with its defaults (disturbance feed-forward, wrench modulation). "
        "The reference loop (`benchmarks.publish.reference_loop_s`) took "
        f"{results['reference_loop_s']:.3f} s in the same run (the best of "
        + " s before and ".join(f"{s:.3f}" for s in results["reference_loop_s_before_after"])
        + " s after the runs).",
        "",
        "### Targets",
        "",
        "The targets are the project's own (the paper sets none for an MPC follower). A "
        "solve time depends on the machine and its load: it is given in ms and over the "
        "reference loop, with no verdict.",
        "",
        *markdown_table(["target", "MPC", "met"], targets(results)),
    ]
    for scenario, rows in ROWS.items():
        lines += ["", f"### {TITLES[scenario]}", ""]
        lines += markdown_table(
            ["metric", "TVLQR (paper)", "MPC"],
            [
                [label, results[scenario]["tvlqr"].get(key), results[scenario]["mpc"].get(key)]
                for key, label in rows
            ],
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--mismatch-episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None, help="default: CPU count")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "mpc_vs_tvlqr")
    add_doc_option(parser)
    args = parser.parse_args()
    loop_before = reference_loop_s()
    results = run(args.episodes, args.mismatch_episodes, args.seed, args.workers, args.out)
    loop_after = reference_loop_s()
    loop_s = min(loop_before, loop_after)
    settings = {
        "episodes": args.episodes,
        "mismatch_episodes": args.mismatch_episodes,
        "seed": args.seed,
        "reference_loop_s": loop_s,
        "reference_loop_s_before_after": [loop_before, loop_after],
    }
    publish("mpc_vs_tvlqr", settings | derived(results, loop_s), args.doc)


if __name__ == "__main__":
    main()
