"""The paper's TVLQR stack against the MPC follower on the same seeded scenarios.

Both run the paper's three experiments on the uneven floor with the platform file's
per-valve thrust spread (0.7 N) switched on: the Monte Carlo (``--episodes`` random
starts, ``--seed``), the impulse (stabilize) and the 2.2 m / 180 deg line; and, for the
wheel, the paper's discussion case: ``--mismatch-episodes`` Monte Carlo starts where every
pair of valves that should cancel mismatches by 10% (`mismatched_thrusts`), so that each
translation also turns the platform one way and the wheel must absorb it. TVLQR runs as
the paper's stack (no disturbance feed-forward); the MPC with its defaults (feed-forward
on). Prints progress on stderr and one JSON object of the numbers; with ``--doc`` also
writes ``docs/mpc.md``'s results section (between its ``results`` markers) with every
metric beside its target. Runs write to ``--out`` (default ``out/mpc_vs_tvlqr``).

Run: ``python benchmarks/mpc_vs_tvlqr.py [--doc]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from baselines import experiments
from baselines.evaluation.montecarlo import Scenario
from baselines.evaluation.results import lookup, markdown_table, replace_results
from baselines.policies.reference import PAPER_STACK, StackConfig
from ff_gym.files import strict_json
from ff_gym.params import PlatformParams, load_platform

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "mpc.md"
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
        started = time.perf_counter()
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
        results["montecarlo"][name]["wall_s_all_scenarios"] = time.perf_counter() - started
    return results


def targets(results: dict[str, Any]) -> list[list[Any]]:
    """Rows [target, measured, met]: each of the MPC's targets (the limits below) against
    `results`."""
    mc, stab, line = (results[s]["mpc"] for s in ("montecarlo", "stabilize", "line"))
    solve_median = max(r["solve_time_ms_median"] for r in (mc, stab, line))
    solve_p99 = max(r["solve_time_ms_p99"] for r in (mc, stab, line))
    runs = {
        name: results["montecarlo"][name]["saturation_per_episode_s"]
        + results["mismatch"][name]["saturation_per_episode_s"]
        + [results[s][name]["wheel_saturated_s_total"] for s in ("stabilize", "line")]
        for name in STACKS
    }
    pairs = [  # runs where TVLQR saturated and both have the metric (planned, followed)
        (t, m) for t, m in zip(runs["tvlqr"], runs["mpc"]) if t > 0 and math.isfinite(m)
    ]
    saturation_ratio = sum(m for _, m in pairs) / sum(t for t, _ in pairs) if pairs else None
    mismatch = results["mismatch"]["mpc"]
    worst_fraction = max(r["wheel_saturated_fraction_max"] for r in (mc, stab, line, mismatch))
    propellant = [
        results[s]["mpc"]["valve_open_time_s_total"]
        / results[s]["tvlqr"]["valve_open_time_s_total"]
        for s in ("montecarlo", "stabilize", "line")
    ]
    return [
        _at_most("MPC solve median (worst scenario)", solve_median, 10, "{:.2f} ms"),
        _at_most("MPC solve p99 (worst scenario)", solve_p99, 50, "{:.2f} ms"),
        ["Monte Carlo success 100%", f"{mc['success_rate']:.0%}", mc["success_rate"] == 1.0],
        _at_most("Monte Carlo tracking", mc["tracking_error_m_mean"], 0.01, "{:.4f} m"),
        _at_most("Monte Carlo tracking", mc["tracking_error_rad_mean"], 0.005, "{:.4f} rad"),
        _at_most("impulse hold, last 60 s", stab["hold_radius_m"], 0.01, "{:.4f} m"),
        _at_most("impulse hold, last 60 s", stab["hold_yaw_error_deg"], 1.0, "{:.2f} deg"),
        [
            f"wheel saturated <= 0.1 x TVLQR's where TVLQR saturates ({len(pairs)} runs)",
            "-" if saturation_ratio is None else f"{saturation_ratio:.3f} x",
            None if saturation_ratio is None else saturation_ratio <= 0.1,
        ],
        ["wheel saturated <= 1% of any run", f"{worst_fraction:.2%}", worst_fraction <= 0.01],
        [
            "valve time <= TVLQR + 10% (MC, impulse, line)",
            ", ".join(f"{p:.3f}" for p in propellant),
            max(propellant) <= 1.1,
        ],
    ]


def _at_most(label: str, value: float, limit: float, text: str) -> list[Any]:
    """A target row: "label <= limit unit", the value in `text`'s format, met or not."""
    unit = text.split()[-1]
    return [f"{label} <= {limit:g} {unit}", text.format(value), value <= limit]


SOLVER_ROWS = [
    ("solve_time_ms_median", "MPC solve, median (ms)"),
    ("solve_time_ms_p99", "MPC solve, 99th percentile (ms)"),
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


def markdown(results: dict[str, Any], args: argparse.Namespace) -> str:
    command = (
        f"python benchmarks/mpc_vs_tvlqr.py --episodes {args.episodes} "
        f"--mismatch-episodes {args.mismatch_episodes} --seed {args.seed} --doc"
    )
    lines = [
        f"Generated by `{command}` on {time.strftime('%Y-%m-%d')} ({os.cpu_count()} cores): "
        "uneven floor, sensor noise, per-valve thrust spread 0.7 N (the mismatch scenario: "
        "the given mismatch instead); TVLQR as the paper's stack, the MPC with its defaults "
        "(disturbance feed-forward, wrench modulation).",
        "",
        "### Targets",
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
    parser.add_argument(
        "--doc", action="store_true", help=f"write the results section of {DOC.name}"
    )
    args = parser.parse_args()
    results = run(args.episodes, args.mismatch_episodes, args.seed, args.workers, args.out)
    if args.doc:
        replace_results(DOC, markdown(results, args))
    for scenario in results.values():
        for metrics in scenario.values():
            metrics.pop("saturation_per_episode_s", None)
    print(json.dumps(strict_json(results), indent=2))


if __name__ == "__main__":
    main()
