"""External force/torque disturbances on the platform (world frame).

A disturbance answers one question: what impulse ``(Jx, Jy, Jtau)`` (N s, N s, N m s) does
it deliver between two times. The physics applies that impulse spread over its step, so a
1 ms push lands in full in the 10 ms step that contains it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


class DisturbanceError(ValueError):
    """A disturbance is malformed (shape, NaN, non-increasing times)."""


@dataclass(frozen=True)
class ImpulseDisturbance:
    """A constant wrench over ``[start_s, start_s + duration_s)``.

    `paper()` gives the paper's push: 5000 N, 5000 N, 1000 N m for 1 ms (sec. IV-A).
    """

    force_n: tuple[float, float]
    torque_nm: float
    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        values = (*self.force_n, self.torque_nm, self.start_s, self.duration_s)
        if not all(math.isfinite(v) for v in values):
            raise DisturbanceError("impulse disturbance values must be finite")
        if self.duration_s <= 0:
            raise DisturbanceError(f"duration_s must be positive, got {self.duration_s}")

    @classmethod
    def paper(cls, start_s: float = 0.0) -> ImpulseDisturbance:
        return cls(force_n=(5000.0, 5000.0), torque_nm=1000.0, start_s=start_s, duration_s=1e-3)

    def impulse(self, t0: float, t1: float) -> tuple[float, float, float]:
        overlap = min(t1, self.start_s + self.duration_s) - max(t0, self.start_s)
        if overlap <= 0:
            return 0.0, 0.0, 0.0
        return self.force_n[0] * overlap, self.force_n[1] * overlap, self.torque_nm * overlap


@dataclass(frozen=True, eq=False)
class WrenchProfile:
    """A user-given wrench, piecewise linear between samples, zero outside them.

    `times_s` shape (n,), strictly increasing; `wrenches` shape (n, 3): Fx, Fy (N), tau (N m).
    """

    times_s: np.ndarray
    wrenches: np.ndarray

    def __post_init__(self) -> None:
        times = np.asarray(self.times_s, dtype=float)
        wrenches = np.asarray(self.wrenches, dtype=float)
        if times.ndim != 1 or len(times) < 2:
            raise DisturbanceError(f"times_s must be 1-D with 2 or more samples, got {times.shape}")
        if wrenches.shape != (len(times), 3):
            raise DisturbanceError(
                f"wrenches must have shape ({len(times)}, 3), got {wrenches.shape}"
            )
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(wrenches))):
            raise DisturbanceError("times_s and wrenches must be finite")
        if np.any(np.diff(times) <= 0):
            raise DisturbanceError("times_s must be strictly increasing")
        object.__setattr__(self, "times_s", times)
        object.__setattr__(self, "wrenches", wrenches)

    def impulse(self, t0: float, t1: float) -> tuple[float, float, float]:
        if t1 <= self.times_s[0] or t0 >= self.times_s[-1]:
            return 0.0, 0.0, 0.0
        # Trapezoid on the step's end points and every sample inside it: exact for linear.
        inside = self.times_s[(self.times_s > t0) & (self.times_s < t1)]
        nodes = np.concatenate(([max(t0, self.times_s[0])], inside, [min(t1, self.times_s[-1])]))
        values = np.stack([np.interp(nodes, self.times_s, w) for w in self.wrenches.T], axis=1)
        total = np.trapezoid(values, nodes, axis=0)
        return float(total[0]), float(total[1]), float(total[2])


@dataclass(frozen=True)
class CallableDisturbance:
    """A wrench from a function of time ``t -> (Fx, Fy, tau)``, sampled mid-step."""

    wrench_at: Callable[[float], tuple[float, float, float]]

    def impulse(self, t0: float, t1: float) -> tuple[float, float, float]:
        fx, fy, tau = (float(v) for v in self.wrench_at(0.5 * (t0 + t1)))
        if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(tau)):
            raise DisturbanceError(f"disturbance function returned a non-finite wrench at t={t0}")
        dt = t1 - t0
        return fx * dt, fy * dt, tau * dt


Disturbance = ImpulseDisturbance | WrenchProfile | CallableDisturbance
