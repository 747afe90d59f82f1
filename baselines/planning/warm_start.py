"""Warm starts: a table of both stages' optima over a grid of starts.

The goal task's problems form a family of three numbers: a start at rest at (x, y, yaw),
one goal. A `WarmStartTable` holds each stage's primal and dual optimum (the decision
vector and the multipliers of the bounds and of the constraint rows) at every point of a
`Grid` of such starts; `TrajectoryPlanner` given one (``warm_starts=``) starts each stage
of a problem from the entries at the grid points around its start
(`WarmStartTable.neighbours`: up to eight, with trilinear weights), each moved onto the
start (stage two's also scaled in time to the problem's t_f) and blended, with IPOPT's
warm-start options (`baselines.planning.course_planning.WARM_START_OPTIONS`), and falls
back to that stage's usual start if the warm solve does not converge (stage one's cold
attempts; stage two from stage one's answer scaled in time). The answer is IPOPT's
optimum either way, to its tolerances.

A table answers only the problems it was built for: its ``key`` (`table_key`) hashes the
platform, the planner's resolved settings, IPOPT's options (the planner's, the stages'
and the warm solvers'), the goal, the grid, the storage type and the format; a planner
refuses a table of another key (`WarmStartKeyError`), and `load` refuses a file whose key
is not the one asked for. A table `covers` only a plan without waypoints or discs, to the
table's goal (as the planner poses it; a float32 rounding of it too), from a start at the
table's rest (zero velocities; the table's wheel speed, or one measured near it:
`WHEEL_TOLERANCE_RAD_S`) within half a step of the grid; any other problem is solved
cold. `table_for` finds the table a command names (``--warm-starts PATH|cached``: the
reference policy's option, `baselines.policies.reference.StackConfig`).

`build_table` solves every grid point as the planner solves both stages without a table
(its own guesses), so an entry is the optimum a cold plan finds there, and a build is
deterministic; points where a stage does not converge are left out and counted
(``unsolved``). Measured on REACSA, not kept: each point started from its solved grid
neighbour, a full step away, took more iterations than cold and could end at another
local optimum, a longer t_f*; a problem's stage two started from the nearest entry alone
took fewer iterations in the median than from stage one's scaled answer but many more in
the tail (the blend of the entries around the start: far fewer in the median, about as
many in the tail). `save` writes
the table as ``.npz`` atomically (a temporary file in the same folder, then renamed over
the name: never half a file), named by its key, under `cache_folder` by default;
`cached_table` loads it or builds and saves it once. ``ff-gym warm-starts`` builds the
goal task's table from the command line.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import casadi
import numpy as np

from baselines.planning.course_planning import IPOPT_OPTIONS, STAGES, WARM_START_OPTIONS
from ff_gym.model import STATE_DIM
from ff_gym.params import FloorParams, PlatformParams

FORMAT = 2  # the file layout; part of the key (2: stage two's optima too)
# The default grid's spacing: x, y (m), yaw (rad). Measured on the goal task's problems
# (starts drawn as `benchmarks.stack_speed` draws them): halving y's step from 0.5 m cut
# the tail of stage one's warm iterations most; halving x's, nothing.
GRID_STEP = (0.5, 0.25, 0.5)
STORAGE = np.float32  # how entries are stored (the planner computes in float64)
# How far a problem's start velocities may lie from the table's rest (SI units): rounding
# only. The goal may also differ by ``GOAL_RTOLERANCE`` relative (a goal given in float32,
# as an observation's reference is; the planner poses the goal's yaw relative to the
# start's), the start's wheel speed by ``WHEEL_TOLERANCE_RAD_S`` (a measured one: REACSA's
# sensor has a 0.01 rad/s standard deviation); the planner moves the entry's wheel speeds
# onto the start's as it moves its poses. An entry is only a start for IPOPT: a plan from
# it passes the same checks.
MATCH_TOLERANCE = 1e-9
GOAL_RTOLERANCE = 1e-6
WHEEL_TOLERANCE_RAD_S = 0.1


class WarmStartKeyError(ValueError):
    """A table built for another platform, settings, IPOPT options, goal or grid."""


class Planner(Protocol):
    """What a table needs of `baselines.planning.planner.TrajectoryPlanner` (which
    imports this module): what its key hashes, and stage one's optimum of a problem."""

    params: PlatformParams
    settings: Any  # the planner's resolved PlannerSettings
    ipopt_options: dict[str, Any]

    def optimum(
        self, start_state: np.ndarray, goal_state: np.ndarray
    ) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]] | None: ...


@dataclass(frozen=True)
class Grid:
    """Starts ``low + i * step`` for i in 0 .. count - 1 per coordinate (x, y in m, yaw in
    rad); a pose within half a step of the grid has a nearest point (`nearest`)."""

    low: tuple[float, float, float]
    step: tuple[float, float, float]
    counts: tuple[int, int, int]

    @classmethod
    def for_floor(cls, floor: FloorParams, step: tuple[float, float, float] = GRID_STEP) -> Grid:
        """The multiples of `step` in the goal task's start box (``start_half_extent_m``,
        yaw in [-pi, pi]; `ff_gym.tasks.GoalPoseTask.for_floor`): every start it draws
        lies within half a step of one."""
        half = (*floor.start_half_extent_m, math.pi)
        reach = [math.floor(h / s + 1e-9) for h, s in zip(half, step)]
        return cls(
            tuple(-r * s for r, s in zip(reach, step)),
            tuple(float(s) for s in step),
            tuple(2 * r + 1 for r in reach),
        )

    @property
    def size(self) -> int:
        return math.prod(self.counts)

    def points(self) -> np.ndarray:
        """Every grid pose (size, 3), yaw varying fastest, then y, then x."""
        axes = [lo + st * np.arange(n) for lo, st, n in zip(self.low, self.step, self.counts)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)

    def pose(self, index: int) -> tuple[float, float, float]:
        """The grid pose of `index` (into `points`)."""
        position = np.unravel_index(index, self.counts)
        return tuple(float(lo + st * i) for lo, st, i in zip(self.low, self.step, position))

    def nearest(self, pose: np.ndarray) -> int | None:
        """Index (into `points`) of the grid pose nearest `pose` (x, y, yaw), or None if
        `pose` lies more than half a step outside the grid."""
        index = np.rint((np.asarray(pose, dtype=float) - self.low) / self.step).astype(int)
        if np.any(index < 0) or np.any(index >= self.counts):
            return None
        return int(np.ravel_multi_index(tuple(index), self.counts))

    def corners(self, pose: np.ndarray) -> list[tuple[int, float]] | None:
        """The grid points around `pose` (x, y, yaw) and their trilinear weights: per
        coordinate the two points either side (the edge's two where `pose` lies past the
        grid's edge, the one where the grid has one), weights summing to one, those of
        weight zero left out; None where `nearest` is None."""
        if self.nearest(pose) is None:
            return None
        per_axis = []
        for value, low, step, count in zip(pose, self.low, self.step, self.counts):
            if count == 1:
                per_axis.append([(0, 1.0)])
                continue
            place = (float(value) - low) / step
            below = min(max(math.floor(place), 0), count - 2)
            share = min(max(place - below, 0.0), 1.0)
            per_axis.append([(below, 1.0 - share), (below + 1, share)])
        corners = []
        for combination in itertools.product(*per_axis):
            weight = math.prod(w for _, w in combination)
            if weight > 0.0:
                position = tuple(i for i, _ in combination)
                corners.append((int(np.ravel_multi_index(position, self.counts)), weight))
        return corners


@dataclass(frozen=True, eq=False)
class WarmStart:
    """One table entry as the planner's warm solves take it (float64): the grid index and
    pose it was solved at, stage one's decision vector ``x``, its multipliers ``lam_x``
    (bounds) and ``lam_g`` (constraint rows), and stage two's three (``effort``; None
    where a table holds none)."""

    index: int
    pose: tuple[float, float, float]
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    effort: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True, eq=False)
class WarmStartTable:
    """Stage one's optima at a grid of rest starts to one goal (see the module).

    ``rest`` is the start's velocities and wheel speed (4,) at every grid point
    (`rest_of`); ``solved``
    (grid.size,) says which points have an entry, ``x``, ``lam_x``, ``lam_g`` hold the
    entries of the solved points in grid order (rows: solved points), stage one's, and
    ``effort_x``, ``effort_lam_x``, ``effort_lam_g`` stage two's alike; ``build_s`` is the
    build's wall time (s), ``unsolved`` the points left out."""

    key: str
    goal: np.ndarray
    grid: Grid
    rest: np.ndarray
    solved: np.ndarray
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    effort_x: np.ndarray
    effort_lam_x: np.ndarray
    effort_lam_g: np.ndarray
    build_s: float

    @property
    def unsolved(self) -> int:
        return int(self.solved.size - np.count_nonzero(self.solved))

    @property
    def nbytes(self) -> int:
        """The entries' size in memory (bytes), about the file's."""
        return sum(getattr(self, name).nbytes for name in ENTRY_ARRAYS)

    @property
    def file_name(self) -> str:
        return file_name(self.key)

    def covers(self, start: np.ndarray, goal: np.ndarray) -> bool:
        """Whether the table answers a problem from `start` to `goal` (7-vectors, as the
        planner poses them): the goal the table's (within `GOAL_RTOLERANCE`), the start
        at the table's rest (velocities within `MATCH_TOLERANCE`, wheel speed within
        `WHEEL_TOLERANCE_RAD_S`) and within half a step of the grid."""
        return (
            np.allclose(goal, self.goal, rtol=GOAL_RTOLERANCE, atol=MATCH_TOLERANCE)
            and np.allclose(start[3:6], self.rest[:3], rtol=0.0, atol=MATCH_TOLERANCE)
            and abs(start[6] - self.rest[3]) <= WHEEL_TOLERANCE_RAD_S
            and self.grid.nearest(start[:3]) is not None
        )

    def entry(self, start: np.ndarray, goal: np.ndarray) -> WarmStart | None:
        """The entry of the grid point nearest `start`, if the table `covers` the problem
        and that point was solved; else None."""
        if not self.covers(start, goal):
            return None
        index = self.grid.nearest(start[:3])
        return self._entry(index) if self.solved[index] else None

    def neighbours(self, start: np.ndarray, goal: np.ndarray) -> list[tuple[float, WarmStart]]:
        """The solved entries at the grid points around `start` (`Grid.corners`) with
        their trilinear weights, renormalized to sum to one over the solved ones, the
        heaviest first; empty where the table does not `cover` the problem or none of
        them was solved."""
        if not self.covers(start, goal):
            return []
        corners = [(i, w) for i, w in self.grid.corners(start[:3]) if self.solved[i]]
        total = sum(w for _, w in corners)
        corners.sort(key=lambda corner: -corner[1])
        return [(w / total, self._entry(i)) for i, w in corners]

    def _entry(self, index: int) -> WarmStart:
        row = int(np.count_nonzero(self.solved[:index]))
        x, lam_x, lam_g, *effort = (
            np.asarray(getattr(self, name)[row], dtype=np.float64) for name in ENTRY_ARRAYS
        )
        return WarmStart(index, self.grid.pose(index), x, lam_x, lam_g, tuple(effort))

    def save(self, folder: str | Path | None = None) -> Path:
        """Write the table to ``folder`` (default `cache_folder`) as `file_name`,
        atomically (a temporary file in the folder renamed over it); returns its path."""
        folder = Path(folder) if folder is not None else cache_folder()
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / self.file_name
        meta = {
            "key": self.key,
            "format": FORMAT,
            "goal": self.goal.tolist(),
            "grid": dataclasses.asdict(self.grid),
            "rest": self.rest.tolist(),
            "build_s": self.build_s,
        }
        descriptor, temporary = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(descriptor, "wb") as handle:
                os.fchmod(handle.fileno(), 0o644)  # mkstemp's is 0o600: a cache others read
                np.savez(
                    handle,
                    meta=np.array(json.dumps(meta)),
                    solved=self.solved,
                    **{name: getattr(self, name) for name in ENTRY_ARRAYS},
                )
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(temporary, path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | Path, key: str) -> WarmStartTable:
        """The table in `path`; raises `WarmStartKeyError` if it was built under another
        key than `key` (`table_key`), `FileNotFoundError` if there is none."""
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta["key"] != key:
                raise WarmStartKeyError(
                    f"{path}: a warm-start table of key {meta['key'][:16]}, not "
                    f"{key[:16]} (another platform, settings, IPOPT options, goal or grid)"
                )
            grid = meta["grid"]
            return cls(
                key=key,
                goal=np.array(meta["goal"]),
                grid=Grid(tuple(grid["low"]), tuple(grid["step"]), tuple(grid["counts"])),
                rest=np.array(meta["rest"]),
                solved=data["solved"],
                **{name: data[name] for name in ENTRY_ARRAYS},
                build_s=float(meta["build_s"]),
            )


# A table's arrays of entries (rows: solved points): stage one's, then stage two's.
ENTRY_ARRAYS = ("x", "lam_x", "lam_g", "effort_x", "effort_lam_x", "effort_lam_g")


def task_goal(params: PlatformParams) -> np.ndarray:
    """The goal task's goal (7,): the origin at rest, the wheel at its start speed."""
    return np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, params.wheel.start_speed_rad_s])


def table_for(planner: Planner, source: str | Path) -> WarmStartTable:
    """The table `source` names for `planner`: ``"cached"``, the goal task's (`task_goal`,
    the default grid of the platform's floor) in `cache_folder`; otherwise a table's file
    (``ff-gym warm-starts`` prints where it wrote one). Raises `FileNotFoundError` (saying
    how to build it) where there is none, `WarmStartKeyError` for a table of another
    platform, settings or IPOPT options. Never builds one (that takes minutes)."""
    if str(source) == "cached":
        params = planner.params
        goal, grid = task_goal(params), Grid.for_floor(params.floor)
        key = table_key(planner, goal, grid, STORAGE)
        path = table_path(key)
        if not path.exists():
            raise FileNotFoundError(
                f"no warm-start table for this platform and planner settings in "
                f"{path.parent}: build it once with `ff-gym warm-starts`"
            )
        return WarmStartTable.load(path, key)
    path = Path(source)
    if not path.is_file():
        raise FileNotFoundError(
            f"warm-start table {path}: no such file (`ff-gym warm-starts --folder DIR` "
            "builds one and prints its path)"
        )
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        dtype = data["x"].dtype
    grid = Grid(*(tuple(meta["grid"][name]) for name in ("low", "step", "counts")))
    return WarmStartTable.load(path, table_key(planner, np.array(meta["goal"]), grid, dtype))


def cache_folder() -> Path:
    """Where tables live by default: ``$XDG_CACHE_HOME/ff-gym/planner-tables`` (or
    ``~/.cache/...``)."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "ff-gym" / "planner-tables"


def file_name(key: str) -> str:
    return f"min-time-{key[:24]}.npz"


def table_path(key: str, folder: str | Path | None = None) -> Path:
    """Where the table of `key` lives in `folder` (default `cache_folder`)."""
    return (Path(folder) if folder is not None else cache_folder()) / file_name(key)


def rest_of(goal: np.ndarray) -> np.ndarray:
    """A table's start velocities and wheel speed (4,): at rest, the goal's wheel speed."""
    return np.array([0.0, 0.0, 0.0, float(goal[STATE_DIM - 1])])


def table_key(planner: Planner, goal: np.ndarray, grid: Grid, dtype: Any) -> str:
    """The hash (hex) of everything a table's entries depend on: the platform, the
    planner's resolved settings and IPOPT options (its own, the common ones, stage one's
    and the warm start's), CasADi's version, the goal, the grid, the storage type and
    `FORMAT`."""
    described = {
        "format": FORMAT,
        "casadi": casadi.__version__,
        "platform": dataclasses.asdict(planner.params),
        "settings": planner.settings.as_dict(),
        "ipopt": {
            part: {name: str(value) for name, value in options.items()}
            for part, options in {
                "common": IPOPT_OPTIONS,
                **STAGES,
                "warm": WARM_START_OPTIONS,
                "planner": planner.ipopt_options,
            }.items()
        },
        "goal": np.asarray(goal, dtype=float).tolist(),
        "grid": dataclasses.asdict(grid),
        "dtype": np.dtype(dtype).name,
    }
    text = json.dumps(described, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def build_table(
    planner: Planner,
    goal: np.ndarray,
    grid: Grid,
    dtype: Any = STORAGE,
    progress: Callable[[int, int], None] | None = None,
) -> WarmStartTable:
    """Both stages at every point of `grid`, a start at rest with the goal's wheel
    speed, to `goal` (7,), as a plan without a table solves them (see the module);
    `progress` is called with (points done, points) after each."""
    started = time.perf_counter()
    goal = np.asarray(goal, dtype=float)
    rest = rest_of(goal)
    answers: dict[int, WarmStart] = {}
    for index, pose in enumerate(grid.points()):
        answer = planner.optimum(np.concatenate([pose, rest]), goal)
        if answer is not None:
            min_time, effort = answer
            answers[index] = WarmStart(index, grid.pose(index), *min_time, effort)
        if progress is not None:
            progress(index + 1, grid.size)
    solved = np.zeros(grid.size, dtype=bool)
    solved[list(answers)] = True
    rows = [answers[index] for index in sorted(answers)]

    parts = [[row.x, row.lam_x, row.lam_g, *row.effort] for row in rows]
    arrays = {
        name: np.array([part[column] for part in parts], dtype=dtype)
        for column, name in enumerate(ENTRY_ARRAYS)
    }
    return WarmStartTable(
        key=table_key(planner, goal, grid, dtype),
        goal=goal,
        grid=grid,
        rest=rest,
        solved=solved,
        **arrays,
        build_s=time.perf_counter() - started,
    )


def cached_table(
    planner: Planner,
    goal: np.ndarray,
    grid: Grid,
    folder: str | Path | None = None,
    dtype: Any = STORAGE,
    progress: Callable[[int, int], None] | None = None,
) -> WarmStartTable:
    """The table of (planner, goal, grid) from `folder` (default `cache_folder`), built
    by `build_table` and saved there first if it is not there (`table_path`)."""
    goal = np.asarray(goal, dtype=float)
    key = table_key(planner, goal, grid, dtype)
    path = table_path(key, folder)
    if path.exists():
        return WarmStartTable.load(path, key)
    table = build_table(planner, goal, grid, dtype, progress)
    table.save(path.parent)
    return table
