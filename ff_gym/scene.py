"""The other bodies on the floor, and the contacts between bodies.

A scene is the controlled platform (`ff_gym.physics.PlatformPhysics`) and any number of
`SceneBody`: a passive rigid body (no actuators) with a name, the ``[body]`` of a platform
file or of a mock-up file (mass, yaw inertia, radius and ``[body.outline]``, see
`ff_gym.params.OutlineParams`) and a start (x m, y m, yaw rad, x rate m/s, y rate m/s,
yaw rate rad/s). `load_body` reads either kind of file (a platform file's actuators are
not used: the platform stands passive). pymunk resolves the contacts between the bodies'
outlines (`collision_shape`), with its position correction spent by each body's own exact
step (`corrected_start`); `ContactRecorder` records each contact as it begins
(`ContactEvent`).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pymunk

from ff_gym.params import BodyParams, ParameterError, load_dataclass, load_platform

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
    to the second), the normal impulse of that step's solve (N s) and the closing speed at
    the point before it (m/s, positive when approaching)."""

    time_s: float
    bodies: tuple[str, str]
    point_m: tuple[float, float]
    normal: tuple[float, float]
    normal_impulse_n_s: float
    closing_speed_m_s: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "time_s": self.time_s,
            "bodies": list(self.bodies),
            "point_m": list(self.point_m),
            "normal": list(self.normal),
            "normal_impulse_n_s": self.normal_impulse_n_s,
            "closing_speed_m_s": self.closing_speed_m_s,
        }


class ContactRecorder:
    """Records a `ContactEvent` for each pair of shapes of `names` that begins touching in
    `space`; ``clock()`` gives the step's end time. An exception in pymunk's callbacks
    goes to `keep` (pymunk's C callback would print and drop it)."""

    def __init__(
        self,
        space: pymunk.Space,
        names: dict[pymunk.Shape, str],
        clock: Callable[[], float],
        keep: Callable[[BaseException], None],
    ):
        self.names = names
        self.events: list[ContactEvent] = []
        self._clock = clock
        self._keep = keep
        self._beginning: dict[tuple[int, int], tuple[tuple[float, float], float]] = {}
        space.on_collision(None, None, begin=self._begin, post_solve=self._post_solve)

    def _begin(self, arbiter: pymunk.Arbiter, _space: pymunk.Space, _data: Any) -> None:
        try:
            first, second = arbiter.shapes
            point = arbiter.contact_point_set.points[0].point_a
            relative = second.body.velocity_at_world_point(point) - (
                first.body.velocity_at_world_point(point)
            )
            closing = -relative.dot(arbiter.normal)
            self._beginning[id(first), id(second)] = ((point.x, point.y), closing)
        except BaseException as error:
            self._keep(error)

    def _post_solve(self, arbiter: pymunk.Arbiter, _space: pymunk.Space, _data: Any) -> None:
        try:
            first, second = arbiter.shapes
            began = self._beginning.pop((id(first), id(second)), None)
            if began is None:  # touching since an earlier step
                return
            point, closing = began
            normal = arbiter.normal
            event = ContactEvent(
                self._clock(),
                (self.names[first], self.names[second]),
                point,
                (normal.x, normal.y),
                abs(arbiter.total_impulse.dot(normal)),
                closing,
            )
            self.events.append(event)
        except BaseException as error:
            self._keep(error)
