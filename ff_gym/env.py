"""FloatingPlatform: an air-bearing platform with binary thrusters and a reaction wheel.

By default the platform of Bredenbeck et al. (ESA's REACSA): a 221.67 kg stack floating
on a 4.8 m x 9.0 m epoxy floor, pushed by eight cold-gas valves (10 N each, open or closed
for whole 100 ms slots) and turned by a reaction wheel. The floor is slightly uneven (up
to 1 mm/m), which pushes the platform with up to 2.2 N. The env steps a plant
(`ff_gym.plant`): by default `ff_gym.simulated_plant.SimulatedPlant`, pymunk at the
platform's physics rate (100 Hz on REACSA); `hardware.env` steps the real platform through
the same env. Another platform file (``platform=``) sets every count, size and rate below;
the numbers given are REACSA's (n = 8 valves, 10 steps a slot). What an episode asks
is its task (``task=``, a name in `ff_gym.tasks.TASKS`; one Gymnasium id each,
`ff_gym.TASK_IDS`): reach a pose or a position, pass waypoints, avoid keep-out discs,
hold a pose, track a trajectory or a velocity.

## Action space (``action_type``; see `ff_gym.actions`)

- ``"continuous"`` (default): ``Box(-1, 1, (9,), float32)``: ``a[0]`` wheel torque as a
  fraction of 0.5 N m, ``a[1 + i] > 0`` opens valve i.
- ``"multibinary"``: ``MultiBinary(10)``: eight valve bits, wheel +limit bit, -limit bit.
- ``"multidiscrete"``: ``MultiDiscrete([5, 2, 2, 2, 2, 2, 2, 2, 2])``: wheel torque level,
  then valve bits.

The wheel torque applies from this step on. A valve command is sampled at the start of
each 100 ms slot (steps 0, 10, 20, ...) and held for the whole slot; valve bits given on
other steps are ignored (``info["slot_phase"]`` tells where in the slot a step is; the
10 Hz decision wrapper of the RL tools hides this). Where the platform file gives valve
timing limits (``thrusters.min_on_time_s``, ``max_on_time_s``, ``min_off_time_s``), the
plant makes each slot's command the nearest legal one (`ff_gym.valve_timing`): a valve
closed too soon stays open, one open for the maximum on-time closes, one reopened too
soon stays closed (the 10 Hz decision wrapper sends only legal commands already).

## Observation space

``Box(float64, (11 + k,))``: what the sensors give, then the reference, then the task's k
entries (`ff_gym.tasks`: none on most tasks; the waypoint tasks' next target and how many
follow, 4; the obstacle task's discs, 15; the dock task's target as motion capture sees
it, 6).

| index | meaning | unit |
|---|---|---|
| 0, 1 | measured x, y (motion capture, noisy) | m |
| 2 | measured yaw, wrapped to [-pi, pi) | rad |
| 3 | measured wheel speed (encoder, noisy) | rad/s |
| 4, 5, 6 | reference x, y, yaw (wrapped) | m, rad |
| 7, 8, 9 | reference xdot, ydot, thetadot | m/s, rad/s |
| 10 | reference wheel speed | rad/s |

No velocity is measured: use `ff_gym.wrappers.EstimatedState` for a filtered full state.
The measured pose is the last one delivered: every step by default; with the platform
file's ``sensors.pose`` table at its rate, after its latency, with its dropouts, outages
and occlusion zones (`ff_gym.sensors`; ``info["measurement_fresh"]`` says whether a new
pose arrived, while the wheel speed is new every step).

With ``observe_sensors=True`` (constructor; default False, the observation above) the
observation ends with m more entries, ``Box(float64, (11 + k + m,))``: m = 2, and 7 with
the platform file's ``sensors.imu`` table (`ff_gym.imu`):

| index | meaning | unit |
|---|---|---|
| 11 + k | 1.0 when a new pose arrived at this step, else 0.0 | |
| 12 + k | age of the measured pose (since its capture) | s |
| 13 + k | gyro: its latest sample of the yaw rate | rad/s |
| 14 + k | its age (since its sample interval ended) | s |
| 15 + k, 16 + k | accelerometer: its latest sample of the specific force, body x, y | m/s^2 |
| 17 + k | its age | s |

The option needs a plant that reports its sensors (`ff_gym.plant.SensorReadout`: the
simulated plant, and the link plant of the hardware env); `EstimatedState` takes them on a
platform file with an IMU only (its inertial filter's input,
`ff_gym.wrappers.fused_sensor_entries`).
The reference is the target being judged (a pose task's goal; a waypoint task's current
target, the next one from the step that passes it) or a tracking task's reference now.

## Reward (per step, weights in `RewardWeights`)

    r = (Phi(s') - Phi(s))                      progress toward the reference
        - propellant * (valve-seconds opened this step)
        - wheel_effort * (tau / tau_max)^2 * dt
        - overspeed * max(0, |e_v| - speed_limit) * dt   metres travelled faster than the limit
        - wheel_band * dt         while |wheel speed| is outside [low, high] x rated (default
                                  25-75%, the planner's band; price 0 by default)
        + success_bonus           once, when a goal task first enters the success set
        + hold_reward * dt        each step inside the success set (stabilize, tracking)
        - failure_penalty         when the platform leaves the floor

        + waypoint_bonus          when a waypoint task passes an earlier target

with ``Phi = -(d + yaw_weight |e_yaw| + speed_weight |e_v| + yaw_rate_weight |e_w|)``
against the reference (true state, not the measurement), keeping only the terms that the
current target's thresholds judge (the position task's goal and the waypoints have no
heading term unless they judge heading, a waypoint no speed terms, the velocity task no
pose terms); a passed waypoint restarts Phi toward the next target. During a goal task's hold window
(``success_hold_s``, below) every step pays the same terms but the success bonus, which
was paid once, at the first entry; no hold reward. Behind a speed shield
(`ff_gym.wrappers.SpeedShield`, and the batched learning env's) each decision also pays
``shielded_per_valve_s`` per valve-second the shield closed: commanded valve time that
never opened, priced so that an agent learns not to lean on the shield.

## Success sets

``success_sets`` (constructor; default: the task's first, ``paper`` on every task but
docking's ``capture``) names the task's success sets
(`ff_gym.tasks.success`: ``paper``, and ``roboran`` on the scoreboard's tasks) judged every
step, each against its own current target; the first one is the episode's: it chooses the
reference, the reward's targets and bonuses, ``is_success`` and ``success_time_s``.
``success`` (thresholds) replaces the first set's final thresholds.

## Episode end

- terminated: the platform leaves the floor (its rim crosses the floor's edge: failure),
  or its rim touches a keep-out disc (failure), or a task that ends on success has met
  every judged success set (the paper's, by default: distance < 0.05 m, speed < 0.05 m/s,
  yaw error < 0.05 rad, yaw rate < 0.05 rad/s on entering); with a hold window ``success_hold_s``
  = S > 0 (the constructor's, for every episode, or the reset option's, for one), a goal
  episode instead runs on for S seconds (rounded up to whole steps) after it first
  entered the set, in or out of it, and is terminated then (``info["is_success"]`` at that
  step: inside the set at the end of the hold); the floor's edge, a safety stop and the
  time limit still end it earlier. Default 0: terminated on entering, as the paper;
- terminated too, on the dock task (`ff_gym.tasks.docking`): a contact with the target
  other than the probe's capture inside the envelope (failure), or the stack held at rest
  for 10 s after the capture (success);
- terminated too: the plant stops the episode for safety (``info["safety_stop"]`` says
  why; on the real platform: stale measurements, the geofence, the speed limit, the
  propellant budget; never in simulation);
- truncated: the time limit ``max_episode_s`` (default per task: 150 s to reach a goal,
  120 s to stabilize, 200 s past obstacles), or the course's own (a waypoint course's, a
  tracking task's end: trajectory + settle, a velocity profile's end), or on the docking
  tasks the passive target leaving the floor before the capture
  (``info["docking"]["ended"]``; not when the same step terminates).

## Info (every step, and on reset)

``time_s``; ``state`` (true, yaw unwrapped); ``valves_open`` (the command held in this
slot, as the valve timing limits leave it); ``valve_thrust_n`` (thrust each valve
delivered this step, after delay, spread and decay); ``valve_open_time_s`` and
``valve_impulse_n_s`` (per valve, since reset); ``commanded_input`` (u = [tau, f0..f7] as
commanded, each valve's thrust, delay and timing limits as the platform file gives them,
no spread, decay or extra delay: what an estimator should use,
`ff_gym.physics.CommandedInput`); ``wheel_torque_nm`` (motor torque applied); the errors
``position_error_m``, ``speed_error_m_s``, ``yaw_error_rad``, ``yaw_rate_error_rad_s``;
``is_success``; ``off_floor``; ``measurement_fresh``; ``slot_phase``; ``safety_stop``
(None, or why the plant stopped the episode); ``success_time_s`` (when this episode first
met its first success set, s; None until it has, on every task); ``success_hold_s`` (this
episode's hold window, s); ``success_sets`` ({name: met so far}; a fraction set: on the
steps so far); ``targets_passed`` ({name: the index of the target it judges});
``clearance_m`` (the smallest distance so far between the rim and a keep-out disc, m; inf
without discs); on a task with other bodies (docking) ``docking`` (``captured``, the
``capture``'s docking event, the ``failure`` if one ended the episode, what else ``ended``
it) and the plant's
``bodies``, ``contacts``, ``dockings``, ``measured_bodies``; and on the simulated plant
of a platform file with valve timing limits, ``valve_timing`` (how many valves each rule
changed at this step, {``min_on_time``, ``max_on_time``, ``min_off_time``: count},
non-zero only at a slot's start) and
``valve_timing_episode`` (the same since reset). Where the plant has no true state (the
real platform), ``state`` and the errors come from
`ff_gym.estimation.StateEstimator` driven by the commanded input; on a docking task, from
the capture on, from a `StateEstimator` of the latched stack instead
(`ff_gym.tasks.docking.StackFrame`: the platform and the target as one platform about
their centre of mass, at the docked pose), fed the measured pose moved to the stack's
centre, started at the stack centre's pose and rates of the platform's estimate at the
capture (its covariance the filter's reset prior), and turned back into the platform's
state (rigid body): ``state``, the errors and the observation keep their meaning. With a
true state nothing of this runs.

## Reset options

``reset(seed=..., options={...})`` accepts ``start_state`` and ``goal_state`` (3 pose
numbers at rest, or 7 state numbers), ``reference`` (tracking: ``{"times_s": ...,
"states": ...}``) and ``course`` (instead of the drawn one: ``{"targets": (m, 3) poses at
rest or (m, 7) states, "discs": (k, 3) x, y, radius}``, on a task without a reference) for
every plant, and the plant's own (`ff_gym.simulated_plant`):
``floor`` ("flat", "random" for a new map from the env's generator, a `Heightmap`, a
measured map ``{"path": ..., "spacing_m": ...}`` with optional ``origin_m`` and
``allow_steep``, checked against the platform's floor (see docs/floor_maps.md), or
``{"tilt": (sx, sy)}`` or ``{"seed": S}``, the random map drawn from seed S),
``success_hold_s`` (this episode's hold window, s >= 0; > 0 only on a task that ends on
success: the goal task),
``disturbances`` (a list), ``platform`` (a `PlatformParams` for
this episode that differs from the env's only in body, thrust values and sensor noise:
domain randomization; without it an episode uses the env's own) and ``valve_thrust_n``
(each valve's thrust this episode, N; 0 for a failed valve). Anything else, or a bad
value, raises an error and leaves the env as it was.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ff_gym.actions import make_action_form
from ff_gym.checked import checked_arguments
from ff_gym.disturbances import Disturbance
from ff_gym.estimation import StateEstimator
from ff_gym.geometry import wrap_angle
from ff_gym.params import PlatformParams, load_platform
from ff_gym.physics import CommandedInput, PhysicsOptions
from ff_gym.plant import Plant, PlantStep, StartSpec
from ff_gym.sensors import SensorOptions
from ff_gym.simulated_plant import RANDOM_FLOOR, SimulatedPlant
from ff_gym.tasks import (
    Course,
    SceneOutcome,
    SceneTask,
    SetJudge,
    SuccessSet,
    SuccessThresholds,
    Task,
    TaskErrors,
    as_state,
    disc_clearance_m,
    given_course,
    make_task,
    task_errors,
)
from ff_gym.tasks.docking import StackFrame

ENV_RESET_OPTIONS = ("start_state", "goal_state", "reference", "course", "success_hold_s")
MEASUREMENT_SIZE = 4  # observation: measured x, y, yaw, wheel speed; then the reference
MAX_TARGETS_FOLLOWING = 10.0  # bound of a task's observed entries (positions bound them too)
# Bounds of a reference's velocities (observation space): far beyond what 20 N moves on the floor.
MAX_REFERENCE_SPEED_M_S = 2.0
MAX_REFERENCE_YAW_RATE_RAD_S = 2.0 * math.pi
PlantFactory = Callable[[PlatformParams], Plant]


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
    shielded_per_valve_s: float = 0.0
    waypoint_bonus: float = 2.0
    wheel_band_per_s: float = 0.0
    wheel_band_low_fraction: float = 0.25
    wheel_band_high_fraction: float = 0.75


def floor_fence(params: PlatformParams) -> tuple[float, float]:
    """Largest |x|, |y| (m) of the centre with the platform's rim still on the floor."""
    return params.floor.fence_m(params.body.radius_m)


def check_on_floor(state: Sequence[float], fence: tuple[float, float], name: str) -> None:
    """ValueError naming `name` unless the centre (x, y) = state[:2] is within `fence`
    (`floor_fence`)."""
    if abs(state[0]) > fence[0] or abs(state[1]) > fence[1]:
        raise ValueError(
            f"{name} ({state[0]:.3f}, {state[1]:.3f}) is off the floor: the centre must lie "
            f"within |x| <= {fence[0]:.3f} m, |y| <= {fence[1]:.3f} m"
        )


def checked_success_hold_s(value: Any, task: Task) -> float:
    """A hold window (s) for `task`, checked: a finite number >= 0, and > 0 only on a task
    that ends on success (ValueError naming the problem)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
        raise ValueError(f"success_hold_s must be a number of seconds >= 0, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"success_hold_s must be finite, got {value!r}")
    if value > 0 and not task.terminate_on_success:
        raise ValueError(
            f"success_hold_s needs a task that ends on success (goal); the {task.name!r} task "
            "never ends on success"
        )
    return float(value)


def hold_steps(success_hold_s: float, dt: float) -> int:
    """Whole steps of a hold window: `success_hold_s` rounded up (1e-9 steps of slack)."""
    return math.ceil(success_hold_s / dt - 1e-9)


ALL_JUDGED = (1.0, 1.0, 1.0, 1.0)  # a target whose thresholds judge every error


def progress_potential(weights: RewardWeights, errors: TaskErrors, judged: Any = ALL_JUDGED) -> Any:
    """Phi of the reward (see the module docstring): floats, or arrays of many platforms.
    `judged` (`SuccessThresholds.judged`: position, speed, yaw, yaw rate; 1.0 or 0.0, or
    arrays) keeps the terms the current target's thresholds judge."""
    return -(
        judged[0] * errors.position_m
        + weights.yaw_weight_m_per_rad * judged[2] * abs(errors.yaw_rad)
        + weights.speed_weight_s * judged[1] * errors.speed_m_s
        + weights.yaw_rate_weight_m_s_per_rad * judged[3] * abs(errors.yaw_rate_rad_s)
    )


def chosen_success_sets(
    task: Task, names: Sequence[str], success: SuccessThresholds | None
) -> tuple[SuccessSet, ...]:
    """The task's success sets named (the first judges the episode; `success`, if given,
    replaces its final thresholds); ValueError naming an unknown or repeated one."""
    if isinstance(names, str) or not names:
        raise ValueError(f"success_sets must be a non-empty sequence of names, got {names!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"success_sets names a set twice: {list(names)}")
    unknown = [name for name in names if name not in task.success_sets]
    if unknown:
        raise ValueError(
            f"the {task.name!r} task has no success set {unknown[0]!r}; it has "
            f"{list(task.success_sets)}"
        )
    sets = [task.success_sets[name] for name in names]
    if success is not None:
        sets[0] = dataclasses.replace(sets[0], final=success)
    return tuple(sets)


def step_reward(
    weights: RewardWeights,
    potential_change: Any,
    errors: TaskErrors,
    success: Any,
    valve_seconds: Any,
    torque_fraction: Any,
    dt: float,
    terminate_on_success: bool,
    failed: Any,
    wheel_speed_fraction: Any = 0.5,
) -> Any:
    """One step's reward (see the module docstring) from its terms: floats and bools, or
    arrays of many platforms; `wheel_speed_fraction` is |wheel speed| / rated after the
    step."""
    overspeed_m_s = errors.speed_m_s - weights.speed_limit_m_s
    bonus = weights.success_bonus if terminate_on_success else weights.hold_reward_per_s * dt
    reward = (
        potential_change
        - weights.propellant_per_valve_s * valve_seconds
        - weights.wheel_effort_per_s * torque_fraction * torque_fraction * dt
        - weights.overspeed_per_m * ((overspeed_m_s > 0) * overspeed_m_s) * dt
        + success * bonus
        - failed * weights.failure_penalty
    )
    if weights.wheel_band_per_s:  # priced: the band's array operations only then
        outside_band = (wheel_speed_fraction < weights.wheel_band_low_fraction) | (
            wheel_speed_fraction > weights.wheel_band_high_fraction
        )
        reward = reward - weights.wheel_band_per_s * outside_band * dt
    return reward


class FloatingPlatformEnv(gym.Env):
    """The floating platform as a Gymnasium env; see the module docstring for the contract.

    ``plant`` (a function of the `PlatformParams` returning a `ff_gym.plant.Plant`) chooses
    what is stepped; without it the env builds a `SimulatedPlant` from the simulation
    options (``floor``, ``floor_seed``, ``thrust_spread``, ``thrust_decay``,
    ``valve_delay_s``, ``wheel_friction``, ``sensor_noise``, ``sensor_latency_s``,
    ``sensor_dropout``, ``disturbances``), which another plant does not take.
    ``valve_delay_s`` is extra delay (s) beyond the platform file's
    ``thrusters.valve_delay_s``; `ff_gym.physics.PhysicsOptions` has the others.
    ``success_hold_s`` is every episode's hold window (see the module docstring).
    ``observe_sensors`` appends the pose's freshness and age and the IMU's latest samples
    to the observation (see the module docstring). Every
    option is checked against its annotation before anything is built
    (`ff_gym.checked`): a wrong type raises one `TypeError` naming the option.
    """

    # One frame a step: 100 on REACSA; each env sets its own platform's physics rate.
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    @checked_arguments
    def __init__(
        self,
        task: str | Task = "goal",
        platform: str | Path | PlatformParams | None = None,
        platform_overrides: dict[str, Any] | None = None,
        action_type: str = "continuous",
        wheel_levels: int = 5,
        reference: Any = None,
        reward_weights: RewardWeights | None = None,
        success: SuccessThresholds | None = None,
        max_episode_s: float | None = None,
        render_mode: str | None = None,
        plant: PlantFactory | None = None,
        success_hold_s: float = 0.0,
        success_sets: Sequence[str] | None = None,
        observe_sensors: bool = False,
        **simulation: Any,
    ):
        if isinstance(platform, PlatformParams):
            if platform_overrides:
                raise ValueError("platform_overrides need a platform file, not PlatformParams")
            params = platform
        else:
            params = load_platform(platform, platform_overrides)
        self.params = self.nominal_params = params
        self.metadata = {**self.metadata, "render_fps": round(params.rates.physics_hz)}
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.task = make_task(task, params, reference)
        if isinstance(self.task, SceneTask):
            self.task.check_platform(params)
        self._fence = floor_fence(params)
        self._radius_m = params.body.radius_m
        self._rated_wheel_speed = params.wheel.rated_speed_rad_s
        self.check_reference(self.task.reference_states(), "reference")
        self.reward_weights = reward_weights or RewardWeights()
        if success_sets is None:
            success_sets = list(self.task.success_sets)[:1]
        self.success_sets = chosen_success_sets(self.task, success_sets, success)
        self.success = self.success_sets[0].final
        if max_episode_s is None:
            max_episode_s = self.task.episode_s
        if not max_episode_s > 0:
            raise ValueError(f"max_episode_s must be > 0, got {max_episode_s}")
        self.max_episode_s = float(max_episode_s)
        self.success_hold_s = checked_success_hold_s(success_hold_s, self.task)
        extra = {"wheel_levels": wheel_levels} if action_type == "multidiscrete" else {}
        self.action_form = make_action_form(
            action_type, params.thrusters.count, params.wheel.torque_limit_nm, **extra
        )
        self.action_space = self.action_form.space
        self.observe_sensors = observe_sensors
        self._sensor_size = len(self._sensor_bounds()[0]) if observe_sensors else 0
        self.observation_space = self._make_observation_space()
        self.dt = params.rates.physics_dt_s
        self._steps_per_slot = params.rates.steps_per_valve_slot
        if plant is None:
            self.plant: Plant = _simulated_plant(params, **simulation)
        elif simulation:
            raise ValueError(
                f"{sorted(simulation)[0]!r} is a simulation option; this env's plant is given"
            )
        else:
            self.plant = plant(params)
        if observe_sensors and not hasattr(self.plant, "sensor_readout"):
            raise ValueError(
                "observe_sensors needs a plant that reports its sensors (sensor_readout: the "
                "simulated plant, the link plant); this env's plant does not"
            )
        # The env's state where the plant has no true state (built at the first reset there);
        # after a capture there, the latched stack's frame and estimator (`_estimate_stack`).
        self.estimator: StateEstimator | None = None
        self._stack: tuple[StackFrame, StateEstimator] | None = None
        self._nominal_thrust = params.thrusters.nominal_thrust_n
        self._renderer = None
        self._trail: list[tuple[float, float]] = []
        self._step_index = 0
        self.course = Course(np.array([self.task.default_goal(params.wheel.start_speed_rad_s)]))
        self._judges = [SetJudge(s, 1, self.dt) for s in self.success_sets]
        self._episode_ready = False
        self._last: PlantStep | None = None
        self._state: tuple[float, ...] = ()
        self._scene: SceneOutcome | None = None  # a task with other bodies: the latest

    @property
    def heightmap(self):
        """The simulated floor (`ff_gym.floor.Heightmap`); None on a plant without one."""
        return getattr(self.plant, "heightmap", None)

    # ----------------------------------------------------------------------------- spaces

    def _make_observation_space(self) -> spaces.Box:
        half_x, half_y = (s / 2 + 1.0 for s in self.params.floor.size_m)
        wheel = 2.0 * self.params.wheel.rated_speed_rad_s
        speed, rate = MAX_REFERENCE_SPEED_M_S, MAX_REFERENCE_YAW_RATE_RAD_S
        measured = [half_x, half_y, math.pi, wheel]
        reference = [half_x, half_y, math.pi, speed, speed, rate, wheel]
        extra = [max(half_x, half_y, MAX_TARGETS_FOLLOWING)] * self.task.extra_observation_size
        high = np.array(measured + reference + extra)
        low = -high
        if self.observe_sensors:
            low_sensors, high_sensors = self._sensor_bounds()
            low, high = np.concatenate((low, low_sensors)), np.concatenate((high, high_sensors))
        return spaces.Box(low, high, dtype=np.float64)

    def _sensor_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the ``observe_sensors`` entries: an age is at most the episode's time
        limit (and the step past it), a sample within its channel's range."""
        age = self.max_episode_s + self.params.rates.physics_dt_s
        low, high = [0.0, 0.0], [1.0, age]
        imu = self.params.sensors.imu
        if imu is not None:
            rate, force = imu.gyro.range_rad_s, imu.accelerometer.range_m_s2
            low += [-rate, 0.0, -force, -force, 0.0]
            high += [rate, age, force, force, age]
        return np.array(low), np.array(high)

    # ------------------------------------------------------------------------------ reset

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        try:
            return self._reset(seed, dict(options or {}))
        except BaseException:
            self.plant.stop()
            raise

    def _reset(self, seed: int | None, options: dict[str, Any]):
        known = (*ENV_RESET_OPTIONS, *self.plant.reset_options)
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise ValueError(f"unknown reset option {unknown[0]!r}; known: {list(known)}")
        # Validate everything before any state changes (the seed included).
        wheel_speed = self.params.wheel.start_speed_rad_s
        task = self.task
        if "reference" in options:
            task = task.with_reference(options["reference"], wheel_speed)
            self.check_reference(task.reference_states(), "reference")
        start, goal = self._pose_options(options)
        course = self.course_option(options, task, goal)
        hold_s = checked_success_hold_s(options.get("success_hold_s", self.success_hold_s), task)
        plant_options = {k: options[k] for k in self.plant.reset_options if k in options}
        if isinstance(task, SceneTask):
            if "bodies" not in self.plant.reset_options:
                raise ValueError(
                    f"the {task.name!r} task needs a plant that moves other bodies (the "
                    "simulated plant); this env's plant does not"
                )
            plant_options.setdefault("bodies", task.draw_bodies)
        episode = self.plant.episode_options(plant_options, task.disturbances())

        super().reset(seed=seed)
        self._episode_ready = False  # from here a failure leaves no episode to step
        first = self.plant.reset(self.np_random, self._start_spec(task, start), episode)
        self.params = self.plant.params
        self._nominal_thrust = self.params.thrusters.nominal_thrust_n
        self._input = CommandedInput(self.params)
        self._valves_latched: tuple[bool, ...] | None = None
        self._latch(first.valves_open)
        self._stack = None
        state = self._observe_state(first, reset=True)
        if course is None:
            course = task.course(self.np_random, state, goal, wheel_speed)
            self.check_reference(course.targets, "the course's target")
        self.task, self.course = task, course
        self._scene = SceneOutcome() if isinstance(task, SceneTask) else None
        if self._scene is not None:
            task.observe_scene(course, first.extra, reset=True)
        self._step_index = 0
        self._end_time_s = min(task.end_time_s(), course.time_limit_s, self.max_episode_s)
        self._hold_s, self._hold_steps = hold_s, hold_steps(hold_s, self.dt)
        self._judges = [SetJudge(s, len(course.targets), self.dt) for s in self.success_sets]
        self._success_step = -1  # when the first success set was first met
        self._clearance_m = disc_clearance_m(state[0], state[1], course.discs.T, self._radius_m)
        reference = self._reference_at(0.0)
        errors = task_errors(state, reference)
        self._potential = progress_potential(self.reward_weights, errors, self._judged())
        self._episode_ready = True
        self._trail = [(state[0], state[1])]
        if self._renderer is not None:
            self._renderer.set_floor(self.heightmap)
        info = self._info(first, state, errors, self._inside(errors), False, None)
        if self.render_mode == "human":
            self.render()
        return self._observation(first.measurement, reference), info

    def _start_spec(self, task: Task, start: tuple[float, ...] | None) -> StartSpec:
        """The given start; else the task's (drawn by the plant after its floor), except a
        random start on a plant that cannot place the platform: there it starts where it is."""
        if start is not None:
            return start
        if not self.plant.places_start and task.random_start:
            return None
        wheel_speed = self.params.wheel.start_speed_rad_s
        return lambda rng: task.sample_start(rng, wheel_speed)

    def _pose_options(
        self, options: dict[str, Any]
    ) -> tuple[tuple[float, ...] | None, tuple[float, ...] | None]:
        """The ``start_state`` and ``goal_state`` options, checked (None where not given)."""
        wheel_speed = self.params.wheel.start_speed_rad_s
        start = goal = None
        if "start_state" in options:
            start = as_state(options["start_state"], "start_state", wheel_speed)
            check_on_floor(start, self._fence, "start_state")
            self._check_wheel_speed(start, "start_state")
        if "goal_state" in options:
            goal = as_state(options["goal_state"], "goal_state", wheel_speed)
            self.check_reference(np.array([goal]), "goal_state")
        return start, goal

    def course_option(
        self, options: dict[str, Any], task: Task, goal: tuple[float, ...] | None
    ) -> Course | None:
        """The ``course`` option, checked (None where not given: the task draws one)."""
        if "course" not in options:
            return None
        if task.follows_reference:
            raise ValueError(f"the {task.name!r} task follows a reference; it takes no course")
        if goal is not None:
            raise ValueError("give either course or goal_state, not both")
        course = given_course(options["course"], self.params.wheel.start_speed_rad_s)
        self.check_reference(course.targets, "course target")
        return course

    def check_reference(self, states: np.ndarray, name: str) -> None:
        """A reference must stay on the floor and within the observation space's bounds."""
        for row in states:
            check_on_floor(row, self._fence, name)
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
        try:
            return self._step(torque_nm, valves)
        except BaseException:
            self.plant.stop()
            self._episode_ready = False
            raise

    def _step(self, torque_nm: float, valves: tuple[bool, ...]):
        slot_start = self._step_index % self._steps_per_slot == 0
        result = self.plant.step(torque_nm, valves if slot_start else None)
        if slot_start:
            self._latch(result.valves_open)
        self._input.step(torque_nm, result.valves_open if slot_start else None)
        self._step_index += 1
        time_s = self._step_index * self.dt
        state = self._observe_state(result)
        x, y = state[0], state[1]
        scene = None
        if self._scene is not None:
            scene = self._scene = self.task.observe_scene(self.course, result.extra)
        reference = self._reference_at(time_s)
        errors = task_errors(state, reference)
        off_floor = abs(x) > self._fence[0] or abs(y) > self._fence[1]
        collided = scene is not None and scene.failure is not None
        if len(self.course.discs):
            self._clearance_m = min(
                self._clearance_m, disc_clearance_m(x, y, self.course.discs.T, self._radius_m)
            )
            collided = collided or self._clearance_m < 0.0
        safety_stop = result.fault or self.plant.safety_stop(state)
        if safety_stop is not None:
            self.plant.stop()
            self._latch((False,) * self.params.thrusters.count)
        success = self._inside(errors)
        judged = self._judged()
        if scene is not None and scene.captured:  # the capture passes the first target
            for judge in self._judges:
                judge.pass_target(time_s)
            passed = True
            if result.true_state is None:
                self._estimate_stack()
        else:
            passed = self._judge(errors, time_s)
        first = self._judges[0]
        entered = first.success_time_s is not None and self._success_step < 0  # first met
        if entered:
            self._success_step = self._step_index
        ends_on_success = self.task.terminate_on_success
        reward = self._reward(
            errors,
            judged,
            entered if ends_on_success else success,  # a goal's bonus: once
            passed,
            result.open_valve_seconds,
            torque_nm,
            failed=off_floor or collided,
        )
        held = (
            ends_on_success
            and self._success_step >= 0
            and self._step_index >= self._success_step + self._hold_steps
            and all(judge.succeeded for judge in self._judges)
        )
        terminated = off_floor or collided or safety_stop is not None or held
        scene_ended = scene is not None and scene.ended is not None and not terminated
        truncated = time_s >= self._end_time_s - 1e-9 or scene_ended
        if terminated or truncated:
            self._episode_ready = False
        if self.render_mode is not None:
            if self._step_index % self._steps_per_slot == 0:  # 10 Hz trail: bounded, smooth
                self._trail.append((x, y))
            if self.render_mode == "human":
                self.render()
        info = self._info(result, state, errors, success, off_floor, safety_stop)
        if passed:  # the observation shows the next target
            reference = self._reference_at(time_s)
        observation = self._observation(result.measurement, reference)
        return observation, reward, terminated, truncated, info

    def _observe_state(self, result: PlantStep, reset: bool = False) -> tuple[float, ...]:
        """The plant's true state, or the estimate from the measurement and commanded input
        (the platform's; after a capture, the latched stack's turned into the platform's)."""
        self._last = result
        if result.true_state is not None:
            self._state = result.true_state
            return self._state
        if self._stack is not None:
            frame, stack = self._stack
            stack.step(frame.measurement(result.measurement), self._input.value, result.fresh)
            self._state = frame.platform_state(stack.state.tolist())
            return self._state
        if self.estimator is None:
            self.estimator = StateEstimator(self.params)
        if reset:
            self.estimator.reset(result.measurement)
        else:
            self.estimator.step(result.measurement, self._input.value, fresh=result.fresh)
        self._state = tuple(self.estimator.state.tolist())
        return self._state

    def _estimate_stack(self) -> None:
        """From a capture on a plant without true state on: the env estimates the latched
        stack (`SceneTask.stack_frame`), from the stack centre's pose and rates of the
        platform's estimate now, with the filter's reset prior (`StateEstimator.reset`)."""
        frame = self.task.stack_frame(self.params)
        stack = StateEstimator(frame.params)
        x, y, yaw, *_, wheel = self._state
        stack.reset(frame.measurement((x, y, yaw, wheel)), rates=frame.rates(self._state))
        self._stack = frame, stack

    def _reward(
        self,
        errors: Any,
        judged: tuple[float, ...],
        success: bool,
        passed: bool,
        valve_seconds: float,
        torque_nm: float,
        failed: bool,
    ) -> float:
        """The step's reward (see the module docstring): progress toward the target judged
        at the step's start (`errors` against it, `judged` its terms); a passed waypoint
        pays its bonus and restarts the progress term toward the next target."""
        potential = progress_potential(self.reward_weights, errors, judged)
        reward = step_reward(
            self.reward_weights,
            potential - self._potential,
            errors,
            success,
            valve_seconds,
            torque_nm / self.params.wheel.torque_limit_nm,
            self.dt,
            self.task.terminate_on_success,
            failed,
            abs(self._state[6]) / self._rated_wheel_speed,
        )
        if passed:
            reward += self.reward_weights.waypoint_bonus
            next_errors = task_errors(self._state, self._reference_at(self._step_index * self.dt))
            potential = progress_potential(self.reward_weights, next_errors, self._judged())
        self._potential = potential
        return reward

    def _judged(self) -> tuple[float, ...]:
        """The reward's progress terms toward the first set's current target."""
        judge = self._judges[0]
        thresholds = judge.set.final if judge.target == judge.last else judge.set.waypoint
        return thresholds.judged()

    def _inside(self, errors: TaskErrors) -> bool:
        """Inside the first set's final thresholds, at its last target."""
        judge = self._judges[0]
        return judge.target == judge.last and bool(errors.within(judge.set.final))

    def _judge(self, errors: TaskErrors, time_s: float) -> bool:
        """Every success set judges this step (each against its own target); True when the
        first passed a waypoint."""
        first, *others = self._judges
        passed = first.step(errors, time_s)
        for judge in others:
            own = errors if judge.target == first.target - passed else None
            if own is None:
                own = task_errors(self._state, self.course.reference_at(time_s, judge.target))
            judge.step(own, time_s)
        return passed

    def _latch(self, valves: tuple[bool, ...]) -> None:
        """The valves applied in the slot that starts now; caches what info reports of it."""
        if valves == self._valves_latched:
            return
        self._valves_latched = valves
        self._valves_open = np.array(valves)

    def _reference_at(self, time_s: float) -> tuple[float, ...]:
        """The reference now: the first success set's current target (or the reference)."""
        return self.course.reference_at(time_s, self._judges[0].target)

    def _observation(
        self, measurement: tuple[float, ...], reference: tuple[float, ...]
    ) -> np.ndarray:
        rx, ry, ryaw, rvx, rvy, rw, rwheel = reference
        extra = self.task.extra_observation(self.course, self._judges[0].target)
        sensors = self._sensor_entries() if self.observe_sensors else ()
        return np.array(
            (*measurement, rx, ry, wrap_angle(ryaw), rvx, rvy, rw, rwheel, *extra, *sensors)
        )

    def _sensor_entries(self) -> tuple[float, ...]:
        """The ``observe_sensors`` entries (see the module docstring)."""
        readout = self.plant.sensor_readout()
        entries = (float(readout.pose_fresh), readout.pose_age_s, *readout.imu)
        if len(entries) != self._sensor_size:
            raise ValueError(
                f"the plant's sensor readout has {len(entries)} entries; this env observes "
                f"{self._sensor_size} (an IMU exactly where the platform file has one)"
            )
        return entries

    def _info(
        self,
        result: PlantStep,
        state: tuple[float, ...],
        errors: Any,
        success: bool,
        off_floor: bool,
        safety_stop: str | None,
    ) -> dict[str, Any]:
        return {
            "time_s": self._step_index * self.dt,
            "state": np.array(state),
            "valves_open": self._valves_open.copy(),
            "valve_thrust_n": result.valve_thrust_n.copy(),
            "valve_open_time_s": result.valve_open_time_s.copy(),
            "valve_impulse_n_s": result.valve_impulse_n_s.copy(),
            "commanded_input": self._input.value.copy(),
            "wheel_torque_nm": result.wheel_torque_nm,
            "position_error_m": errors.position_m,
            "speed_error_m_s": errors.speed_m_s,
            "yaw_error_rad": errors.yaw_rad,
            "yaw_rate_error_rad_s": errors.yaw_rate_rad_s,
            "is_success": success,
            "off_floor": off_floor,
            "measurement_fresh": result.fresh,
            "slot_phase": self._step_index % self._steps_per_slot,
            "safety_stop": safety_stop,
            "success_time_s": self._judges[0].success_time_s,
            "success_hold_s": self._hold_s,
            "success_sets": {judge.set.name: judge.succeeded for judge in self._judges},
            "targets_passed": {judge.set.name: judge.target for judge in self._judges},
            "clearance_m": self._clearance_m,
            **({} if self._scene is None else {"docking": self._scene.info()}),
            **result.extra,
        }

    # ----------------------------------------------------------------------------- render

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to the env")
            return None
        from ff_gym.rendering import TopViewRenderer  # pygame: only when rendering

        if self._renderer is None:
            self._renderer = TopViewRenderer(
                self.params, self.render_mode, self.metadata["render_fps"]
            )
            self._renderer.set_floor(self.heightmap)
        last = self._last
        return self._renderer.draw(
            state=self._state,
            reference=self._reference_at(self._step_index * self.dt),
            valve_thrust_n=last.valve_thrust_n.tolist() if last is not None else [],
            nominal_thrust_n=self._nominal_thrust,
            trail=self._trail,
            time_s=self._step_index * self.dt,
        )

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()


@checked_arguments
def _simulated_plant(
    params: PlatformParams,
    floor: Any = RANDOM_FLOOR,
    floor_seed: int = 0,
    thrust_spread: bool = False,
    thrust_decay: bool = False,
    valve_delay_s: float = 0.0,
    wheel_friction: bool = False,
    sensor_noise: bool = True,
    sensor_latency_s: float = 0.0,
    sensor_dropout: float = 0.0,
    disturbances: Sequence[Disturbance] = (),
) -> SimulatedPlant:
    """The default plant from the env's simulation options (see `SimulatedPlant`)."""
    if floor_seed < 0:
        raise ValueError(f"floor_seed must be >= 0, got {floor_seed}")
    return SimulatedPlant(
        params,
        floor,
        floor_seed,
        PhysicsOptions(thrust_spread, thrust_decay, valve_delay_s, wheel_friction),
        SensorOptions(sensor_noise, sensor_latency_s, sensor_dropout),
        disturbances,
    )
