"""The hardware subcommands of ``ff-gym``: ``emulate``, ``deploy``, ``excite``, ``replay``,
``identify`` and ``make-test-certs``.

Registered through the ``ff_gym.commands`` entry-point group (see `baselines.commands.cli`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

POSE_METAVAR = ("X_M", "Y_M", "YAW_RAD")


def _emulate(args: argparse.Namespace) -> None:
    from hardware.emulator import run_from_arguments

    run_from_arguments(args)


def _deploy(args: argparse.Namespace) -> None:
    from baselines.commands.options import print_json
    from hardware.deploy import exit_line, run_deploy

    check_poses(args)

    summary, status = run_deploy(args)
    print_json(summary)
    line = exit_line(summary, status, args.out)
    if line is not None:
        print(line, file=sys.stderr)
    raise SystemExit(status)


def check_poses(args: argparse.Namespace) -> None:
    """A usage error (exit 2, one line, nothing started or written) for a --start or
    --goal off the platform file's floor, or a --config beside a lab's --target."""
    from ff_gym.env import check_on_floor, floor_fence
    from ff_gym.params import load_platform

    if args.config is not None and args.target not in ("emulator", "sim"):
        args.parser.error("--config goes with --target emulator (a lab's link TOML is --target)")
    fence = floor_fence(load_platform(args.platform))
    for name in ("start", "goal"):
        try:
            check_on_floor(getattr(args, name), fence, f"--{name}")
        except ValueError as error:
            args.parser.error(str(error))


def register(commands: Any) -> None:
    """Add ``emulate`` and ``deploy`` to the ``ff-gym`` subparsers."""
    from baselines.commands.options import add_stack_arguments
    from ff_gym.arguments import add_floor_arguments, out_dir, platform_file
    from hardware.deploy import positive_seconds
    from hardware.emulator import build_parser

    emulate = commands.add_parser(
        "emulate",
        help="the platform emulator behind the lab's topics (real time)",
        epilog="example: ff-gym emulate --listen-port 7447 --floor tilted --seed 1",
    )
    build_parser(emulate)
    emulate.set_defaults(func=_emulate)

    deploy = commands.add_parser(
        "deploy",
        help="run a policy on the hardware env",
        epilog="example: ff-gym deploy --target emulator --policy reference --start 0.3 0.2 0",
    )
    deploy.add_argument(
        "--policy",
        default="reference",
        help="reference, reference:mpc, a shipped agent's name (ppo-goal) or an agent DIR",
    )
    deploy.add_argument(
        "--target", default="emulator", help="'emulator' or the lab's link CONFIG (TOML)"
    )
    deploy.add_argument(
        "--config",
        type=platform_file,
        default=None,
        metavar="FILE",
        help="with --target emulator: the rehearsal's link TOML (topics, QoS, safety bounds; "
        "default: the lab's)",
    )
    deploy.add_argument(
        "--platform", type=platform_file, default=None, help="platform TOML (default: REACSA's)"
    )
    for name, default, text in (
        (
            "--start",
            (0.3, 0.2, 0.0),
            "where the platform starts (checked; the emulator starts there)",
        ),
        ("--goal", (0.0, 0.0, 0.0), "the goal pose, at rest"),
    ):
        deploy.add_argument(
            name, type=float, nargs=3, default=default, metavar=POSE_METAVAR, help=text
        )
    add_floor_arguments(deploy)
    deploy.set_defaults(floor="flat")
    deploy.add_argument(
        "--emulator-platform",
        type=platform_file,
        default=None,
        help="the platform the emulator emulates (--target emulator; default: --platform): "
        "a hidden truth the policy's --platform file may not match",
    )
    deploy.add_argument(
        "--max-seconds",
        type=positive_seconds,
        default=None,
        help="episode time limit (default: the task's, 150 s to reach a goal)",
    )
    deploy.add_argument("--dry-run", action="store_true", help="never open a valve")
    add_stack_arguments(deploy, thrust_spread=False)
    deploy.add_argument(
        "--out",
        type=out_dir,
        default=Path("out") / "deploy",
        help="folder for summary.json, trace.npz and the MCAP log",
    )
    deploy.set_defaults(func=_deploy, parser=deploy)
    _register_excite(commands)
    from hardware.logs.sysid import register as register_log_commands

    register_log_commands(commands)
    _register_make_test_certs(commands)


def _excite(args: argparse.Namespace) -> None:
    from hardware.excite import print_result, run_excite

    print_result(*run_excite(args), args.out)


def _register_excite(commands: Any) -> None:
    """Add ``excite`` (hardware.excite) to the ``ff-gym`` subparsers."""
    from hardware.excite import add_arguments

    excite = commands.add_parser(
        "excite",
        help="the identification maneuver, logged to MCAP (sim, emulator or the lab)",
        epilog="example: ff-gym excite --target sim --floor tilted --duration-s 600 "
        "--out out/excite",
    )
    add_arguments(excite)
    excite.set_defaults(func=_excite, parser=excite)


def _make_test_certs(args: argparse.Namespace) -> None:
    from hardware.link.security import run_from_arguments

    run_from_arguments(args)


def _register_make_test_certs(commands: Any) -> None:
    """Add ``make-test-certs`` (hardware.link.security) to the ``ff-gym`` subparsers."""
    from hardware.link.security import build_parser

    make_certs = commands.add_parser(
        "make-test-certs",
        help="TEST certificates and router rules for the link's security",
        epilog="example: ff-gym make-test-certs out/certs",
    )
    build_parser(make_certs)
    make_certs.set_defaults(func=_make_test_certs)
