"""Several bodies on one floor: the platform and passive bodies in one pymunk space, their
contacts resolved by pymunk and recorded, every body on the floor's slope."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from ff_gym.floor import flat_heightmap, planar_heightmap
from ff_gym.model import PlatformModel
from ff_gym.params import PLATFORMS_DIR, OutlineParams, ParameterError, PortParams, load_platform
from ff_gym.physics import PhysicsOptions, PlatformPhysics
from ff_gym.scene import (
    BODIES_DIR,
    SceneBody,
    load_body,
    scene_body,
    stack_centre_m,
    stack_params,
)
from ff_gym.simulated_plant import SimulatedPlant

PARAMS = load_platform()
CLOSED = np.zeros(8)  # every valve's thrust 0: the platform coasts
TARGET_KG, TARGET_INERTIA = 100.0, 5.0


def with_outline(friction: float, restitution: float):
    body = dataclasses.replace(PARAMS.body, outline=OutlineParams((), friction, restitution))
    return dataclasses.replace(PARAMS, body=body)


def target(params, start, name="target") -> SceneBody:
    body = dataclasses.replace(params.body, mass_kg=TARGET_KG, yaw_inertia_kg_m2=TARGET_INERTIA)
    return SceneBody(name, body, start)


def coast(physics: PlatformPhysics, steps: int) -> None:
    for _ in range(steps):
        physics.valves.hold()
        physics.step(0.0)


def momenta(physics: PlatformPhysics) -> tuple[np.ndarray, float]:
    """Linear momentum (N s) and angular momentum about the origin (N m s) of both bodies."""
    total_p, total_l = np.zeros(2), 0.0
    bodies = [(physics.state[:6], PARAMS.body.mass_kg, PARAMS.body.yaw_inertia_kg_m2)]
    bodies += [(state, TARGET_KG, TARGET_INERTIA) for state in physics.others.values()]
    for (x, y, _, vx, vy, spin), mass, inertia in bodies:
        total_p += mass * np.array([vx, vy])
        total_l += inertia * spin + mass * (x * vy - y * vx)
    return total_p, total_l


def test_a_body_that_never_touches_leaves_the_platforms_steps_bit_for_bit():
    alone = PlatformPhysics(PARAMS, planar_heightmap(PARAMS.floor, (4e-4, -3e-4)), PhysicsOptions())
    scene = PlatformPhysics(PARAMS, planar_heightmap(PARAMS.floor, (4e-4, -3e-4)), PhysicsOptions())
    start = (0.2, -0.4, 0.3, 0.01, -0.02, 0.05, 27.2)
    thrust = np.full(8, PARAMS.thrusters.nominal_thrust_n)
    alone.reset(start, thrust)
    scene.reset(start, thrust, [target(PARAMS, (2.0, 1.5, 0.0, 0.0, 0.0, 0.0))])
    rng = np.random.default_rng(3)
    for k in range(600):
        valves = tuple(rng.random(8) < 0.3) if k % 10 == 0 else None
        for physics in (alone, scene):
            physics.valves.command(valves) if valves else physics.valves.hold()
            physics.step(0.1 * np.sin(k / 50))
        assert alone.state == scene.state, k
    assert scene.contacts == []


@pytest.mark.parametrize("restitution", [0.0, 1.0])
def test_a_contact_conserves_momentum_and_restitution_sets_the_rebound(restitution):
    params = with_outline(friction=0.5, restitution=restitution)
    physics = PlatformPhysics(params, flat_heightmap(PARAMS.floor), PhysicsOptions())
    speed = 0.05
    physics.reset(
        (0.0, 0.0, 0.0, speed, 0.0, 0.0, 0.0), CLOSED, [target(params, (1.0, 0.1, 0, 0, 0, 0))]
    )
    p0, l0 = momenta(physics)
    coast(physics, 2000)
    p1, l1 = momenta(physics)
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-12 * np.abs(p0).max())
    scale = PARAMS.body.mass_kg * speed * 2 * PARAMS.body.radius_m
    assert abs(l1 - l0) < 1e-4 * scale  # pymunk's position correction moves the bodies a little
    (event,) = physics.contacts
    normal = np.array(event.normal)
    platform, other = np.array(physics.state[3:5]), np.array(physics.others["target"][3:5])
    separating = (other - platform) @ normal  # along the normal after the contact
    closing = speed * normal[0]
    assert event.closing_speed_m_s == pytest.approx(closing, rel=1e-9)
    assert separating == pytest.approx(restitution * closing, abs=2e-4)
    reduced_kg = PARAMS.body.mass_kg * TARGET_KG / (PARAMS.body.mass_kg + TARGET_KG)
    expected = reduced_kg * (1 + restitution) * closing
    assert event.normal_impulse_n_s == pytest.approx(expected, rel=0.02)


def test_each_contact_is_one_event_with_its_time_bodies_point_and_normal():
    params = with_outline(friction=0.0, restitution=0.0)
    physics = PlatformPhysics(params, flat_heightmap(PARAMS.floor), PhysicsOptions())
    gap_m, speed = 0.3, 0.04  # circles' rims 0.3 m apart, closing at 4 cm/s
    start = 2 * PARAMS.body.radius_m + gap_m
    physics.reset((0, 0, 0, speed, 0, 0, 0), CLOSED, [target(params, (start, 0, 0, 0, 0, 0))])
    coast(physics, 1500)  # touches after 7.5 s, then both move on together
    (event,) = physics.contacts
    assert event.bodies == ("REACSA", "target")
    assert event.time_s == pytest.approx(gap_m / speed, abs=2 * PARAMS.rates.physics_dt_s)
    np.testing.assert_allclose(event.normal, (1.0, 0.0), atol=1e-9)
    assert event.point_m[1] == pytest.approx(0.0, abs=1e-9)
    assert event.point_m[0] == pytest.approx(PARAMS.body.radius_m + gap_m, abs=1e-3)


def test_a_polygon_outline_is_hit_on_its_face():
    _, square = load_body(BODIES_DIR / "square_target.toml")
    physics = PlatformPhysics(PARAMS, flat_heightmap(PARAMS.floor), PhysicsOptions())
    other = SceneBody("square", square, (1.0, 0.0, 0.0, -0.03, 0.0, 0.0))  # its face at x = 0.75
    physics.reset((0, 0.1, 0, 0, 0, 0, 0), CLOSED, [other])
    coast(physics, 1500)
    (event,) = physics.contacts
    assert event.bodies == ("REACSA", "square")
    np.testing.assert_allclose(event.normal, (1.0, 0.0), atol=1e-9)  # the face's normal
    assert event.point_m[1] == pytest.approx(0.1, abs=1e-3)  # where the circle meets it


def test_the_floors_slope_acts_on_every_body():
    slope = (6e-4, -8e-4)
    physics = PlatformPhysics(PARAMS, planar_heightmap(PARAMS.floor, slope), PhysicsOptions())
    physics.reset((0, 0, 0, 0, 0, 0, 27.2), CLOSED, [target(PARAMS, (1.5, 1.0, 0, 0, 0, 0))])
    steps = 1000
    coast(physics, steps)
    time_s, g = steps * PARAMS.rates.physics_dt_s, PARAMS.floor.gravity_m_s2
    for vx, vy in (physics.state[3:5], physics.others["target"][3:5]):
        np.testing.assert_allclose((vx / time_s, vy / time_s), (-g * slope[0], -g * slope[1]))


def test_a_mock_up_file_and_a_platform_file_each_give_a_body():
    name, square = load_body(BODIES_DIR / "square_target.toml")
    assert name == "square-target" and len(square.outline.vertices_m) == 4
    hexa_file = PLATFORMS_DIR / "hexa.toml"
    hexa = scene_body(hexa_file, (0, 0, 0, 0, 0, 0), name="second")
    assert hexa.name == "second" and hexa.body == load_platform(hexa_file).body


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[body]\nmass_kg = 1.0\nyaw_inertia_kg_m2 = 1.0\nradius_m = 0.3\n", "name: missing"),
        ('name = "x"\n[body]\nmass_kg = 1.0\nyaw_inertia_kg_m2 = 1.0\n', "body.radius_m: missing"),
        (
            'name = "x"\n[body]\nmass_kg = 1.0\nyaw_inertia_kg_m2 = 1.0\nradius_m = 0.3\n'
            "[body.outline]\nvertices_m = [[0.1, 0.0], [0.0, 0.1], [0.1, 0.1], [0.0, 0.0]]\n",
            "body.outline.vertices_m: must be a convex polygon",
        ),
        (
            'name = "x"\n[body]\nmass_kg = 1.0\nyaw_inertia_kg_m2 = 1.0\nradius_m = 0.1\n'
            "[body.outline]\nvertices_m = [[0.2, 0.0], [0.0, 0.2], [-0.2, 0.0]]\n",
            "lies past radius_m",
        ),
        (
            'name = "x"\n[body]\nmass_kg = 1.0\nyaw_inertia_kg_m2 = 1.0\nradius_m = 0.3\n'
            "[body.outline]\nrestitution = 1.5\n",
            "body.outline.restitution: must lie in [0, 1]",
        ),
    ],
)
def test_a_bad_body_file_is_one_error_naming_the_key(tmp_path, text, message):
    path = tmp_path / "body.toml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=message.replace("[", r"\[")):
        load_body(path)


def test_the_plant_steps_the_scene_and_reports_bodies_and_contacts():
    plant = SimulatedPlant(PARAMS, "flat")
    other = target(PARAMS, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    episode = plant.episode_options({"bodies": [other]}, ())
    step = plant.reset(np.random.default_rng(0), (0, 0, 0, 0.05, 0, 0, 27.2), episode)
    assert step.extra["bodies"] == {"target": other.start} and step.extra["contacts"] == []
    assert step.extra["dockings"] == []  # no ports on either body
    began = []
    for _ in range(1000):
        step = plant.step(0.0, None)
        began += step.extra["contacts"]
    assert [event["bodies"] for event in began] == [["REACSA", "target"]]
    assert step.extra["bodies"]["target"][3] > 0.0  # pushed
    alone = plant.reset(np.random.default_rng(0), (0,) * 6 + (27.2,), plant.episode_options({}, ()))
    assert not {"bodies", "contacts", "dockings"} & set(alone.extra)


@pytest.mark.parametrize(
    ("bodies", "message"),
    [
        ("target", "bodies must be a sequence of SceneBody"),
        ([("target", 1.0)], "bodies must be SceneBody each"),
        ([SceneBody("REACSA", PARAMS.body, (1, 0, 0, 0, 0, 0))], "distinct names"),
    ],
)
def test_a_bad_bodies_option_is_refused_before_anything_changes(bodies, message):
    plant = SimulatedPlant(PARAMS, "flat")
    with pytest.raises(ValueError, match=message):
        plant.episode_options({"bodies": bodies}, ())


def test_a_start_that_is_not_six_finite_numbers_is_refused():
    with pytest.raises(ValueError, match="start must be 6 finite numbers"):
        SceneBody("target", PARAMS.body, (1.0, 0.0, float("nan"), 0.0, 0.0, 0.0))


NOSE = PortParams("nose", (PARAMS.body.radius_m, 0.0), 0.0, "probe")  # on the rim, facing +x
DOCK = PortParams("dock", (-0.25, 0.0), math.pi, "receptacle")  # the square's -x face
CHASER = dataclasses.replace(PARAMS, body=dataclasses.replace(PARAMS.body, ports=(NOSE,)))


def docking_scene(speed: float, target_yaw: float = 0.0, lateral_m: float = 0.005):
    """The chaser coasting at `speed` along +x toward the square target's receptacle, 0.4 m
    away, `lateral_m` off its axis; the target turned by `target_yaw`."""
    _, square = load_body(BODIES_DIR / "square_target.toml")
    square = dataclasses.replace(square, ports=(DOCK,))
    physics = PlatformPhysics(CHASER, flat_heightmap(PARAMS.floor), PhysicsOptions())
    other = SceneBody("target", square, (1.0, 0.0, target_yaw, 0.0, 0.0, 0.0))
    physics.reset((0, lateral_m, 0, speed, 0, 0, 27.2), np.full(8, 10.0), [other])
    steps = round(1.2 * 0.4 / speed / PARAMS.rates.physics_dt_s)
    coast(physics, steps)
    return physics, square


def relative_pose(physics) -> np.ndarray:
    """The target's centre and yaw in the chaser's body frame."""
    (x, y, yaw), (ox, oy, oyaw) = physics.state[:3], physics.others["target"][:3]
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * (ox - x) + s * (oy - y), -s * (ox - x) + c * (oy - y), oyaw - yaw])


def thrust(physics, valves: tuple[int, ...], steps: int) -> None:
    command = tuple(i in valves for i in range(8))
    for k in range(steps):
        physics.valves.command(command) if k % 10 == 0 else physics.valves.hold()
        physics.step(0.0)


def test_a_probe_meeting_the_receptacle_inside_the_envelope_latches_the_bodies():
    physics, _ = docking_scene(speed=0.02)
    (docking,) = physics.dockings
    assert docking.captured and (docking.probe, docking.receptacle) == (
        "REACSA/nose",
        "target/dock",
    )
    assert docking.lateral_m == pytest.approx(0.005, abs=1e-4)
    assert docking.closing_speed_m_s == pytest.approx(0.02, rel=1e-6)
    assert [event.ports for event in physics.contacts] == [("REACSA/nose", "target/dock")]
    latched = relative_pose(physics)
    thrust(physics, (0, 3), 1000)  # 10 s of force and torque: the stack turns and moves
    assert abs(physics.state[5]) > 0.1
    np.testing.assert_allclose(relative_pose(physics), latched, atol=1e-4)


@pytest.mark.parametrize(
    ("speed", "target_yaw", "lateral_m", "outside"),
    [
        (0.05, 0.0, 0.005, "closing_speed_m_s"),  # faster than 3 cm/s
        (0.02, math.radians(5.0), 0.005, "misalignment_rad"),  # the axes 5 deg apart
        (0.02, 0.0, 0.04, "lateral_m"),  # 4 cm off the receptacle's axis
    ],
)
def test_a_meeting_outside_the_envelope_is_recorded_and_latches_nothing(
    speed, target_yaw, lateral_m, outside
):
    physics, square = docking_scene(speed, target_yaw, lateral_m)
    (docking,) = physics.dockings
    assert not docking.captured
    assert getattr(docking, outside) > getattr(square.capture, outside)
    before = relative_pose(physics)
    thrust(physics, (4,), 300)  # the chaser backs off (-y) and turns: nothing holds them
    assert np.max(np.abs(relative_pose(physics) - before)) > 1e-3


def test_hulls_touching_away_from_the_ports_are_no_docking():
    physics, _ = docking_scene(speed=0.02, lateral_m=0.2)  # the rim meets the face's edge
    assert physics.dockings == [] and [event.ports for event in physics.contacts] == [None]


def test_the_stack_model_moves_as_the_latched_bodies_do():
    physics, square = docking_scene(speed=0.02)
    relative = tuple(relative_pose(physics))
    stack = stack_params(CHASER, square, relative)
    assert stack.body.mass_kg == PARAMS.body.mass_kg + square.mass_kg

    def centre_state() -> np.ndarray:
        x, y, yaw, vx, vy, spin, wheel = physics.state
        cx, cy = stack_centre_m(CHASER.body, square, relative)
        rx, ry = math.cos(yaw) * cx - math.sin(yaw) * cy, math.sin(yaw) * cx + math.cos(yaw) * cy
        return np.array([x + rx, y + ry, yaw, vx - spin * ry, vy + spin * rx, spin, wheel])

    start = centre_state()
    thrust(physics, (0, 3), 500)
    inputs = np.tile([0.0, 10, 0, 0, 10, 0, 0, 0, 0], (500, 1))
    expected = PlatformModel(stack).integrate_held(start, inputs, PARAMS.rates.physics_dt_s, 2)
    np.testing.assert_allclose(centre_state()[:2], expected[-1, :2], atol=1e-4)  # m
    np.testing.assert_allclose(centre_state()[3:6], expected[-1, 3:6], atol=5e-4)  # m/s, rad/s
    assert np.linalg.norm(expected[-1, 3:5] - start[3:5]) > 0.1  # it did accelerate


def test_a_reset_undoes_the_latch():
    physics, square = docking_scene(speed=0.02)
    assert physics.dockings[0].captured
    other = SceneBody("t", square, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    physics.reset((0, 0, 0, 0, 0, 0, 27.2), np.full(8, 10.0), [other])
    assert physics.dockings == [] and physics.contacts == []
    thrust(physics, (1,), 200)  # -y: only the chaser moves
    assert physics.others["t"][:2] == (1.0, 0.0) and physics.state[1] < -1e-3


def test_a_port_of_no_known_kind_is_refused():
    with pytest.raises(ParameterError, match="kind: must be one of"):
        PortParams("nose", (0.3, 0.0), 0.0, "hook")


def test_the_howtos_capture_runs_as_the_page_says(capsys):
    page = (BODIES_DIR.parents[1] / "docs" / "howto_scene.md").read_text()
    (code,) = re.findall(r"```python\n(.*?)```", page, re.S)
    exec(code, {})
    assert capsys.readouterr().out.strip() == "('REACSA/nose', 'square-target/dock') True"
