"""The courses of N platforms as arrays: targets, keep-out discs, references in time.

`BatchedCourses` holds, for N platforms at once, what each platform's
`ff_gym.tasks.Course` holds (the courses themselves are kept too, for the task's
``extra_observation``): the targets (count, m, 7), padded to the longest course, with
each one's last index (`last`); the keep-out discs as x, y and radius (3, k, count), padded
with discs at infinity (no clearance is ever measured to one); each course's time limit;
and the references in time (a tracking task's given one, a velocity task's drawn ones) as
their samples, on one time grid that the whole batch shares. `reference_at` evaluates them
at each platform's own time as `ff_gym.tasks.ReferenceTrajectory` evaluates one, in the
same arithmetic (so to the bit): positions and yaw the cubic Hermite through the samples
with their velocities as slopes, the velocities its derivative, the wheel speed linear;
before the start the first sample, after the end the last pose held at rest. The discs
and the samples lie platform last, the layout that their per-step arithmetic is quickest on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ff_gym.geometry import hermite_slope, hermite_value
from ff_gym.model import STATE_DIM
from ff_gym.tasks import Course, disc_clearance_m

FAR_DISC = (math.inf, math.inf, 0.0)  # a padding disc: infinitely far, so never touched


class BatchedCourses:
    """The courses of `count` platforms (see the module docstring); `set` gives platforms
    new ones."""

    def __init__(self, count: int, body_radius_m: float):
        self.count = count
        self.body_radius_m = body_radius_m
        self.courses: list[Course | None] = [None] * count
        self.targets = np.zeros((count, 1, STATE_DIM))
        self.last = np.zeros(count, dtype=np.intp)  # index of each course's last target
        self.discs = np.zeros((3, 0, count))  # x, y, radius (m) of each slot's disc
        self.time_limit_s = np.full(count, math.inf)
        self.timed = np.zeros(count, dtype=bool)  # the course follows a reference in time
        self.any_timed = False
        self.times_s: np.ndarray | None = None  # the batch's reference time grid
        self._samples = np.zeros((STATE_DIM, 0))  # each state's samples, platform by platform
        self._first = np.zeros((count, STATE_DIM))  # each reference's first sample
        self._held = np.zeros((count, STATE_DIM))  # each reference's last pose, at rest
        self._rows = np.arange(count)

    def set(self, index: np.ndarray, courses: Sequence[Course]) -> None:
        """Platforms `index` get `courses` (one each); ValueError if a reference in time is
        not on the batch's time grid (the first one's)."""
        more = max(len(course.targets) for course in courses) - self.targets.shape[1]
        if more > 0:
            padding = np.zeros((self.count, more, STATE_DIM))
            self.targets = np.concatenate((self.targets, padding), axis=1)
        more = max(len(course.discs) for course in courses) - self.discs.shape[1]
        if more > 0:
            padding = np.broadcast_to(np.reshape(FAR_DISC, (3, 1, 1)), (3, more, self.count))
            self.discs = np.concatenate((self.discs, padding), axis=1)
        for row, course in zip(index.tolist(), courses):
            count = len(course.targets)
            self.courses[row] = course
            self.targets[row, :count] = course.targets
            self.last[row] = count - 1
            if self.discs.shape[1]:  # a course of fewer discs than the widest: padded
                self.discs[:, :, row] = np.reshape(FAR_DISC, (3, 1))
                self.discs[:, : len(course.discs), row] = course.discs.T
            self.time_limit_s[row] = course.time_limit_s
            self.timed[row] = course.reference is not None
            if course.reference is not None:
                self._set_reference(row, course.reference.times_s, course.reference.states)
        self.any_timed = bool(self.timed.any())

    @property
    def waypoints(self) -> bool:
        """Whether a course of the batch has targets before its last (padded width > 1)."""
        return self.targets.shape[1] > 1

    def _set_reference(self, row: int, times_s: np.ndarray, states: np.ndarray) -> None:
        samples = len(times_s)
        if self.times_s is None:
            self.times_s = times_s.copy()
            self._samples = np.zeros((STATE_DIM, self.count * samples))
        elif not np.array_equal(times_s, self.times_s):
            raise ValueError(
                "the batched simulator needs every reference of a batch on one time grid; "
                f"this one has {len(times_s)} samples over {times_s[-1]:g} s, the batch's "
                f"{len(self.times_s)} over {self.times_s[-1]:g} s"
            )
        self._samples[:, row * samples : (row + 1) * samples] = states.T
        self._first[row] = states[0]
        self._held[row] = (*states[-1, :3], 0.0, 0.0, 0.0, states[-1, 6])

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
        at = rows * len(times) + k
        a = np.take(self._samples, at, axis=1)  # (7, n): each state at its knot k
        b = np.take(self._samples, at + 1, axis=1)  # and at knot k + 1
        reference = np.empty((STATE_DIM, len(rows)))
        reference[:3] = hermite_value(a[:3], a[3:6], b[:3], b[3:6], s, h)
        reference[3:6] = hermite_slope(a[:3], a[3:6], b[:3], b[3:6], s, h)
        reference[6] = a[6] + s * (b[6] - a[6])
        reference = reference.T
        ended = time_s >= times[-1]
        if ended.any():
            reference[ended] = self._held[rows[ended]]
        started = time_s <= 0.0
        if started.any():
            reference[started] = self._first[rows[started]]
        return reference

    def clearance_m(
        self, x: np.ndarray, y: np.ndarray, rows: np.ndarray | None = None
    ) -> np.ndarray:
        """Smallest distance (m) between the rim of platforms `rows` (default all) at (x, y)
        and their own discs, as `ff_gym.tasks.disc_clearance_m`; inf without discs."""
        discs = self.discs if rows is None else self.discs[..., rows]
        return disc_clearance_m(x, y, discs, self.body_radius_m)
