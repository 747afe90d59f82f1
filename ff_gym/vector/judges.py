"""`ff_gym.tasks.SetJudge` for N platforms at once: one success set judged step by step.

`BatchedJudge` keeps, per platform, what `SetJudge` keeps for one episode (the target
being judged, the steps in a row within the final thresholds, the steps inside them, when
the set was first met) and applies the same rules to arrays: a platform at a waypoint
passes it in one step within the set's waypoint thresholds (and is judged against the
next target from the next step on), a platform at its last target is inside when within
the final thresholds, and the set is met once inside for its hold's steps in a row (a
``fraction`` set: while the share of steps inside so far reaches the fraction).
"""

from __future__ import annotations

import numpy as np

from ff_gym.tasks import SuccessSet, TaskErrors


class BatchedJudge:
    """One `SuccessSet` on the episodes of `count` platforms (see the module docstring).

    ``target`` (count,): the index of the target each platform is judged against;
    ``success_time_s`` (count,): when each met the set this episode (NaN: not yet; always
    NaN for a ``fraction`` set, whose success is `succeeded`).
    """

    def __init__(self, success_set: SuccessSet, count: int, dt: float):
        self.set = success_set
        # The progress terms toward a last target and toward a waypoint (`judged`).
        self.final_terms = success_set.final.judged()
        self.waypoint_terms = success_set.waypoint.judged()
        self.target = np.zeros(count, dtype=np.intp)
        self.success_time_s = np.full(count, np.nan)
        self._met = np.zeros(count, dtype=bool)  # success_time_s is set
        self._required = success_set.hold_steps(dt)
        self._in_a_row = np.zeros(count, dtype=np.intp)
        self._inside_steps = np.zeros(count, dtype=np.intp)
        self._none_passed = np.zeros(count, dtype=bool)  # what `step` returns without waypoints
        self._none_passed.flags.writeable = False

    def reset(self, index: np.ndarray) -> None:
        """Platforms `index` start an episode at their first target."""
        self.target[index] = 0
        self.success_time_s[index] = np.nan
        self._met[index] = False
        self._in_a_row[index] = 0
        self._inside_steps[index] = 0

    def step(
        self, errors: TaskErrors, time_s: np.ndarray, last: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Judge this step's `errors` (arrays (count,), each platform's against its own
        target) at times `time_s`; `last` is each course's last target index (None: every
        course has one target). Returns which platforms passed a waypoint, which were
        inside the final thresholds at their last target, and which met the set this
        step (bool (count,) each)."""
        at_waypoint = None if last is None else self.target < last
        if at_waypoint is not None and at_waypoint.any():
            passed = at_waypoint & errors.within(self.set.waypoint)
            self.target += passed
            inside = ~at_waypoint & errors.within(self.set.final)
        else:
            inside = errors.within(self.set.final)
            passed = self._none_passed
        if self.set.fraction is not None:
            self._inside_steps += inside
            return passed, inside, np.zeros_like(inside)
        if self._required > 1:
            self._in_a_row = np.where(inside, self._in_a_row + 1, 0)
            inside_long_enough = self._in_a_row >= self._required
        else:
            inside_long_enough = inside
        met = inside_long_enough & ~self._met
        if met.any():
            self._met |= met
            self.success_time_s[met] = time_s[met]
        return passed, inside, met

    def succeeded(self, steps: np.ndarray) -> np.ndarray:
        """Which platforms have met the set (bool (count,)) after `steps` (count,) judged
        steps this episode: its hold completed at the last target; a ``fraction`` set:
        the share of steps inside so far reaches the fraction."""
        fraction = self.set.fraction
        if fraction is not None:
            return (steps > 0) & (self._inside_steps >= fraction * steps)
        return self._met.copy()
