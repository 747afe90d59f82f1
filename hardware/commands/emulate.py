"""``ff-gym emulate``: the platform emulator process (`hardware.emulator`), whose own entry
declares the options and runs them."""

from __future__ import annotations

from hardware.commands.options import Command
from hardware.emulator import add_arguments, run_from_arguments

COMMAND = Command(
    name="emulate",
    help="the platform emulator behind the lab's topics (real time)",
    example="ff-gym emulate --listen-port 7447 --floor tilted --seed 1",
    add_arguments=add_arguments,
    run=run_from_arguments,
)
