"""Wrappers of the floating-platform env."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ff_gym.actions import ContinuousActions
from ff_gym.decision_history import DecisionHistoryObservation
from ff_gym.env import MEASUREMENT_SIZE, RewardWeights
from ff_gym.estimation import EstimatorTuning, StateEstimator
from ff_gym.geometry import body_to_world, world_to_body, wrap_angle
from ff_gym.inertial_estimation import SENSOR_ENTRIES, InertialEstimator, observed_sensors
from ff_gym.model import STATE_DIM, PlatformModel
from ff_gym.params import PlatformParams
from ff_gym.valve_timing import PlannedValves

REFERENCE_SIZE = STATE_DIM  # the env's observation: the measurement, then the reference


def estimate_bounds(observation_space: spaces.Box) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (7,) of an estimated state in the env's observation space: the measured pose
    and wheel speed (entries 0..3) and the reference velocities (entries 7..9)."""
    low, high = observation_space.low.astype(np.float64), observation_space.high.astype(np.float64)
    order = [0, 1, 2, 7, 8, 9, 3]
    return low[order], high[order]


def fused_sensor_entries(params: PlatformParams, observe_sensors: bool) -> int:
    """The ``observe_sensors`` entries (7, or 0) at the end of the env's observation that the
    learning stack fuses: a platform file with an IMU is flown on its inertial filter,
    which reads them, one without on the paper's filter, which needs none. ValueError in
    one line on an IMU the env does not observe, or sensors observed without an IMU."""
    imu = params.sensors.imu is not None
    if imu and not observe_sensors:
        raise ValueError(
            "the platform file has an IMU ([sensors.imu]): the learning stack and its agents "
            "fuse it, so make the env with observe_sensors=True"
        )
    if observe_sensors and not imu:
        raise ValueError(
            "the learning stack observes the sensors only to fuse an IMU: observe_sensors "
            "needs a platform file with a [sensors.imu] table"
        )
    return SENSOR_ENTRIES if imu else 0


def estimated_observation(
    state: np.ndarray, observation: np.ndarray, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """`EstimatedState`'s observation (..., 14): the estimated state (..., 7), yaw wrapped
    and clipped into `estimate_bounds`, then the env observation's reference (the last
    axis; leading axes are platforms stepped at once)."""
    estimate = state.copy()
    estimate[..., 2] = wrap_angle(estimate[..., 2])
    np.clip(estimate, low, high, out=estimate)
    return np.concatenate((estimate, observation[..., MEASUREMENT_SIZE:]), axis=-1)


class EstimatedState(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Gives the agent the estimated full state instead of the raw measurement.

    Wraps a `ff_gym.env.FloatingPlatformEnv` (possibly already wrapped, e.g. by
    ``gym.make``). A `ff_gym.estimation.StateEstimator` is reset from the first
    measurement at every ``reset`` and, after every ``step``, predicts with
    ``info["commanded_input"]`` (the input that acted during that step) and corrects with
    the new measurement unless ``info["measurement_fresh"]`` is False (a dropped sample).

    Observation ``Box(float64, (14 + k,))``, k the task's ``extra_observation_size``:

    | index | meaning | unit |
    |---|---|---|
    | 0, 1 | estimated x, y | m |
    | 2 | estimated yaw, wrapped to [-pi, pi) | rad |
    | 3, 4 | estimated xdot, ydot (world frame) | m/s |
    | 5 | estimated thetadot | rad/s |
    | 6 | estimated wheel speed | rad/s |
    | 7 .. 13 | the env's reference: x, y, yaw (wrapped), xdot, ydot, thetadot, wheel speed | |
    | 14 .. | the task's entries, as the env gives them (none on most tasks) | |

    On a platform file with an IMU the env must observe its sensors (``observe_sensors``)
    and the estimator is `ff_gym.inertial_estimation.InertialEstimator`, fed from those
    entries (the pose's freshness and age, the IMU readout), which this observation drops
    (`fused_sensor_entries`); `tuning` is then refused (that filter takes its own).

    Bounds: the estimated pose and wheel speed as the env's measured ones, the estimated
    velocities as the env's reference velocities, the reference as in the env; the
    estimate is clipped into them (a filter transient can overshoot). ``info
    ["estimated_state"]`` adds the estimate unclipped, its yaw continuous (unwrapped), and
    ``info["estimated_covariance"]`` its error covariance (7, 7), what a policy that knows
    its uncertainty reads.
    Actions, rewards, termination and the rest of ``info`` pass through unchanged.
    """

    def __init__(self, env: gym.Env, tuning: EstimatorTuning | None = None):
        gym.utils.RecordConstructorArgs.__init__(self, tuning=tuning)
        super().__init__(env)
        inner, base = env.observation_space, env.unwrapped
        params = getattr(base, "params", None)
        observed = getattr(base, "observe_sensors", False)
        sensors = 0 if params is None else fused_sensor_entries(params, observed)
        task = getattr(base, "task", None)
        size = MEASUREMENT_SIZE + REFERENCE_SIZE + getattr(task, "extra_observation_size", 0)
        if not (isinstance(inner, spaces.Box) and inner.shape == (size + sensors,)):
            raise ValueError(
                "EstimatedState needs the floating-platform observation "
                f"Box({size + sensors},), got {inner}"
            )
        if params is None:
            raise ValueError("EstimatedState needs an env with platform `params`")
        if sensors and tuning is not None:
            raise ValueError(
                "on a platform file with an IMU EstimatedState runs the inertial filter, "
                "which takes no EstimatorTuning"
            )
        self._kept = slice(0, size)  # the entries before the sensors'
        self.estimator: StateEstimator | InertialEstimator = (
            InertialEstimator(params) if sensors else StateEstimator(params, tuning)
        )
        self._state_low, self._state_high = estimate_bounds(inner)
        low, high = inner.low.astype(np.float64), inner.high.astype(np.float64)
        self.observation_space = spaces.Box(
            np.concatenate((self._state_low, low[MEASUREMENT_SIZE:size])),
            np.concatenate((self._state_high, high[MEASUREMENT_SIZE:size])),
            dtype=np.float64,
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        self.estimator.reset(observation[:MEASUREMENT_SIZE])
        return self._observation(observation, info), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        measured, commanded = observation[:MEASUREMENT_SIZE], info["commanded_input"]
        if isinstance(self.estimator, InertialEstimator):
            fresh, age, imu = observed_sensors(observation)
            self.estimator.step(measured, commanded, imu, fresh, age)
        else:
            self.estimator.step(measured, commanded, fresh=bool(info["measurement_fresh"]))
        return self._observation(observation, info), reward, terminated, truncated, info

    def _observation(self, observation: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        state = self.estimator.state
        info["estimated_state"] = state
        info["estimated_covariance"] = self.estimator.covariance
        kept = observation[self._kept]
        return estimated_observation(state, kept, self._state_low, self._state_high)


def legal_action(
    form: ContinuousActions, planned: PlannedValves, action: Any
) -> tuple[Any, tuple[bool, ...]]:
    """(`action` with its valves made legal for the slot that starts now, those valves),
    kept by `planned` (`ff_gym.valve_timing.PlannedValves`): the same action where the
    rule changes nothing, else one with the legal valves and the same wheel torque; an
    invalid action raises (`ff_gym.actions.ActionError`)."""
    torque_nm, commanded = form.decode(action)
    valves = planned.latch(commanded)
    return (action if valves == commanded else form.encode(torque_nm, valves)), valves


class ValveRateDecisions(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """One decision per valve slot (10 Hz): each action holds for the slot's env steps.

    The env samples valve commands only at slot starts; this wrapper makes every action
    count. The wheel torque of the action is held over the slot. Reward is the sum over the
    slot's steps; the episode ends as soon as an inner step ends it; ``info`` is the last
    step's. Wrap it around `EstimatedState` (which must see every 100 Hz step), not inside.
    Where the platform file gives valve timing limits, each action's valves are made legal
    (`legal_action`) before they reach the env, so the plant changes none; that needs
    the env's continuous actions.
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        super().__init__(env)
        base = env.unwrapped
        self.steps_per_slot = base.params.rates.steps_per_valve_slot
        self.planned = PlannedValves.of(base.params)
        if self.planned is not None and not isinstance(base.action_form, ContinuousActions):
            raise ValueError(
                "ValveRateDecisions on a platform file with valve timing limits needs the "
                f"env's continuous actions, not {base.action_form.name!r}"
            )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if self.planned is not None:
            self.planned.reset()
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.planned is not None:
            action, _ = legal_action(self.env.unwrapped.action_form, self.planned, action)
        total = 0.0
        for _ in range(self.steps_per_slot):
            observation, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return observation, total, terminated, truncated, info


class ValveShield:
    """The speed shield's rule (see `SpeedShield`) for a platform's nominal parameters
    (the platform file: each valve's thrust is its ``thrust_per_valve_n``).

    `apply(form, action, estimated)` returns the action with the valves closed that would
    push the estimated speed relative to the reference past ``speed_limit_m_s``, and which
    valves it closed (bool per valve); `estimated` is `EstimatedState`'s observation (14,).
    """

    def __init__(self, nominal: PlatformParams, speed_limit_m_s: float):
        if not (np.isfinite(speed_limit_m_s) and speed_limit_m_s > 0):
            raise ValueError(f"speed_limit_m_s must be a positive number, got {speed_limit_m_s}")
        self.speed_limit_m_s = float(speed_limit_m_s)
        self.slot_s = slot_s = nominal.rates.steps_per_valve_slot * nominal.rates.physics_dt_s
        thrusters = nominal.thrusters
        self._speed_gain_per_valve_m_s = thrusters.nominal_thrust_n * slot_s / nominal.body.mass_kg
        # Body-frame directions (n, 2), each scaled by its valve's thrust over nominal.
        self._thrust_directions = PlatformModel(nominal).thruster_directions * (
            np.array(thrusters.thrust_per_valve_n)[:, None] / thrusters.nominal_thrust_n
        )

    def apply(
        self, form: ContinuousActions, action: Any, estimated: np.ndarray
    ) -> tuple[Any, np.ndarray]:
        """(the shielded action, the closed valves); an invalid action raises, unchanged."""
        torque_nm, commanded = form.decode(action)
        valves = np.array(commanded)
        shielded = self.closed(valves, estimated)
        if shielded.any():
            action = form.encode(torque_nm, tuple(valves & ~shielded))
        return action, shielded

    def closed(self, valves: np.ndarray, estimated: np.ndarray) -> np.ndarray:
        """The commanded `valves` (bool, (..., n)) to close this slot, for `EstimatedState`'s
        observation (..., 14); leading axes are platforms stepped at once."""
        velocity_error = (
            estimated[..., 3:5] - estimated[..., REFERENCE_SIZE + 3 : REFERENCE_SIZE + 5]
        )
        directions = self._thrust_directions
        world_x, world_y = body_to_world(
            directions[:, 0], directions[:, 1], estimated[..., 2, None], np
        )  # (..., n) each
        gain = self._speed_gain_per_valve_m_s
        predicted_x = velocity_error[..., 0] + gain * (world_x * valves).sum(axis=-1)
        predicted_y = velocity_error[..., 1] + gain * (world_y * valves).sum(axis=-1)
        speed = np.hypot(velocity_error[..., 0], velocity_error[..., 1])
        predicted_speed = np.hypot(predicted_x, predicted_y)
        speeding_up = (predicted_speed > self.speed_limit_m_s) & (predicted_speed > speed)
        pushing = world_x * predicted_x[..., None] + world_y * predicted_y[..., None] > 0.0
        return valves & pushing & speeding_up[..., None]


class SpeedShield(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Closes the valves that would push the estimated speed past ``speed_limit_m_s``.

    Wraps `ValveRateDecisions` (one action per 100 ms slot) around `EstimatedState`,
    with the env's continuous action form. Before each slot it predicts the velocity
    relative to the reference at the slot's end, from the estimate and the commanded
    valves at the platform file's thrusts (``thrust_per_valve_n``; no floor force):
    ``e_v' = e_v + R(yaw) sum_i f_i d_i / m * slot``. If ``|e_v'|`` exceeds the limit and
    is larger than ``|e_v|`` (the valves speed the platform up), every commanded valve
    whose world-frame direction has a positive component along ``e_v'`` is closed for that
    slot. Valves that brake, and the wheel torque, pass unchanged; the floor's slope can
    still push the platform past the limit. ``info["valves_shielded"]`` (bool per valve)
    says which valves were closed on this decision. Observations, rewards and episode
    ends pass through. The rule is `ValveShield`'s (the agent policy of
    `baselines.policies` runs the same one).
    """

    def __init__(self, env: gym.Env, speed_limit_m_s: float):
        gym.utils.RecordConstructorArgs.__init__(self, speed_limit_m_s=speed_limit_m_s)
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(getattr(base, "action_form", None), ContinuousActions):
            raise ValueError("SpeedShield needs the floating-platform env's continuous actions")
        if env.observation_space.shape != (2 * REFERENCE_SIZE,):
            raise ValueError(
                "SpeedShield needs EstimatedState's observation Box(14,) inside, "
                f"got {env.observation_space}"
            )
        # The shield knows the nominal platform, as the estimator does.
        self.shield = ValveShield(base.nominal_params, speed_limit_m_s)
        self.speed_limit_m_s = self.shield.speed_limit_m_s
        self._observation = np.zeros(2 * REFERENCE_SIZE)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        self._observation, info = self.env.reset(seed=seed, options=options)
        return self._observation, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        base = self.env.unwrapped
        action, shielded = self.shield.apply(base.action_form, action, self._observation)
        self._observation, reward, terminated, truncated, info = self.env.step(action)
        info["valves_shielded"] = shielded
        reward -= shielded_price(base.reward_weights, shielded.sum(), self.shield)
        return self._observation, reward, terminated, truncated, info


def shielded_price(weights: RewardWeights, closed_valves: Any, shield: ValveShield) -> Any:
    """The reward's charge for `closed_valves` (a count, or counts per platform) that the
    shield closed for one slot: ``shielded_per_valve_s`` per valve-second (see the env's
    docstring)."""
    return weights.shielded_per_valve_s * shield.slot_s * closed_valves


GOAL_RELATIVE_SCALES = (
    1.0,
    1.0,
    1.0,
    1.0,
    0.1,
    0.1,
    0.1,
    10.0,
)  # m, m, -, -, m/s, m/s, rad/s, rad/s

_SCALES = np.array(GOAL_RELATIVE_SCALES)


class GoalRelativeObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """The estimated state relative to the reference, in the body frame, scaled for learning.

    Wraps an env whose observation is `EstimatedState`'s (estimate 0..6, reference 7..13,
    then the task's entries). Observation ``Box(float32, (8 + k,))``, clipped to [-10, 10]:
    reference minus estimated position in the body frame (m), sin and cos of the yaw
    error, velocity error in the body frame (m/s), yaw-rate error (rad/s), wheel speed
    minus the reference's (rad/s), each divided by `GOAL_RELATIVE_SCALES`; then the task's
    k = ``extra_observation_size`` entries as the estimated pose sees them
    (``Task.body_frame_extra``: the next waypoint, the keep-out discs). No true state is
    used.
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        super().__init__(env)
        self.task = env.unwrapped.task
        inner = env.observation_space
        size = 2 * REFERENCE_SIZE + self.task.extra_observation_size
        if not (isinstance(inner, spaces.Box) and inner.shape == (size,)):
            raise ValueError(
                f"GoalRelativeObservation needs EstimatedState's observation Box({size},) "
                f"inside, got {inner}"
            )
        self.observation_space = goal_relative_space(self.task)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return goal_relative_observation(observation, self.task)


def goal_relative_space(task: Any) -> spaces.Box:
    """`GoalRelativeObservation`'s space on `task` (a `ff_gym.tasks.Task`)."""
    return spaces.Box(-10.0, 10.0, (_SCALES.size + task.extra_observation_size,), np.float32)


def goal_relative_observation(estimated: np.ndarray, task: Any) -> np.ndarray:
    """`GoalRelativeObservation`'s observation (..., 8 + k) float32 of `EstimatedState`'s
    (..., 14 + k) on `task`; leading axes are platforms stepped at once."""
    x, y, yaw, vx, vy, yaw_rate, wheel = np.moveaxis(estimated[..., :REFERENCE_SIZE], -1, 0)
    reference = estimated[..., REFERENCE_SIZE : 2 * REFERENCE_SIZE]
    rx, ry, ryaw, rvx, rvy, ryaw_rate, rwheel = np.moveaxis(reference, -1, 0)
    yaw_error = wrap_angle(ryaw - yaw)
    relative = np.stack(
        (
            *world_to_body(rx - x, ry - y, yaw, np),
            np.sin(yaw_error),
            np.cos(yaw_error),
            *world_to_body(rvx - vx, rvy - vy, yaw, np),
            ryaw_rate - yaw_rate,
            wheel - rwheel,
        ),
        axis=-1,
    )
    extra = task.body_frame_extra(estimated[..., 2 * REFERENCE_SIZE :], estimated[..., :3])
    observation = np.concatenate((relative / _SCALES, extra), axis=-1)
    return np.clip(observation, -10.0, 10.0).astype(np.float32)


RANDOMIZATION_LEVELS = (0, 1, 2, 3)


@dataclass(frozen=True)
class RandomizationDraw:
    """One draw of `DomainRandomization` for ``count`` episodes: each valve's thrust (N,
    (count, n); 0 for a failed valve), and the factors on the sensor noise variances, the
    mass and the yaw inertia ((count,) each)."""

    valve_thrust_n: np.ndarray
    noise_scale: np.ndarray
    mass_scale: np.ndarray
    inertia_scale: np.ndarray


def draw_randomization(
    level: int, nominal: PlatformParams, rng: np.random.Generator, count: int
) -> RandomizationDraw:
    """The platform variations of `level` (see `DomainRandomization`) for `count` episodes;
    valve thrusts are the platform file's (``thrust_per_valve_n``), spread around them
    from level 1."""
    thrusters = nominal.thrusters
    ones = np.ones(count)
    base = np.array(thrusters.thrust_per_valve_n)
    if level == 0:
        return RandomizationDraw(np.tile(base, (count, 1)), ones, ones, ones)
    thrust = base + thrusters.thrust_spread_n * rng.standard_normal((count, thrusters.count))
    noise = rng.uniform(0.5, 2.0, count)
    mass, inertia = ones, ones
    if level >= 2:
        mass, inertia = rng.uniform(0.9, 1.1, count), rng.uniform(0.9, 1.1, count)
    if level >= 3:
        thrust[np.arange(count), rng.integers(thrusters.count, size=count)] = 0.0
    return RandomizationDraw(np.maximum(thrust, 0.0), noise, mass, inertia)


class DomainRandomization(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Per-episode randomization of the platform, chosen by one ``level``.

    - 0: the nominal platform, on the env's floor (a new random floor map each episode
      with ``new_floor_each_episode``: what training uses, so that no agent learns one
      floor);
    - 1: per-valve thrust spread (the platform's ``thrust_spread_n``, around each valve's
      ``thrust_per_valve_n``), a new random floor map, sensor noise variances times
      U[0.5, 2];
    - 2: level 1, and mass and yaw inertia times U[0.9, 1.1];
    - 3: level 2, and one valve (drawn uniformly) failed: no thrust all episode.

    Platform draws come from a generator seeded by the ``seed`` given to `reset` (and
    continued across resets), so a seed reproduces the episode; the floor map is drawn from
    the env's own generator. It passes its draws as reset options (``platform``,
    ``valve_thrust_n``, ``floor``), so it must sit outside any wrapper that changes them.
    """

    def __init__(self, env: gym.Env, level: int, new_floor_each_episode: bool = False):
        gym.utils.RecordConstructorArgs.__init__(
            self, level=level, new_floor_each_episode=new_floor_each_episode
        )
        super().__init__(env)
        if level not in RANDOMIZATION_LEVELS:
            raise ValueError(f"level must be one of {RANDOMIZATION_LEVELS}, got {level!r}")
        if not hasattr(env.unwrapped, "nominal_params"):
            raise ValueError("DomainRandomization needs a FloatingPlatformEnv inside")
        self.level = level
        self.new_floor_each_episode = new_floor_each_episode
        self._rng = np.random.default_rng()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = {**self._draw(), **(options or {})}
        return self.env.reset(seed=seed, options=options)

    def _draw(self) -> dict[str, Any]:
        if self.level == 0:
            return {"floor": "random"} if self.new_floor_each_episode else {}
        nominal = self.env.unwrapped.nominal_params
        draw = draw_randomization(self.level, nominal, self._rng, 1)
        noise = float(draw.noise_scale[0])
        sensors = replace(
            nominal.sensors,
            pose_position_variance_m2=nominal.sensors.pose_position_variance_m2 * noise,
            pose_yaw_variance_rad2=nominal.sensors.pose_yaw_variance_rad2 * noise,
            wheel_speed_variance_rad2_s2=nominal.sensors.wheel_speed_variance_rad2_s2 * noise,
        )
        body = nominal.body
        if self.level >= 2:
            body = replace(
                body,
                mass_kg=body.mass_kg * float(draw.mass_scale[0]),
                yaw_inertia_kg_m2=body.yaw_inertia_kg_m2 * float(draw.inertia_scale[0]),
            )
        platform = replace(nominal, body=body, sensors=sensors)
        return {"platform": platform, "valve_thrust_n": draw.valve_thrust_n[0], "floor": "random"}


def make_learning_env(
    env_id: str = "FloatingPlatform-v0",
    level: int = 0,
    speed_limit_m_s: float | None = None,
    new_floor_each_episode: bool = True,
    history: int = 0,
    **env_kwargs: Any,
) -> gym.Env:
    """The RL stack on `gym.make(env_id)`: domain randomization at `level` (a new random
    floor map each episode unless `new_floor_each_episode` is off), the estimator (on a
    platform file with an IMU the inertial filter: pass ``observe_sensors=True``), 10 Hz
    decisions, a `SpeedShield` if `speed_limit_m_s` is given, and goal-relative
    observations, with the last `history` decisions in them if > 0
    (`ff_gym.decision_history`)."""
    env = DomainRandomization(gym.make(env_id, **env_kwargs), level, new_floor_each_episode)
    env = ValveRateDecisions(EstimatedState(env))
    if speed_limit_m_s is not None:
        env = SpeedShield(env, speed_limit_m_s)
    env = GoalRelativeObservation(env)
    return DecisionHistoryObservation(env, history) if history else env
