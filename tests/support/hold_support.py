"""Running a command held by ``FF_GYM_HOLD`` (`ff_gym.hold`) and signalling it
at that point."""

import os
import signal
import subprocess
import threading

HOLD_WAIT_S = 180.0


def wait_for_hold(process: subprocess.Popen, point: str, timeout_s: float = HOLD_WAIT_S) -> str:
    """Read `process`'s stderr (text) until it says it holds at `point`; returns what it read.
    Fails if the process ends, or says nothing of the kind within `timeout_s`."""
    announced = f"ff-gym: holding at {point} ("
    lines: list[str] = []

    def read() -> None:
        for line in process.stderr:
            lines.append(line)
            if announced in line:  # after a progress bar's carriage return, perhaps
                return

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout_s)
    text = "".join(lines)
    assert lines and announced in lines[-1], f"no hold at {point}:\n{text[-2000:]}"
    return text


def interrupt_at(
    command: list[str],
    point: str,
    signum: int = signal.SIGINT,
    to_group: bool = False,
    **popen: object,
) -> tuple[int, str]:
    """Run `command` held at `point`, send it `signum` there (with `to_group`, to its whole
    process group, as a terminal's Ctrl-C reaches every process it started); (its exit
    status, its whole stderr). The process is killed if it does not end within a minute of
    the signal."""
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "FF_GYM_HOLD": point},
        start_new_session=to_group,
        **popen,
    )
    try:
        before = wait_for_hold(process, point)
        if to_group:
            os.killpg(process.pid, signum)
        else:
            process.send_signal(signum)
        _, after = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    return process.returncode, before + after
