"""The suite's exit: once the session has ended, the process must be gone within
`EXIT_GRACE_S`. Past it (a thread nothing joins, a child holding the interpreter), the watchdog
prints where every thread stands and ends the process with status 1, so a run fails in one
minute with the culprit named instead of hanging until CI's own limit."""

import faulthandler
import os
import sys
import threading

EXIT_GRACE_S = 60.0


def _exit_overdue() -> None:
    print(
        f"\npytest: the process did not exit within {EXIT_GRACE_S:.0f} s of the session's end;"
        " its threads:",
        file=sys.stderr,
        flush=True,
    )
    faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
    os._exit(1)


def pytest_unconfigure(config) -> None:
    watchdog = threading.Timer(EXIT_GRACE_S, _exit_overdue)
    watchdog.daemon = True
    watchdog.start()
