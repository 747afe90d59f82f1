"""Go through waypoints: positions (``waypoints``) or poses (``poses``), in order, the last held.

A start is the goal task's (at rest in the floor's start box, any heading). The course is
3-8 targets drawn after it (`ff_gym.tasks.course.draw_waypoints`), each 1-5 m from the one
before, within 1.8 m x 3.9 m of the centre on REACSA (``region``); on ``poses`` each with a
heading ~ U[-pi, pi). The platform passes each earlier target within its success set's
waypoint thresholds (a position, and on ``poses`` a heading; without stopping: speed is
not judged) and ends at the last one, at rest (terminated on success). The observation's
reference is the target being judged; after it come the next target's x, y, heading (the
last target's own when it is the last) and how many targets follow the current one. The
time limit is 60 s plus 30 s per metre of the polyline from the start through the targets.
Passing a waypoint pays ``waypoint_bonus`` (`ff_gym.env.RewardWeights`); the progress
term then restarts toward the next target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ff_gym.disturbances import Disturbance
from ff_gym.geometry import world_to_body, wrap_angle
from ff_gym.model import STATE_DIM
from ff_gym.params import FloorParams
from ff_gym.tasks.base import TaskError, WithoutReference, as_state
from ff_gym.tasks.course import Course, draw_waypoints
from ff_gym.tasks.pose import POSITION_SETS
from ff_gym.tasks.success import PAPER, ROBORAN_TASKS, SuccessSet, SuccessThresholds

ROBORAN_WAYPOINT_M = 0.10  # go_through_positions_cfg.py / go_through_poses_cfg.py
ROBORAN_WAYPOINT_RAD = math.radians(15.0)  # go_through_poses_cfg.py (its docstring says 10)
PAPER_WAYPOINT_M = 0.05  # eq. 6's distance bound
PAPER_WAYPOINT_RAD = 0.05  # eq. 6's heading bound
BASE_TIME_S, TIME_PER_M_S = 60.0, 30.0


def waypoint_sets(poses: bool) -> dict[str, SuccessSet]:
    """The paper's and RoboRAN's sets of a waypoints (`poses`: poses) task."""
    heading = PAPER_WAYPOINT_RAD if poses else math.inf
    robo_heading = ROBORAN_WAYPOINT_RAD if poses else math.inf
    robo = SuccessThresholds(ROBORAN_WAYPOINT_M, math.inf, robo_heading, math.inf)
    config = "go_through_poses_cfg.py" if poses else "go_through_positions_cfg.py"
    final = PAPER if poses else POSITION_SETS["paper"]
    return {
        "paper": SuccessSet(
            "paper",
            final.final,
            waypoint=SuccessThresholds(PAPER_WAYPOINT_M, math.inf, heading, math.inf),
            source="eq. 6's distance (and heading) bounds at each waypoint, eq. 6 at the last"
            + ("" if poses else " without its heading bound"),
        ),
        "roboran": SuccessSet(
            "roboran",
            robo,
            waypoint=robo,
            source=f"{ROBORAN_TASKS}/{config}: 0.10 m"
            + (" and 15 deg" if poses else "")
            + " in one step at every target (RoboRAN's course loops; it has no hold)",
        ),
    }


@dataclass(frozen=True)
class WaypointsTask(WithoutReference):
    """Pass 3-8 drawn targets in order, the last at rest (see the module docstring)."""

    start_low: tuple[float, float, float]
    start_high: tuple[float, float, float]
    poses: bool = False
    counts: tuple[int, int] = (3, 8)
    spacing_m: tuple[float, float] = (1.0, 5.0)
    region: tuple[float, float] = (1.8, 3.9)
    name: str = "waypoints"
    terminate_on_success: bool = True
    random_start: bool = True
    episode_s: float = math.inf  # the course's
    extra_observation_size: int = 4
    follows_reference: bool = False
    success_sets: dict[str, SuccessSet] = field(default_factory=dict, hash=False)

    @classmethod
    def for_floor(cls, floor: FloorParams, poses: bool) -> WaypointsTask:
        """Starts in the floor's start box, any heading (the goal task's)."""
        half_x, half_y = floor.start_half_extent_m
        return cls(
            (-half_x, -half_y, -math.pi),
            (half_x, half_y, math.pi),
            poses=poses,
            name="poses" if poses else "waypoints",
            success_sets=waypoint_sets(poses),
        )

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]:
        return as_state(rng.uniform(self.start_low, self.start_high), "start", wheel_speed)

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]:
        return as_state((0.0, 0.0, 0.0), "goal", wheel_speed)

    def course(
        self,
        rng: np.random.Generator,
        start: tuple[float, ...],
        goal: tuple[float, ...] | None,
        wheel_speed: float,
    ) -> Course:
        if goal is not None:
            raise TaskError(f"the {self.name} task draws its targets; it takes no goal_state")
        count = int(rng.integers(self.counts[0], self.counts[1] + 1))
        points = draw_waypoints(rng, (start[0], start[1]), count, self.spacing_m, self.region)
        targets = np.zeros((count, STATE_DIM))
        targets[:, :2] = points
        if self.poses:
            targets[:, 2] = rng.uniform(-math.pi, math.pi, count)
        targets[:, 6] = wheel_speed
        polyline = np.vstack([start[:2], points])
        length_m = float(np.sum(np.hypot(*np.diff(polyline, axis=0).T)))
        return Course(targets, time_limit_s=BASE_TIME_S + TIME_PER_M_S * length_m)

    def extra_observation(self, course: Course, target: int) -> tuple[float, ...]:
        last = len(course.targets) - 1
        x, y, heading = course.targets[min(target + 1, last), :3].tolist()
        return (x, y, wrap_angle(heading), float(last - target))

    def body_frame_extra(self, extra: np.ndarray, pose: np.ndarray) -> np.ndarray:
        x, y, yaw = np.moveaxis(pose, -1, 0)
        dx, dy = world_to_body(extra[..., 0] - x, extra[..., 1] - y, yaw, np)
        return np.stack((dx, dy, wrap_angle(extra[..., 2] - yaw), extra[..., 3]), axis=-1)

    def disturbances(self) -> list[Disturbance]:
        return []
