"""A campaign's grid: `load_campaign` reads and checks a campaign file (TOML,
docs/campaigns.md) into a `Campaign`, whose `Cell`s are the evaluations to run.

A file names policies x tasks x randomization levels x floors x Monte Carlo seeds,
``episodes`` episodes per cell, and optionally training runs (``[train.NAME]``:
`baselines.learning.config.TrainConfig` fields; ``[sweep.NAME]``: such fields crossed with a
grid of them) whose agents join the grid as policies named after the run. A file that
cannot be run is a `CampaignError`, one line naming the file and the bad key, before
anything runs. A cell is ``ff-gym evaluate --policy P --task T --success-sets ... --level L
--floor F --seed S --episodes N`` (without ``tasks`` in the file: the goal task judged by
the paper's set alone, evaluate without ``--task``; with it, each task judged by
``success_sets``, by default every set it has, as ``--task`` does): `Campaign.scenario`
is what its episodes run.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from baselines.control.followers import follower_entry
from baselines.evaluation.episode import DEFAULT_SETS, DEFAULT_TASK
from baselines.evaluation.montecarlo import Floor, Scenario, task_success_sets
from baselines.learning import SHIPPED_AGENTS
from baselines.learning.config import TrainConfig
from ff_gym.arguments import TILTED_FLOOR
from ff_gym.params import PlatformParams, load_platform
from ff_gym.simulated_plant import FLOORS, resolve_floor
from ff_gym.tasks import TASKS
from ff_gym.wrappers import RANDOMIZATION_LEVELS

KEYS = (
    "episodes",
    "policies",
    "tasks",
    "success_sets",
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


class CampaignError(ValueError):
    """A campaign file that cannot be run: one line naming the file and the bad key."""


Bad = Callable[[str, str], CampaignError]  # (key, problem) -> the error naming both


@dataclass(frozen=True)
class Cell:
    """One cell of the grid: its keys as the table holds them (``policy`` and ``platform``
    as the campaign file writes them, ``floor`` by its label, ``success_sets`` the names
    judged, space-separated)."""

    policy: str
    task: str
    success_sets: str
    level: int
    floor: str
    base_seed: int
    platform: str
    thrust_spread: bool

    def key(self, episode: int) -> tuple[str, ...]:
        """The row key of episode `episode` of this cell, as the table's text
        (`baselines.campaigns.table.row_key` of its row)."""
        return (*(str(value) for value in dataclasses.astuple(self)), str(episode))


@dataclass(frozen=True)
class Campaign:
    """A loaded campaign file (`load_campaign`): the grid, paths resolved against the
    file's folder, and its training runs."""

    path: Path
    episodes: int
    policies: dict[str, str]  # the file's name -> the `load_policy` spec
    tasks: dict[str, tuple[str, ...]]  # task name -> the success sets judged on it
    levels: tuple[int, ...]
    floors: dict[str, Floor]  # label -> the env's floor spec
    seeds: tuple[int, ...]
    platform: str  # as written; "" for the env's default (REACSA)
    platform_path: str | None
    thrust_spread: bool
    trainings: dict[str, TrainConfig]

    def cells(self) -> list[Cell]:
        """Every cell, policy by policy (the training runs' agents last, since their
        episodes wait for the training), then task, level, floor and seed."""
        policies = [*self.policies, *self.trainings]
        return [
            Cell(
                policy,
                task,
                " ".join(self.tasks[task]),
                level,
                floor,
                seed,
                self.platform,
                self.thrust_spread,
            )
            for policy, task, level, floor, seed in itertools.product(
                policies, self.tasks, self.levels, self.floors, self.seeds
            )
        ]

    def scenario(self, cell: Cell, agents: Path) -> Scenario:
        """What the episodes of `cell` run (`scenario_episode`), with the paper's reference
        stack; a training run's agent is in ``agents/NAME``."""
        return Scenario(
            policy=self.policies.get(cell.policy) or str(agents / cell.policy),
            floor=self.floors[cell.floor],
            level=cell.level,
            thrust_spread=cell.thrust_spread,
            platform=self.platform_path,
            task=cell.task,
            success_sets=self.tasks[cell.task],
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
    tasks = _tasks(data, params, bad)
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
        tasks,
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


def _tasks(data: dict[str, Any], params: PlatformParams, bad: Bad) -> dict[str, tuple[str, ...]]:
    """The file's ``tasks`` (default: the goal), each with the success sets it judges: the
    file's ``success_sets`` (every task must have them), else every set the task has, or
    the paper's alone without ``tasks`` (the paper's Monte Carlo)."""
    names = _list(data, "tasks", [DEFAULT_TASK], bad)
    chosen = _list(data, "success_sets", [], bad)
    for key, values in (("tasks", names), ("success_sets", chosen)):
        if key in data and not values:
            raise bad(key, "empty")
    tasks = {}
    for name in names:
        if not isinstance(name, str) or name not in TASKS:
            raise bad("tasks", f"expected tasks of {', '.join(TASKS)}, got {name!r}")
        has = tuple(task_success_sets(name, params))
        if not chosen:
            tasks[name] = has if "tasks" in data else DEFAULT_SETS
            continue
        unknown = [entry for entry in chosen if entry not in has]
        if unknown:
            raise bad(
                "success_sets",
                f"the {name} task has no success set {unknown[0]!r}; it has {', '.join(has)}",
            )
        tasks[name] = tuple(chosen)
    return tasks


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
