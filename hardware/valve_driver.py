"""What a lab's valve driver must do, as the emulator does it: `ValveDriver`.

A pure state machine on the monotonic clock (no threads, no I/O), fed by the driver's
link callbacks and stepped once per physics step:

- **Commands apply on receipt**, so pulses last as long as the commands are apart.
  Closing never waits; opening comes at most once per valve slot: a command that opens a
  valve less than a slot (less half a physics step) after the last command that opened
  one closes what it closes at once and opens the rest when that slot runs out. An e-stop
  or a deadman trip closes every valve at once.
- **Old commands are dropped** (and counted): one stamped no later than the newest
  accepted command, and one whose excess latency against the sender's clock
  (`hardware.link.clock.StampClock`: the time it waited in queues beyond the fastest command's)
  exceeds ``max_command_age_s`` or cannot be vouched for (a backlog released after a
  stall). A late command still closes what it closes; it opens nothing and does not feed
  the deadman.
- **Stops latch.** The e-stop (``estop(True)``) latches: no network message clears it, only
  `rearm_estop`, a local action on the driver (the operator's button; the emulator maps it
  to SIGUSR1). The deadman (no command for ``deadman_s`` once commands have flowed) latches
  too: only `rearm` (the controller's authenticated re-arm message, sent at each reset)
  clears it. After either, valves stay closed until a command stamped after the re-arm.
- **The heartbeat feeds a deadman of its own.** Once the controller's heartbeat (sent every
  control step) has flowed, its silence for ``deadman_s`` trips the deadman as the
  commands' does. Either stream's silence trips it, so a heartbeat can only stop the valves
  sooner, never keep them open; a controller that sends none is watched on its commands
  alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hardware.link.clock import StampClock


@dataclass
class DriverCounts:
    """What the driver received, dropped or did, since start."""

    commands: int = 0  # every valve command received, whatever became of it
    dropped_old_stamp: int = 0
    dropped_late: int = 0
    ignored_while_latched: int = 0
    deadman_trips: int = 0
    heartbeats: int = 0
    estops: int = 0
    rearms: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(vars(self))


@dataclass
class ValveDriver:
    """See the module docstring; times are integer nanoseconds of the monotonic clock,
    stamps of the sender's clock (``time.time_ns`` there)."""

    valve_count: int
    slot_s: float
    tolerance_s: float
    deadman_s: float
    max_command_age_s: float
    counts: DriverCounts = field(default_factory=DriverCounts)

    def __post_init__(self) -> None:
        self.closed = (False,) * self.valve_count
        self.applied = self.closed
        self.estop_latched = False
        self.deadman_latched = False
        self._pending: tuple[bool, ...] | None = None
        self._newest_stamp_ns = 0
        self._rearm_stamp_ns = 0
        self._last_command_ns: int | None = None
        self._last_heartbeat_ns: int | None = None
        self._slot_ns = int((self.slot_s - self.tolerance_s) * 1e9)  # a slot, as run out
        self._slot_started_ns: int | None = None  # when a command last opened a valve
        # Commands come once per slot: a sender clock step confirms on the second.
        self._clock = StampClock(confirm=2)

    @property
    def latched(self) -> bool:
        return self.estop_latched or self.deadman_latched

    def command(
        self, valves: tuple[bool, ...], stamp_ns: int, received_ns: int, arrival_epoch_ns: int
    ) -> None:
        """A valve command received at monotonic `received_ns` (this machine's epoch
        `arrival_epoch_ns`, for the stamp check)."""
        self.counts.commands += 1
        steps = self._clock.steps
        latency_s, vouched = self._clock.observe(stamp_ns, arrival_epoch_ns)
        if self._clock.steps != steps:  # the sender's clock stepped: move its old stamps along
            shift_ns = int(self._clock.last_step_s * 1e9)
            self._newest_stamp_ns -= shift_ns
            self._rearm_stamp_ns -= shift_ns
        if stamp_ns <= self._newest_stamp_ns:
            self.counts.dropped_old_stamp += 1
            return
        if not vouched or latency_s > self.max_command_age_s:
            self.counts.dropped_late += 1
            self._close_only(valves)  # a late command still closes (never opens)
            return
        if self.latched or stamp_ns <= self._rearm_stamp_ns:
            self.counts.ignored_while_latched += 1
            return
        self._newest_stamp_ns = stamp_ns
        self._last_command_ns = received_ns
        opens = any(v and not a for v, a in zip(valves, self.applied))
        if not opens:
            self.applied, self._pending = valves, None
        elif self._slot_run_out(received_ns):
            self._start_slot(valves, received_ns)
        else:
            self.applied = tuple(a and v for a, v in zip(self.applied, valves))  # close now
            self._pending = valves

    def heartbeat(self, received_ns: int) -> None:
        """The controller's heartbeat, received at monotonic `received_ns`: it starts (or
        feeds) the heartbeat's deadman; it opens nothing and clears no latch."""
        self.counts.heartbeats += 1
        if not self.latched:
            self._last_heartbeat_ns = received_ns

    def estop(self, engaged: bool) -> None:
        """An e-stop message: True latches (all closed now); False changes nothing."""
        if engaged and not self.estop_latched:
            self.counts.estops += 1
            self.estop_latched = True
            self._close()

    def rearm_estop(self) -> None:
        """The operator's local re-arm of the e-stop."""
        self.estop_latched = False

    def rearm(self, stamp_ns: int, received_ns: int) -> None:
        """The controller's re-arm (clears a deadman latch; not the e-stop), received at
        monotonic `received_ns`: valves stay closed until a command stamped after
        `stamp_ns`. The deadman waits for the next command, unless a valve is open (a
        command that overtook the re-arm): then it runs on from the re-arm."""
        self.counts.rearms += 1
        self.deadman_latched = False
        self._rearm_stamp_ns = max(self._rearm_stamp_ns, stamp_ns)
        self._last_command_ns = received_ns if any(self.applied) else None
        self._last_heartbeat_ns = None  # the heartbeat's deadman starts on its next beat

    def step(self, now_ns: int) -> tuple[bool, ...]:
        """The valves for the physics step that starts at monotonic `now_ns`."""
        silent = [
            last is not None and now_ns - last > self.deadman_s * 1e9
            for last in (self._last_command_ns, self._last_heartbeat_ns)
        ]
        if any(silent):
            if not self.deadman_latched:
                self.counts.deadman_trips += 1
            self.deadman_latched = True
            self._last_command_ns = self._last_heartbeat_ns = None
            self._close()
        if self._pending is not None and self._slot_run_out(now_ns):
            self._start_slot(self._pending, now_ns)
        return self.applied

    def _slot_run_out(self, now_ns: int) -> bool:
        started = self._slot_started_ns
        return started is None or now_ns - started >= self._slot_ns

    def _start_slot(self, valves: tuple[bool, ...], now_ns: int) -> None:
        self.applied = valves
        self._slot_started_ns = now_ns
        self._pending = None

    def _close_only(self, valves: tuple[bool, ...]) -> None:
        self.applied = tuple(a and v for a, v in zip(self.applied, valves))
        if self._pending is not None:
            self._pending = tuple(p and v for p, v in zip(self._pending, valves))

    def _close(self) -> None:
        self.applied = self.closed
        self._pending = None
