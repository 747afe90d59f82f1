"""Fixtures of the hardware tests: the emulator in a second process, a zenoh observer.

The emulator (`hardware.emulator`) runs in its own process as the zenoh router on a free
port of 127.0.0.1, as the lab's rmw_zenoh router would; the env and the test's observer
connect to it as clients. Multicast scouting is off everywhere.
"""

import pytest
from link_support import START


@pytest.fixture
def emulator():
    from hardware.emulator import emulator_process, free_port

    port = free_port()
    with emulator_process(port, START) as process:
        yield port, process


@pytest.fixture
def observer(emulator):
    """A RosLink client of the emulator's router, for the test to watch and inject."""
    from hardware.link.config import load_link_config
    from hardware.link.rmw_zenoh import RosLink

    link = RosLink(load_link_config().on_loopback_port(emulator[0]))
    yield link
    link.close()
