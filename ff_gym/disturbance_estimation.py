"""The estimator with disturbance states: the unknown force and torque on the platform.

`DisturbanceEstimator` is `ff_gym.estimation.StateEstimator` with three more states: the
world-frame acceleration (d_x, d_y) and the yaw acceleration d_theta that the commanded
input does not explain (the floor's slope, a mismatch between valves), each a random walk.
The body dynamics become, per axis, ``p' = v``, ``v' = a_input + d``, ``d' = w``; the wheel
is as before. One linear Kalman filter of the 10 states ``[x, y, theta, xdot, ydot,
thetadot, omega_rw, d_x, d_y, d_theta]`` (numpy), the yaw innovation wrapped as in the
base class, the input's acceleration from the same eq. 3 (`_input_accelerations`).

`disturbance_wrench` gives the estimate as a force (N, world frame) and a torque (N m).
A step costs a few tens of microseconds (10 x 10 matrices): it is meant for followers
that use the estimate (the MPC follower, the reference policy's feed-forward option).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ff_gym.estimation import EstimatorTuning, StateEstimator
from ff_gym.geometry import wrap_angle
from ff_gym.params import PlatformParams

STATE_SIZE = 10
DISTURBANCE_NAMES = ("d_x", "d_y", "d_theta")
_MEASURED = (0, 1, 2, 6)


@dataclass(frozen=True)
class DisturbanceTuning:
    """Random-walk densities of the disturbance states and their prior.

    - ``force_walk_n2_per_s``: how fast the unknown force may change (N^2/s): the slope
      force changes as the platform moves over bumps (1 m correlation at 0.1 m/s: ~10 s).
      Default 0.05: a 2 N change is tracked within ~10 s.
    - ``torque_walk_n2m2_per_s``: the same for the torque (N^2 m^2/s). Default 0.005.
    - ``initial_force_std_n``, ``initial_torque_std_nm``: prior standard deviations at reset
      (the estimate starts at zero). Defaults 3 N (beyond REACSA's 2.2 N slope force) and
      0.5 N m.
    """

    force_walk_n2_per_s: float = 0.05
    torque_walk_n2m2_per_s: float = 0.005
    initial_force_std_n: float = 3.0
    initial_torque_std_nm: float = 0.5

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"DisturbanceTuning.{name} must be finite and > 0, got {value!r}")


class DisturbanceEstimator(StateEstimator):
    """`StateEstimator` plus the unknown force and torque; same interface, and
    `disturbance_wrench` ``(fx_n, fy_n, torque_nm)`` in the world frame."""

    def __init__(
        self,
        params: PlatformParams,
        tuning: EstimatorTuning | None = None,
        disturbance_tuning: DisturbanceTuning | None = None,
    ):
        super().__init__(params, tuning)
        self.disturbance_tuning = disturbance_tuning or DisturbanceTuning()
        body = params.body
        self._scales = np.array([body.mass_kg, body.mass_kg, body.yaw_inertia_kg_m2])
        self._h = np.zeros((len(_MEASURED), STATE_SIZE))
        self._h[range(len(_MEASURED)), _MEASURED] = 1.0
        self._r = np.diag([self._r_pos, self._r_pos, self._r_yaw, self._r_wheel])
        self._transition_dt = math.nan

    def reset(
        self,
        measurement: Sequence[float] | np.ndarray,
        rates: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    ) -> None:
        """`StateEstimator.reset`, the disturbance at zero with its prior."""
        super().reset(measurement, rates)
        tuning, dist = self.tuning, self.disturbance_tuning
        self._s = np.array(
            [self._x, self._y, self._th, self._vx, self._vy, self._om, self._w, 0.0, 0.0, 0.0]
        )
        prior = [
            self._r_pos,
            self._r_pos,
            self._r_yaw,
            tuning.initial_speed_std_m_s**2,
            tuning.initial_speed_std_m_s**2,
            tuning.initial_yaw_rate_std_rad_s**2,
            self._r_wheel,
            (dist.initial_force_std_n / self._scales[0]) ** 2,
            (dist.initial_force_std_n / self._scales[1]) ** 2,
            (dist.initial_torque_std_nm / self._scales[2]) ** 2,
        ]
        self._cov = np.diag(prior)

    @property
    def state(self) -> np.ndarray:
        """``[x, y, theta, xdot, ydot, thetadot, omega_rw]`` (theta continuous)."""
        self._check_ready()
        return self._s[:7].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Error covariance (10, 10): the state's 7, then d_x, d_y, d_theta."""
        self._check_ready()
        return self._cov.copy()

    @property
    def disturbance_wrench(self) -> tuple[float, float, float]:
        """Estimated unknown force (N, world x and y) and yaw torque (N m)."""
        self._check_ready()
        return tuple((self._s[7:] * self._scales).tolist())

    # ---------------------------------------------------------------- internals

    def _transition(self, dt: float) -> None:
        f = np.eye(STATE_SIZE)
        half_dt2 = 0.5 * dt * dt
        for position, velocity, disturbance in ((0, 3, 7), (1, 4, 8), (2, 5, 9)):
            f[position, velocity] = dt
            f[position, disturbance] = half_dt2
            f[velocity, disturbance] = dt
        q = np.zeros((STATE_SIZE, STATE_SIZE))
        terms = (dt**3 / 3.0, dt * dt / 2.0, dt)
        for axis, density in ((0, self._q_acc), (1, self._q_acc), (2, self._q_yaw)):
            position, velocity = axis, axis + 3
            q[position, position] = density * terms[0]
            q[position, velocity] = q[velocity, position] = density * terms[1]
            q[velocity, velocity] = density * terms[2]
        q[6, 6] = self._q_wheel * dt
        dist = self.disturbance_tuning
        walks = (
            dist.force_walk_n2_per_s / self._scales[0] ** 2,
            dist.force_walk_n2_per_s / self._scales[1] ** 2,
            dist.torque_walk_n2m2_per_s / self._scales[2] ** 2,
        )
        for index, walk in zip((7, 8, 9), walks):
            q[index, index] = walk * dt
        self._f, self._q, self._transition_dt = f, q, dt

    def _predict(self, u: list[float], dt: float) -> None:
        if dt != self._transition_dt:
            self._transition(dt)
        self._th = self._s[2]  # the input's B(theta) at this filter's yaw
        self._w = self._s[6]
        ax, ay, alpha, wheel_acc = self._input_accelerations(u, dt)
        input_effect = np.zeros(STATE_SIZE)
        half_dt2 = 0.5 * dt * dt
        input_effect[[0, 1, 2]] = np.array([ax, ay, alpha]) * half_dt2
        input_effect[[3, 4, 5]] = np.array([ax, ay, alpha]) * dt
        input_effect[6] = wheel_acc * dt
        self._s = self._f @ self._s + input_effect
        self._cov = self._f @ self._cov @ self._f.T + self._q

    def _update(self, measured: tuple[float, float, float, float]) -> None:
        innovation = np.array(measured) - self._s[list(_MEASURED)]
        innovation[2] = wrap_angle(innovation[2])
        h, cov = self._h, self._cov
        gain = np.linalg.solve(h @ cov @ h.T + self._r, h @ cov).T
        self._s = self._s + gain @ innovation
        identity_minus = np.eye(STATE_SIZE) - gain @ h
        self._cov = identity_minus @ cov @ identity_minus.T + gain @ self._r @ gain.T
