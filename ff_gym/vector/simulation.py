"""N simulated platforms with their task, reward and episode end, stepped at once.

`BatchedSimulation` is what `ff_gym.env.FloatingPlatformEnv` with its `SimulatedPlant` is,
for N platforms of one platform file at once: the same physics (`ff_gym.vector.physics`),
sensors (`ff_gym.vector.sensors`), task starts (the task's own `sample_start`) and goals,
reward (`ff_gym.env.step_reward`), success set, hold window after it, floor fence and time
limit. It runs pose tasks
(``goal``, ``stabilize``: a reference that is the goal at rest); a tracking reference runs
on the pymunk env. It does not reset platforms by itself: the vector envs of this package
choose when (autoreset) and with what.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ff_gym.env import (
    FloatingPlatformEnv,
    floor_fence,
    hold_steps,
    progress_potential,
    step_reward,
)
from ff_gym.floor import floor_grid_origin, random_floor_heights
from ff_gym.geometry import wrap_angle
from ff_gym.physics import PhysicsOptions
from ff_gym.simulated_plant import RANDOM_FLOOR, SimulatedPlant, resolve_floor
from ff_gym.tasks import TaskErrors, task_errors
from ff_gym.vector.physics import BatchedPhysics, BatchedValves, impulse_table
from ff_gym.vector.sensors import BatchedSensors


class SimulationStep(NamedTuple):
    """What one physics step gives for every platform (first axis: the platform)."""

    measurement: np.ndarray  # (count, 4): measured x, y, yaw (wrapped), wheel speed
    fresh: np.ndarray  # (count,) bool: the sample was not dropped
    reward: np.ndarray  # (count,)
    terminated: np.ndarray  # (count,) bool: left the floor, or a goal reached (and held)
    truncated: np.ndarray  # (count,) bool: the time limit
    success: np.ndarray  # (count,) bool: inside the success set
    success_time_s: np.ndarray  # (count,): when the episode first entered it (NaN: not yet)
    off_floor: np.ndarray  # (count,) bool
    errors: TaskErrors  # arrays (count,) each
    commanded_input: np.ndarray  # (count, 1 + n): torque commanded and each valve's thrust as
    # the platform file models it (`ff_gym.physics.CommandedInput`, batched); the
    # simulation's own array, overwritten by the next step: copy to keep it


class BatchedSimulation:
    """N platforms as `template` (a `FloatingPlatformEnv` on its `SimulatedPlant`) is one.

    The template fixes everything: the platform, the task, the reward weights, the success
    set, the hold window after it (each platform's until a reset gives another), the time
    limit, the physics and sensor options, the disturbances and the default
    floor map (each platform's until a reset gives another: ``"random"``, a new map per
    platform from the reset's generator, or a `Heightmap` on the same grid). Mass, yaw
    inertia, valve thrusts and sensor noise may differ per platform from one reset to the
    next (domain randomization); the valve geometry, wheel and rates are the file's.
    """

    def __init__(self, template: FloatingPlatformEnv, count: int):
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {count!r}")
        plant = template.plant
        if not isinstance(plant, SimulatedPlant):
            raise ValueError(
                "the batched simulator needs a FloatingPlatformEnv on its SimulatedPlant"
            )
        task = template.task
        if len(task.reference_states()):
            raise ValueError(
                f"the batched simulator runs pose tasks (goal, stabilize), not {task.name!r}; "
                "a tracking reference runs on FloatingPlatform-v0"
            )
        self.params = params = template.params
        self.count = count
        self.task = task
        self.physics_options = plant.physics_options
        self.reward_weights = template.reward_weights
        self.success = template.success
        self.end_time_s = min(task.end_time_s(), template.max_episode_s)
        self.dt = params.rates.physics_dt_s
        self.steps_per_slot = params.rates.steps_per_valve_slot
        self.default_floor = plant.heightmap
        episode_steps = (
            math.ceil(self.end_time_s / self.dt) if math.isfinite(self.end_time_s) else 0
        )
        impulses = impulse_table(
            (*task.disturbances(), *plant.disturbances), self.dt, episode_steps
        )
        self.physics = BatchedPhysics(
            params, count, self.default_floor, self.physics_options, impulses
        )
        self.physics.floors.set_heightmap(np.arange(count), self.default_floor)
        self.sensors = BatchedSensors(params.sensors, plant.sensor_options, count, self.dt)
        self.fence = floor_fence(params)
        self.goal = np.zeros((count, 7))
        self.reference = np.zeros((count, 7))  # the observation's reference: the goal, yaw wrapped
        self._set_goals(np.arange(count), None)
        self._potential = np.zeros(count)
        self.success_hold_s = np.full(count, template.success_hold_s)
        self._hold_steps = np.full(count, hold_steps(template.success_hold_s, self.dt))
        self.success_time_s = np.full(count, np.nan)
        self._success_step = np.full(count, -1)
        self.latched = np.zeros((count, params.thrusters.count), dtype=bool)
        self._commanded = np.zeros((count, 1 + params.thrusters.count))
        # The valves as the platform file models them (the estimator's input).
        self._modelled_valves = BatchedValves(params, count, self.dt, PhysicsOptions())
        self._modelled_thrust: np.ndarray | None = None  # its last array, copied to _commanded

    @property
    def step_index(self) -> np.ndarray:
        """Physics steps (count,) since each platform's reset."""
        return self.physics.steps

    @property
    def state(self) -> np.ndarray:
        """True states (count, 7), yaw unwrapped."""
        return np.stack(self.physics.state, axis=1)

    def reset(
        self,
        rng: np.random.Generator,
        index: np.ndarray,
        *,
        floor: Any = None,
        starts: np.ndarray | None = None,
        goals: np.ndarray | None = None,
        valve_thrust_n: np.ndarray | None = None,
        mass_scale: np.ndarray | None = None,
        inertia_scale: np.ndarray | None = None,
        noise_scale: np.ndarray | None = None,
        success_hold_s: np.ndarray | None = None,
    ) -> np.ndarray:
        """Start a new episode on platforms `index`; returns their first measurements.

        Draws from `rng` in the pymunk plant's order: floor maps (``floor="random"``), the
        task's starts (unless ``starts`` (k, 7) are given), the thrust spread (when the
        physics option is on and no ``valve_thrust_n`` (k, n) is given: around the platform
        file's ``thrust_per_valve_n``), the first samples. ``floor=None`` keeps each
        platform's map (as the pymunk plant keeps its own); scales default to 1;
        ``success_hold_s`` (k,) (checked by the caller) are the platforms' hold windows from
        this episode on (None: each keeps its own).
        """
        index = np.asarray(index, dtype=np.intp)
        k = len(index)
        params = self.params
        floors = self.physics.floors
        if isinstance(floor, str) and floor == RANDOM_FLOOR:
            if floors.origin_m != floor_grid_origin(params.floor):
                raise ValueError("random floor maps need the platform's own floor grid")
            floors.set_maps(index, random_floor_heights(params.floor, rng, k))
        elif floor is not None:
            floors.set_heightmap(index, resolve_floor(floor, params, rng=None))
        wheel_speed = params.wheel.start_speed_rad_s
        if starts is None:
            starts = np.array([self.task.sample_start(rng, wheel_speed) for _ in range(k)])
        thrusters = params.thrusters
        if valve_thrust_n is None:
            valve_thrust_n = np.tile(np.array(thrusters.thrust_per_valve_n), (k, 1))
            if self.physics_options.thrust_spread:
                spread = thrusters.thrust_spread_n * rng.standard_normal((k, thrusters.count))
                valve_thrust_n = np.maximum(valve_thrust_n + spread, 0.0)
        ones = np.ones(k)
        body = params.body
        self.physics.reset(
            index,
            starts,
            valve_thrust_n,
            body.mass_kg * (ones if mass_scale is None else mass_scale),
            body.yaw_inertia_kg_m2 * (ones if inertia_scale is None else inertia_scale),
        )
        self._set_goals(index, goals)
        if success_hold_s is not None:
            self.success_hold_s[index] = success_hold_s
            self._hold_steps[index] = [hold_steps(s, self.dt) for s in success_hold_s]
        self.success_time_s[index] = np.nan
        self._success_step[index] = -1
        self.latched[index] = False
        self._modelled_valves.reset(index)
        self._commanded[index] = 0.0
        true = np.asarray(starts, dtype=float)[:, [0, 1, 2, 6]]
        self.sensors.reset(rng, index, true, ones if noise_scale is None else noise_scale)
        errors = task_errors(np.asarray(starts, dtype=float).T, self.goal[index].T, np)
        self._potential[index] = progress_potential(self.reward_weights, errors)
        return self.sensors.last[index]

    def _set_goals(self, index: np.ndarray, goals: np.ndarray | None) -> None:
        """Platforms `index` get `goals` (len(index), 7), or the task's default goal."""
        if goals is None:
            wheel_speed = self.params.wheel.start_speed_rad_s
            goals = np.tile(self.task.default_goal(wheel_speed), (len(index), 1))
        self.goal[index] = goals
        self.reference[index] = goals
        self.reference[index, 2] = wrap_angle(self.goal[index, 2])

    def step(
        self, rng: np.random.Generator, torque_nm: np.ndarray, valves: np.ndarray
    ) -> SimulationStep:
        """One physics step of every platform: wheel torques (count,) (N m, commanded) and
        valve commands (count, n), taken only where a valve slot starts."""
        physics = self.physics
        latch = physics.steps % self.steps_per_slot == 0
        physics.valves.command(latch, valves)
        self._modelled_valves.command(latch, valves)
        if latch.any():
            self.latched[latch] = valves[latch]
        self._commanded[:, 0] = torque_nm
        thrust = self._modelled_valves.advance()
        if thrust is not self._modelled_thrust:  # the same array until a thrust changes
            self._modelled_thrust = thrust
            self._commanded[:, 1:] = thrust
        physics.step(torque_nm)
        state = physics.state
        x, y = state[0], state[1]
        measurement = self.sensors.measure(rng, np.stack((x, y, state[2], state[6]), axis=1))
        errors = task_errors(state, self.goal.T, np)
        off_floor = (np.abs(x) > self.fence[0]) | (np.abs(y) > self.fence[1])
        success = errors.within(self.success)
        entered = success & (self._success_step < 0)  # first entry this episode
        steps = physics.steps
        if entered.any():
            self._success_step[entered] = steps[entered]
            self.success_time_s[entered] = steps[entered] * self.dt
        ends_on_success = self.task.terminate_on_success
        potential = progress_potential(self.reward_weights, errors)
        reward = step_reward(
            self.reward_weights,
            potential - self._potential,
            errors,
            entered if ends_on_success else success,  # a goal's bonus: once
            physics.valves.open_valve_seconds,
            torque_nm / self.params.wheel.torque_limit_nm,
            self.dt,
            self.task.terminate_on_success,
            off_floor,
        )
        self._potential = potential
        held = (self._success_step >= 0) & (steps >= self._success_step + self._hold_steps)
        terminated = off_floor | (held & ends_on_success)
        truncated = steps * self.dt >= self.end_time_s - 1e-9
        return SimulationStep(
            measurement,
            self.sensors.fresh,
            reward,
            terminated,
            truncated,
            success,
            self.success_time_s,
            off_floor,
            errors,
            self._commanded,
        )
