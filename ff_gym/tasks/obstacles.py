"""Go to a pose past keep-out discs (``obstacles``).

The goal task (start at rest in the floor's start box, any heading; goal the origin at
rest) with 1-5 keep-out discs drawn after the start (`ff_gym.tasks.course.draw_discs`):
radius 0.15-0.4 m, the first across the straight path, each keeping 0.3 m plus the
platform's radius from the start and goal points and a passage of the platform's width
plus 0.3 m from every other disc. The platform's rim touching a disc fails the episode
(terminated, the failure penalty). After the reference the observation has each disc's
x, y and radius (m), zeros for a disc that is not there (`MAX_DISCS` rows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ff_gym.geometry import world_to_body
from ff_gym.params import FloorParams
from ff_gym.tasks.course import Course, draw_discs
from ff_gym.tasks.pose import POSE_SETS, GoalPoseTask
from ff_gym.tasks.success import ROBORAN_TASKS, SuccessSet

MAX_DISCS = 5
CLEARANCE_M = 0.3  # kept between a disc and the start, the goal, and the platform between discs
OBSTACLE_SETS = {
    "paper": POSE_SETS["paper"],
    "roboran": SuccessSet(
        "roboran",
        POSE_SETS["roboran"].final,
        hold_s=POSE_SETS["roboran"].hold_s,
        source=f"{ROBORAN_TASKS}/go_to_pose_cfg.py (its obstacle task, "
        "go_to_position_with_obstacles_cfg.py, is a position task with go_to_position's "
        "ending): 0.01 m and 1 deg, more than 100 steps of 0.1 s in a row",
    ),
}


@dataclass(frozen=True)
class ObstaclesTask(GoalPoseTask):
    """The goal task past keep-out discs (see the module docstring)."""

    body_radius_m: float = 0.35
    counts: tuple[int, int] = (1, MAX_DISCS)
    radius_m: tuple[float, float] = (0.15, 0.4)
    region: tuple[float, float] = (1.8, 3.9)
    name: str = "obstacles"
    episode_s: float = 200.0
    extra_observation_size: int = 3 * MAX_DISCS
    success_sets: dict[str, SuccessSet] = field(
        default_factory=lambda: dict(OBSTACLE_SETS), hash=False
    )

    @classmethod
    def for_floor_and_body(cls, floor: FloorParams, body_radius_m: float) -> ObstaclesTask:
        """Starts in the floor's start box, any heading; discs kept from a body this wide."""
        half_x, half_y = floor.start_half_extent_m
        return cls(
            (-half_x, -half_y, -math.pi), (half_x, half_y, math.pi), body_radius_m=body_radius_m
        )

    def course(
        self,
        rng: np.random.Generator,
        start: tuple[float, ...],
        goal: tuple[float, ...] | None,
        wheel_speed: float,
    ) -> Course:
        goal = self.default_goal(wheel_speed) if goal is None else goal
        count = int(rng.integers(self.counts[0], self.counts[1] + 1))
        discs = draw_discs(
            rng,
            count,
            self.radius_m,
            (start[0], start[1]),
            (goal[0], goal[1]),
            self.region,
            keep_clear_m=self.body_radius_m + CLEARANCE_M,
            passage_m=2 * self.body_radius_m + CLEARANCE_M,
        )
        return Course(np.array([goal]), discs=discs)

    def extra_observation(self, course: Course, target: int) -> tuple[float, ...]:
        rows = np.zeros((MAX_DISCS, 3))
        rows[: len(course.discs)] = course.discs
        return tuple(rows.ravel().tolist())

    def body_frame_extra(self, extra: np.ndarray, pose: np.ndarray) -> np.ndarray:
        discs = extra.reshape(*extra.shape[:-1], MAX_DISCS, 3)
        x, y, yaw = (pose[..., i, None] for i in range(3))
        dx, dy = world_to_body(discs[..., 0] - x, discs[..., 1] - y, yaw, np)
        there = discs[..., 2] > 0  # a missing disc's row stays zeros
        rows = np.stack((np.where(there, dx, 0.0), np.where(there, dy, 0.0), discs[..., 2]), -1)
        return rows.reshape(extra.shape)
