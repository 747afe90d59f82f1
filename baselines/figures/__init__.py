"""The figures of recorded runs: the paper's episode figures and those of system
identification, as PNG and PDF at print size in one style (docs/figures.md)."""

from baselines.figures.episodes import (
    plot_actuation,
    plot_compare,
    plot_coordinates,
    plot_ground_track,
    plot_montecarlo,
    plot_stabilize,
    plot_velocities,
)
from baselines.figures.sysid import plot_floor_fit, plot_replay

__all__ = [
    "plot_actuation",
    "plot_compare",
    "plot_coordinates",
    "plot_floor_fit",
    "plot_ground_track",
    "plot_montecarlo",
    "plot_replay",
    "plot_stabilize",
    "plot_velocities",
]
