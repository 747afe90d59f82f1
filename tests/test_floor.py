"""Heightmaps: bounded random floors, exact planes, files in and errors out."""

import numpy as np
import pytest

from ff_gym.floor import (
    HeightmapError,
    flat_heightmap,
    load_heightmap,
    planar_heightmap,
    random_heightmap,
)
from ff_gym.params import load_platform

FLOOR = load_platform().floor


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
