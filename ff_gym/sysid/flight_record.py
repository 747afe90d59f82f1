"""A logged run on the physics-step grid: what replay and identification read.

Sample ``k`` is the platform at time ``k * dt_s`` after the first pose: the measured pose
and wheel speed at the end of physics step ``k``, and the inputs applied during that step
(from sample ``k - 1`` to ``k``): the motor torque and the valve command of the slot (before
the valves' own delay). Sample 0's inputs are unused. A pose or wheel speed that did not
arrive is NaN; inputs hold the last value. `hardware.logs.flight_log.read_flight_log` builds one
from a ``deploy`` or ``excite`` MCAP log.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

VALVE_SOURCES = ("valve_state", "valve_command")


class FlightRecordError(ValueError):
    """A log that cannot be replayed or fitted; the text says what is missing."""


@dataclass(frozen=True)
class FlightRecord:
    """One run; arrays share the sample axis (length T). Units: m, rad, rad/s, N m.

    ``pose`` (T, 3): measured x, y and yaw (yaw unwrapped); ``wheel_speed_rad_s`` (T,);
    ``wheel_torque_nm`` (T,): motor torque applied during step k; ``valves`` (T, n) bool:
    the valve command applied during step k; ``valve_source``: ``valve_state`` (the valve
    driver's own report) or ``valve_command`` (what the controller sent, when the log has
    no driver report: its timing then includes the link's latency); ``source`` where it
    came from (a path); ``imu`` (T, 3) or None (a log without IMU messages): the IMU's
    samples by the end of their interval, gyro yaw rate (rad/s) and specific force along
    body x, y (m/s^2), NaN where none ended.
    """

    dt_s: float
    pose: np.ndarray
    wheel_speed_rad_s: np.ndarray
    wheel_torque_nm: np.ndarray
    valves: np.ndarray
    valve_source: str
    source: str
    imu: np.ndarray | None = None

    def __post_init__(self) -> None:
        steps = len(self.pose)
        if self.pose.shape != (steps, 3) or self.valves.ndim != 2:
            raise FlightRecordError(f"{self.source}: pose must be (T, 3) and valves (T, n)")
        for name in ("wheel_speed_rad_s", "wheel_torque_nm", "valves"):
            if len(getattr(self, name)) != steps:
                raise FlightRecordError(f"{self.source}: {name} has not {steps} samples")
        if self.imu is not None and self.imu.shape != (steps, 3):
            raise FlightRecordError(f"{self.source}: imu must be ({steps}, 3)")
        if self.valve_source not in VALVE_SOURCES:
            raise FlightRecordError(f"valve_source must be one of {VALVE_SOURCES}")

    @property
    def steps(self) -> int:
        return len(self.pose)

    @property
    def duration_s(self) -> float:
        return (self.steps - 1) * self.dt_s

    @property
    def times_s(self) -> np.ndarray:
        return np.arange(self.steps) * self.dt_s

    def check_motion(self, position_noise_m: float) -> None:
        """Raise `FlightRecordError` if nothing moved: no valve opened, no wheel torque,
        and the pose spread within three times the sensor noise."""
        moved = np.nanmax(np.nanstd(self.pose[:, :2], axis=0)) > 3 * position_noise_m
        if not (self.valves.any() or np.any(self.wheel_torque_nm[1:] != 0) or moved):
            raise FlightRecordError(
                f"{self.source}: no motion (no valve opened, no wheel torque, the pose "
                "within the sensor noise): record a maneuver, e.g. with ff-gym excite"
            )

    @classmethod
    def concatenate(cls, records: list[FlightRecord], gap: int) -> FlightRecord:
        """One record of `records` in turn, each after `gap` samples with no pose, no
        torque and closed valves (so that no valve delay reaches across two logs)."""
        first = records[0]
        count = first.valves.shape[1]
        parts: dict[str, list[np.ndarray]] = {"pose": [], "speed": [], "torque": [], "valves": []}
        for record in records:
            if record.dt_s != first.dt_s or record.valves.shape[1] != count:
                raise FlightRecordError(
                    f"{record.source}: another physics step or valve count than {first.source}"
                )
            parts["pose"] += [np.full((gap, 3), np.nan), record.pose]
            parts["speed"] += [np.full(gap, np.nan), record.wheel_speed_rad_s]
            parts["torque"] += [np.zeros(gap), record.wheel_torque_nm]
            parts["valves"] += [np.zeros((gap, count), dtype=bool), record.valves]
        sources = {record.valve_source for record in records}
        return cls(
            first.dt_s,
            np.concatenate(parts["pose"]),
            np.concatenate(parts["speed"]),
            np.concatenate(parts["torque"]),
            np.concatenate(parts["valves"]),
            "valve_state" if sources == {"valve_state"} else "valve_command",
            ", ".join(record.source for record in records),
        )
