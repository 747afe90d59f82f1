"""The platform emulator: the pymunk simulation behind the lab's ROS 2 topics, in real time.

It stands in for the lab (motion capture, wheel driver, valve driver) in tests and
rehearsals: run ``ff-gym emulate`` (or ``python -m hardware.emulator``) in its own process.
Every physics step (10 ms on REACSA), on absolute deadlines, it steps the simulated plant
(`ff_gym.simulated_plant.SimulatedPlant`: pymunk, floor, sensors) of the platform file
given by ``--platform`` on the floor given by ``--floor`` (the hidden truth a controller or
an identification may not know: each valve's thrust and delay, mass, inertia and wheel
friction as that file says, friction on) and publishes the motion-capture pose
(``PoseStamped``, the sensors' noise on), the wheel state (``JointState``: speed and applied
torque) and the valve state it applies, all stamped with the step's deadline on the wall
clock (so that samples sit on the physics grid, whatever the scheduling jitter). With the
platform file's ``[sensors.pose]`` table the pose follows its schedule (`ff_gym.sensors`):
published at the step it is delivered (its rate, latency, dropouts, outages, occlusion
zones), stamped with its capture (the deadline minus its age). ``--pose-rate-hz`` and
``--pose-outage START:DURATION`` (repeatable; s since the start) replace the file's rate and
add outages, so that a lab can rehearse a sparse or interrupted motion capture (without the
table they make one: every other setting as a pose every step). With ``[sensors.imu]`` it
publishes the IMU (``sensor_msgs/msg/Imu`` on ``topics.imu``, `hardware.link.messages.imu`)
at the step each sample is delivered (its rate, after its latency), stamped with the end of
the sample's interval, with the white noise's variance per sample (the file's noise
density squared over the interval) on the covariances' diagonals; the gyro and the
accelerometer share one message, so the file must give them one rate and one latency.

With ``--task dock`` (or ``debris``) it runs that docking task's scene: the task's target
drawn from ``--seed``'s generator after the start, as the simulated plant draws it (or
placed at ``--body-start``), each other body's pose through the same motion-capture model
and schedule on its ``[scene.bodies]`` topic of ``--config``, and every step the latch
(``scene.latch``, true from the first capture on) and the contact sensor
(``scene.contact``, true from the first hull contact away from the ports on), each a
``std_msgs/msg/Bool``. The controller commands its own platform only.

Commands are applied as a lab's valve driver must apply them (`hardware.valve_driver`):
on receipt (valves a command opens mid-slot wait for the slot's end, 100 ms slots on
REACSA), a slot with no new command keeps the last one; old or backlogged commands are
dropped; the deadman (``safety.deadman_s``) and the e-stop close
every valve at once and latch, with the wheel torque at zero: the controller's re-arm
(``topics.rearm``, sent at each reset) clears the deadman, only the operator (SIGUSR1 to
this process) clears the e-stop. The wheel torque command applies from the next step,
within the motor's limits.

It listens on ``127.0.0.1:PORT`` (``--listen-port``; ``tcp/``, or ``tls/`` with security
on) as the router of its own graph, and joins the lab's router from ``--config`` only with
``--join-lab-router`` (so that a rehearsal never publishes simulated poses into the real
graph). With ``--mocap-config`` and ``--platform-config`` (a secured rehearsal,
`hardware.rehearsal`) it publishes the pose and the drivers' topics over client
sessions of those identities, through its router's access control as the lab's processes
do. It prints ``ready`` on stdout when its topics are declared, stops cleanly on SIGINT or
SIGTERM (valves closed first), prints the driver's counts as one JSON line when it stops,
and then exits with 128 + the signal's number (130 for Ctrl-C).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ff_gym import UNBATCHED_TASKS
from ff_gym.arguments import (
    FloorOptions,
    add_body_start_argument,
    add_floor_arguments,
    add_platform_argument,
    floor_spec,
    port_number,
)
from ff_gym.imu import channel_constants
from ff_gym.params import OutageParams, ParameterError, PlatformParams, PoseParams, load_platform
from ff_gym.physics import PhysicsOptions
from ff_gym.plant import PlantStep
from ff_gym.scene import BodyState, SceneBody
from ff_gym.simulated_plant import BodiesDraw, SimulatedPlant
from ff_gym.tasks import make_task
from ff_gym.tasks.docking import TARGET_NAME, DockTask, docking_platform
from hardware.link import messages
from hardware.link.config import LinkConfig, load_link_config
from hardware.link.identity import check_before_start
from hardware.link.transport import Link, Received, open_link
from hardware.valve_driver import ValveDriver

Pose = tuple[float, float, float]  # x (m), y (m), yaw (rad)
FLAT_FLOOR = FloorOptions("flat")
ROUTER_SESSION = "router"  # the name of `config`'s own session among the emulator's links
ROLE_OPTIONS = {"mocap": "--mocap-config", "platform": "--platform-config"}
SCENE_TASKS = UNBATCHED_TASKS  # the tasks with other bodies on the floor: the docking tasks


class PlatformEmulator:
    """The simulated platform on the link; `run` until `stop` (or a signal)."""

    def __init__(
        self,
        config: LinkConfig,
        start_pose: Pose = (0.0, 0.0, 0.0),
        floor: Any = "random",
        seed: int = 0,
        params: PlatformParams | None = None,
        roles: Mapping[str, LinkConfig] | None = None,
        task: str | None = None,
        body_start: BodyState | None = None,
    ):
        """`floor` is a floor spec (`ff_gym.simulated_plant.resolve_floor`); `params` the
        platform emulated (None: the shipped REACSA file); `roles` the link configs of
        sessions of their own beside `config`'s (``mocap``: the pose's publisher,
        ``platform``: the valve and wheel state's and the commands' reader; a role not
        given is `config`'s session); `task` a task with other bodies (`SCENE_TASKS`),
        whose scene it runs: its target drawn from the `seed`'s generator after the start
        as the simulated plant draws it, or placed at `body_start` (x, y, yaw, x rate, y
        rate, yaw rate; m, rad, m/s, rad/s). ValueError for a file with valve timing
        limits (the driver applies commands on receipt, not per slot, so the simulated
        plant's slot rule cannot hold them), or for a scene whose topics `config`'s
        ``[scene]`` does not name."""
        self.params = params = params or load_platform()
        limits = params.thrusters.timing_limits_s
        if limits:
            raise ValueError(
                f"the emulator cannot emulate valve timing limits (thrusters."
                f"{next(iter(limits))} in {params.name!r}): its valve driver applies "
                "commands on receipt, not per valve slot; emulate a platform file without them"
            )
        self._imu_variances = imu_variances(params)  # ValueError before any session opens
        self.config = config
        bodies = () if task is None else scene_bodies(task, params, body_start)
        self.plant = SimulatedPlant(
            params, floor, physics_options=PhysicsOptions(wheel_friction=True)
        )
        start = (*start_pose, 0.0, 0.0, 0.0, params.wheel.start_speed_rad_s)
        episode = self.plant.episode_options({"bodies": bodies}, ())
        self.plant.reset(np.random.default_rng(seed), start, episode)
        if self.plant.physics.others:  # before any session opens
            check_scene_topics(config, list(self.plant.physics.others))
        self._latched = self._touched = False  # the scene's latch and contact sensor
        self.dt = params.rates.physics_dt_s
        safety = config.safety
        self.driver = ValveDriver(
            params.thrusters.count,
            1.0 / params.rates.valve_hz,
            self.dt / 2,
            safety.deadman_s,
            safety.max_command_age_s,
        )
        self._lock = threading.Lock()
        self._torque_nm = 0.0
        self._stop = threading.Event()
        self.links = _open_links(config, roles or {}, messages.codec_for(params.thrusters.count))
        mocap, drivers = self.links.get("mocap", self.link), self.links.get("platform", self.link)
        topics, qos = config.topics, config.qos
        reliable = qos.measurements == "reliable"
        self._pose = mocap.publisher(topics.pose, messages.POSE_TYPE, reliable)
        self._wheel = drivers.publisher(topics.wheel_state, messages.WHEEL_STATE_TYPE, reliable)
        self._imu = (
            None
            if self._imu_variances is None
            else drivers.publisher(topics.imu, messages.IMU_TYPE, reliable)
        )
        self._valve_state = drivers.publisher(
            topics.valve_state, messages.VALVE_COMMAND_TYPE, qos.commands == "reliable"
        )
        scene = config.scene
        self._scene = {
            name: mocap.publisher(scene.bodies[name], messages.POSE_TYPE, reliable)
            for name in self.plant.physics.others
        }
        self._signals = (
            {
                name: drivers.publisher(getattr(scene, name), messages.ESTOP_TYPE, reliable)
                for name in ("latch", "contact")
            }
            if self._scene
            else {}
        )
        drivers.subscribe(topics.valve_command, messages.VALVE_COMMAND_TYPE, self._on_valves)
        drivers.subscribe(topics.wheel_torque, messages.WHEEL_TORQUE_TYPE, self._on_torque)
        drivers.subscribe(topics.estop, messages.ESTOP_TYPE, self._on_estop)
        drivers.subscribe(topics.rearm, messages.ESTOP_TYPE, self._on_rearm)
        drivers.subscribe(topics.heartbeat, messages.HEARTBEAT_TYPE, self._on_heartbeat)

    @property
    def link(self) -> Link:
        """The router's (or, joining the lab, the emulator's own) session."""
        return self.links[ROUTER_SESSION]

    @property
    def applied_valves(self) -> tuple[bool, ...]:
        return self.driver.applied

    def _on_valves(self, received: Received) -> None:
        valves = tuple(bool(v) for v in received.message.open)
        stamp = messages.stamp_to_ns(received.message.header.stamp)
        with self._lock:
            self.driver.command(valves, stamp, time.monotonic_ns(), received.received_ns)

    def _on_torque(self, received: Received) -> None:
        torque = float(received.message.torque_nm)
        if math.isfinite(torque):
            with self._lock:
                self._torque_nm = torque

    def _on_heartbeat(self, _received: Received) -> None:
        with self._lock:
            self.driver.heartbeat(time.monotonic_ns())

    def _on_estop(self, received: Received) -> None:
        with self._lock:
            self.driver.estop(bool(received.message.data))

    def _on_rearm(self, received: Received) -> None:
        if received.message.data:
            with self._lock:
                self.driver.rearm(received.attachment.source_timestamp_ns, time.monotonic_ns())

    def rearm_estop(self) -> None:
        """The operator's re-arm button (SIGUSR1 in `run_from_arguments`)."""
        with self._lock:
            self.driver.rearm_estop()

    def stop(self) -> None:
        self._stop.set()

    def run(self, duration_s: float = math.inf) -> None:
        """Step in real time until `stop`, a signal handler calling it, or `duration_s`."""
        period_ns = int(self.dt * 1e9)
        started = time.monotonic_ns()
        started_wall = time.time_ns()
        step = 0
        try:
            while not self._stop.is_set() and step * self.dt < duration_s:
                deadline = started + step * period_ns
                delay = (deadline - time.monotonic_ns()) / 1e9
                if delay > 0:
                    time.sleep(delay)
                with self._lock:
                    valves = self.driver.step(time.monotonic_ns())
                    torque = 0.0 if self.driver.latched else self._torque_nm
                self._publish(self.plant.step(torque, valves), started_wall + step * period_ns)
                step += 1
        finally:
            self.plant.stop()
            _close_links(self.links)

    def _publish(self, result: PlantStep, stamp_ns: int) -> None:
        """The step's samples: the pose and the IMU when one was delivered at this step,
        stamped with their capture; the wheel and valve state every step."""
        x, y, yaw, wheel_speed = result.measurement
        if result.fresh:
            captured = stamp_ns - self._age_ns(self.plant.sensors.age_s)
            self._pose.publish(messages.pose_stamped(x, y, yaw, captured))
        self._wheel.publish(messages.joint_state(wheel_speed, result.wheel_torque_nm, stamp_ns))
        self._valve_state.publish(messages.valve_command(result.valves_open, stamp_ns))
        imu = self.plant.imu
        if self._imu is not None and imu.gyro.fresh:
            ended = stamp_ns - self._age_ns(imu.gyro.age_s)
            sample = messages.imu(
                imu.gyro.latest[0], imu.accelerometer.latest, ended, self._imu_variances
            )
            self._imu.publish(sample)
        if self._scene:
            self._publish_scene(result.extra, stamp_ns)

    def _publish_scene(self, extra: dict[str, Any], stamp_ns: int) -> None:
        """Each other body's pose when one was delivered at this step (stamped with its
        capture, as the platform's); the latch and the contact sensor every step, each
        true from the first capture or hull contact away from the ports on."""
        for name, publisher in self._scene.items():
            if extra["measured_bodies_fresh"][name]:
                captured = stamp_ns - self._age_ns(self.plant.body_age_s(name))
                publisher.publish(messages.pose_stamped(*extra["measured_bodies"][name], captured))
        self._latched |= any(docking["captured"] for docking in extra["dockings"])
        self._touched |= any(contact["ports"] is None for contact in extra["contacts"])
        self._signals["latch"].publish(messages.flag(self._latched))
        self._signals["contact"].publish(messages.flag(self._touched))

    def _age_ns(self, age_s: float) -> int:
        """An age of whole physics steps (s), in integer ns on the step grid."""
        return round(age_s / self.dt) * int(self.dt * 1e9)


def scene_bodies(
    task: str, params: PlatformParams, body_start: BodyState | None = None
) -> BodiesDraw | list[SceneBody]:
    """The other bodies of the scene task `task` (`SCENE_TASKS`) on `params`: its draw, or
    its target at `body_start`. ValueError in one line for another task."""
    scene_task = make_task(task, params)
    if not isinstance(scene_task, DockTask):
        raise ValueError(f"the emulator runs the scene of {SCENE_TASKS}, not of {task!r}")
    scene_task.check_platform(params)
    if body_start is None:
        return scene_task.draw_bodies
    return [SceneBody(TARGET_NAME, scene_task.target, tuple(float(v) for v in body_start))]


def check_scene_topics(config: LinkConfig, names: Sequence[str]) -> None:
    """ValueError in one line unless `config`'s ``[scene]`` names the latch, the contact
    sensor and a pose topic for each body of `names`."""
    scene = config.scene
    missing = [f"bodies.{name}" for name in names if name not in scene.bodies]
    missing += [name for name in ("latch", "contact") if getattr(scene, name) is None]
    if missing:
        raise ValueError(
            f"the link config's [scene] names no {missing[0]} topic: the emulated scene needs "
            "one per body, the latch and the contact sensor (hardware/config/orbit_lab.toml)"
        )


def imu_variances(params: PlatformParams) -> tuple[float, float] | None:
    """The variance per sample of the white noise of the gyro ((rad/s)^2) and of the
    accelerometer ((m/s^2)^2) of the platform file's IMU (None: no ``[sensors.imu]``).

    ValueError in one line when the gyro and the accelerometer differ in rate or latency:
    one ``sensor_msgs/msg/Imu`` carries a sample of each."""
    imu = params.sensors.imu
    if imu is None:
        return None
    gyro, accelerometer = imu.gyro, imu.accelerometer
    if (gyro.rate_hz, gyro.latency_s) != (accelerometer.rate_hz, accelerometer.latency_s):
        raise ValueError(
            f"the emulator publishes the IMU as one sensor_msgs/msg/Imu per sample: "
            f"sensors.imu.gyro and sensors.imu.accelerometer of {params.name!r} must share "
            f"rate_hz and latency_s, got {gyro.rate_hz:g} Hz, {gyro.latency_s:g} s and "
            f"{accelerometer.rate_hz:g} Hz, {accelerometer.latency_s:g} s"
        )
    dt = params.rates.physics_dt_s
    return tuple(channel_constants(c, dt, noise=True).white_std ** 2 for c in (gyro, accelerometer))


def with_pose_schedule(
    params: PlatformParams,
    rate_hz: float | None = None,
    outages: Sequence[tuple[float, float]] = (),
) -> PlatformParams:
    """`params` with its ``[sensors.pose]`` rate replaced by `rate_hz` (Hz; None: the
    file's) and `outages` ((start s, duration s) each) added to the file's; without the
    table, one made with a pose every physics step. ParameterError in one line naming the
    option for a rate that does not divide the physics rate or an outage out of bounds."""
    if rate_hz is None and not outages:
        return params
    pose = params.sensors.pose or PoseParams(rate_hz=params.rates.physics_hz)
    try:
        added = tuple(OutageParams(start, duration) for start, duration in outages)
    except ParameterError as error:
        raise ParameterError(f"--pose-outage: {error}") from None
    try:
        pose = replace(
            pose,
            rate_hz=pose.rate_hz if rate_hz is None else rate_hz,
            outages=(*pose.outages, *added),
        )
        return replace(params, sensors=replace(params.sensors, pose=pose))
    except ParameterError as error:
        raise ParameterError(f"--pose-rate-hz: {error}") from None


def _open_links(
    config: LinkConfig, roles: Mapping[str, LinkConfig], codec: messages.MessageCodec
) -> dict[str, Link]:
    """`config`'s session (`ROUTER_SESSION`) first, then one per role; all closed again if
    one cannot open."""
    links: dict[str, Link] = {}
    try:
        for name, each in {ROUTER_SESSION: config, **roles}.items():
            links[name] = open_link(each, codec)
    except BaseException:
        _close_links(links)
        raise
    return links


def _close_links(links: Mapping[str, Link]) -> None:
    """The role sessions first, the router's last."""
    for link in reversed(list(links.values())):
        link.close()


# The emulator in a second process (``ff-gym deploy --target emulator``, the tests): its
# command line is rendered here and parsed by the process's own entry below.


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextlib.contextmanager
def emulator_process(
    port: int,
    start: Pose = (0.0, 0.0, 0.0),
    floor: FloorOptions = FLAT_FLOOR,
    platform: Path | None = None,
    config: Path | None = None,
    roles: Mapping[str, Path] | None = None,
    pose_rate_hz: float | None = None,
    pose_outages: Sequence[tuple[float, float]] = (),
    task: str | None = None,
    body_start: BodyState | None = None,
    seed: int = 0,
) -> Iterator[subprocess.Popen]:
    """The emulator in its own process, the router on ``127.0.0.1:port`` (with `config`'s
    link settings, e.g. security on; `roles`: the link TOMLs of its ``mocap`` and
    ``platform`` sessions, `ROLE_OPTIONS`), emulating the `platform` file (None: the
    shipped REACSA) on the `floor` the process resolves against it, its pose schedule
    changed by `pose_rate_hz` and `pose_outages` (`with_pose_schedule`), with the scene of
    `task` (None: none; its target at `body_start` or drawn), `seed` its generator's;
    stopped after. A start failure raises RuntimeError with the emulator's own last line."""
    command = [
        sys.executable,
        "-m",
        "hardware.emulator",
        "--listen-port",
        str(port),
        "--start",
        *(str(v) for v in start),
        *floor.argv(),
        *(["--platform", str(platform)] if platform is not None else []),
        *(["--config", str(config)] if config is not None else []),
        *(arg for role, path in (roles or {}).items() for arg in (ROLE_OPTIONS[role], str(path))),
        *(["--pose-rate-hz", str(pose_rate_hz)] if pose_rate_hz is not None else []),
        *(arg for start, length in pose_outages for arg in ("--pose-outage", f"{start}:{length}")),
        *(["--task", task] if task is not None else []),
        *(["--body-start", *(str(v) for v in body_start)] if body_start is not None else []),
        "--seed",
        str(seed),
    ]
    with tempfile.TemporaryFile(mode="w+") as errors:
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=errors, text=True)
        try:
            line = process.stdout.readline()
            if line.strip() != "ready":
                process.wait(timeout=5)
                errors.seek(0)
                last = (errors.read().strip().splitlines() or [line.strip()])[-1]
                raise RuntimeError(f"the emulator did not start: {last}")
            yield process
        finally:
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()


# The process's own entry: ``python -m hardware.emulator``, and ``ff-gym emulate`` with it.


def outage_window(text: str) -> tuple[float, float]:
    """``START:DURATION`` (s, s) of ``--pose-outage``: START >= 0, DURATION > 0, finite."""
    start, colon, duration = text.partition(":")
    try:
        window = (float(start), float(duration)) if colon else None
    except ValueError:
        window = None
    if window is None or not all(map(math.isfinite, window)):
        raise argparse.ArgumentTypeError(f"{text!r} is not START:DURATION in seconds, e.g. 5:2")
    if window[0] < 0 or window[1] <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: START must be >= 0 and DURATION > 0 (seconds)")
    return window


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The emulator process's options."""
    parser.add_argument("--config", type=Path, default=None, help="link TOML (default: lab's)")
    for role, option in ROLE_OPTIONS.items():
        parser.add_argument(
            option,
            type=Path,
            default=None,
            help=f"publish as the {role} over a session of its own with this link TOML (its "
            "identity; a client of --listen-port's router; default: --config's session)",
        )
    endpoint = parser.add_mutually_exclusive_group(required=True)
    endpoint.add_argument(
        "--listen-port",
        type=port_number,
        help="be the router of its own graph on 127.0.0.1:PORT (tcp/, tls/ with security on)",
    )
    endpoint.add_argument(
        "--join-lab-router",
        action="store_true",
        help="join the router of --config's endpoints (publishes simulated poses there)",
    )
    add_platform_argument(parser, "the platform TOML emulated (default: REACSA's)")
    parser.add_argument(
        "--start",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 0.0),
        metavar=("X_M", "Y_M", "YAW_RAD"),
        help="where the platform starts (m, m, rad)",
    )
    add_floor_arguments(parser)
    parser.add_argument(
        "--pose-rate-hz",
        type=float,
        default=None,
        help="the motion capture's rate, Hz (a divisor of the platform's physics rate; "
        "replaces [sensors.pose] rate_hz of the platform file; default: the file's)",
    )
    parser.add_argument(
        "--pose-outage",
        type=outage_window,
        action="append",
        default=[],
        metavar="START:DURATION",
        help="no pose from START s after the emulator starts for DURATION s (repeatable; "
        "added to the platform file's [sensors.pose] outages)",
    )
    parser.add_argument(
        "--task",
        choices=SCENE_TASKS,
        default=None,
        help="run this docking task's scene: its target on the [scene] topics of --config, "
        "drawn after --start as in simulation (default: the platform alone)",
    )
    add_body_start_argument(
        parser, "with --task: place its target here instead of drawing it (a rehearsal's scenario)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the floor, the sensor noise and the scene"
    )
    parser.add_argument(
        "--duration-s", type=float, default=math.inf, help="stop after this long, s"
    )


def run_from_arguments(args: argparse.Namespace) -> None:
    """Run the emulator the options say until a signal (or ``--duration-s``): ``ready``
    first, the driver's counts last, each one line on stdout."""
    config = load_link_config(args.config)
    roles = {
        role: load_link_config(path)
        for role, path in ((r, getattr(args, f"{r}_config")) for r in ROLE_OPTIONS)
        if path is not None
    }
    if args.listen_port is not None:
        config = config.on_loopback_port(args.listen_port, listen=True)
        roles = {role: each.on_loopback_port(args.listen_port) for role, each in roles.items()}
    for each in (config, *roles.values()):
        check_before_start("emulate", each)  # a certificate fault: one line, exit 2
    if args.body_start is not None and args.task is None:
        args.parser.error("--body-start places the target of --task; give --task")
    platform = (
        load_platform(args.platform) if args.task is None else docking_platform(args.platform)
    )
    params = with_pose_schedule(platform, args.pose_rate_hz, args.pose_outage)
    floor = floor_spec(args, params)
    emulator = PlatformEmulator(
        config, tuple(args.start), floor, args.seed, params, roles, args.task, args.body_start
    )
    stopped_by: list[int] = []

    def stop(signum: int, _frame: object) -> None:
        stopped_by.append(signum)
        emulator.stop()

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, stop)
    signal.signal(signal.SIGUSR1, lambda *_: emulator.rearm_estop())
    print("ready", flush=True)
    emulator.run(args.duration_s)
    print(json.dumps({"driver": emulator.driver.counts.as_dict()}), flush=True)
    if stopped_by:  # stopped cleanly, and says by what, as every command does
        raise SystemExit(128 + stopped_by[0])


def main(argv: list[str] | None = None) -> None:
    """``python -m hardware.emulator``: the options of `add_arguments`."""
    parser = argparse.ArgumentParser(prog="ff-gym emulate", description=__doc__)
    add_arguments(parser)
    parser.set_defaults(parser=parser)
    run_from_arguments(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
