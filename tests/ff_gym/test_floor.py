"""Heightmaps: bounded random floors, exact planes, files in and errors out, measured maps
checked against the platform's floor."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ff_gym
from ff_gym.floor import (
    HeightmapError,
    flat_heightmap,
    load_floor_map,
    load_heightmap,
    planar_heightmap,
    random_heightmap,
)
from ff_gym.params import load_platform

FLOOR = load_platform().floor
EXAMPLE_MAP = Path(ff_gym.__file__).parent / "floors" / "example_tilt.csv"


def test_random_floor_reaches_but_never_exceeds_max_slope():
    for seed in range(5):
        heightmap = random_heightmap(FLOOR, np.random.default_rng(seed))
        assert heightmap.max_slope == pytest.approx(FLOOR.max_slope, rel=1e-9)
        assert heightmap.covers(FLOOR)
        # Between nodes the bilinear gradient is a convex mix of node gradients: bounded too.
        rng = np.random.default_rng(seed + 100)
        points = rng.uniform([-2.4, -4.5], [2.4, 4.5], (500, 2))
        slopes = [np.hypot(*heightmap.gradient(x, y)) for x, y in points]
        assert max(slopes) <= FLOOR.max_slope * (1 + 1e-9)


def test_random_floor_is_seeded_and_has_the_tilt():
    a = random_heightmap(FLOOR, np.random.default_rng(7))
    b = random_heightmap(FLOOR, np.random.default_rng(7))
    c = random_heightmap(FLOOR, np.random.default_rng(8))
    np.testing.assert_array_equal(a.heights_m, b.heights_m)
    assert not np.array_equal(a.heights_m, c.heights_m)
    xs = np.linspace(-2.0, 2.0, 21)
    ys = np.linspace(-4.0, 4.0, 41)
    mean_gradient = np.mean([a.gradient(x, y) for x in xs for y in ys], axis=0)
    # The bumps average out over the floor only roughly; the tilt is the mean slope.
    np.testing.assert_allclose(mean_gradient, FLOOR.tilt, atol=3e-4)


def test_planar_floor_has_exact_gradient_everywhere():
    heightmap = planar_heightmap(FLOOR, (3e-4, -5e-4))
    for x, y in [(0.0, 0.0), (1.234, -3.21), (-2.3, 4.4), (10.0, -20.0)]:
        np.testing.assert_allclose(heightmap.gradient(x, y), (3e-4, -5e-4), rtol=1e-9)
    assert flat_heightmap(FLOOR).max_slope == 0.0


def test_height_interpolates_the_grid():
    heightmap = planar_heightmap(FLOOR, (1e-3, 2e-3))
    assert heightmap.height(0.55, -1.25) == pytest.approx(1e-3 * 0.55 + 2e-3 * -1.25)


def test_load_npy_and_csv_give_the_same_map(tmp_path):
    heights = np.random.default_rng(0).normal(scale=1e-4, size=(20, 12))
    np.save(tmp_path / "floor.npy", heights)
    np.savetxt(tmp_path / "floor.csv", heights, delimiter=",")
    from_npy = load_heightmap(tmp_path / "floor.npy", spacing_m=0.5)
    from_csv = load_heightmap(tmp_path / "floor.csv", spacing_m=0.5)
    np.testing.assert_allclose(from_npy.heights_m, from_csv.heights_m, rtol=1e-12)
    assert from_npy.extent_m == pytest.approx((-2.75, 2.75, -4.75, 4.75))
    assert from_npy.covers(FLOOR)


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("floor.csv", "1,2,3\n4,5\n", "cannot read heightmap"),
        ("floor.csv", "1,2\n3,nan\n", "NaN or infinite"),
        ("floor.csv", "a,b\nc,d\n", "cannot read heightmap"),
        ("floor.csv", "1,2,3\n", "at least 2 x 2"),
        ("floor.txt", "1,2\n3,4\n", "must be a .npy or .csv"),
        ("floor.npy", "not numpy at all", "cannot read heightmap"),
    ],
)
def test_malformed_heightmap_files_raise(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(HeightmapError, match=message) as error:
        load_heightmap(path, spacing_m=0.1)
    assert str(path) in str(error.value)


def test_bad_spacing_and_missing_file_raise(tmp_path):
    np.save(tmp_path / "ok.npy", np.zeros((3, 3)))
    with pytest.raises(HeightmapError, match="spacing_m must be positive"):
        load_heightmap(tmp_path / "ok.npy", spacing_m=0.0)
    with pytest.raises(HeightmapError, match="cannot read"):
        load_heightmap(tmp_path / "missing.npy", spacing_m=0.1)


def _floor_plane(spacing_m: float = 0.1) -> np.ndarray:
    """REACSA's tilt as a plane on the centred grid that just spans the floor (rows y,
    columns x)."""
    xs = np.arange(round(FLOOR.size_m[0] / spacing_m) + 1) * spacing_m - FLOOR.size_m[0] / 2
    ys = np.arange(round(FLOOR.size_m[1] / spacing_m) + 1) * spacing_m - FLOOR.size_m[1] / 2
    return FLOOR.tilt[0] * xs[None, :] + FLOOR.tilt[1] * ys[:, None]


def test_example_map_is_the_platform_tilt_over_the_whole_floor():
    heightmap = load_floor_map(EXAMPLE_MAP, 0.1, FLOOR)
    assert heightmap.heights_m.shape == (91, 49)  # rows y (9.0 m), columns x (4.8 m)
    assert heightmap.extent_m == pytest.approx((-2.4, 2.4, -4.5, 4.5))
    np.testing.assert_allclose(heightmap.heights_m, _floor_plane(), atol=1e-12)
    for x, y in [(0.0, 0.0), (-2.0, 3.9), (1.7, -4.1)]:
        np.testing.assert_allclose(heightmap.gradient(x, y), FLOOR.tilt, rtol=1e-9)


def test_the_env_steps_on_the_example_map():
    env = gym.make("FloatingPlatform-v0", floor={"path": str(EXAMPLE_MAP), "spacing_m": 0.1})
    env.reset(seed=0)
    np.testing.assert_allclose(env.unwrapped.heightmap.gradient(0.3, -0.2), FLOOR.tilt)
    for _ in range(5):
        _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert np.isfinite(reward) and not (terminated or truncated)
    env.close()


def test_a_transposed_map_is_refused_as_transposed(tmp_path):
    path = tmp_path / "floor.npy"
    np.save(path, _floor_plane().T)
    with pytest.raises(HeightmapError, match="only transposed: rows are y, columns are x") as error:
        load_floor_map(path, 0.1, FLOOR)
    assert str(path) in str(error.value)


@pytest.mark.parametrize(
    ("rows", "cols", "origin_m"),
    [(40, 49, None), (91, 20, None), (91, 49, (0.0, 0.0))],  # short in y, in x; off-centre
)
def test_a_map_that_misses_part_of_the_floor_is_refused(tmp_path, rows, cols, origin_m):
    path = tmp_path / "floor.csv"
    np.savetxt(path, _floor_plane()[:rows, :cols], delimiter=",")
    with pytest.raises(HeightmapError, match="must cover the whole floor") as error:
        load_floor_map(path, 0.1, FLOOR, origin_m)
    assert str(path) in str(error.value) and "transposed" not in str(error.value)


def test_a_steep_map_is_refused_unless_allowed_then_accepted_with_a_warning(tmp_path):
    path = tmp_path / "steep.npy"
    np.save(path, 50 * _floor_plane())  # 50 x the tilt: 12.5 mm/m against a 1 mm/m bound
    message = r"steepest slope 0.0125 exceeds the platform's floor.max_slope 0.001"
    with pytest.raises(HeightmapError, match=message) as error:
        load_floor_map(path, 0.1, FLOOR)
    assert str(path) in str(error.value) and "\n" not in str(error.value)
    with pytest.warns(UserWarning, match=message):
        heightmap = load_floor_map(path, 0.1, FLOOR, allow_steep=True)
    assert heightmap.max_slope == pytest.approx(0.0125)


def test_the_floor_spec_carries_the_override_to_the_env(tmp_path):
    path = tmp_path / "steep.npy"
    np.save(path, 50 * _floor_plane())
    spec = {"path": str(path), "spacing_m": 0.1}
    with pytest.raises(HeightmapError, match=r"exceeds the platform's floor\.max_slope"):
        gym.make("FloatingPlatform-v0", floor=spec)
    with pytest.warns(UserWarning, match="accepted"):
        env = gym.make("FloatingPlatform-v0", floor={**spec, "allow_steep": True})
    assert env.unwrapped.heightmap.max_slope == pytest.approx(0.0125)
    with pytest.raises(HeightmapError, match="allow_steep must be True or False"):
        env.reset(options={"floor": {**spec, "allow_steep": "yes"}})
    env.close()
