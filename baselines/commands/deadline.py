"""A deadline for Ctrl-C and SIGTERM, for a main thread held in one long C++ call.

Python runs its signal handlers in the main thread, between two bytecodes. A command whose
main thread is inside one long call into C++ when the signal comes (CasADi building an
IPOPT solver, about a second; Ray waiting for its node to start) runs nothing until the
call returns, and so cannot end. `signal_deadline` watches from a thread of its own
(Python's wakeup file descriptor tells it of each signal): when a SIGINT or SIGTERM came
and, `GRACE_S` later, the main thread is still at the same instruction of the same frame
(it has run no Python since), the watcher ends the command itself: the line the command
would print (``ff-gym CMD: interrupted``, or ``terminated``), its child processes ended
(SIGTERM, then SIGKILL after `CHILDREN_GRACE_S`), exit 130 (SIGINT) or 143 (SIGTERM).

What it cuts short ran no Python since the signal, so it wrote nothing of the command's
files since; it runs no exit handler (they could run beside the C++ call): on the real
platform the valve driver's deadman closes the valves when commands stop. Where the main
thread moves, the command's own handling goes on and the watcher stands down.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

GRACE_S = 0.6  # how long the main thread may sit in one call after a signal
CHILDREN_GRACE_S = 0.15  # child processes get this long after SIGTERM, then SIGKILL
_SAMPLE_S = 0.02  # how often the watcher looks at the main thread
STATUS = {signal.SIGINT: (130, "interrupted"), signal.SIGTERM: (143, "terminated")}


@contextlib.contextmanager
def signal_deadline(command: str) -> Iterator[None]:
    """Within: a SIGINT or SIGTERM that finds the main thread held in one call ends the
    process `GRACE_S` later (module docstring). Only in the main thread; elsewhere a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    previous = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    stop = threading.Event()
    watcher = threading.Thread(
        target=_watch, args=(read_fd, stop, command), name="signal-deadline", daemon=True
    )
    watcher.start()
    try:
        yield
    finally:
        signal.set_wakeup_fd(previous)
        stop.set()
        os.write(write_fd, b"\0")  # wakes the watcher to see `stop`
        watcher.join()
        os.close(read_fd)
        os.close(write_fd)


def _watch(read_fd: int, stop: threading.Event, command: str) -> None:
    main = threading.main_thread().ident
    while True:
        received = os.read(read_fd, 64)
        if stop.is_set():
            return
        signums = [signum for signum in received if signum in STATUS]
        if signums and _held(main, stop):
            status, how = STATUS[signal.Signals(signums[0])]
            _end(command, how, status)


def _held(main: int | None, stop: threading.Event) -> bool:
    """Whether the main thread sits at one instruction of one frame for `GRACE_S`."""
    where = _position(main)
    deadline = time.monotonic() + GRACE_S
    while time.monotonic() < deadline:
        if stop.wait(_SAMPLE_S) or _position(main) != where:
            return False
    return where is not None


def _position(main: int | None) -> tuple[int, int] | None:
    frame = sys._current_frames().get(main)  # the one way to see where that thread is
    return None if frame is None else (id(frame), frame.f_lasti)


def _end(command: str, how: str, status: int) -> None:
    """The command's one line, its child processes ended, this process gone."""
    with contextlib.suppress(OSError):
        os.write(sys.stderr.fileno(), f"ff-gym {command}: {how}\n".encode())
    children = _descendants(os.getpid())
    for signum in (signal.SIGTERM, signal.SIGKILL):
        for pid in children:
            with contextlib.suppress(OSError):
                os.kill(pid, signum)
        time.sleep(CHILDREN_GRACE_S if signum == signal.SIGTERM else 0.0)
    os._exit(status)


def _descendants(pid: int) -> list[int]:
    """The processes below `pid` (from ``/proc``; none where there is no ``/proc``)."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # ended as it was read
            continue
        parent = int(stat[stat.rindex(")") + 2 :].split()[1])
        parents.setdefault(parent, []).append(int(entry.name))
    found, frontier = [], [pid]
    while frontier:
        children = [child for parent in frontier for child in parents.get(parent, [])]
        found += children
        frontier = children
    return found
