"""The argparse types and the floor options that every ``ff-gym`` command shares (the
simulation commands and the hardware ones alike). Each type raises
`argparse.ArgumentTypeError` with the problem in one line."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
from typing import Any

from ff_gym.floor import HeightmapError
from ff_gym.params import load_platform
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


def platform_file(text: str) -> Path:
    """argparse type: an existing platform file."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{path} is not a file")
    return path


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


def floor_spec(args: argparse.Namespace) -> str | dict[str, Any]:
    """The floor from --floor, --floor-seed, --floor-spacing and --floor-allow-steep; a map
    is loaded and checked against the platform here, before any work (a refusal is one
    line)."""
    if args.floor_seed is not None:
        if args.floor != "random":
            args.parser.error("--floor-seed draws the uneven map; it goes with --floor random")
        return {"seed": args.floor_seed}
    if not isinstance(args.floor, Path):
        if args.floor_spacing is not None or args.floor_allow_steep:
            args.parser.error("--floor-spacing and --floor-allow-steep go with --floor PATH")
        if args.floor == TILTED_FLOOR:
            return {"tilt": list(load_platform(args.platform).floor.tilt)}
        return args.floor
    if args.floor_spacing is None:
        args.parser.error("--floor PATH needs --floor-spacing M (the map's grid spacing)")
    spec = {"path": str(args.floor), "spacing_m": args.floor_spacing}
    if args.floor_allow_steep:
        spec["allow_steep"] = True
    try:
        resolve_floor(spec, load_platform(args.platform), rng=None)
    except HeightmapError as error:  # a map the platform's floor refuses: a usage error
        args.parser.error(str(error))
    return spec
