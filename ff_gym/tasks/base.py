"""The task seam: what the env asks of a task, and the checks every task shares."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ff_gym.disturbances import Disturbance
from ff_gym.model import STATE_DIM
from ff_gym.tasks.course import Course
from ff_gym.tasks.success import SuccessSet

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


class WithoutReference:
    """What every task that follows no reference in time answers alike (the pose, waypoint
    and docking tasks): no reference states, no ``reference`` option, no end of its own."""

    name: str

    def reference_states(self) -> np.ndarray:
        return NO_REFERENCE

    def with_reference(self, reference: Any, wheel_speed: float) -> Any:
        raise TaskError(f"reset option 'reference' needs the tracking task, not {self.name!r}")

    def end_time_s(self) -> float:
        return math.inf


class Task(Protocol):
    """What the env asks of a task (see `ff_gym.tasks`)."""

    name: str
    terminate_on_success: bool
    random_start: bool
    episode_s: float
    success_sets: dict[str, SuccessSet]  # "paper" first, then the others ("roboran")
    extra_observation_size: int  # observation entries after the reference
    follows_reference: bool  # its course is a reference in time (no ``course`` option)

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]: ...

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]: ...

    def course(
        self,
        rng: np.random.Generator,
        start: tuple[float, ...],
        goal: tuple[float, ...] | None,
        wheel_speed: float,
    ) -> Course:
        """This episode's course, drawn from `rng` after the start (`goal`: the
        ``goal_state`` reset option, or None)."""
        ...

    def extra_observation(self, course: Course, target: int) -> tuple[float, ...]:
        """The observation's entries after the reference (``extra_observation_size``)."""
        ...

    def body_frame_extra(self, extra: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """The entries `extra` (..., ``extra_observation_size``) as a platform at `pose`
        (..., 3: x, y, yaw) sees them, same shape: points relative to it in its body frame
        (m), headings relative to its yaw (rad, wrapped), counts and sizes as they are.
        Leading axes are platforms seen at once."""
        ...

    def reference_states(self) -> np.ndarray:
        """The states (n, 7) a given reference passes through (none for a pose task)."""
        ...

    def with_reference(self, reference: Any, wheel_speed: float) -> Task:
        """This task with another reference (the ``reference`` reset option)."""
        ...

    def disturbances(self) -> list[Disturbance]: ...

    def end_time_s(self) -> float: ...


@dataclass(frozen=True)
class SceneOutcome:
    """What a step of a task with other bodies decided: ``captured`` (the capture passed
    the first target at this step), ``failure`` (why the episode failed at this step, or
    None), ``capture`` (the capture's docking event as a dict, from its step on),
    ``ended`` (why the scene ended the episode at this step without the platform failing:
    it is truncated)."""

    captured: bool = False
    failure: str | None = None
    capture: dict[str, Any] | None = None
    ended: str | None = None

    def info(self) -> dict[str, Any]:
        """``info["docking"]``: captured yet, the capture's event, the failure, the end."""
        captured = self.capture is not None
        return {
            "captured": captured,
            "capture": self.capture,
            "failure": self.failure,
            "ended": self.ended,
        }


@runtime_checkable
class SceneTask(Task, Protocol):
    """A task with other bodies on the floor (`ff_gym.scene`): the plant's reset option
    ``bodies`` is its `draw_bodies` unless given, and each step's plant ``extra`` goes to
    `observe_scene`, which updates the course and judges the contacts."""

    def check_platform(self, params: Any) -> None:
        """TaskError naming what the platform (`ff_gym.params.PlatformParams`) lacks for
        this task (the env's constructor asks)."""
        ...

    def draw_bodies(self, rng: np.random.Generator, start: tuple[float, ...]) -> Sequence[Any]:
        """The other bodies (`ff_gym.scene.SceneBody`), drawn after the platform's start."""
        ...

    def observe_scene(
        self, course: Course, extra: dict[str, Any], reset: bool = False
    ) -> SceneOutcome:
        """The course updated from a plant step's `extra` (`reset`: the reset's)."""
        ...

    def stack_frame(self, params: Any) -> Any:
        """The platform (`ff_gym.params.PlatformParams`) latched to what it captured, as
        one platform (`ff_gym.tasks.docking.StackFrame`): what moves after a capture."""
        ...
