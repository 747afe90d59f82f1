"""Closing at interpreter exit, before Python waits for its threads.

zenoh runs a subscriber's Python callbacks on a non-daemon thread that ends only when the
subscriber's session closes, and the interpreter joins such threads before it runs `atexit`:
a link left open would hold the process's exit forever, and the valves' closing command
registered with `atexit` would never go out. So what must close at exit (a link, the link
plant, a flight log) registers its ``close`` here. `close_at_exit` closes run newest first
(the plant before the link and the log it opened), from `threading`'s exit hook (before the
join) or, for an exit that skips the join (``os._exit`` after `atexit._run_exitfuncs`, the
``ff-gym`` entry's exit on an interrupt), from `atexit`; each runs once.
"""

from __future__ import annotations

import atexit
import sys
import threading
from collections.abc import Callable

_closes: list[Callable[[], object]] = []


def close_at_exit(close: Callable[[], object]) -> None:
    """Run `close` at exit unless `forget_at_exit(close)` came first."""
    _closes.append(close)


def forget_at_exit(close: Callable[[], object]) -> None:
    """Drop `close` (a bound method compares equal to itself) from the exit's closes."""
    while close in _closes:
        _closes.remove(close)


def _close_all() -> None:
    while _closes:
        close = _closes.pop()
        try:
            close()
        except Exception as error:  # one line each; the other closes still run
            print(f"closing at exit: {type(error).__name__}: {error}", file=sys.stderr)


threading._register_atexit(_close_all)  # the hook concurrent.futures uses, before the join
atexit.register(_close_all)
