"""Thrusters as they are: five stacks at four valve thrusts, with and without timing limits.

On the same seeded Monte Carlo starts (``--episodes``, ``--seed``; the paper's random
starts to the origin, the seeded uneven floor, sensor noise on, no thrust spread) every
stack of `STACKS` runs on REACSA with DFKI's valves (``ff_gym/platforms/reacsa_dfki.toml``)
with every valve's thrust set to each of ``--thrusts`` (N), once with the file's valve
timing limits (min on 0.1 s, max on 0.3 s, min off 0.2 s: "limits") and once without
them ("free"). The platform variants are written by `thrust_variant` from the shipped
file into ``--out``/platforms (nothing else of the file changes). Per cell: success,
tracking error, propellant (valve open time), the valves the plant's timing rule changed
(``info["valve_timing_episode"]``, summed over the episodes), and, for the followers that
solve, their solve times (median and 99th percentile, ms, and over the reference loop
`benchmarks.publish.reference_loop_s`, the best of before and after the runs).

`derived` adds each cell's valve time over the paper stack's, the targets and the test of
Stark, Middelberg and Vyas's finding (`finding`), which docs/thrusters.md renders
(`targets`, `tables`, `finding`) from ``docs/results/thrusters.json`` (``--doc``).

A mixed-integer MPC episode solves one MILP per 100 ms slot (tens of ms each): the
episode count and the parallel workers (episodes of a cell in forked processes) are
options, with a smoke run's defaults. The full setting, 20 episodes a cell on 2 workers::

    python -m benchmarks.thrusters --episodes 20 --workers 2 --seed 0 --doc
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from baselines.evaluation.montecarlo import Scenario, evaluate
from baselines.evaluation.results import markdown_table
from baselines.policies.reference import PAPER_STACK, StackConfig
from benchmarks.publish import add_doc_option, publish, reference_loop_s
from benchmarks.regenerate import source
from ff_gym.files import write_text_whole
from ff_gym.params import PLATFORMS_DIR, TIMING_LIMITS, PlatformParams, load_platform, platform_toml
from ff_gym.valve_timing import RULES

ROOT = Path(__file__).resolve().parents[1]
DFKI_FILE = PLATFORMS_DIR / "reacsa_dfki.toml"
THRUSTS_N = (2.5, 5.0, 10.0, 20.0)
TIMINGS = ("limits", "free")  # the file's valve timing limits, or none
STACKS = {  # name: (stack, label)
    "tvlqr": (PAPER_STACK, "TVLQR + Sigma-Delta (paper)"),
    "mpc": (StackConfig("mpc"), "LTV MPC + wrench modulator"),
    "mpc-sd": (StackConfig("mpc", modulation="valve"), "LTV MPC + Sigma-Delta"),
    "bimpc": (StackConfig("bimpc"), "binary-informed MPC"),
    "mimpc": (StackConfig("mimpc"), "mixed-integer MPC"),
}
LOW, HIGH = 0, -1  # the indices of the lowest and highest thrust in a run's thrusts


def thrust_variant(thrust_n: float, limits: bool) -> PlatformParams:
    """REACSA with DFKI's valves, every valve at `thrust_n` (N), with the file's timing
    limits or without any (`limits`); everything else as the shipped file."""
    overrides: dict[str, Any] = {"thrusters.nominal_thrust_n": float(thrust_n)}
    if not limits:
        overrides |= {f"thrusters.{name}": None for name in TIMING_LIMITS}
    return load_platform(DFKI_FILE, overrides)


def write_variant(folder: Path, thrust_n: float, limits: bool) -> Path:
    """`thrust_variant` as a platform file in `folder` (its path)."""
    params = thrust_variant(thrust_n, limits)
    thrust = f"{thrust_n:g}".replace(".", "p")
    name = f"reacsa_dfki_{thrust}N_{'limits' if limits else 'free'}.toml"
    header = (
        f"{DFKI_FILE.name} with every valve at {thrust_n:g} N, "
        f"{'its' if limits else 'no'} valve timing limits (benchmarks.thrusters)"
    )
    folder.mkdir(parents=True, exist_ok=True)
    write_text_whole(folder / name, platform_toml(params, header))
    return folder / name


def cell_metrics(summary: dict[str, Any], follower: str) -> dict[str, Any]:
    """One cell's metrics from `evaluate`'s summary of follower `follower`'s stack."""
    records = summary["episodes_detail"]
    timing = [r["valve_timing_episode"] for r in records if "valve_timing_episode" in r]
    by_rule = {rule: sum(t[rule] for t in timing) for rule in RULES} if timing else None
    solver = summary.get(follower, {})
    return {
        "episodes": summary["episodes"],
        "success_rate": summary["success_rate"],
        "end_reasons": dict(Counter(r.get("end_reason", "not planned") for r in records)),
        "time_to_success_s_median": summary["time_to_success_s"]["median"],
        "tracking_error_m_mean": summary["tracking_error_m_mean"],
        "tracking_error_rad_mean": summary["tracking_error_rad_mean"],
        "valve_open_time_s_total": summary["propellant"]["followed_valve_time_s"],
        "valve_open_time_s_median": summary["valve_open_time_s_median"],
        "wheel_saturated_s_max": summary["wheel_saturated_s_max"],
        "planning_failures": summary["planning_failures"],
        "wall_s": summary["wall_s"],
        "limit_corrections": None if by_rule is None else sum(by_rule.values()),
        "limit_corrections_by_rule": by_rule,
        **{
            key: solver[key]
            for key in (
                "solve_time_ms_median",
                "solve_time_ms_p99",
                "solves",
                "fallbacks",
                "time_limit_hits",
            )
            if key in solver
        },
    }


def run(
    episodes: int,
    seed: int,
    workers: int,
    out: Path,
    thrusts: tuple[float, ...] = THRUSTS_N,
    stacks: tuple[str, ...] = tuple(STACKS),
) -> dict[str, list[dict[str, Any]]]:
    """Every cell: {timing: [{"thrust_n": F, "stacks": {stack: metrics}} per thrust]}."""
    cells: dict[str, list[dict[str, Any]]] = {}
    for timing in TIMINGS:
        cells[timing] = []
        for thrust_n in thrusts:
            platform = write_variant(out / "platforms", thrust_n, timing == "limits")
            row: dict[str, Any] = {"thrust_n": thrust_n, "stacks": {}}
            for name in stacks:
                stack = STACKS[name][0]
                print(f"{timing}, {thrust_n:g} N: {name}", file=sys.stderr, flush=True)
                scenario = Scenario(stack=stack, platform=platform)
                folder = out / timing / f"{thrust_n:g}N" / name
                summary = evaluate(folder, seed, episodes, scenario, workers).summary
                row["stacks"][name] = cell_metrics(summary, stack.follower)
            cells[timing].append(row)
    return cells


def _ratio(numerator: float | None, denominator: float | None) -> float | None:
    """numerator / denominator, None where either is missing or the denominator is 0."""
    if numerator is None or denominator is None or not denominator:
        return None
    if not (math.isfinite(numerator) and math.isfinite(denominator)):
        return None
    return numerator / denominator


def derived(results: dict[str, Any], loop_s: float) -> dict[str, Any]:
    """Add to `results` (in place, and returned): per cell each stack's valve time over
    the paper stack's (``valve_time_vs_tvlqr``) and its solve times over the reference loop
    (`loop_s`); ``targets`` (the figures the targets are judged on) and ``finding`` (the
    figures Stark et al.'s finding is tested on, `finding_checks`)."""
    for rows in results["cells"].values():
        for row in rows:
            cells = row["stacks"]
            paper = cells.get("tvlqr", {}).get("valve_open_time_s_total")
            for metrics in cells.values():
                metrics["valve_time_vs_tvlqr"] = _ratio(metrics["valve_open_time_s_total"], paper)
                if metrics.get("time_limit_hits") is not None:
                    metrics["time_limit_share"] = _ratio(
                        metrics["time_limit_hits"], metrics["solves"]
                    )
                for statistic in ("median", "p99"):
                    solve_ms = metrics.get(f"solve_time_ms_{statistic}")
                    if solve_ms is not None:
                        metrics[f"solve_time_{statistic}_vs_loop"] = solve_ms / 1e3 / loop_s
    results["finding"] = {timing: finding_checks(rows) for timing, rows in results["cells"].items()}
    return results


def finding_checks(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures the three parts of Stark et al.'s finding are judged on, over the
    thrusts of one timing setting (`rows`), and each part's verdict (None where a stack
    it needs was not run):

    - ``mimpc_less_propellant_at_low_thrust``: at the lowest thrust, the mixed-integer
      MPC's valve time is below the continuous MPC + Sigma-Delta's (``low_mimpc_vs_mpc_sd``
      under 1) and the binary-informed MPC's;
    - ``mpc_sd_unstable_at_high_thrust``: the continuous MPC + Sigma-Delta succeeds less
      often at the highest thrust than at the lowest, and less often than the
      mixed-integer MPC there;
    - ``informed_narrows_the_gap``: the binary-informed MPC is closer to the mixed-integer
      MPC than the continuous MPC + Sigma-Delta is, in valve time at the lowest thrust and
      in success at the highest (at least as close in both, closer in one).
    """
    low, high = rows[LOW]["stacks"], rows[HIGH]["stacks"]
    needed = ("mimpc", "mpc-sd", "bimpc")
    checks: dict[str, Any] = {
        "low_thrust_n": rows[LOW]["thrust_n"],
        "high_thrust_n": rows[HIGH]["thrust_n"],
    }
    if not all(name in low for name in needed):
        return checks | dict.fromkeys(
            (
                "mimpc_less_propellant_at_low_thrust",
                "mpc_sd_unstable_at_high_thrust",
                "informed_narrows_the_gap",
            )
        )

    def valve_time(cells: dict[str, Any], name: str) -> float:
        return cells[name]["valve_open_time_s_total"]

    checks["low_mimpc_vs_mpc_sd"] = _ratio(valve_time(low, "mimpc"), valve_time(low, "mpc-sd"))
    checks["low_mimpc_vs_bimpc"] = _ratio(valve_time(low, "mimpc"), valve_time(low, "bimpc"))
    checks["low_bimpc_vs_mpc_sd"] = _ratio(valve_time(low, "bimpc"), valve_time(low, "mpc-sd"))
    for name in needed:
        checks[f"{name}_success_low"] = low[name]["success_rate"]
        checks[f"{name}_success_high"] = high[name]["success_rate"]
        checks[f"{name}_tracking_m_low"] = low[name]["tracking_error_m_mean"]
        checks[f"{name}_tracking_m_high"] = high[name]["tracking_error_m_mean"]
    mimpc_vs_sd, mimpc_vs_bi = checks["low_mimpc_vs_mpc_sd"], checks["low_mimpc_vs_bimpc"]
    checks["mimpc_less_propellant_at_low_thrust"] = (
        None if mimpc_vs_sd is None or mimpc_vs_bi is None else mimpc_vs_sd < 1 and mimpc_vs_bi < 1
    )
    sd_low, sd_high = checks["mpc-sd_success_low"], checks["mpc-sd_success_high"]
    checks["mpc_sd_unstable_at_high_thrust"] = (
        sd_high < sd_low and sd_high < high["mimpc"]["success_rate"]
    )
    gaps = {}
    for name in ("mpc-sd", "bimpc"):
        propellant = _ratio(valve_time(low, name), valve_time(low, "mimpc"))
        gaps[name] = (
            math.inf if propellant is None else abs(propellant - 1.0),
            abs(high[name]["success_rate"] - high["mimpc"]["success_rate"]),
        )
    checks["propellant_gap_low"] = {name: gap[0] for name, gap in gaps.items()}
    checks["success_gap_high"] = {name: gap[1] for name, gap in gaps.items()}
    informed, modulated = gaps["bimpc"], gaps["mpc-sd"]
    checks["informed_narrows_the_gap"] = all(i <= m for i, m in zip(informed, modulated)) and any(
        i < m for i, m in zip(informed, modulated)
    )
    return checks


TABLE_ROWS = (  # (metric, title, format)
    ("success_rate", "Success rate", ".0%"),
    ("time_to_success_s_median", "Time to success, median (s)", ".1f"),
    ("tracking_error_m_mean", "Mean tracking error (m)", ".4f"),
    ("valve_open_time_s_total", "Propellant: valve open time, all episodes (s)", ".1f"),
    ("valve_time_vs_tvlqr", "Valve open time over the paper stack's", ".2f"),
    ("limit_corrections", "Valves the plant's timing rule changed, all episodes", "d"),
    ("solve_time_ms_median", "Solve time per slot, median (ms)", ".2f"),
    ("solve_time_ms_p99", "Solve time per slot, 99th percentile (ms)", ".2f"),
    ("fallbacks", "Solves that fell back", "d"),
    ("time_limit_share", "Share of solves past the time limit (mixed-integer MPC: 50 ms)", ".0%"),
)
TIMING_TITLES = {
    "limits": "With the valve timing limits (min on 0.1 s, max on 0.3 s, min off 0.2 s)",
    "free": "Without valve timing limits",
}


def _shown(value: Any, spec: str) -> str:
    """A table cell: `value` by `spec`, "-" where it is missing or not finite."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, spec)


def tables(record: dict[str, Any]) -> str:
    """docs/thrusters.md's tables: per timing setting, per metric, stacks by thrust."""
    results = record["results"]
    lines = [
        f"Generated by {source(record)}: {results['episodes']} episodes a cell (seed "
        f"{results['seed']}), the reference loop (`benchmarks.publish.reference_loop_s`) "
        f"{results['reference_loop_s']:.3f} s in the same run; the run took "
        f"{results['wall_s'] / 60:.0f} min on {results['workers']} worker(s).",
    ]
    for timing, rows in results["cells"].items():
        lines += ["", f"### {TIMING_TITLES[timing]}"]
        header = ["stack", *(f"{row['thrust_n']:g} N" for row in rows)]
        for key, title, spec in TABLE_ROWS:
            names = [n for n in rows[0]["stacks"] if rows[0]["stacks"][n].get(key) is not None]
            if not names:
                continue
            body = [
                [STACKS[n][1], *(_shown(row["stacks"][n].get(key), spec) for row in rows)]
                for n in names
            ]
            lines += ["", f"**{title}**", "", *markdown_table(header, body, str)]
    return "\n".join(lines)


def targets(record: dict[str, Any]) -> str:
    """docs/thrusters.md's targets: each judged with the timing limits on, per thrust
    (solve times without a verdict beyond the slot: a timing depends on the machine)."""
    results = record["results"]
    rows = results["cells"]["limits"]
    header = ["target", *(f"{row['thrust_n']:g} N" for row in rows)]
    body = []

    def per_thrust(label: str, judge: Any) -> None:
        body.append([label, *(judge(row["stacks"]) for row in rows)])

    for name in ("tvlqr", "mpc", "mimpc"):
        if name not in rows[0]["stacks"]:
            continue
        label = STACKS[name][1]
        per_thrust(
            f"{label}: success 100%",
            lambda cells, n=name: _verdict(cells[n]["success_rate"], ".0%", lambda v: v == 1.0),
        )
        if name != "mimpc":
            per_thrust(
                f"{label}: no valve changed by the plant",
                lambda cells, n=name: _verdict(
                    cells[n]["limit_corrections"], "d", lambda v: v == 0
                ),
            )
    if "mimpc" in rows[0]["stacks"]:
        per_thrust(
            "mixed-integer MPC: valve time <= 0.9 x the paper stack's (the target is at 10 N)",
            lambda cells: _verdict(
                cells["mimpc"].get("valve_time_vs_tvlqr"), ".2f", lambda v: v <= 0.9
            ),
        )
        per_thrust(
            "mixed-integer MPC: solve p99 within the 100 ms slot (capped by its 50 ms limit; "
            "this machine, this load)",
            lambda cells: _verdict(
                cells["mimpc"].get("solve_time_ms_p99"), ".1f", lambda v: v <= 100.0, " ms"
            ),
        )
        per_thrust(  # the p99 above is capped by the time limit: how often it bound
            "mixed-integer MPC: share of solves that hit its time limit (kept HiGHS's best)",
            lambda cells: _shown(cells["mimpc"].get("time_limit_share"), ".0%"),
        )
    return "\n".join(markdown_table(header, body, str))


def _verdict(value: Any, spec: str, met: Any, unit: str = "") -> str:
    """A target cell: the value and whether it meets the target."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{format(value, spec)}{unit} ({'met' if met(value) else 'not met'})"


def finding(record: dict[str, Any]) -> str:
    """docs/thrusters.md's verdict on Stark et al.'s finding, per timing setting, from the
    figures of `finding_checks`."""
    results = record["results"]
    few = results["episodes"] < 20  # the full setting's sample (see the module)
    lines = [
        f"On {results['episodes']} episodes a cell (seed {results['seed']})"
        + (": too few to settle anything, so each verdict below is provisional:" if few else ":"),
        "",
    ]
    words = {True: "confirmed", False: "not confirmed", None: "not tested"}
    for timing, checks in results["finding"].items():
        low, high = checks["low_thrust_n"], checks["high_thrust_n"]
        lines.append(f"- **{TIMING_TITLES[timing]}**:")
        verdict = checks["mimpc_less_propellant_at_low_thrust"]
        if verdict is None:
            lines.append("  the stacks the finding compares were not all run.")
            continue
        lines.append(
            f"  - less propellant for the mixed-integer MPC at {low:g} N: "
            f"**{words[verdict]}** (its valve time is "
            f"{checks['low_mimpc_vs_mpc_sd']:.2f} x the MPC + Sigma-Delta's and "
            f"{checks['low_mimpc_vs_bimpc']:.2f} x the binary-informed MPC's);"
        )
        verdict = checks["mpc_sd_unstable_at_high_thrust"]
        lines.append(
            f"  - MPC + Sigma-Delta unstable at {high:g} N: **{words[verdict]}** (success "
            f"{checks['mpc-sd_success_low']:.0%} at {low:g} N, "
            f"{checks['mpc-sd_success_high']:.0%} at {high:g} N, the mixed-integer MPC's "
            f"{checks['mimpc_success_high']:.0%}; mean tracking error "
            f"{checks['mpc-sd_tracking_m_low']:.4f} m and "
            f"{checks['mpc-sd_tracking_m_high']:.4f} m);"
        )
        verdict = checks["informed_narrows_the_gap"]
        gap, success_gap = checks["propellant_gap_low"], checks["success_gap_high"]
        lines.append(
            f"  - the binary-informed MPC narrows the gap: **{words[verdict]}** (valve time "
            f"off the mixed-integer MPC's by {gap['bimpc']:.0%} against the MPC + "
            f"Sigma-Delta's {gap['mpc-sd']:.0%} at {low:g} N; success off by "
            f"{success_gap['bimpc']:.0%} against {success_gap['mpc-sd']:.0%} at {high:g} N)."
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2, help="per cell (default 2: a smoke run)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1, help="forked processes per cell")
    parser.add_argument("--thrusts", type=float, nargs="+", default=list(THRUSTS_N))
    parser.add_argument("--stacks", nargs="+", choices=tuple(STACKS), default=list(STACKS))
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "thrusters")
    add_doc_option(parser)
    args = parser.parse_args()
    loop_before = reference_loop_s()
    started = time.perf_counter()
    cells = run(
        args.episodes, args.seed, args.workers, args.out, tuple(args.thrusts), tuple(args.stacks)
    )
    wall_s = time.perf_counter() - started
    loop_after = reference_loop_s()
    loop_s = min(loop_before, loop_after)
    results = {
        "wall_s": wall_s,
        "episodes": args.episodes,
        "seed": args.seed,
        "workers": args.workers,
        "thrusts_n": list(args.thrusts),
        "stacks": {name: STACKS[name][1] for name in args.stacks},
        "reference_loop_s": loop_s,
        "reference_loop_s_before_after": [loop_before, loop_after],
        "cells": cells,
    }
    publish("thrusters", derived(results, loop_s), args.doc)


if __name__ == "__main__":
    main()
