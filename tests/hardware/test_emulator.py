"""The emulator process's command line: a floor rendered by `FloorOptions.argv` is the
floor its own entry parses back; a platform it cannot emulate is refused."""

import argparse

import pytest

from ff_gym.arguments import FloorOptions, floor_options
from ff_gym.params import PLATFORMS_DIR, load_platform
from hardware.emulator import PlatformEmulator, add_arguments
from hardware.link.config import load_link_config

MAP_FILE = next((PLATFORMS_DIR.parent / "floors").glob("*.csv"))  # a shipped map


@pytest.mark.parametrize(
    "floor",
    [
        FloorOptions("flat"),
        FloorOptions("tilted"),
        FloorOptions("random", seed=7),
        FloorOptions(MAP_FILE, spacing_m=0.25, allow_steep=True),
    ],
)
def test_the_floor_options_reach_the_emulator_process_as_given(floor):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--listen-port", "7447", *floor.argv()])
    assert floor_options(args) == floor


def test_a_platform_with_valve_timing_limits_is_refused_in_one_line():
    """Its valve driver applies commands on receipt, not per slot: no slot rule to apply."""
    params = load_platform(PLATFORMS_DIR / "reacsa_dfki.toml")
    with pytest.raises(ValueError) as error:
        PlatformEmulator(load_link_config(), params=params)
    message = str(error.value)
    assert message.startswith("the emulator cannot emulate valve timing limits")
    assert "thrusters.min_on_time_s" in message and "\n" not in message
