"""The paper's figures (section IV-A) of recorded episodes, as PNG and PDF at print size.

Each function draws one figure and writes it as ``STEM.png`` (at DPI) and ``STEM.pdf``
(vector, TrueType fonts embedded), each written whole or not at all, and returns both
paths, PNG first (a ``.png`` or ``.pdf`` suffix given with the stem is dropped). A figure
is ``FIGURE_SIZES_IN[name]`` inches wide and high, its width a paper's single column
(3.5 in) or both columns (7 in), so the 7-8 pt fonts of PAPER_STYLE are their printed
size. Figures are built on `matplotlib.figure.Figure` directly, not pyplot: no display is
needed, none stays open. NaN estimates or references are left out, an episode without a
plan is drawn without one, and an episode of a single step still gives a figure.

Top views are drawn over the floor's `ff_gym.floor.Heightmap` when one is given (None:
the floor is unknown, as on hardware, or differs between the episodes drawn), shaded by
the height above the lowest point shown (mm). A top view of one scenario is zoomed to the
motion (at least MIN_VIEW_M a side), with a locator of the whole floor when it shows less
than half of it. A legend lists exactly what is drawn: each labelled artist, and a black
key for each kind of track mark (`TRACK_MARKS`) drawn in the episodes' colours.

    plot_ground_track([log], "out/track", params.floor.size_m, env.unwrapped.heightmap)
    plot_coordinates(log, "out/coordinates")
    plot_velocities(log, "out/velocities")
    plot_actuation(log, "out/actuation", params.wheel.torque_limit_nm,
                   params.wheel.rated_speed_rad_s)
    plot_montecarlo(logs, "out/montecarlo", params.floor.size_m, heightmap)
    plot_stabilize(controlled, uncontrolled, "out/stabilize", params.floor.size_m, heightmap)
    plot_compare({"reference (tvlqr)": records, ...}, {"reference (tvlqr)": log, ...},
                 "out/compare", params.floor.size_m, heightmap)
    plot_replay(replay, "out/replay", heightmap)  # a flight log against its re-simulation
    plot_floor_fit(identification.floor, "out/identified_floor", floor_size_m, record)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps, rc_context
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from baselines.evaluation.episode import EpisodeLog
from baselines.figures.style import (
    PAPER_STYLE,
    distinct_colors,
    new_figure,
    save_figure,
)
from ff_gym.floor import Heightmap
from ff_gym.sysid.flight_record import FlightRecord
from ff_gym.sysid.floor_identification import FloorFit
from ff_gym.sysid.replay import Replay

LOG_FLOOR = 1e-4  # smallest distance (m) or speed (m/s) drawn on a log axis
HEADING_ARROWS = 6  # per track
ARROW_FRACTION = 0.05  # heading arrow length over the side of the view
MIN_VIEW_M = 0.1  # smallest side of a zoomed top view
MIN_VIEW_ASPECT = 0.75  # a zoomed view's shorter side is at least this fraction of its longer
VIEW_MARGIN = 0.06  # margin around the drawn points, a fraction of the view's longer side
LOCATOR_BELOW = 0.5  # a zoomed view showing less than this of each floor side gets a locator
LOCATOR_SIZE = 0.34  # locator inset, a fraction of its axes
PLAN_SAMPLES = 300  # points per drawn plan
FLOOR_SAMPLES = 200  # heightmap samples along the longer side of the floor shown
FLOOR_FILL = "0.96"  # the floor without a heightmap
FLOOR_COLORMAP = ListedColormap(colormaps["bone_r"](np.linspace(0.04, 0.42, 256)), name="floor")
FLAT_RELIEF_MM = 1e-3  # colour scale of a floor with no relief in view
STATE_STYLES: dict[str, dict] = {
    "true": {"color": "C0", "linewidth": 1.2},
    "estimate": {"color": "C1", "linewidth": 0.7},
    "plan": {"color": "k", "linestyle": "--", "linewidth": 0.9},
}
POSE_LABELS = ("$x$", "$y$", r"$\theta$", "position (m)", "yaw (deg)")  # `_draw_pose_pair`
RATE_LABELS = (r"$\dot{x}$", r"$\dot{y}$", r"$\dot{\theta}$", "velocity (m/s)", "yaw rate (deg/s)")
COMPARE_LABELS = (  # `plot_compare`'s panels
    "success rate (%)",
    "time to success (s)",
    "tracking error (mm)",
    "valve open time (s)",
)
TRACK_MARKS: dict[str, tuple[str, dict]] = {  # gid of a drawn mark: legend label, black key
    "track": ("followed", {"color": "k"}),
    "plan": ("plan", {"color": "k", "linestyle": "--"}),
    "start": ("start", {"color": "k", "marker": "o", "linestyle": "none"}),
    "end": ("end", {"color": "k", "marker": "s", "markerfacecolor": "none", "ls": "none"}),
    "failed": ("end (failed)", {"color": "k", "marker": "x", "linestyle": "none"}),
    "goal": ("goal", {"color": "k", "marker": "*", "markersize": 7, "linestyle": "none"}),
    "heading": ("heading", {"color": "k", "marker": r"$\rightarrow$", "ms": 8, "ls": "none"}),
}
ABOVE = {"loc": "lower left", "bbox_to_anchor": (0.0, 1.0), "frameon": False}  # legend over axes
COLORBAR_BOUNDS = (1.04, 0.0, 0.045, 1.0)  # a top view's colorbar, in its axes' fraction
ROOM_GRID = 20  # cells per side of a view, to find the corner with most room
CORNERS = {  # legend location: (inset anchor, inset origin in axes fraction)
    "upper right": ("NE", (1 - LOCATOR_SIZE, 1 - LOCATOR_SIZE)),
    "upper left": ("NW", (0.0, 1 - LOCATOR_SIZE)),
    "lower left": ("SW", (0.0, 0.0)),
    "lower right": ("SE", (1 - LOCATOR_SIZE, 0.0)),
}


# ---------------------------------------------------------------- quantities of a log


def _same_branch(angle_rad: np.ndarray, anchor_rad: np.ndarray) -> np.ndarray:
    """`angle_rad` shifted by a whole number of turns so that its first finite value lies
    within half a turn of `anchor_rad` there (both (T,), continuous yaw)."""
    finite = np.flatnonzero(np.isfinite(angle_rad) & np.isfinite(anchor_rad))
    if len(finite) == 0:
        return angle_rad
    first = finite[0]
    turns = np.round((angle_rad[first] - anchor_rad[first]) / (2 * math.pi))
    return angle_rad - 2 * math.pi * turns


def _goal(log: EpisodeLog) -> np.ndarray | None:
    """The goal pose (3,) m, m, rad: the plan's end, else the final reference, else None."""
    if log.trajectory is not None:
        return np.array(log.trajectory.states[-1, :3])
    final = log.references[-1, :3]
    return np.array(final) if np.all(np.isfinite(final)) else None


def _goal_or_origin(log: EpisodeLog) -> np.ndarray:
    """The goal pose (3,) m, m, rad, or the origin without one."""
    goal = _goal(log)
    return goal if goal is not None else np.zeros(3)


def _distance_m(log: EpisodeLog) -> np.ndarray:
    """Distance (T,) m of the true position from the goal (or the origin), floored at
    LOG_FLOOR for a log axis."""
    distance = np.hypot(*(log.states[:, :2] - _goal_or_origin(log)[:2]).T)
    return np.maximum(distance, LOG_FLOOR)


def _speed_m_s(log: EpisodeLog) -> np.ndarray:
    """Linear speed (T,) m/s of the true state, floored at LOG_FLOOR for a log axis."""
    return np.maximum(np.hypot(log.states[:, 3], log.states[:, 4]), LOG_FLOOR)


def _plan_xy(log: EpisodeLog) -> np.ndarray:
    """The plan's path (PLAN_SAMPLES, 2) m; empty without a plan or for a plan that holds
    one position (it shows as its goal)."""
    if log.trajectory is None:
        return np.empty((0, 2))
    times = np.linspace(0.0, log.trajectory.duration_s, PLAN_SAMPLES)
    xy = log.trajectory.sample(times)[0][:, :2]
    return xy if np.ptp(xy, axis=0).max() > 0 else np.empty((0, 2))


def _succeeded(log: EpisodeLog) -> bool:
    return math.isfinite(log.time_to_success_s)


# ---------------------------------------------------------------- figure and files


def _legend(ax: Axes, *others: Axes, on: Axes | Figure | None = None, **placement: Any) -> None:
    """A legend on `on` (default `ax`) of what `ax` and `others` (its twins) draw: every
    labelled artist, then a black key for each `TRACK_MARKS` gid drawn; no legend when
    there is neither."""
    handles, labels = [], []
    for axes in (ax, *others):
        found = axes.get_legend_handles_labels()
        handles += found[0]
        labels += found[1]
    drawn = {artist.get_gid() for axes in (ax, *others) for artist in axes.get_children()}
    for gid, (label, key) in TRACK_MARKS.items():
        if gid in drawn:
            handles.append(Line2D([], [], **key))
            labels.append(label)
    if handles:
        (on or ax).legend(handles, labels, **placement)


def _time_axis(ax: Axes, start_s: float, end_s: float) -> None:
    """Time limits (when the span is not empty) and a grid."""
    if end_s > start_s:
        ax.set_xlim(start_s, end_s)
    ax.grid(True, alpha=0.3)


def _mark_plan_end(ax: Axes, log: EpisodeLog) -> None:
    """A dotted vertical line where the plan ends, when it ends within the episode."""
    if log.trajectory is not None and log.trajectory.duration_s < log.times_s[-1]:
        ax.axvline(log.trajectory.duration_s, color="0.5", ls=":", lw=0.8, label="plan end")


# ---------------------------------------------------------------- top views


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


def _top_view(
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


def _track_points(logs: Sequence[EpisodeLog], detailed: bool) -> list[np.ndarray]:
    """The positions (m) a top view of `logs` must show: tracks, and with `detailed` also
    plans and goals."""
    points = [log.states[:, :2] for log in logs]
    if detailed:
        points += [_plan_xy(log) for log in logs]
        points += [goal[:2] for goal in map(_goal, logs) if goal is not None]
    return points


def _draw_track(
    ax: Axes, log: EpisodeLog, color, detailed: bool, arrow_m: float, label: str = ""
) -> None:
    """One episode's followed track (solid; labelled `label`, else marked "track") and
    start (o); `detailed` adds its plan (dashed), end (s), goal (*) and heading arrows of
    `arrow_m` m, otherwise a failed episode's end (x). Marks carry their TRACK_MARKS gid."""
    xy = log.states[:, :2]
    named = {"label": label} if label else {"gid": "track"}
    ax.plot(*xy.T, color=color, linewidth=1.2 if detailed else 0.6, **named)
    mark = {"color": color, "linestyle": "none", "zorder": 3}  # over the tracks
    ax.plot(*xy[0], marker="o", ms=4 if detailed else 2.5, gid="start", **mark)
    if not detailed:
        if not _succeeded(log):
            ax.plot(*xy[-1], marker="x", ms=4, gid="failed", **mark)
        return
    plan_xy = _plan_xy(log)
    if len(plan_xy):
        ax.plot(*plan_xy.T, color=color, linestyle="--", linewidth=0.9, gid="plan")
    ax.plot(*xy[-1], marker="s", mfc="none", ms=5, gid="end", **mark)
    goal = _goal(log)
    if goal is not None:
        ax.plot(*goal[:2], marker="*", ms=9, mec="k", mew=0.5, gid="goal", **mark)
    rows = np.unique(np.linspace(0, len(xy) - 1, HEADING_ARROWS).round().astype(int))
    yaw = log.states[rows, 2]
    ax.quiver(
        *xy[rows].T,
        arrow_m * np.cos(yaw),
        arrow_m * np.sin(yaw),
        color=color,
        angles="xy",
        scale_units="xy",
        scale=1.0,
        width=0.008,
        gid="heading",
    )


def _draw_tracks(
    ax: Axes,
    logs: Sequence[EpisodeLog],
    colors: Sequence,
    floor_size_m: tuple[float, float],
    heightmap: Heightmap | None,
    detailed: bool,
    zoom: bool,
    labels: Sequence[str] = (),
    legend_columns: int = 0,
) -> None:
    """`_top_view` of `logs` with each one's `_draw_track` in its colour (labelled with
    `labels` when given) and the legend in the corner with most room (or, given
    `legend_columns`, below the figure in that many columns)."""
    points = _track_points(logs, detailed)
    paths = [(log.states[:, :2], color) for log, color in zip(logs, colors)]
    side_m, corner = _top_view(ax, points, floor_size_m, heightmap, zoom, paths)
    for log, color, label in zip(logs, colors, labels or [""] * len(logs)):
        _draw_track(ax, log, color, detailed, ARROW_FRACTION * side_m, label)
    if not detailed and logs:
        goals = np.unique([_goal_or_origin(log)[:2] for log in logs], axis=0)
        ax.plot(*goals.T, marker="*", color="k", ms=7, ls="none", zorder=3, gid="goal")
    if legend_columns:
        _legend(ax, on=ax.figure, loc="outside lower center", ncols=legend_columns)
    else:
        _legend(ax, loc=corner)


# ---------------------------------------------------------------- time series


def _plot_state_panels(
    log: EpisodeLog, stem: str | Path, name: str, columns: Sequence[int], labels: Sequence[str]
) -> list[Path]:
    """Stacked panels of the state `columns` vs time: true (solid), estimate (thin), plan
    (dashed); angular columns (2 and 5) in degrees, yaw of each curve on the true branch."""
    figure = new_figure(name)
    axes = figure.subplots(len(columns), 1, sharex=True)
    times = log.times_s
    for ax, column, label in zip(axes, columns, labels):
        true = log.states[:, column]
        curves = {"true": true, "estimate": log.estimates[:, column]}
        curves["plan"] = log.references[:, column]
        if column == 2:
            curves = {key: _same_branch(value, true) for key, value in curves.items()}
        scale = math.degrees(1.0) if column in (2, 5) else 1.0
        for key, values in curves.items():
            if np.any(np.isfinite(values)):
                ax.plot(times, scale * values, label=key, **STATE_STYLES[key])
        _mark_plan_end(ax, log)
        _time_axis(ax, times[0], times[-1])
        ax.set_ylabel(label)
    _legend(axes[0], ncols=4, **ABOVE)
    axes[-1].set_xlabel("time (s)")
    return save_figure(figure, stem)


def _plot_over_time(
    ax: Axes,
    logs: Sequence[EpisodeLog],
    colors: Sequence,
    quantity: Callable[[EpisodeLog], np.ndarray],
    ylabel: str,
    linewidth: float,
) -> None:
    """`quantity` (T,) of every log vs time, one colour each."""
    for log, color in zip(logs, colors):
        ax.plot(log.times_s, quantity(log), color=color, linewidth=linewidth)
    start_s = min((log.times_s[0] for log in logs), default=0.0)
    _time_axis(ax, start_s, max((log.times_s[-1] for log in logs), default=0.0))
    ax.set_ylabel(ylabel)


def _draw_pose_pair(
    ax: Axes, log: EpisodeLog, columns: tuple[int, int, int], labels: Sequence[str]
) -> None:
    """The true state's two linear `columns` (left axis, `labels[3]`) and its angular one
    (deg, dashed, right axis, `labels[4]`) vs time, named `labels[:3]` in one legend."""
    times = log.times_s
    for column, label, color in zip(columns[:2], labels, ("C0", "C1")):
        ax.plot(times, log.states[:, column], color=color, label=label)
    twin = ax.twinx()
    angle_deg = np.degrees(log.states[:, columns[2]])
    twin.plot(times, angle_deg, color="C2", linestyle="--", label=labels[2])
    ax.set_ylabel(labels[3])
    twin.set_ylabel(labels[4])
    _time_axis(ax, times[0], times[-1])
    _legend(ax, twin, on=twin, ncols=3, **ABOVE)


def _open_intervals(times_s: np.ndarray, is_open: np.ndarray) -> list[tuple[float, float]]:
    """(start s, duration s) of each run of steps in which a valve is open; row t of
    `is_open` (T,) holds during [times_s[t], times_s[t + 1]), the last row not at all."""
    held = np.concatenate(([0], is_open[:-1].astype(int), [0]))
    changes = np.diff(held)
    starts, ends = np.flatnonzero(changes == 1), np.flatnonzero(changes == -1)
    return [(times_s[a], times_s[b] - times_s[a]) for a, b in zip(starts, ends)]


def _draw_valve_raster(ax: Axes, log: EpisodeLog) -> None:
    """One row per valve, a bar over each open slot (edged so that a 0.1 s slot stays
    visible on a long run), the valve's total open time on the right."""
    count = log.valves.shape[1]
    colors = distinct_colors(count)
    for valve in range(count):
        bars = _open_intervals(log.times_s, log.valves[:, valve])
        ax.broken_barh(
            bars, (valve - 0.35, 0.7), facecolors=colors[valve], edgecolors=colors[valve], lw=0.4
        )
    ax.set_yticks(range(count))
    ax.set_ylim(count - 0.5, -0.5)  # thruster 0 on top
    ax.set_ylabel("thruster")
    ax.set_xlabel("time (s)")
    _time_axis(ax, log.times_s[0], log.times_s[-1])
    ax.grid(False, axis="y")
    totals = ax.secondary_yaxis("right")
    totals.set_yticks(range(count), [f"{s:.1f} s" for s in log.valve_open_time_s])
    totals.set_ylabel("open time")


def _threshold(ax: Axes, value: float, unit: str) -> None:
    """A dashed horizontal success threshold at `value` (in `unit`), labelled."""
    ax.axhline(value, color="k", linestyle="--", linewidth=0.8, label=f"success < {value:g} {unit}")


# ---------------------------------------------------------------- the figures


@rc_context(PAPER_STYLE)
def plot_ground_track(
    logs: Sequence[EpisodeLog],
    stem: str | Path,
    floor_size_m: tuple[float, float],
    heightmap: Heightmap | None,
    title: str = "",
) -> list[Path]:
    """Top view zoomed to the episodes (on the floor of `floor_size_m` x, y in m, centred
    on the origin, over `heightmap` when given) with each episode's track, plan, start,
    end, goal and heading arrows, one colour each."""
    figure = new_figure("ground_track")
    ax = figure.subplots()
    colors = distinct_colors(len(logs))
    _draw_tracks(ax, logs, colors, floor_size_m, heightmap, True, zoom=True, legend_columns=3)
    if title:
        ax.set_title(title)
    return save_figure(figure, stem)


@rc_context(PAPER_STYLE)
def plot_coordinates(log: EpisodeLog, stem: str | Path) -> list[Path]:
    """x (m), y (m) and yaw (deg) vs time: true, estimated and planned (after its end the
    plan's final pose; a dotted line marks the end)."""
    labels = ("$x$ (m)", "$y$ (m)", r"$\theta$ (deg)")
    return _plot_state_panels(log, stem, "coordinates", (0, 1, 2), labels)


@rc_context(PAPER_STYLE)
def plot_velocities(log: EpisodeLog, stem: str | Path) -> list[Path]:
    """xdot, ydot (m/s) and yaw rate (deg/s) vs time: true, estimated and planned."""
    labels = (r"$\dot{x}$ (m/s)", r"$\dot{y}$ (m/s)", r"$\dot{\theta}$ (deg/s)")
    return _plot_state_panels(log, stem, "velocities", (3, 4, 5), labels)


@rc_context(PAPER_STYLE)
def plot_actuation(
    log: EpisodeLog, stem: str | Path, torque_limit_nm: float, rated_speed_rad_s: float
) -> list[Path]:
    """The paper's actuation figure: wheel motor torque (N m, with its limits) top left,
    wheel speed (rad/s, measured raw and estimated, with the rated speed) top right, and
    each thruster's open 0.1 s slots and total open time below."""
    figure = new_figure("actuation")
    grid = figure.add_gridspec(2, 2, height_ratios=(1.0, 1.2))
    torque_ax, speed_ax = figure.add_subplot(grid[0, 0]), figure.add_subplot(grid[0, 1])
    times = log.times_s
    limit = {"color": "r", "linestyle": "--", "linewidth": 0.8}

    torque_ax.plot(times, log.wheel_torque_nm, drawstyle="steps-post", lw=0.6, label="torque")
    torque_ax.axhline(torque_limit_nm, label="limit", **limit)
    torque_ax.axhline(-torque_limit_nm, **limit)
    torque_ax.set_ylabel("wheel torque (N m)")

    speed_ax.plot(times, log.measurements[:, 3], color="0.55", linewidth=1.2, label="raw")
    if np.any(np.isfinite(log.estimates[:, 6])):
        speed_ax.plot(times, log.estimates[:, 6], color="C1", linewidth=0.7, label="estimate")
    speed_ax.axhline(rated_speed_rad_s, label="rated", **limit)
    speed_ax.axhline(-rated_speed_rad_s, **limit)
    speed_ax.set_ylabel("wheel speed (rad/s)")

    for ax in (torque_ax, speed_ax):
        _time_axis(ax, times[0], times[-1])
        ax.set_xlabel("time (s)")
        _legend(ax, ncols=3, **ABOVE)
    _draw_valve_raster(figure.add_subplot(grid[1, :]), log)
    return save_figure(figure, stem)


@rc_context(PAPER_STYLE)
def plot_montecarlo(
    logs: Sequence[EpisodeLog],
    stem: str | Path,
    floor_size_m: tuple[float, float],
    heightmap: Heightmap | None,
    thresholds: tuple[float, float] = (0.05, 0.05),
    title: str = "",
) -> list[Path]:
    """The paper's Monte Carlo figure: every episode's ground track on the whole floor
    (left, over `heightmap` when given; an episode that did not succeed ends in x);
    distance to the goal (m) and speed (m/s) vs time (right, log y) with the success
    `thresholds` (distance m, speed m/s) dashed; `title` above."""
    figure = new_figure("montecarlo")
    grid = figure.add_gridspec(2, 2, width_ratios=(1.0, 1.5))
    track_ax = figure.add_subplot(grid[:, 0])
    distance_ax = figure.add_subplot(grid[0, 1])
    speed_ax = figure.add_subplot(grid[1, 1], sharex=distance_ax)
    colors = distinct_colors(len(logs))
    _draw_tracks(track_ax, logs, colors, floor_size_m, heightmap, False, zoom=False)
    successes = sum(map(_succeeded, logs))
    track_ax.set_title(f"{len(logs)} episodes, {successes} successful")
    _plot_over_time(distance_ax, logs, colors, _distance_m, "distance to goal (m)", 0.6)
    _plot_over_time(speed_ax, logs, colors, _speed_m_s, "speed (m/s)", 0.6)
    for ax, threshold, unit in zip((distance_ax, speed_ax), thresholds, ("m", "m/s")):
        _threshold(ax, threshold, unit)
        ax.set_yscale("log")
        _legend(ax, loc="upper right")
    speed_ax.set_xlabel("time (s)")
    if title:
        figure.suptitle(title)
    return save_figure(figure, stem)


@rc_context(PAPER_STYLE)
def plot_stabilize(
    controlled: EpisodeLog,
    uncontrolled: EpisodeLog,
    stem: str | Path,
    floor_size_m: tuple[float, float],
    heightmap: Heightmap | None,
) -> list[Path]:
    """The paper's stabilization figure: the controlled (left) and the uncontrolled
    (right) response to the same push, each column its ground track zoomed to its motion
    (over `heightmap` when given), its coordinates x, y (m) and yaw (deg), and its
    velocities (m/s) and yaw rate (deg/s) vs time."""
    figure = new_figure("stabilize")
    grid = figure.add_gridspec(3, 2, height_ratios=(1.6, 1.0, 1.0))
    columns = (
        (controlled, "C0", "controlled"),
        (uncontrolled, "C3", "uncontrolled (valves closed)"),
    )
    for column, (log, color, title) in enumerate(columns):
        track_ax = figure.add_subplot(grid[0, column])
        _draw_tracks(track_ax, [log], [color], floor_size_m, heightmap, True, zoom=True)
        track_ax.set_title(title)
        pose_ax = figure.add_subplot(grid[1, column])
        _draw_pose_pair(pose_ax, log, (0, 1, 2), POSE_LABELS)
        rate_ax = figure.add_subplot(grid[2, column], sharex=pose_ax)
        _draw_pose_pair(rate_ax, log, (3, 4, 5), RATE_LABELS)
        rate_ax.set_xlabel("time (s)")
    return save_figure(figure, stem)


def _strip(ax: Axes, position: int, values: Sequence[float], color, empty: str) -> None:
    """A box (quartiles, whiskers at 1.5 IQR) and every finite value as a dot spread
    across it (deterministically) at x `position`; the text `empty` when there is none."""
    values = np.asarray([v for v in values if math.isfinite(v)])
    if len(values) == 0:
        ax.text(position, 0.5, empty, transform=ax.get_xaxis_transform(), ha="center")
        return
    ax.boxplot(
        values,
        positions=[position],
        widths=0.55,
        showfliers=False,
        medianprops={"color": "k"},
        boxprops={"linewidth": 0.7},
        whiskerprops={"linewidth": 0.7},
        capprops={"linewidth": 0.7},
    )
    spread = 0.4 * (((np.arange(len(values)) * 0.618034) % 1.0) - 0.5)
    ax.plot(position + spread, values, "o", color=color, ms=2.5, alpha=0.7, mew=0)


@rc_context(PAPER_STYLE)
def plot_compare(
    records: Mapping[str, Sequence[Mapping[str, Any]]],
    tracks: Mapping[str, EpisodeLog],
    stem: str | Path,
    floor_size_m: tuple[float, float],
    heightmap: Heightmap | None,
) -> list[Path]:
    """Policies side by side on the same scenarios: the ground tracks of one scenario
    (left; `tracks`: policy name -> that episode's log, over `heightmap` when given) and,
    from each policy's per-episode `records` (`baselines.evaluation.episode.EpisodeLog.summary`
    records, in one colour per policy), the success rate (%), the time to success (s),
    the tracking error of the plan (mm) and the valve open time (s) per episode."""
    figure = new_figure("compare")
    names = list(records)
    colors = dict(zip(names, distinct_colors(len(names))))
    grid = figure.add_gridspec(2, 3, width_ratios=(1.3, 1.0, 1.0))
    track_ax = figure.add_subplot(grid[:, 0])
    drawn = [name for name in names if name in tracks]
    _draw_tracks(
        track_ax,
        [tracks[name] for name in drawn],
        [colors[name] for name in drawn],
        floor_size_m,
        heightmap,
        True,
        zoom=True,
        labels=drawn,
        legend_columns=5,
    )
    track_ax.set_title("one scenario")
    panels = [figure.add_subplot(grid[row, column]) for row in (0, 1) for column in (1, 2)]
    success_ax, time_ax, tracking_ax, valve_ax = panels
    for position, name in enumerate(names):
        episodes = records[name]
        successes = sum(bool(r["success"]) for r in episodes)
        success_ax.bar(position, 100.0 * successes / len(episodes), color=colors[name], width=0.6)
        success_ax.text(position, 2.0, f"{successes}/{len(episodes)}", ha="center", va="bottom")
        times = [r["time_to_success_s"] for r in episodes]
        _strip(time_ax, position, times, colors[name], "no success")
        tracking = [1e3 * r["errors"]["tracking_error_m"] for r in episodes if "errors" in r]
        _strip(tracking_ax, position, tracking, colors[name], "no plan")
        valve = [r["propellant"]["valve_open_time_total_s"] for r in episodes if "propellant" in r]
        _strip(valve_ax, position, valve, colors[name], "none")
    success_ax.set_ylim(0.0, 105.0)
    for ax, label in zip(panels, COMPARE_LABELS):
        ax.set_ylabel(label)
        ax.set_xticks(range(len(names)), names, rotation=20, ha="right")
        ax.tick_params(axis="x", labelbottom=ax in (tracking_ax, valve_ax))  # the lower row
        ax.set_xlim(-0.6, len(names) - 0.4)
        ax.grid(True, axis="y", alpha=0.3)
    return save_figure(figure, stem)


@rc_context(PAPER_STYLE)
def plot_replay(replay: Replay, out: str | Path, heightmap: Heightmap | None = None) -> list[Path]:
    """A flight log against its re-simulation (`ff_gym.sysid.replay.replay`): the ground track
    zoomed to the motion over `heightmap` when given (``replay_track``) and, over time,
    x, y, yaw, their rates, the wheel speed and the position and yaw residuals with the
    sensor noise (``replay_series``)."""
    out = Path(out)
    record, states = replay.record, replay.states
    times = record.times_s
    logged = {"color": "0.4", "linewidth": 0.8, "label": "logged"}
    simulated = {"color": "C0", "linewidth": 1.0, "label": f"simulated ({replay.params.name})"}
    figure = new_figure("replay_track")
    ax = figure.add_subplot()
    paths = [(record.pose[:, :2], logged["color"]), (states[:, :2], simulated["color"])]
    finite = [xy[np.all(np.isfinite(xy), axis=1)] for xy, _ in paths]
    _top_view(ax, finite, replay.params.floor.size_m, heightmap, True, paths)
    ax.plot(record.pose[:, 0], record.pose[:, 1], **logged)
    ax.plot(states[:, 0], states[:, 1], **simulated)
    ax.set_title("ground track")
    _legend(ax, on=figure, loc="outside lower center", ncols=2)
    written = save_figure(figure, out / "replay_track")
    figure = new_figure("replay_series")
    axes = figure.subplots(4, 2, sharex=True).T.ravel()
    rows = (
        ("x (m)", record.pose[:, 0], states[:, 0]),
        ("y (m)", record.pose[:, 1], states[:, 1]),
        ("yaw (rad)", record.pose[:, 2], states[:, 2]),
        ("wheel speed (rad/s)", record.wheel_speed_rad_s, replay.wheel_speed_rad_s),
        ("x rate (m/s)", replay.logged_velocities[:, 0], states[:, 3]),
        ("y rate (m/s)", replay.logged_velocities[:, 1], states[:, 4]),
        ("yaw rate (rad/s)", replay.logged_velocities[:, 2], states[:, 5]),
    )
    for ax, (label, log_values, sim_values) in zip(axes, rows):
        ax.plot(times, log_values, **logged)
        ax.plot(times, sim_values, **simulated)
        ax.set_ylabel(label)
    _legend(axes[0], loc="best")
    ax = axes[-1]
    noise = replay.summary()["residuals"]
    ax.plot(times, replay.position_residual_m, color="C3", linewidth=0.8, label="position (m)")
    ax.plot(times, np.abs(replay.yaw_residual_rad), color="C2", linewidth=0.8, label="|yaw| (rad)")
    ax.axhline(noise["position_m"]["noise_rms"], color="C3", linestyle=":", label="noise rms")
    ax.set_ylabel("residual")
    ax.set_yscale("log")
    _legend(ax, loc="best")
    for ax in axes:
        _time_axis(ax, float(times[0]), float(times[-1]))
    for ax in axes[3::4]:
        ax.set_xlabel("time (s)")
    return written + save_figure(figure, out / "replay_series")


@rc_context(PAPER_STYLE)
def plot_floor_fit(
    fit: FloorFit,
    stem: str | Path,
    floor_size_m: tuple[float, float],
    records: Sequence[FlightRecord] = (),
) -> list[Path]:
    """An identified heightmap (`ff_gym.sysid.floor_identification`) over the whole floor: its
    slope at each node and the slope's posterior standard deviation, each with the covered
    nodes outlined and the logged tracks of `records`."""
    figure = new_figure("floor_fit")
    heightmap = fit.heightmap
    rows, cols = heightmap.heights_m.shape
    x0, y0 = heightmap.origin_m
    xs = x0 + heightmap.spacing_m * np.arange(cols)
    ys = y0 + heightmap.spacing_m * np.arange(rows)
    half = np.array(floor_size_m) / 2
    slope_y, slope_x = np.gradient(heightmap.heights_m, heightmap.spacing_m)
    panels = (
        ("slope (mm/m)", 1e3 * np.hypot(slope_x, slope_y)),
        ("its std (mm/m)", 1e3 * fit.slope_std),
    )
    for ax, (label, values) in zip(figure.subplots(1, 2), panels):
        image = ax.pcolormesh(xs, ys, values, shading="gouraud", cmap=FLOOR_COLORMAP)
        figure.colorbar(image, ax=ax, label=label, shrink=0.9)
        if fit.covered.any() and not fit.covered.all():
            ax.contour(xs, ys, fit.covered.astype(float), levels=[0.5], colors="C3")
        for record in records:
            ax.plot(record.pose[:, 0], record.pose[:, 1], color="0.2", linewidth=0.4)
        ax.add_patch(Rectangle(-half, *floor_size_m, fc="none", ec="0.3", lw=0.8))
        ax.set(xlim=(-half[0], half[0]), ylim=(-half[1], half[1]), xlabel="x (m)", ylabel="y (m)")
        ax.set_aspect("equal")
    figure.suptitle(
        f"identified floor: {100 * fit.covered_fraction:.0f}% of the nodes covered (red outline)"
    )
    return save_figure(figure, stem)
