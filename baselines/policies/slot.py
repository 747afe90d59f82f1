"""The base of policies that decide once per valve slot on an estimated state.

`SlotPolicy` keeps the paper's Kalman filter (`ff_gym.estimation.StateEstimator` on the
platform file it is given) up to date at every env step: reset from the first
measurement, then stepped with the input the policy commanded as the file models it
(`ff_gym.physics.CommandedInput`) and the measurement (one equal to the previous bit for
bit is a dropped sample). At each valve slot's start it asks the subclass's
``_decide(observation, time_s)`` for ``(torque_nm, valves, action)`` and holds that action
for the slot. `baselines.policies.AgentPolicy` and `baselines.policies.excitation.ExcitationPolicy`
are its kinds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ff_gym.env import MEASUREMENT_SIZE
from ff_gym.estimation import StateEstimator
from ff_gym.params import PlatformParams
from ff_gym.physics import CommandedInput


class SlotPolicy:
    """Estimate every step, decide every slot (see the module docstring)."""

    def __init__(self, env: Any, params: PlatformParams):
        base = env.unwrapped
        self.action_form = base.action_form
        self.dt = base.dt
        self.estimator = StateEstimator(params)
        self._input = CommandedInput(params)
        self._steps_per_slot = params.rates.steps_per_valve_slot
        self._slot_s = self._steps_per_slot * base.dt
        self._idle = (0.0, (False,) * params.thrusters.count)

    def _decide(
        self, observation: np.ndarray, time_s: float
    ) -> tuple[float, tuple[bool, ...], np.ndarray]:
        """(wheel torque N m, valves, the env action) for the slot that starts now."""
        raise NotImplementedError

    def reset(self, observation: np.ndarray, info: dict[str, Any] | None = None) -> None:
        measured = observation[:MEASUREMENT_SIZE]
        self.estimator.reset(measured)
        self._input.reset()
        self._previous = measured.tolist()
        self._step = 0
        self._slot = 0  # slots decided so far
        self._torque_nm, self._valves = self._idle

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        measured = observation[:MEASUREMENT_SIZE]
        if self._step > 0:
            values = measured.tolist()
            self.estimator.step(measured, self._input.value, fresh=values != self._previous)
            self._previous = values
        slot_start = self._step % self._steps_per_slot == 0
        if slot_start:
            self._torque_nm, self._valves, self._action = self._decide(
                observation, self._step * self.dt
            )
            self._slot += 1
        self._step += 1
        self._input.step(self._torque_nm, self._valves if slot_start else None)
        return self._action
