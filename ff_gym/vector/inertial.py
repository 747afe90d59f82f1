"""N of the IMU-driven filters run at once (the batched `ff_gym.inertial_estimation`).

`BatchedInertialEstimator` is, per platform, `ff_gym.inertial_estimation.InertialEstimator`:
the same constants (`InertialConstants`), propagation (`propagated`) and correction
(`corrected`) on arrays whose first axis is the platform, and the same scalar filter of
the wheel (the motor's torque as `ff_gym.vector.estimator.motor_torques` limits it). Each
platform keeps its own history of the last ``buffer_s`` (a ring of its IMU samples, states
and covariances): a late pose corrects the state of its capture, and the IMU samples
since then are propagated again, one sample at a time for every platform whose pose is
that late or later. Platforms reset, sample and get poses each on their own schedule.
"""

from __future__ import annotations

import numpy as np

from ff_gym.inertial_estimation import (
    NAV_DIM,
    InertialConstants,
    InertialTuning,
    corrected,
    propagated,
)
from ff_gym.model import STATE_DIM
from ff_gym.params import PlatformParams
from ff_gym.vector.estimator import motor_torques

IMU_ENTRIES = 5  # the readout: gyro, its age, accelerometer x, y, its age


class BatchedInertialEstimator:
    """Estimates (count, 7) ``[x, y, theta, xdot, ydot, thetadot, omega_rw]`` of N platforms
    from their measurements (count, 4), commanded inputs (count, 1 + n), IMU readouts
    (count, 5) and pose ages; `nav_state` (count, 11) and `nav_covariance` (count, 11, 11)
    are the navigation states (`ff_gym.inertial_estimation.NAV_NAMES`). Input that the
    scalar filter refuses (a pose outside the history, IMU ages that disagree) raises
    ValueError in one line before anything changes."""

    def __init__(
        self,
        params: PlatformParams,
        count: int,
        tuning: InertialTuning | None = None,
        buffer_s: float | None = None,
    ):
        self.constants = c = InertialConstants.of(params, tuning, buffer_s)
        self.dt = c.dt
        self._wheel = params.wheel
        self.count = count
        self._length = c.buffer_steps // c.imu_steps + 1  # entries a platform keeps
        self._states = np.zeros((count, self._length, NAV_DIM))
        self._covariances = np.zeros((count, self._length, NAV_DIM, NAV_DIM))
        self._samples = np.zeros((count, self._length, 3))
        self._head = np.zeros(count, dtype=np.intp)  # each one's latest entry
        self._s, self._p = np.zeros((count, NAV_DIM)), np.zeros((count, NAV_DIM, NAV_DIM))
        self._kept = np.ones(count, dtype=np.intp)  # its entries in the ring
        self._latest_step = np.zeros(count, dtype=np.intp)  # the step of its latest entry
        self.steps = np.zeros(count, dtype=np.intp)  # physics steps since each one's reset
        self._rate = np.zeros(count)  # its latest gyro sample
        self.wheel = np.zeros(count)
        self._pw = np.zeros(count)
        self._rows = np.arange(count)

    @property
    def nav_state(self) -> np.ndarray:
        """The 11 navigation states of each platform (count, 11), theta continuous."""
        return self._s.copy()

    @property
    def nav_covariance(self) -> np.ndarray:
        """Their error covariances (count, 11, 11)."""
        return self._p.copy()

    @property
    def state(self) -> np.ndarray:
        """``[x, y, theta, xdot, ydot, thetadot, omega_rw]`` (count, 7), thetadot from each
        one's latest gyro sample, (g - b_g) / (1 + s_g)."""
        s = self._s
        state = np.empty((self.count, STATE_DIM))
        state[:, :5] = s[:, :5]
        state[:, 5] = (self._rate - s[:, 5]) / (1.0 + s[:, 6])
        state[:, 6] = self.wheel
        return state

    def reset(
        self, index: np.ndarray, measurement: np.ndarray, rates: np.ndarray | None = None
    ) -> None:
        """Start platforms `index` from their measurements (len(index), 4) ``[x, y, theta,
        omega_rw]``, at rest or moving at `rates` (len(index), 3) ``[xdot, ydot,
        thetadot]``; biases and d at 0 with their priors."""
        index = np.asarray(index, dtype=np.intp)
        rates = np.zeros((len(index), 3)) if rates is None else np.asarray(rates, dtype=float)
        s = np.zeros((len(index), NAV_DIM))
        s[:, :3], s[:, 3:5] = measurement[:, :3], rates[:, :2]
        self._head[index] = 0
        self._kept[index] = 1
        self._latest_step[index] = 0
        self.steps[index] = 0
        self._states[index, 0] = self._s[index] = s
        self._covariances[index, 0] = self._p[index] = np.diag(self.constants.prior_diagonal)
        self._samples[index, 0] = np.column_stack((rates[:, 2], np.zeros((len(index), 2))))
        self._rate[index] = rates[:, 2]
        self.wheel[index] = measurement[:, 3]
        self._pw[index] = self.constants.r_wheel

    def step(
        self,
        measurement: np.ndarray,
        u: np.ndarray,
        imu: np.ndarray,
        fresh: np.ndarray,
        pose_age_s: np.ndarray,
    ) -> None:
        """One physics step of every platform: `u` (count, 1 + n) acted over it; `imu`
        (count, 5) the latest IMU readouts (`ff_gym.vector.imu.BatchedImu.readout`); where
        `fresh`, `measurement` (count, 4) carries a pose captured `pose_age_s` (count,) s
        ago (whole physics steps, within ``buffer_s``)."""
        c = self.constants
        sampled = np.rint(imu[:, 1] / self.dt) == 0
        if np.any(sampled != (np.rint(imu[:, 4] / self.dt) == 0)) or np.any(imu[:, [1, 4]] < 0):
            raise ValueError("imu ages must be >= 0 and both 0 at a sample")
        rows = np.flatnonzero(fresh)
        ages = pose_age_s[rows] / self.dt
        age_steps = np.rint(ages).astype(np.intp)
        capture = self.steps[rows] + 1 - age_steps
        oldest = self._latest_step[rows] - (self._kept[rows] - 1) * c.imu_steps
        if (
            np.any(np.abs(ages - age_steps) >= 1e-6)
            or np.any(age_steps < 0)
            or np.any(age_steps > c.buffer_steps)
            or np.any(capture % c.imu_steps)
            or np.any(capture < oldest)
        ):
            raise ValueError(
                "a pose's age is not whole physics steps >= 0 back to an IMU sample within "
                f"the buffer ({c.buffer_s:g} s)"
            )
        self.steps += 1
        self._step_wheel(measurement[:, 3], u[:, 0], fresh)
        sampling = np.flatnonzero(sampled)
        if len(sampling):
            self._append(sampling, imu[sampling][:, [0, 2, 3]])
        if len(rows):
            self._correct(rows, measurement[rows, :3], capture)

    def _step_wheel(self, speed: np.ndarray, torque: np.ndarray, fresh: np.ndarray) -> None:
        """The wheel filter: predict with the motor's torque, correct with the encoder
        (every step under a pose schedule, else where `fresh`)."""
        c, wheel = self.constants, self._wheel
        torque = motor_torques(
            torque,
            self.wheel,
            self.dt,
            wheel.torque_limit_nm,
            wheel.rated_speed_rad_s,
            wheel.inertia_kg_m2,
        )
        self.wheel = self.wheel + torque * self.dt / wheel.inertia_kg_m2
        self._pw = self._pw + c.q_wheel * self.dt
        gain = self._pw / (self._pw + c.r_wheel)
        if not c.wheel_every_step:
            gain = np.where(fresh, gain, 0.0)
        self.wheel = self.wheel + gain * (speed - self.wheel)
        self._pw = self._pw - gain * self._pw

    def _append(self, rows: np.ndarray, samples: np.ndarray) -> None:
        """Platforms `rows` take their new IMU samples (len(rows), 3): propagate, keep."""
        every = len(rows) == self.count  # the latest entries, without a gather
        s, p = propagated(
            self._s if every else self._s[rows],
            self._p if every else self._p[rows],
            samples,
            self.constants.imu_interval_s,
            self.constants.q_c,
            self.constants.walk_per_speed,
        )
        head = (self._head[rows] + 1) % self._length
        self._head[rows] = head
        self._states[rows, head], self._covariances[rows, head] = s, p
        if every:
            self._s, self._p = s, p
        else:
            self._s[rows], self._p[rows] = s, p
        self._samples[rows, head] = samples
        self._kept[rows] = np.minimum(self._kept[rows] + 1, self._length)
        self._latest_step[rows] = self.steps[rows]
        self._rate[rows] = samples[:, 0]

    def _correct(self, rows: np.ndarray, poses: np.ndarray, capture: np.ndarray) -> None:
        """Platforms `rows` correct the entries of their poses' `capture` steps, then
        propagate again the samples kept after them."""
        c = self.constants
        back = (self._latest_step[rows] - capture) // c.imu_steps  # entries after the capture
        at = (self._head[rows] - back) % self._length
        s, p, _, _ = corrected(self._states[rows, at], self._covariances[rows, at], poses, c.r_pose)
        self._states[rows, at], self._covariances[rows, at] = s, p
        replayed = rows
        for later in range(1, int(back.max(initial=0)) + 1):
            moving = back >= later
            replayed, at, back = replayed[moving], (at[moving] + 1) % self._length, back[moving]
            samples = self._samples[replayed, at]
            s, p = propagated(
                s[moving], p[moving], samples, c.imu_interval_s, c.q_c, c.walk_per_speed
            )
            self._states[replayed, at], self._covariances[replayed, at] = s, p
        heads = self._head[rows]  # their latest entries, corrected
        self._s[rows], self._p[rows] = self._states[rows, heads], self._covariances[rows, heads]
