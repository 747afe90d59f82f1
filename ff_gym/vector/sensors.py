"""The sensors of N platforms sampled at once, as `ff_gym.sensors.Sensors` samples one.

Pose and wheel speed with additive white Gaussian noise of each platform's own standard
deviations, yaw wrapped to [-pi, pi); a latency of whole physics steps; dropouts (a dropped
sample repeats the platform's last delivered one and is flagged stale). Random numbers come
from the generator passed to `measure` and `reset`, drawn in blocks for speed: a seed
reproduces every measurement bit for bit.
"""

from __future__ import annotations

import numpy as np

from ff_gym.geometry import wrap_angle
from ff_gym.params import SensorParams
from ff_gym.sensors import SensorOptions

_BLOCK = 64  # physics steps of noise drawn at once


def sensor_std(params: SensorParams, noise_scale: np.ndarray) -> np.ndarray:
    """Standard deviations (len(noise_scale), 4) of x, y, yaw and wheel speed, each
    platform's variances times its `noise_scale`."""
    variances = np.array(
        [
            params.pose_position_variance_m2,
            params.pose_position_variance_m2,
            params.pose_yaw_variance_rad2,
            params.wheel_speed_variance_rad2_s2,
        ]
    )
    return np.sqrt(variances[None, :] * np.asarray(noise_scale, dtype=float)[:, None])


class BatchedSensors:
    """Turns the true states of N platforms into measurements (count, 4)."""

    def __init__(self, params: SensorParams, options: SensorOptions, count: int, dt_s: float):
        self.options = options
        self.params = params
        self.count = count
        self.std = sensor_std(params, np.ones(count)) * (1.0 if options.noise else 0.0)
        self._latency_steps = round(options.latency_s / dt_s)
        self._line = np.zeros((self._latency_steps, count, 4))
        self._oldest = 0
        self.last = np.zeros((count, 4))
        self.fresh = np.ones(count, dtype=bool)
        self._noise = np.zeros((0, count, 4))
        self._uniform = np.zeros((0, count))

    def reset(
        self,
        rng: np.random.Generator,
        index: np.ndarray,
        true_measurement: np.ndarray,
        noise_scale: np.ndarray,
    ) -> None:
        """Start platforms `index` afresh: fill their latency line with `true_measurement`
        (len(index), 4), scale their noise variances by `noise_scale`, take a first sample."""
        scale = 1.0 if self.options.noise else 0.0
        self.std[index] = sensor_std(self.params, noise_scale) * scale
        self._line[:, index] = true_measurement
        noise = rng.standard_normal((len(index), 4)) * self.std[index]
        self.last[index] = self._noisy(true_measurement, noise)
        self.fresh[index] = True

    def measure(self, rng: np.random.Generator, true_measurement: np.ndarray) -> np.ndarray:
        """Sample every platform's sensors once (count, 4); `fresh` says which were not
        dropped."""
        delayed = true_measurement
        if self._latency_steps:
            delayed = self._line[self._oldest].copy()
            self._line[self._oldest] = true_measurement
            self._oldest = (self._oldest + 1) % self._latency_steps
        if not len(self._noise):
            self._noise = rng.standard_normal((_BLOCK, self.count, 4))
        noise, self._noise = self._noise[-1] * self.std, self._noise[:-1]
        measured = self._noisy(delayed, noise)
        if self.options.dropout_probability:
            if not len(self._uniform):
                self._uniform = rng.random((_BLOCK, self.count))
            draw, self._uniform = self._uniform[-1], self._uniform[:-1]
            self.fresh = draw >= self.options.dropout_probability
            measured = np.where(self.fresh[:, None], measured, self.last)
        self.last = measured
        return measured

    @staticmethod
    def _noisy(true_measurement: np.ndarray, noise: np.ndarray) -> np.ndarray:
        measured = true_measurement + noise
        measured[:, 2] = wrap_angle(measured[:, 2])
        return measured
