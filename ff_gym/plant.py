"""The plant seam: what `ff_gym.env.FloatingPlatformEnv` steps.

A plant is the platform behind the env: the simulation (`ff_gym.simulated_plant`: pymunk
physics, floor and sensors), or the real platform over the lab's link
(`hardware.plant.LinkPlant`). The env owns everything else once, for every plant: the
task, the reference, reward, ``info``, termination, the time limit and the reset options.

Contract (`Plant`):

- ``reset(rng, start, episode)`` puts the platform at the episode's start and returns the
  first `PlantStep`. ``start`` is a state (7 numbers), a function drawing one from ``rng``
  (called after the plant's own episode draws, e.g. the floor map), or None: wherever the
  platform is (only for a plant that cannot place it, ``places_start`` False).
  ``episode`` is what `episode_options` returned.
- ``episode_options(options, task_disturbances)`` checks the reset options named in
  ``reset_options`` (the plant's own, e.g. the floor) and returns them, with the task's
  disturbances (e.g. the stabilize task's push), ready for `reset`; it raises before
  anything changes. A plant that cannot apply a disturbance (the real platform, where the
  operator pushes) ignores it.
- ``step(torque_nm, valves)`` advances one env step (``params.rates.physics_dt_s``) with
  the motor torque command (N m) and, at a valve slot's start, the valve command for the
  slot (None on the other steps: the slot's command holds); returns the next `PlantStep`.
- ``sensor_readout()`` (optional; the simulated and the link plant's): the sensors'
  timing after the last reset or step, a `SensorReadout`, which the env's
  ``observe_sensors`` observes.
- ``safety_stop(state)`` a reason (str) to end the episode now, judged on the env's state
  (true or estimated), or None; ``stop()`` closes every valve and zeroes the wheel torque
  at once (fail safe; the env calls it on any exception and on a safety stop);
  ``close()`` releases what the plant holds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ff_gym.disturbances import Disturbance
from ff_gym.params import PlatformParams

State = tuple[float, ...]
StartSpec = State | Callable[[np.random.Generator], State] | None


@dataclass(frozen=True, slots=True)
class PlantStep:
    """What a plant gives back after a reset or a step.

    ``measurement``: (x m, y m, yaw rad wrapped to [-pi, pi), wheel speed rad/s) as the
    sensors gave it; ``fresh``: False when no new sample came this step (the measurement
    repeats the last one); ``true_state``: the true state (7 numbers, yaw unwrapped) where
    one exists (simulation), else None; ``valves_open``: the valve command applied in this
    slot; ``open_valve_seconds``: valve-seconds opened during this step; ``valve_thrust_n``:
    thrust each valve delivered this step (N); ``valve_open_time_s`` and
    ``valve_impulse_n_s``: per-valve totals since reset; ``wheel_torque_nm``: motor torque
    applied; ``fault``: a reason the plant cannot go on (e.g. stale measurements), else
    None; ``extra``: the plant's own ``info`` entries. Arrays are valid until the next step.
    """

    measurement: tuple[float, float, float, float]
    fresh: bool
    true_state: State | None
    valves_open: tuple[bool, ...]
    open_valve_seconds: float
    valve_thrust_n: np.ndarray
    valve_open_time_s: np.ndarray
    valve_impulse_n_s: np.ndarray
    wheel_torque_nm: float
    fault: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class SensorReadout:
    """The sensors beyond the measurement: ``pose_fresh``: a new pose arrived at this step;
    ``pose_age_s``: how long ago (s) the measurement's pose was captured; ``imu``: the IMU's
    latest samples, (gyro yaw rate rad/s, its age s, accelerometer x, y m/s^2 body frame,
    its age s), each age since its sample interval ended; empty without an IMU."""

    pose_fresh: bool
    pose_age_s: float
    imu: tuple[float, ...] = ()


class Plant(Protocol):
    """The platform the env steps; see the module docstring for the contract."""

    params: PlatformParams
    reset_options: tuple[str, ...]
    places_start: bool

    def episode_options(
        self, options: dict[str, Any], task_disturbances: Sequence[Disturbance]
    ) -> Any: ...

    def reset(self, rng: np.random.Generator, start: StartSpec, episode: Any) -> PlantStep: ...

    def step(self, torque_nm: float, valves: tuple[bool, ...] | None) -> PlantStep: ...

    def safety_stop(self, state: State) -> str | None: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...
