"""The floor: a heightmap on a regular grid and the slope force it exerts.

A `Heightmap` holds heights ``h[i, j]`` (m) at ``x = x0 + j * spacing``,
``y = y0 + i * spacing``: rows are y, columns are x, row 0 at the smallest y (the first
line of a map file is the floor's -y edge). The slope force on a body of
mass m is ``-m g grad h``; the gradient is computed on the grid (central differences) and
interpolated bilinearly, so the force field is continuous. Outside the grid the nearest
edge value holds.

Sources: `random_heightmap` (seeded smooth field plus a tilt, gradient bounded to the
floor's `max_slope`), `planar_heightmap`, `flat_heightmap`, `load_heightmap` (a
measured map from `.npy` or `.csv`, with its grid spacing) and `load_floor_map` (the same,
checked against a platform's floor: it must span the floor, and its steepest slope must
stay within the floor's `max_slope` unless the caller allows a steeper one).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ff_gym.params import FloorParams


class HeightmapError(ValueError):
    """A heightmap file or array is malformed."""


@dataclass(frozen=True, eq=False)
class Heightmap:
    """Heights (m) on a grid with `spacing_m`, its corner (x0, y0) at `origin_m`."""

    heights_m: np.ndarray
    spacing_m: float
    origin_m: tuple[float, float]
    _gradient_x: list[list[float]] = field(init=False, repr=False)
    _gradient_y: list[list[float]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        heights = np.asarray(self.heights_m, dtype=float)
        if heights.ndim != 2 or min(heights.shape) < 2:
            raise HeightmapError(
                f"heights must be a 2-D grid of at least 2 x 2, got shape {heights.shape}"
            )
        if not np.all(np.isfinite(heights)):
            raise HeightmapError("heights contain NaN or infinite values")
        if not (math.isfinite(self.spacing_m) and self.spacing_m > 0):
            raise HeightmapError(f"spacing_m must be positive, got {self.spacing_m}")
        heights.setflags(write=False)
        gradient_y, gradient_x = np.gradient(heights, self.spacing_m)
        object.__setattr__(self, "heights_m", heights)
        # Python lists: a per-step lookup on them is several times faster than numpy indexing.
        object.__setattr__(self, "_gradient_x", gradient_x.tolist())
        object.__setattr__(self, "_gradient_y", gradient_y.tolist())

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) covered by the grid."""
        rows, cols = self.heights_m.shape
        x0, y0 = self.origin_m
        return x0, x0 + (cols - 1) * self.spacing_m, y0, y0 + (rows - 1) * self.spacing_m

    @property
    def max_slope(self) -> float:
        """Largest gradient magnitude on the grid."""
        gx, gy = np.asarray(self._gradient_x), np.asarray(self._gradient_y)
        return float(np.max(np.hypot(gx, gy)))

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        """(dh/dx, dh/dy) at a point, bilinear between grid nodes, clamped at the edges."""
        rows, cols = len(self._gradient_x), len(self._gradient_x[0])
        u = (x - self.origin_m[0]) / self.spacing_m
        v = (y - self.origin_m[1]) / self.spacing_m
        u = min(max(u, 0.0), cols - 1.000001)
        v = min(max(v, 0.0), rows - 1.000001)
        j, i = int(u), int(v)
        tu, tv = u - j, v - i
        w00, w01, w10, w11 = (1 - tu) * (1 - tv), tu * (1 - tv), (1 - tu) * tv, tu * tv
        gx, gy = self._gradient_x, self._gradient_y
        return (
            w00 * gx[i][j] + w01 * gx[i][j + 1] + w10 * gx[i + 1][j] + w11 * gx[i + 1][j + 1],
            w00 * gy[i][j] + w01 * gy[i][j + 1] + w10 * gy[i + 1][j] + w11 * gy[i + 1][j + 1],
        )

    def height(self, x: float, y: float) -> float:
        """Height (m) at a point, bilinear, clamped at the edges (for rendering and plots)."""
        return float(self.heights_at(np.array([x]), np.array([y]))[0, 0])

    def heights_at(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Heights (m) on the grid of `xs` (columns) by `ys` (rows), shape (len(ys),
        len(xs)): bilinear between nodes, clamped at the edges, as `gradient` samples its
        fields."""
        rows, cols = self.heights_m.shape
        u = np.clip((np.asarray(xs) - self.origin_m[0]) / self.spacing_m, 0.0, cols - 1.000001)
        v = np.clip((np.asarray(ys) - self.origin_m[1]) / self.spacing_m, 0.0, rows - 1.000001)
        j, i = u.astype(int), v.astype(int)
        tu, tv = (u - j)[None, :], (v - i)[:, None]
        ii, jj = i[:, None], j[None, :]
        h = self.heights_m
        return (
            (1 - tu) * (1 - tv) * h[ii, jj]
            + tu * (1 - tv) * h[ii, jj + 1]
            + (1 - tu) * tv * h[ii + 1, jj]
            + tu * tv * h[ii + 1, jj + 1]
        )

    def covers(self, floor: FloorParams) -> bool:
        """True when the grid spans the whole floor rectangle."""
        x_min, x_max, y_min, y_max = self.extent_m
        half_x, half_y = floor.size_m[0] / 2, floor.size_m[1] / 2
        eps = 1e-9
        return (
            x_min <= -half_x + eps
            and x_max >= half_x - eps
            and (y_min <= -half_y + eps and y_max >= half_y - eps)
        )


def grid_cells(
    shape: tuple[int, int],
    spacing_m: float,
    origin_m: tuple[float, float],
    x: np.ndarray,
    y: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, tu, tv) of points (x, y) on a grid of `shape` (rows, cols): the cell's lower
    node (row i, column j) and the fractions across it, clamped at the edges as
    `Heightmap.gradient` clamps; the bilinear weights of nodes (i, j), (i, j + 1),
    (i + 1, j), (i + 1, j + 1) are (1 - tu)(1 - tv), tu (1 - tv), (1 - tu) tv, tu tv."""
    rows, cols = shape
    u = np.clip((x - origin_m[0]) / spacing_m, 0.0, cols - 1.000001)
    v = np.clip((y - origin_m[1]) / spacing_m, 0.0, rows - 1.000001)
    j, i = u.astype(np.intp), v.astype(np.intp)
    return i, j, u - j, v - i


def floor_grid(floor: FloorParams, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Node coordinates (xs, ys) covering the floor with one spare node beyond each edge,
    symmetric about the origin (the grid `load_heightmap` centres by default)."""
    half_x, half_y = floor.size_m[0] / 2, floor.size_m[1] / 2
    nx = math.ceil(half_x / spacing_m) + 1
    ny = math.ceil(half_y / spacing_m) + 1
    return spacing_m * np.arange(-nx, nx + 1), spacing_m * np.arange(-ny, ny + 1)


def planar_heightmap(
    floor: FloorParams, slope: tuple[float, float], spacing_m: float | None = None
) -> Heightmap:
    """A tilted plane h = sx * x + sy * y over the floor, on `floor_grid` of `spacing_m`
    (None: the floor's ``grid_spacing_m``)."""
    spacing_m = floor.grid_spacing_m if spacing_m is None else spacing_m
    xs, ys = floor_grid(floor, spacing_m)
    heights = slope[0] * xs[None, :] + slope[1] * ys[:, None]
    return Heightmap(heights, spacing_m, (float(xs[0]), float(ys[0])))


def flat_heightmap(floor: FloorParams) -> Heightmap:
    """A perfectly level floor: no slope force anywhere."""
    return planar_heightmap(floor, (0.0, 0.0))


def random_heightmap(floor: FloorParams, rng: np.random.Generator) -> Heightmap:
    """Seeded smooth field plus the floor's tilt, with max |grad h| = floor.max_slope.

    Bumps are white noise smoothed with a Gaussian of `correlation_length_m` (by FFT);
    they are scaled so that tilt plus bumps reach exactly `max_slope` at the steepest node.
    """
    heights = random_floor_heights(floor, rng, 1)[0]
    return Heightmap(heights, floor.grid_spacing_m, floor_grid_origin(floor))


def random_floor_heights(floor: FloorParams, rng: np.random.Generator, count: int) -> np.ndarray:
    """Heights (count, rows, cols) of `count` maps as `random_heightmap` draws them (the
    first of them is the map `random_heightmap` draws from the same generator), on the
    grid of `floor_grid_origin`."""
    xs, ys = floor_grid(floor, floor.grid_spacing_m)
    noise = rng.standard_normal((count, len(ys), len(xs)))
    ky = np.fft.fftfreq(len(ys), floor.grid_spacing_m)[:, None]
    kx = np.fft.fftfreq(len(xs), floor.grid_spacing_m)[None, :]
    sigma = floor.correlation_length_m
    kernel = np.exp(-2 * (math.pi * sigma) ** 2 * (kx**2 + ky**2))
    bumps = np.real(np.fft.ifft2(np.fft.fft2(noise) * kernel))
    bumps_gy, bumps_gx = np.gradient(bumps, floor.grid_spacing_m, axis=(1, 2))
    tilt_x, tilt_y = floor.tilt
    # Largest scale s with |tilt + s * grad(bumps)| <= max_slope at every node.
    a = bumps_gx**2 + bumps_gy**2
    b = 2 * (tilt_x * bumps_gx + tilt_y * bumps_gy)
    c = tilt_x**2 + tilt_y**2 - floor.max_slope**2
    with np.errstate(divide="ignore", invalid="ignore"):
        roots = (-b + np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))) / (2 * a)
    scale = np.min(np.where(a > 0, roots, np.inf), axis=(1, 2))
    scale = np.where(np.isfinite(scale), scale, 0.0)
    tilt = tilt_x * xs[None, :] + tilt_y * ys[:, None]
    return tilt[None] + scale[:, None, None] * bumps


def floor_grid_origin(floor: FloorParams) -> tuple[float, float]:
    """The corner (x0, y0) (m) of the grid the generated maps of `floor` use."""
    xs, ys = floor_grid(floor, floor.grid_spacing_m)
    return float(xs[0]), float(ys[0])


def load_heightmap(
    path: str | Path, spacing_m: float, origin_m: tuple[float, float] | None = None
) -> Heightmap:
    """Load heights (m) from `.npy` or `.csv`, oriented as the module docstring says
    (rows are y); the grid's (x0, y0) corner at `origin_m` (m), by default the grid
    centred on the origin. Any parse error, non-finite height or spacing that is not
    > 0 is a `HeightmapError` naming the file."""
    path = Path(path)
    try:
        if path.suffix == ".npy":
            heights = np.load(path, allow_pickle=False)
        elif path.suffix == ".csv":
            heights = np.loadtxt(path, delimiter=",", ndmin=2)
        else:
            raise HeightmapError(f"{path}: heightmap must be a .npy or .csv file")
    except (OSError, ValueError) as error:
        if isinstance(error, HeightmapError):
            raise
        raise HeightmapError(f"{path}: cannot read heightmap ({error})") from None
    if not np.issubdtype(np.asarray(heights).dtype, np.number):
        raise HeightmapError(f"{path}: heights must be numbers, got {heights.dtype}")
    rows, cols = np.shape(heights)[:2] if np.ndim(heights) >= 2 else (0, 0)
    if origin_m is None:
        origin_m = (-(cols - 1) * spacing_m / 2, -(rows - 1) * spacing_m / 2)
    try:
        return Heightmap(heights, spacing_m, origin_m)
    except HeightmapError as error:
        raise HeightmapError(f"{path}: {error}") from None


def load_floor_map(
    path: str | Path,
    spacing_m: float,
    floor: FloorParams,
    origin_m: tuple[float, float] | None = None,
    allow_steep: bool = False,
) -> Heightmap:
    """`load_heightmap`, checked against the platform's `floor`: the map must span the
    whole floor rectangle (every position the platform can reach; a map that would fit
    only transposed is named so), and its steepest node slope must not exceed
    ``floor.max_slope``, or with `allow_steep` it is accepted with a warning. Each refusal
    is a one-line `HeightmapError` naming the file."""
    heightmap = load_heightmap(path, spacing_m, origin_m)
    x_min, x_max, y_min, y_max = heightmap.extent_m
    size_x, size_y = floor.size_m
    if not heightmap.covers(floor):
        span = (x_max - x_min, y_max - y_min)
        if not _spans(span, floor.size_m) and _spans(span[::-1], floor.size_m):
            raise HeightmapError(
                f"{path}: the map spans {span[0]:g} m in x (columns) by {span[1]:g} m in y "
                f"(rows) and fits the {size_x:g} x {size_y:g} m floor only transposed: rows "
                "are y, columns are x (transpose the array)"
            )
        raise HeightmapError(
            f"{path}: the map covers x [{x_min:g}, {x_max:g}] m, y [{y_min:g}, {y_max:g}] m "
            f"but must cover the whole floor, x [{-size_x / 2:g}, {size_x / 2:g}] m, "
            f"y [{-size_y / 2:g}, {size_y / 2:g}] m"
        )
    slope = heightmap.max_slope
    if slope > floor.max_slope * (1 + 1e-9):  # a saved random map meets the bound, rounded
        message = (
            f"{path}: steepest slope {slope:.3g} exceeds the platform's floor.max_slope "
            f"{floor.max_slope:.3g}"
        )
        if not allow_steep:
            raise HeightmapError(f"{message} (allow_steep / --floor-allow-steep accepts it)")
        warnings.warn(f"{message}; accepted (allow_steep)", UserWarning, stacklevel=2)
    return heightmap


def _spans(span: tuple[float, float], size: tuple[float, float]) -> bool:
    """True when a grid spanning `span` (x, y; m) is at least the floor `size` (x, y; m)."""
    tolerance = 2e-9  # `Heightmap.covers` allows 1e-9 at each edge
    return span[0] >= size[0] - tolerance and span[1] >= size[1] - tolerance
