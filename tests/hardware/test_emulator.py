"""The emulator process's command line: a floor rendered by `FloorOptions.argv` is the
floor its own entry parses back."""

import argparse

import pytest

from ff_gym.arguments import FloorOptions, floor_options
from ff_gym.params import PLATFORMS_DIR
from hardware.emulator import add_arguments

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
