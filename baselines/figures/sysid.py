"""The figures of system identification: a flight log against its re-simulation
(`ff_gym.sysid.replay`) and an identified floor (`ff_gym.sysid.floor_identification`).

    plot_replay(replay, "out/replay", heightmap)  # writes replay_track and replay_series
    plot_floor_fit(identification.floor, "out/identified_floor", floor_size_m, records)
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import rc_context
from matplotlib.patches import Rectangle

import baselines.figures.style as style
from baselines.figures.top_view import FLOOR_COLORMAP, draw_top_view
from ff_gym.floor import Heightmap
from ff_gym.sysid.flight_record import FlightRecord
from ff_gym.sysid.floor_identification import FloorFit
from ff_gym.sysid.replay import Replay


@rc_context(style.PAPER_STYLE)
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
    figure = style.new_figure("replay_track")
    ax = figure.add_subplot()
    paths = [(record.pose[:, :2], logged["color"]), (states[:, :2], simulated["color"])]
    finite = [xy[np.all(np.isfinite(xy), axis=1)] for xy, _ in paths]
    draw_top_view(ax, finite, replay.params.floor.size_m, heightmap, True, paths)
    ax.plot(record.pose[:, 0], record.pose[:, 1], **logged)
    ax.plot(states[:, 0], states[:, 1], **simulated)
    ax.set_title("ground track")
    style.legend(ax, on=figure, loc="outside lower center", ncols=2)
    written = style.save_figure(figure, out / "replay_track")
    figure = style.new_figure("replay_series")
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
    style.legend(axes[0], loc="best")
    ax = axes[-1]
    noise = replay.summary()["residuals"]
    ax.plot(times, replay.position_residual_m, color="C3", linewidth=0.8, label="position (m)")
    ax.plot(times, np.abs(replay.yaw_residual_rad), color="C2", linewidth=0.8, label="|yaw| (rad)")
    ax.axhline(noise["position_m"]["noise_rms"], color="C3", linestyle=":", label="noise rms")
    ax.set_ylabel("residual")
    ax.set_yscale("log")
    style.legend(ax, loc="best")
    for ax in axes:
        style.time_axis(ax, float(times[0]), float(times[-1]))
    for ax in axes[3::4]:
        ax.set_xlabel("time (s)")
    return written + style.save_figure(figure, out / "replay_series")


@rc_context(style.PAPER_STYLE)
def plot_floor_fit(
    fit: FloorFit,
    stem: str | Path,
    floor_size_m: tuple[float, float],
    records: Sequence[FlightRecord] = (),
) -> list[Path]:
    """An identified heightmap (`ff_gym.sysid.floor_identification`) over the whole floor: its
    slope at each node and the slope's posterior standard deviation, each with the covered
    nodes outlined and the logged tracks of `records`."""
    figure = style.new_figure("floor_fit")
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
    return style.save_figure(figure, stem)
