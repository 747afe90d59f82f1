"""Episodes on a top view (`draw_top_view`): each one's followed track, start, end, plan,
goal and heading arrows in its colour, or on a whole-floor view of many the tracks, starts,
goals and failed ends; an episode's course where its task has one (`draw_course`: the
waypoints, numbered, and the keep-out discs; once in grey on a detailed view, in each
episode's colour on a view of many). Each mark carries its `TRACK_MARKS` gid, so a legend
lists it once, as a black key, whatever colours it is drawn in."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes

import baselines.figures.style as style
from baselines.evaluation.episode import EpisodeLog
from baselines.figures.top_view import DISC_ALPHA, draw_course, draw_top_view
from ff_gym.floor import Heightmap

HEADING_ARROWS = 6  # per track
ARROW_FRACTION = 0.05  # heading arrow length over the side of the view
PLAN_SAMPLES = 300  # points per drawn plan
COURSE_COLOR = "0.3"  # a detailed view's course: one for every episode drawn
TRACK_MARKS: dict[str, tuple[str, dict]] = {  # gid of a drawn mark: legend label, black key
    "track": ("followed", {"color": "k"}),
    "plan": ("plan", {"color": "k", "linestyle": "--"}),
    "start": ("start", {"color": "k", "marker": "o", "linestyle": "none"}),
    "end": ("end", {"color": "k", "marker": "s", "markerfacecolor": "none", "ls": "none"}),
    "failed": ("end (failed)", {"color": "k", "marker": "x", "linestyle": "none"}),
    "goal": ("goal", {"color": "k", "marker": "*", "markersize": 7, "linestyle": "none"}),
    "heading": ("heading", {"color": "k", "marker": r"$\rightarrow$", "ms": 8, "ls": "none"}),
    "waypoint": ("waypoint", {"color": "k", "marker": "D", "ms": 3.5, "linestyle": "none"}),
    "target": ("target", {"color": "k", "linestyle": "--", "linewidth": 0.7}),  # docking's
    "corridor": ("approach corridor", {"color": "k", "linewidth": 2.0, "alpha": 0.6}),
    "capture": ("capture", {"color": "k", "marker": "P", "linestyle": "none"}),
    "disc": (
        "keep-out disc",
        {"color": "k", "marker": "o", "ms": 8, "alpha": DISC_ALPHA, "linestyle": "none"},
    ),
}


def _goal(log: EpisodeLog) -> np.ndarray | None:
    """The goal pose (3,) m, m, rad: the course's last target, else the plan's end, else
    the final reference, else None."""
    if log.task is not None:
        return np.array(log.task.course.targets[-1, :3])
    if log.trajectory is not None:
        return np.array(log.trajectory.states[-1, :3])
    final = log.references[-1, :3]
    return np.array(final) if np.all(np.isfinite(final)) else None


def goal_or_origin(log: EpisodeLog) -> np.ndarray:
    """The goal pose (3,) m, m, rad, or the origin without one."""
    goal = _goal(log)
    return goal if goal is not None else np.zeros(3)


def _plan_xy(log: EpisodeLog) -> np.ndarray:
    """The plan's path (PLAN_SAMPLES, 2) m; empty without a plan or for a plan that holds
    one position (it shows as its goal)."""
    if log.trajectory is None:
        return np.empty((0, 2))
    times = np.linspace(0.0, log.trajectory.duration_s, PLAN_SAMPLES)
    xy = log.trajectory.sample(times)[0][:, :2]
    return xy if np.ptp(xy, axis=0).max() > 0 else np.empty((0, 2))


def _course(log: EpisodeLog) -> tuple[np.ndarray, np.ndarray]:
    """The episode's waypoints (x, y; the targets before the goal) and keep-out discs (x,
    y, radius), m; both empty without a course."""
    if log.task is None:
        return np.empty((0, 2)), np.empty((0, 3))
    return log.task.course.targets[:-1, :2], log.task.course.discs


def _track_points(logs: Sequence[EpisodeLog], detailed: bool) -> list[np.ndarray]:
    """The positions (m) a top view of `logs` must show: tracks, waypoints and the discs'
    extents, and with `detailed` also plans and goals."""
    points = [log.states[:, :2] for log in logs]
    for waypoints, discs in map(_course, logs):
        points += [waypoints, discs[:, :2] - discs[:, 2:], discs[:, :2] + discs[:, 2:]]
    if detailed:
        points += [_plan_xy(log) for log in logs]
        points += [goal[:2] for goal in map(_goal, logs) if goal is not None]
    return points


def _draw_courses(ax: Axes, logs: Sequence[EpisodeLog], colors: Sequence, detailed: bool) -> None:
    """Each episode's course (`draw_course`): on a detailed view each distinct course
    once, in COURSE_COLOR, its waypoints numbered; else in the episode's colour."""
    drawn = set()
    for log, color in zip(logs, colors):
        waypoints, discs = _course(log)
        key = (waypoints.tobytes(), discs.tobytes())
        if not (len(waypoints) or len(discs)) or (detailed and key in drawn):
            continue
        drawn.add(key)
        draw_course(ax, waypoints, discs, COURSE_COLOR if detailed else color, numbered=detailed)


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
        if not log.succeeded():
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


def draw_tracks(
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
    """`draw_top_view` of `logs` with their courses (`_draw_courses`), each one's
    `_draw_track` in its colour (labelled with `labels` when given) and the legend in the
    corner with most room (or, given `legend_columns`, below the figure in that many
    columns)."""
    points = _track_points(logs, detailed)
    paths = [(log.states[:, :2], color) for log, color in zip(logs, colors)]
    side_m, corner = draw_top_view(ax, points, floor_size_m, heightmap, zoom, paths)
    _draw_courses(ax, logs, colors, detailed)
    for log, color, label in zip(logs, colors, labels or [""] * len(logs)):
        _draw_track(ax, log, color, detailed, ARROW_FRACTION * side_m, label)
    if not detailed and logs:
        goals = np.unique([goal_or_origin(log)[:2] for log in logs], axis=0)
        ax.plot(*goals.T, marker="*", color="k", ms=7, ls="none", zorder=3, gid="goal")
    if legend_columns:
        style.legend(
            ax, on=ax.figure, marks=TRACK_MARKS, loc="outside lower center", ncols=legend_columns
        )
    else:
        style.legend(ax, marks=TRACK_MARKS, loc=corner)
