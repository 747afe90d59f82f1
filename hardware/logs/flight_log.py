"""Flight logs as data: an MCAP log read into a `FlightRecord`, and simulated runs written
in the same format.

`read_flight_log` reads what ``ff-gym deploy`` and ``ff-gym excite`` record
(`hardware.logs.mcap_log`): the motion-capture pose (``PoseStamped``), the wheel state
(``JointState``: speed and applied motor torque), the valve driver's state (the
``valve_state`` topic; without it, the valve commands the controller sent) and, where the
log has them, the IMU's samples (``sensor_msgs/msg/Imu``: `FlightRecord.imu`), on the
topics of the link config. Samples are placed on the platform's physics-step grid by their
header stamps (the emulator stamps each step with its deadline, a pose with its capture and
an IMU sample with its interval's end; a lab's sensors should stamp at the physics rate
too), the first pose at sample 0.

`FlightLogWriter` writes a simulated run (one `ff_gym.plant.PlantStep` per physics step)
with the same topics, types and stamps, so that replay and identification read both alike.
Its clock starts at 0 ns: the same seed writes the same file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ff_gym.params import PlatformParams
from ff_gym.plant import PlantStep
from ff_gym.sysid.flight_record import FlightRecord, FlightRecordError
from hardware.link import messages
from hardware.link.config import TopicNames
from hardware.logs.mcap_log import McapLog, read_messages

MCAP_MAGIC = b"\x89MCAP0\r\n"
GRID_TOLERANCE = 0.25  # of a physics step: how far a stamp may sit from the grid
SIM_FLUSH_INTERVAL_S = 1e9  # chunks end by size only: the bytes do not depend on the clock


def read_flight_log(
    path: str | os.PathLike[str],
    params: PlatformParams,
    topics: TopicNames,
    allow_truncated: bool = False,
) -> FlightRecord:
    """The log at `path` on `params`' physics grid; `FlightRecordError` names what is
    missing (no such file, a truncated file unless `allow_truncated`, no pose, no wheel
    state, no valve messages, stamps off the grid)."""
    path = Path(path)
    if not path.is_file():
        raise FlightRecordError(f"{path}: no such log file")
    with open(path, "rb") as file:
        file.seek(max(path.stat().st_size - len(MCAP_MAGIC), 0))
        complete = file.read() == MCAP_MAGIC
    if not complete and not allow_truncated:
        raise FlightRecordError(
            f"{path}: truncated (no MCAP footer: the recording did not close); "
            "--allow-truncated reads it up to its last complete chunk"
        )
    codec = messages.codec_for(params.thrusters.count)
    wanted = {
        topics.pose: messages.POSE_TYPE,
        topics.wheel_state: messages.WHEEL_STATE_TYPE,
        topics.valve_state: messages.VALVE_COMMAND_TYPE,
        topics.valve_command: messages.VALVE_COMMAND_TYPE,
        topics.imu: messages.IMU_TYPE,
    }
    samples: dict[str, list[tuple[int, tuple]]] = {topic: [] for topic in wanted}
    try:
        for logged in read_messages(path):
            typename = wanted.get(logged.topic)
            if typename is None or logged.typename != typename:
                continue
            message = codec.decode(typename, logged.data)
            stamp = messages.stamp_to_ns(message.header.stamp)
            samples[logged.topic].append((stamp, _values(typename, message)))
    except (messages.MessageError, ValueError, OSError) as error:
        raise FlightRecordError(f"{path}: not a readable MCAP flight log ({error})") from None
    for topic, what in ((topics.pose, "pose"), (topics.wheel_state, "wheel state")):
        if not samples[topic]:
            raise FlightRecordError(
                f"{path}: no {what} messages on {topic} ({wanted[topic]}); is it a flight "
                "log of ff-gym deploy or excite, with the link config's topic names?"
            )
    valve_topic, valve_source = topics.valve_state, "valve_state"
    if not samples[valve_topic]:
        valve_topic, valve_source = topics.valve_command, "valve_command"
    if not samples[valve_topic]:
        raise FlightRecordError(
            f"{path}: no valve messages on {topics.valve_state} or {topics.valve_command}"
        )
    dt_ns = round(params.rates.physics_dt_s * 1e9)
    first = min(stamp for stamp, _ in samples[topics.pose])
    pose_index = _grid_index(samples[topics.pose], first, dt_ns, path, "pose")
    steps = int(pose_index.max()) + 1
    pose = np.full((steps, 3), np.nan)
    pose[pose_index] = [values for _, values in samples[topics.pose]]
    valid = np.isfinite(pose[:, 2])
    pose[valid, 2] = np.unwrap(pose[valid, 2])
    wheel = samples[topics.wheel_state]
    wheel_index = _grid_index(wheel, first, dt_ns, path, "wheel state")
    keep = (wheel_index >= 0) & (wheel_index < steps)
    speed = np.full(steps, np.nan)
    torque = np.full(steps, np.nan)
    wheel_values = np.array([values for _, values in wheel])
    speed[wheel_index[keep]] = wheel_values[keep, 0]
    torque[wheel_index[keep]] = wheel_values[keep, 1]
    valves = np.full((steps, params.thrusters.count), np.nan)
    valve_samples = samples[valve_topic]
    if valve_source == "valve_state":
        valve_index = _grid_index(valve_samples, first, dt_ns, path, "valve state")
    else:  # a command acts from the first step that ends after it was sent
        valve_index = np.array([(s - first) // dt_ns + 1 for s, _ in valve_samples])
    keep = (valve_index >= 0) & (valve_index < steps)
    valves[valve_index[keep]] = np.array([values for _, values in valve_samples])[keep]
    imu = None
    if samples[topics.imu]:
        imu = np.full((steps, 3), np.nan)
        imu_index = _grid_index(samples[topics.imu], first, dt_ns, path, "IMU")
        keep = (imu_index >= 0) & (imu_index < steps)
        imu[imu_index[keep]] = np.array([values for _, values in samples[topics.imu]])[keep]
    return FlightRecord(
        params.rates.physics_dt_s,
        pose,
        speed,
        _hold(torque, 0.0),
        _hold(valves, 0.0).astype(bool),
        valve_source,
        str(path),
        imu,
    )


def _values(typename: str, message: object) -> tuple:
    if typename == messages.POSE_TYPE:
        position = message.pose.position
        return (position.x, position.y, messages.yaw_from_quaternion(message.pose.orientation))
    if typename == messages.IMU_TYPE:
        return messages.imu_reading(message)
    if typename == messages.WHEEL_STATE_TYPE:
        effort = message.effort[0] if len(message.effort) else 0.0
        return (float(message.velocity[0]), float(effort))
    return tuple(bool(v) for v in message.open)


def _grid_index(
    samples: list[tuple[int, tuple]], first_ns: int, dt_ns: int, path: Path, what: str
) -> np.ndarray:
    """Each sample's step index from its stamp; refuses stamps off the physics grid."""
    offsets = np.array([stamp - first_ns for stamp, _ in samples], dtype=np.int64)
    index = np.round(offsets / dt_ns).astype(np.int64)
    off_grid = np.abs(offsets - index * dt_ns) > GRID_TOLERANCE * dt_ns
    if off_grid.mean() > 0.01:
        raise FlightRecordError(
            f"{path}: {off_grid.mean():.0%} of the {what} stamps are off the platform's "
            f"{dt_ns / 1e6:g} ms physics grid (another platform file, or unsynchronized "
            "sensor clocks?)"
        )
    return index


def _hold(values: np.ndarray, before: float) -> np.ndarray:
    """Missing samples (NaN rows) take the last value before them (`before` at first)."""
    values = np.array(values, dtype=float)
    last = np.full(values.shape[1:], before)
    for k in range(len(values)):
        row = values[k]
        if np.all(np.isnan(row)):
            values[k] = last
        else:
            last = row
    return values


class FlightLogWriter:
    """Writes one simulated run as a flight log (see the module docstring); a context
    manager that closes the log."""

    def __init__(self, path: str | os.PathLike[str], params: PlatformParams, topics: TopicNames):
        self.log = McapLog(path, flush_interval_s=SIM_FLUSH_INTERVAL_S)
        self.codec = messages.codec_for(params.thrusters.count)
        self.dt_ns = round(params.rates.physics_dt_s * 1e9)
        self._channels = {
            name: self.log.add_channel(topic, typename, self.codec.message_definition(typename))
            for name, topic, typename in (
                ("pose", topics.pose, messages.POSE_TYPE),
                ("wheel", topics.wheel_state, messages.WHEEL_STATE_TYPE),
                ("valves", topics.valve_state, messages.VALVE_COMMAND_TYPE),
                ("command", topics.valve_command, messages.VALVE_COMMAND_TYPE),
                ("torque", topics.wheel_torque, messages.WHEEL_TORQUE_TYPE),
            )
        }
        self._last_command: tuple[bool, ...] | None = None

    def write(self, step: int, result: PlantStep, torque_command_nm: float) -> None:
        """The messages of physics step `step` (its end, ``step * dt``): pose, wheel
        state, the valve state applied, and the commands sent (valves when they change)."""
        stamp = step * self.dt_ns
        x, y, yaw, wheel_speed = result.measurement
        encoded = (
            ("pose", messages.POSE_TYPE, messages.pose_stamped(x, y, yaw, stamp)),
            (
                "wheel",
                messages.WHEEL_STATE_TYPE,
                messages.joint_state(wheel_speed, result.wheel_torque_nm, stamp),
            ),
            (
                "valves",
                messages.VALVE_COMMAND_TYPE,
                messages.valve_command(result.valves_open, stamp),
            ),
            (
                "torque",
                messages.WHEEL_TORQUE_TYPE,
                messages.wheel_torque_command(torque_command_nm, stamp),
            ),
        )
        if result.valves_open != self._last_command:
            self._last_command = result.valves_open
            encoded += (
                (
                    "command",
                    messages.VALVE_COMMAND_TYPE,
                    messages.valve_command(result.valves_open, stamp),
                ),
            )
        for name, typename, message in encoded:
            self.log.write(self._channels[name], self.codec.encode(typename, message), stamp)

    def close(self) -> None:
        self.log.close()

    def discard(self) -> None:
        """`McapLog.discard`: for a partial file the caller deletes."""
        self.log.discard()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class RecordingPlant:
    """A plant that writes every step of the plant it wraps to a `FlightLogWriter` (the
    reset as sample 0, one sample per step after it, on one continuous clock)."""

    def __init__(self, plant: Any, writer: FlightLogWriter):
        self.plant, self.writer = plant, writer
        self._step = 0

    def __getattr__(self, name: str) -> Any:  # params, reset_options, stop, close, ...
        return getattr(self.plant, name)

    def reset(self, rng: np.random.Generator, start: Any, episode: Any) -> PlantStep:
        result = self.plant.reset(rng, start, episode)
        self.writer.write(self._step, result, 0.0)
        return result

    def step(self, torque_nm: float, valves: tuple[bool, ...] | None) -> PlantStep:
        result = self.plant.step(torque_nm, valves)
        self._step += 1
        self.writer.write(self._step, result, torque_nm)
        return result
