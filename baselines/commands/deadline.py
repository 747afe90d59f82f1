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

An error that ends the command after a signal came (a child process the terminal's Ctrl-C
ended, a pipe to it reset) is the signal's doing: `_Watch.signal_seen` tells the command's
runner which signal came, so that it ends as interrupted, not as failed.

Python also drops a KeyboardInterrupt raised where an exception cannot propagate (a weakref
callback or a finalizer run by the garbage collector, a C library's callback): it prints
"Exception ignored ..." and the command runs on. Within `signal_deadline` such a
KeyboardInterrupt is delivered again (`_thread.interrupt_main`, from the watcher, once the
main thread has left that place), so it ends the command as any Ctrl-C does.
"""

from __future__ import annotations

import _thread
import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

GRACE_S = 0.5  # how long the main thread may sit in one call after a signal
CHILDREN_GRACE_S = 0.15  # child processes get this long after SIGTERM, then SIGKILL
_SAMPLE_S = 0.02  # how often the watcher looks at the main thread
_REDELIVER = 0xFF  # the byte that asks the watcher to deliver a dropped Ctrl-C again
SIGNAL_SEEN_S = 0.05  # how long an error waits for the watcher to tell of a signal
STATUS = {signal.SIGINT: (130, "interrupted"), signal.SIGTERM: (143, "terminated")}


@contextlib.contextmanager
def signal_deadline(command: str) -> Iterator[_Watch | None]:
    """Within: a SIGINT or SIGTERM that finds the main thread held in one call ends the
    process `GRACE_S` later, and a dropped KeyboardInterrupt is delivered again (module
    docstring); yields the watcher (`_Watch.signal_seen`). Only in the main thread;
    elsewhere a no-op that yields None."""
    if threading.current_thread() is not threading.main_thread():
        yield None
        return
    watch = _Watch(command)
    handlers = {signum: signal.getsignal(signum) for signum in STATUS}
    for signum, handler in handlers.items():
        if callable(handler):  # the command's Python handler, counted when it runs
            signal.signal(signum, watch.counted(handler))
    previous_fd = signal.set_wakeup_fd(watch.write_fd, warn_on_full_buffer=False)
    hook = sys.unraisablehook
    sys.unraisablehook = watch.redelivering(hook)
    watch.start()
    try:
        yield watch
    finally:
        sys.unraisablehook = hook
        signal.set_wakeup_fd(previous_fd)
        for signum, handler in handlers.items():
            if callable(handler):
                signal.signal(signum, handler)
        watch.close()


class _Watch:
    """The watcher thread, its pipe (the wakeup fd's), and how many signals the main
    thread's handlers have taken."""

    def __init__(self, command: str):
        self.command = command
        self.read_fd, self.write_fd = os.pipe()
        os.set_blocking(self.write_fd, False)
        self.handled = 0  # signals whose Python handler ran (in the main thread)
        self.signalled = 0  # signals the wakeup fd told of
        self.first: int | None = None  # the first of them
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="signal-deadline", daemon=True)

    def start(self) -> None:
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        os.write(self.write_fd, b"\0")  # wakes the watcher to see `stop`
        self.thread.join()
        os.close(self.read_fd)
        os.close(self.write_fd)

    def signal_seen(self, wait_s: float = SIGNAL_SEEN_S) -> int | None:
        """The first SIGINT or SIGTERM that came within, waiting up to `wait_s` for the
        watcher to read it; None if none came."""
        deadline = time.monotonic() + wait_s
        while self.first is None and time.monotonic() < deadline:
            time.sleep(0.005)
        return self.first

    def counted(self, handler: Any) -> Any:
        def handle(signum: int, frame: Any) -> Any:
            self.handled += 1
            return handler(signum, frame)

        return handle

    def redelivering(self, hook: Any) -> Any:
        def report(unraisable: Any) -> None:
            hook(unraisable)  # printed as before
            if isinstance(unraisable.exc_value, KeyboardInterrupt):
                with contextlib.suppress(OSError):
                    os.write(self.write_fd, bytes([_REDELIVER]))

        return report

    def _run(self) -> None:
        main = threading.main_thread().ident
        while True:
            received = os.read(self.read_fd, 64)
            if self.stop.is_set():
                return
            if _REDELIVER in received:
                time.sleep(_SAMPLE_S)  # the main thread leaves the callback that dropped it
                _thread.interrupt_main(signal.SIGINT)
            signums = [signum for signum in received if signum in STATUS]
            if signums and self.first is None:
                self.first = signums[0]
            self.signalled += len(signums)
            if signums and self._held(main):
                status, how = STATUS[signal.Signals(signums[0])]
                _end(self.command, how, status)

    def _held(self, main: int | None) -> bool:
        """Whether the main thread, its handler not run, sits at one instruction of one
        frame for `GRACE_S`."""
        where = _position(main)
        deadline = time.monotonic() + GRACE_S
        while time.monotonic() < deadline:
            if self.stop.wait(_SAMPLE_S) or self.handled >= self.signalled:
                return False
            if _position(main) != where:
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
    if children:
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
