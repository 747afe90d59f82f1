"""The simulated plant: pymunk physics, the floor and the sensors (see `ff_gym.plant`).

`SimulatedPlant` is what `ff_gym.env.FloatingPlatformEnv` steps by default and what the
platform emulator (`hardware.emulator`) runs behind the lab's topics. Its reset options:
``floor`` (a floor spec, see `resolve_floor`), ``disturbances`` (a list of objects with
``impulse(t0, t1)``), ``platform`` (a `PlatformParams` for this episode that differs from
the plant's own only in body, thrust values and sensor noise: domain randomization) and
``valve_thrust_n`` (each valve's thrust this episode, N; 0 for a failed valve) and
``bodies`` (the other bodies on the floor this episode: `ff_gym.scene.SceneBody` each, or a
function ``draw(rng, start)`` of the generator and the platform's start state giving them,
called after the start is drawn; default: the plant's own ``bodies``). Without
``valve_thrust_n`` each valve gives the platform file's thrust (``thrust_per_valve_n``), with
the spread drawn around it when that physics option is on. With other bodies, each step's
``extra`` has ``bodies`` (each one's state by name, `ff_gym.physics.PlatformPhysics.others`),
``contacts`` (the contacts that began at this step, `ff_gym.scene.ContactEvent.as_dict`),
``dockings`` (the docking ports that met at this step, `ff_gym.scene.DockingEvent.as_dict`)
and ``measured_bodies``: each body's pose (x, y, yaw) through motion capture, with the
platform's own noise model, latency and dropouts (``measured_bodies_fresh``: whether each
pose is new at this step).

With the platform file's ``sensors.pose`` table the motion capture follows its schedule
(`ff_gym.sensors`) for the platform and every other body; with ``sensors.imu`` the plant
carries an IMU (`ff_gym.imu`) stepped with what the physics says the body felt.
`sensor_readout` gives the pose's freshness and age and the IMU's latest samples,
`body_age_s` the age of each other body's measured pose.

Where the platform file gives valve timing limits (`ff_gym.valve_timing`), each slot's
valve command is made legal before it applies (``PlantStep.valves_open`` is the legal one)
and the step's ``extra`` has the changes per rule: ``valve_timing`` (at this step) and
``valve_timing_episode`` (since reset), {rule: count}. ``stop`` closes at once, whatever
the limits.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ff_gym.disturbances import Disturbance
from ff_gym.floor import (
    Heightmap,
    HeightmapError,
    flat_heightmap,
    load_floor_map,
    planar_heightmap,
    random_heightmap,
)
from ff_gym.imu import Imu
from ff_gym.params import PlatformParams
from ff_gym.physics import PhysicsOptions, PlatformPhysics
from ff_gym.plant import PlantStep, SensorReadout, StartSpec, State
from ff_gym.scene import SceneBody
from ff_gym.sensors import SensorOptions, Sensors

BodiesDraw = Callable[[np.random.Generator, State], Sequence[SceneBody]]
SIMULATION_RESET_OPTIONS = ("floor", "disturbances", "platform", "valve_thrust_n", "bodies")
RANDOM_FLOOR = "random"
FLOORS = (RANDOM_FLOOR, "flat")  # the floors a word names (a spec is the other kind)
MAP_KEYS = {"path", "spacing_m"}  # a measured floor map's spec; optional keys below
MAP_OPTIONAL_KEYS = {"origin_m", "allow_steep"}


def resolve_floor(spec: Any, params: PlatformParams, rng: np.random.Generator | None) -> Heightmap:
    """A heightmap from a floor spec: "flat", "random" (a map drawn from `rng`), a
    `Heightmap`, ``{"tilt": (sx, sy)}``, ``{"seed": S}`` (the random map drawn from seed S,
    an int >= 0) or a measured map ``{"path": ..., "spacing_m":
    ...[, "origin_m": (x0, y0)][, "allow_steep": True]}``, checked against the platform's
    floor by `ff_gym.floor.load_floor_map`."""
    floor = params.floor
    if isinstance(spec, Heightmap):
        return spec
    if spec == "flat":
        return flat_heightmap(floor)
    if spec == RANDOM_FLOOR and rng is not None:
        return random_heightmap(floor, rng)
    if isinstance(spec, dict) and set(spec) == {"tilt"}:
        tilt = np.asarray(spec["tilt"], dtype=float)
        if tilt.shape != (2,) or not np.all(np.isfinite(tilt)):
            raise HeightmapError(f"floor tilt must be 2 finite numbers, got {spec['tilt']!r}")
        return planar_heightmap(floor, (float(tilt[0]), float(tilt[1])))
    if isinstance(spec, dict) and set(spec) == {"seed"}:
        seed = spec["seed"]
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise HeightmapError(f"floor seed must be an integer >= 0, got {seed!r}")
        return random_heightmap(floor, np.random.default_rng(int(seed)))
    if isinstance(spec, dict) and MAP_KEYS <= set(spec) <= {*MAP_KEYS, *MAP_OPTIONAL_KEYS}:
        allow_steep = spec.get("allow_steep", False)
        if not isinstance(allow_steep, bool):
            raise HeightmapError(f"floor allow_steep must be True or False, got {allow_steep!r}")
        return load_floor_map(
            Path(spec["path"]), float(spec["spacing_m"]), floor, spec.get("origin_m"), allow_steep
        )
    raise HeightmapError(
        "floor must be 'flat', 'random', a Heightmap, {'tilt': (sx, sy)}, {'seed': S} or "
        f"{{'path': ..., 'spacing_m': ...[, 'origin_m': ...][, 'allow_steep': ...]}}, got {spec!r}"
    )


@dataclass(frozen=True)
class SimulatedEpisode:
    """One episode's checked settings: the platform, per-valve thrusts (None: the
    platform file's, or drawn with the spread around them), the floor (a `Heightmap`, or
    `RANDOM_FLOOR` to draw one at reset), the disturbances and the other bodies."""

    platform: PlatformParams
    valve_thrust_n: np.ndarray | None
    floor: Heightmap | str
    disturbances: tuple[Disturbance, ...]
    bodies: tuple[SceneBody, ...] | BodiesDraw = ()


class SimulatedPlant:
    """pymunk physics on a heightmap, seen through noisy sensors."""

    reset_options = SIMULATION_RESET_OPTIONS
    places_start = True

    def __init__(
        self,
        params: PlatformParams,
        floor: Any = RANDOM_FLOOR,
        floor_seed: int = 0,
        physics_options: PhysicsOptions | None = None,
        sensor_options: SensorOptions | None = None,
        disturbances: Sequence[Disturbance] = (),
        bodies: Sequence[SceneBody] = (),
    ):
        self.params = self.nominal_params = params
        self.physics_options = physics_options or PhysicsOptions()
        self.sensor_options = sensor_options or SensorOptions()
        self.heightmap = resolve_floor(floor, params, np.random.default_rng(floor_seed))
        self.disturbances = tuple(disturbances)
        self._check_disturbances(self.disturbances)
        self.bodies = self._checked_bodies(bodies)
        self._body_sensors: dict[str, Sensors] = {}
        self._build(params)

    def _build(self, params: PlatformParams) -> None:
        self.params = params
        self.physics = PlatformPhysics(params, self.heightmap, self.physics_options)
        dt = params.rates.physics_dt_s
        self.sensors = Sensors(params.sensors, self.sensor_options, dt)
        imu = params.sensors.imu
        self.imu = None if imu is None else Imu(imu, dt, self.sensor_options.noise)

    # ------------------------------------------------------------------------- reset

    def episode_options(
        self, options: dict[str, Any], task_disturbances: Sequence[Disturbance]
    ) -> SimulatedEpisode:
        """The episode's settings from the reset options; raises before anything changes."""
        disturbances = tuple(options.get("disturbances", self.disturbances))
        self._check_disturbances(disturbances)
        platform = self._checked_platform(options.get("platform"))
        floor_spec = options.get("floor")
        if floor_spec is None:
            floor: Heightmap | str = self.heightmap
        elif isinstance(floor_spec, str) and floor_spec == RANDOM_FLOOR:
            floor = RANDOM_FLOOR
        else:
            floor = resolve_floor(floor_spec, self.nominal_params, rng=None)
        return SimulatedEpisode(
            platform,
            self._checked_valve_thrust(options.get("valve_thrust_n"), platform),
            floor,
            (*task_disturbances, *disturbances),
            self._checked_bodies(options.get("bodies", self.bodies)),
        )

    def reset(
        self, rng: np.random.Generator, start: StartSpec, episode: SimulatedEpisode
    ) -> PlantStep:
        """Draw the episode (floor map, then the start, then thrust spread, sensor noise and
        the IMU's errors, in that order from `rng`) and place the platform."""
        if episode.floor == RANDOM_FLOOR:
            self.heightmap = random_heightmap(self.nominal_params.floor, rng)
        elif isinstance(episode.floor, Heightmap):
            self.heightmap = episode.floor
        if start is None:
            raise ValueError("the simulated plant needs a start state")
        start_state = start(rng) if callable(start) else start
        if episode.platform is not self.params:
            self._build(episode.platform)
        thrusters = self.params.thrusters
        thrust = np.array(thrusters.thrust_per_valve_n)
        if self.physics_options.thrust_spread:
            thrust = thrust + thrusters.thrust_spread_n * rng.standard_normal(thrusters.count)
            thrust = np.maximum(thrust, 0.0)
        if episode.valve_thrust_n is not None:
            thrust = episode.valve_thrust_n
        bodies = episode.bodies
        if callable(bodies):
            bodies = self._checked_bodies(bodies(rng, start_state))
        physics = self.physics
        physics.heightmap = self.heightmap
        physics.disturbances = list(episode.disturbances)
        physics.reset(start_state, thrust, bodies)
        state = physics.state
        self.sensors.reset(rng, (state[0], state[1], state[2], state[6]))
        self._body_sensors = {}
        dt = self.params.rates.physics_dt_s
        for name, (x, y, yaw, *_) in physics.others.items():
            sensors = Sensors(self.params.sensors, self.sensor_options, dt)
            sensors.reset(rng, (x, y, yaw, 0.0))
            self._body_sensors[name] = sensors
        if self.imu is not None:
            self.imu.reset(rng, state[5])
        return self._result(state, self.sensors.last)

    def _checked_platform(self, platform: Any) -> PlatformParams:
        """The episode's platform: the plant's own, or one differing only in body, thrust
        values and sensor noise (domain randomization; same spaces)."""
        if platform is None:
            return self.nominal_params
        if not isinstance(platform, PlatformParams):
            raise ValueError(f"reset option 'platform' must be PlatformParams, got {platform!r}")
        current = self.nominal_params
        fixed = {
            "floor": platform.floor == current.floor,
            "wheel": platform.wheel == current.wheel,
            "rates": platform.rates == current.rates,
            "thrusters.units": platform.thrusters.units == current.thrusters.units,
            "valve timing": (
                platform.thrusters.timing_limits_s == current.thrusters.timing_limits_s
            ),
            "sensors.pose": platform.sensors.pose == current.sensors.pose,
            "sensors.imu": platform.sensors.imu == current.sensors.imu,
        }
        for name, same in fixed.items():
            if not same:
                raise ValueError(
                    f"reset option 'platform' may change the body, thrust values and sensor "
                    f"noise only; its {name} differs from the env's"
                )
        return platform

    @staticmethod
    def _checked_valve_thrust(thrust: Any, platform: PlatformParams) -> np.ndarray | None:
        """Per-valve thrust (N) for the episode (e.g. 0 for a failed valve), or None."""
        if thrust is None:
            return None
        values = np.asarray(thrust, dtype=float)
        count = platform.thrusters.count
        if values.shape != (count,) or not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ValueError(
                f"reset option 'valve_thrust_n' must be {count} finite thrusts >= 0 N, "
                f"got {thrust!r}"
            )
        return values

    def _checked_bodies(self, bodies: Any) -> tuple[SceneBody, ...] | BodiesDraw:
        """The other bodies: `SceneBody` each, their names distinct from each other's and
        from the platform's; or a function drawing them (checked when it has drawn)."""
        if callable(bodies):
            return bodies
        if isinstance(bodies, (str, bytes)) or not isinstance(bodies, Sequence):
            raise ValueError(f"bodies must be a sequence of SceneBody, got {bodies!r}")
        names = [self.nominal_params.name]
        for body in bodies:
            if not isinstance(body, SceneBody):
                raise ValueError(f"bodies must be SceneBody each, got {body!r}")
            names.append(body.name)
        if len(set(names)) < len(names):
            raise ValueError(f"the bodies of a scene need distinct names, got {names}")
        return tuple(bodies)

    @staticmethod
    def _check_disturbances(disturbances: Sequence[Any]) -> None:
        for disturbance in disturbances:
            if not hasattr(disturbance, "impulse"):
                raise ValueError(f"disturbance {disturbance!r} has no impulse(t0, t1) method")

    # -------------------------------------------------------------------------- step

    def step(self, torque_nm: float, valves: tuple[bool, ...] | None) -> PlantStep:
        physics = self.physics
        if valves is None:
            physics.valves.hold()
        else:
            physics.valves.command(valves)
        physics.step(torque_nm)
        state = physics.state
        measurement = self.sensors.measure((state[0], state[1], state[2], state[6]))
        for name, (x, y, yaw, *_) in physics.others.items():
            self._body_sensors[name].measure((x, y, yaw, 0.0))
        if self.imu is not None:
            self.imu.step(physics.felt)
        return self._result(state, measurement)

    def sensor_readout(self) -> SensorReadout:
        """The pose's freshness and age and the IMU's latest samples (`SensorReadout`)."""
        imu = () if self.imu is None else self.imu.readout()
        return SensorReadout(self.sensors.fresh, self.sensors.age_s, imu)

    def body_age_s(self, name: str) -> float:
        """How long ago (s) the measured pose of the other body `name` was captured."""
        return self._body_sensors[name].age_s

    def _result(self, state: State, measurement: tuple[float, float, float, float]) -> PlantStep:
        valves = self.physics.valves
        return PlantStep(
            measurement,
            self.sensors.fresh,
            state,
            valves.commanded,
            valves.open_valve_seconds,
            valves.thrust_now_n,
            valves.open_time_s,
            valves.impulse_n_s,
            self.physics.wheel_torque_nm,
            extra=self._extra(),
        )

    def _extra(self) -> dict[str, Any]:
        timer = self.physics.valves.timer
        extra = {} if timer is None else timer.info(0)
        physics = self.physics
        if physics.others:
            extra["bodies"] = dict(physics.others)
            extra["contacts"] = [event.as_dict() for event in physics.new_contacts]
            extra["dockings"] = [event.as_dict() for event in physics.new_dockings]
            extra["measured_bodies"] = {
                name: sensors.last[:3] for name, sensors in self._body_sensors.items()
            }
            extra["measured_bodies_fresh"] = {
                name: sensors.fresh for name, sensors in self._body_sensors.items()
            }
        return extra

    def safety_stop(self, state: State) -> str | None:
        """Never: a simulated platform leaving the floor is the env's failure, not a stop."""
        return None

    def stop(self) -> None:
        """Close every valve now, whatever the timing limits (the wheel torque is the
        caller's next command)."""
        self.physics.valves.close()

    def close(self) -> None:
        """Nothing to release."""
