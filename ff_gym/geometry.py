"""Planar geometry used everywhere: one angle wrap, one body/world rotation, one cubic spline.

- `wrap_angle`: an angle in [-pi, pi) (the measured yaw, every angle error).
- `body_to_world` and `world_to_body`: a planar vector rotated by the yaw. ``trig`` is the
  module whose ``cos`` and ``sin`` apply to the yaw: `math` for a float (the default),
  `numpy` for arrays, `casadi` for symbols; the components may be floats, arrays or
  symbols alike.
- `CubicHermite`: the piecewise cubic through values with given slopes at knots (a
  planned trajectory, a tracking reference); `hermite_value` and `hermite_slope` are one
  segment of it, for floats or arrays of many segments.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """Angle (rad) wrapped to [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


def body_to_world(x: Any, y: Any, yaw: Any, trig: ModuleType = math) -> tuple[Any, Any]:
    """The body-frame vector (x, y) in the world frame of a body at `yaw` (rad)."""
    c, s = trig.cos(yaw), trig.sin(yaw)
    return c * x - s * y, s * x + c * y


def world_to_body(x: Any, y: Any, yaw: Any, trig: ModuleType = math) -> tuple[Any, Any]:
    """The world-frame vector (x, y) in the body frame of a body at `yaw` (rad)."""
    c, s = trig.cos(yaw), trig.sin(yaw)
    return c * x + s * y, -s * x + c * y


def hermite_value(a: Any, slope_a: Any, b: Any, slope_b: Any, s: Any, h: Any) -> Any:
    """The cubic Hermite segment from `a` to `b` (slopes per second) of length `h` (s) at
    `s` in [0, 1]: floats or arrays alike (many segments at once)."""
    s2 = s * s
    s3 = s2 * s
    return (
        (2 * s3 - 3 * s2 + 1) * a
        + ((s3 - 2 * s2 + s) * h) * slope_a
        + (-2 * s3 + 3 * s2) * b
        + ((s3 - s2) * h) * slope_b
    )


def hermite_slope(a: Any, slope_a: Any, b: Any, slope_b: Any, s: Any, h: Any) -> Any:
    """The time derivative of `hermite_value`."""
    s2 = s * s
    return (
        ((6 * s2 - 6 * s) / h) * a
        + (3 * s2 - 4 * s + 1) * slope_a
        + ((-6 * s2 + 6 * s) / h) * b
        + (3 * s2 - 2 * s) * slope_b
    )


class CubicHermite:
    """The piecewise cubic through ``values`` (n, d) with ``slopes`` (n, d) at ``times``
    (n,) strictly increasing: C1, exact at the knots. Between knots k and k + 1, with
    h = t_{k+1} - t_k and s = (t - t_k) / h, the value is the cubic Hermite basis sum;
    `derivative` is its time derivative. Outside [t_0, t_{n-1}] the end segment's cubic is
    evaluated at the clamped time."""

    def __init__(self, times: np.ndarray, values: np.ndarray, slopes: np.ndarray):
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(values, dtype=float)
        self.slopes = np.asarray(slopes, dtype=float)

    def segment(self, t: float) -> tuple[int, float, float]:
        """The knot interval k holding t (clamped to the knots), its length h and s in [0, 1]."""
        times = self.times
        t = min(max(t, float(times[0])), float(times[-1]))
        k = int(np.searchsorted(times, t, side="right")) - 1
        k = min(max(k, 0), len(times) - 2)
        h = float(times[k + 1] - times[k])
        return k, h, (t - float(times[k])) / h

    def __call__(self, t: float) -> np.ndarray:
        """Value (d,) at t."""
        k, h, s = self.segment(t)
        values, slopes = self.values, self.slopes
        return hermite_value(values[k], slopes[k], values[k + 1], slopes[k + 1], s, h)

    def derivative(self, t: float) -> np.ndarray:
        """Time derivative (d,) at t."""
        k, h, s = self.segment(t)
        values, slopes = self.values, self.slopes
        return hermite_slope(values[k], slopes[k], values[k + 1], slopes[k + 1], s, h)

    def second_derivative(self, t: float) -> np.ndarray:
        """Second time derivative (d,) at t (a knot takes the segment that starts there)."""
        k, h, s = self.segment(t)
        return (
            (12 * s - 6) / h**2 * self.values[k]
            + (6 * s - 4) / h * self.slopes[k]
            + (6 - 12 * s) / h**2 * self.values[k + 1]
            + (6 * s - 2) / h * self.slopes[k + 1]
        )
