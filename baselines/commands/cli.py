"""The ``ff-gym`` command: its assembly and its front door.

`build_parser` gathers every subcommand: the simulation commands
(`baselines.commands.simulation`), ``train``, ``campaign`` and ``warm-starts``, then those
of other packages through the ``ff_gym.commands`` entry-point group: each entry point is a
function ``register(subparsers)`` that adds its parsers and sets ``func`` (the hardware
package adds its commands this way, so that `baselines` never imports it and a user
without the hardware extra keeps every simulation command). `main` runs one: an error a
user can cause is one line on stderr.
"""

from __future__ import annotations

import argparse
import atexit
import os
import signal
import sys
import warnings
from collections.abc import Sequence
from importlib.metadata import entry_points, version
from typing import Any

from baselines.commands.deadline import signal_deadline

PLUGIN_GROUP = "ff_gym.commands"
INTERRUPTED = (130, 143)  # the exit statuses of Ctrl-C and SIGTERM


def build_parser() -> argparse.ArgumentParser:
    """The ``ff-gym`` parser with every subcommand (a plugin that fails to load is reported
    on stderr; the others stay)."""
    # The commands' modules load here, not with this module, so that a Ctrl-C while they
    # load (seconds: torch, CasADi, cvxpy) reaches `main`'s one-line ending.
    from baselines.commands import campaign, learning, planning, simulation
    from baselines.commands.options import DefaultsHelpFormatter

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
    _defaults_in_help(commands, DefaultsHelpFormatter)
    simulation.register(commands)
    learning.register(commands)
    campaign.register(commands)
    planning.register(commands)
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


def _defaults_in_help(commands: Any, formatter: type[argparse.HelpFormatter]) -> None:
    """Every subcommand's ``--help`` (plugins' too) shows each option's default (with
    `formatter`) and a description (its one-line help unless it has its own)."""
    add_parser = commands.add_parser

    def add_with_defaults(name: str, *args: Any, **kwargs: Any) -> argparse.ArgumentParser:
        kwargs.setdefault("formatter_class", formatter)
        kwargs.setdefault("description", kwargs.get("help"))
        return add_parser(name, *args, **kwargs)

    commands.add_parser = add_with_defaults


def main(argv: Sequence[str] | None = None) -> None:
    """Run a subcommand. An error a user can cause ends in one line on stderr naming it
    (exit 1; argparse's usage errors exit 2), Ctrl-C in one line (exit 130), SIGTERM the
    same way as Ctrl-C (what finished kept, marked incomplete) in one line (exit 143);
    ``--debug`` shows the traceback instead. A signal that finds the command held in one
    long C++ call ends it within `baselines.commands.deadline.GRACE_S` all the same, and an
    error after a signal (a child the signal ended) ends it as the signal does."""
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:  # Ctrl-C while the commands' modules load
        print("ff-gym: interrupted", file=sys.stderr)
        raise SystemExit(130) from None
    formatwarning = warnings.formatwarning
    if not args.debug:  # a warning is one line too: "ff-gym CMD: warning: ..."
        warnings.formatwarning = lambda message, *_: f"ff-gym {args.command}: warning: {message}\n"
    terminated: list[int] = []

    def terminate(signum: int, _frame: object) -> None:
        terminated.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        with signal_deadline(args.command) as watch:  # a signal while held in one C++ call
            try:
                args.func(args)
            except Exception:
                signum = None if watch is None else watch.signal_seen()
                if signum is None:
                    raise
                if signum == signal.SIGTERM:
                    terminated.append(signum)
                raise KeyboardInterrupt from None  # an error the signal caused: its end
    except KeyboardInterrupt:
        if args.debug:
            raise
        how, status = ("terminated", 143) if terminated else ("interrupted", 130)
        print(f"ff-gym {args.command}: {how}", file=sys.stderr)
        raise SystemExit(status) from None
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
        signal.signal(signal.SIGTERM, previous)


def entry() -> None:
    """``ff-gym``'s process entry: `main`, then Ctrl-C and SIGTERM ignored while the process
    ends (its files flushed, its exit handlers run: valves closed, logs completed), so that
    a signal arriving as a command ends cannot cut that short. An interrupted command ends
    at once after its exit handlers: the interpreter's teardown of torch's, CasADi's and
    Ray's modules (up to a second) is skipped, since nothing is left to write."""
    status: Any = 0
    try:
        main()
    except SystemExit as done:
        status = done.code
        raise
    finally:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)
        if status in INTERRUPTED:
            atexit._run_exitfuncs()  # the handlers a normal exit runs
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)


if __name__ == "__main__":
    entry()
