"""Options and helpers the ff-gym subcommands share: each option declared once here, the
summary printed as strict JSON on stdout, progress bars on stderr."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from tqdm import tqdm

from baselines.control.followers import FOLLOWERS
from baselines.evaluation.episode import DEFAULT_SETS, DEFAULT_TASK
from baselines.evaluation.montecarlo import Scenario, task_env_id, task_success_sets
from baselines.policies.reference import MODULATIONS, StackConfig
from ff_gym.arguments import (
    add_floor_arguments,
    add_platform_argument,
    floor_spec,
    out_dir,
    positive_int,
    seed_int,
)
from ff_gym.files import strict_json
from ff_gym.params import load_platform
from ff_gym.tasks import TASKS
from ff_gym.wrappers import RANDOMIZATION_LEVELS

HEADLINE_SKIP = ("episodes_detail",)


def episodes_progress(total: int, description: str):
    def wrap(iterable: Iterable) -> Iterable:
        return tqdm(iterable, total=total, desc=description, unit="episode", file=sys.stderr)

    return wrap


def steps_progress(description: str):
    def bar(total: int) -> tqdm:
        return tqdm(total=total or None, desc=description, unit="step", file=sys.stderr)

    return bar


def print_json(value: Any) -> None:
    """`value` as strict JSON on stdout (NaN and infinities as null): stdout carries only
    the summary, so ``ff-gym ... | jq`` works; everything else goes to stderr."""
    print(json.dumps(strict_json(value), indent=2, default=str), flush=True)


def print_summary(summary: dict[str, Any], out: Path) -> None:
    print_json({k: v for k, v in summary.items() if k not in HEADLINE_SKIP})
    print(f"summary.json (and any figures) written to {out}/", file=sys.stderr)


def stack_config(args: argparse.Namespace) -> StackConfig:
    """The reference stack from --follower, --disturbance-feedforward, --modulation,
    --floor-feedforward and --warm-starts."""
    feedforward = {"auto": None, "on": True, "off": False}[args.disturbance_feedforward]
    modulation = None if args.modulation == "auto" else args.modulation
    return StackConfig(
        args.follower, feedforward, modulation, args.floor_feedforward, args.warm_starts
    )


def scenario_of(args: argparse.Namespace, **fields: Any) -> Scenario:
    """The `Scenario` of a simulation command: `stack_config`, --thrust-spread, --platform
    and `floor_spec`, then `fields` (e.g. ``policy=``, ``level=``)."""
    return Scenario(
        stack=stack_config(args),
        thrust_spread=args.thrust_spread,
        platform=args.platform,
        floor=floor_spec(args),
        **fields,
    )


def add_stack_arguments(command: argparse.ArgumentParser, thrust_spread: bool = True) -> None:
    """--follower, --disturbance-feedforward, --modulation, --floor-feedforward,
    --warm-starts (`stack_config`) and, unless told not to, --thrust-spread (a simulation
    option)."""
    command.add_argument(
        "--follower",
        choices=tuple(FOLLOWERS),
        default="tvlqr",
        help="; ".join(f"{name}: {entry.description}" for name, entry in FOLLOWERS.items()),
    )
    command.add_argument(
        "--disturbance-feedforward",
        choices=("auto", "on", "off"),
        default="auto",
        help="cancel the estimated floor/valve disturbance (auto: the follower's default, "
        + ", ".join(
            f"{'on' if entry.disturbance_feedforward else 'off'} for {name}"
            for name, entry in FOLLOWERS.items()
        )
        + ")",
    )
    command.add_argument(
        "--modulation",
        choices=("auto", *MODULATIONS),
        default="auto",
        help="valve: per-valve Sigma-Delta (paper); wrench: valves chosen jointly "
        "(auto: the follower's default, "
        + ", ".join(f"{entry.modulation} for {name}" for name, entry in FOLLOWERS.items())
        + ")",
    )
    command.add_argument(
        "--floor-feedforward",
        action="store_true",
        help="cancel the platform file's floor tilt (floor.tilt, e.g. identified) as a known "
        "force; the disturbance feed-forward's estimate supersedes it",
    )
    command.add_argument(
        "--warm-starts",
        default=None,
        metavar="PATH|cached",
        help="start the planner from a warm-start table: a table's file, or 'cached' for the "
        "goal task's table in the cache (build it once with `ff-gym warm-starts`); plans "
        "stay within 0.1%% of the cold ones in t_f* and cost (default: none)",
    )
    if not thrust_spread:
        return
    command.add_argument(
        "--thrust-spread",
        action="store_true",
        help="draw each valve's thrust per episode with the platform's spread (0.7 N)",
    )


def name_value(text: str) -> tuple[str, float]:
    """argparse type: ``NAME=VALUE`` with a float value."""
    name, separator, value = text.partition("=")
    if not separator or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: {value!r} is not a number") from None


MAX_EPISODES = 1_000_000  # about a week of Monte Carlo on two cores


def episode_count(text: str) -> int:
    """argparse type: an episode count in [1, MAX_EPISODES]."""
    value = positive_int(text)
    if value > MAX_EPISODES:
        raise argparse.ArgumentTypeError(
            f"must be at most {MAX_EPISODES:,} (split a larger study into runs), got {value}"
        )
    return value


def add_command(
    commands: Any,
    name: str,
    help_text: str,
    func: Callable[[argparse.Namespace], None],
    default_out: str,
    example: str,
    simulation: bool = True,
) -> argparse.ArgumentParser:
    """A subcommand with --out, --seed, --platform and, for a simulation command, the floor
    and reference-stack options; ``func(args)`` runs it; its help ends with `example`."""
    command = commands.add_parser(
        name, help=help_text, description=help_text, epilog=f"example: {example}"
    )
    command.add_argument(
        "--out", type=out_dir, default=Path("out") / default_out, help="output folder"
    )
    command.add_argument(
        "--seed", type=seed_int, default=0, help="seed of the scenarios (and the floor draws)"
    )
    add_platform_argument(command)
    if simulation:
        add_floor_arguments(command)
        add_stack_arguments(command)
    command.set_defaults(func=func, parser=command)
    return command


def add_workers_argument(command: argparse.ArgumentParser) -> None:
    """--workers: the processes that run episodes."""
    command.add_argument(
        "--workers", type=positive_int, default=None, help="processes (default: CPU count)"
    )


def add_level_argument(
    command: argparse.ArgumentParser, default: int | None, help_text: str
) -> None:
    """--level: a domain-randomization level of `ff_gym.wrappers.RANDOMIZATION_LEVELS`."""
    command.add_argument(
        "--level", type=int, choices=tuple(RANDOMIZATION_LEVELS), default=default, help=help_text
    )


def task_lines() -> list[str]:
    """One line per task of `ff_gym.tasks.TASKS`: its name, its Gymnasium id and its
    success sets (on the default platform)."""
    params = load_platform()
    ids = {name: task_env_id(name) for name in TASKS}
    width, id_width = max(map(len, ids)), max(map(len, ids.values()))
    return [
        f"{name:<{width}}  {env_id:<{id_width}}  success sets: "
        + ", ".join(task_success_sets(name, params))
        for name, env_id in ids.items()
    ]


class ListTasks(argparse.Action):
    """--list-tasks: print `task_lines` on stdout and exit 0."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: Any):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *args: Any) -> None:
        print("\n".join(task_lines()))
        parser.exit(0)


def add_task_arguments(command: argparse.ArgumentParser, list_tasks: bool = False) -> None:
    """--task and --success-sets (`task_fields`) and, if asked, --list-tasks."""
    command.add_argument(
        "--task",
        choices=tuple(TASKS),
        default=None,
        help="the task every episode runs (ff_gym.tasks; default: goal, the paper's Monte "
        "Carlo, judged by the paper's success set alone)",
    )
    command.add_argument(
        "--success-sets",
        nargs="+",
        default=None,
        metavar="SET",
        help="the task's success sets to judge, the first judging the episode (e.g. paper "
        "roboran; default: every set the task has with --task, else paper)",
    )
    if list_tasks:
        command.add_argument(
            "--list-tasks",
            action=ListTasks,
            help="print each task's name, Gymnasium id and success sets, one line each, and exit",
        )


def task_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The `Scenario` fields ``task`` and ``success_sets`` of --task and --success-sets: by
    default every set of the task given, the paper's alone without --task. A set the task
    does not have is a usage error (one line, exit 2)."""
    if args.task is None and args.success_sets is None:  # the paper's Monte Carlo
        return {"task": DEFAULT_TASK, "success_sets": DEFAULT_SETS}
    task = args.task or DEFAULT_TASK
    has = tuple(task_success_sets(task, load_platform(args.platform)))
    if args.success_sets is None:
        return {"task": task, "success_sets": has}
    unknown = [name for name in args.success_sets if name not in has]
    if unknown:
        args.parser.error(
            f"argument --success-sets: the {task} task has no success set {unknown[0]!r}; "
            f"it has {', '.join(has)}"
        )
    if len(set(args.success_sets)) < len(args.success_sets):
        args.parser.error(f"argument --success-sets: names a set twice: {args.success_sets}")
    return {"task": task, "success_sets": tuple(args.success_sets)}


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Help with each option's default, unless it has none or its text already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        no_default = action.default is None or action.default is False
        if no_default or action.default == argparse.SUPPRESS or "default" in text:
            return text
        if action.option_strings and action.nargs != 0:
            return f"{text} (default: %(default)s)".lstrip()
        return text
