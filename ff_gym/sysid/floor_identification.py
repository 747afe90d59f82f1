"""The floor's heightmap identified from flight records, where they cover the floor.

The slope force ``-m g grad h`` accelerates the body in the world frame whatever its mass
and yaw, so a change ``dH`` of the heights on a grid moves the position at sample n of a
segment, from the segment's start, by

    dp_n = -g dt^2 sum_{j < n} (n - j - 1/2) grad(dH)(p_j)

(the plant's step with the force held, `ff_gym.rigid_body`, the force taken at the step's
start as the plant takes it), with the gradient as the simulator computes it from heights
(central differences on the grid, bilinear between nodes: `ff_gym.floor.Heightmap`). At the
model's positions p_j this is linear in ``dH``: `HeightGrid.columns` are these columns of
the pose residuals, which the identification (`ff_gym.sysid.identification`) fits jointly with
the body's parameters and each segment's initial state, under a prior (`HeightGrid.prior`):
every second difference of the heights' departure from the tilt plane has standard
deviation ``max_slope / correlation_length_m * spacing^2`` and its slope at each node
``max_slope`` (the platform file's bound on the slope, changing over the length of the
floor's bumps), so where no log passes the map relaxes to the tilt. A node counts as
covered when the posterior standard deviation of its slope is below `COVERED_SLOPE_STD` of
the file's ``max_slope``; ``covered_fraction`` is the share of the nodes on the floor that
are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import sparse

from ff_gym.floor import Heightmap, floor_grid, grid_cells, planar_heightmap
from ff_gym.params import FloorParams, PlatformParams

COVERED_SLOPE_STD = 0.05  # of max_slope: a node whose slope is known this well is covered


@dataclass(frozen=True, eq=False)
class FloorFit:
    """The identified floor: ``heightmap`` (tilt included), ``slope_std`` (rows, cols) the
    posterior standard deviation of |grad h| at each node, ``covered`` (rows, cols) the nodes
    it identifies, their share ``covered_fraction`` of the floor's nodes, and the pose
    residual RMS over the sensor noise of the fit's segments on the tilt alone and on the
    map."""

    heightmap: Heightmap
    slope_std: np.ndarray
    covered: np.ndarray
    covered_fraction: float
    residual_rms_tilt: float
    residual_rms_map: float

    def summary(self) -> dict[str, object]:
        covered = self.slope_std[self.covered]
        return {
            "spacing_m": self.heightmap.spacing_m,
            "origin_m": list(self.heightmap.origin_m),
            "shape": list(self.heightmap.heights_m.shape),
            "covered_fraction": self.covered_fraction,
            "covered_slope_std_max": float(covered.max()) if covered.size else None,
            "max_slope": self.heightmap.max_slope,
            "pose_residual_rms_over_noise": {
                "tilt_only": self.residual_rms_tilt,
                "heightmap": self.residual_rms_map,
            },
        }


@dataclass(frozen=True, eq=False)
class HeightGrid:
    """The nodes of a heightmap of `spacing_m` over `floor` (`ff_gym.floor.floor_grid`),
    heights flattened row by row (rows y, columns x)."""

    floor: FloorParams
    spacing_m: float

    @cached_property
    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        return floor_grid(self.floor, self.spacing_m)

    @property
    def shape(self) -> tuple[int, int]:
        xs, ys = self.axes
        return len(ys), len(xs)

    @property
    def nodes(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def origin_m(self) -> tuple[float, float]:
        xs, ys = self.axes
        return float(xs[0]), float(ys[0])

    def plane(self, tilt: tuple[float, float]) -> np.ndarray:
        """Heights of the plane of gradient `tilt` through the origin."""
        return planar_heightmap(self.floor, tilt, self.spacing_m).heights_m.ravel()

    def heightmap(self, heights: np.ndarray) -> Heightmap:
        return Heightmap(heights.reshape(self.shape), self.spacing_m, self.origin_m)

    @cached_property
    def slopes(self) -> tuple[sparse.csr_matrix, sparse.csr_matrix]:
        """(dh/dx, dh/dy) at each node as matrices on the heights, as `np.gradient` takes
        them: central differences inside, one-sided at the edges."""
        rows, cols = self.shape

        def derivative(n: int) -> sparse.csr_matrix:
            matrix = sparse.lil_matrix((n, n))
            matrix[0, 0], matrix[0, 1] = -1.0, 1.0
            matrix[n - 1, n - 2], matrix[n - 1, n - 1] = -1.0, 1.0
            for k in range(1, n - 1):
                matrix[k, k - 1], matrix[k, k + 1] = -0.5, 0.5
            return matrix.tocsr() / self.spacing_m

        return (
            sparse.kron(sparse.eye(rows), derivative(cols), format="csr"),
            sparse.kron(derivative(rows), sparse.eye(cols), format="csr"),
        )

    def prior(self) -> np.ndarray:
        """Precision of the prior (module docstring) on the heights' departure from the
        tilt plane, with a weak pin of its mean (which no slope sees)."""
        rows, cols = self.shape

        def difference(n: int, order: int) -> sparse.csr_matrix:
            return sparse.csr_matrix(np.diff(np.eye(n), order, axis=0))

        curvatures = (
            sparse.kron(sparse.eye(rows), difference(cols, 2)),
            sparse.kron(difference(rows, 2), sparse.eye(cols)),
            sparse.kron(difference(rows, 1), difference(cols, 1)),
        )
        floor = self.floor
        curvature_std = floor.max_slope / floor.correlation_length_m * self.spacing_m**2
        precision = sum((op.T @ op).toarray() for op in curvatures) / curvature_std**2
        precision += sum((op.T @ op).toarray() for op in self.slopes) / floor.max_slope**2
        return precision + np.full(
            (self.nodes, self.nodes), 1.0 / (self.nodes * curvature_std) ** 2
        )

    def columns(
        self, simulated: np.ndarray, seen: np.ndarray, params: PlatformParams
    ) -> sparse.csr_matrix:
        """d(pose residual)/d(heights) (S (L + 1) 3, nodes), the residuals ordered (segment,
        sample, x/y/yaw) in units of the sensor noise, at the model's states `simulated`
        (S, L + 1, 6); rows of samples not `seen` (S, L + 1) are zero."""
        dt = params.rates.physics_dt_s
        sigma = math.sqrt(params.sensors.pose_position_variance_m2)
        segments, samples = simulated.shape[:2]
        weights = self._bilinear(simulated[:, :-1, :2].reshape(-1, 2))
        # residual = logged - simulated: minus the position's response
        scale = params.floor.gravity_m_s2 * dt * dt / sigma
        entries_rows, entries_columns, entries = [], [], []
        for axis, slope in enumerate(self.slopes):
            at_positions = (weights @ slope).tocsr()
            for s in range(segments):
                block = at_positions[s * (samples - 1) : (s + 1) * (samples - 1)]
                touched = np.unique(block.indices)
                response = scale * _position_response(block[:, touched].toarray())
                response *= seen[s][:, None]
                rows = 3 * (s * samples + np.arange(samples)) + axis
                entries_rows.append(np.repeat(rows, len(touched)))
                entries_columns.append(np.tile(touched, samples))
                entries.append(response.ravel())
        return sparse.csr_matrix(
            (
                np.concatenate(entries),
                (np.concatenate(entries_rows), np.concatenate(entries_columns)),
            ),
            shape=(segments * samples * 3, self.nodes),
        )

    def _bilinear(self, points: np.ndarray) -> sparse.csr_matrix:
        """Bilinear interpolation of node values at `points` (P, 2): a (P, nodes) matrix."""
        i, j, tu, tv = grid_cells(self.shape, self.spacing_m, self.origin_m, *points.T)
        cols = self.shape[1]
        base = i * cols + j
        columns = np.stack([base, base + 1, base + cols, base + cols + 1], axis=1)
        values = np.stack([(1 - tu) * (1 - tv), tu * (1 - tv), (1 - tu) * tv, tu * tv], axis=1)
        rows = np.repeat(np.arange(len(points)), 4)
        return sparse.csr_matrix(
            (values.ravel(), (rows, columns.ravel())), shape=(len(points), self.nodes)
        )

    def result(
        self, heights: np.ndarray, covariance: np.ndarray, rms_tilt: float, rms_map: float
    ) -> FloorFit:
        """The `FloorFit` of `heights` with their posterior `covariance`."""
        slope_var = sum(np.sum((m @ covariance) * m.toarray(), axis=1) for m in self.slopes)
        slope_std = np.sqrt(np.maximum(slope_var, 0.0)).reshape(self.shape)
        covered = slope_std < COVERED_SLOPE_STD * self.floor.max_slope
        xs, ys = self.axes
        half_x, half_y = self.floor.size_m[0] / 2, self.floor.size_m[1] / 2
        on_floor = (np.abs(xs)[None, :] <= half_x) & (np.abs(ys)[:, None] <= half_y)
        return FloorFit(
            self.heightmap(heights),
            slope_std,
            covered,
            float(np.mean(covered[on_floor])),
            rms_tilt,
            rms_map,
        )


def _position_response(slopes: np.ndarray) -> np.ndarray:
    """sum_{j < n} (n - j - 1/2) a_j for n = 0 .. L, of accelerations `slopes` (L, k) held
    over steps j = 0 .. L - 1; (L + 1, k), in units of dt^2."""
    velocity = np.zeros((len(slopes) + 1, slopes.shape[1]))
    np.cumsum(slopes, axis=0, out=velocity[1:])
    position = np.zeros_like(velocity)
    np.cumsum(velocity[:-1], axis=0, out=position[1:])
    return position + 0.5 * velocity
