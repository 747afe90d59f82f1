"""A docking episode's figure: both bodies' tracks over the floor, and the approach in time.

`DockingTrack.record` samples an episode of a docking task as it runs (every
`SAMPLE_S`: the platform's and the target's true positions, the probe tip's distance
from the receptacle's mouth, and its distance out along the receptacle's axis, whose rate
of shrinking is the closing speed the capture envelope bounds);
`plot_docking` draws one or several (one per policy) side by side with the floor:

- left, a top view zoomed to the tracks: each policy's platform track and the target's
  (dashed, one per episode: the same scenario draws the same target), the target's
  keep-out disc (its bounding circle) where each episode began, and at the capture the
  approach corridor (the receptacle's axis out to the standoff) and the platform's centre;
- right, the probe tip's distance from the mouth (m, log scale) and the closing speed
  along the axis (m/s) over time, with the envelope's closing-speed bound.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.patches import Circle
from matplotlib.pyplot import rc_context

from baselines.figures import style
from baselines.figures.top_view import DISC_ALPHA, draw_top_view
from baselines.figures.tracks import TRACK_MARKS
from ff_gym.floor import Heightmap
from ff_gym.geometry import body_to_world
from ff_gym.tasks.docking import TARGET_NAME, DockTask

SAMPLE_S = 0.1  # the record's spacing
MIN_DISTANCE_M = 1e-3  # the log scale's floor: a probe inside the mouth shows here


@dataclass
class DockingTrack:
    """One docking episode, sampled (see the module): times (s); the platform's and the
    target's (x, y) (m); the tip-to-mouth distance and the tip's distance out along the
    receptacle's axis (m, negative past the mouth); the mouth and its axis (x, y m, rad);
    the capture's time (s, or None); the target's bounding radius and the approach's
    standoff (m), for the keep-out disc and the corridor."""

    standoff_m: float
    times_s: list[float] = field(default_factory=list)
    platform_xy: list[tuple[float, float]] = field(default_factory=list)
    target_xy: list[tuple[float, float]] = field(default_factory=list)
    distance_m: list[float] = field(default_factory=list)
    axial_m: list[float] = field(default_factory=list)
    mouth_axis: list[tuple[float, float, float]] = field(default_factory=list)
    capture_s: float | None = None
    target_radius_m: float = 0.0

    def record(self, task: DockTask, info: dict[str, Any]) -> None:
        """Take this step's `info` (a docking env's) if a sample is due."""
        time_s = info["time_s"]
        if self.capture_s is None and info["docking"]["captured"]:
            self.capture_s = time_s
        if self.times_s and time_s < self.times_s[-1] + SAMPLE_S - 1e-9:
            return
        platform, target = info["state"], info["bodies"][TARGET_NAME]
        tip = np.add(platform[:2], body_to_world(*task.probe.position_m, platform[2]))
        mouth = np.add(target[:2], body_to_world(*task.receptacle.position_m, target[2]))
        self.times_s.append(time_s)
        self.platform_xy.append((float(platform[0]), float(platform[1])))
        self.target_xy.append((float(target[0]), float(target[1])))
        axis = float(target[2] + task.receptacle.axis_rad)
        self.distance_m.append(float(np.hypot(*(tip - mouth))))
        self.axial_m.append(float(np.dot(tip - mouth, (math.cos(axis), math.sin(axis)))))
        self.mouth_axis.append((*mouth.tolist(), axis))
        self.target_radius_m = task.target.radius_m

    def closing_speed_m_s(self) -> np.ndarray:
        """How fast the tip's distance along the axis shrinks between samples (m/s), one
        fewer than the samples."""
        return -np.diff(self.axial_m) / np.diff(self.times_s)


@rc_context(style.PAPER_STYLE)
def plot_docking(
    tracks: Mapping[str, DockingTrack],
    stem: str | Path,
    floor_size_m: tuple[float, float],
    heightmap: Heightmap | None,
    closing_bound_m_s: float,
    title: str = "",
) -> list[Path]:
    """The figure of the module docstring: `tracks` by policy name; `closing_bound_m_s`
    the envelope's bound."""
    figure = style.new_figure("docking")
    top, distance_ax = figure.subplots(1, 2, width_ratios=(1.1, 1))
    speed_ax = distance_ax.twinx()
    colors = style.distinct_colors(len(tracks))
    points = [np.array(t.platform_xy + t.target_xy) for t in tracks.values()]
    _, corner = draw_top_view(top, points, floor_size_m, heightmap, zoom=True)
    for (name, track), color in zip(tracks.items(), colors):
        platform, target = np.array(track.platform_xy), np.array(track.target_xy)
        top.plot(*platform.T, color=color, label=name)
        top.plot(*target.T, color=color, ls="--", lw=0.7, gid="target")
        disc = Circle(target[0], track.target_radius_m, fc=color, ec=color, alpha=DISC_ALPHA)
        disc.set_gid("disc")
        top.add_patch(disc)
        times = np.array(track.times_s)
        if track.capture_s is not None:
            at = min(int(np.searchsorted(times, track.capture_s)), len(times) - 1)
            x, y, axis = track.mouth_axis[at]
            out = (x + track.standoff_m * math.cos(axis), y + track.standoff_m * math.sin(axis))
            top.plot((x, out[0]), (y, out[1]), color=color, lw=2.0, alpha=0.6, gid="corridor")
            top.plot(*platform[at], marker="P", color=color, ls="none", gid="capture")
        distance_ax.semilogy(times, np.maximum(track.distance_m, MIN_DISTANCE_M), color=color)
        speed_ax.plot(times[1:], track.closing_speed_m_s(), color=color, lw=0.6, alpha=0.7)
    speed_ax.axhline(closing_bound_m_s, color="0.3", ls=":", lw=0.8)
    speed_ax.set_ylim(-2 * closing_bound_m_s, 4 * closing_bound_m_s)
    distance_ax.set_xlabel("time (s)")
    distance_ax.set_ylabel("probe tip to mouth (m)")
    speed_ax.set_ylabel("closing speed along the axis (m/s); dotted: bound")
    style.time_axis(distance_ax, 0.0, max(t.times_s[-1] for t in tracks.values()))
    style.legend(top, marks=TRACK_MARKS, loc=corner)
    if title:
        figure.suptitle(title)
    return style.save_figure(figure, stem)
