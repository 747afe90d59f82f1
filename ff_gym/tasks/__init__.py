"""Tasks: where an episode starts, what the platform should do, and when it has done it.

A task (`Task`, in `ff_gym.tasks.base`) gives the start state (``sample_start``;
``random_start`` says whether it is drawn), the episode's `Course` drawn after the start
(``course``: the targets passed in order, the last one the goal; keep-out discs; a
tracking task's reference in time), the observation entries it adds after the reference
(``extra_observation``), the disturbances it applies, its default time limit
(``episode_s``, s; a course may set a shorter one), whether the episode ends on success,
and its success sets (``success_sets``: the paper's, ``paper``, and for the scoreboard's
tasks RoboRAN's, ``roboran``; `ff_gym.tasks.success`). `TASKS` maps a task's name to its
factory (``factory(params, reference)``): a new task is one module with its class and one
entry there.

| name | module | what the platform does |
|---|---|---|
| ``goal`` | `pose` | reach the origin at rest from a random start (the paper's Monte Carlo) |
| ``position`` | `pose` | the same, heading free |
| ``stabilize``, ``hold`` | `pose` | hold a pose against the paper's impulse (or without) |
| ``waypoints``, ``poses`` | `waypoints` | pass 3-8 positions (poses) in order, the last at rest |
| ``obstacles`` | `obstacles` | reach the goal past 1-5 keep-out discs |
| ``tracking`` | `tracking` | follow a given trajectory (the paper's line) |
| ``velocity`` | `tracking` | follow a drawn forward speed and yaw rate |
| ``dock`` | `docking` | capture a drifting target with a probe, then hold the stack at rest |
| ``debris`` | `docking` | the same with the target tumbling (3-6 deg/s): match, capture, de-spin |

The paper's success set (sec. IV-A, eq. 6): distance < 0.05 m, speed < 0.05 m/s, yaw error
< 0.05 rad, yaw-rate error < 0.05 rad/s, all against the reference; each task states its
equivalent and RoboRAN's beside it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ff_gym.params import PlatformParams
from ff_gym.tasks.base import NO_REFERENCE, SceneOutcome, SceneTask, Task, TaskError, as_state
from ff_gym.tasks.course import Course, CourseError, disc_clearance_m, given_course
from ff_gym.tasks.docking import TUMBLE_RAD_S, DockTask
from ff_gym.tasks.obstacles import ObstaclesTask
from ff_gym.tasks.pose import GoalPoseTask, StabilizeTask
from ff_gym.tasks.success import (
    PAPER,
    SetJudge,
    SuccessSet,
    SuccessThresholds,
    TaskErrors,
    task_errors,
)
from ff_gym.tasks.tracking import (
    ReferenceTrajectory,
    TrackingTask,
    VelocityTask,
    as_reference,
    straight_line_reference,
)
from ff_gym.tasks.waypoints import WaypointsTask

__all__ = [
    "NO_REFERENCE",
    "PAPER",
    "TASKS",
    "Course",
    "CourseError",
    "DockTask",
    "GoalPoseTask",
    "ObstaclesTask",
    "ReferenceTrajectory",
    "SceneOutcome",
    "SceneTask",
    "SetJudge",
    "StabilizeTask",
    "SuccessSet",
    "SuccessThresholds",
    "Task",
    "TaskError",
    "TaskErrors",
    "TrackingTask",
    "VelocityTask",
    "WaypointsTask",
    "as_reference",
    "as_state",
    "disc_clearance_m",
    "given_course",
    "make_task",
    "straight_line_reference",
    "task_errors",
]

# name -> factory(params, reference): the env's ``task="name"``.
TASKS: dict[str, Callable[[PlatformParams, Any], Task]] = {
    "goal": lambda params, reference: GoalPoseTask.for_floor(params.floor),
    "position": lambda params, reference: GoalPoseTask.position(params.floor),
    "stabilize": lambda params, reference: StabilizeTask(),
    "hold": lambda params, reference: StabilizeTask(disturbance=None, name="hold", episode_s=600.0),
    "waypoints": lambda params, reference: WaypointsTask.for_floor(params.floor, poses=False),
    "poses": lambda params, reference: WaypointsTask.for_floor(params.floor, poses=True),
    "obstacles": lambda params, reference: ObstaclesTask.for_floor_and_body(
        params.floor, params.body.radius_m
    ),
    "tracking": lambda params, reference: TrackingTask(
        as_reference(reference, params.wheel.start_speed_rad_s)
    ),
    "velocity": lambda params, reference: VelocityTask(),
    "dock": lambda params, reference: DockTask.for_platform(params),
    "debris": lambda params, reference: DockTask.for_platform(
        params, name="debris", turn_rad_s=TUMBLE_RAD_S
    ),
}


def make_task(task: str | Task, params: PlatformParams, reference: Any = None) -> Task:
    """A task from its name in `TASKS` (``reference`` is the tracking task's), or as given."""
    if not isinstance(task, str):
        return task
    if task not in TASKS:
        raise ValueError(f"task must be one of {tuple(TASKS)}, got {task!r}")
    return TASKS[task](params, reference)
