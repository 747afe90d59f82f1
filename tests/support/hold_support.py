"""Waiting for a command held by ``FF_GYM_HOLD`` (`baselines.evaluation.hold`) to signal it."""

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
