"""Tasks: where an episode starts, what the platform should do, and when it has done it.

A task (`Task`) gives the start state (``sample_start``; ``random_start`` says whether it
is drawn), the reference state at each time (``reference_at``: 7 numbers, the same layout
as the state), the disturbances it applies, when it ends (``end_time_s``), its default
time limit (``episode_s``, s) and whether the episode ends on success. `TASKS` maps a
task's name to its factory (``factory(params, reference)``): a new task is one class and
one entry there.

- `GoalPoseTask`: the paper's Monte Carlo: start at rest in the floor's start box
  (`GoalPoseTask.for_floor`; on REACSA the paper's x~U[-2,2], y~U[-4,4]), theta~U[-pi,pi];
  goal the origin at rest. Ends (terminated) on entering the success set.
- `StabilizeTask`: start at rest at a pose, the paper's impulse at t = 0, hold the pose.
  Never ends on success; the time limit truncates it. Task ``hold`` is the same without
  the impulse (station keeping, and the identification maneuvers of ``ff-gym excite``).
- `TrackingTask`: follow a given trajectory (times, states), cubic between samples, the
  last state held after the end. Truncated `settle_s` after the trajectory ends.

Success is the paper's (sec. IV-A): distance < 0.05 m, speed < 0.05 m/s, yaw error
< 0.05 rad, yaw-rate error < 0.05 rad/s, all against the reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, NamedTuple, Protocol

import numpy as np

from ff_gym.disturbances import Disturbance, ImpulseDisturbance
from ff_gym.geometry import CubicHermite, wrap_angle
from ff_gym.model import STATE_DIM
from ff_gym.params import FloorParams, PlatformParams


@dataclass(frozen=True)
class SuccessThresholds:
    """The paper's success set, eq. 6."""

    position_m: float = 0.05
    speed_m_s: float = 0.05
    yaw_rad: float = 0.05
    yaw_rate_rad_s: float = 0.05


class TaskErrors(NamedTuple):
    """Errors of a state against the reference (yaw wrapped): floats for one platform,
    arrays for many (`task_errors` with ``numpy``)."""

    position_m: Any
    speed_m_s: Any
    yaw_rad: Any
    yaw_rate_rad_s: Any

    def within(self, thresholds: SuccessThresholds) -> Any:
        """In the success set (a bool, or a bool array)."""
        return (
            (self.position_m < thresholds.position_m)
            & (self.speed_m_s < thresholds.speed_m_s)
            & (abs(self.yaw_rad) < thresholds.yaw_rad)
            & (abs(self.yaw_rate_rad_s) < thresholds.yaw_rate_rad_s)
        )


def task_errors(
    state: Sequence[Any], reference: Sequence[Any], ops: ModuleType = math
) -> TaskErrors:
    """Errors of `state` against `reference` (7 entries each: floats with ``ops=math``, or
    arrays of many platforms with ``ops=numpy``)."""
    return TaskErrors(
        position_m=ops.hypot(state[0] - reference[0], state[1] - reference[1]),
        speed_m_s=ops.hypot(state[3] - reference[3], state[4] - reference[4]),
        yaw_rad=wrap_angle(state[2] - reference[2]),
        yaw_rate_rad_s=state[5] - reference[5],
    )


NO_REFERENCE = np.zeros((0, STATE_DIM))  # a pose task's reference states: none


class TaskError(ValueError):
    """A task is configured with bad values (shape, NaN, ordering)."""


def as_state(value: object, name: str, wheel_speed_rad_s: float) -> tuple[float, ...]:
    """A 7-state from 7 numbers, or from a pose (x, y, theta) at rest with the given wheel speed."""
    array = np.asarray(value, dtype=float)
    if array.shape == (3,):
        array = np.array([*array, 0.0, 0.0, 0.0, wheel_speed_rad_s])
    if array.shape != (STATE_DIM,):
        raise TaskError(f"{name} must have 3 (pose) or 7 (state) entries, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise TaskError(f"{name} contains NaN or infinite values")
    return tuple(float(v) for v in array)


class _PoseTask:
    """A task whose reference is its goal pose at rest: no reference states to follow."""

    name: str

    def reference_at(self, time_s: float, goal: tuple[float, ...]) -> tuple[float, ...]:
        return goal

    def reference_states(self) -> np.ndarray:
        return NO_REFERENCE

    def with_reference(self, reference: Any, wheel_speed: float) -> Task:
        raise TaskError(f"reset option 'reference' needs the tracking task, not {self.name!r}")


@dataclass(frozen=True)
class GoalPoseTask(_PoseTask):
    """Reach a goal pose at rest from a random start (the paper's Monte Carlo).

    A start is the pose (x, y, theta) ~ U[start_low, start_high] (m, m, rad), at rest.
    """

    start_low: tuple[float, float, float]
    start_high: tuple[float, float, float]
    goal: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "goal"
    terminate_on_success: bool = True
    random_start: bool = True
    episode_s: float = 150.0  # the paper's Monte Carlo allows 140 s

    @classmethod
    def for_floor(
        cls, floor: FloorParams, goal: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> GoalPoseTask:
        """Starts in the floor's start box (``floor.start_half_extent_m``), any yaw."""
        half_x, half_y = floor.start_half_extent_m
        return cls((-half_x, -half_y, -math.pi), (half_x, half_y, math.pi), goal)

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]:
        pose = rng.uniform(self.start_low, self.start_high)
        return as_state(pose, "start", wheel_speed)

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]:
        return as_state(self.goal, "goal", wheel_speed)

    def disturbances(self) -> list[Disturbance]:
        return []

    def end_time_s(self) -> float:
        return math.inf


@dataclass(frozen=True)
class StabilizeTask(_PoseTask):
    """Hold a pose at rest against a disturbance (the paper's impulse by default; None:
    none)."""

    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    disturbance: Disturbance | None = field(default_factory=ImpulseDisturbance.paper)
    name: str = "stabilize"
    terminate_on_success: bool = False
    random_start: bool = False
    episode_s: float = 120.0

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]:
        return as_state(self.pose, "start", wheel_speed)

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]:
        return as_state(self.pose, "goal", wheel_speed)

    def disturbances(self) -> list[Disturbance]:
        return [] if self.disturbance is None else [self.disturbance]

    def end_time_s(self) -> float:
        return math.inf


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


@dataclass(frozen=True)
class TrackingTask:
    """Follow a reference trajectory; truncated `settle_s` after it ends.

    Without a reference the env uses `straight_line_reference` at the platform's wheel speed.
    """

    reference: ReferenceTrajectory
    settle_s: float = 15.0
    name: str = "tracking"
    terminate_on_success: bool = False
    random_start: bool = False
    episode_s: float = math.inf  # the reference's end plus settle_s ends it

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]:
        return self.reference(0.0)

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]:
        return self.reference(self.reference.duration_s)

    def reference_at(self, time_s: float, goal: tuple[float, ...]) -> tuple[float, ...]:
        return self.reference(time_s)

    def reference_states(self) -> np.ndarray:
        return self.reference.states

    def with_reference(self, reference: Any, wheel_speed: float) -> TrackingTask:
        return TrackingTask(as_reference(reference, wheel_speed), self.settle_s)

    def disturbances(self) -> list[Disturbance]:
        return []

    def end_time_s(self) -> float:
        return self.reference.duration_s + self.settle_s


class Task(Protocol):
    """What the env asks of a task (see the module docstring)."""

    name: str
    terminate_on_success: bool
    random_start: bool
    episode_s: float

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]: ...

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]: ...

    def reference_at(self, time_s: float, goal: tuple[float, ...]) -> tuple[float, ...]: ...

    def reference_states(self) -> np.ndarray:
        """The states (n, 7) a reference passes through (none for a pose task)."""
        ...

    def with_reference(self, reference: Any, wheel_speed: float) -> Task:
        """This task with another reference (the ``reference`` reset option)."""
        ...

    def disturbances(self) -> list[Disturbance]: ...

    def end_time_s(self) -> float: ...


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


# name -> factory(params, reference): the env's ``task="name"``.
TASKS: dict[str, Callable[[PlatformParams, Any], Task]] = {
    "goal": lambda params, reference: GoalPoseTask.for_floor(params.floor),
    "stabilize": lambda params, reference: StabilizeTask(),
    "hold": lambda params, reference: StabilizeTask(disturbance=None, name="hold", episode_s=600.0),
    "tracking": lambda params, reference: TrackingTask(
        as_reference(reference, params.wheel.start_speed_rad_s)
    ),
}


def make_task(task: str | Task, params: PlatformParams, reference: Any = None) -> Task:
    """A task from its name in `TASKS` (``reference`` is the tracking task's), or as given."""
    if not isinstance(task, str):
        return task
    if task not in TASKS:
        raise ValueError(f"task must be one of {tuple(TASKS)}, got {task!r}")
    return TASKS[task](params, reference)
