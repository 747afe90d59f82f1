"""The argparse types and the floor options that every ``ff-gym`` command shares (the
simulation commands and the hardware ones alike). Each type raises
`argparse.ArgumentTypeError` with the problem in one line.

The floor options (`add_floor_arguments`) are read into a `FloorOptions`, which renders
them back to a command line for a process that parses them again (the emulator) and turns
them into the floor spec of `ff_gym.simulated_plant.resolve_floor` (`floor_spec`).
"""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ff_gym.params import PlatformParams, load_platform
from ff_gym.simulated_plant import FLOORS, resolve_floor

TILTED_FLOOR = "tilted"  # --floor tilted: a plane with the platform file's floor.tilt


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return value


def seed_int(text: str) -> int:
    """argparse type: a seed, an integer >= 0."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"a seed must be >= 0, got {value}")
    return value


def out_dir(text: str) -> Path:
    """argparse type: a directory to write to (created when missing), checked up front:
    it, or its nearest existing parent, must be a writable directory."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} exists and is not a directory")
    existing = next(p for p in (path, *path.absolute().parents) if p.exists())
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{existing} is not a writable directory")
    return path


def floor_choice(text: str) -> str | Path:
    """argparse type: one of `FLOORS`, ``tilted``, or an existing .npy or .csv
    map file."""
    if text in (*FLOORS, TILTED_FLOOR):
        return text
    path = Path(text)
    if path.suffix not in (".npy", ".csv"):
        raise argparse.ArgumentTypeError(
            f"expected {', '.join(FLOORS)}, {TILTED_FLOOR} or a .npy/.csv map file, got {text!r}"
        )
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{path} is not a file")
    return path


def port_number(text: str) -> int:
    """argparse type: a TCP port, 1..65535."""
    try:
        port = int(text)
    except ValueError:
        port = 0
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port must be an integer in 1..65535, got {text!r}")
    return port


def platform_file(text: str) -> Path:
    """argparse type: an existing platform file."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{path} is not a file")
    return path


def add_platform_argument(command: argparse.ArgumentParser, help_text: str | None = None) -> None:
    """--platform FILE: a platform TOML (default: REACSA's shipped file)."""
    command.add_argument(
        "--platform",
        type=platform_file,
        default=None,
        metavar="FILE",
        help=help_text or "a platform TOML file (default: REACSA, ff_gym/platforms/reacsa.toml)",
    )


def add_body_start_argument(command: argparse.ArgumentParser, help_text: str) -> None:
    """``--body-start X Y YAW VX VY RATE``: a docking task's target placed at this state
    (m, m, rad, m/s, m/s, rad/s) instead of drawn."""
    command.add_argument(
        "--body-start",
        type=float,
        nargs=6,
        default=None,
        metavar=("X_M", "Y_M", "YAW_RAD", "VX_M_S", "VY_M_S", "RATE_RAD_S"),
        help=help_text,
    )


def add_floor_arguments(command: argparse.ArgumentParser) -> None:
    """--floor, --floor-seed, --floor-spacing and --floor-allow-steep (`floor_spec`)."""
    command.add_argument(
        "--floor",
        type=floor_choice,
        default="random",
        metavar="{random,flat,tilted,PATH}",
        help="random: the seeded uneven map; flat; tilted: a plane with the platform file's "
        "floor.tilt; or a measured map, a .npy or .csv of heights in m, rows y, columns x "
        "(docs/floor_maps.md)",
    )
    command.add_argument(
        "--floor-seed",
        type=seed_int,
        default=None,
        metavar="S",
        help="the uneven map drawn from seed S (default: the env's, seed 0): a floor that "
        "training never saw",
    )
    command.add_argument(
        "--floor-spacing",
        type=positive_float,
        default=None,
        metavar="M",
        help="grid spacing of the --floor PATH map, m (required with a PATH)",
    )
    command.add_argument(
        "--floor-allow-steep",
        action="store_true",
        help="accept a --floor PATH map steeper than the platform's floor.max_slope, "
        "with a warning",
    )


@dataclass(frozen=True)
class FloorOptions:
    """The floor as `add_floor_arguments`' options give it, before a platform checks it:
    ``floor`` (one of `FLOORS`, ``tilted`` or a map file), ``seed`` (of the uneven map),
    ``spacing_m`` (of the map file's grid, m) and ``allow_steep``."""

    floor: str | Path = "random"
    seed: int | None = None
    spacing_m: float | None = None
    allow_steep: bool = False

    @property
    def needs_platform(self) -> bool:
        """Whether `spec` needs the platform: a tilt is its floor's, a map is checked on it."""
        return self.floor == TILTED_FLOOR or isinstance(self.floor, Path)

    def argv(self) -> list[str]:
        """These options as a command line, for a process that parses them again."""
        argv = ["--floor", str(self.floor)]
        if self.seed is not None:
            argv += ["--floor-seed", str(self.seed)]
        if self.spacing_m is not None:
            argv += ["--floor-spacing", str(self.spacing_m)]
        if self.allow_steep:
            argv.append("--floor-allow-steep")
        return argv

    def spec(self, params: PlatformParams | None) -> str | dict[str, Any]:
        """The floor spec of `ff_gym.simulated_plant.resolve_floor`, a map loaded and
        checked against `params`' floor (None unless `needs_platform`); ValueError, one
        line, for options that do not go together or a map the floor refuses."""
        if self.seed is not None:
            if self.floor != "random":
                raise ValueError("--floor-seed draws the uneven map; it goes with --floor random")
            return {"seed": self.seed}
        if not isinstance(self.floor, Path):
            if self.spacing_m is not None or self.allow_steep:
                raise ValueError("--floor-spacing and --floor-allow-steep go with --floor PATH")
            if self.floor == TILTED_FLOOR:
                return {"tilt": list(params.floor.tilt)}
            return self.floor
        if self.spacing_m is None:
            raise ValueError("--floor PATH needs --floor-spacing M (the map's grid spacing)")
        spec: dict[str, Any] = {"path": str(self.floor), "spacing_m": self.spacing_m}
        if self.allow_steep:
            spec["allow_steep"] = True
        resolve_floor(spec, params, rng=None)  # HeightmapError: a map the floor refuses
        return spec


def floor_options(args: argparse.Namespace) -> FloorOptions:
    """The `FloorOptions` of --floor, --floor-seed, --floor-spacing and --floor-allow-steep."""
    return FloorOptions(args.floor, args.floor_seed, args.floor_spacing, args.floor_allow_steep)


def floor_spec(
    args: argparse.Namespace, params: PlatformParams | None = None
) -> str | dict[str, Any]:
    """The floor spec of the floor options (`FloorOptions.spec`) on `params` (default:
    ``args.platform``'s, read only when needed), checked here, before any work: options
    that do not go together, or a map the platform refuses, are a usage error (one line)."""
    options = floor_options(args)
    if params is None and options.needs_platform:
        params = load_platform(args.platform)
    try:
        return options.spec(params)
    except ValueError as error:  # a HeightmapError too
        args.parser.error(str(error))
