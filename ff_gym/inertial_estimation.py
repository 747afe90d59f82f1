"""An extended Kalman filter that dead-reckons on the IMU and corrects with the motion capture.

`InertialEstimator` keeps the navigation state

    s = [x, y, theta, xdot, ydot, b_g, s_g, b_ax, b_ay, d_x, d_y]

(m, m, rad, m/s in the world frame; the gyro's bias b_g, rad/s, and scale-factor error
s_g; the accelerometer's body-frame biases b_a, m/s^2; and the world-frame acceleration d
that the accelerometer does not feel, m/s^2: the floor's slope, see docs/sensors.md)
and, beside it, a scalar filter of the wheel speed omega_rw. It needs the platform
file's ``[sensors.imu]`` table, one channel's sample interval a whole number of the
other's.

Propagation over each interval T of the slower channel (gyro g and accelerometer f, each
the mean over T: the faster channel's samples within T averaged, their intervals aligned
from the reset), once both channels' samples for it have arrived, the gyro read as the
IMU model writes it, g = (1 + s_g) omega + b_g:

    omega = (g - b_g) / (1 + s_g),  theta+ = theta + omega T,  theta_m = theta + omega T / 2
    a = R(theta_m) (f - b_a) + d
    p+ = p + v T + a T^2 / 2,  v+ = v + a T,  b_g, s_g, b_a, d held

The error covariance goes through Phi = exp(A T) of the linearization A (a series that
ends: A is nilpotent, A^4 = 0) and the process noise Q_d = int_0^T exp(A t) Q_c
exp(A t)^T dt by Simpson's rule, with Q_c = diag(0, 0, N_g^2, N_a^2, N_a^2, K_g^2, 0,
K_a^2, K_a^2, q_d, q_d): the white-noise densities N and bias random walks K of the
file's ``[sensors.imu.*]`` tables, and the random walk of d, q_d = q_0 + c |v| at the
sample's start (`InertialTuning`: the slope changes as the platform crosses the floor's
bumps, so its walk grows with the speed |v| = |(xdot, ydot)|). The
prior: the pose's variances, the velocities' `InertialTuning` std, each turn-on bias and
scale factor at `InertialTuning.bound_std_fraction` of its bound, d at its prior std.

Latency: a channel's sample arrives its ``latency_s`` after its interval ends (the
readout's age, `ff_gym.imu`). The navigation state is that of the frontier, the end of
the latest interval both channels have covered; `InertialEstimator.state` and
`covariance` are the frontier's propagated (`propagated`) with the latest sample of each
channel over the gap to the end of the latest interval that has ended (the current step
with the IMU at the physics rate), so the covariance grows with the gap.

Correction with a pose z = [x, y, theta] of covariance diag(r_p, r_p, r_theta) (the
file's variances): the innovation z - H s with its yaw wrapped, the Kalman gain, the
Joseph form. A pose captured ``pose_age_s`` before the current step (its latency) corrects
the state of its capture time: the filter keeps the states, covariances and IMU samples
of the last ``buffer_s`` and, on a late pose, goes back to the capture's sample, corrects
there and propagates again with the stored samples; a pose captured after the frontier
(the IMU later than the pose) is held until the frontier reaches its capture, then
corrects there. The capture must fall on an interval's end (it does whenever the pose's
interval is a whole number of T; the constructor refuses a platform file where it is
not). Without a pose the filter dead-reckons and its covariance grows.

The wheel: predicted with the commanded torque (limited as the motor limits it,
`ff_gym.estimation.motor_torque`) and white torque noise, corrected by the encoder every
step when the file has a ``[sensors.pose]`` table (its wheel speed is new every step), on
fresh steps only without one (there a stale measurement repeats whole).

Not modelled: the misalignments and the accelerometer's scale factors (left to the
noise), a lever arm; the thrust and torque the filter is not told of over the latency's
gap (its extrapolation holds the latest samples). A late pose propagates again once per
interval T of its age.

The propagation (`propagated`: exp(A t) written out, the covariance block by block
since only its first five rows differ from the identity's) and the correction
(`corrected`) are functions of arrays whose leading axes are platforms, with the
constants in `InertialConstants`: this filter runs them on
one platform, `ff_gym.vector.inertial.BatchedInertialEstimator` on N at once.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ff_gym.estimation import _as_numbers, motor_torque
from ff_gym.geometry import body_to_world, wrap_angle
from ff_gym.imu import channel_constants
from ff_gym.model import STATE_DIM, PlatformModel
from ff_gym.params import PlatformParams

NAV_NAMES = ("x", "y", "theta", "xdot", "ydot", "b_g", "s_g", "b_ax", "b_ay", "d_x", "d_y")
NAV_DIM = len(NAV_NAMES)
IMU_NAMES = ("gyro", "gyro age", "accelerometer x", "accelerometer y", "accelerometer age")
POSE_ENTRIES = 2  # the observe_sensors entries of the pose: its freshness and age (ff_gym.env)
SENSOR_ENTRIES = POSE_ENTRIES + len(IMU_NAMES)  # and with an IMU, its samples and ages
_MIN_VARIANCE = 1e-12  # floor on a variance of 0 (noise-free sensors)
_POSE = np.zeros((3, NAV_DIM))
_POSE[0, 0] = _POSE[1, 1] = _POSE[2, 2] = 1.0
_MOVED = 5  # the states exp(A t) moves: x, y, theta, xdot, ydot
_IDENTITY_ROWS = np.eye(_MOVED, NAV_DIM)  # the identity's first 5 rows


@dataclass(frozen=True)
class InertialTuning:
    """What the platform file does not say: the unfelt acceleration's random walk and the
    priors (every field a finite number >= 0).

    - ``unfelt_acceleration_walk_m2_s5``: the constant part q_0 of d's random-walk
      density ((m/s^2)^2/s), and ``unfelt_acceleration_walk_per_speed_m_s4`` its part per
      unit of speed, c (m/s^4): q_d = q_0 + c |v|. The random floor's slope acceleration
      changes over its bumps (correlation length L) as the platform crosses them, which
      suggests c ~ 2 rms^2 / L, rms the slope acceleration's per axis. The defaults were
      chosen on development seeds for the filter's time-averaged NEES and NIS at 1 Hz and
      100 Hz poses and through an outage (`benchmarks/sensor_consistency.py` measures
      them on its reserved seed, docs/sensors.md).
    - ``initial_speed_std_m_s``: prior std of each velocity (the start is at rest or at
      the rates given to `InertialEstimator.reset`). Default 0.01 m/s.
    - ``initial_unfelt_acceleration_std_m_s2``: prior std of d (m/s^2); None: g *
      max_slope / 3 (the random floor reaches max_slope only at its steepest node).
    - ``bound_std_fraction``: each turn-on bias's and gyro scale factor's prior std as a
      fraction of its bound. Default 1/sqrt(3), the std of the uniform draw of
      `ff_gym.imu`; 1.0 (the bound itself) is conservative (docs/sensors.md).
    - ``wheel_torque_noise_density_n2m2_s``: white torque on the wheel (N^2 m^2 s), as in
      `ff_gym.estimation.EstimatorTuning`. Default 1e-7.
    """

    unfelt_acceleration_walk_m2_s5: float = 2e-7
    unfelt_acceleration_walk_per_speed_m_s4: float = 1e-6
    initial_speed_std_m_s: float = 0.01
    initial_unfelt_acceleration_std_m_s2: float | None = None
    bound_std_fraction: float = 1.0 / math.sqrt(3.0)
    wheel_torque_noise_density_n2m2_s: float = 1e-7

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if value is None and name == "initial_unfelt_acceleration_std_m_s2":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(
                    f"InertialTuning.{name} must be a finite number >= 0, got {value!r}"
                )


@dataclass(frozen=True)
class InertialConstants:
    """What the filter of the module docstring fixes from the platform file and its
    `InertialTuning` (`of` checks them): the physics step ``dt`` (s), the input's length,
    the propagation interval (the slower channel's, in steps and s), each channel's
    interval and latency (whole steps: gyro, accelerometer), the oldest age its readout
    may have (its interval - 1 + its latency, steps) and its samples per propagation
    interval, the history kept (s, steps),
    whether the encoder corrects every step, the pose's covariance (3, 3), the encoder's
    variance, the wheel's process noise per second, the gyro's white-noise variance over
    one of its own samples, the continuous process noise Q_c's diagonal (11,) at rest,
    d's walk per unit of speed (m/s^4) and the prior's diagonal (11,)."""

    tuning: InertialTuning
    dt: float
    input_dim: int
    imu_steps: int
    imu_interval_s: float
    channel_steps: tuple[int, int]
    channel_latency_steps: tuple[int, int]
    oldest_age_steps: tuple[int, int]
    samples_per_interval: tuple[int, int]
    buffer_s: float
    buffer_steps: int
    wheel_every_step: bool
    r_pose: np.ndarray
    r_wheel: float
    q_wheel: float
    gyro_white_variance: float
    q_c: np.ndarray
    walk_per_speed: float
    prior_diagonal: np.ndarray

    @classmethod
    def of(
        cls, params: PlatformParams, tuning: InertialTuning | None, buffer_s: float | None
    ) -> InertialConstants:
        """The constants of `params` (a file with a ``[sensors.imu]`` table, one channel's
        interval a whole number of the other's, the pose's interval a whole number of the
        propagation interval); ValueError in one line otherwise, or on a bad `buffer_s`
        (default: the longest of the pose's and the channels' latencies + 0.1 s; it must
        cover the channels' latencies)."""
        imu = params.sensors.imu
        if imu is None:
            raise ValueError("InertialEstimator needs a platform file with a [sensors.imu] table")
        gyro, accelerometer = imu.gyro, imu.accelerometer
        tuning = tuning or InertialTuning()
        dt = params.rates.physics_dt_s
        channels = [channel_constants(channel, dt, noise=True) for channel in (gyro, accelerometer)]
        channel_steps = (channels[0].steps_per_sample, channels[1].steps_per_sample)
        imu_steps = max(channel_steps)
        if imu_steps % min(channel_steps):
            raise ValueError(
                "InertialEstimator needs one IMU channel's interval a whole number of the "
                f"other's, got the gyro at {gyro.rate_hz:g} Hz and the accelerometer at "
                f"{accelerometer.rate_hz:g} Hz"
            )
        imu_interval_s = imu_steps * dt
        latency_steps = (channels[0].latency_steps, channels[1].latency_steps)
        imu_latency_s = max(gyro.latency_s, accelerometer.latency_s)
        pose = params.sensors.pose
        pose_steps = 1 if pose is None else round(1.0 / (pose.rate_hz * dt))
        if pose_steps % imu_steps:
            raise ValueError(
                f"InertialEstimator needs the pose's interval ({pose_steps * dt:g} s) to be a "
                f"whole number of IMU intervals ({imu_interval_s:g} s)"
            )
        if buffer_s is None:
            buffer_s = max(imu_latency_s, 0.0 if pose is None else pose.latency_s) + 0.1
        if not (isinstance(buffer_s, (int, float)) and math.isfinite(buffer_s) and buffer_s >= 0):
            raise ValueError(f"buffer_s must be a finite number of seconds >= 0, got {buffer_s!r}")
        if buffer_s < imu_latency_s:
            raise ValueError(
                f"buffer_s ({buffer_s:g} s) must cover the IMU's latency ({imu_latency_s:g} s)"
            )
        sensors, wheel, floor = params.sensors, params.wheel, params.floor
        r_pose = np.diag(
            [
                max(sensors.pose_position_variance_m2, _MIN_VARIANCE),
                max(sensors.pose_position_variance_m2, _MIN_VARIANCE),
                max(sensors.pose_yaw_variance_rad2, _MIN_VARIANCE),
            ]
        )
        gn, gk, gb, _ = gyro.figures
        an, ak, ab, _ = accelerometer.figures
        walk = tuning.unfelt_acceleration_walk_m2_s5
        unfelt = tuning.initial_unfelt_acceleration_std_m_s2
        if unfelt is None:
            unfelt = floor.gravity_m_s2 * floor.max_slope / 3.0
        fraction = tuning.bound_std_fraction
        prior_diagonal = np.array(
            [
                r_pose[0, 0],
                r_pose[1, 1],
                r_pose[2, 2],
                tuning.initial_speed_std_m_s**2,
                tuning.initial_speed_std_m_s**2,
                (fraction * gb) ** 2,
                (fraction * gyro.scale_factor_bound) ** 2,
                (fraction * ab) ** 2,
                (fraction * ab) ** 2,
                unfelt * unfelt,
                unfelt * unfelt,
            ]
        )
        return cls(
            tuning=tuning,
            dt=dt,
            input_dim=PlatformModel(params).input_dim,
            imu_steps=imu_steps,
            imu_interval_s=imu_interval_s,
            channel_steps=channel_steps,
            channel_latency_steps=latency_steps,
            oldest_age_steps=tuple(s - 1 + lag for s, lag in zip(channel_steps, latency_steps)),
            samples_per_interval=tuple(imu_steps // steps for steps in channel_steps),
            buffer_s=float(buffer_s),
            buffer_steps=round(buffer_s / dt),
            wheel_every_step=pose is not None,
            r_pose=r_pose,
            r_wheel=max(sensors.wheel_speed_variance_rad2_s2, _MIN_VARIANCE),
            q_wheel=tuning.wheel_torque_noise_density_n2m2_s / wheel.inertia_kg_m2**2,
            gyro_white_variance=gn * gn / (channel_steps[0] * dt),
            q_c=np.array(
                [0.0, 0.0, gn * gn, an * an, an * an, gk * gk, 0.0, ak * ak, ak * ak, walk, walk]
            ),
            walk_per_speed=tuning.unfelt_acceleration_walk_per_speed_m_s4,
            prior_diagonal=prior_diagonal,
        )


class InertialEstimator:
    """The IMU-driven filter of the module docstring, in `ff_gym.estimation.StateEstimator`'s
    shape: `reset`, then one `step` per physics step; `state` and `covariance` in the
    7-state order ``[x, y, theta, xdot, ydot, thetadot, omega_rw]``, at the end of the
    latest propagation interval that has ended (the current step with the IMU at the
    physics rate); `nav_state` and `nav_covariance` the 11 navigation states (`NAV_NAMES`)
    at the frontier, the end of the latest interval propagated (behind by the IMU's
    latency); after a pose, `last_innovation` (3: m, m, rad) and
    `last_innovation_covariance` (3, 3), for NIS. Every method checks its arguments
    before it changes anything: a bad one raises ValueError in one line."""

    def __init__(
        self,
        params: PlatformParams,
        tuning: InertialTuning | None = None,
        buffer_s: float | None = None,
    ):
        self.params = params
        self.constants = constants = InertialConstants.of(params, tuning, buffer_s)
        self.tuning, self.dt = constants.tuning, constants.dt
        self.imu_interval_s, self.buffer_s = constants.imu_interval_s, constants.buffer_s
        self._input_dim = constants.input_dim
        self._imu_steps, self._buffer_steps = constants.imu_steps, constants.buffer_steps
        self._oldest_ages = constants.oldest_age_steps
        self._per_interval = constants.samples_per_interval
        self._wheel_every_step = constants.wheel_every_step
        self._r_pose, self._r_wheel = constants.r_pose, constants.r_wheel
        self._q_wheel, self._wheel = constants.q_wheel, params.wheel
        self._gyro_white_variance = constants.gyro_white_variance
        self._prior_diagonal = constants.prior_diagonal
        self._ready = False

    # --------------------------------------------------------------------------- public

    def reset(
        self,
        measurement: Sequence[float] | np.ndarray,
        rates: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    ) -> None:
        """Start from one measurement ``[x, y, theta, omega_rw]`` (m, m, rad, rad/s), at rest
        or moving at `rates` ``[xdot, ydot, thetadot]`` (m/s, rad/s); biases and d start
        at 0 with their priors (`InertialTuning`, the turn-on bias bounds)."""
        x, y, theta, wheel = _finite(measurement, 4, "measurement")
        vx, vy, om = _finite(rates, 3, "rates")
        s = np.zeros(NAV_DIM)
        s[:5] = x, y, theta, vx, vy
        self._step = 0
        self._history: deque[tuple[int, np.ndarray, np.ndarray, tuple[float, float, float]]]
        self._history = deque([(0, s, np.diag(self._prior_diagonal), (om, 0.0, 0.0))])
        self._held: deque[tuple[int, tuple[float, float, float]]] = deque()  # poses ahead
        self._latest = [(om,), (0.0, 0.0)]  # each channel's latest sample: the reset's
        self._ends = [0, 0]  # the step its interval ended
        self._counts = [0, 0]  # each channel's samples since the reset
        self._sums: list[list[float]] = [[], []]  # over the propagation interval so far
        self._means: list[deque[list[float]]] = [deque(), deque()]  # intervals complete
        self._current = self._history[-1][1:3]
        self._w, self._pw = wheel, self._r_wheel
        self.last_innovation: np.ndarray | None = None
        self.last_innovation_covariance: np.ndarray | None = None
        self._ready = True

    def step(
        self,
        measurement: Sequence[float] | np.ndarray,
        u: Sequence[float] | np.ndarray,
        imu: Sequence[float] | np.ndarray,
        fresh: bool = True,
        pose_age_s: float = 0.0,
    ) -> None:
        """One physics step: `u` ``[tau, f0 .. f(n-1)]`` (N m, N) acted over it; `imu` the
        latest samples ``(gyro rad/s, its age s, accelerometer x, y m/s^2, its age s)``
        (`ff_gym.plant.SensorReadout.imu`, the ``observe_sensors`` entries: a channel's
        sample is new when its interval ended after the previous one's); a fresh
        `measurement` ``[x, y, theta, omega_rw]`` carries a pose captured `pose_age_s` s ago
        (whole physics steps, within ``buffer_s``)."""
        self._check_ready()
        mx, my, mtheta, mwheel = _finite(measurement, 4, "measurement")
        torque = _finite(u, self._input_dim, "input u")[0]
        gyro, gyro_age, fx, fy, accel_age = _finite(imu, 5, "imu")
        ages = [round(gyro_age / self.dt), round(accel_age / self.dt)]
        if not all(0 <= age <= oldest for age, oldest in zip(ages, self._oldest_ages)):
            raise ValueError(
                f"imu ages must be >= 0 and at most each channel's interval and latency, got "
                f"{gyro_age!r}, {accel_age!r}"
            )
        capture = None
        if fresh:
            age_steps = pose_age_s / self.dt
            if not (age_steps >= 0 and abs(age_steps - round(age_steps)) < 1e-6):
                raise ValueError(f"pose_age_s must be whole physics steps >= 0, got {pose_age_s!r}")
            capture = self._step + 1 - round(age_steps)
            oldest = self._history[0][0]
            if capture % self._imu_steps or not oldest <= capture:
                raise ValueError(
                    f"the pose captured {pose_age_s:g} s ago is not at an IMU sample within the "
                    f"buffer ({self.buffer_s:g} s)"
                )
        self._step += 1
        self._predict_wheel(torque)
        if fresh or self._wheel_every_step:
            gain = self._pw / (self._pw + self._r_wheel)
            self._w += gain * (mwheel - self._w)
            self._pw -= gain * self._pw
        for channel, sample in enumerate(((gyro,), (fx, fy))):
            if self._step - ages[channel] > self._ends[channel]:
                self._take(channel, sample, self._step - ages[channel])
        if self._means[0] and self._means[1]:  # an interval both channels have covered
            _, s, p, _ = self._history[-1]
            sample = (*self._means[0].popleft(), *self._means[1].popleft())
            s, p = self._propagate(s, p, sample)
            self._history.append((self._history[-1][0] + self._imu_steps, s, p, sample))
            while len(self._history) > 1 and self._history[0][0] < self._step - self._buffer_steps:
                self._history.popleft()
        if capture is not None:
            self._held.append((capture, (mx, my, mtheta)))
        while self._held and self._held[0][0] <= self._history[-1][0]:
            self._correct_at(*self._held.popleft())
        self._current = self._extrapolated()

    @property
    def nav_state(self) -> np.ndarray:
        """The 11 navigation states (`NAV_NAMES`) at the frontier, theta continuous
        (unwrapped)."""
        self._check_ready()
        return self._history[-1][1].copy()

    @property
    def nav_covariance(self) -> np.ndarray:
        """Their error covariance (11, 11)."""
        self._check_ready()
        return self._history[-1][2].copy()

    @property
    def state(self) -> np.ndarray:
        """``[x, y, theta, xdot, ydot, thetadot, omega_rw]`` (see the class docstring):
        thetadot from the latest gyro sample, (g - b_g) / (1 + s_g) (the mean yaw rate over
        that sample)."""
        self._check_ready()
        s = self._current[0]
        return np.array([*s[:5], (self._latest[0][0] - s[5]) / (1.0 + s[6]), self._w])

    @property
    def disturbance_wrench(self) -> tuple[float, float, float]:
        """The disturbance as `ff_gym.disturbance_estimation.DisturbanceEstimator` gives it,
        for a follower's feed-forward: the unfelt acceleration d times the platform's mass
        (N, world x and y: the floor's slope force), and no yaw torque (N m; the yaw is
        the gyro's, so the filter estimates none)."""
        d = self.nav_state[9:11] * self.params.body.mass_kg
        return float(d[0]), float(d[1]), 0.0

    @property
    def covariance(self) -> np.ndarray:
        """The covariance (7, 7) of `state` (thetadot's from the bias's, the scale factor's
        and the gyro's white noise over one of its samples, to first order)."""
        self._check_ready()
        s, p = self._current
        return state_covariance(s, p, self._latest[0][0], self._gyro_white_variance, self._pw)

    # -------------------------------------------------------------------------- internal

    def _take(self, channel: int, sample: tuple[float, ...], end: int) -> None:
        """A channel's new sample, its interval ending at step `end`: summed over the
        propagation interval, whose mean is kept once the interval is complete."""
        self._latest[channel], self._ends[channel] = sample, end
        first = self._counts[channel] % self._per_interval[channel] == 0
        self._counts[channel] += 1
        sums = list(sample) if first else [a + b for a, b in zip(self._sums[channel], sample)]
        self._sums[channel] = sums
        if self._counts[channel] % self._per_interval[channel] == 0:
            self._means[channel].append([total / self._per_interval[channel] for total in sums])

    def _extrapolated(self) -> tuple[np.ndarray, np.ndarray]:
        """The frontier's state and covariance propagated with the latest samples to the end
        of the latest propagation interval that has ended."""
        step, s, p, _ = self._history[-1]
        gap = self._step // self._imu_steps * self._imu_steps - step
        if gap == 0:
            return s, p
        sample = np.array([*self._latest[0], *self._latest[1]])
        c = self.constants
        return propagated(s, p, sample, gap * self.dt, c.q_c, c.walk_per_speed)

    def _predict_wheel(self, torque: float) -> None:
        wheel = self._wheel
        torque = motor_torque(
            torque,
            self._w,
            self.dt,
            wheel.torque_limit_nm,
            wheel.rated_speed_rad_s,
            wheel.inertia_kg_m2,
        )
        self._w += torque * self.dt / wheel.inertia_kg_m2
        self._pw += self._q_wheel * self.dt

    def _propagate(
        self, s: np.ndarray, p: np.ndarray, sample: tuple[float, float, float]
    ) -> tuple[np.ndarray, np.ndarray]:
        """The state and covariance after one IMU sample (`propagated`)."""
        c = self.constants
        return propagated(s, p, np.array(sample), c.imu_interval_s, c.q_c, c.walk_per_speed)

    def _correct_at(self, capture: int, pose: tuple[float, float, float]) -> None:
        """Correct the state of step `capture` with the pose, then propagate again to now."""
        history = self._history
        index = next(i for i, entry in enumerate(history) if entry[0] == capture)
        _, s, p, sample = history[index]
        s, p = self._correct(s, p, pose)
        history[index] = (capture, s, p, sample)
        for later in range(index + 1, len(history)):
            step, _, _, sample = history[later]
            s, p = self._propagate(s, p, sample)
            history[later] = (step, s, p, sample)

    def _correct(
        self, s: np.ndarray, p: np.ndarray, pose: tuple[float, float, float]
    ) -> tuple[np.ndarray, np.ndarray]:
        s, p, self.last_innovation, self.last_innovation_covariance = corrected(
            s, p, np.array(pose), self._r_pose
        )
        return s, p

    def _check_ready(self) -> None:
        if not self._ready:
            raise RuntimeError("call reset(measurement) before using the estimator")


def propagated(
    s: np.ndarray,
    p: np.ndarray,
    sample: np.ndarray,
    t: float,
    q_c: np.ndarray,
    walk_per_speed: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The states (..., 11) and covariances (..., 11, 11, each symmetric) after one IMU
    sample `sample` (..., 3: gyro rad/s, accelerometer x, y m/s^2) of `t` s, with the
    continuous process noise of diagonal `q_c` (11,) plus `walk_per_speed` (m/s^4) times
    each one's speed on d's walk (the module docstring's equations); leading axes are
    platforms filtered at once."""
    theta = s[..., 2]
    scale = 1.0 + s[..., 6]
    omega = (sample[..., 0] - s[..., 5]) / scale
    mid = theta + 0.5 * omega * t
    bx, by = sample[..., 1] - s[..., 7], sample[..., 2] - s[..., 8]
    fwx, fwy = body_to_world(bx, by, mid, np)
    ax, ay = fwx + s[..., 9], fwy + s[..., 10]
    new = s.copy()
    new[..., 0] += s[..., 3] * t + 0.5 * ax * t * t
    new[..., 1] += s[..., 4] * t + 0.5 * ay * t * t
    new[..., 2] = theta + omega * t
    new[..., 3] += ax * t
    new[..., 4] += ay * t
    # The linearization A: d omega / d b_g, d s_g; d/dtheta of R(theta) f; -R(theta).
    c, sn = np.cos(mid), np.sin(mid)
    powers = _powers((-1.0 / scale, -omega / scale, -fwy, fwx, -c, sn, -sn, -c))
    phi, half = _transition(powers, t), _transition(powers, 0.5 * t)
    q = q_c
    if walk_per_speed:
        q = np.broadcast_to(q_c, s.shape).copy()
        q[..., 9:11] += (walk_per_speed * np.hypot(s[..., 3], s[..., 4]))[..., None]
    return new, _propagated_covariance(p, phi, half, q, t)


def corrected(
    s: np.ndarray, p: np.ndarray, pose: np.ndarray, r_pose: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The states (..., 11) and covariances (..., 11, 11) corrected with poses (..., 3:
    m, m, rad) of covariance `r_pose` (3, 3) (Joseph form), with the innovations (..., 3,
    yaw wrapped) and their covariances (..., 3, 3); leading axes are platforms."""
    innovation = pose - s[..., :3]
    innovation[..., 2] = wrap_angle(innovation[..., 2])
    innovation_covariance = p[..., :3, :3] + r_pose
    gain = _transposed(np.linalg.solve(innovation_covariance, _transposed(p[..., :, :3])))
    keep = np.eye(NAV_DIM) - gain @ _POSE
    p_new = keep @ p @ _transposed(keep) + gain @ r_pose @ _transposed(gain)
    new = s + (gain @ innovation[..., None])[..., 0]
    return new, 0.5 * (p_new + _transposed(p_new)), innovation, innovation_covariance


def state_covariance(
    s: np.ndarray, p: np.ndarray, rate: Any, gyro_white_variance: float, wheel_variance: Any
) -> np.ndarray:
    """The covariances (..., 7, 7) of ``[x, y, theta, xdot, ydot, thetadot, omega_rw]`` from
    navigation states (..., 11) and their covariances (..., 11, 11), the gyro samples
    `rate` (...) thetadot comes from, their white-noise variance and the wheel filter's
    variances (...): thetadot = (g - b_g) / (1 + s_g) to first order; leading axes are
    platforms."""
    m = np.zeros((*np.shape(s)[:-1], STATE_DIM - 1, NAV_DIM))
    m[..., :5, :5] = np.eye(5)
    scale = 1.0 + s[..., 6]
    m[..., 5, 5], m[..., 5, 6] = -1.0 / scale, -(rate - s[..., 5]) / scale**2
    cov = np.zeros((*np.shape(s)[:-1], STATE_DIM, STATE_DIM))
    cov[..., :6, :6] = m @ p @ _transposed(m)
    cov[..., 5, 5] += gyro_white_variance / (1.0 + s[..., 6]) ** 2
    cov[..., 6, 6] = wheel_variance
    return cov


def observed_sensors(observation: np.ndarray) -> tuple[Any, Any, np.ndarray]:
    """What the filter takes from observations (..., 11 + k + 7) that end with the
    ``observe_sensors`` entries of a platform file with an IMU (`ff_gym.env`): whether a
    new pose arrived (bool), its age (s) and the IMU readout (..., 5) (`IMU_NAMES`)."""
    entries = observation[..., -SENSOR_ENTRIES:]
    return entries[..., 0] == 1.0, entries[..., 1], entries[..., POSE_ENTRIES:]


def _transposed(m: np.ndarray) -> np.ndarray:
    """The matrices (..., i, j) transposed (..., j, i)."""
    return np.swapaxes(m, -1, -2)


def _powers(a: tuple[Any, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first 5 rows (..., 5, 11) of A, A^2 and A^3 (the others are 0), A the
    linearization of `propagated` given by its entries that change (`a`: A[2, 5],
    A[2, 6], A[3, 2], A[4, 2], A[3, 7], A[3, 8], A[4, 7], A[4, 8], each (...));
    A[0, 3] = A[1, 4] = A[3, 9] = A[4, 10] = 1 and every other entry is 0, so rows 0, 1
    of A^(k+1) are rows 3, 4 of A^k, rows 3, 4 are A[3, 2] and A[4, 2] times its row 2,
    and A^4 = 0."""
    a25, a26, a32, a42, a37, a38, a47, a48 = a
    first = np.zeros((*np.shape(a25), _MOVED, NAV_DIM))
    first[..., 0, 3] = first[..., 1, 4] = first[..., 3, 9] = first[..., 4, 10] = 1.0
    first[..., 2, 5], first[..., 2, 6] = a25, a26
    first[..., 3, 2], first[..., 3, 7], first[..., 3, 8] = a32, a37, a38
    first[..., 4, 2], first[..., 4, 7], first[..., 4, 8] = a42, a47, a48
    powers = [first]
    for _ in range(2):
        last, following = powers[-1], np.zeros_like(first)
        following[..., 0:2, :] = last[..., 3:5, :]
        following[..., 3:5, :] = first[..., 3:5, 2, None] * last[..., 2:3, :]
        powers.append(following)
    return powers[0], powers[1], powers[2]


def _transition(powers: tuple[np.ndarray, np.ndarray, np.ndarray], t: float) -> np.ndarray:
    """exp(A t), its first 5 rows (..., 5, 11) (the others are the identity's), of A's
    `_powers`: the series I + A t + (A t)^2 / 2 + (A t)^3 / 6, which ends there."""
    first, second, third = powers
    return first * t + second * (0.5 * t * t) + third * (t * t * t / 6.0) + _IDENTITY_ROWS


def _propagated_covariance(
    p: np.ndarray, phi: np.ndarray, half: np.ndarray, q: np.ndarray, t: float
) -> np.ndarray:
    """Phi P Phi^T + Q_d of covariances `p` (..., 11, 11, each symmetric), Phi = exp(A t)
    given by its first 5 rows `phi` (..., 5, 11; `_transition`: the other rows are the
    identity's), Q_d = (t / 6) (Q + 4 H Q H^T + Phi Q Phi^T) Simpson's rule of the diagonal
    Q of `q` (11,) or (..., 11), H = exp(A t / 2) by its first rows `half`. Block by block:
    the moved rows M (0 .. 4) and the others U, where Phi is the identity."""
    m = _MOVED
    out = p.copy()  # U, U: P's, and Q_d's diagonal there, t q
    moved = phi @ p  # rows M of Phi P: M, U of Phi P Phi^T
    out[..., :m, :] = moved
    row = q[..., None, :]
    noise = (half * row) @ _transposed(half)
    noise *= 4.0
    noise += (phi * row) @ _transposed(phi)
    np.einsum("...ii->...i", noise)[...] += q[..., :m]
    noise *= t / 6.0  # Q_d's M, M
    block = moved @ _transposed(phi)  # M, M of Phi P Phi^T
    block += noise
    out[..., :m, :m] = block
    out[..., :m, :m] += _transposed(block)
    out[..., :m, :m] *= 0.5  # symmetric where the products left it not quite
    cross = 4.0 * half[..., m:] + phi[..., m:]
    cross *= row[..., m:] * (t / 6.0)  # Q_d's M, U
    out[..., :m, m:] += cross
    out[..., m:, :m] = _transposed(out[..., :m, m:])
    np.einsum("...ii->...i", out[..., m:, m:])[...] += t * q[..., m:]
    return out


def _finite(value: object, length: int, name: str) -> list[float]:
    """`value` as `length` finite numbers, or ValueError naming it."""
    numbers = _as_numbers(value, length, name)
    if not all(map(math.isfinite, numbers)):
        raise ValueError(f"{name} must be {length} finite numbers, got {numbers}")
    return numbers
