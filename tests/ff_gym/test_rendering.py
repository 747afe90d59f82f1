"""The top-view renderer, driven through the real env (headless throughout)."""

from __future__ import annotations

import math

import numpy as np
import pygame
import pytest

from ff_gym import rendering
from ff_gym.env import FloatingPlatformEnv
from ff_gym.params import PLATFORMS_DIR
from ff_gym.rendering import TopViewRenderer

NEW_GOAL = (1.0, 2.0, 0.5)


def _env(**kwargs) -> FloatingPlatformEnv:
    return FloatingPlatformEnv(render_mode="rgb_array", **kwargs)


def _mapping(env: FloatingPlatformEnv) -> TopViewRenderer:
    """A renderer like the env's, for its world-to-pixel mapping and scale."""
    return TopViewRenderer(env.params, "rgb_array", env.metadata["render_fps"])


def _box(frame: np.ndarray, centre: tuple[int, int], half: int) -> np.ndarray:
    """The square of `frame` around pixel `centre` (column, row)."""
    col, row = centre
    return frame[max(row - half, 0) : row + half + 1, max(col - half, 0) : col + half + 1]


def _count(pixels: np.ndarray, colour: tuple[int, int, int]) -> int:
    return int(np.all(pixels == np.array(colour, dtype=np.uint8), axis=-1).sum())


def _frame_after_one_step(valves: float) -> tuple[FloatingPlatformEnv, np.ndarray]:
    env = _env()
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[1:] = valves  # step 0 starts a valve slot: the command is latched
    env.step(action)
    return env, env.render()


def test_rgb_array_frame_is_uint8_of_the_floor_size_and_opens_no_window():
    pygame.display.quit()
    env = _env()
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape[2] == 3
    height, width = frame.shape[:2]
    assert (width, height) == _mapping(env).size
    assert 350 <= width <= 450 and 700 <= height <= 800  # the 4.8 m x 9.0 m floor, portrait
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50  # shaded, not a blank canvas
    assert pygame.display.get_surface() is None
    env.close()


def test_open_valves_draw_plumes_around_the_platform():
    env, closed = _frame_after_one_step(-1.0)
    _, opened = _frame_after_one_step(1.0)
    state = env.unwrapped.plant.physics.state
    mapping = _mapping(env)
    reach_m = (1.0 + rendering.PLUME_LENGTH_RADII) * env.params.body.radius_m
    half = math.ceil(reach_m * mapping.scale) + 3
    centre = mapping.world_to_pixel(state[0], state[1])
    near_open, near_closed = _box(opened, centre, half), _box(closed, centre, half)
    assert np.any(near_open != near_closed)
    assert _count(near_open, rendering.FLAME_OUTER) > 20
    assert _count(closed, rendering.FLAME_OUTER) == 0
    # All eight valves cancel: the platform stays put and nothing else changes.
    differs = np.any(opened != closed, axis=-1)
    rows, cols = np.nonzero(differs)
    assert np.all(np.abs(cols - centre[0]) <= half)
    assert np.all(np.abs(rows - centre[1]) <= half)


@pytest.mark.parametrize("platform", [None, PLATFORMS_DIR / "hexa.toml"], ids=["reacsa", "hexa"])
def test_each_plume_leaves_its_nozzle_opposite_to_the_force(platform):
    """One valve at a time on a turned platform: flame along -direction, none along +."""
    env = _env(floor="flat", platform=platform)
    mapping = _mapping(env)
    flame_m = 0.6 * rendering.PLUME_LENGTH_RADII * env.params.body.radius_m
    for i, unit in enumerate(env.params.thrusters.units):
        goal = (*env.params.floor.start_half_extent_m, 0.5)  # away from the platform
        env.reset(seed=0, options={"start_state": [0.0, 0.0, 0.7], "goal_state": goal})
        action = -np.ones(env.action_space.shape, dtype=np.float32)
        action[0] = 0.0
        action[1 + i] = 1.0
        env.step(action)
        frame = env.render()
        x, y, theta = env.unwrapped.plant.physics.state[:3]
        c, s = math.cos(theta), math.sin(theta)
        (px, py), (dx, dy) = unit.mount_point, unit.direction
        for sign, expected in ((-1.0, True), (1.0, False)):
            bx, by = px + sign * flame_m * dx, py + sign * flame_m * dy
            pixel = mapping.world_to_pixel(x + c * bx - s * by, y + s * bx + c * by)
            near = _box(frame, pixel, 1)
            flame = _count(near, rendering.FLAME_OUTER) + _count(near, rendering.FLAME_INNER)
            assert (flame > 0) == expected, (i, sign)


def test_goal_marker_moves_with_the_goal_state():
    env = _env()
    env.reset(seed=0)
    default = env.render()
    env.reset(seed=0, options={"goal_state": list(NEW_GOAL)})
    moved = env.render()
    mapping = _mapping(env)
    radius_m = env.params.body.radius_m
    half = math.ceil(radius_m * mapping.scale) + 3
    old_px = mapping.world_to_pixel(0.0, 0.0)
    new_px = mapping.world_to_pixel(NEW_GOAL[0], NEW_GOAL[1])
    assert _count(_box(default, old_px, half), rendering.GOAL) > 50
    assert _count(_box(moved, old_px, half), rendering.GOAL) == 0
    assert _count(_box(default, new_px, half), rendering.GOAL) == 0
    assert _count(_box(moved, new_px, half), rendering.GOAL) > 50
    # The ghost's heading line points along the goal yaw, not the opposite way.
    x, y, yaw = NEW_GOAL
    ahead = mapping.world_to_pixel(
        x + 0.8 * radius_m * math.cos(yaw), y + 0.8 * radius_m * math.sin(yaw)
    )
    behind = mapping.world_to_pixel(
        x - 0.8 * radius_m * math.cos(yaw), y - 0.8 * radius_m * math.sin(yaw)
    )
    assert _count(_box(moved, ahead, 1), rendering.GOAL) > 0
    assert _count(_box(moved, behind, 1), rendering.GOAL) == 0


@pytest.mark.parametrize("axis", [0, 1])
def test_floor_shading_rises_with_the_height(axis):
    """A floor tilted up along +x (+y) is lighter on the right (top): x right, y up."""
    env = _env()
    env.reset(seed=0)
    env.render()  # the renderer exists: the next reset must reshade its floor
    tilt = [0.0, 0.0]
    tilt[axis] = env.params.floor.max_slope
    env.reset(seed=0, options={"floor": {"tilt": tuple(tilt)}})
    frame = env.render().astype(float)
    mapping = _mapping(env)
    half_x, half_y = (s / 2 for s in env.params.floor.size_m)
    (left, top), (right, bottom) = (
        mapping.world_to_pixel(-half_x, half_y),
        mapping.world_to_pixel(half_x, -half_y),
    )
    floor = frame[top:bottom, left:right].sum(axis=-1)  # brightness
    band = floor.shape[1 - axis] // 6
    if axis == 0:
        low_side, high_side = floor[:, :band], floor[:, -band:]
    else:
        low_side, high_side = floor[-band:, :], floor[:band, :]
    assert high_side.mean() > low_side.mean() + 100


def test_human_mode_runs_headless_and_recreates_after_close(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = FloatingPlatformEnv(render_mode="human")
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[1:] = 1.0
    for _ in range(3):
        env.step(action)
    assert env.render() is None
    window = pygame.display.get_surface()
    assert window is not None
    assert window.get_size() == _mapping(env).size
    assert np.any(pygame.surfarray.array3d(window) != 0)  # something was drawn
    env.close()
    assert not pygame.display.get_init()
    assert env.render() is None
    assert pygame.display.get_surface() is not None
    env.close()
    assert not pygame.display.get_init()
