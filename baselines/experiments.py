"""The paper's experiments (sec. IV-A) with the reference stack: metrics and figures.

Each ``run_*`` function runs its scenario, writes its PNG figures and ``summary.json`` to
``out``, and returns the summary (a JSON-ready dict). The CLI (`baselines.cli`) is a thin
layer over these.

Scenarios are seeded: the Monte Carlo's episode i resets the env with the i-th seed of
``montecarlo_seeds(episodes, seed)``, so any policy (`baselines.policies.load_policy`:
the reference stack or an agent) is run on the same starts. ``platform`` is a platform
file (default: the env's, REACSA); ``floor`` is "random" (the seeded uneven map), "flat"
or a measured map's spec ``{"path": ..., "spacing_m": ...[, "allow_steep": True]}`` (see
`ff_gym.simulated_plant.resolve_floor`), the env's ``floor`` option.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines import figures
from baselines.episode import EpisodeLog, pooled_stats, run_episode
from baselines.planner import PlanningError, plan_trajectory
from baselines.policies import ScriptedPolicy, load_policy
from baselines.reference_policy import PAPER_STACK, StackConfig
from ff_gym.geometry import world_to_body
from ff_gym.wrappers import DomainRandomization

FLOORS = ("random", "flat")
Floor = str | dict[str, Any]  # one of FLOORS, or a measured map's spec (JSON-ready)
StepProgress = Callable[[int], Any] | None  # progress(total_steps) -> a bar with update(n)
Platform = str | Path | None  # a platform TOML file; None: the env's default (REACSA)


def make_env(
    task_id: str = "FloatingPlatform-v0",
    floor: Floor = "random",
    platform: Platform = None,
    **kwargs: Any,
) -> gym.Env:
    """The registered env on the uneven (seeded random), a flat or a measured floor; noise
    on."""
    if not isinstance(floor, dict) and floor not in FLOORS:
        raise ValueError(f"floor must be one of {FLOORS} or a floor map spec, got {floor!r}")
    if platform is not None:
        kwargs["platform"] = str(platform)
    return gym.make(task_id, floor=floor, **kwargs)


def montecarlo_seeds(episodes: int, seed: int) -> list[int]:
    """The reset seed of each Monte Carlo episode (shared by every policy's evaluation)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(episodes)]


def write_summary(out: Path, summary: dict[str, Any]) -> Path:
    """Write ``summary.json`` atomically (a crash leaves the old file or none, never half).

    Strict JSON: a NaN or infinite metric (an episode without that metric) is written as
    null.
    """
    out.mkdir(parents=True, exist_ok=True)
    path = out / "summary.json"
    partial = path.with_suffix(".json.partial")
    partial.write_text(json.dumps(strict_json(summary), indent=2, allow_nan=False) + "\n")
    os.replace(partial, path)
    return path


def strict_json(value: Any) -> Any:
    """`value` with numpy scalars and arrays as Python values and NaN/inf as None."""
    if isinstance(value, dict):
        return {key: strict_json(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [strict_json(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _finite(values: Iterable[float]) -> list[float]:
    return [v for v in values if math.isfinite(v)]


def _stat(values: Iterable[float], reduce: Callable[[list[float]], float]) -> float:
    finite = _finite(values)
    return float(reduce(finite)) if finite else math.nan


def slope_valve_time_s(log: EpisodeLog, env: gym.Env) -> float:
    """Valve open time (s) that the floor's slope alone demands along the followed path.

    The slope force -m g grad h at each true position, in the body frame, needs
    (|F_x| + |F_y|) / f_nom valve-seconds per second to cancel; integrated over the run.
    """
    base = env.unwrapped
    params = base.params
    weight = params.body.mass_kg * params.floor.gravity_m_s2
    total = 0.0
    dt = float(log.times_s[1] - log.times_s[0])
    for x, y, theta in log.states[:, :3]:
        gx, gy = base.heightmap.gradient(x, y)
        body_x, body_y = world_to_body(gx, gy, theta)
        total += (abs(body_x) + abs(body_y)) * weight * dt
    return total / params.thrusters.nominal_thrust_n


# --------------------------------------------------------------------------- Monte Carlo


def _values(records: list[dict[str, Any]], *keys: str) -> list[Any]:
    """The nested entry ``record[key0][key1]...`` of each record that has it."""
    found = []
    for record in records:
        value: Any = record
        try:
            for key in keys:
                value = value[key]
        except (KeyError, TypeError):
            continue
        found.append(value)
    return found


def outcome_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Metrics every policy has (reference or agent), over per-episode records."""
    return {
        "episodes": len(records),
        "success_rate": float(np.mean([r["success"] for r in records])),
        "time_to_success_s": {
            "median": _stat(_values(records, "time_to_success_s"), np.median),
            "max": _stat(_values(records, "time_to_success_s"), max),
        },
        "final_position_error_m_mean": _stat(
            _values(records, "errors", "final_position_error_m"), np.mean
        ),
        "final_yaw_error_rad_mean": _stat(
            _values(records, "errors", "final_yaw_error_rad"), np.mean
        ),
        "valve_open_time_s_median": _stat(
            _values(records, "propellant", "valve_open_time_total_s"), np.median
        ),
        "wheel_saturated_s_max": _stat(_values(records, "wheel_saturated_s"), max),
    }


_worker: dict[str, Any] = {}


def _init_worker(
    policy: str,
    floor: Floor,
    level: int,
    stack: StackConfig,
    thrust_spread: bool,
    options: dict[str, Any],
    platform: Platform,
) -> None:
    env = DomainRandomization(
        make_env(floor=floor, platform=platform, thrust_spread=thrust_spread), level
    )
    if level and floor != "random":  # randomization would draw a random floor instead
        options = {**options, "floor": env.unwrapped.heightmap}
    _worker.update(env=env, policy=load_policy(policy, env, stack), options=options)


def _montecarlo_episode(seed: int) -> tuple[dict[str, Any], EpisodeLog | None]:
    """One Monte Carlo episode; a start that cannot be planned is a recorded failure."""
    env, policy, options = _worker["env"], _worker["policy"], _worker["options"]
    try:
        log = run_episode(env, policy, seed=seed, options=options)
    except PlanningError as error:
        observation, _ = env.reset(seed=seed, options=options)
        return {
            "seed": seed,
            "start": [float(v) for v in observation[:3]],
            "success": False,
            "time_to_success_s": math.nan,
            "planning_error": f"{type(error).__name__}: {error}",
        }, None
    record = {"seed": seed, **log.summary()}
    record["slope_valve_time_s"] = slope_valve_time_s(log, env)
    return record, log.thinned(10)


def _setup(
    description: dict[str, Any], thrust_spread: bool, logs: list[EpisodeLog]
) -> dict[str, Any]:
    """The summary keys that say how the policy ran: its description, the thrust spread,
    and its stats pooled over `logs` (e.g. the MPC's solve statistics)."""
    return {**description, "thrust_spread": thrust_spread, **pooled_stats(logs)}


def _montecarlo_scenario(params: Any) -> str:
    half_x, half_y = (f"{h:g}" for h in params.floor.start_half_extent_m)
    return (
        f"paper Monte Carlo: start x~U[-{half_x},{half_x}], y~U[-{half_y},{half_y}], "
        "theta~U[-pi,pi] to the origin"
    )


def run_montecarlo(
    episodes: int,
    seed: int,
    out: Path,
    floor: Floor = "random",
    workers: int | None = None,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
    level: int = 0,
    stack: StackConfig = PAPER_STACK,
    thrust_spread: bool = False,
    valve_thrust_n: Sequence[float] | None = None,
    policy: str = "reference",
    platform: Platform = None,
) -> dict[str, Any]:
    """The paper's Monte Carlo: random starts to the origin, with the policy `policy`
    names (`baselines.policies.load_policy`; the reference stack is assembled as
    `stack`), at a domain-randomization `level` of `ff_gym.wrappers.DomainRandomization`
    (0: nominal; None: an agent's training level, else 0), optionally with the
    platform's per-valve thrust spread or with given per-valve thrusts
    (`valve_thrust_n`, N, the env's reset option, every episode), on `floor` (at a level
    >= 1 only "random" draws a new map per episode; "flat" or a map holds). Episodes run in
    `workers` forked processes, each with its own env and policy.

    Means and medians are over the episodes that have the metric (a failed episode has
    no time to success; one that could not be planned has no tracking error, a policy
    without a plan has none of the plan's metrics); the success rate counts every episode.
    """
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    env = make_env(floor=floor, platform=platform)
    description = load_policy(policy, env, stack).describe()  # a bad spec fails here, once
    if level is None:
        level = description.get("trained_level", 0)
    seeds = montecarlo_seeds(episodes, seed)
    workers = min(workers or os.cpu_count() or 1, episodes)
    options = {} if valve_thrust_n is None else {"valve_thrust_n": list(valve_thrust_n)}
    initargs = (policy, floor, level, stack, thrust_spread, options, platform)
    settings = {
        "floor": floor,
        "level": level,
        "seed": seed,
        "thrust_spread": thrust_spread,
        "options": options,
        "workers": workers,
        "started": started,
    }
    results: list[tuple[dict[str, Any], EpisodeLog | None]] = []
    try:
        if workers > 1:
            context = multiprocessing.get_context("fork")
            with context.Pool(workers, _init_worker, initargs) as pool:
                results.extend(progress(pool.imap(_montecarlo_episode, seeds)))
        else:
            _init_worker(*initargs)
            results.extend(_montecarlo_episode(s) for s in progress(seeds))
    except KeyboardInterrupt:  # keep what finished, marked as such, then stop as asked
        if results:
            summary = _montecarlo_summary(results, env, description, settings)
            write_summary(out, {"incomplete": True, "episodes_requested": episodes, **summary})
        env.close()
        raise
    summary = _montecarlo_summary(results, env, description, settings)
    write_summary(out, summary)
    figures.plot_montecarlo(
        [log for _, log in results if log is not None],
        out / "montecarlo.png",
        env.unwrapped.params.floor.size_m,
    )
    env.close()
    return summary


def _montecarlo_summary(
    results: list[tuple[dict[str, Any], EpisodeLog | None]],
    env: gym.Env,
    description: dict[str, Any],
    settings: dict[str, Any],
) -> dict[str, Any]:
    """`run_montecarlo`'s summary of the episodes in `results` under its `settings` (floor,
    level, seed, thrust_spread, options, workers and the start time)."""
    floor, level, seed = settings["floor"], settings["level"], settings["seed"]
    thrust_spread, options = settings["thrust_spread"], settings["options"]
    workers, started = settings["workers"], settings["started"]
    records = [record for record, _ in results]
    logs = [log for _, log in results if log is not None]
    followed = [r for r in records if "errors" in r]  # planned, then followed
    planned = sum(
        sum(v) for v in _values(followed, "propellant", "planned_valve_on_time_s") if v is not None
    )
    slope = sum(_values(followed, "slope_valve_time_s"))
    open_time = sum(_values(followed, "propellant", "valve_open_time_total_s"))
    after_plan = [r["time_to_success_s"] - r["plan_duration_s"] for r in followed]
    return {
        "scenario": _montecarlo_scenario(env.unwrapped.params),
        "floor": floor,
        "level": level,
        "seed": seed,
        **_setup(description, thrust_spread, logs),
        **options,
        **outcome_summary(records),
        "planning_failures": len(records) - len(followed),
        "time_after_plan_end_s_max": _stat(after_plan, max),
        "tracking_error_m_mean": _stat(_values(followed, "errors", "tracking_error_m"), np.mean),
        "tracking_error_rad_mean": _stat(
            _values(followed, "errors", "tracking_error_rad"), np.mean
        ),
        "propellant_ratio_median": _stat(
            _values(followed, "propellant", "propellant_ratio"), np.median
        ),
        "propellant": {
            "planned_valve_time_s": planned,
            "followed_valve_time_s": open_time,
            "slope_demand_valve_time_s": slope,
            "ratio_without_slope_demand": (open_time - slope) / planned if planned else math.nan,
        },
        "plan_time_s_median": _stat(_values(followed, "plan_time_s"), np.median),
        "plan_time_s_max": _stat(_values(followed, "plan_time_s"), max),
        "workers": workers,
        "wall_s": time.perf_counter() - started,
        "episodes_detail": records,
    }


# ------------------------------------------------------------------------------ demo


def run_demo(
    seed: int,
    out: Path,
    floor: Floor = "random",
    progress: StepProgress = None,
    stack: StackConfig = PAPER_STACK,
    thrust_spread: bool = False,
    platform: Platform = None,
) -> dict[str, Any]:
    """One random start, planned and followed; the paper's figures of it."""
    out.mkdir(parents=True, exist_ok=True)
    env = make_env("FloatingPlatform-v0", floor, platform, thrust_spread=thrust_spread)
    policy = load_policy("reference", env, stack)
    log = run_episode(env, policy, seed=seed, progress=progress)
    summary = {
        "scenario": "one Monte Carlo start to the origin, reference stack",
        "floor": floor,
        "seed": seed,
        **_setup(policy.describe(), thrust_spread, [log]),
        **log.summary(),
        "slope_valve_time_s": slope_valve_time_s(log, env),
    }
    write_summary(out, summary)
    _episode_figures(log, env, out, "demo")
    env.close()
    return summary


def _episode_figures(log: EpisodeLog, env: gym.Env, out: Path, name: str) -> None:
    """The paper's figures of one episode, and its time series as CSV to re-plot from."""
    params = env.unwrapped.params
    log.write_csv(out / f"{name}_timeseries.csv")
    figures.plot_ground_track([log], out / f"{name}_ground_track.png", params.floor.size_m)
    figures.plot_coordinates(log, out / f"{name}_coordinates.png")
    figures.plot_velocities(log, out / f"{name}_velocities.png")
    figures.plot_actuation(
        log,
        out / f"{name}_actuation.png",
        params.wheel.torque_limit_nm,
        params.wheel.rated_speed_rad_s,
    )


# ------------------------------------------------------------------------ stabilize


def run_stabilize(
    out: Path,
    seed: int = 0,
    hold_window_s: float = 60.0,
    progress: StepProgress = None,
    stack: StackConfig = PAPER_STACK,
    thrust_spread: bool = False,
    platform: Platform = None,
    floor: Floor = "random",
) -> dict[str, Any]:
    """The paper's impulse at the origin, controlled and uncontrolled (valves closed), on
    `floor` (the paper's: the uneven random map)."""
    out.mkdir(parents=True, exist_ok=True)
    env = make_env("FloatingPlatformStabilize-v0", floor, platform, thrust_spread=thrust_spread)
    policy = load_policy("reference", env, stack)
    controlled = run_episode(env, policy, seed=seed, progress=progress)
    uncontrolled = run_episode(env, ScriptedPolicy(env), seed=seed, progress=progress)
    summary: dict[str, Any] = {
        "scenario": "paper impulse (5000 N, 5000 N, 1000 N m for 1 ms) at the origin",
        "floor": floor,
        "seed": seed,
        **_setup(policy.describe(), thrust_spread, [controlled]),
        "simulated_s": float(controlled.times_s[-1]),
        "hold_window_s": hold_window_s,
    }
    for name, log in (("controlled", controlled), ("uncontrolled", uncontrolled)):
        distance, yaw = log.hold_errors(hold_window_s)
        summary[name] = {
            "hold_radius_m": distance,
            "hold_yaw_error_deg": math.degrees(yaw),
            "max_distance_m": float(np.max(np.hypot(*log.states[:, :2].T))),
            "valve_open_time_total_s": float(np.sum(log.valve_open_time_s)),
            "valve_impulse_total_n_s": float(np.sum(log.valve_impulse_n_s)),
            "wheel_saturated_s": log.wheel_saturated_s(),
            "off_floor": log.off_floor,
        }
    write_summary(out, summary)
    params = env.unwrapped.params
    figures.plot_stabilize(controlled, uncontrolled, out / "stabilize.png", params.floor.size_m)
    uncontrolled.write_csv(out / "stabilize_uncontrolled_timeseries.csv")
    _episode_figures(controlled, env, out, "stabilize_controlled")
    env.close()
    return summary


# ----------------------------------------------------------------------------- line


def run_line(
    out: Path,
    seed: int = 0,
    floor: Floor = "random",
    length_m: float = 2.2,
    turn_rad: float = math.pi,
    progress: StepProgress = None,
    stack: StackConfig = PAPER_STACK,
    thrust_spread: bool = False,
    platform: Platform = None,
) -> dict[str, Any]:
    """The paper's straight line with a turn: optimal vs followed valve on-time (table III).

    "Followed" counts the whole run: the plan and the tracking task's 15 s settle after it.
    """
    out.mkdir(parents=True, exist_ok=True)
    env = make_env("FloatingPlatformTracking-v0", floor, platform, thrust_spread=thrust_spread)
    params = env.unwrapped.params
    wheel = params.wheel.start_speed_rad_s
    start = np.array([-length_m / 2, 0.0, 0.0, 0.0, 0.0, 0.0, wheel])
    goal = np.array([length_m / 2, 0.0, turn_rad, 0.0, 0.0, 0.0, wheel])
    plan = plan_trajectory(start, goal, params)
    options = {
        "start_state": start,
        "reference": {"times_s": plan.times, "states": plan.states},
    }
    policy = load_policy("reference", env, stack, trajectory=plan)  # the task follows it
    log = run_episode(env, policy, seed=seed, options=options, progress=progress)
    position_error, yaw_error = log.tracking_errors()
    optimal = plan.valve_on_time_s(params.thrusters.nominal_thrust_n)
    summary = {
        "scenario": f"straight line {length_m} m with a {math.degrees(turn_rad):.0f} deg turn",
        "floor": floor,
        "seed": seed,
        **_setup(policy.describe(), thrust_spread, [log]),
        "plan_duration_s": plan.duration_s,
        "tracking_error_m_mean": position_error,
        "tracking_error_rad_mean": yaw_error,
        "valve_on_time_s": {
            "optimal": [float(v) for v in optimal],
            "followed": [float(v) for v in log.valve_open_time_s],
            "optimal_total": float(np.sum(optimal)),
            "followed_total": float(np.sum(log.valve_open_time_s)),
        },
        "valve_impulse_total_n_s": float(np.sum(log.valve_impulse_n_s)),
        "slope_valve_time_s": slope_valve_time_s(log, env),
        "wheel_saturated_s": log.wheel_saturated_s(),
        "final_distance_m": float(np.hypot(*(log.states[-1, :2] - goal[:2]))),
        "simulated_s": float(log.times_s[-1]),
    }
    write_summary(out, summary)
    _episode_figures(log, env, out, "line")
    env.close()
    return summary


def on_time_table(summary: dict[str, Any]) -> str:
    """The paper's table III as text: optimal vs followed on-time per thruster."""
    times = summary["valve_on_time_s"]
    count = len(times["optimal"])
    header = "Thruster | " + " | ".join(str(i) for i in range(count)) + " | sum"
    rows = [header]
    for name in ("optimal", "followed"):
        values = [f"{v:.2f} s" for v in times[name]] + [f"{times[name + '_total']:.2f} s"]
        rows.append(f"{name.capitalize():8} | " + " | ".join(values))
    return "\n".join(rows)
