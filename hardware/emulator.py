"""The platform emulator: the pymunk simulation behind the lab's ROS 2 topics, in real time.

It stands in for the lab (motion capture, wheel driver, valve driver) in tests and
rehearsals: run ``ff-gym emulate`` (or ``python -m hardware.emulator``) in its own process.
Every 10 ms, on absolute deadlines, it steps `ff_gym.physics.PlatformPhysics` and publishes
the motion-capture pose (``PoseStamped``, the sensors' noise on), the wheel state
(``JointState``: speed and applied torque) and the valve state it applies.

Commands are applied as a valve driver does:

- a valve command opens its valves for one 100 ms slot, starting at the next physics step
  once the current slot has run out (a command that arrives early waits for the slot end);
  a slot with no new command keeps the last one while the deadman allows;
- the deadman: when no valve command has come for ``safety.deadman_s`` (300 ms by
  default), every valve closes and the wheel torque drops to zero until commands return;
- the e-stop topic (``std_msgs/Bool``): true closes every valve and zeroes the torque
  until a false arrives;
- the wheel torque command applies from the next step, within the motor's limits.

It prints ``ready`` on stdout when its topics are declared, and stops cleanly on SIGINT or
SIGTERM (valves closed first).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ff_gym.env import resolve_floor
from ff_gym.params import load_platform
from ff_gym.physics import PhysicsOptions, PlatformPhysics
from ff_gym.sensors import SensorOptions, Sensors
from hardware import messages
from hardware.config import LinkConfig, load_link_config
from hardware.link import Received, RosLink

CLOSED = (False,) * 8


class PlatformEmulator:
    """The simulated platform on the link; `run` until `stop` (or a signal)."""

    def __init__(
        self,
        config: LinkConfig,
        start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        floor: str = "random",
        seed: int = 0,
        platform: str | Path | None = None,
    ):
        self.config = config
        self.params = params = load_platform(platform)
        rng = np.random.default_rng(seed)
        heightmap = resolve_floor(floor, params, np.random.default_rng(0))
        self.physics = PlatformPhysics(params, heightmap, PhysicsOptions())
        thrusters = params.thrusters
        self.physics.reset(
            (*start_pose, 0.0, 0.0, 0.0, params.wheel.start_speed_rad_s),
            np.full(thrusters.count, thrusters.nominal_thrust_n),
        )
        self.dt = params.rates.physics_dt_s
        self.steps_per_slot = params.rates.steps_per_valve_slot
        self.sensors = Sensors(params.sensors, SensorOptions(), self.dt)
        state = self.physics.state
        self.sensors.reset(rng, (state[0], state[1], state[2], state[6]))
        self._lock = threading.Lock()
        self._pending_valves: tuple[bool, ...] | None = None
        self._last_valve_command_ns = 0
        self._torque_nm = 0.0
        self._estop = False
        self._stop = threading.Event()
        self.applied_valves = CLOSED
        self.link = RosLink(config)
        topics, qos = config.topics, config.qos
        reliable = qos.measurements == "reliable"
        self._pose = self.link.publisher(topics.pose, messages.POSE_TYPE, reliable)
        self._wheel = self.link.publisher(topics.wheel_state, messages.WHEEL_STATE_TYPE, reliable)
        self._valve_state = self.link.publisher(
            topics.valve_state, messages.VALVE_COMMAND_TYPE, qos.commands == "reliable"
        )
        self.link.subscribe(topics.valve_command, messages.VALVE_COMMAND_TYPE, self._on_valves)
        self.link.subscribe(topics.wheel_torque, messages.WHEEL_TORQUE_TYPE, self._on_torque)
        self.link.subscribe(topics.estop, messages.ESTOP_TYPE, self._on_estop)

    def _on_valves(self, received: Received) -> None:
        valves = tuple(bool(v) for v in received.message.open)
        with self._lock:
            self._pending_valves = valves
            self._last_valve_command_ns = time.monotonic_ns()

    def _on_torque(self, received: Received) -> None:
        torque = float(received.message.torque_nm)
        if math.isfinite(torque):
            with self._lock:
                self._torque_nm = torque

    def _on_estop(self, received: Received) -> None:
        with self._lock:
            self._estop = bool(received.message.data)

    def stop(self) -> None:
        self._stop.set()

    def run(self, duration_s: float = math.inf) -> None:
        """Step in real time until `stop`, a signal handler calling it, or `duration_s`."""
        deadman_ns = int(self.config.safety.deadman_s * 1e9)
        period_ns = int(self.dt * 1e9)
        started = time.monotonic_ns()
        slot_start_step = -self.steps_per_slot
        step = 0
        try:
            while not self._stop.is_set() and step * self.dt < duration_s:
                deadline = started + step * period_ns
                delay = (deadline - time.monotonic_ns()) / 1e9
                if delay > 0:
                    time.sleep(delay)
                now = time.monotonic_ns()
                with self._lock:
                    alive = now - self._last_valve_command_ns <= deadman_ns and not self._estop
                    pending = self._pending_valves
                    torque = self._torque_nm if alive else 0.0
                    if not alive:
                        self._pending_valves = None
                if not alive:
                    self._apply(CLOSED)
                elif pending is not None and step - slot_start_step >= self.steps_per_slot:
                    with self._lock:
                        self._pending_valves = None
                    self._apply(pending)
                    slot_start_step = step
                self.physics.step(torque)
                self._publish(time.time_ns())
                step += 1
        finally:
            self._apply(CLOSED)
            self.link.close()

    def _apply(self, valves: tuple[bool, ...]) -> None:
        if valves != self.applied_valves:
            self.physics.valves.command(valves)
            self.applied_valves = valves

    def _publish(self, stamp_ns: int) -> None:
        state = self.physics.state
        x, y, yaw, wheel_speed = self.sensors.measure((state[0], state[1], state[2], state[6]))
        self._pose.publish(messages.pose_stamped(x, y, yaw, stamp_ns))
        torque = self.physics.wheel_torque_nm
        self._wheel.publish(messages.joint_state(wheel_speed, torque, stamp_ns))
        self._valve_state.publish(messages.valve_command(self.applied_valves, stamp_ns))


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(prog="ff-gym emulate", description=__doc__)
    parser.add_argument("--config", type=Path, default=None, help="link TOML (default: lab's)")
    parser.add_argument(
        "--listen-port",
        type=int,
        default=None,
        help="listen as a peer on tcp/127.0.0.1:PORT instead of the config's endpoints",
    )
    parser.add_argument("--start", type=float, nargs=3, default=(0.0, 0.0, 0.0))
    parser.add_argument("--floor", choices=("random", "flat"), default="random")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration-s", type=float, default=math.inf)
    return parser


def run_from_arguments(args: argparse.Namespace) -> None:
    config = load_link_config(args.config)
    if args.listen_port is not None:
        config = config.on_loopback_port(args.listen_port, listen=True)
    emulator = PlatformEmulator(config, tuple(args.start), args.floor, args.seed)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: emulator.stop())
    print("ready", flush=True)
    emulator.run(args.duration_s)


def main(argv: list[str] | None = None) -> None:
    run_from_arguments(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
