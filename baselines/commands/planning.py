"""The ``warm-starts`` subcommand: build (once) the planner's table of solved problems (both
stages) for the goal task (`baselines.planning.warm_start`) and report where it is, its
size and how long its build took."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from baselines.commands.options import print_json
from baselines.planning.planner import PlannerSettings, TrajectoryPlanner
from baselines.planning.warm_start import (
    GRID_STEP,
    STORAGE,
    Grid,
    cache_folder,
    cached_table,
    table_key,
    table_path,
)
from ff_gym.arguments import add_platform_argument
from ff_gym.params import load_platform


def register(commands: Any) -> None:
    """Add ``warm-starts`` to the ``ff-gym`` subparsers."""
    command = commands.add_parser(
        "warm-starts",
        help="build the planner's warm-start table for the goal task (starts at rest in the "
        "floor's start box, goal the origin), or find it already built",
        epilog="example: ff-gym warm-starts --step 0.5 0.25 0.5",
    )
    add_platform_argument(command)
    command.add_argument(
        "--folder",
        type=Path,
        default=None,
        help=f"the tables' folder (default: {cache_folder()}, under $XDG_CACHE_HOME)",
    )
    command.add_argument(
        "--step",
        type=float,
        nargs=3,
        default=list(GRID_STEP),
        metavar=("X", "Y", "YAW"),
        help="the grid's spacing (m, m, rad)",
    )
    command.set_defaults(func=_warm_starts)


def _warm_starts(args: argparse.Namespace) -> None:
    params = load_platform(args.platform)
    planner = TrajectoryPlanner(params, PlannerSettings())
    goal = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, params.wheel.start_speed_rad_s])
    grid = Grid.for_floor(params.floor, tuple(args.step))
    path = table_path(table_key(planner, goal, grid, STORAGE), args.folder)
    found = path.exists()

    def progress(done: int, total: int) -> None:
        if done % 100 == 0 or done == total:
            print(f"{done}/{total} grid points solved", file=sys.stderr, flush=True)

    table = cached_table(planner, goal, grid, args.folder, STORAGE, progress)
    print_json(
        {
            "path": str(path),
            "found": found,
            "build_s": table.build_s,
            "size_bytes": path.stat().st_size,
            "grid_counts": list(grid.counts),
            "grid_step": list(grid.step),
            "entries": grid.size - table.unsolved,
            "unsolved": table.unsolved,
            "key": table.key,
        }
    )
