"""Pose tasks: reach a goal pose (or position) at rest, or hold a pose.

- `GoalPoseTask` (``goal``): the paper's Monte Carlo: start at rest in the floor's start
  box (`GoalPoseTask.for_floor`; on REACSA the paper's x~U[-2,2], y~U[-4,4]),
  theta~U[-pi,pi]; goal the origin at rest. Ends (terminated) on success. With
  ``heading_free`` (``position``) the goal's heading is not judged (the reward's progress
  has no heading term; the observation's reference heading is the goal's, 0).
- `StabilizeTask` (``stabilize``): start at rest at a pose, the paper's impulse at t = 0,
  hold the pose. Never ends on success; the time limit truncates it. Task ``hold`` is the
  same without the impulse (station keeping, and the identification maneuvers of
  ``ff-gym excite``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ff_gym.disturbances import Disturbance, ImpulseDisturbance
from ff_gym.params import FloorParams
from ff_gym.tasks.base import WithoutReference, as_state
from ff_gym.tasks.course import Course
from ff_gym.tasks.success import (
    PAPER,
    ROBORAN_HOLD_S,
    ROBORAN_TASKS,
    SuccessSet,
    SuccessThresholds,
)

ONE_DEGREE = math.pi / 180.0
POSE_SETS = {
    "paper": PAPER,
    "roboran": SuccessSet(
        "roboran",
        SuccessThresholds(0.01, math.inf, ONE_DEGREE, math.inf),
        hold_s=ROBORAN_HOLD_S,
        source=f"{ROBORAN_TASKS}/go_to_pose_cfg.py: 0.01 m and 1 deg, more than 100 steps "
        "of 0.1 s in a row",
    ),
}
POSITION_SETS = {
    "paper": SuccessSet(
        "paper",
        SuccessThresholds(0.05, 0.05, math.inf, 0.05),
        source="eq. 6 without its heading bound",
    ),
    "roboran": SuccessSet(
        "roboran",
        SuccessThresholds(0.01, math.inf, math.inf, math.inf),
        hold_s=ROBORAN_HOLD_S,
        source=f"{ROBORAN_TASKS}/go_to_position_cfg.py: 0.01 m, more than 100 steps of "
        "0.1 s in a row",
    ),
}


class _PoseTask(WithoutReference):
    """A task whose reference is its goal at rest: no reference states to follow."""

    name: str
    extra_observation_size: int = 0
    follows_reference: bool = False

    def course(
        self,
        rng: np.random.Generator,
        start: tuple[float, ...],
        goal: tuple[float, ...] | None,
        wheel_speed: float,
    ) -> Course:
        return Course(np.array([self.default_goal(wheel_speed) if goal is None else goal]))

    def extra_observation(self, course: Course, target: int) -> tuple[float, ...]:
        return ()

    def body_frame_extra(self, extra: np.ndarray, pose: np.ndarray) -> np.ndarray:
        return extra

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]:
        raise NotImplementedError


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
    success_sets: dict[str, SuccessSet] = field(default_factory=lambda: dict(POSE_SETS), hash=False)

    @classmethod
    def for_floor(
        cls, floor: FloorParams, goal: tuple[float, float, float] = (0.0, 0.0, 0.0), **fields: Any
    ) -> GoalPoseTask:
        """Starts in the floor's start box (``floor.start_half_extent_m``), any yaw."""
        half_x, half_y = floor.start_half_extent_m
        return cls((-half_x, -half_y, -math.pi), (half_x, half_y, math.pi), goal, **fields)

    @classmethod
    def position(cls, floor: FloorParams) -> GoalPoseTask:
        """The goal task with the goal's heading free (``position``)."""
        return cls.for_floor(floor, name="position", success_sets=dict(POSITION_SETS))

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]:
        pose = rng.uniform(self.start_low, self.start_high)
        return as_state(pose, "start", wheel_speed)

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]:
        return as_state(self.goal, "goal", wheel_speed)

    def disturbances(self) -> list[Disturbance]:
        return []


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
    success_sets: dict[str, SuccessSet] = field(
        default_factory=lambda: {"paper": PAPER}, hash=False
    )

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]:
        return as_state(self.pose, "start", wheel_speed)

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]:
        return as_state(self.pose, "goal", wheel_speed)

    def disturbances(self) -> list[Disturbance]:
        return [] if self.disturbance is None else [self.disturbance]
