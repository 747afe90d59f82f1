"""Helpers of the tests that drive the emulator over zenoh on loopback (see conftest.py)."""

import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hardware.env import HardwareFloatingPlatformEnv, SafetyStopError
from hardware.link.config import DEFAULT_LINK_FILE

START = (0.15, 0.1, 0.0)  # where the emulator fixture places the platform

# The suite, the controller and the emulator share this machine's two cores: now and then
# the controller stalls past the lab's 50 ms loop-overrun and pose-age bounds (an MPC solve
# under load), which ends an episode by design. The tests of what a policy does on the
# platform run with these bounds; the tests of the bounds themselves keep the lab's.
SHARED_MACHINE_TIMING = {"safety.max_loop_overrun_s": 0.25, "safety.max_measurement_age_s": 0.25}


class Watcher:
    """Records (receive time, message) of one topic."""

    def __init__(self, link, topic, typename):
        self.samples = []
        self._lock = threading.Lock()
        link.subscribe(topic, typename, self._add)

    def _add(self, received):
        with self._lock:
            self.samples.append((time.monotonic(), received.message))

    def wait_for(self, predicate, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                for stamp, message in self.samples:
                    if predicate(message):
                        return stamp
            time.sleep(0.002)
        return None

    def last(self):
        with self._lock:
            return self.samples[-1][1] if self.samples else None


def link_file(directory: Path, port: int | None = None, timing: dict | None = None) -> Path:
    """A copy of the lab's link TOML (as ``ff-gym deploy --target CONFIG`` or ``--config``
    reads it) that connects to ``tcp/127.0.0.1:port`` if given, with `timing`'s safety
    bounds if given."""
    text = DEFAULT_LINK_FILE.read_text()
    if port is not None:
        endpoint = 'connect = ["tcp/127.0.0.1:{}"]'
        text = text.replace(endpoint.format(7447), endpoint.format(port))
        assert f"127.0.0.1:{port}" in text
    for key, value in (timing or {}).items():
        name = key.split(".")[-1]
        text, count = re.subn(rf"^{name} = [0-9.]+", f"{name} = {value}", text, flags=re.M)
        assert count == 1, name
    path = directory / "link.toml"
    path.write_text(text)
    return path


def shared_machine_link_file(directory: Path, port: int | None = None) -> Path:
    """The lab's link TOML with `SHARED_MACHINE_TIMING`'s bounds."""
    return link_file(directory, port, SHARED_MACHINE_TIMING)


def check_a_lost_platform_ends_the_episode_within_100_ms(emulator_process, **env_kwargs):
    """Kill the emulator mid-episode: the env notices within 100 ms (stale measurements),
    and a reset then refuses to start."""
    idle = np.array([0.0] + [-1.0] * 8, dtype=np.float32)
    env = HardwareFloatingPlatformEnv(**env_kwargs)
    try:
        for _attempt in range(3):  # a stall of this shared machine may end one by design
            env.reset()
            if _steps_without_a_stop(env, idle, 20):
                break
        else:
            pytest.fail("three episodes in a row ended on a timing bound before the kill")
        emulator_process.kill()
        killed = time.monotonic()
        for _ in range(100):
            *_, terminated, _, info = env.step(idle)
            if terminated:
                break
        noticed = time.monotonic() - killed
        assert terminated and info["safety_stop"].startswith("stale_measurement")
        assert noticed < 0.1
        with pytest.raises(SafetyStopError, match="no fresh measurements"):
            env.reset()
    finally:
        env.close()


def _steps_without_a_stop(env: HardwareFloatingPlatformEnv, action: np.ndarray, steps: int) -> bool:
    """True if `steps` steps ran with no safety stop; a stop must be a timing bound's."""
    for _ in range(steps):
        *_, terminated, _, info = env.step(action)
        if terminated:
            assert info["safety_stop"].startswith(("stale_measurement", "loop_overrun")), info
            return False
    return True
