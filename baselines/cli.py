"""The ``ff-gym`` command: the paper's experiments from the shell.

Subcommands here: ``demo``, ``stabilize``, ``montecarlo``, ``line``. Each writes PNG
figures and ``summary.json`` to ``--out`` and prints the summary's headline numbers.
Other packages add subcommands through the ``ff_gym.commands`` entry-point group: each
entry point is a function ``register(subparsers)`` that adds its parser and sets
``func`` (the hardware package adds ``emulate`` and ``deploy`` this way, so this module
never imports it and a user without the hardware extra keeps every simulation command).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable, Sequence
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from tqdm import tqdm

from baselines import experiments

HEADLINE_SKIP = ("episodes_detail", "valve_open_time_s", "planned_valve_on_time_s")


def _progress(total: int, description: str):
    def wrap(iterable: Iterable) -> Iterable:
        return tqdm(iterable, total=total, desc=description, unit="episode", file=sys.stderr)

    return wrap


def _print_summary(summary: dict[str, Any], out: Path) -> None:
    headline = {k: v for k, v in summary.items() if k not in HEADLINE_SKIP}
    print(json.dumps(headline, indent=2, default=str))
    print(f"figures and summary.json written to {out}/")


def _demo(args: argparse.Namespace) -> None:
    _print_summary(experiments.run_demo(args.seed, args.out, args.floor), args.out)


def _stabilize(args: argparse.Namespace) -> None:
    _print_summary(experiments.run_stabilize(args.out, args.seed), args.out)


def _montecarlo(args: argparse.Namespace) -> None:
    summary = experiments.run_montecarlo(
        args.episodes,
        args.seed,
        args.out,
        args.floor,
        args.workers,
        progress=_progress(args.episodes, "Monte Carlo"),
    )
    _print_summary(summary, args.out)


def _line(args: argparse.Namespace) -> None:
    summary = experiments.run_line(args.out, args.seed, args.floor)
    _print_summary(summary, args.out)
    print(experiments.on_time_table(summary))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ff-gym", description="Floating-platform experiments with the paper's stack."
    )
    commands = parser.add_subparsers(dest="command", required=True)

    def add(name: str, help_text: str, func, default_out: str, floor: bool = True):
        command = commands.add_parser(name, help=help_text, description=help_text)
        command.add_argument("--out", type=Path, default=Path("out") / default_out)
        command.add_argument("--seed", type=int, default=0)
        if floor:
            command.add_argument("--floor", choices=experiments.FLOORS, default="random")
        command.set_defaults(func=func)
        return command

    add("demo", "plan and follow one random start; the paper's figures", _demo, "demo")
    add(
        "stabilize",
        "the paper's impulse, controlled and uncontrolled, uneven floor",
        _stabilize,
        "stabilize",
        floor=False,
    )
    montecarlo = add(
        "montecarlo", "the paper's Monte Carlo of random starts", _montecarlo, "montecarlo"
    )
    montecarlo.add_argument("--episodes", type=int, default=100)
    montecarlo.add_argument("--workers", type=int, default=None, help="default: CPU count")
    add("line", "the 2.2 m straight line with a 180 deg turn (table III)", _line, "line")
    for plugin in entry_points(group="ff_gym.commands"):
        plugin.load()(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    args.func(args)


if __name__ == "__main__":
    main()
