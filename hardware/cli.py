"""The hardware subcommands of ``ff-gym``: ``emulate`` and ``deploy``.

Registered through the ``ff_gym.commands`` entry-point group (see `baselines.cli`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def _emulate(args: argparse.Namespace) -> None:
    from hardware.emulator import run_from_arguments

    run_from_arguments(args)


def _deploy(args: argparse.Namespace) -> None:
    from hardware.deploy import run_deploy

    summary = run_deploy(args)
    print(json.dumps(summary, indent=2, default=str))


def register(commands: Any) -> None:
    """Add ``emulate`` and ``deploy`` to the ``ff-gym`` subparsers."""
    from baselines.cli import add_stack_arguments  # deploy runs the reference stack
    from hardware.emulator import build_parser

    emulate = commands.add_parser(
        "emulate", help="the platform emulator behind the lab's topics (real time)"
    )
    build_parser(emulate)
    emulate.set_defaults(func=_emulate)

    deploy = commands.add_parser("deploy", help="run a policy on the hardware env")
    deploy.add_argument("--policy", default="reference", help="'reference' or a model zip PATH")
    deploy.add_argument(
        "--target", default="emulator", help="'emulator' or the lab's link CONFIG (TOML)"
    )
    deploy.add_argument("--start", type=float, nargs=3, default=(0.3, 0.2, 0.0))
    deploy.add_argument("--goal", type=float, nargs=3, default=(0.0, 0.0, 0.0))
    deploy.add_argument("--floor", choices=("random", "flat"), default="flat")
    deploy.add_argument("--dry-run", action="store_true", help="never open a valve")
    add_stack_arguments(deploy, thrust_spread=False)
    deploy.add_argument("--out", type=Path, default=Path("out") / "deploy")
    deploy.set_defaults(func=_deploy)
