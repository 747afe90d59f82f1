"""The Ctrl-C deadline: a process whose main thread sits in one call that runs no signal
handler is ended by the watcher, its children with it; one that handles the signal is
left to do so. Real processes and real signals; the held call is libc's sleep with the
signals blocked in the main thread (as in a long C++ call, no Python handler runs there)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from baselines.commands import deadline

ROOT = Path(__file__).resolve().parents[3]
HELD = """
import ctypes, signal, subprocess, sys
from baselines.commands.deadline import signal_deadline
signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # a handler, as the command's
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
with signal_deadline("held"):
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    print(child.pid, flush=True)
    ctypes.CDLL(None).sleep(30)
print("the call returned", flush=True)
"""
HANDLING = """
import time
from baselines.commands.deadline import signal_deadline
with signal_deadline("handling"):
    try:
        print("ready", flush=True)
        while True:
            sum(range(1000))
    except KeyboardInterrupt:
        time.sleep(1.5)  # its own ending takes longer than the grace: not cut short
        print("handled", flush=True)
"""

DROPPED = """
import time, weakref
from baselines.commands.deadline import signal_deadline
class Thing:
    pass
def dropped(_ref):
    raise KeyboardInterrupt  # as a Ctrl-C landing in a weakref callback: Python drops it
with signal_deadline("dropped"):
    try:
        thing = Thing()
        ref = weakref.ref(thing, dropped)
        del thing
        print("dropped", flush=True)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            sum(range(100))
        print("ran on", flush=True)
    except KeyboardInterrupt:
        print("delivered again", flush=True)
"""


def _start(code: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", code],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def _running(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


@pytest.mark.parametrize(
    ("signum", "status", "how"), [(2, 130, "interrupted"), (15, 143, "terminated")]
)
def test_a_signal_that_finds_the_main_thread_held_ends_the_process_and_its_children(
    signum, status, how
):
    process = _start(HELD)
    child = int(process.stdout.readline())
    time.sleep(0.2)
    process.send_signal(signum)
    out, err = process.communicate(timeout=10)
    assert process.returncode == status, err
    assert err.strip().splitlines()[-1] == f"ff-gym held: {how}"
    assert "the call returned" not in out  # ended, not waited for
    assert not _running(child)


def test_a_main_thread_that_handles_the_signal_is_left_to_end_on_its_own():
    process = _start(HANDLING)
    assert process.stdout.readline().strip() == "ready"
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=10)
    assert process.returncode == 0 and out.strip() == "handled", err
    assert "interrupted" not in err


def test_a_ctrl_c_that_python_dropped_is_delivered_again():
    process = _start(DROPPED)
    out, err = process.communicate(timeout=20)
    assert out.split() == ["dropped", "delivered", "again"], err
    assert "Exception ignored" in err  # Python's own report of the drop stays


def test_outside_the_main_thread_it_watches_nothing():
    import threading

    seen = []
    worker = threading.Thread(target=lambda: seen.append(_enter_and_leave()))
    worker.start()
    worker.join()
    assert seen == [True] and signal.set_wakeup_fd(-1) == -1


def _enter_and_leave() -> bool:
    with deadline.signal_deadline("worker"):
        return not any(t.name == "signal-deadline" for t in __import__("threading").enumerate())


@pytest.mark.parametrize("signalled", [True, False])
def test_an_error_after_a_signal_ends_the_command_as_the_signal_does(
    signalled, monkeypatch, capsys
):
    """A command whose children a Ctrl-C ended fails on them (a pipe reset) before its own
    KeyboardInterrupt: that is an interruption (130), not an error (1)."""
    from baselines.commands import cli, simulation

    def command(_args):
        signal.signal(signal.SIGINT, lambda *_: None)  # the command's own handler: no raise
        if signalled:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        raise ConnectionResetError("[Errno 104] Connection reset by peer")

    previous = signal.getsignal(signal.SIGINT)
    monkeypatch.setattr(simulation, "_stabilize", command)
    try:
        with pytest.raises(SystemExit) as ended:
            cli.main(["stabilize"])
    finally:
        signal.signal(signal.SIGINT, previous)
    stderr = capsys.readouterr().err.strip().splitlines()
    if signalled:
        assert (ended.value.code, stderr) == (130, ["ff-gym stabilize: interrupted"])
    else:
        assert ended.value.code == 1 and "ConnectionResetError" in stderr[-1]
