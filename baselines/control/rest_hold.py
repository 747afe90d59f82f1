"""Bring a body to rest with binary valves and a wheel: each slot, the valves that leave it slowest.

`RestHold.decide(state, disturbance)` is called once per valve slot with the estimated
state ``[x, y, yaw, xdot, ydot, yaw rate, wheel speed]`` (m, rad, m/s, rad/s) and the
estimated disturbance wrench (N, N, N m; world frame: the floor's slope, a valve's
mismatch). For every valve set S that opens no co-located opposite pair
(`baselines.control.modulator.opposing_valve_pairs`: their wrenches cancel), it predicts
the body's velocity v_S and yaw rate w_S at the slot's end, S held for the slot with the
disturbance acting, and the wheel's torque (held for the slot too) the one that brings the
yaw rate to zero (within its torque limit, and never driving the wheel further past its
rated speed); it opens the set of least

    J(S) = |v_S - v_goal|^2 / speed_scale^2 + (w_S / yaw_rate_scale)^2 + valve_price |S|

with v_goal = -(position - anchor) / return_time_s, at most ``return_speed_m_s``: rest,
drifting slowly back to the ``anchor`` (`reset`), so that a body on a slope does not walk
away one pulse at a time. A set's yaw torque is the price it pays in w_S: on a body whose
valves give no torque-free force in some direction (a docked stack, its centre off the
platform's) the wheel takes what it can in the slot and the rest shows in w_S.

The default scales are the bounds of the docking task's ``capture`` success set
(`ff_gym.tasks.docking.HOLD`); ``valve_price`` keeps the valves shut when nothing is owed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from baselines.control.modulator import opposing_valve_pairs, valve_sets
from ff_gym.geometry import body_to_world
from ff_gym.model import PlatformModel
from ff_gym.params import PlatformParams
from ff_gym.tasks.docking import HOLD

_AT_REST = HOLD.final  # the docking task's rest: speed and yaw rate bounds


@dataclass(frozen=True)
class RestHoldSettings:
    """The rest hold's cost scales (m/s, rad/s), valve price (J's units, per valve open for
    a slot) and its pull back to the anchor (s, m/s)."""

    speed_scale_m_s: float = _AT_REST.speed_m_s
    yaw_rate_scale_rad_s: float = _AT_REST.yaw_rate_rad_s
    valve_price: float = 0.02
    return_time_s: float = 30.0
    return_speed_m_s: float = 0.002

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be positive and finite, got {value!r}")


class RestHold:
    """The rest hold of one platform (see the module docstring); `slot_s` the valve slot."""

    def __init__(
        self, params: PlatformParams, slot_s: float, settings: RestHoldSettings | None = None
    ):
        if not (math.isfinite(slot_s) and slot_s > 0):
            raise ValueError(f"slot_s: must be positive and finite, got {slot_s!r}")
        self.settings = settings or RestHoldSettings()
        self._slot_s = slot_s
        self._body = params.body
        self._wheel = params.wheel
        thrust = np.asarray(params.thrusters.thrust_per_valve_n)
        sets = valve_sets(thrust)
        for a, b in opposing_valve_pairs(params):
            sets = sets[~(sets[:, a] & sets[:, b])]
        wrench = PlatformModel(params).body_wrench_matrix[:, 1:] * thrust  # (3, n), N and N m
        self._sets = sets
        self._set_wrench = sets @ wrench.T  # (sets, 3): body Fx, Fy (N), Tz (N m)
        self._set_sizes = sets.sum(axis=1)
        self._anchor: np.ndarray | None = None

    def reset(self, anchor_m: tuple[float, float] | np.ndarray) -> None:
        """Hold at rest near `anchor_m` (x, y, m) from now on."""
        self._anchor = np.array(anchor_m, dtype=float)

    def decide(
        self, state: np.ndarray, disturbance: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> tuple[float, tuple[bool, ...]]:
        """(wheel torque N m, valves open) for the slot that starts in `state`, the
        `disturbance` (fx N, fy N, torque N m) acting."""
        if self._anchor is None:
            raise RuntimeError("call RestHold.reset(anchor_m) before decide")
        settings, dt = self.settings, self._slot_s
        force_x, force_y, disturbance_torque = disturbance
        x, y, yaw, vx, vy, rate, wheel_rad_s = (float(v) for v in state[:7])
        fx, fy = body_to_world(self._set_wrench[:, 0], self._set_wrench[:, 1], yaw, np)
        vx_s = vx + dt * (fx + force_x) / self._body.mass_kg
        vy_s = vy + dt * (fy + force_y) / self._body.mass_kg
        inertia = self._body.yaw_inertia_kg_m2
        # the body turns at (T_S + T_d - tau) / I: the torque that stops it within the slot
        turning = self._set_wrench[:, 2] + disturbance_torque
        low, high = self._wheel_torque_range(wheel_rad_s)
        torque = np.clip(turning + inertia * rate / dt, low, high)
        rate_s = rate + dt * (turning - torque) / inertia
        pull = -(np.array([x, y]) - self._anchor) / settings.return_time_s
        pull *= min(1.0, settings.return_speed_m_s / max(float(np.hypot(*pull)), 1e-12))
        cost = (
            ((vx_s - pull[0]) ** 2 + (vy_s - pull[1]) ** 2) / settings.speed_scale_m_s**2
            + (rate_s / settings.yaw_rate_scale_rad_s) ** 2
            + settings.valve_price * self._set_sizes
        )
        best = int(np.argmin(cost))
        return float(torque[best]), tuple(bool(v) for v in self._sets[best])

    def _wheel_torque_range(self, wheel_rad_s: float) -> tuple[float, float]:
        """The motor torques (N m) the wheel can give for a slot within its limit without
        passing its rated speed (past it, any that does not drive it further)."""
        limit, rated = self._wheel.torque_limit_nm, self._wheel.rated_speed_rad_s
        room = self._wheel.inertia_kg_m2 / self._slot_s
        low = max(-limit, min(0.0, room * (-rated - wheel_rad_s)))
        high = min(limit, max(0.0, room * (rated - wheel_rad_s)))
        return low, high
