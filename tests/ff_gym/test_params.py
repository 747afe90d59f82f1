"""Platform parameters: the REACSA file holds the paper's numbers; bad files name the key."""

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from ff_gym.params import (
    DEFAULT_PLATFORM_FILE,
    ParameterError,
    load_dataclass,
    load_platform,
    platform_toml,
)


def write_platform(tmp_path: Path, edit) -> Path:
    """A copy of the REACSA file with `edit(text) -> text` applied."""
    path = tmp_path / "platform.toml"
    path.write_text(edit(DEFAULT_PLATFORM_FILE.read_text()))
    return path


def test_reacsa_file_holds_the_design_table():
    params = load_platform()
    assert params.body.mass_kg == 221.67
    assert params.body.yaw_inertia_kg_m2 == 12.223
    assert params.body.radius_m == 0.35
    assert params.wheel.inertia_kg_m2 == 0.047
    assert params.wheel.rated_speed_rad_s == 54.5
    assert params.wheel.start_speed_rad_s == 27.2
    assert params.wheel.torque_limit_nm == 0.5
    assert params.thrusters.nominal_thrust_n == 10.0
    assert params.thrusters.thrust_spread_n == 0.7
    assert params.thrusters.count == 8
    assert params.rates.physics_hz == 100.0 and params.rates.valve_hz == 10.0
    assert params.rates.steps_per_valve_slot == 10
    assert params.floor.size_m == (4.8, 9.0)
    assert params.floor.start_half_extent_m == (2.0, 4.0)  # the paper's Monte Carlo box
    assert params.floor.max_slope == 1e-3
    assert params.sensors.pose_position_variance_m2 == 1e-5
    assert params.sensors.pose_yaw_variance_rad2 == 1e-5
    assert params.sensors.wheel_speed_variance_rad2_s2 == 1e-4


def test_thruster_geometry_matches_design_table():
    r = 0.35
    expected = [  # (direction, mount point, torque per newton) of the paper's eq. 3
        ((0, 1), (r, 0), r),
        ((0, -1), (r, 0), -r),
        ((-1, 0), (0, r), r),
        ((1, 0), (0, r), -r),
        ((0, -1), (-r, 0), r),
        ((0, 1), (-r, 0), -r),
        ((1, 0), (0, -r), r),
        ((-1, 0), (0, -r), -r),
    ]
    for unit, (direction, mount, torque) in zip(load_platform().thrusters.units, expected):
        assert unit.direction == direction
        assert unit.mount_point == mount
        assert unit.torque_arm_m == pytest.approx(torque)


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda t: t.replace("mass_kg = 221.67", ""), "body.mass_kg: missing"),
        (
            lambda t: t.replace("mass_kg = 221.67", 'mass_kg = "heavy"'),
            "body.mass_kg: must be a number",
        ),
        (
            lambda t: t.replace("mass_kg = 221.67", "mass_kg = -1.0"),
            "body.mass_kg: must be positive",
        ),
        (lambda t: t.replace("mass_kg = 221.67", "mass_kg = 0"), "body.mass_kg: must be positive"),
        (
            lambda t: t.replace("mass_kg = 221.67", "mass_kg = true"),
            "body.mass_kg: must be a number",
        ),
        (
            lambda t: t.replace(
                "{ direction = [1.0, 0.0],  mount_point = [0.0, 0.35] }",
                "{ direction = [0.0, 0.0], mount_point = [0.0, 0.35] }",
            ),
            "thrusters.units[3].direction: must not be the zero vector",
        ),
        (
            lambda t: t.replace(
                "{ direction = [1.0, 0.0],  mount_point = [0.0, 0.35] }",
                "{ direction = [2.0, 0.0], mount_point = [0.0, 0.35] }",
            ),
            "thrusters.units[3].direction: must be a unit vector",
        ),
        (
            lambda t: t.replace(
                "{ direction = [1.0, 0.0],  mount_point = [0.0, 0.35] }",
                "{ direction = [1.0], mount_point = [0.0, 0.35] }",
            ),
            "thrusters.units[3].direction: must have 2 entries",
        ),
        (
            lambda t: t.replace("size_m = [4.8, 9.0]", "size_m = 4.8"),
            "floor.size_m: must be an array",
        ),
        (
            lambda t: t.replace(
                "start_half_extent_m = [2.0, 4.0]", "start_half_extent_m = [2.0, 0]"
            ),
            "floor.start_half_extent_m: both half sides must be positive",
        ),
        (
            lambda t: t.replace(
                "start_half_extent_m = [2.0, 4.0]", "start_half_extent_m = [2.0, 4.2]"
            ),
            "floor.start_half_extent_m: a start at y = +-4.2 m puts the platform's rim",
        ),
        (
            lambda t: t.replace("radius_m = 0.35", "radius_m = 0.45"),
            "floor.start_half_extent_m: a start at x = +-2 m puts the platform's rim",
        ),
        (lambda t: t + "\n[extra]\nvalue = 1\n", "extra: unknown key"),
        (
            lambda t: t.replace("valve_hz = 10.0", "valve_hz = 30.0"),
            "rates.valve_hz: physics_hz must be a whole multiple",
        ),
        (
            lambda t: t.replace("start_speed_rad_s = 27.2", "start_speed_rad_s = 60.0"),
            "wheel.start_speed_rad_s: must not exceed",
        ),
        (
            lambda t: t.replace("tilt = [2.0e-4, 1.5e-4]", "tilt = [4.0e-3, 3.0e-3]"),
            "floor.tilt: its magnitude must not exceed",
        ),
        (
            lambda t: t.replace("pose_yaw_variance_rad2 = 1.0e-5", "pose_yaw_variance_rad2 = -1.0"),
            "sensors.pose_yaw_variance_rad2: must not be negative",
        ),
        (lambda t: t.replace("units = [", "units = [] \nold = ["), "thrusters.old: unknown key"),
    ],
)
def test_bad_platform_file_names_the_key(tmp_path, edit, key):
    path = write_platform(tmp_path, edit)
    with pytest.raises(ParameterError) as error:
        load_platform(path)
    assert str(error.value).startswith(key), str(error.value)


def test_missing_file_and_broken_toml_are_reported(tmp_path):
    with pytest.raises(ParameterError, match="not found"):
        load_platform(tmp_path / "nope.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[body\nmass_kg = 1")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_platform(broken)


def test_overrides_replace_single_values_and_are_validated():
    params = load_platform(overrides={"body.mass_kg": 150.0, "wheel.torque_limit_nm": 0.3})
    assert params.body.mass_kg == 150.0
    assert params.wheel.torque_limit_nm == 0.3
    assert params.body.yaw_inertia_kg_m2 == 12.223  # untouched
    with pytest.raises(ParameterError, match=r"^body\.mass_kg: must be positive"):
        load_platform(overrides={"body.mass_kg": -5.0})
    with pytest.raises(ParameterError, match=r"^body\.weight: unknown key"):
        load_platform(overrides={"body.weight": 5.0})
    with pytest.raises(ParameterError, match=r"^engine\.power: no such section"):
        load_platform(overrides={"engine.power": 5.0})


CALIBRATION = (
    "\nvalve_thrust_n = [9.4, 10.3, 10.0, 9.8, 10.6, 9.9, 10.1, 0.0]\nvalve_delay_s = 0.015\n"
)


def add_calibration(text: str) -> str:
    """The REACSA file with a calibration's keys in its [thrusters] table."""
    return text.replace("decay_floor_fraction = 0.6", "decay_floor_fraction = 0.6" + CALIBRATION)


def test_calibrated_valve_thrusts_and_delay_are_optional_keys(tmp_path):
    default = load_platform().thrusters
    assert default.valve_thrust_n == () and default.valve_delay_s == 0.0
    assert default.thrust_per_valve_n == (10.0,) * 8  # empty: every valve nominal
    calibrated = load_platform(write_platform(tmp_path, add_calibration)).thrusters
    assert calibrated.valve_thrust_n == (9.4, 10.3, 10.0, 9.8, 10.6, 9.9, 10.1, 0.0)
    assert calibrated.thrust_per_valve_n == calibrated.valve_thrust_n
    assert calibrated.valve_delay_s == 0.015
    assert calibrated.nominal_thrust_n == 10.0  # the normalization stays nominal


@pytest.mark.parametrize(
    ("calibration", "key"),
    [
        (
            "valve_thrust_n = [10.0, 10.0]",
            "thrusters.valve_thrust_n: must be empty or 8 thrusts >= 0 N, one per unit",
        ),
        (
            "valve_thrust_n = [10.0, 10.0, 10.0, -0.5, 10.0, 10.0, 10.0, 10.0]",
            "thrusters.valve_thrust_n: must be empty or 8 thrusts >= 0 N, one per unit",
        ),
        ('valve_thrust_n = ["strong"]', "thrusters.valve_thrust_n[0]: must be a number"),
        ("valve_delay_s = -0.01", "thrusters.valve_delay_s: must not be negative"),
        ("valve_delay_s = [0.01]", "thrusters.valve_delay_s: must be a number"),
    ],
)
def test_bad_calibration_is_one_clear_line(tmp_path, calibration, key):
    path = write_platform(
        tmp_path,
        lambda t: t.replace(
            "decay_floor_fraction = 0.6", f"decay_floor_fraction = 0.6\n{calibration}"
        ),
    )
    with pytest.raises(ParameterError) as error:
        load_platform(path)
    assert str(error.value).startswith(key), str(error.value)
    assert "\n" not in str(error.value)


def test_overrides_set_the_optional_calibration_keys():
    params = load_platform(
        overrides={
            "thrusters.valve_delay_s": 0.02,
            "thrusters.valve_thrust_n": [9.0, 11.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0],
        }
    )
    assert params.thrusters.valve_delay_s == 0.02
    assert params.thrusters.thrust_per_valve_n[:2] == (9.0, 11.0)
    with pytest.raises(ParameterError, match=r"^thrusters\.valve_delay_s: must not be negative"):
        load_platform(overrides={"thrusters.valve_delay_s": -1.0})
    with pytest.raises(ParameterError, match=r"^thrusters\.valve_thrust_n: must be empty or 8"):
        load_platform(overrides={"thrusters.valve_thrust_n": [10.0] * 7})


def test_another_platform_file_describes_another_platform(tmp_path):
    table = tomllib.loads(DEFAULT_PLATFORM_FILE.read_text())
    lines = DEFAULT_PLATFORM_FILE.read_text().replace('name = "REACSA"', 'name = "small"')
    lines = lines.replace("mass_kg = 221.67", "mass_kg = 20.0")
    path = tmp_path / "small.toml"
    path.write_text(lines)
    params = load_platform(path)
    assert params.name == "small" and params.body.mass_kg == 20.0
    assert params.body.yaw_inertia_kg_m2 == table["body"]["yaw_inertia_kg_m2"]


def test_parameters_are_frozen():
    params = load_platform()
    with pytest.raises(AttributeError):
        params.body.mass_kg = 1.0  # type: ignore[misc]
    assert math.isclose(params.rates.physics_dt_s, 0.01)


def test_valve_timing_limits_are_optional_keys_in_seconds():
    assert load_platform().thrusters.timing_limits_s == {}  # the shipped file: none
    limits = {"min_on_time_s": 0.1, "max_on_time_s": 0.3, "min_off_time_s": 0.2}
    thrusters = load_platform(overrides={f"thrusters.{k}": v for k, v in limits.items()}).thrusters
    assert thrusters.timing_limits_s == limits
    only_off = load_platform(overrides={"thrusters.min_off_time_s": 0.2}).thrusters
    assert only_off.timing_limits_s == {"min_off_time_s": 0.2}
    assert only_off.min_on_time_s is None and only_off.max_on_time_s is None


@pytest.mark.parametrize(
    ("limits", "message"),
    [
        (
            {"min_on_time_s": 0.15},
            "thrusters.min_on_time_s: 0.15 s is not a whole number of valve "
            "slots (0.1 s each at rates.valve_hz = 10)",
        ),
        (
            {"min_off_time_s": 0.05},
            "thrusters.min_off_time_s: 0.05 s is not a whole number of "
            "valve slots (0.1 s each at rates.valve_hz = 10)",
        ),
        ({"max_on_time_s": 0.0}, "thrusters.max_on_time_s: must be positive and finite"),
        ({"min_off_time_s": -0.2}, "thrusters.min_off_time_s: must be positive and finite"),
        ({"min_on_time_s": math.inf}, "thrusters.min_on_time_s: must be finite"),
        ({"max_on_time_s": "long"}, "thrusters.max_on_time_s: must be a number, not str"),
        (
            {"min_on_time_s": 0.3, "max_on_time_s": 0.2},
            "thrusters.max_on_time_s: 0.2 s is shorter than min_on_time_s (0.3 s)",
        ),
    ],
)
def test_bad_valve_timing_limit_is_one_clear_line(limits, message):
    with pytest.raises(ParameterError) as error:
        load_platform(overrides={f"thrusters.{k}": v for k, v in limits.items()})
    assert str(error.value) == message


def test_a_valve_timing_limit_in_the_file_is_checked_against_its_own_slot(tmp_path):
    """The same 0.3 s is three slots at 10 Hz and refused at 4 Hz (0.25 s slots)."""
    edit = lambda t: t.replace(  # noqa: E731
        "decay_floor_fraction = 0.6", "decay_floor_fraction = 0.6\nmax_on_time_s = 0.3"
    )
    assert load_platform(write_platform(tmp_path, edit)).thrusters.max_on_time_s == 0.3
    slow = write_platform(tmp_path, lambda t: edit(t).replace("valve_hz = 10.0", "valve_hz = 4.0"))
    with pytest.raises(ParameterError, match=r"^thrusters\.max_on_time_s: 0\.3 s is not a whole"):
        load_platform(slow)


def test_a_platform_written_back_keeps_its_limits_and_leaves_absent_ones_out(tmp_path):
    params = load_platform(overrides={"thrusters.max_on_time_s": 0.3})
    text = platform_toml(params)
    assert "max_on_time_s = 0.3" in text and "min_on_time_s" not in text
    path = tmp_path / "written.toml"
    path.write_text(text)
    assert load_platform(path) == params


@dataclass(frozen=True)
class _Named:
    """A table of the file's own keys beside a fixed one."""

    fixed: str
    named: dict[str, float] = field(default_factory=dict)


def test_a_table_of_the_files_own_keys_loads_and_may_be_left_out(tmp_path: Path) -> None:
    path = tmp_path / "named.toml"
    path.write_text('fixed = "a"\n[named]\nfirst = 1\nsecond = 2.5\n')
    assert load_dataclass(_Named, path).named == {"first": 1.0, "second": 2.5}
    path.write_text('fixed = "a"\n')
    assert load_dataclass(_Named, path).named == {}
    path.write_text('fixed = "a"\n[named]\nfirst = "one"\n')
    with pytest.raises(ParameterError, match=r"^named\.first: must be a number, not str$"):
        load_dataclass(_Named, path)
    path.write_text('fixed = "a"\nnamed = 3\n')
    with pytest.raises(ParameterError, match=r"^named: must be a table, not int$"):
        load_dataclass(_Named, path)
