"""Top views of the floor: equal axes (m) over the floor's outline, shaded by its
`ff_gym.floor.Heightmap` when one is given (None: the floor is unknown, as on hardware, or
differs between the runs drawn) by the height above the lowest point shown (mm). A view
zoomed to the motion is at least MIN_VIEW_M a side, with a locator of the whole floor when
it shows less than LOCATOR_BELOW of each floor side; `draw_top_view` also says where a
legend has most room. `draw_course` draws an episode's course on it: keep-out discs and
waypoints in order."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from matplotlib.patches import Circle, Rectangle

from ff_gym.floor import Heightmap

MIN_VIEW_M = 0.1  # smallest side of a zoomed top view
MIN_VIEW_ASPECT = 0.75  # a zoomed view's shorter side is at least this fraction of its longer
VIEW_MARGIN = 0.06  # margin around the drawn points, a fraction of the view's longer side
LOCATOR_BELOW = 0.5  # a zoomed view showing less than this of each floor side gets a locator
LOCATOR_SIZE = 0.34  # locator inset, a fraction of its axes
FLOOR_SAMPLES = 200  # heightmap samples along the longer side of the floor shown
FLOOR_FILL = "0.96"  # the floor without a heightmap
FLOOR_COLORMAP = ListedColormap(colormaps["bone_r"](np.linspace(0.04, 0.42, 256)), name="floor")
FLAT_RELIEF_MM = 1e-3  # colour scale of a floor with no relief in view
COLORBAR_BOUNDS = (1.04, 0.0, 0.045, 1.0)  # a top view's colorbar, in its axes' fraction
DISC_ALPHA = 0.3  # a keep-out disc's fill: the floor shows through
WAYPOINT_LABEL_PT = (3, 3)  # a waypoint's number, offset from its mark
ROOM_GRID = 20  # cells per side of a view, to find the corner with most room
CORNERS = {  # legend location: (inset anchor, inset origin in axes fraction)
    "upper right": ("NE", (1 - LOCATOR_SIZE, 1 - LOCATOR_SIZE)),
    "upper left": ("NW", (0.0, 1 - LOCATOR_SIZE)),
    "lower left": ("SW", (0.0, 0.0)),
    "lower right": ("SE", (1 - LOCATOR_SIZE, 0.0)),
}


def _view_box(points_xy: np.ndarray, min_aspect: float) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) corners (m) of a view of `points_xy` (N, 2): their box, each side at
    least MIN_VIEW_M and `min_aspect` of the longer, grown by VIEW_MARGIN all round."""
    low, high = points_xy.min(axis=0), points_xy.max(axis=0)
    half = np.maximum((high - low) / 2, MIN_VIEW_M / 2)
    half = np.maximum(half, min_aspect * half.max())
    half += VIEW_MARGIN * 2 * half.max()
    centre = (low + high) / 2
    return centre - half, centre + half


def _corners_by_room(points_xy: np.ndarray, low: np.ndarray, high: np.ndarray) -> list[str]:
    """The CORNERS of the view [low, high], least covered by `points_xy` first: by the
    cells of a ROOM_GRID grid over the view that points fall in, per quadrant (so that a
    long hold at one place counts as little as passing through it)."""
    cells = np.unique(np.floor(ROOM_GRID * (points_xy - low) / (high - low)), axis=0)
    right, upper = (cells >= ROOM_GRID / 2).T

    def crowding(corner: str) -> int:
        vertical, horizontal = corner.split()
        return int(np.sum((upper == (vertical == "upper")) & (right == (horizontal == "right"))))

    return sorted(CORNERS, key=crowding)


def _draw_floor(
    ax: Axes,
    floor_size_m: tuple[float, float],
    heightmap: Heightmap | None,
    low: np.ndarray,
    high: np.ndarray,
) -> None:
    """The floor's outline (centred on the origin) and, with `heightmap`, its heights over
    the part of the view [low, high] (m) on the floor, in mm above the lowest point shown,
    with a colorbar on the right; without one, a plain fill."""
    half = np.array(floor_size_m) / 2
    fill = "none" if heightmap is not None else FLOOR_FILL
    ax.add_patch(Rectangle(-half, *floor_size_m, fc=fill, ec="0.3", lw=0.8, zorder=0.5))
    shown_low, shown_high = np.maximum(low, -half), np.minimum(high, half)
    if heightmap is None or np.any(shown_high <= shown_low):
        return
    span = shown_high - shown_low
    counts = np.maximum(2, np.round(FLOOR_SAMPLES * span / span.max()).astype(int))
    xs, ys = (np.linspace(a, b, n) for a, b, n in zip(shown_low, shown_high, counts))
    heights_mm = 1e3 * heightmap.heights_at(xs, ys)
    heights_mm -= heights_mm.min()
    image = ax.imshow(
        heights_mm,
        extent=(shown_low[0], shown_high[0], shown_low[1], shown_high[1]),
        origin="lower",
        cmap=FLOOR_COLORMAP,
        vmin=0.0,
        vmax=max(float(heights_mm.max()), FLAT_RELIEF_MM),
        interpolation="bilinear",
        zorder=0,
    )
    bar_ax = ax.inset_axes(COLORBAR_BOUNDS)  # follows the axes' equal-aspect box
    bar = ax.figure.colorbar(image, cax=bar_ax)
    bar.set_label("floor height above lowest shown (mm)")


def _floor_locator(
    ax: Axes,
    floor_size_m: tuple[float, float],
    low: np.ndarray,
    high: np.ndarray,
    paths: Sequence[tuple[np.ndarray, Any]],
    corner: str,
) -> None:
    """A small view of the whole floor in `corner` of `ax`: the (x, y) `paths` in their
    colours and the main view [low, high] outlined in red (and ringed when tiny)."""
    anchor, origin = CORNERS[corner]
    inset = ax.inset_axes([*origin, LOCATOR_SIZE, LOCATOR_SIZE])
    half = np.array(floor_size_m) / 2
    inset.add_patch(Rectangle(-half, *floor_size_m, fc=FLOOR_FILL, ec="0.3", lw=0.6))
    for xy, color in paths:
        inset.plot(*xy.T, color=color, linewidth=0.5)
    inset.add_patch(Rectangle(low, *(high - low), fc="none", ec="C3", lw=0.8))
    if np.max(high - low) < 0.05 * np.max(floor_size_m):
        inset.plot(*(low + high) / 2, marker="o", ms=6, mfc="none", mec="C3", mew=0.8)
    margin = 0.03 * np.max(floor_size_m)
    inset.set(
        xlim=(-half[0] - margin, half[0] + margin), ylim=(-half[1] - margin, half[1] + margin)
    )
    inset.set_aspect("equal", anchor=anchor)
    inset.set_axis_off()


def draw_top_view(
    ax: Axes,
    points: Sequence[np.ndarray],
    floor_size_m: tuple[float, float],
    heightmap: Heightmap | None,
    zoom: bool,
    locator_paths: Sequence[tuple[np.ndarray, Any]] = (),
) -> tuple[float, str]:
    """Equal axes (m) over the floor (`_draw_floor`) spanning the (N, 2) `points`: zoomed
    to them (`zoom`; with a `_floor_locator` of `locator_paths` when the view shows less
    than LOCATOR_BELOW of each floor side) or the whole floor (also without `points`).
    Returns the view's longer side (m) and the corner with most room left for a legend."""
    points_xy = np.concatenate([np.asarray(p).reshape(-1, 2) for p in (*points, ())])
    zoom = zoom and len(points_xy) > 0
    if not zoom:
        half = np.array(floor_size_m) / 2
        points_xy = np.concatenate((points_xy, [-half, half]))
    low, high = _view_box(points_xy, MIN_VIEW_ASPECT if zoom else 0.0)
    _draw_floor(ax, floor_size_m, heightmap, low, high)
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    corners = _corners_by_room(points_xy, low, high)
    if zoom and np.all(high - low < LOCATOR_BELOW * np.array(floor_size_m)):
        locator = corners[0]
        _floor_locator(ax, floor_size_m, low, high, locator_paths, locator)
        # a legend is wider than the locator: not beside it, in the other row
        corners = [c for c in corners if c.split()[0] != locator.split()[0]]
    return float(np.max(high - low)), corners[0]


def draw_course(
    ax: Axes, waypoints_xy: np.ndarray, discs: np.ndarray, color: Any, numbered: bool
) -> None:
    """An episode's course on a top view in `color`: each keep-out disc (x, y, radius, m) a
    filled circle at its radius (gid "disc"), each waypoint (x, y, m) a diamond, numbered
    from 1 in the order they are passed when `numbered` (gid "waypoint")."""
    for x, y, radius in discs.tolist():
        disc = Circle((x, y), radius, fc=color, ec=color, lw=0.6, alpha=DISC_ALPHA, zorder=1)
        disc.set_gid("disc")
        ax.add_patch(disc)
    if not len(waypoints_xy):
        return
    size = 3.5 if numbered else 2.0
    ax.plot(
        *waypoints_xy.T, marker="D", ms=size, color=color, ls="none", zorder=2.5, gid="waypoint"
    )
    if numbered:
        for number, (x, y) in enumerate(waypoints_xy.tolist(), start=1):
            ax.annotate(
                str(number),
                (x, y),
                xytext=WAYPOINT_LABEL_PT,
                textcoords="offset points",
                color=color,
                fontsize=7,
                zorder=2.5,
            )
