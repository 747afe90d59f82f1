"""The clock between a sender's stamps and this process: offset, excess latency, steps.

A message's stamp is the sender's clock; its arrival is this process's. Their difference
is the clocks' offset plus the message's delay. `StampClock` takes the smallest
difference over the last `window` messages as the offset (the fastest message's delay is
the floor), so each message's excess latency (its delay beyond the fastest) needs no
agreement between the clocks. A step of either clock (an NTP step, a clock set by hand)
shifts every later difference at once: a shift seen on `confirm` messages in a row
(alike within `tolerance_s`) is taken as a step, counted, and the offset is re-anchored;
messages off the offset that do not (yet) confirm a step are not vouched for (the receiver
drops them), so a step blinds the receiver for `confirm` messages only, and neither a
spoofed stamp nor a backlog (messages that waited, arriving together with spread stamps)
passes as fresh. Staleness itself is measured on the monotonic clock, which no step moves.
"""

from __future__ import annotations

from collections import deque


class StampClock:
    """Offset (ns) of a sender's stamps against this process's clock, from arrivals."""

    def __init__(
        self,
        ahead_s: float = 0.05,
        step_s: float = 0.5,
        window: int = 100,
        confirm: int = 3,
        tolerance_s: float = 0.008,
    ):
        self._differences: deque[int] = deque(maxlen=window)
        self._ahead_ns = int(ahead_s * 1e9)
        self._step_ns = int(step_s * 1e9)
        self._tolerance_ns = int(tolerance_s * 1e9)
        self._confirm = confirm
        self._suspect: list[int] = []
        self.offset_ns: int | None = None
        self.steps = 0
        self.last_step_s = 0.0

    def observe(self, stamp_ns: int, arrival_ns: int) -> tuple[float, bool]:
        """The message's excess latency (s; negative: stamped ahead of the fastest) and
        whether it is vouched for. It is not when it is stamped more than `ahead_s` ahead
        of the offset or more than `step_s` behind it, unless it is the `confirm`-th such
        message in a row shifted alike (then the clock stepped: counted, re-anchored). Such
        messages do not move the offset, so a spoofed stamp cannot shift it, and a backlog
        (messages that waited, arriving together with spread stamps) never confirms."""
        difference = arrival_ns - stamp_ns
        offset = self.offset_ns
        if offset is not None and not -self._ahead_ns <= difference - offset <= self._step_ns:
            self._suspect.append(difference)
            if max(self._suspect) - min(self._suspect) > self._tolerance_ns:
                self._suspect = [difference]
            if len(self._suspect) < self._confirm:
                return (difference - offset) / 1e9, False
            self.steps += 1
            self.last_step_s = (min(self._suspect) - offset) / 1e9
            self._differences.clear()
            self._differences.extend(self._suspect)
            self._suspect = []
        else:
            self._suspect = []
            self._differences.append(difference)
        self.offset_ns = min(self._differences)
        return (difference - self.offset_ns) / 1e9, True

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-ready: the offset (s), the steps seen and the last one's size (s)."""
        offset = None if self.offset_ns is None else self.offset_ns / 1e9
        return {
            "clock_offset_s": offset,
            "clock_steps": self.steps,
            "last_clock_step_s": self.last_step_s,
        }
