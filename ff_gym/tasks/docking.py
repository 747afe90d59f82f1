"""Docking: capture a passive target drifting on the floor, then bring the stack to rest.

`DockTask` (``dock``, `FloatingPlatformDock-v0`): a target mock-up (`TARGET_FILE`, a square
dummy with a receptacle) floats on the floor beside the platform, drifting up to
`MAX_DRIFT_M_S` and turning up to `MAX_TURN_RAD_S`; the platform carries a probe
(its platform file's first ``probe`` port; `PROBE_OVERRIDES` gives REACSA one on its
rim). The episode is drawn from the env's generator after the platform's start (at rest,
anywhere in the floor's start box, any heading): the receptacle's mouth 1.0-1.5 m from the
platform's centre, turned toward it within `FACING_RAD`, the target wholly on the floor
with a margin. The debris variant (``debris``, `FloatingPlatformDebris-v0`) is the same with
the target tumbling at 3-6 deg/s (`TUMBLE_RAD_S`): the platform must match its spin to
capture it (the envelope allows 2 deg/s apart) and then bring the spinning stack to rest.

The episode's two targets, judged in order (`DockingCourse`):

1. **Capture.** The reference is the docked pose: the platform's pose with its probe's tip
   `DEPTH_M` inside the receptacle's mouth and the two axes facing, moving with the
   target (its rigid velocity at that pose). The probe meeting the receptacle inside the
   target's capture envelope (``[body.capture]`` of its file: lateral offset, misalignment,
   closing speed, relative yaw rate) latches the two bodies (`ff_gym.scene`): the target
   is passed and pays the reward's ``waypoint_bonus``.
2. **Hold.** The reference is the stack at rest where it is: its speed under 1 cm/s and yaw
   rate under 0.5 deg/s for 10 s in a row (``capture`` success set) is success, and ends
   the episode.

Failure (terminated, the reward's ``failure_penalty``): any contact before capture that is
not the ports meeting inside the envelope (``info["docking"]["failure"]`` says which: a
hull touching, or the ports meeting outside the envelope and which bound), leaving the
floor, or, once captured, the stack's target leaving it (`STACK_LEFT_FLOOR`). The time
limit (120 s) truncates, and so does the passive target's rim crossing the floor's edge
before the capture (``info["docking"]["ended"]``, `TARGET_LEFT_FLOOR`): a sloped floor can
carry it off (its pull, g times the slope, outgrows the drawn drift within the episode),
and that is the scenario's end, not the platform's failure.

The observation's reference is the docked pose (then the stack at rest) as the platform's
sensors see the target: the target's pose through motion capture (the platform's own noise
model), filtered by `ff_gym.estimation.StateEstimator` as a body without actuators. The
task's 6 entries are that estimate: the receptacle's mouth (x, y, m), its axis heading
(rad), the target's velocity (x, y, m/s) and yaw rate (rad/s); in the body frame of the
learning stack (`body_frame_extra`) the mouth relative to the platform, the heading relative
to its yaw, the velocity rotated into it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ff_gym.disturbances import Disturbance
from ff_gym.estimation import StateEstimator
from ff_gym.geometry import body_to_world, world_to_body, wrap_angle
from ff_gym.params import BodyParams, CaptureEnvelope, PlatformParams, PortParams, load_platform
from ff_gym.scene import BODIES_DIR, SceneBody, load_body, stack_centre_m, stack_params
from ff_gym.tasks.base import SceneOutcome, TaskError, WithoutReference, as_state
from ff_gym.tasks.course import PLACEMENT_TRIES, Course, CourseError
from ff_gym.tasks.success import SuccessSet, SuccessThresholds

TARGET_FILE = BODIES_DIR / "square_target.toml"
TARGET_NAME = "target"
# REACSA carries no probe: this gives it one on its rim, facing its +x axis.
PROBE_OVERRIDES = {
    "body.ports": [{"name": "probe", "position_m": [0.35, 0.0], "axis_rad": 0.0, "kind": "probe"}]
}
MAX_DRIFT_M_S = 0.02
MAX_TURN_RAD_S = math.radians(2.0)
TUMBLE_RAD_S = (math.radians(3.0), math.radians(6.0))  # the debris variant's target spins
STANDOFF_M = (1.0, 1.5)  # the receptacle's mouth from the platform's centre at the start
FACING_RAD = math.pi / 4  # the receptacle faces the platform within this at the start
FLOOR_MARGIN_M = 0.3  # the target's rim this far inside the floor's edge at the start
DEPTH_M = 0.005  # the docked pose's probe tip inside the mouth: the approach closes
# How a failure line begins (`info["docking"]["failure"]`): its kind, for a caller to count.
OUTSIDE_ENVELOPE = "the ports met outside the capture envelope"
AWAY_FROM_PORTS = "contact away from the ports"
TARGET_LEFT_FLOOR = "the target left the floor"  # how ``info["docking"]["ended"]`` begins
STACK_LEFT_FLOOR = "the stack left the floor"  # a failure: the captured target's rim off it
NEVER = SuccessThresholds(0.0, 0.0, 0.0, 0.0)  # a target passed by capture, not by errors
HOLD = SuccessSet(
    "capture",
    SuccessThresholds(math.inf, 0.01, math.inf, math.radians(0.5)),
    hold_s=10.0,
    waypoint=NEVER,
    source="the docking task: capture inside the envelope, then the stack under 1 cm/s "
    "and 0.5 deg/s for 10 s",
)


def docking_platform(path: str | Path | None = None) -> PlatformParams:
    """The platform file at `path` (None: the shipped REACSA) as the docking tasks fly it:
    with its own probe, or `PROBE_OVERRIDES`'s where it has none."""
    params = load_platform(path)
    return params if port_of(params.body, "probe") else load_platform(path, PROBE_OVERRIDES)


def port_of(body: BodyParams, kind: str) -> PortParams | None:
    """The first port of `kind` on `body`, or None."""
    return next((port for port in body.ports if port.kind == kind), None)


def missing_port(kind: str, owner: str) -> TaskError:
    """The error of a body without the port the dock task needs."""
    return TaskError(
        f"the dock task needs a {kind} port on {owner}: a [[body.ports]] table with "
        f'kind = "{kind}" in its file (FloatingPlatformDock-v0 gives REACSA one)'
    )


def docked_pose(
    target: np.ndarray, receptacle: PortParams, probe: PortParams, depth_m: float = DEPTH_M
) -> tuple[float, float, float]:
    """The platform's pose (x, y, yaw) with its `probe` tip `depth_m` inside the
    `receptacle` of a target at pose `target` (x, y, yaw), the axes facing."""
    tx, ty, tyaw = target[0], target[1], target[2]
    mx, my = body_to_world(*receptacle.position_m, tyaw)
    axis = tyaw + receptacle.axis_rad
    tip_x = tx + mx - depth_m * math.cos(axis)
    tip_y = ty + my - depth_m * math.sin(axis)
    yaw = axis + math.pi - probe.axis_rad
    px, py = body_to_world(*probe.position_m, yaw)
    return tip_x - px, tip_y - py, yaw


def rigid_velocity(target: np.ndarray, point: tuple[float, float]) -> tuple[float, float]:
    """The velocity (m/s) of the world `point` moving with a body in state `target`
    (x, y, yaw, x rate, y rate, yaw rate)."""
    x, y, _, vx, vy, rate = target[:6]
    return vx - rate * (point[1] - y), vy + rate * (point[0] - x)


@dataclass(frozen=True)
class StackFrame:
    """The platform latched to the target as one platform (``params``, `stack_params`),
    and a platform's state seen as the stack's and back (rigid body): ``offset_m`` is the
    stack's centre in the platform's body frame (m). The stack's yaw, yaw rate and wheel
    are the platform's; its pose and velocity are its centre's."""

    params: PlatformParams
    offset_m: tuple[float, float]

    @classmethod
    def docked(cls, platform: PlatformParams, task: DockTask) -> StackFrame:
        """The stack of `platform` and the task's target, latched at the docked pose
        (`docked_pose`)."""
        px, py, pyaw = docked_pose(np.zeros(3), task.receptacle, task.probe)
        relative = (*world_to_body(-px, -py, pyaw), -pyaw)
        params = stack_params(platform, task.target, relative)
        return cls(params, stack_centre_m(platform.body, task.target, relative))

    def measurement(self, measured: Sequence[float]) -> np.ndarray:
        """The measurement (x, y, yaw, wheel speed: the first four entries of `measured`,
        a measurement or an observation) with the pose moved to the stack's centre."""
        seen = np.array(measured[:4], dtype=float)
        dx, dy = body_to_world(*self.offset_m, seen[2])
        seen[0] += dx
        seen[1] += dy
        return seen

    def rates(self, platform_state: Sequence[float]) -> tuple[float, float, float]:
        """The stack centre's velocity and yaw rate (m/s, rad/s) of the platform's state."""
        dx, dy = body_to_world(*self.offset_m, platform_state[2])
        centre = (platform_state[0] + dx, platform_state[1] + dy)
        return (*rigid_velocity(platform_state, centre), float(platform_state[5]))

    def platform_state(self, stack_state: Sequence[float]) -> tuple[float, ...]:
        """The platform's state (7: x, y, yaw, x rate, y rate, yaw rate, wheel speed) of
        the stack's (its centre's, in the same order)."""
        dx, dy = body_to_world(*self.offset_m, stack_state[2])
        x, y = stack_state[0] - dx, stack_state[1] - dy
        vx, vy = rigid_velocity(stack_state, (x, y))
        return (x, y, float(stack_state[2]), vx, vy, float(stack_state[5]), float(stack_state[6]))


def outside_envelope(docking: dict[str, Any], envelope: CaptureEnvelope) -> str:
    """Which bounds of `envelope` a docking event (`ff_gym.scene.DockingEvent.as_dict`)
    broke, as one line."""
    bounds = (
        ("lateral offset", "lateral_m", "m"),
        ("misalignment", "misalignment_rad", "rad"),
        ("closing speed", "closing_speed_m_s", "m/s"),
        ("relative yaw rate", "yaw_rate_rad_s", "rad/s"),
    )  # the event's fields and the envelope's share their names
    broken = [
        f"{name} {docking[key]:.3f} {unit} > {getattr(envelope, key):.3f}"
        for name, key, unit in bounds
        if docking[key] > getattr(envelope, key)
    ]
    return f"{OUTSIDE_ENVELOPE}: {', '.join(broken)}"


@dataclass(frozen=True, eq=False)
class DockingCourse(Course):
    """A docking episode's course: its targets move with the target body's estimate.

    `start` and `observe` take the target's motion-capture pose (at reset, then each
    step); ``live`` holds the estimate, the docked pose, the passive body's zero input
    (``no_input``) and, from the capture on, its docking event (``capture``, kept by
    `DockTask.observe_scene`). Target 0 is the docked pose, target 1 the stack at rest.
    """

    receptacle: PortParams | None = None
    probe: PortParams | None = None
    estimator: StateEstimator | None = None
    wheel_speed_rad_s: float = 0.0
    live: dict[str, Any] = field(default_factory=dict)

    def observe(self, measured: tuple[float, float, float], fresh: bool) -> None:
        """One step of the target's motion-capture pose (x, y, yaw)."""
        self.estimator.step((*measured, 0.0), self.live["no_input"], fresh=fresh)
        self._refresh()

    def start(self, measured: tuple[float, float, float]) -> None:
        """The first measurement of the target (at reset)."""
        self.estimator.reset((*measured, 0.0))
        self._refresh()

    def _refresh(self) -> None:
        target = self.estimator.state[:6]
        x, y, yaw = docked_pose(target, self.receptacle, self.probe)
        vx, vy = rigid_velocity(target, (x, y))
        self.live["target"] = target
        self.live["docked"] = (x, y, yaw, vx, vy, target[5], self.wheel_speed_rad_s)

    def target_entries(self) -> tuple[float, ...]:
        """The task's observation entries (world frame; see the module docstring)."""
        target = self.live["target"]
        mx, my = body_to_world(*self.receptacle.position_m, target[2])
        axis = wrap_angle(target[2] + self.receptacle.axis_rad)
        return (target[0] + mx, target[1] + my, axis, target[3], target[4], target[5])

    def reference_at(self, time_s: float, target: int) -> tuple[float, ...]:
        docked = self.live["docked"]
        if target == 0:
            return docked
        x, y, yaw = docked[:3]
        return (x, y, yaw, 0.0, 0.0, 0.0, self.wheel_speed_rad_s)


@dataclass(frozen=True)
class DockTask(WithoutReference):
    """Capture the drifting target, then hold the stack at rest (see the module)."""

    platform: PlatformParams
    target: BodyParams
    probe: PortParams | None  # None: the platform has none (`check_platform` refuses it)
    receptacle: PortParams
    name: str = "dock"
    turn_rad_s: tuple[float, float] = (0.0, MAX_TURN_RAD_S)  # the target's yaw rate's size
    terminate_on_success: bool = True
    random_start: bool = True
    episode_s: float = 120.0
    success_sets: dict[str, SuccessSet] = field(default_factory=lambda: {"capture": HOLD})
    extra_observation_size: int = 6
    follows_reference: bool = False

    @classmethod
    def for_platform(cls, params: PlatformParams, **fields: Any) -> DockTask:
        """The task for `params` (its first probe) and the shipped target; `fields` as the
        class's (``name``, ``turn_rad_s``)."""
        _, target = load_body(TARGET_FILE)
        receptacle = port_of(target, "receptacle")
        if receptacle is None:
            raise missing_port("receptacle", f"the target ({TARGET_FILE.name})")
        return cls(params, target, port_of(params.body, "probe"), receptacle, **fields)

    def check_platform(self, params: PlatformParams) -> None:
        """TaskError unless the platform of `params` carries a probe."""
        if port_of(params.body, "probe") is None:
            raise missing_port("probe", f"the platform {params.name!r}")

    def stack_frame(self, params: PlatformParams) -> StackFrame:
        """The platform of `params` latched to the target at the docked pose."""
        return StackFrame.docked(params, self)

    # ------------------------------------------------------------------- the episode

    def sample_start(self, rng: np.random.Generator, wheel_speed: float) -> tuple[float, ...]:
        half_x, half_y = self.platform.floor.start_half_extent_m
        pose = rng.uniform((-half_x, -half_y, -math.pi), (half_x, half_y, math.pi))
        return as_state(pose, "start", wheel_speed)

    def draw_bodies(self, rng: np.random.Generator, start: tuple[float, ...]) -> list[SceneBody]:
        """The target, drawn after the platform's `start` (see the module docstring)."""
        half_x, half_y = self.platform.floor.fence_m(self.target.radius_m + FLOOR_MARGIN_M)
        mouth_from_centre = math.hypot(*self.receptacle.position_m)
        for _ in range(PLACEMENT_TRIES):
            distance = rng.uniform(*STANDOFF_M)
            bearing = rng.uniform(-math.pi, math.pi)
            facing = rng.uniform(-FACING_RAD, FACING_RAD)
            mouth_x = start[0] + distance * math.cos(bearing)
            mouth_y = start[1] + distance * math.sin(bearing)
            axis = bearing + math.pi + facing  # toward the platform, give or take
            yaw = axis - self.receptacle.axis_rad
            mx, my = body_to_world(*self.receptacle.position_m, yaw)
            x, y = mouth_x - mx, mouth_y - my
            apart = math.hypot(x - start[0], y - start[1])
            clear = apart > self.target.radius_m + self.platform.body.radius_m + mouth_from_centre
            if abs(x) <= half_x and abs(y) <= half_y and clear:
                speed = rng.uniform(0.0, MAX_DRIFT_M_S)
                heading = rng.uniform(-math.pi, math.pi)
                turn = rng.uniform(*self.turn_rad_s) * float(rng.choice((-1.0, 1.0)))
                drift = (speed * math.cos(heading), speed * math.sin(heading))
                return [SceneBody(TARGET_NAME, self.target, (x, y, yaw, *drift, turn))]
        raise CourseError(
            f"no place for the target {STANDOFF_M} m from the start ({start[0]:.2f}, "
            f"{start[1]:.2f}) after {PLACEMENT_TRIES} draws"
        )

    def course(
        self,
        rng: np.random.Generator,
        start: tuple[float, ...],
        goal: tuple[float, ...] | None,
        wheel_speed: float,
    ) -> DockingCourse:
        if goal is not None:
            raise TaskError("the dock task's goal is the target's port; it takes no goal_state")
        passive = dataclasses.replace(self.platform, body=self.target)
        course = DockingCourse(
            np.zeros((2, 7)),
            receptacle=self.receptacle,
            probe=self.probe,
            estimator=StateEstimator(passive),
            wheel_speed_rad_s=wheel_speed,
        )
        course.live["no_input"] = np.zeros(1 + self.platform.thrusters.count)
        return course

    def observe_scene(
        self, course: DockingCourse, extra: dict[str, Any], reset: bool = False
    ) -> SceneOutcome:
        """The target's estimate moved by this step's measurement, and the step's contacts
        judged: the capture, or the first contact that fails the episode."""
        measured = extra.get("measured_bodies", {}).get(TARGET_NAME)
        if measured is None:
            raise TaskError(
                f"the {self.name} task needs a body named {TARGET_NAME!r} on the floor; the "
                f"bodies given are {sorted(extra.get('measured_bodies', {}))}"
            )
        if reset:
            course.start(measured)
            return SceneOutcome()
        course.observe(measured, extra["measured_bodies_fresh"][TARGET_NAME])
        capture = course.live.get("capture")
        # judged on the truth where the plant has it, else on what motion capture sees
        off_floor = self._off_floor(extra.get("bodies", {}).get(TARGET_NAME, measured))
        if capture is not None:  # latched: the pair's contacts are the stack's own
            failure = None if off_floor is None else f"{STACK_LEFT_FLOOR}: {off_floor}"
            return SceneOutcome(capture=capture, failure=failure)
        for docking in extra["dockings"]:
            if docking["captured"]:
                course.live["capture"] = docking
                return SceneOutcome(captured=True, capture=docking)
            return SceneOutcome(failure=outside_envelope(docking, self.target.capture))
        for contact in extra["contacts"]:
            if contact["ports"] is None:
                return SceneOutcome(
                    failure=f"{AWAY_FROM_PORTS} at {contact['time_s']:.2f} s "
                    f"(closing at {contact['closing_speed_m_s']:.3f} m/s)"
                )
        return SceneOutcome(ended=off_floor)

    def _off_floor(self, target: Any) -> str | None:
        """`TARGET_LEFT_FLOOR` and where, if the rim of the target at `target` (x, y, ...)
        is past the floor's edge."""
        half_x, half_y = self.platform.floor.fence_m(self.target.radius_m)
        if abs(target[0]) <= half_x and abs(target[1]) <= half_y:
            return None
        return f"{TARGET_LEFT_FLOOR} at ({target[0]:.2f}, {target[1]:.2f}) m"

    def extra_observation(self, course: Course, target: int) -> tuple[float, ...]:
        return course.target_entries()

    def body_frame_extra(self, extra: np.ndarray, pose: np.ndarray) -> np.ndarray:
        x, y, yaw = np.moveaxis(pose, -1, 0)
        dx, dy = world_to_body(extra[..., 0] - x, extra[..., 1] - y, yaw, np)
        vx, vy = world_to_body(extra[..., 3], extra[..., 4], yaw, np)
        heading = wrap_angle(extra[..., 2] - yaw)
        return np.stack((dx, dy, heading, vx, vy, extra[..., 5]), axis=-1)

    def default_goal(self, wheel_speed: float) -> tuple[float, ...]:
        return as_state((0.0, 0.0, 0.0), "goal", wheel_speed)

    def disturbances(self) -> list[Disturbance]:
        return []
