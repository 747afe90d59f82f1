"""The link plant: the real platform (or the emulator) behind the lab's ROS 2 link.

`LinkPlant` is the `ff_gym.plant.Plant` that `hardware.env.HardwareFloatingPlatformEnv`
steps. It has no true state (the env estimates it) and cannot place the platform:

- **Reset** closes the valves, re-arms the valve driver (clears its deadman latch, never
  its e-stop: `hardware.valve_driver`), refuses to start on stale or missing data, checks the
  platform is within ``start_tolerance`` of the start (or, with ``wait_for_operator``,
  waits for the operator to place it, as in the paper), and spins the wheel to its start
  speed. It freezes the objects that exist out of the garbage collector until `close`
  (`gc.freeze`), so that no full collection stalls the real-time steps, after a collection
  that returns the C heap's free pages to the system (glibc's ``malloc_trim``). No reset
  option of its own: floors, platform variations and disturbances belong to the
  simulation, and a task's push is the operator's.
- **Step** runs on absolute deadlines at the physics rate: it sleeps until its deadline,
  sends the wheel torque (every step), the valve command (at slot starts) and a heartbeat,
  and returns the newest accepted measurement. ``extra`` (the env's ``info``) has
  ``loop`` (jitter: wake minus deadline, s; overrun; the pose's age, s, and the bound it
  is held to, ``measurement_age_bound_s``; totals), ``link``
  (per topic: accepted and dropped samples, the sender's clock offset and its steps;
  ``sent``: the valve commands and heartbeats sent since the plant opened) and ``dry_run``.
  Times and ages are on the monotonic clock.
- **Safety.** `stop` closes the valves and zeroes the torque at once and latches until the
  next reset. No action goes out that was computed on a pose older than its bound
  (`pose_age_bound_s`) or after a step woke more than ``max_loop_overrun_s`` late (a
  stalled controller): the step sends all-closed instead and ends the episode with that
  reason; a newest pose past the bound ends it too. The bound follows the platform file:
  without an IMU a pose is stale (``stale_measurement``) when older than the
  ``[sensors.pose]`` sample interval plus its latency plus ``max_measurement_age_s``
  (`pose_stale_s`; ``max_measurement_age_s`` alone without the table); with an IMU a
  missing pose is a gap the estimator dead-reckons through, up to ``max_pose_gap_s``
  (then ``pose_gap``; a ``max_pose_gap_s`` below `pose_stale_s` is refused, ParameterError,
  before the link opens). Reset always waits for a pose within `pose_stale_s`. The wheel
  state (every physics step) is stale (``stale_wheel_state``) when older than a step plus
  ``max_measurement_age_s``, pose gap or not. Valves close on
  `close`, on SIGINT and SIGTERM (the handler closes them, then raises KeyboardInterrupt /
  SystemExit in the main thread so that ``finally`` blocks and `close` run), and at exit.
  `safety_stop` ends an episode when the state leaves the geofence (the floor shrunk by
  ``stopping_distance_m``), the speed exceeds ``max_speed_m_s`` or the valves' open time
  exceeds ``propellant_budget_valve_s``. ``dry_run`` never opens a valve (the wheel still
  gets its torque).
- **Input checks.** Samples the link drops (wrong type hash, bad attachment, malformed
  CDR, duplicates, reordering) and those this plant drops (NaN or infinite values, stamps
  it cannot vouch for or ahead of the sender's clock by more than ``max_future_stamp_s``,
  stamps older than the newest; see `_Latest`) are counted and never reach the
  measurement.
- **IMU.** With the platform file's ``[sensors.imu]`` it reads ``topics.imu``
  (``sensor_msgs/msg/Imu``: `hardware.link.messages.imu_reading`) with the same checks,
  and a failed IMU check ends the episode as a fault (``info["safety_stop"]``) naming
  it: a non-finite value (``imu_non_finite``), a stamp not after the previous sample's
  (``imu_stamp``), the gyro at its range (``imu_range``: saturated), or the newest
  sample older than the file's sample interval plus ``max_measurement_age_s``
  (``stale_imu``). Reset waits for an IMU sample too and refuses to start when the gyro
  reads more than its turn-on bias bound plus six standard deviations of its white noise
  per sample (`imu_rest_bound`): the reset presumes the platform at rest, as its start
  check does, so more is a faulty gyro (or a platform still turning). `sensor_readout`
  gives the simulated plant's `ff_gym.plant.SensorReadout` (``observe_sensors``) on this
  loop's own grid of physics steps, as an estimator that integrates the samples
  expects: at every k-th step since reset (k: physics steps per IMU sample) the newest
  IMU sample, aged the file's latency (the constant delay a receiver cannot tell apart
  from the clocks' offset), at the steps between it ages by a step each; a sample that
  did not arrive in time for its step is the previous one again (counted as ``held``
  in ``info["link"]["imu"]``), and of two that arrived within one step only the newer
  is seen: `ff_gym.inertial_estimation.InertialEstimator.step` integrates one sample per
  IMU step, the one whose interval ended there (age 0), so a late sample queued for the
  next step would be misdated by a step, and every later one with it. The pose's age is
  the steps since the step that first saw it plus the file's pose latency, rounded up to
  an IMU sample's step (its capture is taken at one).
- **Scene.** On a task with other bodies (the docking tasks: the env gives their draw as
  the reset option ``bodies``, which this plant cannot place, so it only reads them) it
  needs the link config's ``[scene]`` topics (ValueError in one line without them) and
  gives each step's ``extra`` what the simulated plant gives: ``measured_bodies`` (each
  body's pose, x, y, yaw, from its ``[scene.bodies]`` topic, checked as the platform's
  pose, `_Latest`), ``measured_bodies_fresh``, ``dockings`` (the latch's first true: a
  captured `ff_gym.scene.DockingEvent` with the body nearest the platform, its geometry
  unmeasured, NaN) and ``contacts`` (the contact sensor's first true: a
  `ff_gym.scene.ContactEvent` without ports, likewise). A contact ends the episode as a
  fault (``contact: ...``: valves closed); so does a body's pose older than
  `pose_age_bound_s`, or a latch or contact sample older than a physics step plus
  ``max_measurement_age_s`` (``stale_scene``). Reset waits for them too and refuses to
  start while either Bool reads true. Without such a task the ``[scene]`` topics are
  logged and nothing else.
- **Logs.** With ``log_path``, every message out, every accepted message in (dropped ones
  on ``<topic>/dropped``), the valve driver's state (``valve_state``, for replay and
  identification) and the loop timing go to an MCAP file (ROS 2 encoding, opens in
  Foxglove), all on the wall clock, complete after `close` or SIGTERM.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import gc
import math
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ff_gym.disturbances import Disturbance
from ff_gym.geometry import wrap_angle
from ff_gym.imu import channel_constants
from ff_gym.params import ParameterError, PlatformParams
from ff_gym.plant import PlantStep, SensorReadout, StartSpec, State
from ff_gym.scene import ContactEvent, DockingEvent
from ff_gym.tasks.docking import port_of
from hardware.at_exit import close_at_exit, forget_at_exit
from hardware.link import messages
from hardware.link.clock import StampClock
from hardware.link.config import LinkConfig, SafetySettings, SceneTopics
from hardware.link.transport import Received, open_link
from hardware.logs.mcap_log import McapLog

SEMANTIC_DROPS = ("non_finite", "unverified_stamp", "future_stamp", "old_stamp")
Measurement = tuple[float, float, float, float]


class SafetyStopError(RuntimeError):
    """The platform cannot be started safely (reset refuses), with the reason."""


class _Latest:
    """The newest accepted measurement of one topic, written by the link's thread.

    A sample is dropped (counted by reason) when a value is not finite, its stamp lies
    ahead of the sender's clock by more than ``max_future_s`` or too far behind it to be
    vouched for (`hardware.link.clock.StampClock`), or it is stamped no later than the newest
    (ordered anew after a clock step). An accepted sample was taken, on this process's monotonic
    clock, at its arrival minus the excess latency it arrived with: its age needs no
    agreement between the clocks, and no clock step moves it.
    """

    def __init__(self, max_future_s: float) -> None:
        self.lock = threading.Lock()
        self.clock = StampClock(ahead_s=max_future_s)
        self.values: tuple[float, ...] | None = None
        self.stamp_ns = 0
        self.taken_ns = 0  # monotonic
        self.count = 0
        self.dropped = dict.fromkeys(SEMANTIC_DROPS, 0)

    def offer(self, received: Received, values: tuple[float, ...], stamp_ns: int) -> str | None:
        """Take the sample if it passes (see the class docstring): None, or the reason
        (one of `SEMANTIC_DROPS`) it was dropped for."""
        with self.lock:
            steps = self.clock.steps
            latency_s, vouched = self.clock.observe(stamp_ns, received.received_ns)
            if self.clock.steps != steps:
                self.stamp_ns = 0  # the sender's clock stepped: its stamps order anew
            if not all(map(math.isfinite, values)):
                reason = "non_finite"
            elif not vouched:
                reason = "future_stamp" if latency_s < 0 else "unverified_stamp"
            elif stamp_ns <= self.stamp_ns:
                reason = "old_stamp"
            else:
                self.values, self.stamp_ns = values, stamp_ns
                self.taken_ns = received.received_monotonic_ns - int(max(latency_s, 0.0) * 1e9)
                self.count += 1
                return None
            self.dropped[reason] += 1
            return reason

    def refuse(self, reason: str) -> str:
        """Count a sample dropped before `offer` for `reason` (of `SEMANTIC_DROPS`)."""
        with self.lock:
            self.dropped[reason] += 1
        return reason

    def read(self) -> tuple[tuple[float, ...] | None, int, int]:
        """The values, when they were taken (monotonic ns) and how many were accepted."""
        with self.lock:
            return self.values, self.taken_ns, self.count

    def age_s(self) -> float:
        """How long ago (s, monotonic) the newest sample was taken; inf before any."""
        values, taken_ns, _ = self.read()
        return math.inf if values is None else (time.monotonic_ns() - taken_ns) / 1e9

    def stats(self) -> dict[str, float | int | None]:
        with self.lock:
            return {
                **{f"dropped_{k}": v for k, v in self.dropped.items()},
                **self.clock.as_dict(),
            }


class _Scene:
    """The other bodies over the link (the link config's ``[scene]``): each body's pose,
    the docking latch and the contact sensor, each a `_Latest` (the platform pose's checks;
    a Bool's stamp is its attachment's source time stamp). With `on` (an episode of a task
    with other bodies) `extra` gives a step's entries as the simulated plant's
    (`ff_gym.simulated_plant`) and `fault` its faults; see the module docstring."""

    def __init__(self, topics: SceneTopics, future_s: float, platform: PlatformParams) -> None:
        self.topics = topics
        self.bodies = {name: _Latest(future_s) for name in topics.bodies}
        self.latch = _Latest(future_s)
        self.contact = _Latest(future_s)
        self.stats: dict[str, Any] = {}  # the link's counts of each topic, by name
        probe = port_of(platform.body, "probe")
        self._probe = platform.name if probe is None else f"{platform.name}/{probe.name}"
        self._platform = platform.name
        self.on = False
        self._counts: dict[str, int] = {}
        self._latched = self._touched = False
        self._events: tuple[list[dict[str, Any]], list[dict[str, Any]]] = ([], [])

    def signals(self) -> dict[str, _Latest]:
        """The latch and the contact sensor, by their ``[scene]`` key."""
        return {"latch": self.latch, "contact": self.contact}

    def stale(self, pose_bound_s: float, signal_bound_s: float) -> list[str]:
        """The topics whose newest sample is older than its bound (s; none yet: stale)."""
        return [
            topic
            for topic, age_s, bound_s in self._ages(pose_bound_s, signal_bound_s)
            if age_s > bound_s
        ]

    def silent(self) -> list[str]:
        """The topics nothing was received on yet."""
        return [topic for topic, age_s, _ in self._ages(0.0, 0.0) if age_s == math.inf]

    def _ages(self, pose_bound_s: float, signal_bound_s: float) -> list[tuple[str, float, float]]:
        """Each topic, its newest sample's age (s; inf before any) and its bound."""
        ages = [
            (topic, self.bodies[name].age_s(), pose_bound_s)
            for name, topic in self.topics.bodies.items()
        ]
        for name, latest in self.signals().items():
            ages.append((getattr(self.topics, name), latest.age_s(), signal_bound_s))
        return ages

    def start(self) -> None:
        """A new episode from the newest samples; SafetyStopError if latched or touching."""
        for name, latest in self.signals().items():
            if latest.read()[0][0]:
                raise SafetyStopError(
                    f"the docking {name} ({getattr(self.topics, name)}) reads true at reset: "
                    "open the latch and part the bodies before an episode"
                )
        self._counts = {name: latest.read()[2] for name, latest in self.bodies.items()}
        self._latched = self._touched = False

    def observe(self, time_s: float, platform_xy: tuple[float, float]) -> None:
        """This step's latch and contact events (each once, on its sensor's first true): a
        `DockingEvent` (captured; its geometry unmeasured, NaN) with the body nearest the
        platform, a `ContactEvent` (no ports; where and how hard unmeasured) likewise."""
        nan = math.nan
        dockings: list[dict[str, Any]] = []
        contacts: list[dict[str, Any]] = []
        if self.latch.read()[0][0] and not self._latched:
            self._latched = True
            event = DockingEvent(
                time_s, self._probe, self._nearest(platform_xy), nan, nan, nan, nan, True
            )
            dockings.append(event.as_dict())
        if self.contact.read()[0][0] and not self._touched:
            self._touched = True
            bodies = (self._platform, self._nearest(platform_xy))
            contact = ContactEvent(time_s, bodies, (nan, nan), (nan, nan), nan, nan)
            contacts.append(contact.as_dict())
        self._events = (dockings, contacts)

    def _nearest(self, platform_xy: tuple[float, float]) -> str:
        """The body whose measured centre is nearest the platform's."""
        poses = {name: latest.read()[0] for name, latest in self.bodies.items()}
        return min(poses, key=lambda n: math.dist(poses[n][:2], platform_xy))

    def extra(self) -> dict[str, Any]:
        """``measured_bodies``, ``measured_bodies_fresh``, ``dockings``, ``contacts``."""
        measured, fresh = {}, {}
        for name, latest in self.bodies.items():
            values, _, count = latest.read()
            measured[name], fresh[name] = values, count != self._counts[name]
            self._counts[name] = count
        dockings, contacts = self._events
        return {
            "measured_bodies": measured,
            "measured_bodies_fresh": fresh,
            "dockings": dockings,
            "contacts": contacts,
        }

    def fault(self, pose_bound_s: float, signal_bound_s: float) -> str | None:
        """A hull's contact away from the ports, else a stale body pose or signal, else None."""
        if self._touched:
            return (
                f"contact: a hull touched a body away from the docking ports "
                f"({self.topics.contact})"
            )
        stale = self.stale(pose_bound_s, signal_bound_s)
        if stale:
            return (
                f"stale_scene: no sample within its bound ({pose_bound_s * 1000:.0f} ms for a "
                f"body's pose, {signal_bound_s * 1000:.0f} ms for the latch and contact) on {stale}"
            )
        return None

    def link_stats(self) -> dict[str, Any]:
        """The link's and the checks' counts of each ``[scene]`` topic, by its key."""
        latest = {**{f"bodies.{n}": each for n, each in self.bodies.items()}, **self.signals()}
        return {name: {**self.stats[name].as_dict(), **latest[name].stats()} for name in self.stats}


@dataclass(frozen=True)
class LinkPlantOptions:
    """How the link plant runs: ``dry_run`` (no valve ever opens), ``log_path`` (MCAP, or
    None), ``wait_for_operator`` (reset waits up to ``operator_timeout_s`` for the platform
    to be placed at the start), ``data_timeout_s`` (how long reset waits for first data),
    ``spin_up_timeout_s`` (for the wheel to reach its start speed)."""

    dry_run: bool = False
    log_path: str | Path | None = None
    wait_for_operator: bool = False
    operator_timeout_s: float = 120.0
    data_timeout_s: float = 2.0
    spin_up_timeout_s: float = 20.0


class LinkPlant:
    """The platform over the link; see the module docstring."""

    reset_options: tuple[str, ...] = ("bodies",)
    places_start = False

    def __init__(
        self,
        params: PlatformParams,
        config: LinkConfig,
        options: LinkPlantOptions | None = None,
    ):
        self.params = params
        self.config = config
        self.options = options = options or LinkPlantOptions()
        check_pose_gap(params, config.safety)
        self.dry_run = options.dry_run
        self.dt = params.rates.physics_dt_s
        self._steps_per_slot = params.rates.steps_per_valve_slot
        self._count = params.thrusters.count
        self._valve_thrust_n = np.array(params.thrusters.thrust_per_valve_n)
        self._closed_valves = (False,) * self._count
        self._log = McapLog(options.log_path) if options.log_path is not None else None
        self._log_channels: dict[str, int] = {}
        self._closed = False
        try:
            self.link = open_link(
                config,
                messages.codec_for(self._count),
                on_traffic=self._log_traffic if self._log else None,
            )
        except BaseException:  # no link, no log: nothing half-written stays behind
            if self._log is not None:
                self._log.close()
                self._log.path.unlink(missing_ok=True)
            raise
        topics, qos = config.topics, config.qos
        reliable = qos.commands == "reliable"
        self._valves_out = self.link.publisher(
            topics.valve_command, messages.VALVE_COMMAND_TYPE, reliable
        )
        self._torque_out = self.link.publisher(
            topics.wheel_torque, messages.WHEEL_TORQUE_TYPE, reliable
        )
        self._heartbeat_out = self.link.publisher(
            topics.heartbeat, messages.HEARTBEAT_TYPE, reliable
        )
        self._rearm_out = self.link.publisher(topics.rearm, messages.ESTOP_TYPE, reliable)
        future_s = config.safety.max_future_stamp_s
        self._pose = _Latest(future_s)
        self._wheel = _Latest(future_s)
        self._latest = {"pose": self._pose, "wheel_state": self._wheel}
        self._link_stats = {
            "pose": self._subscribe(topics.pose, messages.POSE_TYPE, self._pose, _pose_values),
            "wheel_state": self._subscribe(
                topics.wheel_state, messages.WHEEL_STATE_TYPE, self._wheel, _wheel_values
            ),
        }
        self._imu_fault: str | None = None  # the first failed IMU check of the episode
        imu = params.sensors.imu
        self._pose_stale_s = pose_stale_s(params, config.safety)
        self.pose_age_bound_s = pose_age_bound_s(params, config.safety)
        self._imu = None if imu is None else _Latest(future_s)
        if imu is not None:
            self._latest["imu"] = self._imu
            self._link_stats["imu"] = self._subscribe(
                topics.imu, messages.IMU_TYPE, self._imu, _imu_values, self._check_imu
            )
            self._imu_interval_s = 1.0 / imu.gyro.rate_hz
            self._imu_range = imu.gyro.range_rad_s
        self._scene = scene = _Scene(config.scene, future_s, params)
        for name, topic in config.scene.bodies.items():
            scene.stats[f"bodies.{name}"] = self._subscribe(
                topic, messages.POSE_TYPE, scene.bodies[name], _pose_values
            )
        for name, latest in scene.signals().items():
            topic = getattr(config.scene, name)
            if topic is not None:
                scene.stats[name] = self._subscribe(
                    topic, messages.ESTOP_TYPE, latest, _flag_values, stamp=_source_stamp
                )
        # The readout's grid: physics steps per IMU sample, and each table's latency.
        self._imu_steps = 1 if imu is None else round(params.rates.physics_hz / imu.gyro.rate_hz)
        self._latency_steps = {
            name: round(table.latency_s / self.dt) for name, table in params.sensors.timed().items()
        }
        self._pose_seen = 0  # physics steps since the step that first saw the newest pose
        self._imu_held = 0  # IMU steps with no new sample in time, since the plant opened
        if self._log is not None:  # the valve driver's report: for replay and identification
            self.link.subscribe(
                topics.valve_state, messages.VALVE_COMMAND_TYPE, self._log_valve_state
            )
        half_x, half_y = params.floor.size_m[0] / 2, params.floor.size_m[1] / 2
        margin = params.body.radius_m + config.safety.stopping_distance_m
        self.geofence = (half_x - margin, half_y - margin)
        self._heartbeats = 0
        self._valve_commands_sent = 0
        self._measurement_taken_ns = 0  # monotonic: when the last returned pose was taken
        self._stopped = False
        self._valves = self._closed_valves
        self._open_time = np.zeros(self._count)
        self._age_s = math.inf
        self._previous_handlers: dict[int, Any] = {}
        self._install_signal_handlers()
        close_at_exit(self.close)

    # ---------------------------------------------------------------------- safety

    def _install_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # only the main thread may install handlers; close() still closes valves
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous_handlers[signum] = signal.signal(signum, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.stop()
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + signum)

    def stop(self) -> None:
        """All valves closed and zero wheel torque, now and at every step until the next
        reset (the stop latches: a step already under way cannot reopen them)."""
        self._stopped = True
        if self._closed:
            return
        stamp = time.time_ns()
        self._valves = self._closed_valves
        self._valves_out.publish(messages.valve_command(self._closed_valves, stamp))
        self._valve_commands_sent += 1
        self._torque_out.publish(messages.wheel_torque_command(0.0, stamp))

    def close(self) -> None:
        """Close the valves, the log and the link; idempotent."""
        if self._closed:
            return
        try:
            self.stop()
        finally:
            self._closed = True
            gc.unfreeze()
            for signum, handler in self._previous_handlers.items():
                if signal.getsignal(signum) == self._on_signal:
                    signal.signal(signum, handler)
            self.link.close()
            if self._log is not None:
                self._log.close()
            forget_at_exit(self.close)

    @property
    def sent(self) -> dict[str, int]:
        """The valve commands and heartbeats sent since the plant opened (``info["link"]``)."""
        return {"valve_command": self._valve_commands_sent, "heartbeat": self._heartbeats}

    def safety_stop(self, state: State) -> str | None:
        """Why the episode must stop now (on the env's estimated `state`), or None."""
        safety = self.config.safety
        if abs(state[0]) > self.geofence[0] or abs(state[1]) > self.geofence[1]:
            return f"geofence: at ({state[0]:.3f}, {state[1]:.3f}) m"
        speed = math.hypot(state[3], state[4])
        if speed > safety.max_speed_m_s:
            return f"speed_limit: {speed:.3f} m/s"
        open_time = float(np.sum(self._open_time))
        if open_time > safety.propellant_budget_valve_s:
            return f"propellant_budget: {open_time:.1f} valve-s"
        return None

    def _subscribe(
        self,
        topic: str,
        typename: str,
        latest: _Latest,
        values: Callable[[Received], tuple[float, ...]],
        check: Callable[[str | None, str, tuple[float, ...] | None], None] | None = None,
        stamp: Callable[[Received], int] | None = None,
    ) -> Any:
        """Subscribe `latest` to `topic`; log what it accepts on the topic's channel and
        what it drops on ``<topic>/dropped``. `values` may raise `MessageError` for a
        non-finite value; `check` then sees each sample's drop reason (None: accepted),
        the problem's text and the values (None when refused); `stamp` gives a sample's
        stamp (ns; default its header's)."""

        def on_received(received: Received) -> None:
            try:
                sample = values(received)
            except messages.MessageError as error:
                sample, problem = None, str(error)
                reason: str | None = latest.refuse("non_finite")
            else:
                reason = latest.offer(received, sample, (stamp or _stamp)(received))
                problem = reason or ""
            if check is not None:
                check(reason, problem, sample)
            if self._log is not None and not self._closed:
                channel = topic if reason is None else f"{topic}/dropped"
                self._log_traffic(channel, typename, received.data, received.received_ns)

        return self.link.subscribe(topic, typename, on_received)

    def _check_imu(
        self, reason: str | None, problem: str, sample: tuple[float, ...] | None
    ) -> None:
        """The IMU checks of each sample (the module docstring); the first failure of an
        episode is its fault."""
        if self._imu_fault is not None:
            return
        if reason == "non_finite":
            self._imu_fault = f"imu_non_finite: {problem}"
        elif reason == "old_stamp":
            self._imu_fault = "imu_stamp: a sample is stamped no later than the one before it"
        elif reason is None and abs(sample[0]) >= self._imu_range:
            self._imu_fault = (
                f"imu_range: the gyro reads {sample[0]:.3f} rad/s, at its range "
                f"+-{self._imu_range:g} rad/s (saturated)"
            )

    def imu_rest_bound(self) -> float:
        """The largest |gyro| (rad/s) a resting platform's IMU may read at reset: the
        turn-on bias bound plus six standard deviations of the white noise per sample."""
        gyro = self.params.sensors.imu.gyro
        constants = channel_constants(gyro, self.dt, noise=True)
        return constants.bias_bound + 6.0 * constants.white_std

    def _pose_fault(self, age_s: float, what: str) -> str:
        """The fault of a pose `age_s` (s) old, past `pose_age_bound_s`; `what` names it."""
        if self._imu is None:
            return (
                f"stale_measurement: {what} {age_s * 1000:.0f} ms old (bound "
                f"{self.pose_age_bound_s * 1000:.0f} ms: the pose's interval and latency "
                "plus max_measurement_age_s)"
            )
        return (
            f"pose_gap: {what} {age_s:.2f} s old, past max_pose_gap_s "
            f"({self.pose_age_bound_s:g} s) of dead reckoning on the IMU"
        )

    def sensor_readout(self) -> SensorReadout:
        """The pose's freshness and age and the IMU's latest samples after the last reset
        or step, laid out as the simulated plant's (`ff_gym.plant.SensorReadout`; ages in
        whole physics steps, see the module docstring)."""
        step, k = self._step_index, self._imu_steps
        pose_age = self._pose_seen + self._latency_steps.get("pose", 0)
        pose_age += (step - pose_age) % k  # captured at an IMU sample's step
        pose_age = min(pose_age, step)
        if self._imu is None:
            return SensorReadout(self._pose_fresh, pose_age * self.dt)
        gyro, fx, fy = self._imu_sample
        imu_age = min(step % k + self._latency_steps["imu.gyro"], step) * self.dt
        return SensorReadout(self._pose_fresh, pose_age * self.dt, (gyro, imu_age, fx, fy, imu_age))

    def _log_valve_state(self, received: Received) -> None:
        if not self._closed:
            topic = self.config.topics.valve_state
            self._log_traffic(
                topic, messages.VALVE_COMMAND_TYPE, received.data, received.received_ns
            )

    def _log_traffic(self, topic: str, typename: str, data: bytes, time_ns: int) -> None:
        log = self._log
        channel = self._log_channels.get(topic)
        if channel is None:
            channel = log.add_channel(topic, typename, self.link.codec.message_definition(typename))
            self._log_channels[topic] = channel
        log.write(channel, data, time_ns)

    # ----------------------------------------------------------------------- reset

    def episode_options(
        self, options: dict[str, Any], task_disturbances: Sequence[Disturbance]
    ) -> bool:
        """Whether the episode has other bodies: the env gives a task with them (docking)
        its draw as ``bodies``, and the lab's bodies are where they are (the ``[scene]``
        topics say where); ValueError in one line for bodies to place, or a link config
        without the ``[scene]`` topics. Nothing else to set per episode on the platform (a
        task's push is the operator's)."""
        bodies = options.get("bodies")
        if bodies is None:
            return False
        if not callable(bodies):
            raise ValueError(
                "reset option 'bodies': the link plant cannot place bodies (the lab's are "
                "where they are); give a task with other bodies, whose draw it ignores"
            )
        scene = self.config.scene
        missing = [key for key in ("latch", "contact") if getattr(scene, key) is None]
        if not scene.bodies:
            missing.insert(0, "[scene.bodies]")
        if missing:
            raise ValueError(
                f"a task with other bodies needs the link config's [scene] table; it has no "
                f"{missing[0]} (hardware/config/orbit_lab.toml shows them)"
            )
        return True

    def reset(self, rng: np.random.Generator, start: StartSpec, episode: bool) -> PlantStep:
        self.stop()
        self._scene.on = bool(episode)
        # The steps' garbage collections skip every object that exists now: a full
        # collection of a process with torch loaded stalls the loop past its overrun bound.
        # Thawed first, so that what the last episode left behind is collected.
        gc.unfreeze()
        gc.collect()
        gc.freeze()
        _return_free_heap()
        self._rearm_out.publish(messages.estop(True))  # clears the driver's deadman latch
        self._imu_fault = None
        measurement = self._wait_for_data()
        self._check_imu_at_rest()
        if start is not None:
            measurement = self._check_start(start(rng) if callable(start) else start)
        measurement = self._spin_up_wheel(self.params.wheel.start_speed_rad_s)
        if self._scene.on:
            self._scene.start()
        self._stopped = False
        self._valves = self._closed_valves
        self._open_time = np.zeros(self._count)
        self._pose_count = self._pose.read()[2]
        self._pose_fresh = True
        self._pose_seen = 0
        if self._imu is not None:
            self._imu_sample, _, self._imu_count = self._imu.read()
        self._loop = {"overruns": 0, "steps": 0, "max_jitter_s": 0.0}
        self._deadline_ns: int | None = None  # the clock starts at the first step
        self._guard: str | None = None  # why no action may go out any more this episode
        self._step_index = 0
        return self._result(measurement, True, 0.0, 0.0, 0.0, False)

    def _check_imu_at_rest(self) -> None:
        """SafetyStopError when the gyro reads beyond `imu_rest_bound` (or an IMU check
        failed already) before the wheel spins up."""
        if self._imu is None:
            return
        gyro = self._imu.read()[0][0]
        bound = self.imu_rest_bound()
        if self._imu_fault is not None or abs(gyro) > bound:
            raise SafetyStopError(
                self._imu_fault
                or f"imu_bias: the gyro reads {gyro:.4f} rad/s with the platform at rest at "
                f"reset, beyond its turn-on bias bound and noise ({bound:.4f} rad/s): a faulty "
                "IMU, or a platform still turning"
            )

    def _measurement(self) -> tuple[Measurement | None, float]:
        """Newest (x, y, yaw, wheel speed) and the pose's age (s, monotonic clock); None
        before any data."""
        pose, taken_ns, _ = self._pose.read()
        wheel, _, _ = self._wheel.read()
        if pose is None or wheel is None:
            return None, math.inf
        self._measurement_taken_ns = taken_ns
        return (*pose, wheel[0]), (time.monotonic_ns() - taken_ns) / 1e9

    def _wait_for_data(self) -> Measurement:
        deadline = time.monotonic() + self.options.data_timeout_s
        max_age = self.config.safety.max_measurement_age_s
        while time.monotonic() < deadline:
            measurement, age = self._measurement()
            imu_fresh = self._imu is None or self._imu.age_s() <= self._imu_interval_s + max_age
            wheel_fresh = self._wheel.age_s() <= self.dt + max_age
            scene = self._scene.on and self._scene.stale(self._pose_stale_s, self.dt + max_age)
            fresh = age <= self._pose_stale_s and wheel_fresh and imu_fresh and not scene
            if measurement is not None and fresh:
                return measurement
            time.sleep(0.005)
        topics = self.config.topics
        missing = [
            getattr(topics, name)
            for name, latest in self._latest.items()
            if latest.read()[0] is None
        ]
        if self._scene.on:
            missing += self._scene.silent()
        raise SafetyStopError(
            f"no fresh measurements within {self.options.data_timeout_s} s: "
            + (
                f"nothing received on {missing}"
                if missing
                else "the newest pose, wheel state, IMU sample or scene sample is stale"
            )
        )

    def _check_start(self, start: State) -> Measurement:
        safety = self.config.safety
        deadline = time.monotonic() + (
            self.options.operator_timeout_s if self.options.wait_for_operator else 0
        )
        while True:
            measurement = self._wait_for_data()
            distance = math.hypot(measurement[0] - start[0], measurement[1] - start[1])
            yaw_error = abs(wrap_angle(measurement[2] - start[2]))
            if distance <= safety.start_tolerance_m and yaw_error <= safety.start_tolerance_rad:
                return measurement
            if time.monotonic() >= deadline:
                raise SafetyStopError(
                    f"the platform is at ({measurement[0]:.3f} m, {measurement[1]:.3f} m, "
                    f"{measurement[2]:.3f} rad), not at the start ({start[0]:.3f}, "
                    f"{start[1]:.3f}, {start[2]:.3f}) within {safety.start_tolerance_m} m and "
                    f"{safety.start_tolerance_rad} rad"
                    + ("" if self.options.wait_for_operator else " (wait_for_operator=True waits)")
                )
            time.sleep(0.1)

    def _spin_up_wheel(self, target_rad_s: float) -> Measurement:
        """Drive the wheel to its start speed (torque limited), then zero torque."""
        tolerance = self.config.safety.wheel_spin_up_tolerance_rad_s
        limit = self.params.wheel.torque_limit_nm
        deadline = time.monotonic() + self.options.spin_up_timeout_s
        while True:
            measurement = self._wait_for_data()
            error = target_rad_s - measurement[3]
            if abs(error) <= tolerance:
                self._torque_out.publish(messages.wheel_torque_command(0.0, time.time_ns()))
                return measurement
            if time.monotonic() >= deadline:
                raise SafetyStopError(
                    f"the wheel did not reach {target_rad_s} rad/s within "
                    f"{self.options.spin_up_timeout_s} s (at {measurement[3]:.2f} rad/s)"
                )
            torque = min(max(0.1 * error, -limit), limit)
            self._torque_out.publish(messages.wheel_torque_command(torque, time.time_ns()))
            time.sleep(self.dt)

    # ------------------------------------------------------------------------ step

    def step(self, torque_nm: float, valves: tuple[bool, ...] | None) -> PlantStep:
        period_ns = int(self.dt * 1e9)
        if self._deadline_ns is None:
            self._deadline_ns = time.monotonic_ns() - period_ns
        self._deadline_ns += period_ns
        overrun = time.monotonic_ns() > self._deadline_ns
        delay = (self._deadline_ns - time.monotonic_ns()) / 1e9
        if delay > 0:
            time.sleep(delay)
        wake_ns = time.monotonic_ns()
        jitter_s = (wake_ns - self._deadline_ns) / 1e9
        if overrun:  # catch up: the next deadline is one period from now, not in the past
            self._deadline_ns = wake_ns
        # No action goes out that was computed on stale data or after a stall (the first
        # of an episode acts on the reset's measurement: the platform at rest at its start).
        safety = self.config.safety
        acted_on_age_s = (wake_ns - self._measurement_taken_ns) / 1e9 if self._step_index else 0.0
        if jitter_s > safety.max_loop_overrun_s:
            self._guard = f"loop_overrun: the step woke {jitter_s * 1000:.0f} ms late"
        elif acted_on_age_s > self.pose_age_bound_s:
            self._guard = self._pose_fault(acted_on_age_s, "the action was computed on a pose")
        if self._guard is not None:
            self.stop()
        stamp = time.time_ns()
        limit = self.params.wheel.torque_limit_nm
        torque_nm = 0.0 if self._stopped else min(max(torque_nm, -limit), limit)
        if valves is not None or self._stopped:
            closed = self.dry_run or self._stopped or valves is None
            self._valves = self._closed_valves if closed else valves
            self._valves_out.publish(messages.valve_command(self._valves, stamp))
            self._valve_commands_sent += 1
        self._torque_out.publish(messages.wheel_torque_command(torque_nm, stamp))
        self._heartbeats += 1
        state_flag = messages.HEARTBEAT_DRY_RUN if self.dry_run else messages.HEARTBEAT_OK
        self._heartbeat_out.publish(messages.heartbeat(self._heartbeats, state_flag, stamp))
        self._step_index += 1
        open_valve_seconds = sum(self._valves) * self.dt
        self._open_time += np.array(self._valves, dtype=float) * self.dt

        measurement, age_s = self._measurement()
        pose_count = self._pose.read()[2]
        fresh = pose_count != self._pose_count
        self._pose_count = pose_count
        self._pose_fresh = fresh
        self._pose_seen = 0 if fresh else self._pose_seen + 1
        if self._imu is not None and self._step_index % self._imu_steps == 0:
            sample, _, count = self._imu.read()
            self._imu_held += count == self._imu_count
            self._imu_sample, self._imu_count = sample, count
        loop = self._loop
        loop["steps"] += 1
        loop["overruns"] += int(overrun)
        loop["max_jitter_s"] = max(loop["max_jitter_s"], jitter_s)
        if self._log is not None:  # on the log's one timebase, the wall clock
            wake_epoch_ns = time.time_ns() - (time.monotonic_ns() - wake_ns)
            deadline_epoch_ns = wake_epoch_ns - (wake_ns - self._deadline_ns)
            clock = self._pose.clock
            offset_s = None if clock.offset_ns is None else clock.offset_ns / 1e9
            self._log.write_timing(
                self._step_index,
                deadline_epoch_ns,
                wake_epoch_ns,
                jitter_s,
                overrun,
                age_s,
                offset_s,
                clock.steps,
            )
        self._age_s = age_s
        return self._result(
            measurement or (0.0, 0.0, 0.0, 0.0),
            fresh,
            open_valve_seconds,
            torque_nm,
            jitter_s,
            overrun,
        )

    def _result(
        self,
        measurement: Measurement,
        fresh: bool,
        open_valve_seconds: float,
        torque_nm: float,
        jitter_s: float,
        overrun: bool,
    ) -> PlantStep:
        safety = self.config.safety
        fault = self._guard
        if fault is None and self._age_s > self.pose_age_bound_s and self._step_index > 0:
            fault = self._pose_fault(self._age_s, "the newest pose is")
        wheel_age_s, wheel_bound_s = self._wheel.age_s(), self.dt + safety.max_measurement_age_s
        if fault is None and wheel_age_s > wheel_bound_s and self._step_index > 0:
            fault = (
                f"stale_wheel_state: the newest wheel state is {wheel_age_s * 1000:.0f} ms old "
                f"(bound {wheel_bound_s * 1000:.0f} ms: a physics step plus max_measurement_age_s)"
            )
        if fault is None and self._imu is not None and self._step_index > 0:
            fault = self._imu_fault
            imu_age_s = self._imu.age_s()
            bound_s = self._imu_interval_s + safety.max_measurement_age_s
            if fault is None and imu_age_s > bound_s:
                fault = (
                    f"stale_imu: the newest IMU sample is {imu_age_s * 1000:.0f} ms old "
                    f"(bound {bound_s * 1000:.0f} ms: its interval plus max_measurement_age_s)"
                )
        scene: dict[str, Any] = {}
        if self._scene.on:
            self._scene.observe(self._step_index * self.dt, measurement[:2])
            scene = self._scene.extra()
            if fault is None and self._step_index > 0:
                fault = self._scene.fault(self.pose_age_bound_s, wheel_bound_s)
        valves = np.array(self._valves, dtype=float)
        link = {name: stats.as_dict() for name, stats in self._link_stats.items()}
        for name, latest in self._latest.items():
            link[name].update(latest.stats())
        if self._imu is not None:
            link["imu"]["held"] = self._imu_held
        link["scene"] = self._scene.link_stats()
        link["sent"] = self.sent
        return PlantStep(
            measurement,
            fresh,
            None,
            self._valves,
            open_valve_seconds,
            valves * self._valve_thrust_n,
            self._open_time.copy(),
            self._open_time * self._valve_thrust_n,
            torque_nm,
            fault,
            {
                "loop": {
                    "jitter_s": jitter_s,
                    "overrun": overrun,
                    "measurement_age_s": self._age_s if self._step_index else 0.0,
                    "measurement_age_bound_s": self.pose_age_bound_s,
                    **self._loop,
                },
                "link": link,
                "dry_run": self.dry_run,
                **scene,
            },
        )


def pose_stale_s(params: PlatformParams, safety: SafetySettings) -> float:
    """How old (s) a pose may be before it is stale: the platform file's ``[sensors.pose]``
    sample interval and latency (none without the table) plus ``max_measurement_age_s``."""
    pose = params.sensors.pose
    schedule_s = 0.0 if pose is None else 1.0 / pose.rate_hz + pose.latency_s
    return schedule_s + safety.max_measurement_age_s


def pose_age_bound_s(params: PlatformParams, safety: SafetySettings) -> float:
    """The oldest pose (s) the link plant flies on: `pose_stale_s` without an IMU; with
    the file's ``[sensors.imu]`` ``max_pose_gap_s`` (an estimator dead-reckons on the IMU
    through the gap, whose own staleness stays strict)."""
    if params.sensors.imu is None:
        return pose_stale_s(params, safety)
    return safety.max_pose_gap_s


def check_pose_gap(params: PlatformParams, safety: SafetySettings) -> None:
    """ParameterError in one line when, with an IMU, ``max_pose_gap_s`` is shorter than
    `pose_stale_s`: every pose would be a gap."""
    stale_s = pose_stale_s(params, safety)
    if params.sensors.imu is not None and safety.max_pose_gap_s < stale_s:
        raise ParameterError(
            f"safety.max_pose_gap_s: {safety.max_pose_gap_s:g} s is shorter than the pose's "
            f"interval and latency plus max_measurement_age_s ({stale_s:g} s) on this platform"
        )


def _return_free_heap() -> None:
    """Give the C heap's free pages back to the system (glibc's ``malloc_trim``; nothing
    where there is none): what an episode's planning freed would otherwise stay resident,
    and a lab session's resident memory would climb with its episodes."""
    trim = getattr(_libc(), "malloc_trim", None)
    if trim is not None:
        trim(0)


@functools.cache
def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    return None if name is None else ctypes.CDLL(name)


def _stamp(received: Received) -> int:
    return messages.stamp_to_ns(received.message.header.stamp)


def _pose_values(received: Received) -> tuple[float, float, float]:
    pose = received.message.pose
    yaw = messages.yaw_from_quaternion(pose.orientation)
    return (float(pose.position.x), float(pose.position.y), yaw)


def _source_stamp(received: Received) -> int:
    """A message without a header's stamp: its publisher's (rmw's attachment), ns."""
    return received.attachment.source_timestamp_ns


def _flag_values(received: Received) -> tuple[float]:
    return (float(received.message.data),)


def _imu_values(received: Received) -> tuple[float, float, float]:
    return messages.imu_reading(received.message)


def _wheel_values(received: Received) -> tuple[float]:
    velocity = received.message.velocity
    return (float(velocity[0]) if len(velocity) else math.nan,)
