"""The other bodies on the floor, and the contacts between bodies.

A scene is the controlled platform (`ff_gym.physics.PlatformPhysics`) and any number of
`SceneBody`: a passive rigid body (no actuators) with a name, the ``[body]`` of a platform
file or of a mock-up file (mass, yaw inertia, radius and ``[body.outline]``, see
`ff_gym.params.OutlineParams`) and a start (x m, y m, yaw rad, x rate m/s, y rate m/s,
yaw rate rad/s). `load_body` reads either kind of file (a platform file's actuators are
not used: the platform stands passive). pymunk resolves the contacts between the bodies'
outlines (`collision_shape`), with its position correction spent by each body's own exact
step (`corrected_start`); `ContactRecorder` records each contact as it begins
(`ContactEvent`). A body's docking ports (`ff_gym.params.PortParams`): a probe meeting a
receptacle is a `DockingEvent`, judged against the receptacle body's capture envelope
(`ff_gym.params.CaptureEnvelope`); inside it, the two bodies latch and move as one from
then on (pymunk's joints hold them, to its solver's tolerance).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pymunk

from ff_gym.geometry import wrap_angle
from ff_gym.params import (
    BodyParams,
    CaptureEnvelope,
    OutlineParams,
    ParameterError,
    PlatformParams,
    PortParams,
    load_dataclass,
    load_platform,
)

BODIES_DIR = Path(__file__).parent / "bodies"  # the shipped mock-up files
CONTACT_SLOP_M = 1e-4  # the overlap pymunk lets stand between two bodies (its default is 0.1)
BodyState = tuple[float, float, float, float, float, float]  # x, y, yaw, x rate, y rate, yaw rate


@dataclass(frozen=True)
class BodyFile:
    """A mock-up file: a body and its name, no actuators."""

    name: str
    body: BodyParams


@dataclass(frozen=True)
class SceneBody:
    """A passive body on the floor: its `name` (unique in a scene), `body` and `start`."""

    name: str
    body: BodyParams
    start: BodyState

    def __post_init__(self) -> None:
        if len(self.start) != 6 or not all(math.isfinite(value) for value in self.start):
            raise ValueError(
                f"body {self.name!r}: start must be 6 finite numbers (x, y, yaw, x rate, "
                f"y rate, yaw rate), got {self.start!r}"
            )


def load_body(path: str | Path) -> tuple[str, BodyParams]:
    """The ``name`` and ``[body]`` of a platform file (checked whole, as `load_platform`
    checks it) or of a mock-up file (`BodyFile`: those two alone)."""
    path = Path(path)
    try:
        keys = set(tomllib.loads(path.read_text()))
    except FileNotFoundError:
        raise ParameterError(f"body file not found: {path}") from None
    except tomllib.TOMLDecodeError as error:
        raise ParameterError(f"{path}: not valid TOML ({error})") from None
    found = (
        load_dataclass(BodyFile, path, what="body file")
        if keys <= {"name", "body"}
        else (load_platform(path))
    )
    return found.name, found.body


def scene_body(path: str | Path, start: BodyState, name: str | None = None) -> SceneBody:
    """The body of the file at `path` at `start`, named `name` (default: the file's)."""
    file_name, body = load_body(path)
    return SceneBody(name or file_name, body, tuple(float(value) for value in start))


def collision_shape(body: pymunk.Body, params: BodyParams) -> pymunk.Shape:
    """`params`'s outline on `body`: a circle of its radius, or its polygon."""
    outline = params.outline
    if outline.vertices_m:
        shape: pymunk.Shape = pymunk.Poly(body, outline.vertices_m)
    else:
        shape = pymunk.Circle(body, params.radius_m)
    shape.friction = outline.friction
    shape.elasticity = outline.restitution
    return shape


def corrected_start(body: pymunk.Body, dt: float) -> BodyState:
    """`body`'s pose and velocity to start this step from: the pose moved by the contact
    solver's position correction (pymunk keeps it as a bias velocity that its own position
    update adds; spent here), the velocity the solver left."""
    velocity, spin = body.velocity, body.angular_velocity
    body.velocity = (0.0, 0.0)
    body.angular_velocity = 0.0
    pymunk.Body.update_position(body, dt)  # moves by the bias alone, and clears it
    (x, y), yaw = body.position, body.angle
    return x, y, yaw, velocity.x, velocity.y, spin


@dataclass(frozen=True)
class ContactEvent:
    """Two bodies began touching: when (s since reset, the end of the step), which (by
    name), where (a contact point, world frame, m), the contact normal (from the first body
    to the second), the normal impulse of that step's solve (N s), the closing speed at the
    point before it (m/s, positive when approaching), and the docking ports that met there
    (probe's, receptacle's: "body/port"), None when the hulls touched."""

    time_s: float
    bodies: tuple[str, str]
    point_m: tuple[float, float]
    normal: tuple[float, float]
    normal_impulse_n_s: float
    closing_speed_m_s: float
    ports: tuple[str, str] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "time_s": self.time_s,
            "bodies": list(self.bodies),
            "point_m": list(self.point_m),
            "normal": list(self.normal),
            "normal_impulse_n_s": self.normal_impulse_n_s,
            "closing_speed_m_s": self.closing_speed_m_s,
            "ports": None if self.ports is None else list(self.ports),
        }


@dataclass(frozen=True)
class DockingEvent:
    """A probe met a receptacle (each "body/port"): the probe's point off the receptacle's
    axis (m), the axes off facing each other (rad), the closing speed along the receptacle's
    axis (m/s), the yaw rates' difference (rad/s), and whether that was inside the
    receptacle body's `ff_gym.params.CaptureEnvelope`: then the two bodies latch."""

    time_s: float
    probe: str
    receptacle: str
    lateral_m: float
    misalignment_rad: float
    closing_speed_m_s: float
    yaw_rate_rad_s: float
    captured: bool

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class ContactRecorder:
    """Records a `ContactEvent` for each pair of shapes of `members` (their body's name and
    parameters) that begins touching in `space`, and a `DockingEvent` where a probe meets
    a receptacle; a capture latches the two bodies at the ports' meeting point (a pivot and
    a gear joint, after the step). ``clock()`` gives the step's end time. An exception in
    pymunk's callbacks goes to `keep` (pymunk's C callback would print and drop it)."""

    def __init__(
        self,
        space: pymunk.Space,
        members: dict[pymunk.Shape, tuple[str, BodyParams]],
        clock: Callable[[], float],
        keep: Callable[[BaseException], None],
    ):
        self.members = members
        self.events: list[ContactEvent] = []
        self.dockings: list[DockingEvent] = []
        self.latches: list[pymunk.Constraint] = []
        self._space = space
        self._clock = clock
        self._keep = keep
        self._beginning: dict[tuple[int, int], tuple[tuple[float, float], float, Any]] = {}
        space.on_collision(None, None, begin=self._begin, post_solve=self._post_solve)

    def clear(self) -> None:
        """Forget every event, and undo every latch."""
        self.events.clear()
        self.dockings.clear()
        for latch in self.latches:
            self._space.remove(latch)
        self.latches.clear()

    def _begin(self, arbiter: pymunk.Arbiter, _space: pymunk.Space, _data: Any) -> None:
        try:
            first, second = arbiter.shapes
            point = arbiter.contact_point_set.points[0].point_a
            relative = second.body.velocity_at_world_point(point) - (
                first.body.velocity_at_world_point(point)
            )
            closing = -relative.dot(arbiter.normal)
            docking = self._ports_meeting(first, second, point)
            self._beginning[id(first), id(second)] = ((point.x, point.y), closing, docking)
        except BaseException as error:
            self._keep(error)

    def _post_solve(self, arbiter: pymunk.Arbiter, _space: pymunk.Space, _data: Any) -> None:
        try:
            first, second = arbiter.shapes
            began = self._beginning.pop((id(first), id(second)), None)
            if began is None:  # touching since an earlier step
                return
            point, closing, docking = began
            normal = arbiter.normal
            event = ContactEvent(
                self._clock(),
                (self.members[first][0], self.members[second][0]),
                point,
                (normal.x, normal.y),
                abs(arbiter.total_impulse.dot(normal)),
                closing,
                None if docking is None else (docking.probe, docking.receptacle),
            )
            self.events.append(event)
        except BaseException as error:
            self._keep(error)

    def _ports_meeting(
        self, first: pymunk.Shape, second: pymunk.Shape, point: pymunk.Vec2d
    ) -> DockingEvent | None:
        """The docking of a probe of one shape's body with a receptacle of the other's
        whose point lies within its envelope's reach of `point`; None if none does."""
        for probe_shape, receptacle_shape in ((first, second), (second, first)):
            probe_name, probe_body = self.members[probe_shape]
            receptacle_name, receptacle_body = self.members[receptacle_shape]
            envelope = receptacle_body.capture
            for receptacle in receptacle_body.ports:
                if receptacle.kind != "receptacle":
                    continue
                mouth = receptacle_shape.body.local_to_world(receptacle.position_m)
                if (point - mouth).length > envelope.reach_m:
                    continue
                for probe in probe_body.ports:
                    if probe.kind == "probe":
                        docking = _docking(
                            probe_shape.body,
                            f"{probe_name}/{probe.name}",
                            probe,
                            receptacle_shape.body,
                            f"{receptacle_name}/{receptacle.name}",
                            receptacle,
                            envelope,
                            self._clock(),
                        )
                        self.dockings.append(docking)
                        if docking.captured:
                            self._space.add_post_step_callback(
                                self._latch, docking, probe_shape.body, receptacle_shape.body, mouth
                            )
                        return docking
        return None

    def _latch(
        self,
        space: pymunk.Space,
        _key: Any,
        probe: pymunk.Body,
        receptacle: pymunk.Body,
        at: pymunk.Vec2d,
    ) -> None:
        """Join the two bodies where the ports met: no relative motion from now on."""
        pivot = pymunk.PivotJoint(probe, receptacle, at)
        gear = pymunk.GearJoint(probe, receptacle, receptacle.angle - probe.angle, 1.0)
        for joint in (pivot, gear):
            joint.collide_bodies = False
            space.add(joint)
            self.latches.append(joint)


def _docking(
    probe_body: pymunk.Body,
    probe_label: str,
    probe: PortParams,
    receptacle_body: pymunk.Body,
    receptacle_label: str,
    receptacle: PortParams,
    envelope: CaptureEnvelope,
    time_s: float,
) -> DockingEvent:
    """How the probe meets the receptacle now, judged against `envelope`."""
    tip = probe_body.local_to_world(probe.position_m)
    mouth = receptacle_body.local_to_world(receptacle.position_m)
    axis_rad = receptacle_body.angle + receptacle.axis_rad
    axis = pymunk.Vec2d(math.cos(axis_rad), math.sin(axis_rad))
    lateral = abs(axis.cross(tip - mouth))
    misalignment = abs(wrap_angle(probe_body.angle + probe.axis_rad - axis_rad - math.pi))
    relative = probe_body.velocity_at_world_point(tip) - receptacle_body.velocity_at_world_point(
        tip
    )
    closing = -relative.dot(axis)
    yaw_rate = abs(probe_body.angular_velocity - receptacle_body.angular_velocity)
    captured = (
        lateral <= envelope.lateral_m
        and misalignment <= envelope.misalignment_rad
        and closing <= envelope.closing_speed_m_s
        and yaw_rate <= envelope.yaw_rate_rad_s
    )
    return DockingEvent(
        time_s, probe_label, receptacle_label, lateral, misalignment, closing, yaw_rate, captured
    )


def stack_params(
    platform: PlatformParams, other: BodyParams, relative: tuple[float, float, float]
) -> PlatformParams:
    """The platform and `other` latched at `relative` (the other's centre and yaw in the
    platform's body frame: m, m, rad) as one platform: its body about the stack's centre of
    mass (mass, yaw inertia by the parallel-axis theorem, a radius bounding both, a circle
    outline, no ports), its thrusters' mount points moved to that centre, its start box
    shrunk to keep the stack's rim on the floor; the rest the platform's. The stack's
    frame is the platform's, moved to the centre of mass (`stack_centre_m`)."""
    mass = platform.body.mass_kg + other.mass_kg
    cx, cy = stack_centre_m(platform.body, other, relative)
    dx, dy = relative[0] - cx, relative[1] - cy
    inertia = float(
        platform.body.yaw_inertia_kg_m2
        + platform.body.mass_kg * (cx * cx + cy * cy)
        + other.yaw_inertia_kg_m2
        + other.mass_kg * (dx * dx + dy * dy)
    )
    radius = max(math.hypot(cx, cy) + platform.body.radius_m, math.hypot(dx, dy) + other.radius_m)
    body = BodyParams(mass, inertia, radius, OutlineParams())
    units = tuple(
        dataclasses.replace(unit, mount_point=(unit.mount_point[0] - cx, unit.mount_point[1] - cy))
        for unit in platform.thrusters.units
    )
    floor = platform.floor
    start_half = tuple(
        min(half, size / 2 - radius) for half, size in zip(floor.start_half_extent_m, floor.size_m)
    )
    return dataclasses.replace(
        platform,
        name=f"{platform.name}+stack",
        body=body,
        thrusters=dataclasses.replace(platform.thrusters, units=units),
        floor=dataclasses.replace(floor, start_half_extent_m=start_half),
    )


def stack_centre_m(
    platform: BodyParams, other: BodyParams, relative: tuple[float, float, float]
) -> tuple[float, float]:
    """The stack's centre of mass in the platform's body frame (m)."""
    share = other.mass_kg / (platform.mass_kg + other.mass_kg)
    return share * relative[0], share * relative[1]
