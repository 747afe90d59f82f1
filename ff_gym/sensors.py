"""Motion-capture pose and wheel encoder, sampled every physics step (100 Hz).

Additive white Gaussian noise with the platform's variances (paper, sec. IV-A); yaw is
wrapped to [-pi, pi). Options: noise off, a latency (whole physics steps), and dropouts
(a dropped sample repeats the last delivered one and is flagged stale).

All random numbers come from the generator passed to `reset` (the env's ``np_random``),
drawn in blocks for speed; a seed reproduces every measurement bit for bit.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ff_gym.geometry import wrap_angle
from ff_gym.params import SensorParams

_BLOCK = 2048


@dataclass(frozen=True)
class SensorOptions:
    """Noise on/off, latency (s) and dropout probability per sample."""

    noise: bool = True
    latency_s: float = 0.0
    dropout_probability: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.latency_s) and self.latency_s >= 0):
            raise ValueError(f"latency_s must be finite and >= 0, got {self.latency_s}")
        if not 0.0 <= self.dropout_probability < 1.0:
            raise ValueError(
                f"dropout_probability must lie in [0, 1), got {self.dropout_probability}"
            )


class Sensors:
    """Turns the true state into the measurement [x, y, theta, omega_rw]."""

    def __init__(self, params: SensorParams, options: SensorOptions, physics_dt_s: float):
        self.options = options
        scale = 1.0 if options.noise else 0.0
        position_std = math.sqrt(params.pose_position_variance_m2) * scale
        yaw_std = math.sqrt(params.pose_yaw_variance_rad2) * scale
        wheel_std = math.sqrt(params.wheel_speed_variance_rad2_s2) * scale
        self._std = np.array([position_std, position_std, yaw_std, wheel_std])
        self._latency_steps = round(options.latency_s / physics_dt_s)
        self._rng: np.random.Generator | None = None
        self.last: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.fresh = True

    def reset(self, rng: np.random.Generator, true_measurement: tuple[float, ...]) -> None:
        """Start a new episode: empty the latency line, take the first sample."""
        self._rng = rng
        self._noise: list[list[float]] = []
        self._uniform: list[float] = []
        self._line = deque([tuple(true_measurement)] * self._latency_steps)
        self.last = self._noisy(tuple(true_measurement))
        self.fresh = True

    def measure(self, true_measurement: tuple[float, ...]) -> tuple[float, float, float, float]:
        """Sample the sensors once; sets `fresh` False when the sample was dropped."""
        line = self._line
        line.append(true_measurement)
        delayed = line.popleft()
        if self.options.dropout_probability:
            if not self._uniform:
                self._uniform = self._rng.random(_BLOCK).tolist()
            if self._uniform.pop() < self.options.dropout_probability:
                self.fresh = False
                return self.last
        self.fresh = True
        self.last = self._noisy(delayed)
        return self.last

    def _noisy(self, true_measurement: tuple[float, ...]) -> tuple[float, float, float, float]:
        x, y, theta, wheel = true_measurement
        if not self.options.noise:
            return x, y, wrap_angle(theta), wheel
        if not self._noise:
            self._noise = (self._rng.standard_normal((_BLOCK, 4)) * self._std).tolist()
        nx, ny, ntheta, nwheel = self._noise.pop()
        return x + nx, y + ny, wrap_angle(theta + ntheta), wheel + nwheel
