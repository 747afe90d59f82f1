"""Message layer of the hardware link: CDR bytes against an independent encoder, hashes, names.

The independent CDR implementation is mcap-ros2-support's dynamic (de)serializer, fed with the
concatenated definition from ``MessageCodec.message_definition``; it takes and gives plain
dicts / namespaces, so the bytes and fields are compared without sharing code with rosbags.
"""

from __future__ import annotations

import dataclasses
import math
import random
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rosbags")
mcap_dynamic = pytest.importorskip("mcap_ros2._dynamic")

from hardware.link import messages  # noqa: E402
from hardware.link.messages import (  # noqa: E402
    ALL_TYPES,
    ESTOP_TYPE,
    HEARTBEAT_TYPE,
    IMU_TYPE,
    POSE_TYPE,
    PROJECT_TYPES,
    VALVE_COMMAND_TYPE,
    WHEEL_STATE_TYPE,
    WHEEL_TORQUE_TYPE,
    MessageCodec,
    MessageError,
    ns_to_stamp,
    stamp_to_ns,
    yaw_from_quaternion,
)

STAMP_NS = 1_717_171_717_123_456_789
TIME = {"sec": 1_717_171_717, "nanosec": 123_456_789}


@pytest.fixture(scope="module")
def codec() -> MessageCodec:
    return MessageCodec()


def _cases() -> dict[str, tuple[Any, dict[str, Any]]]:
    """Per type: a message from the constructors and its content as mcap-ros2-support dict."""
    half = 0.5 * -2.5
    open_ = [True, False, False, True, True, False, True, False]
    return {
        POSE_TYPE: (
            messages.pose_stamped(1.25, -0.75, -2.5, STAMP_NS, frame_id="world"),
            {
                "header": {"stamp": TIME, "frame_id": "world"},
                "pose": {
                    "position": {"x": 1.25, "y": -0.75, "z": 0.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
                },
            },
        ),
        WHEEL_STATE_TYPE: (
            messages.joint_state(-123.5, 0.0125, STAMP_NS, name="wheel"),
            {
                "header": {"stamp": TIME, "frame_id": ""},
                "name": ["wheel"],
                "position": [],
                "velocity": [-123.5],
                "effort": [0.0125],
            },
        ),
        IMU_TYPE: (
            messages.imu(-0.25, (0.125, -1.5), STAMP_NS, (4e-6, 1e-4), frame_id="body"),
            {
                "header": {"stamp": TIME, "frame_id": "body"},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                "orientation_covariance": [-1.0] + [0.0] * 8,
                "angular_velocity": {"x": 0.0, "y": 0.0, "z": -0.25},
                "angular_velocity_covariance": [0.0] * 8 + [4e-6],
                "linear_acceleration": {"x": 0.125, "y": -1.5, "z": 0.0},
                "linear_acceleration_covariance": [1e-4, 0.0, 0.0, 0.0, 1e-4] + [0.0] * 4,
            },
        ),
        VALVE_COMMAND_TYPE: (
            messages.valve_command(np.array(open_, dtype=np.int8), STAMP_NS),
            {"header": {"stamp": TIME, "frame_id": ""}, "open": open_},
        ),
        WHEEL_TORQUE_TYPE: (
            messages.wheel_torque_command(-0.035, STAMP_NS),
            {"header": {"stamp": TIME, "frame_id": ""}, "torque_nm": -0.035},
        ),
        HEARTBEAT_TYPE: (
            messages.heartbeat(4_000_000_000, messages.HEARTBEAT_DRY_RUN, STAMP_NS),
            {"header": {"stamp": TIME, "frame_id": ""}, "sequence": 4_000_000_000, "state": 1},
        ),
        ESTOP_TYPE: (messages.estop(True), {"data": True}),
    }


def _plain(value: Any) -> Any:
    """Fields of a rosbags dataclass or an mcap-ros2 namespace as nested dicts and lists."""
    if dataclasses.is_dataclass(value):
        return {
            f.name: _plain(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if not f.name.startswith("__") and not f.name.isupper()
        }
    if hasattr(value, "__slots__") and hasattr(value, "_type"):
        return {name: _plain(getattr(value, name)) for name in value.__slots__}
    if isinstance(value, np.ndarray | list | tuple | bytes):
        return [_plain(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def test_every_type_has_a_case() -> None:
    assert set(_cases()) == set(ALL_TYPES)


@pytest.mark.parametrize("typename", ALL_TYPES)
def test_bytes_match_independent_cdr_encoder(codec: MessageCodec, typename: str) -> None:
    message, plain = _cases()[typename]
    definition = codec.message_definition(typename)
    theirs = mcap_dynamic.serialize_dynamic(typename, definition)[typename](plain)
    ours = codec.encode(typename, message)
    assert ours == theirs
    assert ours[:4] == b"\x00\x01\x00\x00"  # CDR little endian encapsulation

    decoded_by_them = mcap_dynamic.generate_dynamic(typename, definition)[typename](ours)
    decoded_by_us = codec.decode(typename, theirs)
    assert _plain(decoded_by_them) == plain
    assert _plain(decoded_by_us) == plain
    assert codec.encode(typename, decoded_by_us) == ours


def test_wire_layout_of_valve_command(codec: MessageCodec) -> None:
    """bool[8] is 8 bytes with no length prefix; an empty frame_id is length 1 plus NUL."""
    data = codec.encode(VALVE_COMMAND_TYPE, messages.valve_command([1, 0] * 4, 2 * 10**9 + 3))
    expected = (
        "00010000"  # CDR little endian encapsulation
        "02000000"  # header.stamp.sec
        "03000000"  # header.stamp.nanosec
        "01000000"  # header.frame_id length, counting the NUL
        "00"  # header.frame_id: just the NUL
        "0100010001000100"  # open[0..7], no alignment, no length
    )
    assert data == bytes.fromhex(expected)


def test_float64_after_header_is_8_aligned_past_encapsulation(codec: MessageCodec) -> None:
    data = codec.encode(WHEEL_TORQUE_TYPE, messages.wheel_torque_command(0.5, 0))
    # Payload offsets (alignment counts from the end of the 4-byte encapsulation): sec 0,
    # nanosec 4, frame_id length 8, its NUL 12, padding 13..15, torque_nm 16..23.
    assert len(data) == 4 + 16 + 8
    assert data[4 + 13 : 4 + 16] == b"\x00\x00\x00"
    assert np.frombuffer(data[-8:], "<f8")[0] == 0.5


def test_message_definition_format(codec: MessageCodec) -> None:
    text = codec.message_definition(POSE_TYPE)
    sections = text.split("=" * 80 + "\n")
    assert sections[0] == "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
    names = [section.splitlines()[0] for section in sections[1:]]
    assert set(names) == {
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: geometry_msgs/Pose",
        "MSG: geometry_msgs/Point",
        "MSG: geometry_msgs/Quaternion",
    }
    assert "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n" in text
    heartbeat = codec.message_definition(HEARTBEAT_TYPE)
    assert heartbeat.startswith("uint8 STATE_OK=0\nuint8 STATE_DRY_RUN=1\nuint8 STATE_STOPPING=2\n")


@pytest.mark.parametrize("typename", ALL_TYPES)
def test_decode_truncated_raises(codec: MessageCodec, typename: str) -> None:
    data = codec.encode(typename, _cases()[typename][0])
    for size in range(len(data)):
        with pytest.raises(MessageError, match=re.escape(typename)):
            codec.decode(typename, data[:size])


@pytest.mark.parametrize("typename", ALL_TYPES)
def test_decode_garbage_raises(codec: MessageCodec, typename: str) -> None:
    rng = random.Random(typename)
    for trial in range(200):
        # At least 8 bytes: shorter random bodies can be valid std_msgs/Bool payloads.
        body = rng.randbytes(rng.randrange(8, 120))
        # Half with a valid little endian CDR header, so the body itself is parsed.
        data = b"\x00\x01\x00\x00" + body if trial % 2 else body
        with pytest.raises(MessageError, match=re.escape(typename)):
            codec.decode(typename, data)
    with pytest.raises(MessageError):
        codec.decode(typename, b"\x00\x01")


def test_decode_rejects_bool_bytes_other_than_0_and_1(codec: MessageCodec) -> None:
    assert codec.decode(ESTOP_TYPE, b"\x00\x01\x00\x00\x01").data is True
    assert codec.decode(ESTOP_TYPE, b"\x00\x01\x00\x00\x00\x00\x00\x00").data is False
    with pytest.raises(MessageError, match="bool byte"):
        codec.decode(ESTOP_TYPE, b"\x00\x01\x00\x00\x05")
    data = bytearray(codec.encode(VALVE_COMMAND_TYPE, messages.valve_command([0] * 8, 0)))
    data[-3] = 7
    with pytest.raises(MessageError, match="bool byte"):
        codec.decode(VALVE_COMMAND_TYPE, data)


def test_encode_and_decode_reject_wrong_types(codec: MessageCodec) -> None:
    with pytest.raises(MessageError, match="unknown message type"):
        codec.decode("nope_msgs/msg/Nope", b"\x00\x01\x00\x00")
    with pytest.raises(MessageError, match="cannot encode"):
        codec.encode(POSE_TYPE, messages.estop(False))
    broken = messages.valve_command([False] * 8, 0)
    broken.open = [False] * 8  # rosbags wants a numpy array here
    with pytest.raises(MessageError, match="cannot encode"):
        codec.encode(VALVE_COMMAND_TYPE, broken)


def test_type_hashes(codec: MessageCodec) -> None:
    for typename in ALL_TYPES:
        assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", codec.type_hash(typename))
    assert len({codec.type_hash(typename) for typename in ALL_TYPES}) == len(ALL_TYPES)
    # Jazzy values published by ROS itself: String in the rmw_zenoh design document's key
    # expression examples, JointState in `ros2 topic info -v` output, Bool agreeing across
    # independent RIHS01 implementations checked against `ros2 interface show` on Jazzy.
    # Imu and the four types it refers to: the hashes rosidl_generator_c writes into the
    # generated sensor_msgs/msg/detail/imu__description.c (its get_type_hash and the
    # EXPECTED_HASH of each referenced type), as micro-ROS ships it prebuilt (e.g.
    # hpmicro/hpm_sdk, middleware/microros/kilted/include/sensor_msgs); Imu.msg and those
    # types are unchanged from Jazzy to Kilted, and a RIHS01 hash depends on the
    # definitions alone.
    known = {
        "std_msgs/msg/String": "df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
        ESTOP_TYPE: "feb91e995ff9ebd09c0cb3d2aed18b11077585839fb5db80193b62d74528f6c9",
        WHEEL_STATE_TYPE: "a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
        IMU_TYPE: "7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b",
        "std_msgs/msg/Header": "f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
        "builtin_interfaces/msg/Time": (
            "b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"
        ),
        "geometry_msgs/msg/Quaternion": (
            "8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684"
        ),
        "geometry_msgs/msg/Vector3": (
            "cc12fe83e4c02719f1ce8070bfd14aecd40f75a96696a67a2a1f37f7dbb0765d"
        ),
    }
    for typename, digest in known.items():
        assert codec.type_hash(typename) == f"RIHS01_{digest}"


def test_dds_type_names(codec: MessageCodec) -> None:
    assert codec.dds_type_name(POSE_TYPE) == "geometry_msgs::msg::dds_::PoseStamped_"
    assert codec.dds_type_name(VALVE_COMMAND_TYPE) == "ff_gym_msgs::msg::dds_::ValveCommand_"
    assert codec.dds_type_name(ESTOP_TYPE) == "std_msgs::msg::dds_::Bool_"
    with pytest.raises(MessageError):
        codec.dds_type_name("geometry_msgs/PoseStamped")


def test_humble_store_has_the_same_definitions_and_bytes(codec: MessageCodec) -> None:
    from rosbags.typesys import Stores

    humble = MessageCodec(Stores.ROS2_HUMBLE)
    for typename, (message, _plain_message) in _cases().items():
        assert humble.message_definition(typename) == codec.message_definition(typename)
        data = humble.encode(typename, message)  # built with the default (Jazzy) classes
        assert data == codec.encode(typename, message)
        assert _plain(humble.decode(typename, data)) == _plain(message)


@pytest.mark.parametrize("yaw", [*np.linspace(-math.pi, math.pi, 25), 3.5, -7.0, 1e-9])
def test_pose_yaw_round_trip(codec: MessageCodec, yaw: float) -> None:
    message = messages.pose_stamped(0.5, 1.5, yaw, STAMP_NS)
    decoded = codec.decode(POSE_TYPE, codec.encode(POSE_TYPE, message))
    back = yaw_from_quaternion(decoded.pose.orientation)
    assert -math.pi <= back <= math.pi
    assert abs(math.remainder(back - yaw, math.tau)) < 1e-12
    q = decoded.pose.orientation
    assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, rel_tol=1e-15)
    assert (decoded.pose.position.x, decoded.pose.position.y) == (0.5, 1.5)
    assert decoded.header.frame_id == "world"


@pytest.mark.parametrize("ns", [0, 1, 999_999_999, STAMP_NS, -1, -1_500_000_000])
def test_stamp_round_trip(ns: int) -> None:
    stamp = ns_to_stamp(ns)
    assert 0 <= stamp.nanosec < 1_000_000_000
    assert stamp_to_ns(stamp) == ns


@pytest.mark.parametrize("bad", [1.5, True, "1", None, 2**31 * 10**9])
def test_ns_to_stamp_rejects(bad: Any) -> None:
    with pytest.raises(MessageError, match="time stamp"):
        ns_to_stamp(bad)


@pytest.mark.parametrize(
    ("build", "problem"),
    [
        (lambda: messages.pose_stamped(math.nan, 0.0, 0.0, 0), "x_m"),
        (lambda: messages.pose_stamped(0.0, math.inf, 0.0, 0), "y_m"),
        (lambda: messages.pose_stamped(0.0, 0.0, math.nan, 0), "yaw_rad"),
        (lambda: messages.pose_stamped(0.0, 0.0, 0.0, 0, frame_id=None), "frame_id"),
        (lambda: messages.joint_state(math.nan, 0.0, 0), "wheel_speed_rad_s"),
        (lambda: messages.joint_state(0.0, "1", 0), "torque_nm"),
        (lambda: messages.joint_state(0.0, 0.0, 0, name=""), "name"),
        (lambda: messages.valve_command([], 0), "one entry per valve"),
        (lambda: messages.valve_command([0, 1, 2, 0, 0, 0, 0, 0], 0), r"open\[2\]"),
        (lambda: messages.valve_command([0.0] * 8, 0), r"open\[0\]"),
        (lambda: messages.valve_command([math.nan] * 8, 0), r"open\[0\]"),
        (lambda: messages.valve_command("TTTTTTTT", 0), "sequence"),
        (lambda: messages.valve_command(None, 0), "sequence"),
        (lambda: messages.wheel_torque_command(math.nan, 0), "torque_nm"),
        (lambda: messages.wheel_torque_command(0.0, 0.5), "time stamp"),
        (lambda: messages.heartbeat(-1, 0, 0), "uint32"),
        (lambda: messages.heartbeat(2**32, 0, 0), "uint32"),
        (lambda: messages.heartbeat(1.0, 0, 0), "sequence"),
        (lambda: messages.heartbeat(0, 3, 0), "state"),
        (lambda: messages.estop(1), "engaged"),
    ],
)
def test_constructors_reject(build: Any, problem: str) -> None:
    with pytest.raises(MessageError, match=problem):
        build()


def test_heartbeat_states_match_msg_constants(codec: MessageCodec) -> None:
    cls = codec.typestore.types[HEARTBEAT_TYPE]
    assert (cls.STATE_OK, cls.STATE_DRY_RUN, cls.STATE_STOPPING) == (
        messages.HEARTBEAT_OK,
        messages.HEARTBEAT_DRY_RUN,
        messages.HEARTBEAT_STOPPING,
    )


@pytest.mark.parametrize("typename", PROJECT_TYPES)
def test_msg_files_parse_with_the_rosidl_parser(codec: MessageCodec, typename: str) -> None:
    """The .msg files as ROS's own parser (rosidl_adapter, vendored by mcap-ros2) reads them."""
    from mcap_ros2._vendor.rosidl_adapter.parser import parse_message_string

    name = typename.rsplit("/", 1)[1]
    path = Path(str(messages.msg_package_dir())) / "msg" / f"{name}.msg"
    spec = parse_message_string("ff_gym_msgs", name, path.read_text(encoding="utf-8"))
    canonical = str(spec).split("\n", 1)[1]  # without the "# ff_gym_msgs/Name" line
    assert canonical.strip() == codec.message_definition(typename).split("=" * 80)[0].strip()


def test_interface_package_lists_the_same_messages() -> None:
    package = Path(str(messages.msg_package_dir()))
    on_disk = {path.stem for path in (package / "msg").glob("*.msg")}
    in_module = {typename.rsplit("/", 1)[1] for typename in PROJECT_TYPES}
    cmake = (package / "CMakeLists.txt").read_text(encoding="utf-8")
    block = re.search(r"rosidl_generate_interfaces\((.*?)\)", cmake, re.DOTALL)
    assert block is not None
    in_cmake = set(re.findall(r'"msg/(\w+)\.msg"', block.group(1)))
    assert "DEPENDENCIES std_msgs" in block.group(1)
    assert on_disk == in_module == in_cmake == {"ValveCommand", "WheelTorqueCommand", "Heartbeat"}
    assert all(typename.startswith("ff_gym_msgs/msg/") for typename in PROJECT_TYPES)

    root = ET.parse(package / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "ff_gym_msgs"
    assert root.findtext("member_of_group") == "rosidl_interface_packages"
    assert {e.text for e in root.findall("buildtool_depend")} == {
        "ament_cmake",
        "rosidl_default_generators",
    }
    assert [e.text for e in root.findall("depend")] == ["std_msgs"]
    assert [e.text for e in root.findall("exec_depend")] == ["rosidl_default_runtime"]


def test_decode_accepts_big_endian(codec: MessageCodec) -> None:
    message = messages.pose_stamped(1.0, 2.0, 0.5, STAMP_NS)
    data = bytes(codec.typestore.serialize_cdr(message, POSE_TYPE, little_endian=False))
    assert data[:2] == b"\x00\x00"
    assert codec.encode(POSE_TYPE, codec.decode(POSE_TYPE, data)) == codec.encode(
        POSE_TYPE, message
    )


@pytest.mark.parametrize("count", [7, 9])
def test_reacsa_codec_refuses_another_valve_count(count: int) -> None:
    with pytest.raises(MessageError, match=f"8 entries, got {count}"):
        messages.default_codec().encode(
            messages.VALVE_COMMAND_TYPE, messages.valve_command([True] * count, 0)
        )


def test_a_six_valve_codec_carries_six_valves_with_its_own_type_hash() -> None:
    six, eight = messages.codec_for(6), messages.default_codec()
    typename = messages.VALVE_COMMAND_TYPE
    pattern = [True, False, True, False, False, True]
    data = six.encode(typename, messages.valve_command(pattern, 5))
    assert six.decode(typename, data).open.tolist() == pattern
    assert six.type_hash(typename) != eight.type_hash(typename)
    assert "bool[6] open" in six.message_definition(typename)
    with pytest.raises(MessageError, match="6 entries, got 8"):
        six.encode(typename, messages.valve_command([False] * 8, 0))


def test_imu_round_trip_and_rep_145_fields(codec: MessageCodec) -> None:
    message = messages.imu(0.0625, (-0.5, 2.0), STAMP_NS, (1.96e-6, 1e-4))
    decoded = codec.decode(IMU_TYPE, codec.encode(IMU_TYPE, message))
    assert messages.imu_reading(decoded) == (0.0625, -0.5, 2.0)
    assert stamp_to_ns(decoded.header.stamp) == STAMP_NS
    assert decoded.orientation_covariance[0] == -1.0  # REP-145: no orientation estimate
    assert decoded.angular_velocity_covariance[8] == 1.96e-6
    assert list(decoded.linear_acceleration_covariance[[0, 4]]) == [1e-4, 1e-4]


@pytest.mark.parametrize(
    ("field", "path"),
    [
        ("angular_velocity.z", ("angular_velocity", "z")),
        ("linear_acceleration.x", ("linear_acceleration", "x")),
        ("linear_acceleration.y", ("linear_acceleration", "y")),
    ],
)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_imu_reading_refuses_a_non_finite_value_in_one_line(
    codec: MessageCodec, field: str, path: tuple[str, str], bad: float
) -> None:
    message = messages.imu(0.0, (0.0, 0.0), STAMP_NS)
    setattr(getattr(message, path[0]), path[1], bad)  # a faulty sender's, not the constructor's
    decoded = codec.decode(IMU_TYPE, codec.encode(IMU_TYPE, message))
    with pytest.raises(MessageError) as error:
        messages.imu_reading(decoded)
    assert str(error.value) == f"{IMU_TYPE}: {field} is {bad!r}, not a finite number"


def test_imu_constructor_refuses_bad_arguments() -> None:
    with pytest.raises(MessageError, match="yaw_rate_rad_s must be a finite number"):
        messages.imu(math.nan, (0.0, 0.0), 0)
    with pytest.raises(MessageError, match="specific_force_m_s2 must be"):
        messages.imu(0.0, (0.0,), 0)
    with pytest.raises(MessageError, match="variances must be >= 0"):
        messages.imu(0.0, (0.0, 0.0), 0, (-1.0, 0.0))


def test_the_scene_speaks_types_whose_hashes_are_known(codec: MessageCodec) -> None:
    # a body's pose is the platform's PoseStamped; the latch and the contact are the Bool
    # whose Jazzy hash `test_type_hashes` holds
    assert messages.SCENE_TYPES == {"bodies": POSE_TYPE, "latch": ESTOP_TYPE, "contact": ESTOP_TYPE}
    for value in (True, False):
        data = codec.encode(ESTOP_TYPE, messages.flag(value))
        assert codec.decode(ESTOP_TYPE, data).data is value
    with pytest.raises(MessageError, match="latched must be a bool"):
        messages.flag(1.0, "latched")
