"""Action forms of the env: each turns an action into (wheel torque N m, valve commands).

- ``"continuous"`` (default; PPO and SAC work with it unwrapped):
  ``Box(-1, 1, (1 + n,), float32)``. Entry 0 is the wheel torque as a fraction of its
  limit; entries 1..n open valve i-1 when > 0.
- ``"multibinary"``: ``MultiBinary(n + 2)``: n valve bits, then two wheel bits
  (+limit, -limit; both or neither give zero torque): the bang-bang wheel of the paper.
- ``"multidiscrete"``: ``MultiDiscrete([levels] + [2] * n)``: the wheel torque in
  `wheel_levels` evenly spaced steps over [-limit, limit], then one bit per valve.

Every form rejects an action of the wrong shape, with NaN, or out of its range with an
`ActionError` that names the problem, before anything in the env changes.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces


class ActionError(ValueError):
    """An action does not belong to the env's action space."""


def _as_list(action: object, length: int, form: str) -> list:
    if type(action) is np.ndarray and action.shape == (length,) and action.dtype.kind in "fiub":
        return action.tolist()  # the common case, checked cheaply
    array = np.asarray(action)
    if not (np.issubdtype(array.dtype, np.number) or array.dtype == bool):
        raise ActionError(f"{form} action must be numeric, got dtype {array.dtype}")
    if array.shape != (length,):
        raise ActionError(f"{form} action must have shape ({length},), got {array.shape}")
    return array.tolist()


class ContinuousActions:
    """Box(-1, 1): wheel torque fraction, then valve i open when its entry is > 0."""

    name = "continuous"

    def __init__(self, valve_count: int, torque_limit_nm: float):
        self.valve_count = valve_count
        self.torque_limit_nm = torque_limit_nm
        self.space = spaces.Box(-1.0, 1.0, (1 + valve_count,), np.float32)

    def decode(self, action: object) -> tuple[float, tuple[bool, ...]]:
        values = _as_list(action, 1 + self.valve_count, self.name)
        total = sum(values)
        if total != total or min(values) < -1.0 or max(values) > 1.0:  # NaN != NaN
            self._raise_for(values)
        return values[0] * self.torque_limit_nm, tuple([v > 0.0 for v in values[1:]])

    @staticmethod
    def _raise_for(values: list) -> None:
        for index, value in enumerate(values):
            if math.isnan(value):
                raise ActionError(f"action[{index}] is NaN")
            if not -1.0 <= value <= 1.0:
                raise ActionError(f"action[{index}] = {value} is outside [-1, 1]")

    def decode_batch(self, actions: object, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Wheel torques (count,) (N m) and valve commands (count, n) of `count` actions."""
        array = _as_batch(actions, count, 1 + self.valve_count, self.name)
        _raise_for_rows(~((array >= -1.0) & (array <= 1.0)), array, self.name, "in [-1, 1]")
        return array[:, 0].astype(float) * self.torque_limit_nm, array[:, 1:] > 0.0

    def encode(self, torque_nm: float, valves: tuple[bool, ...]) -> np.ndarray:
        """The action that commands this torque and these valves."""
        fraction = min(max(torque_nm / self.torque_limit_nm, -1.0), 1.0)
        return np.array([fraction, *(1.0 if v else -1.0 for v in valves)], dtype=np.float32)


def _as_batch(actions: object, count: int, length: int, form: str) -> np.ndarray:
    """`actions` as an array (count, length) of numbers, or ActionError naming the problem."""
    array = np.asarray(actions)
    if not (np.issubdtype(array.dtype, np.number) or array.dtype == bool):
        raise ActionError(f"{form} actions must be numeric, got dtype {array.dtype}")
    if array.shape != (count, length):
        raise ActionError(
            f"{form} actions must have shape (num_envs, {length}) = ({count}, {length}), "
            f"got {array.shape}"
        )
    return array


def _raise_for_rows(bad: np.ndarray, array: np.ndarray, form: str, allowed: str) -> None:
    if bad.any():
        env, entry = np.argwhere(bad)[0]
        raise ActionError(
            f"{form} action of env {env}: entry {entry} is {array[env, entry]}, not {allowed}"
        )


def _check_integers(values: list, highs: list[int], form: str) -> None:
    for index, (value, high) in enumerate(zip(values, highs)):
        if isinstance(value, float) and (math.isnan(value) or value != int(value)):
            raise ActionError(f"{form} action[{index}] is {value!r}: not an integer")
        if not 0 <= value < high:
            raise ActionError(f"{form} action[{index}] = {value} is outside [0, {high - 1}]")


class MultiBinaryActions:
    """MultiBinary(n + 2): valve bits, then wheel +limit and -limit bits."""

    name = "multibinary"

    def __init__(self, valve_count: int, torque_limit_nm: float):
        self.valve_count = valve_count
        self.torque_limit_nm = torque_limit_nm
        self.space = spaces.MultiBinary(valve_count + 2)

    def decode(self, action: object) -> tuple[float, tuple[bool, ...]]:
        values = _as_list(action, self.valve_count + 2, self.name)
        _check_integers(values, [2] * len(values), self.name)
        positive, negative = values[-2], values[-1]
        torque = (int(positive) - int(negative)) * self.torque_limit_nm
        return float(torque), tuple(bool(v) for v in values[: self.valve_count])

    def decode_batch(self, actions: object, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Wheel torques (count,) (N m) and valve commands (count, n) of `count` actions."""
        array = _as_batch(actions, count, self.valve_count + 2, self.name)
        _raise_for_rows((array != 0) & (array != 1), array, self.name, "0 or 1")
        n = self.valve_count
        torque = (array[:, n].astype(float) - array[:, n + 1]) * self.torque_limit_nm
        return torque, array[:, :n].astype(bool)


class MultiDiscreteActions:
    """MultiDiscrete([levels] + [2] * n): wheel torque level, then valve bits."""

    name = "multidiscrete"

    def __init__(self, valve_count: int, torque_limit_nm: float, wheel_levels: int = 5):
        if wheel_levels < 2:
            raise ValueError(f"wheel_levels must be at least 2, got {wheel_levels}")
        self.valve_count = valve_count
        self.torque_levels_nm = np.linspace(
            -torque_limit_nm, torque_limit_nm, wheel_levels
        ).tolist()
        self.space = spaces.MultiDiscrete([wheel_levels] + [2] * valve_count)
        self._highs = [wheel_levels] + [2] * valve_count

    def decode(self, action: object) -> tuple[float, tuple[bool, ...]]:
        values = _as_list(action, 1 + self.valve_count, self.name)
        _check_integers(values, self._highs, self.name)
        return self.torque_levels_nm[int(values[0])], tuple(bool(v) for v in values[1:])

    def decode_batch(self, actions: object, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Wheel torques (count,) (N m) and valve commands (count, n) of `count` actions."""
        array = _as_batch(actions, count, 1 + self.valve_count, self.name)
        highs = np.array(self._highs)
        outside = (array < 0) | (array >= highs) | (array != np.round(array))
        _raise_for_rows(outside, array, self.name, "an integer in range")
        levels = np.array(self.torque_levels_nm)
        return levels[array[:, 0].astype(int)], array[:, 1:].astype(bool)


ACTION_FORMS = {
    form.name: form for form in (ContinuousActions, MultiBinaryActions, MultiDiscreteActions)
}

ActionForm = ContinuousActions | MultiBinaryActions | MultiDiscreteActions


def make_action_form(name: str, valve_count: int, torque_limit_nm: float, **options) -> ActionForm:
    """The action form called `name` (see module docstring)."""
    if name not in ACTION_FORMS:
        raise ValueError(f"action_type must be one of {sorted(ACTION_FORMS)}, got {name!r}")
    return ACTION_FORMS[name](valve_count, torque_limit_nm, **options)
