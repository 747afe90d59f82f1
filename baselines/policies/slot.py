"""Policies on an estimated state: the estimator loop every such policy runs, and the base of
those that decide once per valve slot.

`EstimatorLoop` keeps an estimator up to date at every env step: reset from the first
measurement, then stepped with the input the policy commanded at the step before, as the
platform file models it (`ff_gym.physics.CommandedInput`), and the measurement (one equal
to the previous bit for bit is a dropped sample; under a ``[sensors.pose]`` schedule, where
the wheel speed is new at every step, one whose pose is). The reference stack
(`baselines.policies.reference.ReferencePolicy`) runs it with its own estimator, or, on a
platform file with an IMU, `InertialLoop`: `ff_gym.inertial_estimation.InertialEstimator`
fed from the ``observe_sensors`` entries (`estimator_loop` picks one).

`SlotPolicy` runs it with the paper's Kalman filter (`ff_gym.estimation.StateEstimator`
on the platform file it is given), the estimator it is given, or the loop it is given
(`baselines.policies.AgentPolicy`'s: `estimator_loop`'s, so the inertial filter on a
platform file with an IMU) and, at each valve slot's
start, asks the subclass's ``_decide(observation, time_s)`` for ``(torque_nm, valves,
action)`` and holds that action for the slot, its valves made legal where the file gives
valve timing limits (`ff_gym.wrappers.legal_action`, as
`ff_gym.wrappers.ValveRateDecisions` does): the plant changes none, and ``_valves`` are
the valves that open. `baselines.policies.AgentPolicy`,
`baselines.policies.excitation.ExcitationPolicy` and the docking stack's hold
(`baselines.policies.docking.StackHold`) are its kinds.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np

from ff_gym.env import MEASUREMENT_SIZE
from ff_gym.estimation import StateEstimator
from ff_gym.inertial_estimation import InertialEstimator, observed_sensors
from ff_gym.params import PlatformParams
from ff_gym.physics import CommandedInput
from ff_gym.valve_timing import PlannedValves, ValveTimer
from ff_gym.wrappers import legal_action


class EstimatorLoop:
    """An estimator stepped at every env step with what was commanded (module docstring)."""

    def __init__(self, estimator: Any, params: PlatformParams):
        self.estimator = estimator
        # the entries a held sample repeats: the pose alone under a schedule, else all
        self._held = slice(0, 3) if params.sensors.pose is not None else slice(None)
        self._input = CommandedInput(params)
        self._steps_per_slot = params.rates.steps_per_valve_slot
        self.step = 0  # env steps taken since the reset

    @property
    def commanded_timer(self) -> ValveTimer | None:
        """The timing limits' state of the valves as commanded (None without limits)."""
        return self._input.timer

    @property
    def commanded_input(self) -> np.ndarray:
        """The input ``[tau, f0 ..]`` acting now as the file models it (what the estimator
        predicts with at the next step)."""
        return self._input.value

    def reset(
        self, observation: np.ndarray, rates: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> None:
        """Start from the episode's first observation (its measurement), at rest or moving at
        `rates` (``[xdot, ydot, thetadot]``, known from elsewhere)."""
        measured = observation[:MEASUREMENT_SIZE]
        self.estimator.reset(measured, rates)
        self._input.reset()
        self._previous = measured.tolist()
        self.step = 0

    def continue_from(self, other: EstimatorLoop) -> None:
        """Go on with the valves `other` commanded (its commands still in flight under the
        file's valve delay, how long each valve has been open or closed), not closed ones:
        after `reset`, for a policy taking over from another at a slot's start. The
        valves' thrusts are the same in both loops' files (a stack's thrusters are the
        platform's, seen from elsewhere)."""
        self._input = copy.deepcopy(other._input)

    def observe(self, observation: np.ndarray) -> bool:
        """Take in this step's observation; whether a valve slot starts at this step."""
        if self.step > 0:
            self._update(observation)
        return self.step % self._steps_per_slot == 0

    def _update(self, observation: np.ndarray) -> None:
        """Step the estimator with the measurement, fresh unless its held entries repeat."""
        measured = observation[:MEASUREMENT_SIZE]
        values = measured.tolist()
        fresh = values[self._held] != self._previous[self._held]
        self.estimator.step(measured, self._input.value, fresh=fresh)
        self._previous = values

    def commanded(self, torque_nm: float, valves: tuple[bool, ...] | None) -> None:
        """What this step commands: the wheel torque and, at a slot's start, the valves."""
        self._input.step(torque_nm, valves)
        self.step += 1


class InertialLoop(EstimatorLoop):
    """`EstimatorLoop` of an `InertialEstimator` on an observation that ends with the
    ``observe_sensors`` entries of a platform file with an IMU: the pose is fresh where
    their flag says so, its age and the IMU's samples are theirs."""

    def _update(self, observation: np.ndarray) -> None:
        fresh, age, imu = observed_sensors(observation)
        self.estimator.step(observation[:MEASUREMENT_SIZE], self._input.value, imu, fresh, age)


def estimator_loop(env: Any, params: PlatformParams, estimator: Callable[[], Any]) -> EstimatorLoop:
    """The loop of a policy on `env` (its ``unwrapped`` env): an `InertialLoop` where
    `params` has a ``[sensors.imu]`` table, else an `EstimatorLoop` of ``estimator()``.
    ValueError in one line on an IMU the env does not observe."""
    if params.sensors.imu is None:
        return EstimatorLoop(estimator(), params)
    if not getattr(env.unwrapped, "observe_sensors", False):
        raise ValueError(
            "the platform file has an IMU ([sensors.imu]): the policy reads it from the "
            "observation, so make the env with observe_sensors=True"
        )
    return InertialLoop(InertialEstimator(params), params)


class SlotPolicy:
    """Estimate every step, decide every slot (see the module docstring)."""

    def __init__(
        self,
        env: Any,
        params: PlatformParams,
        estimator: Any | None = None,
        loop: EstimatorLoop | None = None,
    ):
        """`estimator` (default: `StateEstimator` on `params`) in an `EstimatorLoop`, or the
        `loop` given (an `estimator_loop`; then no `estimator`)."""
        base = env.unwrapped
        self.action_form = base.action_form
        self.dt = base.dt
        if loop is None:
            loop = EstimatorLoop(StateEstimator(params) if estimator is None else estimator, params)
        elif estimator is not None:
            raise ValueError("SlotPolicy takes an estimator or a loop, not both")
        self._loop, self.estimator = loop, loop.estimator
        self._slot_s = params.rates.steps_per_valve_slot * base.dt
        self._idle = (0.0, (False,) * params.thrusters.count)
        self._planned = PlannedValves.of(params)

    def _decide(
        self, observation: np.ndarray, time_s: float
    ) -> tuple[float, tuple[bool, ...], np.ndarray]:
        """(wheel torque N m, valves, the env action) for the slot that starts now."""
        raise NotImplementedError

    def reset(
        self,
        observation: np.ndarray,
        info: dict[str, Any] | None = None,
        rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Start from `observation` (`info` is not read), at rest or moving at `rates`."""
        self._loop.reset(observation, rates)
        self._slot = 0  # slots decided so far
        self._torque_nm, self._valves = self._idle
        if self._planned is not None:
            self._planned.reset()

    def continue_valves(self, loop: EstimatorLoop) -> None:
        """Go on from the valves another policy's `loop` commanded (`EstimatorLoop.
        continue_from`; after `reset`, at a slot's start): under timing limits the first
        slots decided are then legal as the plant sees them."""
        self._loop.continue_from(loop)
        timer = self._loop.commanded_timer
        if self._planned is not None and timer is not None:
            self._planned.continue_from(timer)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        slot_start = self._loop.observe(observation)
        if slot_start:
            self._torque_nm, self._valves, self._action = self._decide(
                observation, self._loop.step * self.dt
            )
            if self._planned is not None:
                self._action, self._valves = legal_action(
                    self.action_form, self._planned, self._action
                )
            self._slot += 1
        self._loop.commanded(self._torque_nm, self._valves if slot_start else None)
        return self._action
