"""Valve timing limits: a slot's valve command made the nearest legal one.

A solenoid valve has a minimum on-time (to reach nominal thrust), a maximum on-time (at
nominal thrust) and a minimum off-time between firings: the platform file's
``thrusters.min_on_time_s``, ``max_on_time_s`` and ``min_off_time_s``, whole numbers of
valve slots (`ff_gym.params`). Valves open and close only at slot starts, so the rule is
applied there, per valve, on what the valve did in the slots before (`legal_valves`):

- ``min_on_time``: a valve commanded closed before it has been open for the minimum
  on-time stays open;
- ``max_on_time``: a valve commanded open when it has been open for the maximum on-time is
  closed;
- ``min_off_time``: a valve commanded open before it has been closed for the minimum
  off-time stays closed.

Every other command is applied as given. `ValveTimer` keeps the valves' history for N
platforms at once and counts the changes of each rule; the pymunk plant holds one for
one platform (`ff_gym.physics.ValveBank`), the batched simulator one for all
(`ff_gym.vector.physics.BatchedValves`).

A policy that plans around the limits (so that the plant changes nothing) asks the same
rule which valves it leaves free at the next slot (`slot_bounds`: each valve must open,
may open, or neither) and keeps its own timer of what it sent: `PlannedValves` for one
platform (the modulators of `baselines.control.modulator`, the agent policy), a
`ValveTimer` for many (`ff_gym.vector.learning`).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ff_gym.params import PlatformParams

RULES = ("min_on_time", "max_on_time", "min_off_time")  # the order of every count below


@dataclass(frozen=True)
class TimingSlots:
    """The limits in valve slots; ``max_on`` None: no maximum on-time. A minimum of one
    slot is no limit (a valve holds every command for a whole slot)."""

    min_on: int = 1
    max_on: int | None = None
    min_off: int = 1

    @classmethod
    def of(cls, params: PlatformParams) -> TimingSlots | None:
        """The limits of a platform file in its valve slots; None where it gives none."""
        limits = params.thrusters.timing_limits_s
        if not limits:
            return None
        slots = {name: round(value * params.rates.valve_hz) for name, value in limits.items()}
        return cls(
            slots.get("min_on_time_s", 1),
            slots.get("max_on_time_s"),
            slots.get("min_off_time_s", 1),
        )


def legal_valves(
    commanded: np.ndarray, was_open: np.ndarray, run_slots: np.ndarray, limits: TimingSlots
) -> tuple[np.ndarray, np.ndarray]:
    """The nearest legal valve states (bool, the shape of `commanded`) for a slot that
    starts now, and which valves each rule changed (bool (3, *shape), in `RULES` order).

    `was_open` is each valve's state in the slot before, `run_slots` how many slots it had
    been in that state (ints >= 1)."""
    held_open = was_open & ~commanded & (run_slots < limits.min_on)
    cut = was_open & commanded
    if limits.max_on is None:
        cut = np.zeros_like(cut)
    else:
        cut &= run_slots >= limits.max_on
    held_closed = ~was_open & commanded & (run_slots < limits.min_off)
    applied = (commanded | held_open) & ~(cut | held_closed)
    return applied, np.stack((held_open, cut, held_closed))


def slot_bounds(
    was_open: np.ndarray, run_slots: np.ndarray, limits: TimingSlots
) -> tuple[np.ndarray, np.ndarray]:
    """Which valves the rule fixes at a slot that starts now (arguments as `legal_valves`'):
    ``(must_open, may_open)``, bool of `was_open`'s shape. A valve in `must_open` opens
    whatever is commanded, one outside `may_open` stays closed; every command with
    ``must_open <= valves <= may_open`` is legal and applied as given."""
    must_open, _ = legal_valves(np.zeros_like(was_open), was_open, run_slots, limits)
    may_open, _ = legal_valves(np.ones_like(was_open), was_open, run_slots, limits)
    return must_open, may_open


class ValveTimer:
    """The rule's state for `count` platforms of `valves` valves each: every valve's state
    in the last slot and how many slots it has been in it; changes counted per rule, at
    this step (``step_changes``: `latch` or `hold` sets them) and since each platform's
    reset (``episode_changes``), int (count, 3) in `RULES` order."""

    def __init__(self, limits: TimingSlots, count: int, valves: int):
        self.limits = limits
        self.open = np.zeros((count, valves), dtype=bool)
        self.run_slots = np.zeros((count, valves), dtype=np.int64)
        self.step_changes = np.zeros((count, len(RULES)), dtype=np.int64)
        self.episode_changes = np.zeros((count, len(RULES)), dtype=np.int64)
        self.reset(np.arange(count))

    def reset(self, index: np.ndarray) -> None:
        """Platforms `index` start with every valve closed long enough to open."""
        self.open[index] = False
        self.run_slots[index] = self.limits.min_off
        self.step_changes[index] = 0
        self.episode_changes[index] = 0

    def latch(self, latch: np.ndarray, commanded: np.ndarray) -> np.ndarray:
        """Platforms where `latch` (bool (count,)) is True start a slot with `commanded`
        (bool (count, n)): returns every platform's valves (the others' as they were) and
        counts the changes (zero for the others)."""
        applied, changed = legal_valves(commanded, self.open, self.run_slots, self.limits)
        latched = latch[:, None]
        applied = np.where(latched, applied, self.open)
        run = np.where(applied == self.open, self.run_slots + 1, 1)
        self.run_slots = np.where(latched, run, self.run_slots)
        self.open = applied
        self.step_changes = changed.sum(axis=2).T * latched
        self.episode_changes += self.step_changes
        return applied

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """`slot_bounds` of every platform's valves (count, n) at its next slot start."""
        return slot_bounds(self.open, self.run_slots, self.limits)

    def hold(self) -> None:
        """A step that starts no slot: no changes."""
        self.step_changes[:] = 0

    def close(self, index: np.ndarray) -> None:
        """Platforms `index` close every valve now, whatever the limits (a fail-safe stop),
        as if at a slot start."""
        self.run_slots[index] = np.where(self.open[index], 1, self.run_slots[index] + 1)
        self.open[index] = False

    def info(self, row: int | None = None) -> dict[str, dict[str, np.ndarray | int]]:
        """The ``info`` entries: ``valve_timing`` (valves each rule changed at this step)
        and ``valve_timing_episode`` (since reset), {rule: count}; of platform `row` as
        ints, or of every platform as arrays (count,)."""
        step, episode = self.step_changes, self.episode_changes
        if row is not None:
            step, episode = step[row].tolist(), episode[row].tolist()
        else:
            step, episode = step.T.copy(), episode.T.copy()
        return {
            "valve_timing": dict(zip(RULES, step)),
            "valve_timing_episode": dict(zip(RULES, episode)),
        }


_ONE = np.ones(1, dtype=bool)  # a ValveTimer of one platform: it latches


class PlannedValves:
    """One platform's valves as a policy sends them under the limits: at each slot start,
    `bounds` says which valves the rule fixes, `latch` makes the command legal and keeps
    it as the plant keeps what it applies, so that the legal valves sent are the ones the
    plant opens (both start closed at reset). A policy that sends other valves than it
    latched (or a plant that stopped) is no longer in step with the plant."""

    def __init__(self, limits: TimingSlots, valves: int):
        self._timer = ValveTimer(limits, 1, valves)

    @classmethod
    def of(cls, params: PlatformParams) -> PlannedValves | None:
        """The planner of a platform file's valves; None where the file gives no limits
        (a policy then sends its commands as they are)."""
        limits = TimingSlots.of(params)
        return None if limits is None else cls(limits, params.thrusters.count)

    def reset(self) -> None:
        """Every valve closed long enough to open (the plant's state at reset)."""
        self._timer.reset(np.arange(1))

    def continue_from(self, applied: ValveTimer) -> None:
        """Go on from `applied`, the state of the valves as they were applied so far (a
        policy taking over from another), instead of closed valves."""
        self._timer = copy.deepcopy(applied)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(must_open, may_open)``, bool (n,), at the slot that starts next (`slot_bounds`)."""
        must_open, may_open = self._timer.bounds()
        return must_open[0], may_open[0]

    def latch(self, valves: Sequence[bool]) -> tuple[bool, ...]:
        """The legal valves nearest `valves` for the slot that starts now (`legal_valves`),
        kept as this slot's."""
        return tuple(self._timer.latch(_ONE, np.array([valves], dtype=bool))[0].tolist())
