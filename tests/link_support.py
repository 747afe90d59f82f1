"""Helpers of the tests that drive the emulator over zenoh on loopback (see conftest.py)."""

import threading
import time
from pathlib import Path

from hardware.config import DEFAULT_LINK_FILE

START = (0.15, 0.1, 0.0)  # where the emulator fixture places the platform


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


def loopback_link_file(directory: Path, port: int) -> Path:
    """A copy of the lab's link TOML that connects to ``tcp/127.0.0.1:port`` (a lab's file
    as ``ff-gym deploy --target CONFIG`` reads it)."""
    text = DEFAULT_LINK_FILE.read_text().replace(
        'connect = ["tcp/127.0.0.1:7447"]', f'connect = ["tcp/127.0.0.1:{port}"]'
    )
    assert f"127.0.0.1:{port}" in text
    path = directory / "link.toml"
    path.write_text(text)
    return path
