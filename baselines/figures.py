"""The paper's figures (section IV-A) of recorded episodes, as PNG files.

Each function draws one figure of `baselines.episode.EpisodeLog` s, writes it to ``path``
as a PNG of ``FIGURE_SIZES_IN[name]`` inches at ``DPI`` and returns the path. Figures are
built on `matplotlib.figure.Figure` directly, not pyplot: no display is needed, none stays
open. NaN estimates or references are left out, an episode without a plan is drawn
without one, and an episode of a single step still gives a figure.

    plot_ground_track([log], "track.png", params.floor.size_m)
    plot_coordinates(log, "coordinates.png")
    plot_velocities(log, "velocities.png")
    plot_actuation(log, "actuation.png", params.wheel.torque_limit_nm,
                   params.wheel.rated_speed_rad_s)
    plot_montecarlo(logs, "montecarlo.png", params.floor.size_m)
    plot_stabilize(controlled, uncontrolled, "stabilize.png", params.floor.size_m)
    plot_replay(replay, "out/replay")  # a flight log against its re-simulation (PNG + PDF)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from baselines.episode import EpisodeLog
from ff_gym.replay import Replay

DPI = 120
FIGURE_SIZES_IN: dict[str, tuple[float, float]] = {
    "ground_track": (6.0, 9.0),
    "coordinates": (9.0, 7.0),
    "velocities": (9.0, 7.0),
    "actuation": (12.0, 7.5),
    "montecarlo": (13.0, 8.0),
    "stabilize": (12.0, 9.0),
    "replay_track": (6.0, 6.0),
    "replay_series": (12.0, 10.0),
}
LOG_FLOOR = 1e-4  # smallest distance (m) or speed (m/s) drawn on a log axis
YAW_LINEAR_DEG = 1.0  # yaw errors within this are drawn linearly, beyond on a log scale
HEADING_ARROWS = 6  # per track
ARROW_FRACTION = 0.05  # heading arrow length over the side of the view
MIN_VIEW_M = 0.1  # smallest side of a zoomed top view
PLAN_SAMPLES = 300  # points per drawn plan
STATE_STYLES: dict[str, dict] = {
    "true": {"color": "C0", "linewidth": 1.5},
    "estimate": {"color": "C1", "linewidth": 0.8},
    "plan": {"color": "k", "linestyle": "--", "linewidth": 1.2},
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


def _yaw_error_deg(log: EpisodeLog) -> np.ndarray:
    """Yaw error (T,) deg from the goal (or 0), unwrapped: whole turns taken still count."""
    error = log.states[:, 2] - _goal_or_origin(log)[2]
    return np.degrees(_same_branch(error, np.zeros_like(error)))


def _plan_xy(log: EpisodeLog) -> np.ndarray:
    """The plan's path (PLAN_SAMPLES, 2) m; empty without a plan."""
    if log.trajectory is None:
        return np.empty((0, 2))
    times = np.linspace(0.0, log.trajectory.duration_s, PLAN_SAMPLES)
    return log.trajectory.sample(times)[0][:, :2]


# ---------------------------------------------------------------- drawing helpers


def _new_figure(name: str, right_in: float = 0.3) -> Figure:
    """A figure of FIGURE_SIZES_IN[name] with fixed margins (in) for the tick and axis
    labels (a fixed layout draws in two thirds of the time of a constrained one)."""
    width_in, height_in = FIGURE_SIZES_IN[name]
    figure = Figure(figsize=(width_in, height_in))
    figure.subplots_adjust(
        left=0.9 / width_in,
        right=1.0 - right_in / width_in,
        bottom=0.65 / height_in,
        top=1.0 - 0.4 / height_in,
        hspace=0.35,
        wspace=0.25,
    )
    return figure


def _save(figure: Figure, path: str | Path) -> Path:
    """Write `figure` as a PNG at DPI and release its artists."""
    path = Path(path)
    figure.savefig(path, dpi=DPI, format="png")
    figure.clear()
    return path


def _colors(count: int) -> list:
    """`count` distinct colours: tab10 up to ten, a continuous map beyond."""
    if count <= 10:
        return [colormaps["tab10"](i) for i in range(count)]
    return [colormaps["turbo"](v) for v in np.linspace(0.05, 0.95, count)]


def _time_axis(ax: Axes, start_s: float, end_s: float) -> None:
    """Time limits (when the span is not empty) and a grid."""
    if end_s > start_s:
        ax.set_xlim(start_s, end_s)
    ax.grid(True, alpha=0.3)


def _mark_plan_end(ax: Axes, log: EpisodeLog) -> None:
    """A dotted vertical line where the plan ends, when it ends within the episode."""
    if log.trajectory is not None and log.trajectory.duration_s < log.times_s[-1]:
        ax.axvline(log.trajectory.duration_s, color="0.5", linestyle=":", linewidth=1)


def _top_view(
    ax: Axes,
    logs: Sequence[EpisodeLog],
    colors: Sequence,
    floor_size_m: tuple[float, float],
    detailed: bool,
    whole_floor: bool = True,
) -> None:
    """The floor (outline centred on the origin) and each log's track in its colour, in
    equal axes (m); the view spans the whole floor and the tracks, or (``whole_floor``
    False) only the tracks, plans and goals. See `_draw_track` for `detailed`."""
    width, height = floor_size_m
    floor = Rectangle((-width / 2, -height / 2), width, height, fc="0.96", ec="0.3", zorder=0)
    ax.add_patch(floor)
    ax.plot([0], [0], marker="+", color="0.3", markersize=10, linestyle="none")
    points = [log.states[:, :2] for log in logs]
    if detailed:
        points += [_plan_xy(log) for log in logs]
        points += [goal[None, :2] for goal in map(_goal, logs) if goal is not None]
    if whole_floor:
        points.append(np.array([[-width / 2, -height / 2], [width / 2, height / 2]]))
    points_xy = np.concatenate(points)
    low, high = points_xy.min(axis=0), points_xy.max(axis=0)
    side = max(float(np.max(high - low)), MIN_VIEW_M)
    centre, half = (low + high) / 2, np.maximum((high - low) / 2, MIN_VIEW_M / 2) + 0.05 * side
    ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
    ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
    ax.set_aspect("equal", adjustable="box")
    for log, color in zip(logs, colors):
        _draw_track(ax, log, color, detailed, arrow_m=ARROW_FRACTION * side)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)


def _draw_track(ax: Axes, log: EpisodeLog, color, detailed: bool, arrow_m: float) -> None:
    """One episode's followed track (solid) and start marker (o); `detailed` adds its plan
    (dashed, on top), end (s) and goal (*) markers and heading arrows of `arrow_m` m."""
    xy = log.states[:, :2]
    ax.plot(*xy.T, color=color, linewidth=1.8 if detailed else 0.8, alpha=0.6 if detailed else 1)
    ax.plot(*xy[0], marker="o", color=color, markersize=6 if detailed else 3)
    if not detailed:
        return
    ax.plot(*_plan_xy(log).T, color=color, linestyle="--", linewidth=1.2)
    ax.plot(*xy[-1], marker="s", color=color, markersize=7, markerfacecolor="none")
    goal = _goal(log)
    if goal is not None:
        ax.plot(*goal[:2], marker="*", color=color, markersize=12, markeredgecolor="k")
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
        width=0.006,
    )


def _track_legend(ax: Axes, detailed: bool) -> None:
    """A legend of the line styles and markers (colours tell the episodes apart)."""
    handles = [
        Line2D([], [], color="k", label="followed"),
        Line2D([], [], color="k", marker="o", linestyle="none", label="start"),
    ]
    if detailed:
        handles += [
            Line2D([], [], color="k", linestyle="--", label="plan"),
            Line2D([], [], color="k", marker="s", markerfacecolor="none", ls="none", label="end"),
            Line2D([], [], color="k", marker="*", markersize=10, ls="none", label="goal"),
        ]
    ax.legend(handles=handles, loc="upper right", fontsize="small")


def _plot_state_panels(
    log: EpisodeLog, path: str | Path, name: str, columns: Sequence[int], labels: Sequence[str]
) -> Path:
    """Stacked panels of the state `columns` vs time: true (solid), estimate (thin), plan
    (dashed); angular columns (2 and 5) in degrees, yaw of each curve on the true branch."""
    figure = _new_figure(name)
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
    axes[0].legend(loc="upper right", fontsize="small", ncols=3)
    axes[-1].set_xlabel("time (s)")
    return _save(figure, path)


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
    colors = _colors(count)
    for valve in range(count):
        bars = _open_intervals(log.times_s, log.valves[:, valve])
        ax.broken_barh(
            bars, (valve - 0.35, 0.7), facecolors=colors[valve], edgecolors=colors[valve], lw=0.6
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


def _plot_over_time(
    ax: Axes,
    logs: Sequence[EpisodeLog],
    colors: Sequence,
    quantity: Callable[[EpisodeLog], np.ndarray],
    ylabel: str,
    linewidth: float,
    labels: Sequence[str | None] | None = None,
) -> None:
    """`quantity` (T,) of every log vs time, one colour (and legend label) each."""
    for log, color, label in zip(logs, colors, labels or [None] * len(logs)):
        ax.plot(log.times_s, quantity(log), color=color, linewidth=linewidth, label=label)
    _time_axis(ax, min(log.times_s[0] for log in logs), max(log.times_s[-1] for log in logs))
    ax.set_ylabel(ylabel)


def _threshold(ax: Axes, value: float, unit: str) -> None:
    """A dashed horizontal success threshold at `value` (in `unit`), labelled."""
    ax.axhline(value, color="k", linestyle="--", linewidth=1, label=f"success < {value:g} {unit}")


# ---------------------------------------------------------------- the figures


def plot_ground_track(
    logs: Sequence[EpisodeLog],
    path: str | Path,
    floor_size_m: tuple[float, float],
    title: str = "",
) -> Path:
    """Top view of the floor (`floor_size_m` x, y in m, centred on the origin) with each
    episode's track, plan, start, end, goal and heading arrows, one colour each."""
    figure = _new_figure("ground_track")
    ax = figure.subplots()
    _top_view(ax, logs, _colors(len(logs)), floor_size_m, detailed=True)
    _track_legend(ax, detailed=True)
    if title:
        ax.set_title(title)
    return _save(figure, path)


def plot_coordinates(log: EpisodeLog, path: str | Path) -> Path:
    """x (m), y (m) and yaw (deg) vs time: true, estimated and planned (after its end the
    plan's final pose; a dotted line marks the end)."""
    return _plot_state_panels(log, path, "coordinates", (0, 1, 2), ("x (m)", "y (m)", "θ (deg)"))


def plot_velocities(log: EpisodeLog, path: str | Path) -> Path:
    """xdot, ydot (m/s) and yaw rate (deg/s) vs time: true, estimated and planned."""
    labels = ("ẋ (m/s)", "ẏ (m/s)", "θ̇ (deg/s)")
    return _plot_state_panels(log, path, "velocities", (3, 4, 5), labels)


def plot_actuation(
    log: EpisodeLog, path: str | Path, torque_limit_nm: float, rated_speed_rad_s: float
) -> Path:
    """The paper's actuation figure: wheel motor torque (N m, with its limits) top left,
    wheel speed (rad/s, measured raw and estimated, with the rated speed) top right, and
    each thruster's open 0.1 s slots and total open time below."""
    figure = _new_figure("actuation", right_in=1.1)
    grid = figure.add_gridspec(2, 2, height_ratios=(1.0, 1.2))
    torque_ax, speed_ax = figure.add_subplot(grid[0, 0]), figure.add_subplot(grid[0, 1])
    times = log.times_s

    torque_ax.plot(times, log.wheel_torque_nm, drawstyle="steps-post", linewidth=0.8)
    for sign in (1, -1):
        torque_ax.axhline(sign * torque_limit_nm, color="r", linestyle="--", linewidth=1)
    torque_ax.set_ylabel("wheel motor torque (N m)")

    speed_ax.plot(times, log.measurements[:, 3], color="0.55", linewidth=1.6, label="raw")
    if np.any(np.isfinite(log.estimates[:, 6])):
        speed_ax.plot(times, log.estimates[:, 6], color="C1", linewidth=0.8, label="estimate")
    for sign in (1, -1):
        speed_ax.axhline(sign * rated_speed_rad_s, color="r", linestyle="--", linewidth=1)
    speed_ax.set_ylabel("wheel speed (rad/s)")
    speed_ax.legend(loc="upper right", fontsize="small")

    for ax in (torque_ax, speed_ax):
        _time_axis(ax, times[0], times[-1])
        ax.set_xlabel("time (s)")
    _draw_valve_raster(figure.add_subplot(grid[1, :]), log)
    return _save(figure, path)


def plot_montecarlo(
    logs: Sequence[EpisodeLog],
    path: str | Path,
    floor_size_m: tuple[float, float],
    thresholds: tuple[float, float] = (0.05, 0.05),
) -> Path:
    """The paper's Monte Carlo figure: every episode's ground track on the floor (left);
    distance to the goal (m) and speed (m/s) vs time (right, log y) with the success
    `thresholds` (distance m, speed m/s) dashed."""
    figure = _new_figure("montecarlo")
    grid = figure.add_gridspec(2, 2, width_ratios=(1.0, 1.6))
    track_ax = figure.add_subplot(grid[:, 0])
    distance_ax = figure.add_subplot(grid[0, 1])
    speed_ax = figure.add_subplot(grid[1, 1], sharex=distance_ax)
    colors = _colors(len(logs))
    _top_view(track_ax, logs, colors, floor_size_m, detailed=False)
    _track_legend(track_ax, detailed=False)
    track_ax.set_title(f"{len(logs)} episodes")
    _plot_over_time(distance_ax, logs, colors, _distance_m, "distance to goal (m)", 0.8)
    _plot_over_time(speed_ax, logs, colors, _speed_m_s, "speed (m/s)", 0.8)
    for ax, threshold, unit in zip((distance_ax, speed_ax), thresholds, ("m", "m/s")):
        _threshold(ax, threshold, unit)
        ax.set_yscale("log")
        ax.legend(loc="upper right", fontsize="small")
    speed_ax.set_xlabel("time (s)")
    return _save(figure, path)


def plot_stabilize(
    controlled: EpisodeLog,
    uncontrolled: EpisodeLog,
    path: str | Path,
    floor_size_m: tuple[float, float],
) -> Path:
    """The controlled and the uncontrolled response to the same push: each ground track,
    zoomed to it (left, controlled on top), and the distance from the goal (the origin; m,
    log y) and yaw error (deg, unwrapped; linear within YAW_LINEAR_DEG, log beyond) vs
    time (right)."""
    figure = _new_figure("stabilize")
    grid = figure.add_gridspec(2, 2, width_ratios=(1.0, 1.8))
    logs, colors, labels = (controlled, uncontrolled), ("C0", "C3"), ("controlled", "uncontrolled")
    for row, (log, color, label) in enumerate(zip(logs, colors, labels)):
        track_ax = figure.add_subplot(grid[row, 0])
        _top_view(track_ax, [log], [color], floor_size_m, detailed=True, whole_floor=False)
        track_ax.set_title(label)
    _track_legend(track_ax, detailed=True)  # on the uncontrolled track
    distance_ax = figure.add_subplot(grid[0, 1])
    yaw_ax = figure.add_subplot(grid[1, 1], sharex=distance_ax)
    _plot_over_time(distance_ax, logs, colors, _distance_m, "distance from goal (m)", 1.2, labels)
    _plot_over_time(yaw_ax, logs, colors, _yaw_error_deg, "yaw error (deg)", 1.2, labels)
    distance_ax.set_yscale("log")
    yaw_ax.set_yscale("symlog", linthresh=YAW_LINEAR_DEG)
    distance_ax.legend(loc="lower right", fontsize="small")
    yaw_ax.set_xlabel("time (s)")
    return _save(figure, path)


def plot_replay(replay: Replay, out: str | Path) -> list[Path]:
    """A flight log against its re-simulation (`ff_gym.replay.replay`): the ground track
    (``replay_track``) and, over time, x, y, yaw, their rates, the wheel speed and the
    position and yaw residuals with the sensor noise (``replay_series``); PNG and PDF."""
    out = Path(out)
    record, states = replay.record, replay.states
    times = record.times_s
    logged = {"color": "0.4", "linewidth": 0.8, "label": "logged"}
    simulated = {"color": "C0", "linewidth": 1.2, "label": f"simulated ({replay.params.name})"}
    figure = _new_figure("replay_track")
    ax = figure.add_subplot()
    ax.plot(record.pose[:, 0], record.pose[:, 1], **logged)
    ax.plot(states[:, 0], states[:, 1], **simulated)
    ax.set(xlabel="x (m)", ylabel="y (m)", aspect="equal", title="ground track")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    paths = _save_both(figure, out / "replay_track")
    figure = _new_figure("replay_series")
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
    axes[0].legend(loc="best", fontsize="small")
    ax = axes[-1]
    noise = replay.summary()["residuals"]
    ax.plot(times, replay.position_residual_m, color="C3", linewidth=0.8, label="position (m)")
    ax.plot(times, np.abs(replay.yaw_residual_rad), color="C2", linewidth=0.8, label="|yaw| (rad)")
    ax.axhline(noise["position_m"]["noise_rms"], color="C3", linestyle=":", label="noise rms")
    ax.set_ylabel("residual")
    ax.set_yscale("log")
    ax.legend(loc="best", fontsize="small")
    for ax in axes:
        _time_axis(ax, float(times[0]), float(times[-1]))
    for ax in axes[3::4]:
        ax.set_xlabel("time (s)")
    return paths + _save_both(figure, out / "replay_series")


def _save_both(figure: Figure, stem: Path) -> list[Path]:
    """`figure` as ``stem.png`` (at DPI) and ``stem.pdf``; released after."""
    pdf = stem.with_suffix(".pdf")
    figure.savefig(pdf, format="pdf")
    return [pdf, _save(figure, stem.with_suffix(".png"))]
