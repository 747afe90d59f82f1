"""The hardware env: `FloatingPlatformEnv`'s spaces, observations and info, on the real platform.

``gym.make("hardware:FloatingPlatformHardware-v0", link_config="lab.toml")`` instead of
``gym.make("FloatingPlatform-v0")``: the same policy code runs on the platform (or on the
emulator, `hardware.emulator`). What differs from the simulation:

- **Time.** `step` runs on absolute deadlines at the env rate (10 ms): it sleeps until its
  deadline, sends the wheel torque (every step), the valve command (at slot starts, every
  100 ms) and a heartbeat, and returns the newest fresh measurement. ``info["loop"]``
  reports the jitter (wake minus deadline, s), whether the step overran its deadline, the
  measurement age (s) and the totals.
- **State.** The true state is unknown: ``info["state"]`` is the estimate of
  `ff_gym.estimation.StateEstimator` (driven by the commanded input); errors, success and
  reward are computed from it. ``valve_thrust_n``, ``valve_open_time_s`` and
  ``valve_impulse_n_s`` are the commanded valves at nominal thrust.
- **Reset** (options ``start_state``, ``goal_state``; floors, references and disturbances
  belong to the simulation and are refused): closes the valves, refuses to start on stale or
  missing data, checks the platform is within ``start_tolerance`` of the start (or, with
  ``wait_for_operator``, waits for the operator to place it, as in the paper), and spins the
  wheel to its start speed.
- **Safety.** Valves close on `close`, on any exception in `step` or `reset`, on SIGINT and
  SIGTERM (the handler closes them, then raises KeyboardInterrupt / SystemExit in the main
  thread so that `finally` blocks and `close` run), and at exit. An episode ends
  (terminated, valves closed, the reason in ``info["safety_stop"]``) when the newest pose
  is older than ``max_measurement_age_s``, the platform leaves the geofence (the floor
  shrunk by ``stopping_distance_m``), its estimated speed exceeds ``max_speed_m_s``, or the
  valves' open time exceeds ``propellant_budget_valve_s``. ``dry_run=True`` never opens a
  valve (the wheel still gets its torque).
- **Input checks.** Samples the link drops (wrong type hash, bad attachment, malformed
  CDR, duplicates, reordering) and those this env drops (NaN or infinite values, time
  stamps from the future beyond ``max_future_stamp_s``, stamps older than the newest) are
  counted in ``info["link"]`` and never reach the observation.
- **Logs.** With ``log_path``, every message in and out and the loop timing go to an MCAP
  file (ROS 2 encoding, opens in Foxglove), complete after `close` or SIGTERM.
"""

from __future__ import annotations

import atexit
import math
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from ff_gym.env import FloatingPlatformEnv
from ff_gym.estimation import StateEstimator
from ff_gym.sensors import wrap_angle
from ff_gym.tasks import task_errors
from hardware import messages
from hardware.config import LinkConfig, load_link_config
from hardware.link import Received, RosLink
from hardware.mcap_log import McapLog

HARDWARE_RESET_OPTIONS = ("start_state", "goal_state")
SEMANTIC_DROPS = ("non_finite", "future_stamp", "old_stamp")


class SafetyStopError(RuntimeError):
    """The platform cannot be started safely (reset refuses), with the reason."""


class _Latest:
    """The newest accepted measurement of one topic, written by the link's thread."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.values: tuple[float, ...] | None = None
        self.stamp_ns = 0
        self.received_ns = 0
        self.count = 0
        self.dropped = dict.fromkeys(SEMANTIC_DROPS, 0)

    def offer(self, values: tuple[float, ...], stamp_ns: int, max_future_ns: int) -> None:
        now = time.time_ns()
        with self.lock:
            if not all(map(math.isfinite, values)):
                self.dropped["non_finite"] += 1
            elif stamp_ns > now + max_future_ns:
                self.dropped["future_stamp"] += 1
            elif stamp_ns <= self.stamp_ns:
                self.dropped["old_stamp"] += 1
            else:
                self.values, self.stamp_ns, self.received_ns = values, stamp_ns, now
                self.count += 1

    def read(self) -> tuple[tuple[float, ...] | None, int, int]:
        with self.lock:
            return self.values, self.stamp_ns, self.count


class HardwareFloatingPlatformEnv(FloatingPlatformEnv):
    """`FloatingPlatformEnv` on the platform over ROS 2; see the module docstring.

    Arguments beyond the simulated env's: ``link_config`` (a TOML path, or a `LinkConfig`),
    ``link_overrides`` (dotted keys), ``connect_port`` (connect as a peer to
    ``tcp/127.0.0.1:port``, e.g. the emulator), ``dry_run``, ``log_path`` (MCAP),
    ``wait_for_operator`` and ``operator_timeout_s``, ``data_timeout_s`` (how long reset
    waits for first data), ``spin_up_timeout_s``.
    """

    def __init__(
        self,
        link_config: str | Path | LinkConfig | None = None,
        link_overrides: dict[str, Any] | None = None,
        connect_port: int | None = None,
        dry_run: bool = False,
        log_path: str | Path | None = None,
        wait_for_operator: bool = False,
        operator_timeout_s: float = 120.0,
        data_timeout_s: float = 2.0,
        spin_up_timeout_s: float = 20.0,
        **env_kwargs: Any,
    ):
        env_kwargs.setdefault("floor", "flat")  # the simulated floor is unused here
        super().__init__(**env_kwargs)
        config = (
            link_config
            if isinstance(link_config, LinkConfig)
            else load_link_config(link_config, link_overrides)
        )
        if connect_port is not None:
            config = config.on_loopback_port(connect_port)
        self.link_config = config
        self.dry_run = dry_run
        self.wait_for_operator = wait_for_operator
        self.operator_timeout_s = operator_timeout_s
        self.data_timeout_s = data_timeout_s
        self.spin_up_timeout_s = spin_up_timeout_s
        self.estimator = StateEstimator(self.params)
        self._log = McapLog(log_path) if log_path is not None else None
        self._log_channels: dict[str, int] = {}
        self._closed = False
        self.link = RosLink(config, on_traffic=self._log_traffic if self._log else None)
        topics, qos = config.topics, config.qos
        commands_reliable = qos.commands == "reliable"
        self._valves_out = self.link.publisher(
            topics.valve_command, messages.VALVE_COMMAND_TYPE, commands_reliable
        )
        self._torque_out = self.link.publisher(
            topics.wheel_torque, messages.WHEEL_TORQUE_TYPE, commands_reliable
        )
        self._heartbeat_out = self.link.publisher(
            topics.heartbeat, messages.HEARTBEAT_TYPE, commands_reliable
        )
        self._pose = _Latest()
        self._wheel = _Latest()
        future_ns = int(config.safety.max_future_stamp_s * 1e9)
        self._link_stats = {
            "pose": self.link.subscribe(
                topics.pose,
                messages.POSE_TYPE,
                lambda r: self._pose.offer(_pose_values(r), _stamp(r), future_ns),
            ),
            "wheel_state": self.link.subscribe(
                topics.wheel_state,
                messages.WHEEL_STATE_TYPE,
                lambda r: self._wheel.offer(_wheel_values(r), _stamp(r), future_ns),
            ),
        }
        fence = self._fence
        self._geofence = (
            fence[0] - config.safety.stopping_distance_m,
            fence[1] - config.safety.stopping_distance_m,
        )
        self._heartbeats = 0
        self._previous_handlers: dict[int, Any] = {}
        self._install_signal_handlers()
        atexit.register(self.close)

    # ------------------------------------------------------------------- safety

    def _install_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # only the main thread may install handlers; close() still closes valves
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous_handlers[signum] = signal.signal(signum, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self._close_valves()
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + signum)

    def _close_valves(self) -> None:
        """All valves closed and zero wheel torque, now."""
        if self._closed:
            return
        stamp = time.time_ns()
        self._valves_out.publish(messages.valve_command((False,) * 8, stamp))
        self._torque_out.publish(messages.wheel_torque_command(0.0, stamp))

    def close(self) -> None:
        """Close the valves, the log and the link; idempotent."""
        if self._closed:
            return
        try:
            self._close_valves()
        finally:
            self._closed = True
            for signum, handler in self._previous_handlers.items():
                if signal.getsignal(signum) == self._on_signal:
                    signal.signal(signum, handler)
            self.link.close()
            if self._log is not None:
                self._log.close()
            atexit.unregister(self.close)
            super().close()

    def _log_traffic(self, topic: str, typename: str, data: bytes, time_ns: int) -> None:
        log = self._log
        channel = self._log_channels.get(topic)
        if channel is None:
            channel = log.add_channel(topic, typename, self.link.codec.message_definition(typename))
            self._log_channels[topic] = channel
        log.write(channel, data, time_ns)

    # -------------------------------------------------------------------- reset

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        try:
            return self._reset(seed, dict(options or {}))
        except BaseException:
            self._close_valves()
            raise

    def _reset(self, seed: int | None, options: dict[str, Any]):
        unknown = sorted(set(options) - set(HARDWARE_RESET_OPTIONS))
        if unknown:
            raise ValueError(
                f"reset option {unknown[0]!r} is not available on the hardware; "
                f"known: {list(HARDWARE_RESET_OPTIONS)}"
            )
        wheel_speed = self.params.wheel.start_speed_rad_s
        start, goal = self._pose_options(options)
        if goal is None:
            goal = self.task.default_goal(wheel_speed)
        gym_reset = super(FloatingPlatformEnv, self).reset  # gym.Env.reset: the seed only
        gym_reset(seed=seed)
        self._close_valves()
        measurement = self._wait_for_data()
        if start is not None:
            measurement = self._check_start(start)
        measurement = self._spin_up_wheel(wheel_speed)
        self._goal = goal
        self.estimator.reset(measurement)
        self._step_index = 0
        self._valves = (False,) * self.params.thrusters.count
        self._open_time = np.zeros(self.params.thrusters.count)
        self._commanded = np.zeros(1 + self.params.thrusters.count)
        self._pose_count = self._pose.read()[2]
        self._loop = {"overruns": 0, "steps": 0, "max_jitter_s": 0.0}
        state = tuple(self.estimator.state)
        errors = task_errors(state, goal)
        self._potential = self._potential_of(errors)
        self._episode_ready = True
        self._deadline_ns: int | None = None  # the clock starts at the first step
        info = self._hardware_info(state, errors, 0.0, None, 0.0, 0.0, False, True)
        return self._observation(measurement, goal), info

    def _measurement(self) -> tuple[tuple[float, float, float, float] | None, float]:
        """Newest (x, y, yaw, wheel speed) and the pose's age (s); None before any data."""
        pose, stamp_ns, _ = self._pose.read()
        wheel, _, _ = self._wheel.read()
        if pose is None or wheel is None:
            return None, math.inf
        return (*pose, wheel[0]), (time.time_ns() - stamp_ns) / 1e9

    def _wait_for_data(self) -> tuple[float, float, float, float]:
        deadline = time.monotonic() + self.data_timeout_s
        max_age = self.link_config.safety.max_measurement_age_s
        while time.monotonic() < deadline:
            measurement, age = self._measurement()
            if measurement is not None and age <= max_age:
                return measurement
            time.sleep(0.005)
        topics = self.link_config.topics
        missing = [
            name
            for name, latest in ((topics.pose, self._pose), (topics.wheel_state, self._wheel))
            if latest.read()[0] is None
        ]
        raise SafetyStopError(
            f"no fresh measurements within {self.data_timeout_s} s: "
            + (f"nothing received on {missing}" if missing else "the newest pose is stale")
        )

    def _check_start(self, start: tuple[float, ...]) -> tuple[float, float, float, float]:
        safety = self.link_config.safety
        deadline = time.monotonic() + (self.operator_timeout_s if self.wait_for_operator else 0)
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
                    + ("" if self.wait_for_operator else " (wait_for_operator=True waits)")
                )
            time.sleep(0.1)

    def _spin_up_wheel(self, target_rad_s: float) -> tuple[float, float, float, float]:
        """Drive the wheel to its start speed (torque limited), then zero torque."""
        tolerance = self.link_config.safety.wheel_spin_up_tolerance_rad_s
        limit = self.params.wheel.torque_limit_nm
        deadline = time.monotonic() + self.spin_up_timeout_s
        while True:
            measurement = self._wait_for_data()
            error = target_rad_s - measurement[3]
            if abs(error) <= tolerance:
                self._torque_out.publish(messages.wheel_torque_command(0.0, time.time_ns()))
                return measurement
            if time.monotonic() >= deadline:
                raise SafetyStopError(
                    f"the wheel did not reach {target_rad_s} rad/s within "
                    f"{self.spin_up_timeout_s} s (at {measurement[3]:.2f} rad/s)"
                )
            torque = min(max(0.1 * error, -limit), limit)
            self._torque_out.publish(messages.wheel_torque_command(torque, time.time_ns()))
            time.sleep(self.dt)

    # --------------------------------------------------------------------- step

    def step(self, action):
        torque_nm, valves = self.action_form.decode(action)  # raises before anything changes
        if not self._episode_ready:
            raise RuntimeError("call reset() before step(), and again after an episode ends")
        try:
            return self._step(torque_nm, valves)
        except BaseException:
            self._close_valves()
            self._episode_ready = False
            raise

    def _step(self, torque_nm: float, valves: tuple[bool, ...]):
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
        stamp = time.time_ns()
        limit = self.params.wheel.torque_limit_nm
        torque_nm = min(max(torque_nm, -limit), limit)
        if self._step_index % self._steps_per_slot == 0:
            self._valves = (False,) * len(valves) if self.dry_run else valves
            self._valves_out.publish(messages.valve_command(self._valves, stamp))
        self._torque_out.publish(messages.wheel_torque_command(torque_nm, stamp))
        self._heartbeats += 1
        state_flag = messages.HEARTBEAT_DRY_RUN if self.dry_run else messages.HEARTBEAT_OK
        self._heartbeat_out.publish(messages.heartbeat(self._heartbeats, state_flag, stamp))
        self._step_index += 1
        nominal = self.params.thrusters.nominal_thrust_n
        self._open_time += np.array(self._valves, dtype=float) * self.dt
        self._commanded[0] = torque_nm
        self._commanded[1:] = np.array(self._valves, dtype=float) * nominal

        measurement, age_s = self._measurement()
        pose_count = self._pose.read()[2]
        fresh = pose_count != self._pose_count
        self._pose_count = pose_count
        self.estimator.step(measurement, self._commanded, fresh=fresh)
        state = tuple(self.estimator.state)
        reference = self._goal
        errors = task_errors(state, reference)
        safety_stop = self._safety_stop(state, age_s)
        success = errors.within(self.success)
        reward = self._reward(errors, success, sum(self._valves) * self.dt, torque_nm, failed=False)
        terminated = safety_stop is not None or (success and self.task.terminate_on_success)
        if safety_stop is not None:
            self._close_valves()
            self._valves = (False,) * len(valves)
        if terminated:
            self._episode_ready = False
        loop = self._loop
        loop["steps"] += 1
        loop["overruns"] += int(overrun)
        loop["max_jitter_s"] = max(loop["max_jitter_s"], jitter_s)
        if self._log is not None:
            self._log.write_timing(
                self._step_index, self._deadline_ns, wake_ns, jitter_s, overrun, age_s
            )
        info = self._hardware_info(
            state, errors, torque_nm, safety_stop, jitter_s, age_s, overrun, fresh
        )
        observation = self._observation(measurement or (0.0, 0.0, 0.0, 0.0), reference)
        return observation, reward, terminated, False, info

    def _safety_stop(self, state: tuple[float, ...], age_s: float) -> str | None:
        safety = self.link_config.safety
        if age_s > safety.max_measurement_age_s:
            return f"stale_measurement: the newest pose is {age_s * 1000:.0f} ms old"
        if abs(state[0]) > self._geofence[0] or abs(state[1]) > self._geofence[1]:
            return f"geofence: at ({state[0]:.3f}, {state[1]:.3f}) m"
        speed = math.hypot(state[3], state[4])
        if speed > safety.max_speed_m_s:
            return f"speed_limit: {speed:.3f} m/s"
        if float(np.sum(self._open_time)) > safety.propellant_budget_valve_s:
            return f"propellant_budget: {float(np.sum(self._open_time)):.1f} valve-s"
        return None

    def _hardware_info(
        self,
        state: tuple[float, ...],
        errors: Any,
        torque_nm: float,
        safety_stop: str | None,
        jitter_s: float,
        age_s: float,
        overrun: bool,
        fresh: bool,
    ) -> dict[str, Any]:
        nominal = self.params.thrusters.nominal_thrust_n
        valves = np.array(self._valves)
        link = {name: stats.as_dict() for name, stats in self._link_stats.items()}
        for name, latest in (("pose", self._pose), ("wheel_state", self._wheel)):
            link[name].update({f"dropped_{k}": v for k, v in latest.dropped.items()})
        return {
            "time_s": self._step_index * self.dt,
            "state": np.array(state),
            "valves_open": valves,
            "valve_thrust_n": valves * nominal,
            "valve_open_time_s": self._open_time.copy(),
            "valve_impulse_n_s": self._open_time * nominal,
            "commanded_input": self._commanded.copy(),
            "wheel_torque_nm": torque_nm,
            "position_error_m": errors.position_m,
            "speed_error_m_s": errors.speed_m_s,
            "yaw_error_rad": errors.yaw_rad,
            "yaw_rate_error_rad_s": errors.yaw_rate_rad_s,
            "is_success": errors.within(self.success),
            "off_floor": False,
            "measurement_fresh": fresh,
            "slot_phase": self._step_index % self._steps_per_slot,
            "safety_stop": safety_stop,
            "loop": {
                "jitter_s": jitter_s,
                "overrun": overrun,
                "measurement_age_s": age_s,
                **self._loop,
            },
            "link": link,
            "dry_run": self.dry_run,
        }

    def render(self):
        raise NotImplementedError("the hardware env does not render; record the MCAP log")


def _stamp(received: Received) -> int:
    return messages.stamp_to_ns(received.message.header.stamp)


def _pose_values(received: Received) -> tuple[float, float, float]:
    pose = received.message.pose
    yaw = messages.yaw_from_quaternion(pose.orientation)
    return (float(pose.position.x), float(pose.position.y), yaw)


def _wheel_values(received: Received) -> tuple[float]:
    velocity = received.message.velocity
    return (float(velocity[0]) if len(velocity) else math.nan,)
