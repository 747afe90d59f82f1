"""The figures of recorded episodes: valid PNGs of the stated size, nothing left open,
valve activity visible, episodes without plan or estimate and very short ones drawn."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgb

from baselines import figures
from baselines.episode import EpisodeLog
from baselines.trajectory import Trajectory

DT_S = 0.01  # env rate
SLOT_STEPS = 10  # steps per 100 ms valve slot
FLOOR_M = (4.8, 9.0)
TORQUE_LIMIT_NM, RATED_SPEED_RAD_S = 0.5, 54.5
START = np.array([1.5, -2.0, 2.5])
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def straight_plan(start: np.ndarray, duration_s: float, knots: int = 6) -> Trajectory:
    """A rest-to-rest straight move from `start` (x, y, yaw) to the origin, smoothstep in
    time, with zero inputs (9 columns: wheel torque and eight thrusts)."""
    tau = np.linspace(0.0, 1.0, knots)
    blend, rate = 3 * tau**2 - 2 * tau**3, (6 * tau - 6 * tau**2) / duration_s
    accel = (6 - 12 * tau) / duration_s**2
    states = np.zeros((knots, 7))
    derivatives = np.zeros((knots, 7))
    states[:, :3] = np.outer(1 - blend, start)
    states[:, 3:6] = np.outer(-rate, start)
    states[:, 6] = 27.2
    derivatives[:, :3] = states[:, 3:6]
    derivatives[:, 3:6] = np.outer(-accel, start)
    return Trajectory(tau * duration_s, states, np.zeros((knots, 9)), derivatives)


def synthetic_log(
    steps: int = 300,
    plan: bool = True,
    estimate: bool = True,
    valves_open: bool = True,
) -> EpisodeLog:
    """A made-up episode of `steps` steps: the plan's straight move plus a small wobble,
    noisy measurements, a bang-bang wheel torque, valves open in a pattern of slots."""
    rng = np.random.default_rng(0)
    times = DT_S * np.arange(steps + 1)
    motion = straight_plan(START, max(0.6 * times[-1], DT_S))
    trajectory = motion if plan else None
    states = np.array([motion.state_at(t) for t in times])
    states[:, 0] += 0.05 * np.sin(2.0 * times)
    states[:, 6] = 27.2 + 20.0 * np.sin(0.5 * times)
    measurements = states[:, [0, 1, 2, 6]] + rng.normal(0.0, 0.01, (steps + 1, 4))
    references = (
        np.array([trajectory.state_at(t) for t in times])
        if trajectory is not None
        else np.full((steps + 1, 7), np.nan)
    )
    slots = np.arange(steps + 1) // SLOT_STEPS
    valves = np.array([(slots + k) % 5 == 0 for k in range(8)]).T & valves_open
    return EpisodeLog(
        times_s=times,
        states=states,
        measurements=measurements,
        estimates=states + 0.002 if estimate else np.full((steps + 1, 7), np.nan),
        references=references,
        valves=valves,
        wheel_torque_nm=TORQUE_LIMIT_NM * np.sign(np.sin(7.0 * times)),
        valve_open_time_s=valves[:-1].sum(axis=0) * DT_S,
        valve_impulse_n_s=valves[:-1].sum(axis=0) * DT_S * 10.0,
        trajectory=trajectory,
        plan_time_s=0.1,
        time_to_success_s=math.nan,
        terminated=False,
        truncated=True,
        off_floor=False,
        wall_s=0.0,
        nominal_thrust_n=10.0,
        rated_wheel_speed_rad_s=RATED_SPEED_RAD_S,
        end_reason="time_limit",
        final_errors=(0.0, 0.0),
    )


def expected_size(kind: str) -> tuple[int, int]:
    """(width, height) px of figure `kind`: its size in inches times the DPI."""
    width_in, height_in = figures.FIGURE_SIZES_IN[kind]
    return round(width_in * figures.DPI), round(height_in * figures.DPI)


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) px from a PNG's IHDR chunk, after checking its signature."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def draw(kind: str, logs: list[EpisodeLog], path: Path) -> Path:
    """Draw figure `kind` (a FIGURE_SIZES_IN key) of `logs`: the first one where a figure
    takes one, the first two for plot_stabilize, all where it takes many."""
    calls = {
        "ground_track": lambda: figures.plot_ground_track(logs, path, FLOOR_M, "title"),
        "coordinates": lambda: figures.plot_coordinates(logs[0], path),
        "velocities": lambda: figures.plot_velocities(logs[0], path),
        "actuation": lambda: figures.plot_actuation(
            logs[0], path, TORQUE_LIMIT_NM, RATED_SPEED_RAD_S
        ),
        "montecarlo": lambda: figures.plot_montecarlo(logs, path, FLOOR_M),
        "stabilize": lambda: figures.plot_stabilize(logs[0], logs[1], path, FLOOR_M),
    }
    return calls[kind]()


def colour_count(path: Path) -> int:
    """Number of distinct RGB colours in a PNG."""
    rgb = (matplotlib.image.imread(path)[..., :3] * 255).round().astype(np.uint32)
    return len(np.unique(rgb[..., 0] << 16 | rgb[..., 1] << 8 | rgb[..., 2]))


def pixels_near(path: Path, rgb: tuple[float, float, float], tolerance: float = 0.1) -> int:
    """Number of pixels of a PNG within `tolerance` of colour `rgb` (0..1) in each channel."""
    image = matplotlib.image.imread(path)[..., :3]
    return int(np.all(np.abs(image - np.array(rgb)) < tolerance, axis=-1).sum())


KINDS = sorted(k for k in figures.FIGURE_SIZES_IN if not k.startswith("replay"))  # test_sim2real


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> dict[str, Path]:
    """Each figure of a full synthetic log (with plan, estimate and valves open) and, where
    a figure takes two or more, a second one without plan or estimate."""
    folder = tmp_path_factory.mktemp("figures")
    logs = [synthetic_log(), synthetic_log(plan=False, estimate=False)]
    return {kind: draw(kind, logs, folder / f"{kind}.png") for kind in KINDS}


@pytest.mark.parametrize("kind", KINDS)
def test_each_figure_is_a_png_of_its_stated_size(kind, rendered):
    path = rendered[kind]
    assert path.name == f"{kind}.png"
    assert png_size(path) == expected_size(kind)
    assert path.stat().st_size > 20_000
    assert colour_count(path) > 50  # drawn, not a blank canvas
    assert plt.get_fignums() == []


BARE, SHORT, SINGLE = "no plan or estimate", "3 steps", "1 sample"
DEGENERATE = [  # the coordinates of BARE: test_plan_and_estimate_add_curves
    ("velocities", [SHORT]),
    ("actuation", [SINGLE]),
    ("ground_track", [BARE, SHORT, SINGLE]),
    ("montecarlo", [BARE, SHORT, SINGLE]),
    ("stabilize", [SHORT, SINGLE]),
]


@pytest.mark.parametrize(("kind", "cases"), DEGENERATE)
def test_episodes_without_plan_or_estimate_and_very_short_ones_are_drawn(kind, cases, tmp_path):
    made = {
        BARE: lambda: synthetic_log(plan=False, estimate=False),
        SHORT: lambda: synthetic_log(steps=3),
        SINGLE: lambda: synthetic_log(steps=0),
    }
    path = draw(kind, [made[case]() for case in cases], tmp_path / f"{kind}.png")
    assert png_size(path) == expected_size(kind)
    assert path.stat().st_size > 10_000


def test_repeated_calls_leave_no_figure_open(tmp_path):
    log = synthetic_log(steps=3)
    paths = [figures.plot_ground_track([log], tmp_path / f"{i}.png", FLOOR_M) for i in range(2)]
    assert all(path.read_bytes()[:8] == PNG_SIGNATURE for path in paths)
    assert plt.get_fignums() == []


def test_plan_and_estimate_add_curves(rendered, tmp_path):
    """The estimate (orange) and the plan (black dashes) are drawn when the log has them,
    and left out when they are NaN."""
    full = rendered["coordinates"]
    bare = draw("coordinates", [synthetic_log(plan=False, estimate=False)], tmp_path / "bare.png")
    orange, black = to_rgb("C1"), (0.0, 0.0, 0.0)
    assert pixels_near(full, orange) > 500
    assert pixels_near(bare, orange) == 0
    assert pixels_near(full, black) > pixels_near(bare, black) + 500


def test_open_valves_show_in_the_raster_and_only_there(rendered, tmp_path):
    """The full log and this one differ only in their valves: the raster (lower part of
    the actuation figure) differs and has more coloured pixels; the wheel panels above
    are identical."""
    closed = synthetic_log(valves_open=False)
    assert not closed.valves.any() and synthetic_log().valves.any()
    paths = (draw("actuation", [closed], tmp_path / "closed.png"), rendered["actuation"])
    images = [matplotlib.image.imread(path)[..., :3] for path in paths]
    height = images[0].shape[0]
    top, bottom = slice(0, int(0.4 * height)), slice(int(0.5 * height), height)
    assert np.array_equal(images[0][top], images[1][top])
    assert not np.array_equal(images[0][bottom], images[1][bottom])

    def coloured(image: np.ndarray) -> int:
        return int((np.ptp(image, axis=-1) > 0.2).sum())  # saturated, not grey or white

    assert coloured(images[1][bottom]) > coloured(images[0][bottom]) + 1000


def test_open_intervals_merge_consecutive_slots_and_ignore_the_last_row():
    times = np.arange(8) * 0.1
    is_open = np.array([0, 1, 1, 0, 1, 0, 0, 1], dtype=bool)
    intervals = figures._open_intervals(times, is_open)
    assert np.allclose(intervals, [(0.1, 0.2), (0.4, 0.1)])
