"""The paper's experiments (sec. IV-A) with the reference stack: metrics and figures.

Each ``run_*`` function runs its scenario and writes to ``out`` its ``summary.json``, its
figures (PNG and PDF, `baselines.figures`, over the floor's heightmap where the run had
one floor) and its time series (CSV, to re-plot from), and returns the summary (a
JSON-ready dict) with the files under "figures" and "data". The summary is on disk before
any figure is drawn. The CLI (`baselines.commands.cli`) is a thin layer over these.

Scenarios are seeded: the Monte Carlo's episode i resets the env with the i-th seed of
``montecarlo_seeds(episodes, seed)``, so any policy (`baselines.policies.load_policy`:
the reference stack or an agent) is run on the same starts. ``platform`` is a platform
file (default: the env's, REACSA); ``floor`` is "random" (the seeded uneven map), "flat"
or a measured map's spec ``{"path": ..., "spacing_m": ...[, "allow_steep": True]}`` (see
`ff_gym.simulated_plant.resolve_floor`), the env's ``floor`` option.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing
import os
import re
import signal
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from baselines import figures
from baselines.control.planner import PlanningError, plan_trajectory
from baselines.evaluation.episode import EpisodeLog, pooled_stats, run_episode
from baselines.evaluation.hold import hold
from baselines.policies import ScriptedPolicy, load_policy
from baselines.policies.reference import PAPER_STACK, StackConfig
from ff_gym.floor import Heightmap
from ff_gym.geometry import world_to_body
from ff_gym.simulated_plant import FLOORS
from ff_gym.wrappers import DomainRandomization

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


def _with_files(out: Path, summary: dict[str, Any], write: Callable[[], list[Path]]) -> None:
    """Write `summary`, then the files `write` writes (figures and CSVs), then `summary`
    again with their paths under "figures" (PNG, PDF) and "data" (CSV)."""
    write_summary(out, summary)
    files = write()
    summary["figures"] = [str(path) for path in files if path.suffix != ".csv"]
    summary["data"] = [str(path) for path in files if path.suffix == ".csv"]
    write_summary(out, summary)


def write_table(path: Path, columns: Sequence[str], rows: Iterable[dict[str, Any]]) -> Path:
    """`rows` as CSV with a header of `columns`, written atomically; a missing, None or
    NaN value is an empty field."""
    partial = path.with_suffix(".csv.partial")
    with partial.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(columns)
        for row in rows:
            values = [strict_json(row.get(column)) for column in columns]
            writer.writerow(["" if value is None else value for value in values])
    os.replace(partial, path)
    return path


EPISODE_COLUMNS: dict[str, tuple[str | int, ...]] = {  # CSV column: its place in a record
    "seed": ("seed",),
    "start_x_m": ("start", 0),
    "start_y_m": ("start", 1),
    "start_yaw_rad": ("start", 2),
    "success": ("success",),
    "end_reason": ("end_reason",),
    "time_to_success_s": ("time_to_success_s",),
    "plan_duration_s": ("plan_duration_s",),
    "tracking_error_m": ("errors", "tracking_error_m"),
    "tracking_error_rad": ("errors", "tracking_error_rad"),
    "final_position_error_m": ("errors", "final_position_error_m"),
    "final_yaw_error_rad": ("errors", "final_yaw_error_rad"),
    "valve_open_time_s": ("propellant", "valve_open_time_total_s"),
    "valve_impulse_n_s": ("propellant", "valve_impulse_total_n_s"),
    "propellant_ratio": ("propellant", "propellant_ratio"),
    "wheel_saturated_s": ("wheel_saturated_s",),
    "simulated_s": ("simulated_s",),
    "planning_error": ("planning_error",),
}
EPISODE_TABLE = ("policy", "episode", *EPISODE_COLUMNS)  # the columns of an episodes CSV


def episode_rows(policy: str, records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row of EPISODE_TABLE per Monte Carlo episode record, in order."""
    rows = []
    for index, record in enumerate(records):
        row: dict[str, Any] = {"policy": policy, "episode": index}
        for column, keys in EPISODE_COLUMNS.items():
            found = _values([record], *keys)
            row[column] = found[0] if found else None
        rows.append(row)
    return rows


def policy_label(spec: str, description: dict[str, Any]) -> str:
    """A short name of the policy `spec` names (`load_policy`) and `describe`s:
    ``reference (FOLLOWER)`` for the reference stack, else the agent's directory name."""
    if "follower" in description:
        return f"reference ({description['follower']})"
    return Path(spec).name


def known_floor(env: gym.Env, floor: Floor, level: int) -> Heightmap | None:
    """The one floor of a Monte Carlo on `floor` at randomization `level` (the env's map),
    or None when the episodes draw a map each (a random floor at a level >= 1)."""
    return None if level and floor == "random" else env.unwrapped.heightmap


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


class EpisodeSetup(NamedTuple):
    """What decides a Monte Carlo episode besides its seed: the policy spec
    (`load_policy`), floor, randomization level, reference stack, thrust spread, reset
    options and platform file (`montecarlo_run`'s arguments)."""

    policy: str
    floor: Floor
    level: int
    stack: StackConfig
    thrust_spread: bool
    options: dict[str, Any]
    platform: Platform


def montecarlo_episode(setup: EpisodeSetup, seed: int) -> dict[str, Any]:
    """The record of the Monte Carlo episode of reset seed `seed` under `setup`, run by the
    episode function of `montecarlo_run`'s workers on this process's env and policy (built
    anew when the process last ran another setup): the same record as `montecarlo_run`'s,
    whatever ran before it here."""
    if _worker.get("setup") != setup:
        if "env" in _worker:
            _worker["env"].close()
        _init_worker(*setup)
    record, _ = _montecarlo_episode(seed)
    return record


def _init_pool_worker(*setup: Any) -> None:
    """`_init_worker` in a forked pool process, whose signal handlers are its parent's (a
    library's may catch SIGTERM and carry on): the pool's terminate must end it, and Ctrl-C
    is the parent's to handle."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _init_worker(*setup)


def _init_worker(
    policy: str,
    floor: Floor,
    level: int,
    stack: StackConfig,
    thrust_spread: bool,
    options: dict[str, Any],
    platform: Platform,
) -> None:
    setup = EpisodeSetup(policy, floor, level, stack, thrust_spread, options, platform)
    env = DomainRandomization(
        make_env(floor=floor, platform=platform, thrust_spread=thrust_spread), level
    )
    if level and floor != "random":  # randomization would draw a random floor instead
        options = {**options, "floor": env.unwrapped.heightmap}
    _worker.update(env=env, policy=load_policy(policy, env, stack), options=options, setup=setup)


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


@dataclass
class MonteCarloRun:
    """What `montecarlo_run` ran: its ``summary`` (as in ``summary.json``) and each
    episode's log, thinned to one sample per valve slot (None: the start could not be
    planned), in the order of the seeds."""

    summary: dict[str, Any]
    logs: list[EpisodeLog | None]


def montecarlo_run(
    episodes: int,
    seed: int,
    out: Path,
    floor: Floor = "random",
    workers: int | None = None,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
    level: int | None = 0,
    stack: StackConfig = PAPER_STACK,
    thrust_spread: bool = False,
    valve_thrust_n: Sequence[float] | None = None,
    policy: str = "reference",
    platform: Platform = None,
) -> MonteCarloRun:
    """The paper's Monte Carlo: random starts to the origin, with the policy `policy`
    names (`baselines.policies.load_policy`; the reference stack is assembled as
    `stack`), at a domain-randomization `level` of `ff_gym.wrappers.DomainRandomization`
    (0: nominal; None: an agent's training level, else 0), optionally with the
    platform's per-valve thrust spread or with given per-valve thrusts
    (`valve_thrust_n`, N, the env's reset option, every episode), on `floor` (at a level
    >= 1 only "random" draws a new map per episode; "flat" or a map holds). Episodes run in
    `workers` forked processes, each with its own env and policy.

    Writes ``summary.json``, ``montecarlo.png``/``.pdf`` (`figures.plot_montecarlo`),
    ``episodes.csv`` (one EPISODE_TABLE row per episode) and each episode's time series at
    one sample per valve slot (``timeseries/episode_NNN.csv``). Means and medians are over
    the episodes that have the metric (a failed episode has no time to success; one that
    could not be planned has no tracking error, a policy without a plan has none of the
    plan's metrics); the success rate counts every episode.
    """
    started = time.perf_counter()
    env = make_env(floor=floor, platform=platform)
    description = load_policy(policy, env, stack).describe()  # a bad spec fails here, once
    out.mkdir(parents=True, exist_ok=True)  # only then: a failure leaves no folder behind
    if level is None:
        level = description.get("trained_level", 0)
    seeds = montecarlo_seeds(episodes, seed)
    workers = min(workers or os.cpu_count() or 1, episodes)
    options = {} if valve_thrust_n is None else {"valve_thrust_n": list(valve_thrust_n)}
    initargs = EpisodeSetup(policy, floor, level, stack, thrust_spread, options, platform)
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

    def keep(arriving: Iterable[tuple[dict[str, Any], EpisodeLog | None]]) -> None:
        try:
            for result in arriving:
                results.append(result)
                hold(f"result:{len(results)}")
        finally:  # a progress bar ends its line now, before the interrupt's line
            getattr(arriving, "close", lambda: None)()

    try:
        if workers > 1:
            context = multiprocessing.get_context("fork")
            with context.Pool(workers, _init_pool_worker, initargs) as pool:
                keep(progress(pool.imap(_montecarlo_episode, seeds)))
        else:
            _init_worker(*initargs)
            keep(progress(map(_montecarlo_episode, seeds)))
    except KeyboardInterrupt:  # keep what finished, marked as such, then stop as asked
        if results:
            summary = _montecarlo_summary(results, env, description, settings)
            write_summary(out, {"incomplete": True, "episodes_requested": episodes, **summary})
        env.close()
        raise
    summary = _montecarlo_summary(results, env, description, settings)
    logs = [log for _, log in results]
    label = policy_label(policy, description)

    def write() -> list[Path]:
        (out / "timeseries").mkdir(exist_ok=True)
        width = max(3, len(str(len(logs) - 1)))
        return [
            *figures.plot_montecarlo(
                [log for log in logs if log is not None],
                out / "montecarlo",
                env.unwrapped.params.floor.size_m,
                known_floor(env, floor, level),
                title=f"{label}, randomization level {level}",
            ),
            write_table(
                out / "episodes.csv", EPISODE_TABLE, episode_rows(label, summary["episodes_detail"])
            ),
            *(
                log.write_csv(out / "timeseries" / f"episode_{index:0{width}d}.csv")
                for index, log in enumerate(logs)
                if log is not None
            ),
        ]

    _with_files(out, summary, write)
    env.close()
    return MonteCarloRun(summary, logs)


def run_montecarlo(*args: Any, **kwargs: Any) -> dict[str, Any]:
    """`montecarlo_run` (same arguments), its summary."""
    return montecarlo_run(*args, **kwargs).summary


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


# --------------------------------------------------------------------------- compare

COMPARED = (  # each policy's entries in a comparison's summary, from its Monte Carlo's
    "episodes",
    "success_rate",
    "time_to_success_s",
    "tracking_error_m_mean",
    "final_position_error_m_mean",
    "valve_open_time_s_median",
    "wheel_saturated_s_max",
    "wall_s",
)


def run_compare(
    policies: Sequence[str],
    episodes: int,
    seed: int,
    out: Path,
    floor: Floor = "random",
    level: int = 0,
    workers: int | None = None,
    progress: Callable[[str], Callable[[Iterable], Iterable]] = lambda label: lambda it: it,
    platform: Platform = None,
) -> dict[str, Any]:
    """`policies` (`load_policy` specs) on the same Monte Carlo scenarios: for each, its
    `montecarlo_run` (`episodes` from `seed` on `floor` at randomization `level`, all of
    its files) in ``out/NAME`` (NAME from its `policy_label`); then ``compare.png``/``.pdf``
    (`figures.plot_compare`, the tracks of the first scenario) and ``compare_episodes.csv``
    (every policy's EPISODE_TABLE rows, as in its ``episodes.csv``). `progress(label)` wraps
    that policy's episodes. Every policy is loaded before any runs, so a bad one fails first.
    """
    env = make_env(floor=floor, platform=platform)
    labels = [policy_label(spec, load_policy(spec, env).describe()) for spec in policies]
    folders = [re.sub(r"[^\w.-]+", "-", label).strip("-") for label in labels]
    if len(set(folders)) < len(folders):
        raise ValueError(f"the policies {list(policies)} name one policy twice: {labels}")
    runs = {
        label: montecarlo_run(
            episodes,
            seed,
            out / folder,
            floor=floor,
            workers=workers,
            progress=progress(label),
            level=level,
            policy=spec,
            platform=platform,
        )
        for spec, label, folder in zip(policies, labels, folders)
    }
    summary: dict[str, Any] = {
        "scenario": _montecarlo_scenario(env.unwrapped.params),
        "floor": floor,
        "level": level,
        "seed": seed,
        "episodes": episodes,
        "policies": {
            label: {"policy": spec, "out": str(out / folder)}
            | {key: run.summary[key] for key in COMPARED}
            for (label, run), spec, folder in zip(runs.items(), policies, folders)
        },
    }
    records = {label: run.summary["episodes_detail"] for label, run in runs.items()}

    def write() -> list[Path]:
        rows = [row for label in runs for row in episode_rows(label, records[label])]
        first = {label: run.logs[0] for label, run in runs.items() if run.logs[0] is not None}
        return [
            *figures.plot_compare(
                records,
                first,
                out / "compare",
                env.unwrapped.params.floor.size_m,
                known_floor(env, floor, level),
            ),
            write_table(out / "compare_episodes.csv", EPISODE_TABLE, rows),
        ]

    _with_files(out, summary, write)
    env.close()
    return summary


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
    _with_files(out, summary, lambda: _episode_figures(log, env, out, "demo"))
    env.close()
    return summary


def _episode_figures(log: EpisodeLog, env: gym.Env, out: Path, name: str) -> list[Path]:
    """The paper's figures of one episode on the env's floor (``NAME_ground_track``,
    ``_coordinates``, ``_velocities``, ``_actuation``) and its time series
    (``NAME_timeseries.csv``); the paths written."""
    base = env.unwrapped
    params = base.params
    stem = str(out / name)
    return [
        log.write_csv(out / f"{name}_timeseries.csv"),
        *figures.plot_ground_track(
            [log], f"{stem}_ground_track", params.floor.size_m, base.heightmap
        ),
        *figures.plot_coordinates(log, f"{stem}_coordinates"),
        *figures.plot_velocities(log, f"{stem}_velocities"),
        *figures.plot_actuation(
            log,
            f"{stem}_actuation",
            params.wheel.torque_limit_nm,
            params.wheel.rated_speed_rad_s,
        ),
    ]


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
    base = env.unwrapped

    def write() -> list[Path]:
        return [
            *figures.plot_stabilize(
                controlled,
                uncontrolled,
                out / "stabilize",
                base.params.floor.size_m,
                base.heightmap,
            ),
            uncontrolled.write_csv(out / "stabilize_uncontrolled_timeseries.csv"),
            *_episode_figures(controlled, env, out, "stabilize_controlled"),
        ]

    _with_files(out, summary, write)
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
    _with_files(out, summary, lambda: _episode_figures(log, env, out, "line"))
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
