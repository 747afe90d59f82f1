"""Campaigns: grids of evaluations (and the training runs they evaluate) as Ray tasks.

A campaign file (TOML, docs/campaigns.md) names a grid: policies x randomization levels x
floors x Monte Carlo seeds, ``episodes`` episodes per cell, and optionally training runs
(``[train.NAME]``: `baselines.learning.rl.TrainConfig` fields; ``[sweep.NAME]``: such fields crossed
with a grid of them) whose agents join the grid as policies named after the run.
`run_campaign` runs each episode (and each training run) as one Ray task, on a local Ray
instance or a cluster, and appends each result to one table as it arrives. A cell is
``ff-gym evaluate --policy P --level L --floor F --seed S --episodes N``: each task runs
`baselines.experiments.montecarlo_episode`, the episode function of evaluate's workers, so
a cell's rows hold evaluate's ``episodes.csv`` values bit for bit, whatever the number of
workers and the order the tasks ran in.

Files in ``out``:

- ``episodes.csv``: one row per finished episode, columns `TABLE` (the cell's keys, the
  episode's index and reset seed, every per-episode metric of evaluate, its wall time and
  the worker that ran it);
- ``failures.csv``: one row per episode that failed (an exception in the episode, or its
  worker lost more often than Ray retries it), columns `FAILURES`;
- ``agents/NAME/``: the agents of the training runs;
- ``summary.json``: what the last run did; the report of `baselines.campaigns.report`.

Resuming: a rerun into the same ``out`` runs only the episodes (and training runs) that
have no result yet, failed ones included; the table is only ever appended to (see
`baselines.campaigns.table`), so a crash or Ctrl-C leaves every finished episode in it.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import itertools
import logging
import os
import re
import shutil
import socket
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from baselines.campaigns.table import Table
from baselines.control.followers import follower_entry
from baselines.evaluation.hold import hold
from baselines.experiments import (
    EPISODE_COLUMNS,
    EpisodeSetup,
    Floor,
    episode_rows,
    montecarlo_episode,
    montecarlo_seeds,
    write_summary,
)
from baselines.learning.rl import TrainConfig
from baselines.policies import SHIPPED_AGENTS
from baselines.policies.reference import PAPER_STACK
from ff_gym.arguments import TILTED_FLOOR
from ff_gym.params import load_platform
from ff_gym.simulated_plant import FLOORS, resolve_floor
from ff_gym.wrappers import RANDOMIZATION_LEVELS

CELL_KEYS = ("policy", "level", "floor", "base_seed", "platform", "thrust_spread")
EXTRA_METRICS = ("slope_valve_time_s", "wheel_speed_max_rad_s", "plan_time_s", "wall_s")
TABLE = (*CELL_KEYS, "episode", *EPISODE_COLUMNS, *EXTRA_METRICS, "worker")
FAILURES = (*CELL_KEYS, "episode", "seed", "error")
KEYS = (
    "episodes",
    "policies",
    "levels",
    "floors",
    "seeds",
    "platform",
    "thrust_spread",
    "train",
    "sweep",
)
NAMED_FLOORS = (*FLOORS, TILTED_FLOOR)
TRAIN_KEYS = tuple(
    f.name for f in dataclasses.fields(TrainConfig) if f.name not in ("platform", "init_from")
)
MAX_EPISODES = 1_000_000
RETRIES = 3  # Ray reruns a task this often when its worker dies under it
MISSING_RAY = "needs Ray, the [scale] extra: pip install 'ff-gym[scale]'"


class CampaignError(ValueError):
    """A campaign file that cannot be run: one line naming the file and the bad key."""


Bad = Callable[[str, str], CampaignError]  # (key, problem) -> the error naming both


@dataclass(frozen=True)
class Cell:
    """One cell of the grid: its keys as the table holds them (``policy`` and ``platform``
    as the campaign file writes them, ``floor`` by its label)."""

    policy: str
    level: int
    floor: str
    base_seed: int
    platform: str
    thrust_spread: bool

    def key(self, episode: int) -> tuple[str, ...]:
        """The row key of episode `episode` of this cell, as the table's text."""
        return (*(str(value) for value in dataclasses.astuple(self)), str(episode))


def row_key(row: dict[str, str]) -> tuple[str, ...]:
    """The key of a table row (`Cell.key`)."""
    return (*(row[key] for key in CELL_KEYS), row["episode"])


@dataclass(frozen=True)
class Campaign:
    """A loaded campaign file (`load_campaign`): the grid, paths resolved against the
    file's folder, and its training runs."""

    path: Path
    episodes: int
    policies: dict[str, str]  # the file's name -> the `load_policy` spec
    levels: tuple[int, ...]
    floors: dict[str, Floor]  # label -> the env's floor spec
    seeds: tuple[int, ...]
    platform: str  # as written; "" for the env's default (REACSA)
    platform_path: str | None
    thrust_spread: bool
    trainings: dict[str, TrainConfig]

    def cells(self) -> list[Cell]:
        """Every cell, policy by policy (the training runs' agents last, since their
        episodes wait for the training), then level, floor and seed."""
        policies = [*self.policies, *self.trainings]
        return [
            Cell(policy, level, floor, seed, self.platform, self.thrust_spread)
            for policy, level, floor, seed in itertools.product(
                policies, self.levels, self.floors, self.seeds
            )
        ]

    def setup(self, cell: Cell, agents: Path) -> EpisodeSetup:
        """What `montecarlo_episode` runs for `cell`; a training run's agent is in
        ``agents/NAME``."""
        spec = self.policies.get(cell.policy) or str(agents / cell.policy)
        floor = self.floors[cell.floor]
        return EpisodeSetup(
            spec, floor, cell.level, PAPER_STACK, cell.thrust_spread, {}, self.platform_path
        )


def load_campaign(path: Path) -> Campaign:
    """The campaign in the TOML file `path`; `CampaignError` naming the bad key."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError) as error:
        raise CampaignError(f"{path}: cannot be read: {error}") from None
    except tomllib.TOMLDecodeError as error:
        raise CampaignError(f"{path}: not TOML: {error}") from None

    def bad(key: str, problem: str) -> CampaignError:
        return CampaignError(f"{path}: {key}: {problem}")

    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise bad(unknown[0], f"unknown key (known: {', '.join(KEYS)})")
    base = Path(path).parent
    if "episodes" not in data:
        raise bad("episodes", "missing (the episodes of each cell)")
    episodes = data["episodes"]
    if not _is_int(episodes) or not 1 <= episodes <= MAX_EPISODES:
        raise bad("episodes", f"expected an integer in [1, {MAX_EPISODES:,}], got {episodes!r}")
    platform = data.get("platform", "")
    if not isinstance(platform, str):
        raise bad("platform", f"expected a platform file's path, got {platform!r}")
    platform_path = str(_resolve(base, platform)) if platform else None
    try:
        params = load_platform(platform_path)
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise bad("platform", f"{platform!r}: {error}") from None
    thrust_spread = data.get("thrust_spread", False)
    if not isinstance(thrust_spread, bool):
        raise bad("thrust_spread", f"expected true or false, got {thrust_spread!r}")
    levels = _list(data, "levels", [0], bad)
    for level in levels:
        if not _is_int(level) or level not in RANDOMIZATION_LEVELS:
            raise bad("levels", f"expected levels in {RANDOMIZATION_LEVELS}, got {level!r}")
    seeds = _list(data, "seeds", [0], bad)
    for seed in seeds:
        if not _is_int(seed) or seed < 0:
            raise bad("seeds", f"expected seeds, integers >= 0, got {seed!r}")
    floors = {}
    for entry in _list(data, "floors", ["random"], bad):
        label, spec = _floor(entry, base, params, bad)
        floors[label] = spec
    policies = {}
    for spec in _list(data, "policies", [], bad):
        if not isinstance(spec, str):
            raise bad("policies", f"expected policy names, got {spec!r}")
        policies[spec] = _policy(spec, base, bad)
    runs = _named_runs(data.get("train", {}), "train", bad)
    for name, run in _sweep_runs(data.get("sweep", {}), bad).items():
        if name in runs:
            raise bad(run[0], f"its run {name} is also a [train.{name}] run")
        runs[name] = run
    trainings = _trainings(runs, platform_path, set(policies), bad)
    if not policies and not trainings:
        raise bad("policies", "no policy to evaluate (and no [train.NAME] run)")
    for key, values in (("levels", levels), ("seeds", seeds), ("floors", floors)):
        if not values:
            raise bad(key, "empty")
    return Campaign(
        Path(path),
        episodes,
        policies,
        tuple(levels),
        floors,
        tuple(seeds),
        platform,
        platform_path,
        thrust_spread,
        trainings,
    )


def _is_int(value: Any) -> bool:
    """An integer, not a bool."""
    return isinstance(value, int) and not isinstance(value, bool)


def _resolve(base: Path, path: str) -> Path:
    return (base / path).resolve()


def _list(data: dict[str, Any], key: str, default: list[Any], bad: Bad) -> list[Any]:
    """The list at `key` (`default` when absent), each entry once."""
    values = data.get(key, default)
    if not isinstance(values, list):
        raise bad(key, f"expected a list, got {values!r}")
    if len({repr(value) for value in values}) < len(values):
        raise bad(key, f"names an entry twice: {values!r}")
    return values


def _floor(entry: Any, base: Path, params: Any, bad: Bad) -> tuple[str, Floor]:
    """(label, spec) of one entry of ``floors``: a name, a floor seed or a measured map."""
    if isinstance(entry, str) and entry in NAMED_FLOORS:
        if entry == "tilted":
            return entry, {"tilt": list(params.floor.tilt)}
        return entry, entry
    if _is_int(entry) and entry >= 0:
        return f"seed={entry}", {"seed": entry}
    if isinstance(entry, dict) and "path" in entry:
        extra = sorted(set(entry) - {"path", "spacing_m", "allow_steep"})
        if extra or "spacing_m" not in entry:
            raise bad("floors", f"a map is {{path = ..., spacing_m = ...}}, got {entry!r}")
        spec = {**entry, "path": str(_resolve(base, str(entry["path"])))}
        try:
            resolve_floor(spec, params, rng=None)
        except (OSError, ValueError, TypeError) as error:
            raise bad("floors", f"{entry['path']}: {error}") from None
        return str(entry["path"]), spec
    raise bad(
        "floors",
        f"expected {', '.join(NAMED_FLOORS)}, a floor seed (an integer >= 0) or "
        f"{{path = ..., spacing_m = ...}}, got {entry!r}",
    )


def _policy(spec: str, base: Path, bad: Bad) -> str:
    """The `load_policy` spec of the file's policy name `spec`."""
    name, _, follower = spec.partition(":")
    if name == "reference":
        if follower:
            try:
                follower_entry(follower)
            except ValueError as error:
                raise bad("policies", f"{spec}: {error}") from None
        return spec
    if (SHIPPED_AGENTS / spec).is_dir():
        return spec
    directory = _resolve(base, spec)
    if not directory.is_dir():
        raise bad(
            "policies",
            f"{spec!r} is neither 'reference', 'reference:FOLLOWER', a shipped agent "
            f"{sorted(p.name for p in SHIPPED_AGENTS.iterdir() if p.is_dir())} nor an "
            "agent directory",
        )
    return str(directory)


Run = tuple[str, dict[str, Any]]  # (the file's key that names the run, its settings)


def _named_runs(tables: Any, section: str, bad: Bad) -> dict[str, Run]:
    """The ``[SECTION.NAME]`` tables, each a table."""
    if not isinstance(tables, dict):
        raise bad(section, f"expected [{section}.NAME] tables")
    for name, settings in tables.items():
        if not isinstance(settings, dict):
            raise bad(f"{section}.{name}", "expected a table of training settings")
    return {name: (f"{section}.{name}", settings) for name, settings in tables.items()}


def _sweep_runs(tables: Any, bad: Bad) -> dict[str, Run]:
    """The training runs of the ``[sweep.NAME]`` tables: a sweep's settings crossed with
    every combination of the lists in its ``grid`` table, one run per combination, named
    ``NAME-KEY=VALUE-...`` in the grid's order (a value that is a table, a list or not a
    plain word by its position: ``KEY#1``)."""
    runs = {}
    for name, (key, settings) in _named_runs(tables, "sweep", bad).items():
        grid = settings.get("grid")
        if not isinstance(grid, dict) or not grid:
            raise bad(key, "expected a [sweep.NAME.grid] table of lists to cross")
        fixed = {k: v for k, v in settings.items() if k != "grid"}
        for axis, values in grid.items():
            if axis not in TRAIN_KEYS:
                raise bad(f"{key}.grid.{axis}", f"unknown setting (known: {', '.join(TRAIN_KEYS)})")
            if not isinstance(values, list) or not values:
                raise bad(f"{key}.grid.{axis}", f"expected a non-empty list, got {values!r}")
            if axis in fixed:
                raise bad(f"{key}.grid.{axis}", "is also a fixed setting of the sweep")
        for combination in itertools.product(*(enumerate(values) for values in grid.values())):
            labels = [_grid_label(axis, *item) for axis, item in zip(grid, combination)]
            chosen = {axis: value for axis, (_, value) in zip(grid, combination)}
            runs["-".join([name, *labels])] = (key, {**fixed, **chosen})
    return runs


def _grid_label(axis: str, index: int, value: Any) -> str:
    """``axis=value`` for a plain word or number, ``axis#index`` otherwise."""
    text = str(value)
    plain = isinstance(value, str | int | float) and re.fullmatch(r"[A-Za-z0-9_.+-]+", text)
    return f"{axis}={text}" if plain else f"{axis}#{index}"


def _trainings(
    runs: dict[str, Run], platform: str | None, policies: set[str], bad: Bad
) -> dict[str, TrainConfig]:
    """The training runs as configs (one env unless they say otherwise)."""
    trainings = {}
    for name, (key, settings) in runs.items():
        if name in policies or name != Path(name).name or name.startswith("."):
            raise bad(key, f"{name}: the name must be a plain folder name and not a policy")
        unknown = sorted(set(settings) - set(TRAIN_KEYS))
        if unknown:
            raise bad(f"{key}.{unknown[0]}", f"unknown setting (known: {', '.join(TRAIN_KEYS)})")
        try:
            trainings[name] = TrainConfig(**{"envs": 1, **settings, "platform": platform})
        except (ValueError, TypeError) as error:
            raise bad(key, f"{name}: {error}" if key != f"train.{name}" else str(error)) from None
    return trainings


# ------------------------------------------------------------------------------- Ray


def import_ray(local: bool) -> Any:
    """Ray, with its usage reporting off; for a local instance (`local`) also with every
    Ray server on the loopback: Ray then takes this node's address as 127.0.0.1, and its
    servers bind to it alone. ImportError when Ray is not installed."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if local:
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # Ray's switch to stay local
    import ray

    return ray


def start_ray(address: str | None = None, workers: int | None = None) -> Any:
    """Connect to the Ray cluster at `address`, or start a local instance of `workers` CPUs
    (default: this machine's) on the loopback, with no dashboard; returns the module."""
    ray = import_ray(local=address is None)
    if address is None and ray.util.get_node_ip_address() != "127.0.0.1":
        raise RuntimeError(
            "Ray was imported before a local instance could be kept on the loopback: "
            "call baselines.campaigns.campaign.start_ray before importing ray"
        )
    quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
    if address is not None:
        ray.init(address=address, **quiet)
    else:
        ray.init(
            num_cpus=workers or os.cpu_count() or 1,
            include_dashboard=False,
            object_store_memory=100 * 2**20,  # results are small dicts
            **quiet,
        )
    return ray


def _episode_task(setup: EpisodeSetup, seed: int, *trained: Any) -> dict[str, Any]:
    """A Ray task: the record of one episode (`montecarlo_episode`) and the worker that
    ran it; `trained` are the results of the training runs it waited for."""
    return {"record": montecarlo_episode(setup, seed), "worker": _worker_name()}


def _training_task(config: TrainConfig, out: str) -> dict[str, Any]:
    """A Ray task: `baselines.learning.rl.train` into `out` (its partial files removed first)."""
    from baselines.learning.rl import train

    shutil.rmtree(out, ignore_errors=True)
    return {**train(config, Path(out)), "worker": _worker_name()}


def _worker_name() -> str:
    """HOST:PID of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _one_line(error: BaseException) -> str:
    """An exception of a task as one line: the task's own exception when Ray wraps it."""
    cause = getattr(error, "cause", None) or error
    while getattr(cause, "cause", None) is not None:  # a failed training under an episode
        cause = cause.cause
    return " ".join(f"{type(cause).__name__}: {cause}".split())[:1000]


def episode_row(cell: Cell, episode: int, result: dict[str, Any]) -> dict[str, Any]:
    """The `TABLE` row of episode `episode` of `cell` from its task's result."""
    record = result["record"]
    metrics = episode_rows(cell.policy, [record])[0]
    return {
        **metrics,
        **dataclasses.asdict(cell),
        "episode": episode,
        **{name: record.get(name) for name in EXTRA_METRICS},
        "worker": result["worker"],
    }


def run_campaign(
    campaign: Campaign,
    out: Path,
    address: str | None = None,
    workers: int | None = None,
    progress: Callable[[int], Any] | None = None,
) -> dict[str, Any]:
    """Run what `campaign` still lacks in `out` as Ray tasks, appending each result to its
    table as it arrives; then write ``summary.json`` and the report; returns the summary
    (``wall_s``: all of it; ``tasks_wall_s``: from the first task's submission to the last
    result, what ``episodes_per_s`` divides by).

    Ray is the one already initialized in this process, else a cluster at `address`,
    else a local instance of `workers` CPUs (`start_ray`); `workers` with an `address`
    caps the episodes in flight. `progress(total)` makes a bar with ``update(n)`` and
    ``close()``. A worker lost mid-task has its task rerun (up to `RETRIES` times); an
    episode that raises is a row of ``failures.csv`` and the others go on. Ctrl-C raises
    KeyboardInterrupt, every row written stays; Ray ends the tasks in flight when this
    process leaves it (`ray.shutdown`; an instance it did not start runs them to their
    end, their results unwritten).
    """
    from baselines.campaigns.report import write_report

    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    table = Table.open(out / "episodes.csv", TABLE)
    failures = Table.open(out / "failures.csv", FAILURES)
    done = {row_key(row) for row in table.rows}
    agents = out / "agents"
    cells = campaign.cells()
    todo = [
        (cell, episode, seed)
        for cell in cells
        for episode, seed in enumerate(montecarlo_seeds(campaign.episodes, cell.base_seed))
        if cell.key(episode) not in done
    ]
    owned = not _ray_initialized()
    ray = start_ray(address, workers) if owned else import_ray(local=False)
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        options = {"max_retries": RETRIES, "retry_exceptions": False}
        episode_task = ray.remote(num_cpus=1, **options)(_episode_task)
        training_task = ray.remote(_training_task)
        trainings = {
            name: training_task.options(num_cpus=_training_cpus(config, cpus), **options).remote(
                config, str(agents / name)
            )
            for name, config in campaign.trainings.items()
            if not (agents / name / "train_summary.json").exists()
        }

        def submit(item: tuple[Cell, int, int]) -> Any:
            cell, _, seed = item
            waits = [trainings[cell.policy]] if cell.policy in trainings else []
            return episode_task.remote(campaign.setup(cell, agents), seed, *waits)

        def finished(item: tuple[Cell, int, int], result: dict[str, Any]) -> None:
            table.append(episode_row(item[0], item[1], result))
            hold(f"result:{len(table.rows) - len(done)}")

        def failed(item: tuple[Cell, int, int], error: str) -> None:
            cell, episode, seed = item
            row = {**dataclasses.asdict(cell), "episode": episode, "seed": seed, "error": error}
            failures.append(row)

        in_flight = workers if address is not None and workers else 2 * cpus
        bar = progress(len(todo)) if progress is not None else None
        tasks_started = time.perf_counter()
        _run_tasks(ray, todo, submit, finished, failed, in_flight, bar)
        tasks_wall_s = time.perf_counter() - tasks_started
        if bar is not None:
            bar.close()
        trained = {}
        for name, ref in trainings.items():
            with contextlib.suppress(ray.exceptions.RayError):  # its episodes record why
                trained[name] = ray.get(ref)["wall_s"]
    finally:
        if owned:
            ray.shutdown()
    wall_s = time.perf_counter() - started
    ran = len(table.rows) - len(done)
    summary = {
        "campaign": str(campaign.path),
        "out": str(out),
        "cells": len(cells),
        "episodes": len(cells) * campaign.episodes,
        "already_done": len(done),
        "ran": ran,
        "failed": len(todo) - ran,
        "trained_wall_s": trained,
        "ray": address or f"local, {cpus} CPUs",
        "wall_s": wall_s,
        "tasks_wall_s": tasks_wall_s,
        "episodes_per_s": ran / tasks_wall_s if tasks_wall_s > 0 else None,
    }
    write_summary(out, summary)
    summary["report"] = [str(path) for path in write_report(out)]
    write_summary(out, summary)
    return summary


def _ray_initialized() -> bool:
    """Whether this process is already connected to Ray (never importing it for that)."""
    ray = sys.modules.get("ray")
    return ray is not None and ray.is_initialized()


def _training_cpus(config: TrainConfig, cpus: int) -> int:
    """The CPUs a training run takes: one per env process (pymunk), else one per training
    process (``processes``); at most the cluster's."""
    taken = config.env_count if config.backend == "pymunk" else config.processes
    return max(1, min(taken, cpus))


def _run_tasks(
    ray: Any,
    todo: list[Any],
    submit: Callable[[Any], Any],
    finished: Callable[[Any, Any], None],
    failed: Callable[[Any, str], None],
    in_flight: int,
    bar: Any,
) -> None:
    """`submit` each item of `todo` (at most `in_flight` pending at once) and hand each
    result to `finished` as it arrives, or its error (one line) to `failed`."""
    pending: dict[Any, Any] = {}
    queue = iter(todo)
    while True:
        while len(pending) < in_flight and (item := next(queue, None)) is not None:
            pending[submit(item)] = item
        if not pending:
            return
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
        for ref in ready:
            item = pending.pop(ref)
            try:
                result = ray.get(ref)
            except ray.exceptions.RayError as error:
                failed(item, _one_line(error))
            else:
                finished(item, result)
            if bar is not None:
                bar.update(1)


# ------------------------------------------------------------------------------- CLI


def register(commands: Any) -> None:
    """Add ``campaign`` and ``campaign-report`` to the ``ff-gym`` subparsers."""
    from ff_gym.arguments import out_dir, positive_int

    text = "run a campaign file's grid of evaluations (and training runs) as Ray tasks"
    command = commands.add_parser(
        "campaign",
        help=text,
        description=text,
        epilog="example: ff-gym campaign baselines/campaigns/example.toml --out out/example",
    )
    command.add_argument("file", type=Path, metavar="CAMPAIGN.toml", help="docs/campaigns.md")
    command.add_argument(
        "--out",
        type=out_dir,
        default=Path("out") / "campaign",
        help="results folder; a rerun into it runs only what is missing",
    )
    command.add_argument(
        "--address",
        default=None,
        help="a Ray cluster's address (HOST:PORT, as `ray start --head` prints it); "
        "default: a local instance on this machine, loopback only",
    )
    command.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="episodes at once: the local instance's CPUs (default: this machine's), or "
        "with --address a cap (default: the cluster's CPUs)",
    )
    command.set_defaults(func=_campaign, parser=command)
    text = "write a campaign's report (report.md, cells.csv, figures) from its tables"
    report = commands.add_parser(
        "campaign-report",
        help=text,
        description=text,
        epilog="example: ff-gym campaign-report out/example",
    )
    report.add_argument("out", type=Path, metavar="DIR", help="a campaign's --out")
    report.set_defaults(func=_campaign_report, parser=report)


def _campaign(args: argparse.Namespace) -> None:
    from tqdm import tqdm

    from baselines.commands.options import print_json

    try:
        import_ray(local=args.address is None)
    except ImportError:
        raise SystemExit(f"ff-gym campaign: {MISSING_RAY}") from None
    try:
        campaign = load_campaign(args.file)
    except CampaignError as error:
        raise SystemExit(f"ff-gym campaign: {error}") from None

    def bar(total: int) -> Any:
        return tqdm(total=total, desc="campaign", unit="episode", file=sys.stderr)

    summary = run_campaign(campaign, args.out, args.address, args.workers, bar)
    print_json(summary)
    print(f"results, summary.json and the report written to {args.out}/", file=sys.stderr)


def _campaign_report(args: argparse.Namespace) -> None:
    from baselines.campaigns.report import write_report

    if not (args.out / "episodes.csv").is_file():
        raise SystemExit(f"ff-gym campaign-report: {args.out} has no episodes.csv")
    for path in write_report(args.out):
        print(path)
