"""The ``ff-gym`` command: its assembly and its front door.

`build_parser` gathers every subcommand: the simulation commands
(`baselines.commands.simulation`), ``train`` and ``campaign``, then those of other packages
through the ``ff_gym.commands`` entry-point group: each entry point is a function
``register(subparsers)`` that adds its parsers and sets ``func`` (the hardware package adds
its commands this way, so that `baselines` never imports it and a user without the hardware
extra keeps every simulation command). `main` runs one: an error a user can cause is one
line on stderr.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from importlib.metadata import entry_points, version
from pathlib import Path
from typing import Any

from baselines.commands import simulation
from baselines.commands.options import (
    DefaultsHelpFormatter,
    add_command,
    add_level_argument,
    name_value,
    print_json,
)
from baselines.learning.rl import BACKENDS, TrainConfig
from ff_gym.arguments import positive_float, positive_int

PLUGIN_GROUP = "ff_gym.commands"


def _train(args: argparse.Namespace) -> None:
    from baselines.learning.rl import train

    try:
        config = TrainConfig(
            algo=args.algo,
            timesteps=args.timesteps,
            seed=args.seed,
            level=args.level,
            envs=args.envs or 0,
            eval_every_steps=args.eval_every,
            learning_rate=args.learning_rate,
            gamma=args.gamma,
            reward_weights=dict(args.reward_weight),
            success_thresholds=dict(args.success_threshold),
            init_from=str(args.init_from) if args.init_from else None,
            max_wall_s=args.max_minutes * 60.0 if args.max_minutes is not None else None,
            speed_limit_m_s=args.speed_limit,
            platform=None if args.platform is None else str(args.platform),
            backend=args.backend,
            n_steps=args.n_steps,
            batch_size=args.batch_size,
            n_epochs=args.n_epochs,
            history=args.history,
            processes=args.processes,
        )
    except ValueError as error:
        raise SystemExit(f"ff-gym train: {error}") from None
    summary = train(config, args.out)
    print_json(summary)
    print(f"model, normalization, config and logs written to {args.out}/", file=sys.stderr)


def build_parser() -> argparse.ArgumentParser:
    """The ``ff-gym`` parser with every subcommand (a plugin that fails to load is reported
    on stderr; the others stay)."""
    parser = argparse.ArgumentParser(
        prog="ff-gym",
        description="Floating-platform experiments with the paper's stack. Each command "
        "prints its summary as JSON on stdout (progress and notes on stderr).",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version('ff-gym')}")
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of an error, not one line"
    )
    commands = parser.add_subparsers(dest="command", required=True)
    _defaults_in_help(commands)
    simulation.register(commands)
    training = add_command(
        commands,
        "train",
        "train a PPO or SAC agent (needs the rl extra)",
        _train,
        "train",
        "ff-gym train --backend vector --envs 512 --timesteps 3000000 --out out/ppo",
        simulation=False,
    )
    training.add_argument(
        "--algo", choices=("ppo", "sac"), default="ppo", help="stable-baselines3 algorithm"
    )
    training.add_argument(
        "--timesteps",
        type=positive_int,
        default=1_000_000,
        help="decisions to train for (10 per simulated second per env)",
    )
    add_level_argument(
        training,
        0,
        "domain randomization (ff_gym.wrappers.DomainRandomization): 0 nominal; 1 valve "
        "thrust spread and sensor noise; 2 also mass and inertia; 3 also a failed valve",
    )
    training.add_argument(
        "--backend",
        choices=BACKENDS,
        default="pymunk",
        help="pymunk: one env per process; vector: the batched simulator in this process",
    )
    training.add_argument(
        "--envs",
        type=positive_int,
        default=None,
        help="envs stepped at once (default: CPU count with pymunk, 256 with vector)",
    )
    training.add_argument("--n-steps", type=positive_int, default=None, help="PPO rollout per env")
    training.add_argument("--batch-size", type=positive_int, default=None, help="minibatch size")
    training.add_argument("--n-epochs", type=positive_int, default=None, help="PPO epochs")
    training.add_argument(
        "--eval-every",
        type=positive_int,
        default=50_000,
        help="decisions between evaluations on the pymunk env",
    )
    training.add_argument(
        "--learning-rate",
        type=positive_float,
        default=TrainConfig.learning_rate,
        help="the optimizer's learning rate",
    )
    training.add_argument(
        "--gamma", type=float, default=TrainConfig.gamma, help="discount per 0.1 s decision"
    )
    training.add_argument(
        "--reward-weight",
        type=name_value,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a RewardWeights field, e.g. propellant_per_valve_s=0.3 (repeatable)",
    )
    training.add_argument(
        "--success-threshold",
        type=name_value,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a SuccessThresholds field while training, e.g. position_m=0.035 "
        "(repeatable; evaluation keeps the paper's set)",
    )
    training.add_argument(
        "--init-from", type=Path, default=None, help="continue training this saved agent DIR"
    )
    training.add_argument(
        "--max-minutes",
        type=float,
        default=None,
        help="wall-time budget: stop early (and save) once the run has taken this long",
    )
    training.add_argument(
        "--speed-limit",
        type=float,
        default=None,
        metavar="M_PER_S",
        help="shield the valves: none may push the estimated speed past this (m/s)",
    )
    training.add_argument(
        "--history",
        type=int,
        default=0,
        metavar="DECISIONS",
        help="past decisions (observations and commands) the agent sees besides the current "
        "one; a continued agent needs its own (default 0)",
    )
    training.add_argument(
        "--processes",
        type=positive_int,
        default=1,
        help="PPO on the vector backend: split the envs over this many processes, "
        "gradients averaged every minibatch (default 1)",
    )
    for plugin in entry_points(group=PLUGIN_GROUP):
        try:
            plugin.load()(commands)
        except Exception as error:  # a broken plugin must not take the simulation commands
            print(
                f"ff-gym: subcommands of {plugin.name!r} ({plugin.value}) are unavailable: "
                f"{type(error).__name__}: {error}",
                file=sys.stderr,
            )
    return parser


def _defaults_in_help(commands: Any) -> None:
    """Every subcommand's ``--help`` (plugins' too) shows each option's default and a
    description (its one-line help unless it has its own)."""
    add_parser = commands.add_parser

    def add_with_defaults(name: str, *args: Any, **kwargs: Any) -> argparse.ArgumentParser:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        kwargs.setdefault("description", kwargs.get("help"))
        return add_parser(name, *args, **kwargs)

    commands.add_parser = add_with_defaults


def main(argv: Sequence[str] | None = None) -> None:
    """Run a subcommand. An error a user can cause ends in one line on stderr naming it
    (exit 1; argparse's usage errors exit 2), Ctrl-C in one line (exit 130); ``--debug``
    shows the traceback instead."""
    args = build_parser().parse_args(argv)
    formatwarning = warnings.formatwarning
    if not args.debug:  # a warning is one line too: "ff-gym CMD: warning: ..."
        warnings.formatwarning = lambda message, *_: f"ff-gym {args.command}: warning: {message}\n"
    try:
        args.func(args)
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(f"ff-gym {args.command}: interrupted", file=sys.stderr)
        raise SystemExit(130) from None
    except Exception as error:
        if args.debug:
            raise
        print(
            f"ff-gym {args.command}: {type(error).__name__}: {error} (--debug shows where)",
            file=sys.stderr,
        )
        raise SystemExit(1) from None
    finally:
        warnings.formatwarning = formatwarning  # main() may run again in this process


if __name__ == "__main__":
    main()
