"""Tracking tasks: follow a reference in time (the paper's line), or a commanded velocity.

- `TrackingTask` (``tracking``): follow a given trajectory (times, states), cubic between
  samples, the last state held after the end; truncated `settle_s` after it ends.
- `VelocityTask` (``velocity``): from rest at the floor's centre, any heading, follow a
  commanded body-frame forward speed and yaw rate, piecewise constant with smooth
  (minimum-jerk) changes between pieces, drawn per episode so that the path it commands
  stays on the floor; the reference's pose is that path. Success is judged on the
  velocity errors alone (position and heading free), on the fraction of steps within
  them; truncated at the profile's end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ff_gym.disturbances import Disturbance
from ff_gym.geometry import CubicHermite
from ff_gym.model import STATE_DIM
from ff_gym.tasks.base import TaskError, as_state
from ff_gym.tasks.course import PLACEMENT_TRIES, Course, CourseError
from ff_gym.tasks.success import (
    PAPER,
    ROBORAN_TASKS,
    SuccessSet,
    SuccessThresholds,
)


class ReferenceTrajectory:
    """A state trajectory: times (n,) strictly increasing from 0, states (n, 7).

    Positions and yaw are the cubic Hermite spline (`ff_gym.geometry.CubicHermite`) through
    the samples with their velocities as slopes, the velocities its derivative; the wheel
    speed is linear. The last pose holds, at rest, after the end.
    """

    def __init__(self, times_s: np.ndarray, states: np.ndarray):
        times = np.asarray(times_s, dtype=float)
        states = np.asarray(states, dtype=float)
        if times.ndim != 1 or len(times) < 2:
            raise TaskError(
                f"reference times must be 1-D with 2 or more samples, got {times.shape}"
            )
        if states.shape != (len(times), STATE_DIM):
            raise TaskError(
                f"reference states must have shape ({len(times)}, {STATE_DIM}), got {states.shape}"
            )
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(states))):
            raise TaskError("reference times and states must be finite")
        if np.any(np.diff(times) <= 0):
            raise TaskError("reference times must be strictly increasing")
        self.times_s = times - times[0]
        self.states = states
        self._times = self.times_s.tolist()
        self._rows = states.tolist()
        self._pose = CubicHermite(self.times_s, states[:, :3], states[:, 3:6])

    @property
    def duration_s(self) -> float:
        return self._times[-1]

    def acceleration(self, t: float) -> np.ndarray:
        """The pose's second derivative (3,) at t (world x, y accelerations, m/s^2, and yaw
        acceleration, rad/s^2) within the samples."""
        return self._pose.second_derivative(t)

    def __call__(self, t: float) -> tuple[float, ...]:
        times = self._times
        if t >= times[-1]:
            last = self._rows[-1]
            return (*last[:3], 0.0, 0.0, 0.0, last[6])
        if t <= 0.0:
            return tuple(self._rows[0])
        pose = self._pose(t).tolist()
        velocity = self._pose.derivative(t).tolist()
        k, _, s = self._pose.segment(t)
        a, b = self._rows[k], self._rows[k + 1]
        return (*pose, *velocity, a[6] + s * (b[6] - a[6]))


def straight_line_reference(
    wheel_speed_rad_s: float,
    length_m: float = 2.2,
    turn_rad: float = math.pi,
    duration_s: float = 60.0,
    samples: int = 121,
) -> ReferenceTrajectory:
    """The paper's straight line (sec. IV-B) along +x, centred on the origin, with a turn.

    Minimum-jerk time law from rest to rest; the wheel holds `wheel_speed_rad_s`.
    """
    times = np.linspace(0.0, duration_s, samples)
    s = times / duration_s
    progress = 10 * s**3 - 15 * s**4 + 6 * s**5
    rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration_s
    states = np.zeros((samples, STATE_DIM))
    states[:, 0] = -length_m / 2 + length_m * progress
    states[:, 2] = turn_rad * progress
    states[:, 3] = length_m * rate
    states[:, 5] = turn_rad * rate
    states[:, 6] = wheel_speed_rad_s
    return ReferenceTrajectory(times, states)


def as_reference(reference: Any, wheel_speed_rad_s: float) -> ReferenceTrajectory:
    """A tracking reference: a `ReferenceTrajectory`, ``{"times_s": ..., "states": ...}``,
    or None for `straight_line_reference` at the platform's wheel speed."""
    if reference is None:
        return straight_line_reference(wheel_speed_rad_s)
    if isinstance(reference, ReferenceTrajectory):
        return reference
    if isinstance(reference, dict) and set(reference) == {"times_s", "states"}:
        return ReferenceTrajectory(reference["times_s"], reference["states"])
    raise TaskError("reference must be a ReferenceTrajectory or {'times_s': ..., 'states': ...}")


class _ReferenceTask:
    """What a task that follows a reference in time shares."""

    name: str
    terminate_on_success: bool = False
    extra_observation_size: int = 0
    follows_reference: bool = True

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]:
        return as_state((0.0, 0.0, 0.0), "goal", wheel_speed)

    def extra_observation(self, course: Course, target: int) -> tuple[float, ...]:
        return ()

    def body_frame_extra(self, extra: np.ndarray, pose: np.ndarray) -> np.ndarray:
        return extra

    def disturbances(self) -> list[Disturbance]:
        return []


@dataclass(frozen=True)
class TrackingTask(_ReferenceTask):
    """Follow a reference trajectory; truncated `settle_s` after it ends.

    Without a reference the env uses `straight_line_reference` at the platform's wheel speed.
    """

    reference: ReferenceTrajectory
    settle_s: float = 15.0
    name: str = "tracking"
    random_start: bool = False
    episode_s: float = math.inf  # the reference's end plus settle_s ends it
    success_sets: dict[str, SuccessSet] = field(
        default_factory=lambda: {"paper": PAPER}, hash=False
    )

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]:
        return self.reference(0.0)

    def course(
        self,
        rng: np.random.Generator,
        start: tuple[float, ...],
        goal: tuple[float, ...] | None,
        wheel_speed: float,
    ) -> Course:
        end = self.reference(self.reference.duration_s)
        return Course(np.array([end if goal is None else goal]), reference=self.reference)

    def reference_states(self) -> np.ndarray:
        return self.reference.states

    def with_reference(self, reference: Any, wheel_speed: float) -> TrackingTask:
        return TrackingTask(as_reference(reference, wheel_speed), self.settle_s)

    def end_time_s(self) -> float:
        return self.reference.duration_s + self.settle_s


# Velocity tracking: the velocity errors alone, on at least 70% of the steps
# (`rans/utils/perf_metrics.py`'s track-velocities success, `mean_t(in tolerance) > 0.7`).
VELOCITY_FRACTION = 0.7
VELOCITY_SETS = {
    "paper": SuccessSet(
        "paper",
        SuccessThresholds(math.inf, 0.05, math.inf, 0.05),
        fraction=VELOCITY_FRACTION,
        source="eq. 6's speed and yaw-rate bounds, on 70% of the steps as RoboRAN's metric",
    ),
    "roboran": SuccessSet(
        "roboran",
        SuccessThresholds(math.inf, 0.01, math.inf, 0.05),
        fraction=VELOCITY_FRACTION,
        source=f"{ROBORAN_TASKS}/track_velocities_cfg.py: linear 0.01 m/s, angular 0.05 "
        "rad/s; rans/utils/perf_metrics.py: in tolerance on more than 70% of the steps",
    ),
}


@dataclass(frozen=True)
class VelocityProfile:
    """How `VelocityTask` draws its commands: ``pieces`` pieces of ``piece_s`` s, each a
    forward speed ~ U[-max_speed, max_speed] (m/s, body frame) and a yaw rate ~
    U[-max_yaw_rate, max_yaw_rate] (rad/s), changed from the previous piece's (rest, for
    the first) along a minimum-jerk blend of ``blend_s`` s; the path they command, from the
    start, must stay within ``region`` (|x|, |y|, m), else the pieces are drawn again.
    Sampled every ``sample_s`` s."""

    pieces: int = 3
    piece_s: float = 20.0
    blend_s: float = 5.0
    max_speed_m_s: float = 0.08
    max_yaw_rate_rad_s: float = 0.08
    region: tuple[float, float] = (1.8, 3.9)
    sample_s: float = 0.1

    def draw(self, rng: np.random.Generator, start: tuple[float, ...]) -> ReferenceTrajectory:
        """The reference from `start` (7 numbers; its pose and wheel speed); CourseError
        when no draw stays in the region in `PLACEMENT_TRIES` draws."""
        for _ in range(PLACEMENT_TRIES):
            speeds = rng.uniform(-self.max_speed_m_s, self.max_speed_m_s, self.pieces)
            rates = rng.uniform(-self.max_yaw_rate_rad_s, self.max_yaw_rate_rad_s, self.pieces)
            states = self.states(start, speeds, rates)
            half_x, half_y = self.region
            if np.all(np.abs(states[:, 0]) <= half_x) and np.all(np.abs(states[:, 1]) <= half_y):
                times = np.arange(len(states)) * self.sample_s
                return ReferenceTrajectory(times, states)
        raise CourseError(f"no velocity profile stayed within {self.region} m")

    def commands(self, times_s: np.ndarray, speeds: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """Forward speed and yaw rate (len(times), 2) commanded at `times_s`."""
        values = np.stack([speeds, rates], axis=1)
        previous = np.vstack([np.zeros(2), values[:-1]])
        piece = np.minimum((times_s // self.piece_s).astype(int), self.pieces - 1)
        s = np.clip((times_s - piece * self.piece_s) / self.blend_s, 0.0, 1.0)[:, None]
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        return previous[piece] + blend * (values[piece] - previous[piece])

    def states(self, start: tuple[float, ...], speeds: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """Reference states at every sample: the commands integrated from `start` (yaw by
        the trapezoid rule, positions by the midpoint rule on 10 substeps a sample)."""
        substeps = 10
        dt = self.sample_s / substeps
        count = round(self.pieces * self.piece_s / self.sample_s) + 1
        fine = np.arange((count - 1) * substeps + 1) * dt
        command = self.commands(fine, speeds, rates)
        yaw = start[2] + np.concatenate(
            [[0.0], np.cumsum((command[1:, 1] + command[:-1, 1]) / 2 * dt)]
        )
        mid_yaw = (yaw[1:] + yaw[:-1]) / 2
        mid_speed = (command[1:, 0] + command[:-1, 0]) / 2
        x = start[0] + np.concatenate([[0.0], np.cumsum(mid_speed * np.cos(mid_yaw) * dt)])
        y = start[1] + np.concatenate([[0.0], np.cumsum(mid_speed * np.sin(mid_yaw) * dt)])
        rows = slice(None, None, substeps)
        states = np.zeros((count, STATE_DIM))
        states[:, 0], states[:, 1], states[:, 2] = x[rows], y[rows], yaw[rows]
        states[:, 3] = command[rows, 0] * np.cos(yaw[rows])
        states[:, 4] = command[rows, 0] * np.sin(yaw[rows])
        states[:, 5] = command[rows, 1]
        states[:, 6] = start[6]
        return states


@dataclass(frozen=True)
class VelocityTask(_ReferenceTask):
    """Track a commanded forward speed and yaw rate (`VelocityProfile`) from rest at the
    floor's centre, any heading; truncated at the profile's end."""

    profile: VelocityProfile = field(default_factory=VelocityProfile)
    name: str = "velocity"
    random_start: bool = True
    episode_s: float = math.inf  # the profile's end
    success_sets: dict[str, SuccessSet] = field(
        default_factory=lambda: dict(VELOCITY_SETS), hash=False
    )

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]:
        return as_state((0.0, 0.0, rng.uniform(-math.pi, math.pi)), "start", wheel_speed)

    def course(
        self,
        rng: np.random.Generator,
        start: tuple[float, ...],
        goal: tuple[float, ...] | None,
        wheel_speed: float,
    ) -> Course:
        if goal is not None:
            raise TaskError("the velocity task draws its reference; it takes no goal_state")
        reference = self.profile.draw(rng, start)
        return Course(reference.states[-1:], reference=reference, time_limit_s=reference.duration_s)

    def reference_states(self) -> np.ndarray:
        return np.zeros((0, STATE_DIM))

    def with_reference(self, reference: Any, wheel_speed: float) -> VelocityTask:
        raise TaskError("the velocity task draws its reference; it takes no 'reference' option")

    def end_time_s(self) -> float:
        profile = self.profile
        return profile.pieces * profile.piece_s
