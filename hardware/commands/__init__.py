"""The hardware subcommands of ``ff-gym`` (emulate, deploy, excite, replay, identify,
make-test-certs): argparse at the door, each module declaring its `options.Command`."""

from __future__ import annotations

from typing import Any

from hardware.commands import certificates, deploy, emulate, excite, logs
from hardware.commands.options import Command

COMMANDS: tuple[Command, ...] = (
    emulate.COMMAND,
    deploy.COMMAND,
    excite.COMMAND,
    *logs.COMMANDS,
    certificates.COMMAND,
)


def register(commands: Any) -> None:
    """Add `COMMANDS` to the ``ff-gym`` subparsers (the ``ff_gym.commands`` entry point)."""
    for command in COMMANDS:
        command.register(commands)
