"""What the hardware commands share: the `Command` each command module declares, the poses
checked on the floor, the seconds type, and how a run's summary and failure are printed."""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from baselines.commands.options import print_json
from ff_gym.env import check_on_floor, floor_fence
from ff_gym.params import ParameterError, PlatformParams
from hardware.deploy import exit_line
from hardware.link.config import load_link_config
from hardware.link.identity import check_before_start
from hardware.rehearsal import RehearsalIdentities, rehearsal_identities

POSE_METAVAR = ("X_M", "Y_M", "YAW_RAD")
LINK_TARGETS = ("emulator", "sim")  # the targets --config goes with; any other is a lab's TOML


@dataclass(frozen=True)
class Command:
    """One ``ff-gym`` subcommand: its ``name``, one-line ``help``, the ``example`` that ends
    its ``--help``, ``add_arguments(parser)`` (its options) and ``run(args)``."""

    name: str
    help: str
    example: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], None]

    def register(self, commands: Any) -> None:
        """Add this command to the ``ff-gym`` subparsers `commands`."""
        parser = commands.add_parser(self.name, help=self.help, epilog=f"example: {self.example}")
        self.add_arguments(parser)
        parser.set_defaults(func=self.run, parser=parser)


def positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0."""
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return value


def check_config_beside_target(args: argparse.Namespace) -> None:
    """A usage error for a --config beside a lab's --target (its link TOML is the target)."""
    if args.config is not None and args.target not in LINK_TARGETS:
        args.parser.error("--config goes with --target emulator (a lab's link TOML is --target)")


def check_link_certificates(args: argparse.Namespace, command: str) -> list[str]:
    """The certificates of the link TOML a run uses (--target, or --config with the
    emulator), before anything starts (`hardware.link.identity.check_before_start`: exit 2
    and one line for a fault); a usage error for the emulator with security on (it needs the
    router's identity, the env another). Returns the expiry warnings."""
    link_file = Path(args.target) if args.target not in LINK_TARGETS else args.config
    if link_file is None:
        return []
    try:
        config = load_link_config(link_file)
    except (ParameterError, OSError):
        return []  # the run reports what is wrong with the file, in its summary
    if args.target == "emulator" and config.link.security.enabled:
        args.parser.error(
            f"--config: {link_file} has security on, and the emulator and the env need "
            "identities of their own: run a secured rehearsal with --secure [DIR] instead"
        )
    return check_before_start(command, config)


def add_secure_argument(command: argparse.ArgumentParser) -> None:
    """``--secure [DIR]``: a secured rehearsal against the emulator (`secured_rehearsal`)."""
    command.add_argument(
        "--secure",
        nargs="?",
        const="",
        default=None,
        metavar="DIR",
        help="with --target emulator: the lab's security, each role (router, mocap, platform, "
        "controller) on its own identity: DIR's test-link-<role>.toml as make-test-certs "
        "lays them out, or without DIR fresh TEST identities, removed after",
    )


@contextlib.contextmanager
def secured_rehearsal(
    args: argparse.Namespace, command: str
) -> Iterator[RehearsalIdentities | None]:
    """The identities ``--secure`` names for the block (None without it; fresh ones are
    removed after it): a usage error beside a lab's --target or a --config, or for a DIR
    not laid out as one; every role's certificates checked (`check_before_start`)."""
    if args.secure is None:
        yield None
        return
    if args.target != "emulator":
        args.parser.error("--secure goes with --target emulator (a lab's TOML is its own)")
    if args.config is not None:
        args.parser.error("--secure brings every role's link TOML: drop --config")
    folder = Path(args.secure).expanduser() if args.secure else None
    if folder is not None:
        try:
            RehearsalIdentities.in_folder(folder)
        except ParameterError as error:
            args.parser.error(str(error))
    with rehearsal_identities(folder) as identities:
        for path in identities.files().values():
            check_before_start(command, load_link_config(path))
        yield identities


def check_poses(args: argparse.Namespace, params: PlatformParams, names: tuple[str, ...]) -> None:
    """A usage error (exit 2, one line, nothing started or written) for a pose option of
    `names` (``start``: --start) off the floor of `params`."""
    fence = floor_fence(params)
    for name in names:
        try:
            check_on_floor(getattr(args, name), fence, f"--{name}")
        except ValueError as error:
            args.parser.error(str(error))


def print_run(summary: dict[str, Any], status: int, out: Path, command: str) -> None:
    """The run's summary on stdout; a failed run's one line (`hardware.deploy.exit_line`)
    on stderr, and its exit status."""
    print_json(summary)
    line = exit_line(summary, status, out, command)
    if line is not None:
        print(line, file=sys.stderr)
        raise SystemExit(status)
