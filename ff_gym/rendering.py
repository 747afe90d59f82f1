"""Top view of the floating platform on its floor, drawn with pygame.

`TopViewRenderer` draws the whole floor (centred on the origin, world x to the right, y up)
shaded by its heightmap, with iso-height contours and a one-metre grid; the platform as a
disc with its heading (body x axis); a flame for every open valve, opposite to the valve's
force and as long as its thrust relative to nominal; the reference pose as a ghost outline;
the trail of the centre; and a HUD with the time, the distance and yaw error to the
reference, the wheel speed against its rated speed, and the floor's relief.

In ``"rgb_array"`` mode it draws off-screen (no window, no display needed) and returns an
(H, W, 3) uint8 frame; in ``"human"`` mode it shows the frame in a window, pumps the event
queue and keeps to ``fps``. Every dimension of the platform and floor comes from
`PlatformParams`; the constants below are only presentation.
"""

from __future__ import annotations

import contextlib
import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ff_gym.floor import Heightmap
from ff_gym.geometry import body_to_world, wrap_angle
from ff_gym.params import PlatformParams

# Presentation only (pixels and colours), nothing about the platform.
TARGET_FRAME_PX = (400, 750)  # the floor is scaled to fit a frame of about this size
MARGIN_PX = 8  # border around the floor
HUD_HEIGHT_PX = 48  # strip above the floor for the HUD
FONT_SIZE_PX = 20
CONTOUR_LEVELS = 12  # iso-height contours over the floor's relief
PLUME_LENGTH_RADII = 1.4  # flame length at nominal thrust, in platform radii
PLUME_WIDTH_RADII = 0.4  # flame base width, in platform radii
PLUME_MAX_RATIO = 1.5  # longest flame drawn, in nominal thrusts

# Floor colour map from low to high, and the drawing colours (RGB).
FLOOR_COLOURS = ((24, 44, 78), (40, 92, 112), (92, 136, 112), (176, 166, 112))
BACKGROUND = (16, 18, 22)
GRID = (255, 255, 255)
GRID_ALPHA = 0.12  # blend of the metre grid into the floor shading
AXIS_ALPHA = 0.25  # the x = 0 and y = 0 lines
CONTOUR_DARKEN = 0.72
BORDER = (200, 200, 200)
TRAIL = (255, 120, 200)
GOAL = (120, 255, 140)
BODY_FILL = (210, 214, 222)
BODY_EDGE = (40, 44, 52)
HEADING = (220, 40, 40)
NOZZLE = (60, 64, 72)
FLAME_OUTER = (255, 130, 30)
FLAME_INNER = (255, 235, 120)
TEXT = (235, 235, 235)
BAR_BACK = (60, 64, 72)
BAR_FILL = (90, 170, 255)
BAR_NEAR_LIMIT = (255, 90, 70)
NEAR_LIMIT_FRACTION = 0.9  # the wheel bar turns red beyond this fraction of rated speed


def _import_pygame() -> Any:
    """pygame, imported on first use without its greeting on stdout (which JSON tools read)."""
    with contextlib.redirect_stdout(io.StringIO()):  # pygame: only when rendering
        import pygame
        import pygame.gfxdraw
        import pygame.surfarray
    return pygame


def _colour_map(fraction: np.ndarray) -> np.ndarray:
    """RGB (float, 0..255) of `FLOOR_COLOURS` at fractions 0 (low) .. 1 (high)."""
    anchors = np.linspace(0.0, 1.0, len(FLOOR_COLOURS))
    colours = np.asarray(FLOOR_COLOURS, dtype=float)
    return np.stack([np.interp(fraction, anchors, colours[:, c]) for c in range(3)], axis=-1)


class TopViewRenderer:
    """pygame top view of the platform on the floor (see the module docstring).

    `params` gives every size; `render_mode` is ``"human"`` or ``"rgb_array"``; `fps` caps
    the frame rate of the window (frames per second, human mode only).
    """

    def __init__(self, params: PlatformParams, render_mode: str, fps: int):
        if render_mode not in ("human", "rgb_array"):
            raise ValueError(f"render_mode must be 'human' or 'rgb_array', got {render_mode!r}")
        self.params = params
        self.render_mode = render_mode
        self.fps = fps
        pygame = self._pygame = _import_pygame()
        size_x, size_y = params.floor.size_m
        box_w = TARGET_FRAME_PX[0] - 2 * MARGIN_PX
        box_h = TARGET_FRAME_PX[1] - HUD_HEIGHT_PX - 2 * MARGIN_PX
        #: pixels per metre
        self.scale = min(box_w / size_x, box_h / size_y)
        floor_w, floor_h = round(size_x * self.scale), round(size_y * self.scale)
        self.floor_rect = pygame.Rect(MARGIN_PX, HUD_HEIGHT_PX + MARGIN_PX, floor_w, floor_h)
        #: frame size (width, height) in pixels
        self.size = (floor_w + 2 * MARGIN_PX, floor_h + HUD_HEIGHT_PX + 2 * MARGIN_PX)
        self._centre = self.floor_rect.center  # pixel of the world origin
        self._canvas = pygame.Surface(self.size)
        self._floor_surface = pygame.Surface((floor_w, floor_h))
        self._floor_surface.fill(_colour_map(np.array(0.5)).astype(int).tolist())
        self._heightmap: Heightmap | None = None
        self._relief_m = 0.0
        self._legend = self._legend_surface()
        self._font = self._load_font()
        self._trail_source: Sequence[tuple[float, float]] | None = None
        self._trail_count = 0
        self._trail_px: list[tuple[int, int]] = []
        self._trail_tail: tuple[float, ...] | None = None
        self._window = None
        self._clock = None
        if render_mode == "human":
            pygame.display.init()
            self._window = pygame.display.set_mode(self.size)
            pygame.display.set_caption(f"ff-gym: {params.name}")
            self._clock = pygame.time.Clock()

    # --------------------------------------------------------------------------- set-up

    def _load_font(self) -> Any:
        """pygame's default font, or None when fonts are unavailable (text is then skipped)."""
        try:
            self._pygame.font.init()
            return self._pygame.font.Font(None, FONT_SIZE_PX)
        except (ImportError, NotImplementedError, OSError, self._pygame.error):
            return None

    def _legend_surface(self) -> Any:
        """A small horizontal swatch of the floor colour map, low on the left."""
        width, height = 60, 10
        row = _colour_map(np.linspace(0.0, 1.0, width))
        pixels = np.repeat(row[:, None, :], height, axis=1).astype(np.uint8)
        return self._pygame.surfarray.make_surface(pixels)

    def set_floor(self, heightmap: Heightmap) -> None:
        """Shade the floor from `heightmap` (heights in m) once; `draw` blits the result.

        Colours span the lowest to the highest point over the floor, with iso-height
        contours and a one-metre grid. Calling it again with the same map does nothing.
        """
        if heightmap is self._heightmap:
            return
        floor_w, floor_h = self.floor_rect.size
        half_x, half_y = self.params.floor.size_m[0] / 2, self.params.floor.size_m[1] / 2
        xs = -half_x + (np.arange(floor_w) + 0.5) / self.scale  # pixel centres, m
        ys = half_y - (np.arange(floor_h) + 0.5) / self.scale  # row 0 at the top (+y)
        heights = heightmap.heights_at(xs, ys)  # (rows, cols)
        low, high = float(heights.min()), float(heights.max())
        self._relief_m = high - low
        fraction = (heights - low) / (high - low) if high > low else np.full_like(heights, 0.5)
        rgb = _colour_map(fraction)
        if high > low:
            level = np.minimum((fraction * CONTOUR_LEVELS).astype(int), CONTOUR_LEVELS - 1)
            edge = np.zeros(level.shape, dtype=bool)
            edge[:, 1:] |= level[:, 1:] != level[:, :-1]
            edge[1:, :] |= level[1:, :] != level[:-1, :]
            rgb[edge] *= CONTOUR_DARKEN
        for metre in range(math.ceil(-half_x), math.floor(half_x) + 1):
            column = min(int((metre + half_x) * self.scale), floor_w - 1)
            alpha = AXIS_ALPHA if metre == 0 else GRID_ALPHA
            rgb[:, column] = (1 - alpha) * rgb[:, column] + alpha * np.array(GRID)
        for metre in range(math.ceil(-half_y), math.floor(half_y) + 1):
            row = min(int((half_y - metre) * self.scale), floor_h - 1)
            alpha = AXIS_ALPHA if metre == 0 else GRID_ALPHA
            rgb[row, :] = (1 - alpha) * rgb[row, :] + alpha * np.array(GRID)
        pixels = np.ascontiguousarray(np.clip(rgb, 0, 255).astype(np.uint8).transpose(1, 0, 2))
        self._floor_surface = self._pygame.surfarray.make_surface(pixels)
        self._heightmap = heightmap

    # ---------------------------------------------------------------------------- drawing

    def world_to_pixel(self, x: float, y: float) -> tuple[int, int]:
        """Pixel of the world point (x, y) in metres."""
        return (
            round(self._centre[0] + x * self.scale),
            round(self._centre[1] - y * self.scale),
        )

    def _body_to_px(self, pose: Sequence[float], bx: float, by: float) -> tuple[int, int]:
        """Pixel of the body-frame point (bx, by) in metres for pose (x, y, theta)."""
        dx, dy = body_to_world(bx, by, pose[2])
        return self.world_to_pixel(pose[0] + dx, pose[1] + dy)

    def draw(
        self,
        *,
        state: Sequence[float],
        reference: Sequence[float],
        valve_thrust_n: Sequence[float],
        nominal_thrust_n: float,
        trail: Sequence[tuple[float, float]],
        time_s: float,
    ) -> np.ndarray | None:
        """Draw one frame; the (H, W, 3) uint8 frame in rgb_array mode, None in human mode.

        `state` and `reference` are [x, y, theta, xdot, ydot, thetadot, omega_rw] (m, rad,
        m/s, rad/s; theta may be unwrapped), `valve_thrust_n` the thrust (N) each valve
        gave in the last step, `trail` the path of the centre (m), `time_s` the sim time.
        """
        canvas = self._canvas
        canvas.fill(BACKGROUND)
        canvas.blit(self._floor_surface, self.floor_rect)
        self._pygame.draw.rect(canvas, BORDER, self.floor_rect.inflate(2, 2), 1)
        self._draw_trail(trail)
        self._draw_platform(state, valve_thrust_n, nominal_thrust_n)
        self._draw_ghost(reference)  # on top: the goal stays visible under the platform
        self._draw_hud(state, reference, time_s)
        if self.render_mode == "human":
            self._show()
            return None
        frame = self._pygame.image.tobytes(canvas, "RGB")
        width, height = self.size
        return np.frombuffer(frame, dtype=np.uint8).reshape(height, width, 3).copy()

    def _draw_trail(self, trail: Sequence[tuple[float, float]]) -> None:
        """The trail as a polyline; points are converted once and kept while it grows."""
        points = self._trail_points(trail)
        if len(points) >= 2:
            self._pygame.draw.lines(self._canvas, TRAIL, False, points, 2)

    def _trail_points(self, trail: Sequence[tuple[float, float]]) -> list[tuple[int, int]]:
        """Pixels of the trail, skipping points that land on the previous pixel.

        The env appends to one list per episode, so only its new points need converting;
        any other change (a new list, a shorter one) starts over.
        """
        count = self._trail_count
        same = (
            trail is self._trail_source
            and len(trail) >= count
            and (count == 0 or self._trail_tail == tuple(trail[count - 1]))
        )
        if not same:
            self._trail_source, self._trail_px, count = trail, [], 0
        points = self._trail_px
        for x, y in trail[count:]:
            pixel = self.world_to_pixel(x, y)
            if not points or pixel != points[-1]:
                points.append(pixel)
        self._trail_count = len(trail)
        self._trail_tail = tuple(trail[-1]) if trail else None
        return points

    def _draw_ghost(self, reference: Sequence[float]) -> None:
        """The reference pose: a circle outline of the platform's size with its heading."""
        pygame, canvas = self._pygame, self._canvas
        radius_m = self.params.body.radius_m
        centre = self.world_to_pixel(reference[0], reference[1])
        radius_px = max(round(radius_m * self.scale), 2)
        pygame.draw.circle(canvas, GOAL, centre, radius_px, 2)
        pygame.draw.line(canvas, GOAL, centre, self._body_to_px(reference, radius_m, 0.0), 2)
        cross = max(radius_px // 4, 2)
        pygame.draw.line(
            canvas, GOAL, (centre[0] - cross, centre[1]), (centre[0] + cross, centre[1])
        )
        pygame.draw.line(
            canvas, GOAL, (centre[0], centre[1] - cross), (centre[0], centre[1] + cross)
        )

    def _draw_platform(
        self, state: Sequence[float], valve_thrust_n: Sequence[float], nominal_thrust_n: float
    ) -> None:
        """The disc, its heading line, every nozzle, and a flame for each open valve."""
        pygame, gfx, canvas = self._pygame, self._pygame.gfxdraw, self._canvas
        radius_m = self.params.body.radius_m
        cx, cy = self.world_to_pixel(state[0], state[1])
        radius_px = max(round(radius_m * self.scale), 2)
        gfx.filled_circle(canvas, cx, cy, radius_px, BODY_FILL)
        gfx.aacircle(canvas, cx, cy, radius_px, BODY_EDGE)
        tip = self._body_to_px(state, radius_m, 0.0)
        pygame.draw.line(canvas, HEADING, (cx, cy), tip, 3)
        gfx.filled_circle(canvas, cx, cy, max(radius_px // 6, 1), BODY_EDGE)
        length_m, width_m = PLUME_LENGTH_RADII * radius_m, PLUME_WIDTH_RADII * radius_m
        for unit, thrust in zip(self.params.thrusters.units, valve_thrust_n):
            (px, py), (dx, dy) = unit.mount_point, unit.direction
            nozzle = self._body_to_px(state, px, py)
            gfx.filled_circle(canvas, nozzle[0], nozzle[1], 2, NOZZLE)
            ratio = min(max(thrust / nominal_thrust_n, 0.0), PLUME_MAX_RATIO)
            if ratio <= 0.0:
                continue
            # The gas leaves opposite to the force: a triangle from the nozzle along -d.
            for colour, shrink in ((FLAME_OUTER, 1.0), (FLAME_INNER, 0.5)):
                half, reach = 0.5 * width_m * shrink, length_m * ratio * shrink
                corners = [
                    (px - dy * half, py + dx * half),
                    (px + dy * half, py - dx * half),
                    (px - dx * reach, py - dy * reach),
                ]
                polygon = [self._body_to_px(state, bx, by) for bx, by in corners]
                gfx.filled_polygon(canvas, polygon, colour)
                gfx.aapolygon(canvas, polygon, colour)

    def _draw_hud(self, state: Sequence[float], reference: Sequence[float], time_s: float) -> None:
        """Time, distance and yaw error to the reference, wheel speed bar, floor relief."""
        pygame, canvas = self._pygame, self._canvas
        width = self.size[0]
        row1, row2 = 6, 27
        distance_m = math.hypot(state[0] - reference[0], state[1] - reference[1])
        yaw_error_deg = math.degrees(wrap_angle(state[2] - reference[2]))
        self._text(f"t {time_s:6.2f} s", (MARGIN_PX, row1))
        self._text(
            f"to ref {distance_m:5.3f} m  {yaw_error_deg:+6.1f}\N{DEGREE SIGN}",
            (width - MARGIN_PX, row1),
            align_right=True,
        )
        # Wheel speed: a bar centred on zero spanning +-rated speed.
        rated = self.params.wheel.rated_speed_rad_s
        speed = state[6]
        label_end = self._text("wheel", (MARGIN_PX, row2))
        bar_left = (label_end or MARGIN_PX) + 6
        bar = pygame.Rect(bar_left, row2 + 2, 110, 10)
        pygame.draw.rect(canvas, BAR_BACK, bar)
        fraction = max(min(speed / rated, 1.0), -1.0)
        fill_px = round(fraction * bar.width / 2)
        colour = BAR_NEAR_LIMIT if abs(speed) > NEAR_LIMIT_FRACTION * rated else BAR_FILL
        fill = pygame.Rect(min(bar.centerx, bar.centerx + fill_px), bar.top, abs(fill_px), bar.h)
        pygame.draw.rect(canvas, colour, fill)
        pygame.draw.line(canvas, TEXT, (bar.centerx, bar.top - 2), (bar.centerx, bar.bottom + 1))
        pygame.draw.rect(canvas, TEXT, bar, 1)
        self._text(f"{speed:+5.1f} rad/s", (bar.right + 6, row2))
        # Floor relief: the colour map swatch, low to high, and the height range.
        relief = f"{self._relief_m * 1e3:.1f} mm"
        legend_right = width - MARGIN_PX - (self._text_width(relief) + 4)
        legend_left = legend_right - self._legend.get_width()
        canvas.blit(self._legend, (legend_left, row2 + 2))
        self._text(relief, (width - MARGIN_PX, row2), align_right=True)

    def _text_width(self, text: str) -> int:
        return self._font.size(text)[0] if self._font is not None else 0

    def _text(self, text: str, at: tuple[int, int], align_right: bool = False) -> int | None:
        """Blit `text` with its top-left (or top-right) at `at`; its right edge, or None."""
        if self._font is None:
            return None
        surface = self._font.render(text, True, TEXT)
        x = at[0] - surface.get_width() if align_right else at[0]
        self._canvas.blit(surface, (x, at[1]))
        return x + surface.get_width()

    def _show(self) -> None:
        """Put the canvas in the window, keep the window responsive, keep to fps."""
        pygame = self._pygame
        self._window.blit(self._canvas, (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        """Close the window (human mode); the renderer is not usable afterwards."""
        if self._window is not None:
            self._pygame.display.quit()
            self._window = None
            self._clock = None
