"""The platform emulator: the pymunk simulation behind the lab's ROS 2 topics, in real time.

It stands in for the lab (motion capture, wheel driver, valve driver) in tests and
rehearsals: run ``ff-gym emulate`` (or ``python -m hardware.emulator``) in its own process.
Every physics step (10 ms on REACSA), on absolute deadlines, it steps the simulated plant
(`ff_gym.simulated_plant.SimulatedPlant`: pymunk, floor, sensors) of the platform file
given by ``--platform`` and publishes
the motion-capture pose (``PoseStamped``, the sensors' noise on), the wheel state
(``JointState``: speed and applied torque) and the valve state it applies.

Commands are applied as a valve driver does:

- a valve command opens its valves for one valve slot (100 ms on REACSA), starting at the
  next physics step once the current slot has run out (a command that arrives early waits
  for the slot end); a slot with no new command keeps the last one while the deadman
  allows;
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

from ff_gym.params import load_platform
from ff_gym.plant import PlantStep
from ff_gym.simulated_plant import SimulatedPlant
from hardware import messages
from hardware.config import LinkConfig, load_link_config
from hardware.link import Received, open_link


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
        self.plant = SimulatedPlant(params, floor)
        start = (*start_pose, 0.0, 0.0, 0.0, params.wheel.start_speed_rad_s)
        self.plant.reset(np.random.default_rng(seed), start, self.plant.episode_options({}, ()))
        self.closed = (False,) * params.thrusters.count
        self.dt = params.rates.physics_dt_s
        self.steps_per_slot = params.rates.steps_per_valve_slot
        self._lock = threading.Lock()
        self._pending_valves: tuple[bool, ...] | None = None
        self._last_valve_command_ns = 0
        self._torque_nm = 0.0
        self._estop = False
        self._stop = threading.Event()
        self.applied_valves = self.closed
        self.link = open_link(config, messages.codec_for(params.thrusters.count))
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
                    self.applied_valves = self.closed
                elif pending is not None and step - slot_start_step >= self.steps_per_slot:
                    with self._lock:
                        self._pending_valves = None
                    self.applied_valves = pending
                    slot_start_step = step
                self._publish(self.plant.step(torque, self.applied_valves), time.time_ns())
                step += 1
        finally:
            self.plant.stop()
            self.applied_valves = self.closed
            self.link.close()

    def _publish(self, result: PlantStep, stamp_ns: int) -> None:
        x, y, yaw, wheel_speed = result.measurement
        self._pose.publish(messages.pose_stamped(x, y, yaw, stamp_ns))
        self._wheel.publish(messages.joint_state(wheel_speed, result.wheel_torque_nm, stamp_ns))
        self._valve_state.publish(messages.valve_command(result.valves_open, stamp_ns))


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(prog="ff-gym emulate", description=__doc__)
    parser.add_argument("--config", type=Path, default=None, help="link TOML (default: lab's)")
    parser.add_argument(
        "--listen-port",
        type=int,
        default=None,
        help="listen as a peer on tcp/127.0.0.1:PORT instead of the config's endpoints",
    )
    parser.add_argument(
        "--platform", type=Path, default=None, help="platform TOML (default: REACSA's)"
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
    emulator = PlatformEmulator(config, tuple(args.start), args.floor, args.seed, args.platform)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: emulator.stop())
    print("ready", flush=True)
    emulator.run(args.duration_s)


def main(argv: list[str] | None = None) -> None:
    run_from_arguments(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
