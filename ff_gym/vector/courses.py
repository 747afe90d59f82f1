"""The courses of N platforms as arrays: targets, keep-out discs, references in time.

`BatchedCourses` holds, for N platforms at once, what each platform's
`ff_gym.tasks.Course` holds (the courses themselves are kept too, for the task's
``extra_observation``): the targets (count, m, 7), padded to the longest course, with
each one's last index (`last`); the keep-out discs (count, k, 3), padded with discs at
infinity (no clearance is ever measured to one); each course's time limit; and the
references in time (a tracking task's given one, a velocity task's drawn ones) as their
samples (count, samples, 7) on one time grid that the whole batch shares. `reference_at`
evaluates them at each platform's own time as `ff_gym.tasks.ReferenceTrajectory` evaluates
one: positions and yaw the cubic Hermite through the samples with their velocities as
slopes, the velocities its derivative, the wheel speed linear; before the start the first
sample, after the end the last pose held at rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ff_gym.model import STATE_DIM
from ff_gym.tasks import Course

FAR_DISC = (math.inf, math.inf, 0.0)  # a padding disc: infinitely far, so never touched


class BatchedCourses:
    """The courses of `count` platforms (see the module docstring); `set` gives platforms
    new ones. Every array's first axis is the platform."""

    def __init__(self, count: int, body_radius_m: float):
        self.count = count
        self.body_radius_m = body_radius_m
        self.courses: list[Course | None] = [None] * count
        self.targets = np.zeros((count, 1, STATE_DIM))
        self.last = np.zeros(count, dtype=np.intp)  # index of each course's last target
        self.discs = np.zeros((count, 0, 3))
        self.time_limit_s = np.full(count, math.inf)
        self.timed = np.zeros(count, dtype=bool)  # the course follows a reference in time
        self.times_s: np.ndarray | None = None  # the batch's reference time grid
        self._samples = np.zeros((count, 0, STATE_DIM))  # each reference's samples
        self._held = np.zeros((count, STATE_DIM))  # each reference's last pose, at rest
        self._rows = np.arange(count)

    def set(self, index: np.ndarray, courses: Sequence[Course]) -> None:
        """Platforms `index` get `courses` (one each); ValueError if a reference in time is
        not on the batch's time grid (the first one's)."""
        longest = max(len(course.targets) for course in courses)
        if longest > self.targets.shape[1]:
            self.targets = _padded(self.targets, longest, 0.0)
        most = max(len(course.discs) for course in courses)
        if most > self.discs.shape[1]:
            self.discs = _padded(self.discs, most, FAR_DISC)
        for row, course in zip(index.tolist(), courses):
            count = len(course.targets)
            self.courses[row] = course
            self.targets[row, :count] = course.targets
            self.last[row] = count - 1
            self.discs[row] = FAR_DISC
            self.discs[row, : len(course.discs)] = course.discs
            self.time_limit_s[row] = course.time_limit_s
            self.timed[row] = course.reference is not None
            if course.reference is not None:
                self._set_reference(row, course.reference.times_s, course.reference.states)

    def _set_reference(self, row: int, times_s: np.ndarray, states: np.ndarray) -> None:
        if self.times_s is None:
            self.times_s = times_s.copy()
            self._samples = np.zeros((self.count, len(times_s), STATE_DIM))
        elif not np.array_equal(times_s, self.times_s):
            raise ValueError(
                "the batched simulator needs every reference of a batch on one time grid; "
                f"this one has {len(times_s)} samples over {times_s[-1]:g} s, the batch's "
                f"{len(self.times_s)} over {self.times_s[-1]:g} s"
            )
        self._samples[row] = states
        self._held[row] = (*states[-1, :3], 0.0, 0.0, 0.0, states[-1, 6])

    def targets_at(self, target: np.ndarray) -> np.ndarray:
        """Each platform's target of index `target` (count,): states (count, 7)."""
        return self.targets[self._rows, target]

    def reference_at(self, time_s: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """The references in time of platforms `rows` (default all) at their own times
        `time_s` (s, one each): states (len(rows), 7); a platform without one gets zeros."""
        rows = self._rows if rows is None else rows
        times = self.times_s
        if times is None:
            return np.zeros((len(rows), STATE_DIM))
        k = np.searchsorted(times, time_s, side="right") - 1
        np.clip(k, 0, len(times) - 2, out=k)
        start = times[k]
        h = times[k + 1] - start
        s = (time_s - start) / h
        a, b = self._samples[rows, k], self._samples[rows, k + 1]
        s2 = s * s
        s3 = s2 * s
        pose = (
            (2 * s3 - 3 * s2 + 1)[:, None] * a[:, :3]
            + ((s3 - 2 * s2 + s) * h)[:, None] * a[:, 3:6]
            + (-2 * s3 + 3 * s2)[:, None] * b[:, :3]
            + ((s3 - s2) * h)[:, None] * b[:, 3:6]
        )
        velocity = (
            ((6 * s2 - 6 * s) / h)[:, None] * a[:, :3]
            + (3 * s2 - 4 * s + 1)[:, None] * a[:, 3:6]
            + ((-6 * s2 + 6 * s) / h)[:, None] * b[:, :3]
            + (3 * s2 - 2 * s)[:, None] * b[:, 3:6]
        )
        wheel = a[:, 6] + s * (b[:, 6] - a[:, 6])
        reference = np.concatenate((pose, velocity, wheel[:, None]), axis=1)
        ended = time_s >= times[-1]
        if ended.any():
            reference[ended] = self._held[rows[ended]]
        started = time_s <= 0.0
        if started.any():
            reference[started] = self._samples[rows[started], 0]
        return reference

    def clearance_m(self, x: np.ndarray, y: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Smallest distance (m) between the rim of platforms `rows` (default all) at (x, y)
        and their own discs, as `ff_gym.tasks.disc_clearance_m`; inf without discs."""
        discs = self.discs if rows is None else self.discs[rows]
        if not discs.shape[1]:
            return np.full(len(x), math.inf)
        dx = x[:, None] - discs[..., 0]
        dy = y[:, None] - discs[..., 1]
        return (np.hypot(dx, dy) - discs[..., 2] - self.body_radius_m).min(axis=1)


def _padded(array: np.ndarray, size: int, fill: float | tuple[float, ...]) -> np.ndarray:
    """`array` (count, m, d) grown along its second axis to `size`, the new rows `fill`."""
    count, m, d = array.shape
    grown = np.empty((count, size, d))
    grown[:, :m] = array
    grown[:, m:] = fill
    return grown
