"""The ``train`` subcommand: its options as a `TrainConfig`, trained by
`baselines.learning.train.train` into ``--out``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from baselines.commands.options import (
    add_command,
    add_level_argument,
    name_value,
    out_dir,
    print_json,
)
from baselines.evaluation.montecarlo import TASK_ENV_IDS
from baselines.learning.agent import parent_directory
from baselines.learning.algorithms import ALGORITHMS
from baselines.learning.config import BACKENDS, VECTOR_ENVS, TrainConfig
from baselines.learning.replay import replay, run_directory
from baselines.learning.train import train
from ff_gym import TASK_IDS
from ff_gym.arguments import positive_float, positive_int


def _train(args: argparse.Namespace) -> None:
    try:
        config = TrainConfig(
            algo=args.algo,
            env_id=TASK_ENV_IDS[args.task],
            timesteps=args.timesteps,
            seed=args.seed,
            level=args.level,
            envs=args.envs or 0,
            eval_every_steps=args.eval_every,
            learning_rate=args.learning_rate,
            gamma=args.gamma,
            reward_weights=dict(args.reward_weight),
            success_thresholds=dict(args.success_threshold),
            success_hold_s=args.hold_s,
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


def _retrain(args: argparse.Namespace) -> None:
    try:
        directory = parent_directory(args.agent, Path.cwd())
        summaries = replay(directory, args.out)
    except (ValueError, FileNotFoundError) as error:
        raise SystemExit(f"ff-gym retrain: {error}") from None
    print_json([{"run": n, "wall_s": s["wall_s"]} for n, s in enumerate(summaries, 1)])
    print(f"the agent: {run_directory(args.out, len(summaries))}/", file=sys.stderr)


def register(commands: Any) -> None:
    """Add ``train`` (defaults: `TrainConfig`'s) and ``retrain`` to the ``ff-gym`` subparsers."""
    labels = " or ".join(algorithm.label for algorithm in ALGORITHMS.values())
    splits = " or ".join(
        algorithm.label for algorithm in ALGORITHMS.values() if algorithm.data_parallel
    )
    training = add_command(
        commands,
        "train",
        f"train a {labels} agent (needs the rl extra)",
        _train,
        "train",
        "ff-gym train --backend vector --envs 512 --timesteps 3000000 --out out/ppo",
        simulation=False,
    )
    training.add_argument(
        "--algo",
        choices=tuple(ALGORITHMS),
        default=TrainConfig.algo,
        help="stable-baselines3 algorithm",
    )
    training.add_argument(
        "--task",
        choices=tuple(TASK_ENV_IDS),
        default=TASK_IDS[TrainConfig.env_id],
        help="the task trained on (ff_gym.tasks; ff-gym evaluate --list-tasks)",
    )
    training.add_argument(
        "--timesteps",
        type=positive_int,
        default=TrainConfig.timesteps,
        help="decisions to train for (10 per simulated second per env)",
    )
    add_level_argument(
        training,
        TrainConfig.level,
        "domain randomization (ff_gym.wrappers.DomainRandomization): 0 nominal; 1 valve "
        "thrust spread and sensor noise; 2 also mass and inertia; 3 also a failed valve",
    )
    training.add_argument(
        "--backend",
        choices=BACKENDS,
        default=TrainConfig.backend,
        help="pymunk: one env per process; vector: the batched simulator in this process",
    )
    training.add_argument(
        "--envs",
        type=positive_int,
        default=None,
        help=f"envs stepped at once (default: CPU count with pymunk, {VECTOR_ENVS} with vector)",
    )
    training.add_argument("--n-steps", type=positive_int, default=None, help="PPO rollout per env")
    training.add_argument("--batch-size", type=positive_int, default=None, help="minibatch size")
    training.add_argument("--n-epochs", type=positive_int, default=None, help="PPO epochs")
    training.add_argument(
        "--eval-every",
        type=positive_int,
        default=TrainConfig.eval_every_steps,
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
        "--hold-s",
        type=float,
        default=TrainConfig.success_hold_s,
        metavar="S",
        help="keep each training episode running S seconds after it first enters the "
        "training success set, then end it (default 0: it ends on entering)",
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
        default=TrainConfig.history,
        metavar="DECISIONS",
        help="past decisions (observations and commands) the agent sees besides the current "
        "one; a continued agent needs its own (default 0)",
    )
    training.add_argument(
        "--processes",
        type=positive_int,
        default=TrainConfig.processes,
        help=f"{splits} on the vector backend: split the envs over this many processes, "
        "gradients averaged every minibatch (default 1)",
    )
    retraining = commands.add_parser(
        "retrain",
        help="train an agent's recipe again: every run of its lineage (needs the rl extra)",
        description="train every run of a saved agent's lineage again, first to last, into "
        "OUT/run1 ... OUT/runK (each continuing the one before, each for the decisions its "
        "record says it trained); the last run's folder is the agent",
        epilog="example: ff-gym retrain ppo-goal --out out/ppo-goal",
    )
    retraining.add_argument("agent", help="a shipped agent's name or an agent's DIR")
    retraining.add_argument(
        "--out", type=out_dir, default=Path("out") / "retrain", help="output folder"
    )
    retraining.set_defaults(func=_retrain, parser=retraining)
