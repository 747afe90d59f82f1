"""N of the IMU-driven filters run at once (the batched `ff_gym.inertial_estimation`).

`BatchedInertialEstimator` is, per platform, `ff_gym.inertial_estimation.InertialEstimator`:
the same constants (`InertialConstants`), propagation (`propagated`) and correction
(`corrected`) on arrays whose first axis is the platform, and the same scalar filter of
the wheel (the motor's torque as `ff_gym.vector.estimator.motor_torques` limits it). Each
platform keeps its own history of the last ``buffer_s`` (a ring of its IMU samples, states
and covariances): a late pose corrects the state of its capture, and the IMU samples
since then are propagated again, one sample at a time for every platform whose pose is
that late or later. Each platform also keeps its channels' samples summed over the
propagation interval so far and the means of the intervals one channel has covered
before the other (their latencies differ), and a ring of the poses captured after its
frontier (held until the IMU covers their capture); its `state` and `covariance` are its
frontier's propagated over its gap (platforms of one gap at once). Platforms reset,
sample and get poses each on their own schedule.
"""

from __future__ import annotations

import numpy as np

from ff_gym.inertial_estimation import (
    NAV_DIM,
    InertialConstants,
    InertialTuning,
    corrected,
    propagated,
    state_covariance,
)
from ff_gym.model import STATE_DIM
from ff_gym.params import PlatformParams
from ff_gym.vector.estimator import motor_torques

IMU_ENTRIES = 5  # the readout: gyro, its age, accelerometer x, y, its age


class BatchedInertialEstimator:
    """Estimates (count, 7) ``[x, y, theta, xdot, ydot, thetadot, omega_rw]`` of N platforms
    and their `covariance` (count, 7, 7), each at the end of its latest propagation interval
    that has ended, from their measurements (count, 4), commanded inputs (count, 1 + n),
    IMU readouts (count, 5) and pose ages; `nav_state` (count, 11) and `nav_covariance`
    (count, 11, 11) are the navigation states
    (`ff_gym.inertial_estimation.NAV_NAMES`) at each one's frontier. Input that the scalar
    filter refuses (a pose outside the history, IMU ages past their channels' interval and
    latency) raises ValueError in one line before anything changes."""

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
        latency = max(c.channel_latency_steps)
        self._oldest_ages = np.array(c.oldest_age_steps)
        self._per_interval = np.array(c.samples_per_interval)
        self._ends = np.zeros((count, 2), dtype=np.intp)  # each channel's latest interval end
        self._counts = np.zeros((count, 2), dtype=np.intp)  # its samples since the reset
        self._latest = np.zeros((count, 3))  # its latest samples: gyro, accelerometer x, y
        self._sums = np.zeros((count, 3))  # their sums over the interval so far
        self._columns = (np.array([0]), np.array([1, 2]))  # each channel's in those
        self._queue = latency // c.imu_steps + 2  # intervals a channel can be ahead, and 1
        self._means = np.zeros((count, self._queue, 3))  # complete intervals' means
        self._held_length = latency + c.imu_steps + 1  # poses captured after the frontier
        self._held = np.zeros((count, self._held_length, 3))  # a ring per platform
        self._held_capture = np.zeros((count, self._held_length), dtype=np.intp)
        self._held_first = np.zeros(count, dtype=np.intp)
        self._held_count = np.zeros(count, dtype=np.intp)
        self._now_s, self._now_p = self._s, self._p  # propagated to the latest interval's end
        self.wheel = np.zeros(count)
        self._pw = np.zeros(count)
        self._rows = np.arange(count)

    @property
    def nav_state(self) -> np.ndarray:
        """The 11 navigation states of each platform (count, 11) at its frontier, theta
        continuous."""
        return self._s.copy()

    @property
    def nav_covariance(self) -> np.ndarray:
        """Their error covariances (count, 11, 11)."""
        return self._p.copy()

    @property
    def state(self) -> np.ndarray:
        """``[x, y, theta, xdot, ydot, thetadot, omega_rw]`` (count, 7), thetadot from each
        one's latest gyro sample, (g - b_g) / (1 + s_g)."""
        s = self._now_s
        state = np.empty((self.count, STATE_DIM))
        state[:, :5] = s[:, :5]
        state[:, 5] = (self._latest[:, 0] - s[:, 5]) / (1.0 + s[:, 6])
        state[:, 6] = self.wheel
        return state

    @property
    def covariance(self) -> np.ndarray:
        """The covariances (count, 7, 7) of `state` (`state_covariance`)."""
        c = self.constants
        return state_covariance(
            self._now_s, self._now_p, self._latest[:, 0], c.gyro_white_variance, self._pw
        )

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
        self._latest[index] = self._samples[index, 0]
        self._ends[index] = self._counts[index] = self._held_count[index] = 0
        self.wheel[index] = measurement[:, 3]
        self._pw[index] = self.constants.r_wheel
        self._extrapolate()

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
        imu_ages = np.rint(imu[:, [1, 4]] / self.dt).astype(np.intp)
        if np.any(imu_ages < 0) or np.any(imu_ages > self._oldest_ages):
            raise ValueError(
                "imu ages must be >= 0 and at most each channel's interval and latency"
            )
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
        ends, samples = self.steps[:, None] - imu_ages, imu[:, [0, 2, 3]]
        for channel, columns in enumerate(self._columns):
            new = np.flatnonzero(ends[:, channel] > self._ends[:, channel])
            if len(new):
                self._take(new, channel, samples[new[:, None], columns])
                self._ends[new, channel] = ends[new, channel]
        intervals = self._latest_step // c.imu_steps  # propagated since the reset
        complete = np.min(self._counts // self._per_interval, axis=1)
        ready = np.flatnonzero(complete > intervals)
        if len(ready):
            slots = (intervals[ready] + 1) % self._queue
            self._append(ready, self._means[ready, slots])
        if len(rows):
            self._hold(rows, measurement[rows, :3], capture)
        while True:  # each platform's poses captured by now at its frontier, oldest first
            first = self._held_first
            due = np.flatnonzero(
                (self._held_count > 0)
                & (self._held_capture[self._rows, first] <= self._latest_step)
            )
            if not len(due):
                break
            at = first[due]
            self._correct(due, self._held[due, at], self._held_capture[due, at])
            self._held_first[due] = (at + 1) % self._held_length
            self._held_count[due] -= 1
        self._extrapolate()

    def _take(self, rows: np.ndarray, channel: int, values: np.ndarray) -> None:
        """Platforms `rows` take their channel's new samples `values` (len(rows), axes):
        summed over the propagation interval, the interval's mean kept once complete."""
        columns = self._columns[channel]
        per = self._per_interval[channel]
        self._latest[rows[:, None], columns] = values
        first = self._counts[rows, channel] % per == 0
        sums = np.where(first[:, None], values, self._sums[rows[:, None], columns] + values)
        self._sums[rows[:, None], columns] = sums
        self._counts[rows, channel] += 1
        done = self._counts[rows, channel] % per == 0
        slots = self._counts[rows[done], channel] // per % self._queue
        self._means[rows[done][:, None], slots[:, None], columns] = sums[done] / per

    def _hold(self, rows: np.ndarray, poses: np.ndarray, capture: np.ndarray) -> None:
        """Platforms `rows` queue their poses (len(rows), 3) of steps `capture`."""
        at = (self._held_first[rows] + self._held_count[rows]) % self._held_length
        self._held[rows, at], self._held_capture[rows, at] = poses, capture
        self._held_count[rows] += 1

    def _extrapolate(self) -> None:
        """Each platform's frontier propagated with its latest samples to the end of its
        latest interval that has ended (platforms at one gap at once)."""
        c = self.constants
        gap = self.steps // c.imu_steps * c.imu_steps - self._latest_step
        late = np.flatnonzero(gap > 0)
        if not len(late):
            self._now_s, self._now_p = self._s, self._p
            return
        self._now_s, self._now_p = self._s.copy(), self._p.copy()
        for steps in np.unique(gap[late]):
            rows = late[gap[late] == steps]
            self._now_s[rows], self._now_p[rows] = propagated(
                self._s[rows],
                self._p[rows],
                self._latest[rows],
                steps * c.dt,
                c.q_c,
                c.walk_per_speed,
            )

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
        self._latest_step[rows] += self.constants.imu_steps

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
