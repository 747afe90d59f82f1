"""A course: what one episode asks, drawn by its task at reset.

A `Course` holds the targets passed in order (the last one is the goal, held), the
keep-out discs on the floor, and for a tracking task the reference at each time. Tasks
draw courses with the env's generator after the start (`draw_waypoints`, `draw_discs`);
`disc_clearance_m` measures how far the platform's rim is from the discs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ff_gym.model import STATE_DIM

NO_DISCS = np.zeros((0, 3))  # a course without keep-out discs
PLACEMENT_TRIES = 200  # draws per waypoint or disc before a layout gives up on it


class CourseError(ValueError):
    """A course that cannot be drawn or is given with bad values."""


@dataclass(frozen=True, eq=False)
class Course:
    """One episode's course.

    ``targets`` (m, 7): states passed in order; the last is the goal (at rest), the others
    waypoints (their velocities zero: passing one does not ask to stop there).
    ``discs`` (k, 3): keep-out discs (x, y, radius, m); the platform's rim touching one
    fails the episode. ``reference``: a tracking task's reference (a function of time,
    `ff_gym.tasks.tracking.ReferenceTrajectory`), else None. ``time_limit_s``: this course's
    time limit (s; inf: the task's).
    """

    targets: np.ndarray
    discs: np.ndarray = field(default_factory=NO_DISCS.copy)
    reference: Any = None
    time_limit_s: float = math.inf

    def __post_init__(self) -> None:
        targets = np.asarray(self.targets, dtype=float)
        if targets.ndim != 2 or targets.shape[1] != STATE_DIM or len(targets) < 1:
            raise CourseError(f"targets must have shape (m >= 1, {STATE_DIM}), got {targets.shape}")
        discs = np.asarray(self.discs, dtype=float)
        if discs.ndim != 2 or discs.shape[1] != 3:
            raise CourseError(f"discs must have shape (k, 3): x, y, radius; got {discs.shape}")
        if not (np.all(np.isfinite(targets)) and np.all(np.isfinite(discs))):
            raise CourseError("a course's targets and discs must be finite")
        if np.any(discs[:, 2] <= 0):
            raise CourseError("every disc's radius must be > 0 m")
        object.__setattr__(self, "targets", targets)
        object.__setattr__(self, "discs", discs)

    @property
    def goal(self) -> tuple[float, ...]:
        """The last target."""
        return tuple(self.targets[-1].tolist())

    def reference_at(self, time_s: float, target: int) -> tuple[float, ...]:
        """The reference state at `time_s` with target `target` being judged."""
        if self.reference is not None:
            return self.reference(time_s)
        return tuple(self.targets[target].tolist())


def given_course(value: Any, wheel_speed_rad_s: float) -> Course:
    """A course from the ``course`` reset option: a `Course`, or ``{"targets": (m, 3) poses
    at rest or (m, 7) states[, "discs": (k, 3)]}`` (CourseError naming the problem)."""
    if isinstance(value, Course):
        return value
    if not isinstance(value, dict) or not {"targets"} <= set(value) <= {"targets", "discs"}:
        raise CourseError("course must be a Course or {'targets': ..., 'discs': ...}")
    targets = np.asarray(value["targets"], dtype=float)
    if targets.ndim == 2 and targets.shape[1] == 3:
        rest = np.zeros((len(targets), STATE_DIM))
        rest[:, :3], rest[:, 6] = targets, wheel_speed_rad_s
        targets = rest
    return Course(targets, np.asarray(value.get("discs", NO_DISCS), dtype=float))


def disc_clearance_m(x: Any, y: Any, discs: np.ndarray, body_radius_m: float) -> Any:
    """Smallest distance (m) between the platform's rim at (x, y) and keep-out discs;
    negative: overlapping; inf without discs. `discs` is x, y, radius first: (3, k) for
    one platform at floats x, y (a course's ``discs.T``), (3, k, n) for n platforms at
    arrays (n,), each with its own k discs."""
    disc_x, disc_y, radius = discs
    if len(disc_x) == 0:
        return math.inf if np.ndim(x) == 0 else np.full(np.shape(x), math.inf)
    clearance = (np.hypot(x - disc_x, y - disc_y) - radius - body_radius_m).min(axis=0)
    return float(clearance) if np.ndim(x) == 0 else clearance


def in_region(x: float, y: float, region: tuple[float, float]) -> bool:
    """(x, y) within |x| <= region[0], |y| <= region[1]."""
    return abs(x) <= region[0] and abs(y) <= region[1]


def draw_waypoints(
    rng: np.random.Generator,
    start_xy: tuple[float, float],
    count: int,
    spacing_m: tuple[float, float],
    region: tuple[float, float],
) -> np.ndarray:
    """`count` positions (count, 2), each `spacing_m` (low, high) from the one before (the
    first from `start_xy`) in a uniform direction, all within `region`. Each is drawn
    again (distance and direction) until it lies in the region; CourseError after
    `PLACEMENT_TRIES` draws."""
    points = []
    previous = np.asarray(start_xy, dtype=float)
    for _ in range(count):
        for _ in range(PLACEMENT_TRIES):
            distance = rng.uniform(*spacing_m)
            direction = rng.uniform(-math.pi, math.pi)
            point = previous + distance * np.array([math.cos(direction), math.sin(direction)])
            if in_region(point[0], point[1], region):
                break
        else:
            raise CourseError(
                f"no waypoint {spacing_m} m from ({previous[0]:.2f}, {previous[1]:.2f}) "
                f"within |x| <= {region[0]}, |y| <= {region[1]} in {PLACEMENT_TRIES} draws"
            )
        points.append(point)
        previous = point
    return np.array(points)


def draw_discs(
    rng: np.random.Generator,
    count: int,
    radius_m: tuple[float, float],
    start_xy: tuple[float, float],
    goal_xy: tuple[float, float],
    region: tuple[float, float],
    keep_clear_m: float,
    passage_m: float,
) -> np.ndarray:
    """Up to `count` keep-out discs (k, 3): x, y, radius ~ U[radius_m].

    The first is drawn across the straight path from start to goal (at a uniform fraction
    0.3-0.7 of it, up to 0.2 m to either side; where it cannot keep clear there in half
    its draws, in `region`), the others uniformly in `region`; each
    keeps `keep_clear_m` between its edge and the start and goal points, and `passage_m`
    between its edge and every other disc's (so that a platform of width `passage_m`
    fits between them). A disc not placed in `PLACEMENT_TRIES` draws is left out."""
    start, goal = np.asarray(start_xy, dtype=float), np.asarray(goal_xy, dtype=float)
    path = goal - start
    normal = np.array([-path[1], path[0]]) / max(float(np.hypot(*path)), 1e-9)
    discs: list[np.ndarray] = []
    for index in range(count):
        for attempt in range(PLACEMENT_TRIES):
            radius = rng.uniform(*radius_m)
            if index == 0 and attempt < PLACEMENT_TRIES // 2:
                centre = start + rng.uniform(0.3, 0.7) * path + rng.uniform(-0.2, 0.2) * normal
            else:
                centre = rng.uniform(-np.asarray(region), np.asarray(region))
            clear = all(
                np.hypot(*(centre - point)) - radius >= keep_clear_m for point in (start, goal)
            ) and all(
                np.hypot(*(centre - other[:2])) - radius - other[2] >= passage_m for other in discs
            )
            if clear and in_region(centre[0], centre[1], region):
                discs.append(np.array([centre[0], centre[1], radius]))
                break
    return np.array(discs) if discs else NO_DISCS.copy()
