"""N of the paper's state estimators run at once (the batched `ff_gym.estimation`).

The same filters as `ff_gym.estimation.StateEstimator`, with the same constants
(`FilterConstants`) and covariance updates (`propagate_covariance`, `correct_covariance`):
a linear Kalman filter of each world axis and the wheel, and the SO(2) x R filter of the
yaw, driven by the commanded input with the wheel torque limited as the motor limits it.
A platform whose sample is stale only predicts.
"""

from __future__ import annotations

import numpy as np

from ff_gym.estimation import (
    EstimatorTuning,
    FilterConstants,
    correct_covariance,
    held_acceleration,
    process_noise,
    propagate_covariance,
)
from ff_gym.geometry import body_to_world, wrap_angle
from ff_gym.params import PlatformParams


def motor_torques(
    torque_nm: np.ndarray,
    speed_rad_s: np.ndarray,
    dt: float,
    limit_nm: float,
    rated_speed_rad_s: float,
    inertia_kg_m2: float,
) -> np.ndarray:
    """`ff_gym.estimation.motor_torque` of many wheels at once (arrays (count,))."""
    torque = np.clip(torque_nm, -limit_nm, limit_nm)
    new_speed = speed_rad_s + torque * dt / inertia_kg_m2
    over = (np.abs(new_speed) > rated_speed_rad_s) & (np.abs(new_speed) > np.abs(speed_rad_s))
    capped = np.copysign(np.maximum(rated_speed_rad_s, np.abs(speed_rad_s)), new_speed)
    return np.where(over, (capped - speed_rad_s) * inertia_kg_m2 / dt, torque)


class BatchedEstimator:
    """Estimates (count, 7) ``[x, y, theta, xdot, ydot, thetadot, omega_rw]`` of N platforms
    from their measurements (count, 4) and commanded inputs (count, 1 + n)."""

    def __init__(self, params: PlatformParams, count: int, tuning: EstimatorTuning | None = None):
        self.constants = constants = FilterConstants.of(params, tuning or EstimatorTuning())
        self.dt = dt = params.rates.physics_dt_s
        self._q_position = process_noise(constants.acceleration_density, dt)
        self._q_yaw = process_noise(constants.yaw_acceleration_density, dt)
        self._q_wheel = constants.wheel_acceleration_density * dt
        zeros = np.zeros(count)
        self.x, self.y, self.theta, self.vx, self.vy, self.omega, self.wheel = (
            zeros.copy() for _ in range(7)
        )
        self._p = (zeros.copy(), zeros.copy(), zeros.copy())
        self._py = (zeros.copy(), zeros.copy(), zeros.copy())
        self._pw = zeros.copy()

    @property
    def state(self) -> np.ndarray:
        """The estimates (count, 7), theta continuous (unwrapped)."""
        return np.stack(
            (self.x, self.y, self.theta, self.vx, self.vy, self.omega, self.wheel), axis=1
        )

    def reset(self, index: np.ndarray, measurement: np.ndarray) -> None:
        """Start platforms `index` from their measurements (len(index), 4), at rest."""
        c = self.constants
        self.x[index], self.y[index] = measurement[:, 0], measurement[:, 1]
        self.theta[index], self.wheel[index] = measurement[:, 2], measurement[:, 3]
        for array in (self.vx, self.vy, self.omega):
            array[index] = 0.0
        for covariance, values in (
            (self._p, (c.position_variance_m2, 0.0, c.initial_speed_variance)),
            (self._py, (c.yaw_variance_rad2, 0.0, c.initial_yaw_rate_variance)),
        ):
            for entry, value in zip(covariance, values):
                entry[index] = value
        self._pw[index] = c.wheel_variance_rad2_s2

    def step(self, measurement: np.ndarray, u: np.ndarray, fresh: np.ndarray) -> None:
        """One sensor period for every platform: predict with the input `u` (count, 1 + n)
        that acted over it, then correct with `measurement` (count, 4) where `fresh`."""
        self._predict(u)
        self._update(measurement, fresh)

    def _predict(self, u: np.ndarray) -> None:
        c, dt = self.constants, self.dt
        torque = motor_torques(
            u[:, 0], self.wheel, dt, c.torque_limit_nm, c.rated_speed_rad_s, c.wheel_inertia_kg_m2
        )
        accelerations = u[:, 1:] @ c.input_columns[1:] + torque[:, None] * c.input_columns[0]
        ax, ay = body_to_world(accelerations[:, 0], accelerations[:, 1], self.theta, np)
        alpha, wheel_acc = accelerations[:, 2], accelerations[:, 3]
        self.x, self.vx = held_acceleration(self.x, self.vx, ax, dt)
        self.y, self.vy = held_acceleration(self.y, self.vy, ay, dt)
        self.theta, self.omega = held_acceleration(self.theta, self.omega, alpha, dt)
        self.wheel = self.wheel + wheel_acc * dt
        self._p = propagate_covariance(self._p, dt, self._q_position)
        self._py = propagate_covariance(self._py, dt, self._q_yaw)
        self._pw = self._pw + self._q_wheel

    def _update(self, measurement: np.ndarray, fresh: np.ndarray) -> None:
        c = self.constants
        stale = ~fresh
        (k0, k1), p = correct_covariance(self._p, c.position_variance_m2)
        (j0, j1), py = correct_covariance(self._py, c.yaw_variance_rad2)
        gain = self._pw / (self._pw + c.wheel_variance_rad2_s2)
        if stale.any():
            for gains in (k0, k1, j0, j1, gain):
                gains[stale] = 0.0  # a stale sample corrects nothing
            p = tuple(np.where(fresh, new, old) for new, old in zip(p, self._p))
            py = tuple(np.where(fresh, new, old) for new, old in zip(py, self._py))
        ex, ey = measurement[:, 0] - self.x, measurement[:, 1] - self.y
        innovation = wrap_angle(measurement[:, 2] - self.theta)  # Log(R_meas R_est^T)
        self.x += k0 * ex
        self.vx += k1 * ex
        self.y += k0 * ey
        self.vy += k1 * ey
        self.theta += j0 * innovation
        self.omega += j1 * innovation
        self.wheel += gain * (measurement[:, 3] - self.wheel)
        self._p, self._py = p, py
        self._pw = self._pw - gain * self._pw  # unchanged where the gain is 0
