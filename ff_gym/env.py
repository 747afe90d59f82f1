"""FloatingPlatform: an air-bearing platform with 8 binary thrusters and a reaction wheel.

The platform of Bredenbeck et al. (ESA's REACSA): a 221.67 kg stack floating on a 4.8 m x
9.0 m epoxy floor, pushed by eight cold-gas valves (10 N each, open or closed for whole
100 ms slots) and turned by a reaction wheel. The floor is slightly uneven (up to 1 mm/m),
which pushes the platform with up to 2.2 N. Physics is pymunk at 100 Hz.

## Action space (``action_type``; see `ff_gym.actions`)

- ``"continuous"`` (default): ``Box(-1, 1, (9,), float32)``: ``a[0]`` wheel torque as a
  fraction of 0.5 N m, ``a[1 + i] > 0`` opens valve i.
- ``"multibinary"``: ``MultiBinary(10)``: eight valve bits, wheel +limit bit, -limit bit.
- ``"multidiscrete"``: ``MultiDiscrete([5, 2, 2, 2, 2, 2, 2, 2, 2])``: wheel torque level,
  then valve bits.

The wheel torque applies from this step on. A valve command is sampled at the start of
each 100 ms slot (steps 0, 10, 20, ...) and held for the whole slot; valve bits given on
other steps are ignored (``info["slot_phase"]`` tells where in the slot a step is; the
10 Hz decision wrapper of the RL tools hides this).

## Observation space

``Box(float64, (11,))``: what the sensors give, then the reference.

| index | meaning | unit |
|---|---|---|
| 0, 1 | measured x, y (motion capture, noisy) | m |
| 2 | measured yaw, wrapped to [-pi, pi) | rad |
| 3 | measured wheel speed (encoder, noisy) | rad/s |
| 4, 5, 6 | reference x, y, yaw (wrapped) | m, rad |
| 7, 8, 9 | reference xdot, ydot, thetadot | m/s, rad/s |
| 10 | reference wheel speed | rad/s |

No velocity is measured: use `ff_gym.wrappers.EstimatedState` for a filtered full state.

## Reward (per step, weights in `RewardWeights`)

    r = (Phi(s') - Phi(s))                      progress toward the reference
        - propellant * (valve-seconds opened this step)
        - wheel_effort * (tau / tau_max)^2 * dt
        - overspeed * max(0, |e_v| - speed_limit) * dt   metres travelled faster than the limit
        + success_bonus           once, when a goal task enters the success set
        + hold_reward * dt        each step inside the success set (stabilize, tracking)
        - failure_penalty         when the platform leaves the floor

with ``Phi = -(d + yaw_weight |e_yaw| + speed_weight |e_v| + yaw_rate_weight |e_w|)``
against the reference (true state, not the measurement).

## Episode end

- terminated: the platform leaves the floor (its rim crosses the floor's edge: failure),
  or a goal task enters the paper's success set (distance < 0.05 m, speed < 0.05 m/s,
  yaw error < 0.05 rad, yaw rate < 0.05 rad/s);
- truncated: the registered time limit, or a tracking task's end (trajectory + settle).

## Info (every step, and on reset)

``time_s``; ``state`` (true, yaw unwrapped); ``valves_open`` (the command
held in this slot); ``valve_thrust_n`` (thrust each valve delivered this step, after delay,
spread and decay); ``valve_open_time_s`` and ``valve_impulse_n_s`` (per valve, since
reset); ``commanded_input`` (u = [tau, f0..f7] as commanded, nominal thrust: what an
estimator should use); ``wheel_torque_nm`` (motor torque applied); the errors
``position_error_m``, ``speed_error_m_s``, ``yaw_error_rad``, ``yaw_rate_error_rad_s``;
``is_success``; ``off_floor``; ``measurement_fresh``; ``slot_phase``.

## Reset options

``reset(seed=..., options={...})`` accepts ``start_state`` and ``goal_state`` (3 pose
numbers at rest, or 7 state numbers), ``floor`` ("flat", "random" for a new map from the
env's generator, a `Heightmap`, ``{"path": ..., "spacing_m": ...}`` or ``{"tilt": (sx,
sy)}``), ``reference`` (tracking: ``{"times_s": ..., "states": ...}``) and
``disturbances`` (a list), ``platform`` (a `PlatformParams` for this episode that differs
from the env's only in body, thrust values and sensor noise: domain randomization; without
it an episode uses the env's own) and ``valve_thrust_n`` (each valve's thrust this episode,
N; 0 for a failed valve). Anything else, or a bad value, raises an error and leaves the env
as it was.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ff_gym.actions import make_action_form
from ff_gym.disturbances import Disturbance
from ff_gym.floor import (
    Heightmap,
    HeightmapError,
    flat_heightmap,
    load_heightmap,
    planar_heightmap,
    random_heightmap,
)
from ff_gym.params import PlatformParams, load_platform
from ff_gym.physics import PhysicsOptions, PlatformPhysics
from ff_gym.sensors import SensorOptions, Sensors, wrap_angle
from ff_gym.tasks import (
    GoalPoseTask,
    ReferenceTrajectory,
    StabilizeTask,
    SuccessThresholds,
    Task,
    TaskError,
    TrackingTask,
    as_state,
    straight_line_reference,
    task_errors,
)

RESET_OPTIONS = (
    "start_state",
    "goal_state",
    "floor",
    "reference",
    "disturbances",
    "platform",
    "valve_thrust_n",
)
# Bounds of a reference's velocities (observation space): far beyond what 20 N moves on the floor.
MAX_REFERENCE_SPEED_M_S = 2.0
MAX_REFERENCE_YAW_RATE_RAD_S = 2.0 * math.pi


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (see the env docstring)."""

    yaw_weight_m_per_rad: float = 1.0
    speed_weight_s: float = 2.0
    yaw_rate_weight_m_s_per_rad: float = 1.0
    propellant_per_valve_s: float = 0.1
    wheel_effort_per_s: float = 0.01
    success_bonus: float = 10.0
    hold_reward_per_s: float = 1.0
    failure_penalty: float = 10.0
    overspeed_per_m: float = 0.0
    speed_limit_m_s: float = 0.1


def make_task(task: str | Task, params: PlatformParams, reference: Any = None) -> Task:
    """A task object from its name ("goal", "stabilize", "tracking") or as given."""
    if not isinstance(task, str):
        return task
    if task == "goal":
        return GoalPoseTask()
    if task == "stabilize":
        return StabilizeTask()
    if task == "tracking":
        return TrackingTask(_as_reference(reference, params))
    raise ValueError(f"task must be 'goal', 'stabilize' or 'tracking', got {task!r}")


def _as_reference(reference: Any, params: PlatformParams) -> ReferenceTrajectory:
    if reference is None:
        return straight_line_reference(params.wheel.start_speed_rad_s)
    if isinstance(reference, ReferenceTrajectory):
        return reference
    if isinstance(reference, dict) and set(reference) == {"times_s", "states"}:
        return ReferenceTrajectory(reference["times_s"], reference["states"])
    raise TaskError("reference must be a ReferenceTrajectory or {'times_s': ..., 'states': ...}")


def resolve_floor(spec: Any, params: PlatformParams, rng: np.random.Generator | None) -> Heightmap:
    """A heightmap from a floor spec (see the env docstring); random maps draw from `rng`."""
    floor = params.floor
    if isinstance(spec, Heightmap):
        return spec
    if spec == "flat":
        return flat_heightmap(floor)
    if spec == "random" and rng is not None:
        return random_heightmap(floor, rng)
    if isinstance(spec, dict) and set(spec) == {"tilt"}:
        tilt = np.asarray(spec["tilt"], dtype=float)
        if tilt.shape != (2,) or not np.all(np.isfinite(tilt)):
            raise HeightmapError(f"floor tilt must be 2 finite numbers, got {spec['tilt']!r}")
        return planar_heightmap(floor, (float(tilt[0]), float(tilt[1])))
    if isinstance(spec, dict) and set(spec) in (
        {"path", "spacing_m"},
        {"path", "spacing_m", "origin_m"},
    ):
        return load_heightmap(Path(spec["path"]), float(spec["spacing_m"]), spec.get("origin_m"))
    raise HeightmapError(
        "floor must be 'flat', 'random', a Heightmap, {'tilt': (sx, sy)} or "
        f"{{'path': ..., 'spacing_m': ...}}, got {spec!r}"
    )


class FloatingPlatformEnv(gym.Env):
    """The floating platform as a Gymnasium env; see the module docstring for the contract."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}  # one frame a step

    def __init__(
        self,
        task: str | Task = "goal",
        platform: str | Path | PlatformParams | None = None,
        platform_overrides: dict[str, Any] | None = None,
        action_type: str = "continuous",
        wheel_levels: int = 5,
        floor: Any = "random",
        floor_seed: int = 0,
        thrust_spread: bool = False,
        thrust_decay: bool = False,
        valve_delay_s: float = 0.0,
        wheel_friction: bool = False,
        sensor_noise: bool = True,
        sensor_latency_s: float = 0.0,
        sensor_dropout: float = 0.0,
        reference: Any = None,
        disturbances: Sequence[Disturbance] = (),
        reward_weights: RewardWeights | None = None,
        success: SuccessThresholds | None = None,
        render_mode: str | None = None,
    ):
        if isinstance(platform, PlatformParams):
            if platform_overrides:
                raise ValueError("platform_overrides need a platform file, not PlatformParams")
            self.params = platform
        else:
            self.params = load_platform(platform, platform_overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        params = self.nominal_params = self.params
        self.task = make_task(task, params, reference)
        if isinstance(self.task, TrackingTask):
            self._fence = self._floor_fence(params)
            self._check_reference(self.task.reference.states, "reference")
        self.reward_weights = reward_weights or RewardWeights()
        self.success = success or SuccessThresholds()
        extra = {"wheel_levels": wheel_levels} if action_type == "multidiscrete" else {}
        self.action_form = make_action_form(
            action_type, params.thrusters.count, params.wheel.torque_limit_nm, **extra
        )
        self.action_space = self.action_form.space
        self.observation_space = self._make_observation_space()
        self.physics_options = PhysicsOptions(
            thrust_spread, thrust_decay, valve_delay_s, wheel_friction
        )
        self.sensor_options = SensorOptions(sensor_noise, sensor_latency_s, sensor_dropout)
        self.dt = params.rates.physics_dt_s
        self._steps_per_slot = params.rates.steps_per_valve_slot
        self.heightmap = resolve_floor(floor, params, np.random.default_rng(floor_seed))
        self._physics = PlatformPhysics(params, self.heightmap, self.physics_options)
        self._sensors = Sensors(params.sensors, self.sensor_options, self.dt)
        self._extra_disturbances = list(disturbances)
        self._fence = self._floor_fence(params)
        self._nominal_thrust = params.thrusters.nominal_thrust_n
        self._renderer = None
        self._trail: list[tuple[float, float]] = []
        self._step_index = 0
        self._goal: tuple[float, ...] = self.task.default_goal(params.wheel.start_speed_rad_s)
        self._episode_ready = False

    # ----------------------------------------------------------------------------- spaces

    @staticmethod
    def _floor_fence(params: PlatformParams) -> tuple[float, float]:
        """Largest |x|, |y| of the centre with the platform's rim still on the floor."""
        half_x, half_y = params.floor.size_m[0] / 2, params.floor.size_m[1] / 2
        return half_x - params.body.radius_m, half_y - params.body.radius_m

    def _make_observation_space(self) -> spaces.Box:
        half_x, half_y = (s / 2 + 1.0 for s in self.params.floor.size_m)
        wheel = 2.0 * self.params.wheel.rated_speed_rad_s
        speed, rate = MAX_REFERENCE_SPEED_M_S, MAX_REFERENCE_YAW_RATE_RAD_S
        measured = [half_x, half_y, math.pi, wheel]
        reference = [half_x, half_y, math.pi, speed, speed, rate, wheel]
        high = np.array(measured + reference)
        return spaces.Box(-high, high, dtype=np.float64)

    # ------------------------------------------------------------------------------ reset

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option {unknown[0]!r}; known: {list(RESET_OPTIONS)}")
        # Validate everything before any state changes (the seed included).
        wheel_speed = self.params.wheel.start_speed_rad_s
        task = self.task
        if "reference" in options:
            if not isinstance(task, TrackingTask):
                raise ValueError("reset option 'reference' needs the tracking task")
            task = TrackingTask(_as_reference(options["reference"], self.params), task.settle_s)
            self._check_reference(task.reference.states, "reference")
        start, goal = self._pose_options(options)
        disturbances = list(options.get("disturbances", self._extra_disturbances))
        for disturbance in disturbances:
            if not hasattr(disturbance, "impulse"):
                raise ValueError(f"disturbance {disturbance!r} has no impulse(t0, t1) method")
        platform = self._checked_platform(options.get("platform"))
        valve_thrust = self._checked_valve_thrust(options.get("valve_thrust_n"), platform)
        floor_spec = options.get("floor")
        heightmap = self.heightmap
        if floor_spec is not None and not (isinstance(floor_spec, str) and floor_spec == "random"):
            heightmap = resolve_floor(floor_spec, self.params, rng=None)

        super().reset(seed=seed)
        rng = self.np_random
        if isinstance(floor_spec, str) and floor_spec == "random":
            heightmap = random_heightmap(self.params.floor, rng)
        if start is None:
            start = task.sample_start(rng, wheel_speed)
        if goal is None:
            goal = task.default_goal(wheel_speed)
        self.task, self._goal, self.heightmap = task, goal, heightmap
        if platform is not self.params:
            self._use_platform(platform)
        thrusters = self.params.thrusters
        thrust = np.full(thrusters.count, thrusters.nominal_thrust_n)
        if self.physics_options.thrust_spread:
            thrust = thrust + thrusters.thrust_spread_n * rng.standard_normal(thrusters.count)
            thrust = np.maximum(thrust, 0.0)
        if valve_thrust is not None:
            thrust = valve_thrust
        physics = self._physics
        physics.heightmap = heightmap
        physics.disturbances = [*task.disturbances(), *disturbances]
        physics.reset(start, thrust)
        self._latch(physics.valves.commanded)
        self._step_index = 0
        self._end_time_s = task.end_time_s()
        state = physics.state
        self._sensors.reset(rng, (state[0], state[1], state[2], state[6]))
        reference = self._reference_at(0.0)
        errors = task_errors(state, reference)
        self._potential = self._potential_of(errors)
        self._episode_ready = True
        self._trail = [(state[0], state[1])]
        if self._renderer is not None:
            self._renderer.set_floor(heightmap)
        measurement = self._sensors.last
        info = self._info(state, errors, errors.within(self.success), 0.0, off_floor=False)
        if self.render_mode == "human":
            self.render()
        return self._observation(measurement, reference), info

    def _pose_options(
        self, options: dict[str, Any]
    ) -> tuple[tuple[float, ...] | None, tuple[float, ...] | None]:
        """The ``start_state`` and ``goal_state`` options, checked (None where not given)."""
        wheel_speed = self.params.wheel.start_speed_rad_s
        start = goal = None
        if "start_state" in options:
            start = as_state(options["start_state"], "start_state", wheel_speed)
            self._check_on_floor(start, "start_state")
            self._check_wheel_speed(start, "start_state")
        if "goal_state" in options:
            goal = as_state(options["goal_state"], "goal_state", wheel_speed)
            self._check_reference(np.array([goal]), "goal_state")
        return start, goal

    def _checked_platform(self, platform: Any) -> PlatformParams:
        """The episode's platform: the env's own (``nominal_params``), or one differing only
        in body, thrust values and sensor noise (domain randomization; same spaces)."""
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
        }
        for name, same in fixed.items():
            if not same:
                raise ValueError(
                    f"reset option 'platform' may change the body, thrust values and sensor "
                    f"noise only; its {name} differs from the env's"
                )
        return platform

    def _checked_valve_thrust(self, thrust: Any, platform: PlatformParams) -> np.ndarray | None:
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

    def _use_platform(self, platform: PlatformParams) -> None:
        """Rebuild the physics and sensors for another platform of the same shape."""
        self.params = platform
        self._physics = PlatformPhysics(platform, self.heightmap, self.physics_options)
        self._sensors = Sensors(platform.sensors, self.sensor_options, self.dt)
        self._nominal_thrust = platform.thrusters.nominal_thrust_n

    def _check_on_floor(self, state: tuple[float, ...], name: str) -> None:
        if abs(state[0]) > self._fence[0] or abs(state[1]) > self._fence[1]:
            raise ValueError(
                f"{name} ({state[0]:.3f}, {state[1]:.3f}) is off the floor: the centre must lie "
                f"within |x| <= {self._fence[0]:.3f} m, |y| <= {self._fence[1]:.3f} m"
            )

    def _check_reference(self, states: np.ndarray, name: str) -> None:
        """A reference must stay on the floor and within the observation space's bounds."""
        for row in states:
            self._check_on_floor(row, name)
            self._check_wheel_speed(row, name)
            if math.hypot(row[3], row[4]) > MAX_REFERENCE_SPEED_M_S:
                raise ValueError(f"{name} speed exceeds {MAX_REFERENCE_SPEED_M_S} m/s")
            if abs(row[5]) > MAX_REFERENCE_YAW_RATE_RAD_S:
                raise ValueError(f"{name} yaw rate exceeds {MAX_REFERENCE_YAW_RATE_RAD_S} rad/s")

    def _check_wheel_speed(self, state: tuple[float, ...], name: str) -> None:
        rated = self.params.wheel.rated_speed_rad_s
        if abs(state[6]) > rated:
            raise ValueError(f"{name} wheel speed {state[6]} exceeds the rated {rated} rad/s")

    # ------------------------------------------------------------------------------- step

    def step(self, action):
        torque_nm, valves = self.action_form.decode(action)  # raises before anything changes
        if not self._episode_ready:
            raise RuntimeError("call reset() before step(), and again after an episode ends")
        physics = self._physics
        if self._step_index % self._steps_per_slot == 0 and valves != physics.valves.commanded:
            self._latch(valves)
        physics.step(torque_nm)
        self._step_index += 1
        time_s = self._step_index * self.dt
        state = physics.state
        x, y = state[0], state[1]
        measurement = self._sensors.measure((x, y, state[2], state[6]))
        reference = self._reference_at(time_s)
        errors = task_errors(state, reference)
        off_floor = abs(x) > self._fence[0] or abs(y) > self._fence[1]
        success = errors.within(self.success)
        reward = self._reward(
            errors, success, physics.valves.open_valve_seconds, torque_nm, failed=off_floor
        )
        terminated = off_floor or (success and self.task.terminate_on_success)
        truncated = time_s >= self._end_time_s - 1e-9
        if terminated or truncated:
            self._episode_ready = False
        if self.render_mode is not None:
            if self._step_index % self._steps_per_slot == 0:  # 10 Hz trail: bounded, smooth
                self._trail.append((x, y))
            if self.render_mode == "human":
                self.render()
        info = self._info(state, errors, success, torque_nm, off_floor)
        return self._observation(measurement, reference), reward, terminated, truncated, info

    def _reward(
        self, errors: Any, success: bool, valve_seconds: float, torque_nm: float, failed: bool
    ) -> float:
        """The step's reward (see the module docstring); advances the progress potential."""
        weights = self.reward_weights
        potential = self._potential_of(errors)
        torque_fraction = torque_nm / self.params.wheel.torque_limit_nm
        overspeed_m_s = max(0.0, errors.speed_m_s - weights.speed_limit_m_s)
        reward = (
            potential
            - self._potential
            - weights.propellant_per_valve_s * valve_seconds
            - weights.wheel_effort_per_s * torque_fraction * torque_fraction * self.dt
            - weights.overspeed_per_m * overspeed_m_s * self.dt
        )
        self._potential = potential
        if success:
            reward += (
                weights.success_bonus
                if self.task.terminate_on_success
                else weights.hold_reward_per_s * self.dt
            )
        if failed:
            reward -= weights.failure_penalty
        return reward

    def _latch(self, valves: tuple[bool, ...]) -> None:
        """Command the valves for the slot that starts now; cache what info reports of it."""
        self._physics.valves.command(valves)
        self._valves_open = np.array(valves)
        self._commanded_input = np.array((0.0, *[self._nominal_thrust * v for v in valves]))

    def _reference_at(self, time_s: float) -> tuple[float, ...]:
        if isinstance(self.task, TrackingTask):
            return self.task.reference(time_s)
        return self._goal

    def _potential_of(self, errors) -> float:
        weights = self.reward_weights
        return -(
            errors.position_m
            + weights.yaw_weight_m_per_rad * abs(errors.yaw_rad)
            + weights.speed_weight_s * errors.speed_m_s
            + weights.yaw_rate_weight_m_s_per_rad * abs(errors.yaw_rate_rad_s)
        )

    def _observation(
        self, measurement: tuple[float, ...], reference: tuple[float, ...]
    ) -> np.ndarray:
        rx, ry, ryaw, rvx, rvy, rw, rwheel = reference
        return np.array((*measurement, rx, ry, wrap_angle(ryaw), rvx, rvy, rw, rwheel))

    def _info(self, state, errors, success: bool, torque_command_nm: float, off_floor: bool):
        valves = self._physics.valves
        commanded_input = self._commanded_input.copy()
        commanded_input[0] = torque_command_nm
        return {
            "time_s": self._step_index * self.dt,
            "state": np.array(state),
            "valves_open": self._valves_open.copy(),
            "valve_thrust_n": valves.thrust_now_n.copy(),
            "valve_open_time_s": valves.open_time_s.copy(),
            "valve_impulse_n_s": valves.impulse_n_s.copy(),
            "commanded_input": commanded_input,
            "wheel_torque_nm": self._physics.wheel_torque_nm,
            "position_error_m": errors.position_m,
            "speed_error_m_s": errors.speed_m_s,
            "yaw_error_rad": errors.yaw_rad,
            "yaw_rate_error_rad_s": errors.yaw_rate_rad_s,
            "is_success": success,
            "off_floor": off_floor,
            "measurement_fresh": self._sensors.fresh,
            "slot_phase": self._step_index % self._steps_per_slot,
        }

    # ----------------------------------------------------------------------------- render

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to the env")
            return None
        from ff_gym.rendering import TopViewRenderer

        if self._renderer is None:
            self._renderer = TopViewRenderer(
                self.params, self.render_mode, self.metadata["render_fps"]
            )
            self._renderer.set_floor(self.heightmap)
        physics = self._physics
        return self._renderer.draw(
            state=physics.state,
            reference=self._reference_at(self._step_index * self.dt),
            valve_thrust_n=physics.valves.thrust_now_n.tolist(),
            nominal_thrust_n=self._nominal_thrust,
            trail=self._trail,
            time_s=self._step_index * self.dt,
        )

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
