"""The RL stack of `ff_gym.wrappers.make_learning_env` for N platforms at once.

`LearningVectorEnv` is, per platform, what ``make_learning_env(env_id, level,
speed_limit_m_s, new_floor_each_episode, **env_kwargs)`` is: domain randomization at
``level`` (a new random floor map every episode by default), the estimator
(`ff_gym.vector.estimator`, at every physics step, on the nominal platform), one decision
per valve slot (the action held over the slot's steps, rewards summed, the episode ending
at the step that ends it; its valves made legal under the platform file's valve timing
limits, by the same `ff_gym.valve_timing.ValveTimer` after the shield, so the plant changes
none), the speed shield when ``speed_limit_m_s`` is given, and the
goal-relative observation ``Box(-10, 10, (8 + k,), float32)`` (k the task's entries, seen
from the body). It uses the same functions as those wrappers (`draw_randomization`,
`estimated_observation`, `ValveShield.closed`, `goal_relative_observation`).

On a platform file with an IMU it needs ``observe_sensors=True``, as
`ff_gym.wrappers.EstimatedState` does (`ff_gym.wrappers.fused_sensor_entries`: one line
of ValueError otherwise, and on ``observe_sensors`` without an IMU), and its estimator is
the IMU-driven filter (`ff_gym.vector.inertial`) fed with each platform's IMU readout
and the pose's freshness and age, at every physics step, as
`baselines.policies.AgentPolicy` feeds `ff_gym.inertial_estimation.InertialEstimator` on
pymunk. The observation stays the goal-relative one of that filter's estimate: the raw
sensor entries are not in it, so an agent of the default observation (the shipped goal
agent) runs or continues training on it unchanged.

Autoreset is same-step, as in `ff_gym.vector.env`. `reset` takes the options
``start_state`` (one pose or state for all, or one per platform), ``floor`` (a floor
spec for all) and ``course`` (the env's option: one for all, or one per platform) for the
episodes it starts; later episodes draw their starts, and their floor
maps when new maps are drawn each episode (else a platform keeps its map). Every random draw
comes from the vector env's ``np_random`` (one generator for all platforms), seeded by
``reset(seed=...)``. ``info`` after a step: ``is_success``, ``off_floor`` (at each
platform's last physics step), ``valves_shielded`` (bool (num_envs, n): closed by the
shield this decision) and the autoreset keys.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector.utils import batch_space

from ff_gym.decision_history import DecisionHistory, applied_command, history_space
from ff_gym.simulated_plant import RANDOM_FLOOR
from ff_gym.valve_timing import TimingSlots, ValveTimer
from ff_gym.vector.env import BatchedVectorEnv, checked_option_names, episode_options
from ff_gym.vector.estimator import BatchedEstimator
from ff_gym.vector.inertial import BatchedInertialEstimator
from ff_gym.vector.simulation import SimulationStep
from ff_gym.wrappers import (
    RANDOMIZATION_LEVELS,
    ValveShield,
    draw_randomization,
    estimate_bounds,
    estimated_observation,
    fused_sensor_entries,
    goal_relative_observation,
    goal_relative_space,
    shielded_price,
)

LEARNING_RESET_OPTIONS = ("start_state", "floor", "course")  # the reset that starts them all


class LearningVectorEnv(BatchedVectorEnv):
    """N platforms behind the learning wrappers (see the module docstring)."""

    def __init__(
        self,
        num_envs: int = 1,
        level: int = 0,
        speed_limit_m_s: float | None = None,
        new_floor_each_episode: bool = True,
        history: int = 0,
        **env_kwargs: Any,
    ):
        if level not in RANDOMIZATION_LEVELS:
            raise ValueError(f"level must be one of {RANDOMIZATION_LEVELS}, got {level!r}")
        if env_kwargs.get("action_type", "continuous") != "continuous":
            raise ValueError("the learning stack needs the env's continuous actions")
        super().__init__(num_envs, env_kwargs)
        template = self.template
        self._inertial = fused_sensor_entries(template.params, template.observe_sensors) > 0
        self.task = template.task
        self.level = level
        self._floor = RANDOM_FLOOR if level or new_floor_each_episode else None
        self.estimator: BatchedEstimator | BatchedInertialEstimator = (
            BatchedInertialEstimator(template.params, num_envs)
            if self._inertial
            else BatchedEstimator(template.params, num_envs)
        )
        self._bounds = estimate_bounds(template.observation_space)
        self.shield = (
            None if speed_limit_m_s is None else ValveShield(template.params, speed_limit_m_s)
        )
        limits, valve_count = TimingSlots.of(template.params), template.params.thrusters.count
        self._timer = None if limits is None else ValveTimer(limits, num_envs, valve_count)
        space = goal_relative_space(self.task)
        command_size = self.single_action_space.shape[0]
        self.history = (
            DecisionHistory(num_envs, history, space.shape[0], command_size) if history else None
        )
        self.single_observation_space = (
            history_space(space, command_size, history) if history else space
        )
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._estimated = np.zeros((num_envs, 14 + self.task.extra_observation_size))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        options = checked_option_names(options, LEARNING_RESET_OPTIONS)
        episode = episode_options(self.simulation, options, self.num_envs)
        super().reset(seed=seed)
        self._start(np.arange(self.num_envs), **episode)
        self._ready = True
        observation = goal_relative_observation(self._estimated, self.task)
        if self.history is not None:
            observation = self.history.start(np.arange(self.num_envs), observation)
        return observation, {}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        torque_nm, valves = self._decode(actions)
        shielded = np.zeros_like(valves)
        if self.shield is not None:
            shielded = self.shield.closed(valves, self._estimated)
            valves = valves & ~shielded
        count, rng = self.num_envs, self.np_random
        if self._timer is not None:
            valves = self._timer.latch(np.ones(count, dtype=bool), valves)
        total = np.zeros(count)
        active = np.ones(count, dtype=bool)
        terminated = np.zeros(count, dtype=bool)
        truncated = np.zeros(count, dtype=bool)
        success = np.zeros(count, dtype=bool)
        off_floor = np.zeros(count, dtype=bool)
        final_estimates = np.zeros_like(self._estimated)
        for _ in range(self.simulation.steps_per_slot):
            result = self.simulation.step(rng, torque_nm, valves)
            self._filter(result)
            total += np.where(active, result.reward, 0.0)
            ended = (result.terminated | result.truncated) & active
            if ended.any():  # these platforms' decision ends here; later steps do not count
                terminated[ended], truncated[ended] = (
                    result.terminated[ended],
                    result.truncated[ended],
                )
                success[ended], off_floor[ended] = result.success[ended], result.off_floor[ended]
                final_estimates[ended] = self._estimate()[ended]
                active &= ~ended
        success[active], off_floor[active] = result.success[active], result.off_floor[active]
        if self.shield is not None:
            total -= shielded_price(self.simulation.reward_weights, shielded.sum(1), self.shield)
        done = ~active
        estimated = self._estimate()
        estimated[done] = final_estimates[done]
        self._estimated = estimated
        observation = goal_relative_observation(estimated, self.task)
        if self.history is not None:
            opened = self.simulation.latched  # this decision's slot, as the plant held it
            command = applied_command(np.asarray(actions, dtype=float)[:, 0], opened)
            observation = self.history.push(observation, command)
        info: dict[str, Any] = {
            "is_success": success,
            "off_floor": off_floor,
            "valves_shielded": shielded,
        }
        if done.any():
            final_obs = np.full(count, None, dtype=object)
            index = np.flatnonzero(done)
            for env in index:
                final_obs[env] = observation[env].copy()
            info.update(
                final_obs=final_obs, _final_obs=done, final_info=dict(info), _final_info=done
            )
            self._start(index)
            first = goal_relative_observation(self._estimated[index], self.task)
            if self.history is not None:
                first = self.history.start(index, first)
            observation[index] = first
        return observation, total, terminated, truncated, info

    def _start(
        self, index: np.ndarray, floor: Any = None, starts: Any = None, courses: Any = None
    ) -> None:
        """New episodes on platforms `index`: the level's draws, floor maps and courses
        (unless a reset gives `floor`, `starts` and `courses`)."""
        draw = draw_randomization(self.level, self.params, self.np_random, len(index))
        measurement = self.simulation.reset(
            self.np_random,
            index,
            floor=self._floor if floor is None else floor,
            starts=starts,
            courses=courses,
            valve_thrust_n=draw.valve_thrust_n if self.level else None,
            mass_scale=draw.mass_scale,
            inertia_scale=draw.inertia_scale,
            noise_scale=draw.noise_scale,
        )
        self.estimator.reset(index, measurement)
        if self._timer is not None:
            self._timer.reset(index)
        self._estimated[index] = self._estimate()[index]

    def _filter(self, result: SimulationStep) -> None:
        """Step the estimator with one physics step's sensors and commanded input (with an
        IMU: its readout and the pose's age, the ``observe_sensors`` entries)."""
        if self._inertial:
            simulation = self.simulation
            self.estimator.step(
                result.measurement,
                result.commanded_input,
                simulation.imu.readout(),
                result.fresh,
                simulation.sensors.age_s,
            )
        else:
            self.estimator.step(result.measurement, result.commanded_input, result.fresh)

    def _estimate(self) -> np.ndarray:
        """`EstimatedState`'s observation (num_envs, 14 + k) of the current estimates."""
        simulation = self.simulation
        observation = np.concatenate(
            (simulation.sensors.last, simulation.reference, simulation.extra_observation), axis=1
        )
        low, high = self._bounds
        return estimated_observation(self.estimator.state, observation, low, high)
