"""ROS 2 message layer of the hardware link: types, CDR payloads, type hashes, constructors.

No ROS install is needed: the message types live in a rosbags typestore, the standard ones
(``geometry_msgs``, ``sensor_msgs``, ``std_msgs``) from the store of a ROS 2 distribution and
the project's own ones (``ff_gym_msgs``) loaded from the ``.msg`` files of the interface
package shipped with `hardware` (``hardware/ros2/ff_gym_msgs/msg``), the same files a lab
builds with colcon. Payloads are little endian CDR with the 4-byte encapsulation header, as
rmw_zenoh puts them on the wire. Type names and RIHS01 type hashes are given in the form
rmw_zenoh uses in its key expressions.

Type hashes (RIHS01, REP-2011) exist from ROS 2 Iron on; Jazzy is the default store. With the
Humble store the hash is still computed from the Humble definitions, but a Humble rmw_zenoh
does not use hashes (its key expressions carry ``TypeHashNotSupported``).

`MessageCodec` encodes and decodes; module functions (`pose_stamped`, `joint_state`, `imu`,
`valve_command`, `wheel_torque_command`, `heartbeat`, `estop`, `flag`) build the link's
messages from SI-unit arguments (metres, radians, rad/s, m/s^2, newton metres); time
stamps are integer nanoseconds (`ns_to_stamp`, `stamp_to_ns`). `imu_reading` reads an IMU
message back and refuses non-finite values.

Run ``python -m hardware.link.messages`` to print every type with its DDS name and type hash, for
comparison with what ``ros2 topic info -v`` shows on the lab's machines.
"""

from __future__ import annotations

import functools
import math
import operator
from collections.abc import Sequence
from importlib import resources
from numbers import Real
from typing import TYPE_CHECKING, Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

POSE_TYPE = "geometry_msgs/msg/PoseStamped"
WHEEL_STATE_TYPE = "sensor_msgs/msg/JointState"
IMU_TYPE = "sensor_msgs/msg/Imu"
VALVE_COMMAND_TYPE = "ff_gym_msgs/msg/ValveCommand"
WHEEL_TORQUE_TYPE = "ff_gym_msgs/msg/WheelTorqueCommand"
HEARTBEAT_TYPE = "ff_gym_msgs/msg/Heartbeat"
ESTOP_TYPE = "std_msgs/msg/Bool"

ALL_TYPES: tuple[str, ...] = (
    POSE_TYPE,
    WHEEL_STATE_TYPE,
    IMU_TYPE,
    VALVE_COMMAND_TYPE,
    WHEEL_TORQUE_TYPE,
    HEARTBEAT_TYPE,
    ESTOP_TYPE,
)

#: Each topic's message type, by its field of `hardware.link.config.TopicNames`.
TOPIC_TYPES: dict[str, str] = {
    "pose": POSE_TYPE,
    "wheel_state": WHEEL_STATE_TYPE,
    "imu": IMU_TYPE,
    "valve_command": VALVE_COMMAND_TYPE,
    "valve_state": VALVE_COMMAND_TYPE,
    "wheel_torque": WHEEL_TORQUE_TYPE,
    "heartbeat": HEARTBEAT_TYPE,
    "estop": ESTOP_TYPE,
    "rearm": ESTOP_TYPE,
}

#: Each ``[scene]`` topic's type, by its field of `hardware.link.config.SceneTopics` (a
#: body's pose is the platform's type; the latch and the contact sensor are each a Bool).
SCENE_TYPES: dict[str, str] = {"bodies": POSE_TYPE, "latch": ESTOP_TYPE, "contact": ESTOP_TYPE}

#: The project's own types, each defined by ``<Name>.msg`` in the interface package.
PROJECT_TYPES: tuple[str, ...] = (VALVE_COMMAND_TYPE, WHEEL_TORQUE_TYPE, HEARTBEAT_TYPE)

VALVE_COUNT = 8  # REACSA's; the wire format of another platform has its own count
VALVE_ARRAY = "bool[8] open"  # the field in ValveCommand.msg that carries the count

# Heartbeat states, equal to the STATE_* constants of Heartbeat.msg (a test checks this).
HEARTBEAT_OK = 0
HEARTBEAT_DRY_RUN = 1
HEARTBEAT_STOPPING = 2

_NS_PER_S = 1_000_000_000
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1

#: A rosbags message object (a dataclass instance of a type of the codec's typestore).
Message = Any


class MessageError(ValueError):
    """A message could not be built, encoded or decoded; the text names the type and problem."""


def msg_package_dir() -> Traversable:
    """Return the ``ff_gym_msgs`` interface package directory shipped with this module."""
    return resources.files("hardware") / "ros2" / "ff_gym_msgs"


class MessageCodec:
    """Typestore with the link's message types: CDR encode/decode, type names and hashes.

    One codec is meant to live for the whole link: the first one of a process loads the store
    (about 0.1 s), later ones take a few milliseconds; encode and decode only read it.
    """

    def __init__(self, store: Stores = Stores.ROS2_JAZZY, valve_count: int = VALVE_COUNT) -> None:
        """Load the ROS 2 distribution ``store`` and register the project's .msg files in it,
        ``ValveCommand`` with ``valve_count`` valves (``bool[valve_count] open``: the shipped
        file's 8 for REACSA; a lab with another count builds the package with its own).

        Raises:
            MessageError: a .msg file is missing or does not parse, or clashes with a type
                of the store.
        """
        if not (isinstance(valve_count, int) and valve_count >= 1):
            raise MessageError(f"valve_count must be an integer >= 1, got {valve_count!r}")
        self.store = store
        self.valve_count = valve_count
        self.typestore = get_typestore(store)
        msg_dir = msg_package_dir() / "msg"
        definitions: dict[str, Any] = {}
        for typename in PROJECT_TYPES:
            path = msg_dir / f"{typename.rsplit('/', 1)[1]}.msg"
            text = path.read_text(encoding="utf-8")
            if typename == VALVE_COMMAND_TYPE:
                text = text.replace(VALVE_ARRAY, f"bool[{valve_count}] open")
            try:
                definitions.update(get_types_from_msg(text, typename))
            except Exception as exc:
                raise MessageError(f"{typename}: cannot load {path}: {exc}") from exc
        try:
            self.typestore.register(definitions)
        except Exception as exc:
            raise MessageError(f"cannot register {', '.join(PROJECT_TYPES)}: {exc}") from exc
        missing = [typename for typename in ALL_TYPES if typename not in self.typestore.types]
        if missing:
            raise MessageError(f"store {store.value} lacks {', '.join(missing)}")
        self._types = self.typestore.types

    def _check(self, typename: str) -> None:
        if typename not in self._types:
            raise MessageError(f"{typename}: unknown message type")

    # -- wire format ------------------------------------------------------------------------

    def encode(self, typename: str, message: Message) -> bytes:
        """Serialize ``message`` of type ``typename`` to little endian CDR (with its header).

        Raises:
            MessageError: unknown type, a message of another type, or field values that do
                not fit the definition (e.g. a list where rosbags wants a numpy array).
        """
        self._check(typename)
        if getattr(message, "__msgtype__", None) != typename:
            raise MessageError(f"{typename}: cannot encode a {type(message).__name__}")
        if typename == VALVE_COMMAND_TYPE and len(message.open) != self.valve_count:
            raise MessageError(
                f"{typename}: open must have {self.valve_count} entries, got {len(message.open)}"
            )
        try:
            return bytes(self.typestore.serialize_cdr(message, typename, little_endian=True))
        except Exception as exc:
            raise MessageError(f"{typename}: cannot encode: {exc}") from exc

    def decode(self, typename: str, data: bytes) -> Message:
        """Deserialize a CDR payload (either endianness) of type ``typename``.

        Up to 3 trailing bytes are accepted as CDR end padding; anything else that does not
        match the definition (truncated data, garbage, invalid strings, absurd sequence
        lengths, bool bytes other than 0 and 1) raises. Array fields of the message may be
        views into ``data``, which is therefore copied unless it is ``bytes``.

        Raises:
            MessageError: unknown type or data that is not a valid ``typename`` payload; the
                text names the type and the problem.
        """
        self._check(typename)
        if not isinstance(data, bytes):
            data = bytes(data)
        try:
            message = self.typestore.deserialize_cdr(data, typename)
        except Exception as exc:
            raise MessageError(f"{typename}: cannot decode {len(data)} bytes: {exc}") from exc
        # Fast-CDR (ROS 2's own deserializer) rejects bool bytes other than 0 and 1; rosbags
        # reads any nonzero byte as True (and would re-encode it unchanged). The link's bools:
        # the Bool data byte right after the encapsulation header, the valve array.
        if (typename == ESTOP_TYPE and data[4] > 1) or (
            typename == VALVE_COMMAND_TYPE and message.open.view(np.uint8).max() > 1
        ):
            raise MessageError(f"{typename}: cannot decode: bool byte other than 0 or 1")
        return message

    def type_hash(self, typename: str) -> str:
        """Return the RIHS01 type hash, ``"RIHS01_"`` + 64 lowercase hex digits."""
        self._check(typename)
        return self.typestore.hash_rihs01(typename)

    def dds_type_name(self, typename: str) -> str:
        """Return the DDS type name rmw_zenoh uses in key expressions.

        ``geometry_msgs/msg/PoseStamped`` -> ``geometry_msgs::msg::dds_::PoseStamped_``.
        """
        self._check(typename)
        package, kind, name = typename.split("/")
        return f"{package}::{kind}::dds_::{name}_"

    def message_definition(self, typename: str) -> str:
        """Return the full ros2msg definition of ``typename`` with all its dependencies.

        The concatenated format of MCAP's ``ros2msg`` schema encoding and rosbag2: the main
        definition, then for each dependency a line of 80 ``=``, a line ``MSG: pkg/Type`` and
        its definition. Comments are dropped and constants come first.
        """
        self._check(typename)
        text, _md5 = self.typestore.generate_msgdef(typename, ros_version=2)
        return text


# -- constructors ---------------------------------------------------------------------------
#
# They build rosbags message objects from SI-unit arguments, validate them and raise
# MessageError naming the problem. The classes are those of a default Jazzy codec; a codec of
# another store encodes them too (rosbags serializes by field name, and these types have the
# same definitions in the Humble and Jazzy stores; a test checks both).


@functools.cache
def codec_for(valve_count: int = VALVE_COUNT) -> MessageCodec:
    """The process's shared Jazzy codec for a platform with `valve_count` valves."""
    return MessageCodec(valve_count=valve_count)


def default_codec() -> MessageCodec:
    """The process's shared Jazzy codec of REACSA's wire format (8 valves)."""
    return codec_for(VALVE_COUNT)


def _types() -> dict[str, Any]:
    """Message classes by type name, of the default codec."""
    return default_codec().typestore.types


def stamp_to_ns(stamp: Message) -> int:
    """Return a ``builtin_interfaces/msg/Time`` as integer nanoseconds (sec * 1e9 + nanosec)."""
    return stamp.sec * _NS_PER_S + stamp.nanosec


def yaw_from_quaternion(orientation: Message) -> float:
    """Return the yaw, rad in [-pi, pi], of a quaternion with fields x, y, z, w.

    The yaw is the rotation about z of the heading (body x axis) projected on the plane; for
    the planar quaternions built by :func:`pose_stamped` it is the exact angle.
    The quaternion need not be normalized.
    """
    x, y, z, w = orientation.x, orientation.y, orientation.z, orientation.w
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _finite(typename: str, field: str, value: object) -> float:
    """Return value as float; MessageError unless it is a finite real number."""
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise MessageError(f"{typename}: {field} must be a finite number, got {value!r}")
    return float(value)


def _flag(typename: str, field: str, value: object) -> bool:
    """Return value as bool; MessageError unless it is a bool or the integer 0 or 1."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    try:
        number = operator.index(value)
    except TypeError:
        number = None
    if number not in (0, 1):
        raise MessageError(f"{typename}: {field} must be a bool or 0/1, got {value!r}")
    return bool(number)


def ns_to_stamp(stamp_ns: int) -> Message:
    """Return a ``builtin_interfaces/msg/Time`` for integer nanoseconds (may be negative).

    sec = floor(stamp_ns / 1e9), nanosec in [0, 1e9), as rclcpp converts; see
    :func:`stamp_to_ns` for the way back.

    Raises:
        MessageError: not an integer, or seconds outside int32.
    """
    try:
        ns = None if isinstance(stamp_ns, bool) else operator.index(stamp_ns)
    except TypeError:
        ns = None
    if ns is None:
        raise MessageError(f"time stamp must be integer nanoseconds, got {stamp_ns!r}")
    sec, nanosec = divmod(ns, _NS_PER_S)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise MessageError(f"time stamp {ns} ns is outside the int32 seconds range")
    return _types()["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _header(stamp_ns: int, frame_id: str = "") -> Message:
    """Return a ``std_msgs/msg/Header`` stamped ``stamp_ns`` (integer ns) in ``frame_id``."""
    if not isinstance(frame_id, str):
        raise MessageError(f"frame_id must be a str, got {frame_id!r}")
    return _types()["std_msgs/msg/Header"](stamp=ns_to_stamp(stamp_ns), frame_id=frame_id)


def pose_stamped(
    x_m: float, y_m: float, yaw_rad: float, stamp_ns: int, frame_id: str = "world"
) -> Message:
    """Return a planar ``geometry_msgs/msg/PoseStamped``.

    Position (x_m, y_m, 0) in metres; orientation the unit quaternion of a rotation by
    ``yaw_rad`` about z (any real angle; :func:`yaw_from_quaternion` gives it back wrapped to
    [-pi, pi]); stamped ``stamp_ns`` (integer ns) in ``frame_id``.
    """
    x = _finite(POSE_TYPE, "x_m", x_m)
    y = _finite(POSE_TYPE, "y_m", y_m)
    half_yaw = 0.5 * _finite(POSE_TYPE, "yaw_rad", yaw_rad)
    types = _types()
    pose = types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=types["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(half_yaw), w=math.cos(half_yaw)
        ),
    )
    return types[POSE_TYPE](header=_header(stamp_ns, frame_id), pose=pose)


def joint_state(
    wheel_speed_rad_s: float, torque_nm: float, stamp_ns: int, name: str = "reaction_wheel"
) -> Message:
    """Return a ``sensor_msgs/msg/JointState`` of the reaction wheel alone.

    One joint ``name`` with velocity ``wheel_speed_rad_s`` (rad/s, wheel relative to the body)
    and effort ``torque_nm`` (motor torque, N m); position is left empty (unknown), as
    JointState allows. The header frame_id is empty.
    """
    speed = _finite(WHEEL_STATE_TYPE, "wheel_speed_rad_s", wheel_speed_rad_s)
    torque = _finite(WHEEL_STATE_TYPE, "torque_nm", torque_nm)
    if not isinstance(name, str) or not name:
        raise MessageError(f"{WHEEL_STATE_TYPE}: name must be a non-empty str, got {name!r}")
    return _types()[WHEEL_STATE_TYPE](
        header=_header(stamp_ns),
        name=[name],
        position=np.empty(0, dtype=np.float64),
        velocity=np.array([speed], dtype=np.float64),
        effort=np.array([torque], dtype=np.float64),
    )


def imu(
    yaw_rate_rad_s: float,
    specific_force_m_s2: tuple[float, float],
    stamp_ns: int,
    variances: tuple[float, float] = (0.0, 0.0),
    frame_id: str = "body",
) -> Message:
    """Return a ``sensor_msgs/msg/Imu`` of a planar IMU: a gyro about z, an accelerometer
    along the body's x and y axes.

    ``angular_velocity.z`` is ``yaw_rate_rad_s`` (rad/s) and ``linear_acceleration.x, .y``
    the body-frame specific force ``specific_force_m_s2`` (m/s^2); the axes the IMU does not
    sense (angular velocity about x and y, the specific force along z) are 0 with variance
    0. ``variances`` (gyro (rad/s)^2, accelerometer (m/s^2)^2, each >= 0) go on the
    covariances' diagonals of the sensed axes; all zero means unknown, as the message's
    definition says. There is no orientation: ``orientation`` is the identity and
    ``orientation_covariance[0]`` is -1 (REP-145). Stamped ``stamp_ns`` (integer ns: the
    end of the sample's interval) in ``frame_id``.
    """
    rate = _finite(IMU_TYPE, "yaw_rate_rad_s", yaw_rate_rad_s)
    if len(specific_force_m_s2) != 2:
        raise MessageError(
            f"{IMU_TYPE}: specific_force_m_s2 must be (x, y), got {specific_force_m_s2!r}"
        )
    fx, fy = (
        _finite(IMU_TYPE, f"specific_force_m_s2[{i}]", f) for i, f in enumerate(specific_force_m_s2)
    )
    gyro_var, accel_var = (_finite(IMU_TYPE, "variances", v) for v in variances)
    if gyro_var < 0 or accel_var < 0:
        raise MessageError(f"{IMU_TYPE}: variances must be >= 0, got {variances!r}")
    types = _types()
    vector = types["geometry_msgs/msg/Vector3"]
    orientation_covariance = np.zeros(9)
    orientation_covariance[0] = -1.0
    return types[IMU_TYPE](
        header=_header(stamp_ns, frame_id),
        orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=orientation_covariance,
        angular_velocity=vector(x=0.0, y=0.0, z=rate),
        angular_velocity_covariance=np.diag([0.0, 0.0, gyro_var]).ravel(),
        linear_acceleration=vector(x=fx, y=fy, z=0.0),
        linear_acceleration_covariance=np.diag([accel_var, accel_var, 0.0]).ravel(),
    )


def imu_reading(message: Message) -> tuple[float, float, float]:
    """(yaw rate rad/s, specific force x, y m/s^2) of a decoded ``sensor_msgs/msg/Imu``.

    Raises:
        MessageError: a value is not finite; one line naming the field and its value.
    """
    fields = {
        "angular_velocity.z": message.angular_velocity.z,
        "linear_acceleration.x": message.linear_acceleration.x,
        "linear_acceleration.y": message.linear_acceleration.y,
    }
    for name, value in fields.items():
        if not math.isfinite(value):
            raise MessageError(f"{IMU_TYPE}: {name} is {value!r}, not a finite number")
    return tuple(float(value) for value in fields.values())


def valve_command(open: Sequence[bool], stamp_ns: int) -> Message:
    """Return an ``ff_gym_msgs/msg/ValveCommand``: valve i open for the current 100 ms slot.

    ``open`` has one entry per valve (8 on REACSA; the codec checks the platform's count),
    each a bool or the integer 0 or 1 (a MultiBinary action slice works as is).
    """
    if isinstance(open, str | bytes) or not isinstance(open, Sequence | np.ndarray):
        raise MessageError(f"{VALVE_COMMAND_TYPE}: open must be a sequence, got {open!r}")
    if len(open) == 0:
        raise MessageError(f"{VALVE_COMMAND_TYPE}: open must have one entry per valve, got none")
    flags = [_flag(VALVE_COMMAND_TYPE, f"open[{i}]", value) for i, value in enumerate(open)]
    return _types()[VALVE_COMMAND_TYPE](
        header=_header(stamp_ns), open=np.array(flags, dtype=np.bool_)
    )


def wheel_torque_command(torque_nm: float, stamp_ns: int) -> Message:
    """Return an ``ff_gym_msgs/msg/WheelTorqueCommand`` (N m, + accelerates the wheel)."""
    torque = _finite(WHEEL_TORQUE_TYPE, "torque_nm", torque_nm)
    return _types()[WHEEL_TORQUE_TYPE](header=_header(stamp_ns), torque_nm=torque)


def heartbeat(sequence: int, state: int, stamp_ns: int) -> Message:
    """Return an ``ff_gym_msgs/msg/Heartbeat``.

    ``sequence`` is an integer in [0, 2^32); ``state`` one of HEARTBEAT_OK,
    HEARTBEAT_DRY_RUN, HEARTBEAT_STOPPING.
    """
    if isinstance(sequence, bool) or not isinstance(sequence, int | np.integer):
        raise MessageError(f"{HEARTBEAT_TYPE}: sequence must be an integer, got {sequence!r}")
    if not 0 <= sequence < 2**32:
        raise MessageError(f"{HEARTBEAT_TYPE}: sequence {sequence} is outside uint32")
    states = (HEARTBEAT_OK, HEARTBEAT_DRY_RUN, HEARTBEAT_STOPPING)
    if isinstance(state, bool) or state not in states:
        raise MessageError(f"{HEARTBEAT_TYPE}: state must be a HEARTBEAT_* value, got {state!r}")
    return _types()[HEARTBEAT_TYPE](
        header=_header(stamp_ns), sequence=int(sequence), state=int(state)
    )


def estop(engaged: bool) -> Message:
    """Return a ``std_msgs/msg/Bool``: True engages the emergency stop."""
    return flag(engaged, "engaged")


def flag(value: bool, name: str = "data") -> Message:
    """Return a ``std_msgs/msg/Bool`` of `value` (the e-stop, the docking latch, the contact
    sensor); MessageError naming the argument `name` unless it is a bool."""
    if not isinstance(value, bool | np.bool_):
        raise MessageError(f"{ESTOP_TYPE}: {name} must be a bool, got {value!r}")
    return _types()[ESTOP_TYPE](data=bool(value))


def main() -> None:
    """Print each link type with its DDS type name and RIHS01 hash (Jazzy store)."""
    codec = MessageCodec()
    print(f"store: {codec.store.value}")
    for typename in ALL_TYPES:
        print(f"{typename}\n  {codec.dds_type_name(typename)}\n  {codec.type_hash(typename)}")


if __name__ == "__main__":
    main()
