"""The figures of recorded episodes: PNG and PDF at a paper's column widths with legible
fonts, nothing left open, the floor's heightmap behind top views only when given, views
zoomed to the motion, legends of exactly what is drawn, valve activity visible, episodes
without plan or estimate and very short ones drawn."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np
import pytest
from figure_support import (
    PNG_SIGNATURE,
    Drawn,
    colour_count,
    expected_size,
    is_top_view,
    pdf_size_in,
    png_size,
    record_drawn,
)
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure

from baselines import figures
from baselines.evaluation.episode import EpisodeLog, SetOutcome, TaskOutcome
from baselines.figures import docking, episodes, style, top_view
from baselines.planning.trajectory import Trajectory
from ff_gym.floor import random_heightmap
from ff_gym.params import load_platform
from ff_gym.scene import SceneBody, load_body
from ff_gym.tasks import Course
from ff_gym.tasks.docking import DEPTH_M, TARGET_FILE, TARGET_NAME, docked_pose

DT_S = 0.01  # env rate
SLOT_STEPS = 10  # steps per 100 ms valve slot
FLOOR_M = (4.8, 9.0)
TORQUE_LIMIT_NM, RATED_SPEED_RAD_S = 0.5, 54.5
START = np.array([1.5, -2.0, 2.5])
HEIGHTMAP = random_heightmap(load_platform().floor, np.random.default_rng(0))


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


def wobble_log(radius_m: float) -> EpisodeLog:
    """A bare synthetic log (no plan, no estimate) whose track is a circle of `radius_m`
    through the origin, as a push leaves a platform."""
    log = synthetic_log(plan=False, estimate=False)
    angle = np.linspace(0.0, 2 * math.pi, len(log.times_s))
    states = log.states.copy()
    states[:, 0], states[:, 1] = radius_m * np.sin(angle), radius_m * (1 - np.cos(angle))
    return dataclasses.replace(log, states=states)


def records(success: bool, plan: bool, count: int = 4, hold_s: float = 0.0) -> list[dict[str, Any]]:
    """Per-episode records as `EpisodeLog.summary` gives them (the keys plot_compare reads);
    with a hold window of `hold_s` > 0 their ``success_hold`` too (its errors NaN when the
    episode never entered the success set)."""
    made = [
        {
            "success": success,
            "time_to_success_s": 20.0 + i if success else math.nan,
            "errors": {"tracking_error_m": 0.01 * (i + 1) if plan else math.nan},
            "propellant": {"valve_open_time_total_s": 5.0 + i},
        }
        for i in range(count)
    ]
    for i, record in enumerate(made if hold_s > 0 else []):
        record["success_hold"] = {
            "window_s": hold_s,
            "held_s": hold_s if success else math.nan,
            "end_reason": "held" if success else None,
            "final_position_error_m": 0.002 * (i + 1) if success else math.nan,
            "final_yaw_error_rad": 0.01 if success else math.nan,
            "max_position_error_m": 0.0499 if success else math.nan,
            "max_yaw_error_rad": 0.02 if success else math.nan,
            "wheel_saturated_s": 3.0 * i,
            "wheel_outside_band_s": 4.0 * i + 1.0,
        }
    return made


def docking_track(captured: bool) -> docking.DockingTrack:
    """A docking episode's record: the platform closing on a target drifting at 2 cm/s,
    the probe reaching the mouth at 20 s when `captured`."""
    times = np.arange(0.0, 30.0, docking.SAMPLE_S)
    target = np.stack([0.5 + 0.02 * times, 1.0 + 0.0 * times], axis=1)
    distance = np.maximum(1.2 - 0.06 * times, 0.0 if captured else 0.3)
    track = docking.DockingTrack(
        standoff_m=0.2,
        times_s=times.tolist(),
        platform_xy=(target - np.stack([0.9 + distance, 0.0 * times], axis=1)).tolist(),
        target_xy=target.tolist(),
        distance_m=distance.tolist(),
        axial_m=distance.tolist(),
        mouth_axis=[(x - 0.25, y, math.pi) for x, y in target.tolist()],
        capture_s=20.0 if captured else None,
        target_radius_m=0.36,
    )
    return track


def draw(kind: str, logs: list[EpisodeLog], path: Path, heightmap=None) -> list[Path]:
    """Draw figure `kind` (a FIGURE_SIZES_IN key) of `logs`: the first one where a figure
    takes one, the first two for plot_stabilize and plot_compare (as two policies; with a
    2 s hold window for compare_hold), all where it takes many; top views over `heightmap`."""
    calls = {
        "ground_track": lambda: figures.plot_ground_track(logs, path, FLOOR_M, heightmap, "t"),
        "coordinates": lambda: figures.plot_coordinates(logs[0], path),
        "velocities": lambda: figures.plot_velocities(logs[0], path),
        "actuation": lambda: figures.plot_actuation(
            logs[0], path, TORQUE_LIMIT_NM, RATED_SPEED_RAD_S
        ),
        "montecarlo": lambda: figures.plot_montecarlo(logs, path, FLOOR_M, heightmap),
        "stabilize": lambda: figures.plot_stabilize(logs[0], logs[-1], path, FLOOR_M, heightmap),
        "compare": lambda: figures.plot_compare(
            {"stack": records(True, True), "agent": records(False, False)},
            {"stack": logs[0], "agent": logs[-1]},
            path,
            FLOOR_M,
            heightmap,
        ),
        "docking": lambda: docking.plot_docking(
            {"stack": docking_track(True), "agent": docking_track(False)},
            path,
            FLOOR_M,
            heightmap,
            0.03,
            "dock",
        ),
        "compare_hold": lambda: figures.plot_compare(
            {"stack": records(True, True, hold_s=2.0), "agent": records(False, False, hold_s=2.0)},
            {"stack": logs[0], "agent": logs[-1]},
            path,
            FLOOR_M,
            heightmap,
        ),
    }
    return calls[kind]()


def pixels_near(path: Path, rgb: tuple[float, float, float], tolerance: float = 0.1) -> int:
    """Number of pixels of a PNG within `tolerance` of colour `rgb` (0..1) in each channel."""
    image = matplotlib.image.imread(path)[..., :3]
    return int(np.all(np.abs(image - np.array(rgb)) < tolerance, axis=-1).sum())


def floor_pixel_fraction(path: Path) -> float:
    """Fraction of a PNG's pixels (every 4th row and column) in the floor colormap's
    tinted colours (not grey)."""
    image = matplotlib.image.imread(path)[::4, ::4, :3]
    tinted = np.ptp(image, axis=-1) > 0.03
    found = np.zeros(image.shape[:2], dtype=bool)
    for colour in top_view.FLOOR_COLORMAP(np.linspace(0.0, 1.0, 48))[:, :3]:
        found |= np.all(np.abs(image - colour) < 0.012, axis=-1)
    return float((found & tinted).mean())


@pytest.fixture
def drawn(monkeypatch) -> list[Drawn]:
    """What each figure saved while the test runs showed."""
    return record_drawn(monkeypatch)


# replay and floor_fit draw flight logs: tests/hardware/logs/test_sysid.py; the Allan
# deviation: tests/benchmarks/test_sensor_consistency.py; the navigation benchmark's outage
# figure (benchmarks/navigation.py) has no test of its size yet
ELSEWHERE = ("replay", "floor_fit", "navigation_outage", "allan_deviation")
KINDS = sorted(k for k in style.FIGURE_SIZES_IN if not k.startswith(ELSEWHERE))


@pytest.fixture(scope="module")
def rendered_with_courses(tmp_path_factory) -> dict[str, tuple[list[Path], Drawn, tuple]]:
    """Each figure (PNG, PDF, what it showed and the course it drew, `record_courses`) of
    a full synthetic log (with plan, estimate and valves open) and, where a figure takes
    two or more, a second one without plan or estimate, on the random floor map."""
    folder = tmp_path_factory.mktemp("figures")
    logs = [synthetic_log(), synthetic_log(plan=False, estimate=False)]
    figures_of = {}
    with pytest.MonkeyPatch.context() as monkeypatch:
        courses = record_courses(monkeypatch)
        seen = record_drawn(monkeypatch)  # wraps record_courses's: both see each figure
        for kind in KINDS:
            paths = draw(kind, logs, folder / kind, HEIGHTMAP)
            figures_of[kind] = (paths, seen[-1], courses[-1])
    return figures_of


@pytest.fixture(scope="module")
def rendered(rendered_with_courses) -> dict[str, tuple[list[Path], Drawn]]:
    """`rendered_with_courses` without the courses."""
    return {kind: (paths, figure) for kind, (paths, figure, _) in rendered_with_courses.items()}


def test_figures_are_a_paper_column_or_both_wide():
    for kind, (width_in, height_in) in style.FIGURE_SIZES_IN.items():
        assert width_in in (style.SINGLE_COLUMN_IN, style.DOUBLE_COLUMN_IN), kind
        assert 2.0 <= height_in <= 9.0, kind


@pytest.mark.parametrize("kind", KINDS)
def test_each_figure_is_a_png_and_a_pdf_of_its_stated_size(kind, rendered):
    (png, pdf), _ = rendered[kind]
    assert (png.name, pdf.name) == (f"{kind}.png", f"{kind}.pdf")
    assert png_size(png) == expected_size(kind)
    assert pdf_size_in(pdf) == pytest.approx(style.FIGURE_SIZES_IN[kind], abs=0.01)
    assert colour_count(png) > 50  # drawn, not a blank canvas
    assert not list(png.parent.glob("*.partial*"))
    assert plt.get_fignums() == []


@pytest.mark.parametrize("kind", KINDS)
def test_text_is_legible_at_print_size_and_legends_list_what_is_drawn(kind, rendered):
    """Every text is 7 to 9 pt at the figure's print size; every legend has exactly the
    entries of what its axes draw, once each; every line of a top view is in a legend."""
    _, figure = rendered[kind]
    assert figure.font_sizes_pt and min(figure.font_sizes_pt) >= 7.0
    assert max(figure.font_sizes_pt) <= 9.0
    assert figure.legends
    for labels, expected in figure.legends:
        assert len(labels) == len(set(labels)) and set(labels) == expected
    assert figure.unlabelled_track_lines == 0


def test_a_legend_has_no_entry_for_what_a_log_lacks(rendered):
    """The uncontrolled run has no plan and no goal: its track's legend says so; the
    controlled one's lists both."""
    _, figure = rendered["stabilize"]
    track_legends = [set(labels) for labels, _ in figure.legends if "followed" in labels]
    assert track_legends == [
        {"followed", "plan", "start", "end", "goal", "heading"},
        {"followed", "start", "end", "heading"},
    ]


@pytest.mark.parametrize("kind", ["ground_track", "montecarlo", "stabilize", "compare"])
def test_the_heightmap_is_drawn_behind_top_views_only_when_given(kind, rendered, tmp_path):
    logs = [synthetic_log(), synthetic_log(plan=False, estimate=False)]
    png, _ = draw(kind, logs, tmp_path / kind, heightmap=None)
    assert floor_pixel_fraction(png) < 0.005
    assert floor_pixel_fraction(rendered[kind][0][0]) > 0.08


@pytest.mark.parametrize("radius_m", [0.015, 1.5])
def test_the_stabilize_views_are_zoomed_to_each_motion(radius_m, drawn, tmp_path):
    """Each column's view holds its whole track (a circle of `radius_m`, the uncontrolled
    one of 1 m), is a margin wider than the track (or than MIN_VIEW_M), and has a locator
    of the whole floor when it shows less than half of each floor side."""
    controlled, uncontrolled = wobble_log(radius_m), wobble_log(1.0)
    figures.plot_stabilize(controlled, uncontrolled, tmp_path / "s", FLOOR_M, HEIGHTMAP)
    (figure,) = drawn
    columns = (("controlled", controlled), ("uncontrolled (valves closed)", uncontrolled))
    for title, log in columns:
        xlim, ylim, locator = figure.views[title]
        low, high = log.states[:, :2].min(axis=0), log.states[:, :2].max(axis=0)
        assert xlim[0] < low[0] and high[0] < xlim[1] and ylim[0] < low[1] and high[1] < ylim[1]
        side = max(np.max(high - low), top_view.MIN_VIEW_M)
        assert np.ptp(xlim) == pytest.approx(side, rel=0.15)
        assert np.ptp(ylim) == pytest.approx(side, rel=0.15)
        assert locator == (np.ptp(xlim) < 0.5 * FLOOR_M[0])


def test_the_monte_carlo_view_is_the_whole_floor(drawn, tmp_path):
    figures.plot_montecarlo([wobble_log(0.02)], tmp_path / "mc", FLOOR_M, None)
    ((xlim, ylim, locator),) = drawn[0].views.values()
    assert xlim[0] < -FLOOR_M[0] / 2 and xlim[1] > FLOOR_M[0] / 2
    assert ylim[0] < -FLOOR_M[1] / 2 and ylim[1] > FLOOR_M[1] / 2
    assert not locator


def test_a_stem_with_a_suffix_gives_one_png_and_one_pdf(tmp_path):
    paths = figures.plot_coordinates(synthetic_log(steps=3), tmp_path / "coordinates.png")
    assert paths == [tmp_path / "coordinates.png", tmp_path / "coordinates.pdf"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["coordinates.pdf", "coordinates.png"]


def test_compare_says_which_policy_has_no_plan_or_no_success(drawn, tmp_path):
    figures.plot_compare(
        {"stack": records(True, True), "agent": records(False, False)},
        {"stack": synthetic_log()},  # the agent's first episode could not be drawn
        tmp_path / "compare",
        FLOOR_M,
        None,
    )
    (figure,) = drawn
    ((labels, _),) = figure.legends
    assert "stack" in labels and "agent" not in labels  # only drawn tracks are listed
    assert {"no plan", "no success", "4/4", "0/4"} <= set(figure.texts)


def panels_of(monkeypatch: pytest.MonkeyPatch) -> list[list[tuple[str, str]]]:
    """Per figure saved from now on, (title, y label) of each of its axes, in order."""
    seen: list[list[tuple[str, str]]] = []
    save = style.save_figure

    def keep(figure: Figure, stem):
        seen.append([(ax.get_title(), ax.get_ylabel()) for ax in figure.axes])
        return save(figure, stem)

    monkeypatch.setattr(style, "save_figure", keep)
    return seen


COMPARE_PANELS = [("one scenario", "y (m)")] + [("", label) for label in episodes.COMPARE_LABELS]
HOLD_PANELS = [
    ("end of the 2 s hold", "position error (mm)"),
    ("largest in the hold", "position error (mm)"),
    ("wheel saturated", "time (s)"),
    ("wheel outside 25-75%", "time (s)"),
]


@pytest.mark.parametrize("hold_s", [0.0, 2.0])
def test_compare_adds_a_row_of_hold_metrics_only_with_a_hold_window(hold_s, monkeypatch, tmp_path):
    """At hold 0 the comparison is its four panels beside the tracks at its size; with a
    hold window a row of four more (the errors of the hold, the wheel's times) below, at
    the compare_hold size; a policy that never entered the set says so."""
    seen = panels_of(monkeypatch)
    drawn = record_drawn(monkeypatch)  # wraps panels_of's: both see the figure
    png, _ = figures.plot_compare(
        {"stack": records(True, True, hold_s=hold_s), "agent": records(False, True, hold_s=hold_s)},
        {"stack": synthetic_log()},
        tmp_path / "compare",
        FLOOR_M,
        None,
    )
    ((panels,), (figure,)) = seen, drawn
    if hold_s:
        assert panels == COMPARE_PANELS + HOLD_PANELS
        assert png_size(png) == expected_size("compare_hold")
        assert {"no entry", "success < 50 mm"} <= set(figure.texts)
    else:
        assert panels == COMPARE_PANELS
        assert png_size(png) == expected_size("compare")
        assert "no entry" not in figure.texts


BARE, SHORT, SINGLE = "no plan or estimate", "3 steps", "1 sample"
DEGENERATE = [  # the coordinates of BARE: test_plan_and_estimate_add_curves
    ("velocities", [SHORT]),
    ("actuation", [SINGLE]),
    ("ground_track", [BARE, SHORT, SINGLE]),
    ("montecarlo", [BARE, SHORT, SINGLE]),
    ("stabilize", [SHORT, SINGLE]),
    ("compare", [SHORT, SINGLE]),
    ("compare_hold", [SHORT, SINGLE]),
]


@pytest.mark.parametrize(("kind", "cases"), DEGENERATE)
def test_episodes_without_plan_or_estimate_and_very_short_ones_are_drawn(kind, cases, tmp_path):
    made = {
        BARE: lambda: synthetic_log(plan=False, estimate=False),
        SHORT: lambda: synthetic_log(steps=3),
        SINGLE: lambda: synthetic_log(steps=0),
    }
    png, pdf = draw(kind, [made[case]() for case in cases], tmp_path / kind, HEIGHTMAP)
    assert png_size(png) == expected_size(kind)
    assert pdf.stat().st_size > 5_000


def test_runs_with_no_episode_to_draw_still_give_their_figures(tmp_path):
    """Every start of a Monte Carlo, or every policy's first one, could not be planned."""
    figures.plot_montecarlo([], tmp_path / "montecarlo", FLOOR_M, HEIGHTMAP)
    figures.plot_compare({"stack": records(False, True)}, {}, tmp_path / "compare", FLOOR_M, None)
    assert png_size(tmp_path / "montecarlo.png") == expected_size("montecarlo")
    assert png_size(tmp_path / "compare.png") == expected_size("compare")


def test_repeated_calls_leave_no_figure_open(tmp_path):
    log = synthetic_log(steps=3)
    for i in range(2):
        png, _ = figures.plot_ground_track([log], tmp_path / str(i), FLOOR_M, HEIGHTMAP)
        assert png.read_bytes()[:8] == PNG_SIGNATURE
    assert plt.get_fignums() == []


def test_plan_and_estimate_add_curves(rendered, tmp_path):
    """The estimate (orange) and the plan (black dashes) are drawn when the log has them,
    and left out when they are NaN."""
    (full, _), _ = rendered["coordinates"]
    bare, _ = draw("coordinates", [synthetic_log(plan=False, estimate=False)], tmp_path / "bare")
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
    paths = (draw("actuation", [closed], tmp_path / "closed")[0], rendered["actuation"][0][0])
    images = [matplotlib.image.imread(path)[..., :3] for path in paths]
    height = images[0].shape[0]
    top, bottom = slice(0, int(0.4 * height)), slice(int(0.5 * height), height)
    assert np.array_equal(images[0][top], images[1][top])
    assert not np.array_equal(images[0][bottom], images[1][bottom])

    def coloured(image: np.ndarray) -> int:
        return int((np.ptp(image, axis=-1) > 0.2).sum())  # saturated, not grey or white

    assert coloured(images[1][bottom]) > coloured(images[0][bottom]) + 1000


def test_the_docking_record_samples_an_episode_and_its_closing_speed():
    """`DockingTrack.record` on a docking env: a sample every SAMPLE_S, the distance the
    probe tip's from the mouth, shrinking at the closing speed."""
    env = gym.make("FloatingPlatformDock-v0", floor="flat")
    task = env.unwrapped.task
    _, body = load_body(TARGET_FILE)
    target = SceneBody(TARGET_NAME, body, (1.0, 0.5, 0.3, 0.0, 0.0, 0.0))
    x, y, yaw = docked_pose(np.array([1.0, 0.5, 0.3]), task.receptacle, task.probe)
    axis = 0.3 + task.receptacle.axis_rad
    start = (x + 0.3 * math.cos(axis), y + 0.3 * math.sin(axis), yaw)
    velocity = (-0.02 * math.cos(axis), -0.02 * math.sin(axis))
    env.reset(seed=1, options={"start_state": (*start, *velocity, 0.0, 27.2), "bodies": [target]})
    track = docking.DockingTrack(standoff_m=0.2)
    for _ in range(100):
        *_, info = env.step(np.array([0.0] + [-1.0] * 8, dtype=np.float32))
        track.record(task, info)
    assert len(track.times_s) == 10 and track.times_s[0] == pytest.approx(0.01)
    assert track.distance_m[0] == pytest.approx(0.3 - DEPTH_M, abs=1e-3)  # docked: DEPTH_M in
    assert track.axial_m == pytest.approx(track.distance_m)  # on the axis
    assert track.closing_speed_m_s() == pytest.approx(0.02, abs=2e-3)
    assert track.capture_s is None and track.target_radius_m == body.radius_m


def test_open_intervals_merge_consecutive_slots_and_ignore_the_last_row():
    times = np.arange(8) * 0.1
    is_open = np.array([0, 1, 1, 0, 1, 0, 0, 1], dtype=bool)
    intervals = episodes.open_intervals(times, is_open)
    assert np.allclose(intervals, [(0.1, 0.2), (0.4, 0.1)])


WAYPOINTS = np.array([[1.0, -1.0], [-0.5, -0.5], [0.8, 0.6]])  # passed in this order
DISCS = np.array([[0.5, -1.6, 0.3], [-0.4, 0.9, 0.2]])  # x, y, radius


def course_log(success: bool = False) -> EpisodeLog:
    """`synthetic_log` of a waypoints-and-discs task: three waypoints before the origin,
    two keep-out discs."""
    targets = np.zeros((len(WAYPOINTS) + 1, 7))
    targets[:-1, :2] = WAYPOINTS
    course = Course(targets, discs=DISCS)
    sets = (SetOutcome("paper", success, 20.0 if success else math.nan, 2 + success),)
    return dataclasses.replace(synthetic_log(), task=TaskOutcome("waypoints", course, sets, 0.1))


def record_courses(monkeypatch: pytest.MonkeyPatch) -> list[tuple[list, list[str], set]]:
    """Per figure saved from now on: the disc patches and the waypoints' numbers drawn on
    its top views, and the colours of the discs."""
    seen = []
    save = style.save_figure

    def keep(figure: Figure, stem):
        views = [ax for ax in figure.axes if is_top_view(ax)]
        discs = [a for ax in views for a in ax.patches if a.get_gid() == "disc"]
        numbers = [t.get_text() for ax in views for t in ax.texts if t.get_text().isdigit()]
        seen.append((discs, numbers, {to_rgb(d.get_facecolor()) for d in discs}))
        return save(figure, stem)

    monkeypatch.setattr(style, "save_figure", keep)
    return seen


def test_the_course_is_drawn_over_the_floor_discs_at_their_radius_waypoints_numbered(
    monkeypatch, tmp_path
):
    """A ground track of an episode with a course: each disc filled at its radius, each
    waypoint marked and numbered in order, all inside the zoomed view, listed in the
    legend."""
    courses = record_courses(monkeypatch)
    drawn = record_drawn(monkeypatch)
    figures.plot_ground_track([course_log()], tmp_path / "track", FLOOR_M, HEIGHTMAP)
    ((discs, numbers, _),), (figure,) = courses, drawn
    assert [(d.center, d.radius) for d in discs] == [((x, y), r) for x, y, r in DISCS.tolist()]
    assert numbers == ["1", "2", "3"]
    ((labels, expected),) = figure.legends
    assert {"waypoint", "keep-out disc", "goal"} <= set(labels) and set(labels) == expected
    ((xlim, ylim, _),) = figure.views.values()
    for x, y, r in DISCS.tolist():
        assert xlim[0] < x - r and x + r < xlim[1] and ylim[0] < y - r and y + r < ylim[1]
    assert min(figure.font_sizes_pt) >= 7.0


def test_one_course_shared_by_the_compared_policies_is_drawn_once(monkeypatch, tmp_path):
    courses = record_courses(monkeypatch)
    tracks_of = {"stack": course_log(True), "agent": course_log()}
    records_of = {"stack": records(True, True), "agent": records(False, False)}
    figures.plot_compare(records_of, tracks_of, tmp_path / "compare", FLOOR_M, None)
    ((discs, numbers, _),) = courses
    assert len(discs) == len(DISCS) and numbers == ["1", "2", "3"]


def test_a_plain_goal_episode_draws_no_course(rendered_with_courses):
    """Without a task record (the paper's Monte Carlo) no disc, waypoint or number is drawn
    and the legend lists neither: the figure is the one of before."""
    kinds = ("ground_track", "montecarlo", "compare")
    courses = [rendered_with_courses[kind][2] for kind in kinds]
    assert [(discs, numbers) for discs, numbers, _ in courses] == [([], [])] * 3
    for kind in kinds:
        figure = rendered_with_courses[kind][1]
        labels = {label for entry, _ in figure.legends for label in entry}
        assert not {"waypoint", "keep-out disc"} & labels


def test_a_monte_carlo_of_courses_draws_each_in_its_episodes_colour(monkeypatch, tmp_path):
    """On the whole-floor view each episode's discs are in its colour, waypoints unnumbered;
    an episode whose first set was met is not marked failed."""
    courses = record_courses(monkeypatch)
    failed = []
    save = style.save_figure

    def keep(figure: Figure, stem):
        views = [ax for ax in figure.axes if is_top_view(ax)]
        failed.extend(line for ax in views for line in ax.get_lines() if line.get_gid() == "failed")
        return save(figure, stem)

    monkeypatch.setattr(style, "save_figure", keep)
    figures.plot_montecarlo([course_log(True), course_log()], tmp_path / "mc", FLOOR_M, None)
    ((discs, numbers, colours),) = courses
    assert colours == {to_rgb(c) for c in style.distinct_colors(2)}
    assert len(discs) == 2 * len(DISCS) and numbers == [] and len(failed) == 1
