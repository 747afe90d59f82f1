"""Speed of the reference stack: planning, TVLQR gains, and one 100 Hz controller tick.

Prints one JSON object (with ``--doc`` also ``docs/results/stack_speed.json``, rendered into
docs/results.md, "Speed", and docs/planner.md, "What it costs"):

- ``plan_s_median``, ``plan_s_p99``, ``plan_s_max``: wall time of the planner's `plan`
  (both stages and the forward check) over ``--problems`` (20) seeded random Monte Carlo
  problems (starts
  drawn as the goal task draws them, in the platform's start box: on REACSA x~U[-2,2],
  y~U[-4,4], theta~U[-pi,pi]; goal the origin), the NLP built beforehand (``build_s``,
  once per platform and settings);
- ``replan_s_median``, ``replan_s_p99``, ``replan_iterations_median``: the planner's
  `replan` from each plan at `REPLAN_FRACTIONS` of its duration, from its state there
  off by a seeded tracking error (`REPLAN_ERROR`, standard deviations; rates kept inside
  the planner's bounds): stage two from the plan shifted, and the forward check;
- ``tvlqr_s_median``: computing the TVLQR gains for each of those plans;
- ``tick_us_median``: one controller tick of the reference policy (estimator step,
  TVLQR control, and the modulator on slot starts), timed over the first ``--ticks``
  (3000) steps of an episode (or all of it, if shorter) with the env's observations
  recorded beforehand, median of per-block means;
- ``breakdown``: where each plan's time went, from the planner's own record
  (``solver_stats["timings_s"]``, `baselines.planning.planner.PLAN_TIMINGS`, and ``total``):
  per part the median and 99th percentile over the problems (``median_s``, ``p99_s``;
  linear interpolation, so over 20 problems the p99 lies near the largest), the median
  of its share of each plan's total (``share_median``) and both timings over the reference
  loop;
- ``stages``: per IPOPT stage (``min_time``, ``min_effort``), iterations (median, p99, max;
  stage one's attempts), IPOPT's wall time and what of it went to CasADi's function
  evaluations (``functions_s_median``, by function, and ``functions_share_median``) and to
  IPOPT itself (linear algebra, its own steps: ``ipopt_own_s_median``);
- ``warm_starts``: the same problems planned also by a planner given the goal task's
  warm-start table (`baselines.planning.warm_start`, the default grid, from ``--tables``,
  built there first if it is not there), each problem by both planners in turn (the
  order rotating): the table (``build_s``, its file's ``size_bytes``, ``entries``,
  ``unsolved``, whether it was ``found`` already built), the warm plans' wall time
  (median, p99, max, each over the cold plans' of the run), each stage's iterations warm
  and cold (median, max; warm: a failed warm solve's iterations added to the cold
  attempt's; ``stage_two_iterations_median`` the warm plans' converged solve's), how
  many entries a warm start blended (median), the warm solves that converged (stage
  one's ``warm_converged``, stage two's ``stage_two_warm_converged``), and the largest
  relative change of t_f* and of the plan's cost against the cold plan;
- ``independent``: the same problems solved also by an independent implementation of the
  same two-stage problem (`benchmarks.independent_planner`: CasADi's ``nlpsol``, IPOPT at
  its default options, no verification), in the same turns as the two planners: its wall
  time (median, p99, max; ``build_s`` once), both stages' iterations (median, max), the
  problems where both stages converged, the largest relative difference of its t_f* and
  cost from the (cold) planner's, and ``median_ratio`` (``warm_median_ratio``): the cold
  (warm) plans' median over its median;
- ``build_timings_s``: the NLP's construction split into its SX expressions and the two
  ``nlpsol`` (their derivatives) with the helper functions (`TrajectoryPlanner`'s
  ``build_timings_s``);
- ``reference_loop_s``: `benchmarks.publish.reference_loop_s`, measured in the same run;
  ``over_reference_loop``: each timing in seconds above divided by it, and
  ``tick_over_loop_iteration``: the tick over one iteration of that loop (the machine's
  speed divided out).

Run::

    python -m benchmarks.stack_speed --doc [--platform FILE]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import ff_gym  # noqa: F401  (registers the envs)
from baselines.control.tvlqr import TVLQRFollower
from baselines.planning.planner import (
    IPOPT_FUNCTIONS,
    PLAN_TIMINGS,
    PlannerSettings,
    TrajectoryPlanner,
    cached_planner,
)
from baselines.planning.warm_start import STORAGE, Grid, cached_table, table_key, table_path
from baselines.policies import load_policy
from benchmarks.independent_planner import IndependentPlanner, IndependentSettings
from benchmarks.publish import LOOP_ITERATIONS as LOOP
from benchmarks.publish import add_doc_option, publish, reference_loop_s
from benchmarks.regenerate import source
from ff_gym.params import load_platform
from ff_gym.tasks import GoalPoseTask

BLOCK = 100
TIMINGS = (
    "build_s",
    "plan_s_median",
    "plan_s_p99",
    "plan_s_max",
    "replan_s_median",
    "replan_s_p99",
    "tvlqr_s_median",
)  # over the loop
REPLAN_FRACTIONS = (0.25, 0.5)  # where in each plan a replan starts, fractions of its duration
# The replan's start off the plan: 1 cm, 0.01 rad, 2 mm/s, 2 mrad/s (standard deviations;
# about the paper's stack's tracking error), the wheel on the plan.
REPLAN_ERROR = np.array([0.01, 0.01, 0.01, 0.002, 0.002, 0.002, 0.0])
PARTS = (*PLAN_TIMINGS, "total")  # a plan's `solver_stats["timings_s"]`
PART_NAMES = {
    "problem": "checking start and goal, bounds, the start's widening",
    "guesses": "initial guesses (stage one's, stage two's scaled start)",
    "stage_one_ipopt": "stage one, IPOPT (minimum time, every attempt)",
    "stage_two_ipopt": "stage two, IPOPT (minimum effort)",
    "collocation_checks": "defect and bound checks of both answers",
    "trajectory": "building the trajectory (clipping, knot derivatives, cost)",
    "verification": "the forward-integration check",
    "other": "the rest (Python between the parts)",
    "total": "the whole plan",
}


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q))


def monte_carlo_problems(params: Any, count: int) -> tuple[list[np.ndarray], np.ndarray]:
    """The planning benchmarks' problems: `count` starts (7,) drawn as the goal task draws
    them (seed 2024), and the goal, the origin at rest with the wheel at its start speed."""
    wheel = params.wheel.start_speed_rad_s
    rng = np.random.default_rng(2024)
    task = GoalPoseTask.for_floor(params.floor)
    starts = [np.array(task.sample_start(rng, wheel)) for _ in range(count)]
    return starts, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, wheel])


def breakdown_of(plans: list[Any], loop_s: float) -> dict[str, Any]:
    """Per part of `PARTS`: median, p99, median share of the plan, and over the loop."""
    parts = {}
    for part in PARTS:
        values = [plan.solver_stats["timings_s"][part] for plan in plans]
        shares = [
            plan.solver_stats["timings_s"][part] / plan.solver_stats["timings_s"]["total"]
            for plan in plans
        ]
        parts[part] = {
            "median_s": statistics.median(values),
            "p99_s": percentile(values, 99),
            "share_median": statistics.median(shares),
            "median_over_reference_loop": statistics.median(values) / loop_s,
            "p99_over_reference_loop": percentile(values, 99) / loop_s,
        }
    return parts


def stages_of(plans: list[Any]) -> dict[str, Any]:
    """Per IPOPT stage: iterations, IPOPT's wall time and its split (the last attempt's)."""
    stages = {}
    for name in ("min_time", "min_effort"):
        runs = [plan.solver_stats[name] for plan in plans]
        iterations = [run["iterations"] for run in runs]
        functions = [sum(run["functions_s"].values()) for run in runs]
        stages[name] = {
            "iterations_median": statistics.median(iterations),
            "iterations_p99": percentile(iterations, 99),
            "iterations_max": max(iterations),
            "ipopt_s_median": statistics.median(run["ipopt_s"] for run in runs),
            "functions_s_median": {
                function: statistics.median(run["functions_s"][function] for run in runs)
                for function in IPOPT_FUNCTIONS
            },
            "functions_share_median": statistics.median(
                total / run["ipopt_s"] for total, run in zip(functions, runs)
            ),
            "ipopt_own_s_median": statistics.median(
                run["ipopt_s"] - total for total, run in zip(functions, runs)
            ),
            "per_iteration_s_median": statistics.median(
                run["ipopt_s"] / max(run["iterations"], 1) for run in runs
            ),
        }
        if name == "min_time":
            stages[name]["attempts_max"] = max(run["attempts"] for run in runs)
    return stages


def stage_iterations(plan: Any, stage: str = "min_time") -> int:
    """A stage's iterations in all: the converged attempt's, plus a failed warm solve's."""
    stats = plan.solver_stats[stage]
    tried = stats["warm_start"]
    return stats["iterations"] + (tried["iterations"] if tried and not tried["converged"] else 0)


def timed_plan(planner: TrajectoryPlanner, start: np.ndarray, goal: np.ndarray) -> tuple:
    """(wall s, plan) of one plan."""
    started = time.perf_counter()
    plan = planner.plan(start, goal)
    return time.perf_counter() - started, plan


def warm_starts_of(
    cold: list[tuple[float, Any]],
    warm: list[tuple[float, Any]],
    table: Any,
    path: Path,
    found: bool,
) -> dict[str, Any]:
    """The warm plans (wall s, plan) against the cold ones of the same problems."""
    cold_s, warm_s = [wall for wall, _ in cold], [wall for wall, _ in warm]
    tried = [plan.solver_stats["min_time"]["warm_start"] for _, plan in warm]
    return {
        "table": {
            "found": found,
            "build_s": table.build_s,
            "size_bytes": path.stat().st_size,
            "grid_counts": list(table.grid.counts),
            "grid_step": list(table.grid.step),
            "entries": table.grid.size - table.unsolved,
            "unsolved": table.unsolved,
            "dtype": table.x.dtype.name,
        },
        "plan_s_median": statistics.median(warm_s),
        "plan_s_p99": percentile(warm_s, 99),
        "plan_s_max": max(warm_s),
        "median_over_cold": statistics.median(warm_s) / statistics.median(cold_s),
        "p99_over_cold": percentile(warm_s, 99) / percentile(cold_s, 99),
        **{
            f"stage_{number}_iterations": {
                name: {
                    "median": statistics.median(stage_iterations(plan, stage) for _, plan in runs),
                    "max": max(stage_iterations(plan, stage) for _, plan in runs),
                }
                for name, runs in (("cold", cold), ("warm", warm))
            }
            for number, stage in (("one", "min_time"), ("two", "min_effort"))
        },
        "stage_two_iterations_median": statistics.median(
            plan.solver_stats["min_effort"]["iterations"] for _, plan in warm
        ),
        "entries_used": sum(entry is not None for entry in tried),
        "entries_blended_median": statistics.median(
            [entry["entries"] for entry in tried if entry] or [0]
        ),
        "warm_converged": sum(bool(entry and entry["converged"]) for entry in tried),
        "stage_two_warm_converged": sum(
            bool(plan.solver_stats["min_effort"]["warm_start"]["converged"])
            for _, plan in warm
            if plan.solver_stats["min_effort"]["warm_start"]
        ),
        "min_time_change_max": max(
            abs(w.min_time_s / c.min_time_s - 1) for (_, w), (_, c) in zip(warm, cold)
        ),
        "cost_change_max": max(abs(w.cost / c.cost - 1) for (_, w), (_, c) in zip(warm, cold)),
    }


def independent_of(
    cold: list[tuple[float, Any]],
    warm: list[tuple[float, Any]],
    independent: list[Any],
    build_s: float,
) -> dict[str, Any]:
    """The independent solver's plans against the planner's (wall s, plan) of the same
    problems."""
    walls = [plan.wall_s for plan in independent]
    cold_s, warm_s = [wall for wall, _ in cold], [wall for wall, _ in warm]
    return {
        "build_s": build_s,
        "plan_s_median": statistics.median(walls),
        "plan_s_p99": percentile(walls, 99),
        "plan_s_max": max(walls),
        "iterations": {
            stage: {
                "median": statistics.median(plan.iterations[index] for plan in independent),
                "max": max(plan.iterations[index] for plan in independent),
            }
            for index, stage in enumerate(("min_time", "min_effort"))
        },
        "converged": sum(plan.converged for plan in independent),
        "min_time_change_max": max(
            abs(other.min_time_s / plan.min_time_s - 1)
            for other, (_, plan) in zip(independent, cold)
        ),
        "cost_change_max": max(
            abs(other.cost / plan.cost - 1) for other, (_, plan) in zip(independent, cold)
        ),
        "median_ratio": statistics.median(cold_s) / statistics.median(walls),
        "warm_median_ratio": statistics.median(warm_s) / statistics.median(walls),
    }


def independent_settings(settings: PlannerSettings, rated_rad_s: float) -> IndependentSettings:
    """The independent solver's problem with the planner's numbers (`settings` resolved;
    `rated_rad_s` the wheel's rated speed)."""
    band = (settings.wheel_speed_min_rad_s, settings.wheel_speed_max_rad_s)
    return IndependentSettings(
        wheel_band=(band[0] / rated_rad_s, band[1] / rated_rad_s),
        knots=settings.knots,
        alpha=settings.alpha,
        thrust_weight=settings.thrust_weight,
        wheel_torque_weight=settings.wheel_torque_weight,
        max_speed=settings.max_speed_m_s,
        max_yaw_rate=settings.max_yaw_rate_rad_s,
        floor_margin=settings.floor_margin_m,
        time_bounds=tuple(settings.min_time_bounds_s),
        min_time_regularization=settings.min_time_regularization,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--platform", default=None, help="platform TOML (default: REACSA's)")
    parser.add_argument("--problems", type=int, default=20, help="Monte Carlo problems")
    parser.add_argument("--ticks", type=int, default=3000, help="policy ticks timed")
    parser.add_argument(
        "--tables",
        type=Path,
        default=None,
        help="the warm-start tables' folder (default: baselines.planning.warm_start's cache)",
    )
    add_doc_option(parser)
    args = parser.parse_args()
    params = load_platform(args.platform)
    loop_s = reference_loop_s()
    started = time.perf_counter()
    planner = cached_planner(params, PlannerSettings())
    build_s = time.perf_counter() - started
    starts, goal = monte_carlo_problems(params, args.problems)
    grid = Grid.for_floor(params.floor)
    path = table_path(table_key(planner, goal, grid, STORAGE), args.tables)
    found = path.exists()
    print(f"warm-start table {path} ({'found' if found else 'building'})", file=sys.stderr)
    table = cached_table(planner, goal, grid, args.tables)
    warm_planner = TrajectoryPlanner(params, PlannerSettings(), warm_starts=table)
    started = time.perf_counter()
    independent = IndependentPlanner(
        params, independent_settings(planner.settings, params.wheel.rated_speed_rad_s)
    )
    independent_build_s = time.perf_counter() - started
    independent_plans = []
    errors = np.random.default_rng(2025)  # the replans' tracking errors
    rate_limits = np.array(
        [planner.settings.max_speed_m_s] * 2 + [planner.settings.max_yaw_rate_rad_s]
    )
    plan_times, gain_times, plans, replans, warm_plans = [], [], [], [], []
    print(f"{args.problems} plans, then {args.ticks} policy ticks", file=sys.stderr, flush=True)
    for index, start in enumerate(starts):
        # the three solvers in turns, each first, second and third in a third of the problems
        for turn in range(3):
            which = (index + turn) % 3
            if which == 0:
                wall_s, plan = timed_plan(planner, start, goal)
                plan_times.append(wall_s)
            elif which == 1:
                warm_plans.append(timed_plan(warm_planner, start, goal))
            else:
                independent_plans.append(independent.plan(start, goal))
        started = time.perf_counter()
        TVLQRFollower(plan, params)
        gain_times.append(time.perf_counter() - started)
        plans.append(plan)
        for fraction in REPLAN_FRACTIONS:
            elapsed_s = fraction * plan.duration_s
            state = plan.state_at(elapsed_s) + errors.normal(size=7) * REPLAN_ERROR
            state[3:6] = np.clip(state[3:6], -0.99 * rate_limits, 0.99 * rate_limits)
            started = time.perf_counter()
            replanned = planner.replan(plan, elapsed_s, state)
            replans.append((time.perf_counter() - started, replanned))

    env = gym.make("FloatingPlatform-v0", platform=params)
    policy = load_policy("reference", env)
    observation, info = env.reset(seed=3)
    observations = [observation]
    policy.reset(observation, info)
    for _ in range(args.ticks):
        observation, _, terminated, truncated, _ = env.step(policy(observation))
        observations.append(observation)
        if terminated or truncated:
            break
    policy.reset(observations[0], trajectory=policy.trajectory)
    block_means = []
    for block in range(len(observations) // BLOCK):
        chunk = observations[block * BLOCK : (block + 1) * BLOCK]
        started = time.perf_counter()
        for observation in chunk:
            policy(observation)
        block_means.append((time.perf_counter() - started) / BLOCK * 1e6)
    env.close()
    results = {
        "problems": args.problems,
        "ticks": len(block_means) * BLOCK,
        "knots": planner.settings.knots,
        "build_s": build_s,
        "plan_s_median": statistics.median(plan_times),
        "plan_s_p99": percentile(plan_times, 99),
        "plan_s_max": max(plan_times),
        "replans": len(replans),
        "replan_s_median": statistics.median(wall for wall, _ in replans),
        "replan_s_p99": percentile([wall for wall, _ in replans], 99),
        "replan_iterations_median": statistics.median(
            plan.solver_stats["min_effort"]["iterations"] for _, plan in replans
        ),
        "plan_duration_s_median": statistics.median(p.duration_s for p in plans),
        "tvlqr_s_median": statistics.median(gain_times),
        "tick_us_median": statistics.median(block_means),
        "reference_loop_s": loop_s,
        "breakdown": breakdown_of(plans, loop_s),
        "stages": stages_of(plans),
        "warm_starts": warm_starts_of(list(zip(plan_times, plans)), warm_plans, table, path, found),
        "independent": independent_of(
            list(zip(plan_times, plans)), warm_plans, independent_plans, independent_build_s
        ),
        "build_timings_s": planner.build_timings_s,
    }
    results["over_reference_loop"] = {key: results[key] / loop_s for key in TIMINGS}
    results["warm_starts"]["over_reference_loop"] = {
        key: results["warm_starts"][key] / loop_s
        for key in ("plan_s_median", "plan_s_p99", "plan_s_max")
    }
    results["independent"]["over_reference_loop"] = {
        key: results["independent"][key] / loop_s
        for key in ("build_s", "plan_s_median", "plan_s_p99", "plan_s_max")
    }
    # a tick against one iteration of the loop
    results["tick_over_loop_iteration"] = results["tick_us_median"] * 1e-6 / (loop_s / LOOP)
    publish("stack_speed", results, args.doc)


def breakdown(record: dict[str, Any]) -> str:
    """docs/planner.md's "What it costs": where a plan's time goes, and IPOPT's split."""
    results = record["results"]
    if "breakdown" not in results:
        return "(no breakdown yet: run `python -m benchmarks.stack_speed --doc`)"
    parts, stages, loop_s = results["breakdown"], results["stages"], results["reference_loop_s"]
    lines = [
        f"Where each plan's time goes, by the planner's own record "
        f'(`solver_stats["timings_s"]`), over the {results["problems"]} problems of '
        f"{source(record)}; the reference loop took {loop_s:.3f} s in that run. The 99th "
        f"percentile over {results['problems']} problems lies near the largest; the shares are "
        "each part's median share of a plan, so they need not add up to 100%.",
        "",
        "| part of a plan | median | 99th percentile | median share of the plan | "
        "median, p99 / reference loop |",
        "|---|---|---|---|---|",
    ]
    for part in PARTS:
        row = parts[part]
        lines.append(
            f"| {PART_NAMES[part]} | {row['median_s'] * 1e3:.1f} ms | {row['p99_s'] * 1e3:.1f} ms "
            f"| {row['share_median']:.1%} | {row['median_over_reference_loop']:.3f}, "
            f"{row['p99_over_reference_loop']:.3f} |"
        )
    lines += [
        "",
        "Inside IPOPT (median over the problems; stage one's figures are its converged attempt's, "
        f"and it needed at most {stages['min_time']['attempts_max']} attempt(s)): the share of "
        "IPOPT's wall time spent in CasADi's function evaluations (objective, constraints, "
        "gradient, Jacobian, Hessian of the Lagrangian), the rest being IPOPT's own steps and "
        "its linear solver (MUMPS).",
        "",
        "| stage | iterations, median (p99) | IPOPT | per iteration | function evaluations "
        "| of which Jacobian, Hessian | IPOPT's own |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, label in (("min_time", "one (minimum time)"), ("min_effort", "two (minimum effort)")):
        stage = stages[name]
        functions = stage["functions_s_median"]
        lines.append(
            f"| {label} | {stage['iterations_median']:.0f} ({stage['iterations_p99']:.0f}) | "
            f"{stage['ipopt_s_median'] * 1e3:.1f} ms | "
            f"{stage['per_iteration_s_median'] * 1e3:.2f} ms "
            f"| {stage['functions_share_median']:.0%} | {functions['nlp_jac_g'] * 1e3:.1f} ms, "
            f"{functions['nlp_hess_l'] * 1e3:.1f} ms | {stage['ipopt_own_s_median'] * 1e3:.1f} ms |"
        )
    build = results["build_timings_s"]
    lines += [
        "",
        f"Building the NLP once ({results['build_s']:.2f} s, {results['build_s'] / loop_s:.1f} "
        f"reference loops): {build['expressions']:.2f} s for the SX expressions, "
        f"{build['solvers']:.2f} s for the two `nlpsol` (their derivatives) and the helper "
        "functions.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
