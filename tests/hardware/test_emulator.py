"""The emulator process's command line: a floor rendered by `FloorOptions.argv` is the
floor its own entry parses back; the pose options change the schedule it emulates, and bad
ones are refused in one line; a platform it cannot emulate is refused."""

import argparse

import pytest

from ff_gym.arguments import FloorOptions, floor_options
from ff_gym.params import PLATFORMS_DIR, ParameterError, load_platform
from hardware.emulator import PlatformEmulator, add_arguments, with_pose_schedule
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


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(["--listen-port", "7447", *argv])


def test_the_pose_options_change_the_emulated_schedule():
    args = _parse("--pose-rate-hz", "50", "--pose-outage", "2:0.5", "--pose-outage", "7.5:1")
    assert args.pose_rate_hz == 50.0 and args.pose_outage == [(2.0, 0.5), (7.5, 1.0)]
    imu_file = load_platform(PLATFORMS_DIR / "reacsa_imu.toml")
    pose = with_pose_schedule(imu_file, args.pose_rate_hz, args.pose_outage).sensors.pose
    assert pose.rate_hz == 50.0 and pose.latency_s == imu_file.sensors.pose.latency_s
    assert [(o.start_s, o.duration_s) for o in pose.outages] == [
        *((o.start_s, o.duration_s) for o in imu_file.sensors.pose.outages),
        (2.0, 0.5),
        (7.5, 1.0),
    ]
    # Without a [sensors.pose] table an outage makes one, a pose every physics step.
    reacsa = load_platform()
    assert reacsa.sensors.pose is None
    made = with_pose_schedule(reacsa, None, [(1.0, 2.0)]).sensors.pose
    assert made.rate_hz == reacsa.rates.physics_hz and len(made.outages) == 1
    assert with_pose_schedule(reacsa) is reacsa


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--pose-outage", "5"), "'5' is not START:DURATION in seconds"),
        (("--pose-outage", "a:1"), "'a:1' is not START:DURATION in seconds"),
        (("--pose-outage", "1:nan"), "'1:nan' is not START:DURATION in seconds"),
        (("--pose-outage", "1:0"), "START must be >= 0 and DURATION > 0"),
        (("--pose-outage=-1:2",), "START must be >= 0 and DURATION > 0"),
    ],
)
def test_a_bad_pose_outage_is_refused_in_one_line(argv, message, capsys):
    with pytest.raises(SystemExit):
        _parse(*argv)
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert message in error and "--pose-outage" in error


def test_a_pose_rate_that_does_not_divide_the_physics_rate_is_refused_in_one_line():
    with pytest.raises(ParameterError) as error:
        with_pose_schedule(load_platform(), 30.0)
    assert str(error.value) == (
        "--pose-rate-hz: sensors.pose.rate_hz: 30 Hz does not divide rates.physics_hz (100 Hz)"
    )
    with pytest.raises(ParameterError, match=r"^--pose-rate-hz: rate_hz"):
        with_pose_schedule(load_platform(), -5.0)


def test_an_imu_whose_channels_differ_in_rate_is_refused_in_one_line():
    """One sensor_msgs/msg/Imu carries a sample of each channel."""
    params = load_platform(
        PLATFORMS_DIR / "reacsa_imu.toml", {"sensors.imu.accelerometer.rate_hz": 50.0}
    )
    with pytest.raises(ValueError) as error:
        PlatformEmulator(load_link_config(), params=params)
    message = str(error.value)
    assert "must share rate_hz and latency_s" in message and "\n" not in message
