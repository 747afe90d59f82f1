"""Success: errors against a reference, the thresholds that judge them, and success sets.

`task_errors` gives a state's errors against a reference (floats, or arrays of many
platforms); `SuccessThresholds` judges them (an infinite threshold does not judge its
error). A `SuccessSet` is one definition of when an episode of a task has succeeded: the
thresholds of its last target, how long they must hold without a break, how close an
earlier target (a waypoint) must be passed, and, for a task that never ends on success
(tracking), the fraction of its steps that must be inside. `SetJudge` applies one set to
one episode, step by step; `ff_gym.vector` has its batched twin.

Every task of the paper's kind has the paper's set (``paper``: eq. 6, sec. IV-A, or its
stated equivalent) and the scoreboard's tasks RoboRAN's (``roboran``), each task's in its
own module; docking, which the paper does not do, has its own (``capture``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, NamedTuple

from ff_gym.geometry import wrap_angle

# RoboRAN (snt-spacer/RobRAN-Code, commit 9273fc28): its tasks step at 10 Hz
# (`rans/environments/single/auto_env_gen_single.py`: sim dt 1/60 s, decimation 6), and a
# goal counts as reached after more than `reset_after_n_steps_in_tolerance = 100`
# consecutive steps in tolerance (`rans/tasks/go_to_position.py`): 101 steps of 0.1 s.
ROBORAN_STEP_S = 0.1
ROBORAN_HOLD_S = 101 * ROBORAN_STEP_S
ROBORAN_TASKS = "snt-spacer/RobRAN-Code, source/isaaclab_tasks/isaaclab_tasks/rans/tasks_cfg"


@dataclass(frozen=True)
class SuccessThresholds:
    """Bounds on the errors (the paper's success set, eq. 6, by default); math.inf: that
    error is not judged."""

    position_m: float = 0.05
    speed_m_s: float = 0.05
    yaw_rad: float = 0.05
    yaw_rate_rad_s: float = 0.05

    def judged(self) -> tuple[float, float, float, float]:
        """1.0 for each error these thresholds judge (position, speed, yaw, yaw rate), else
        0.0: the weights of the reward's progress terms toward such a target."""
        return tuple(1.0 if math.isfinite(v) else 0.0 for v in self._values())

    def _values(self) -> tuple[float, float, float, float]:
        return (self.position_m, self.speed_m_s, self.yaw_rad, self.yaw_rate_rad_s)


NOT_JUDGED = SuccessThresholds(math.inf, math.inf, math.inf, math.inf)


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


@dataclass(frozen=True)
class SuccessSet:
    """One definition of an episode's success on a task.

    - ``final``: the thresholds at the last target (every target of a pose task; the
      reference at each time of a tracking task);
    - ``hold_s``: how long (s) the errors must stay within ``final`` without a break to
      count (0: on entering), rounded up to whole steps;
    - ``waypoint``: the thresholds that pass an earlier target (a waypoint), in one step;
    - ``fraction``: None, or (a tracking task) success is at least this fraction of the
      episode's steps within ``final``, judged on the steps so far;
    - ``source``: where the definition comes from.
    """

    name: str
    final: SuccessThresholds = field(default_factory=SuccessThresholds)
    hold_s: float = 0.0
    waypoint: SuccessThresholds = NOT_JUDGED
    fraction: float | None = None
    source: str = "the paper, sec. IV-A, eq. 6"

    def hold_steps(self, dt: float) -> int:
        """Steps in a row within ``final`` that count as success (at least one)."""
        return max(1, math.ceil(self.hold_s / dt - 1e-9))


PAPER = SuccessSet("paper")  # the goal task's: eq. 6 on entering


class SetJudge:
    """One `SuccessSet` on one episode of ``target_count`` targets, step by step.

    `target` is the index of the target being judged (earlier ones were passed in order);
    `step` takes the errors against it after each env step. ``success_time_s`` is when the
    set was first met (its hold completed; for a ``fraction`` set: None, and `succeeded`
    says whether the fraction so far reaches it).
    """

    def __init__(self, success_set: SuccessSet, target_count: int, dt: float):
        self.set = success_set
        self.last = target_count - 1
        self.dt = dt
        self.target = 0
        self.passed_s: list[float] = []  # when each earlier target was passed
        self._required = success_set.hold_steps(dt)
        self._in_a_row = 0
        self.inside_steps = 0
        self.steps = 0
        self.success_time_s: float | None = None

    def step(self, errors: TaskErrors, time_s: float) -> bool:
        """Judge this step's `errors` against the current target; True when a waypoint was
        passed (the next step judges the next target)."""
        self.steps += 1
        if self.target < self.last:
            if errors.within(self.set.waypoint):
                self.target += 1
                self.passed_s.append(time_s)
                return True
            return False
        inside = bool(errors.within(self.set.final))
        self.inside_steps += inside
        self._in_a_row = self._in_a_row + 1 if inside else 0
        done = self.success_time_s is not None or self.set.fraction is not None
        if not done and self._in_a_row >= self._required:
            self.success_time_s = time_s
        return False

    def pass_target(self, time_s: float) -> None:
        """Pass the current target now, whatever its errors (a docking's capture)."""
        if self.target < self.last:
            self.target += 1
            self.passed_s.append(time_s)

    @property
    def succeeded(self) -> bool:
        """The set is met: its hold completed at the last target (a ``fraction`` set: the
        fraction of steps so far inside reaches it)."""
        if self.set.fraction is not None:
            return self.steps > 0 and self.inside_steps >= self.set.fraction * self.steps
        return self.success_time_s is not None
