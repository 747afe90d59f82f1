"""A planned trajectory: knots, Hermite-Simpson-consistent interpolation, save and load.

Between knots the state is the cubic Hermite spline through ``states[k]``, ``states[k+1]``
with slopes ``state_derivatives[k]``, ``state_derivatives[k+1]`` (= f(x_k, u_k) of eq. 3),
the cubic that Hermite-Simpson collocation integrates; inputs are linear between knots (the
collocation's midpoint input is their mean). Past the end the final state holds, at rest,
with zero input.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ff_gym.geometry import CubicHermite
from ff_gym.model import STATE_DIM

JOIN_TOLERANCE = 1e-4  # `Trajectory.then`: largest gap (any state, SI) between two plans


class TrajectoryError(ValueError):
    """A trajectory's arrays are inconsistent, or a trajectory file is malformed."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A plan over ``times`` (N,) s from 0: ``states`` (N, 7), ``inputs`` (N, 1 + n).

    ``min_time_s`` is the time-optimal duration t_f* of stage one, ``cost`` the stage-two
    cost sum u R u, ``solver_stats`` what IPOPT reported for each stage (iterations,
    status, wall seconds), ``settings`` every setting and bound the problem was solved
    with (`baselines.planning.planner.PlannerSettings` fields, resolved to numbers), so that
    ``plan_trajectory(start, goal, settings=PlannerSettings(**settings))`` re-solves it.
    ``waypoint_times_s`` says when the plan passes each of its waypoints (s, strictly
    increasing, inside the plan; empty for a plan without waypoints, and in a file
    written without them).
    """

    times: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    state_derivatives: np.ndarray
    min_time_s: float = math.nan
    cost: float = math.nan
    solver_stats: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    waypoint_times_s: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=float)
        if times.ndim != 1 or len(times) < 2:
            raise TrajectoryError(f"times must be 1-D with 2 or more knots, got {times.shape}")
        n = len(times)
        for name, columns in (("states", STATE_DIM), ("state_derivatives", STATE_DIM)):
            shape = np.shape(getattr(self, name))
            if shape != (n, columns):
                raise TrajectoryError(f"{name} must have shape ({n}, {columns}), got {shape}")
        inputs = np.asarray(self.inputs, dtype=float)
        if inputs.ndim != 2 or inputs.shape[0] != n:
            raise TrajectoryError(f"inputs must have shape ({n}, m), got {inputs.shape}")
        arrays = (times, self.states, self.inputs, self.state_derivatives)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise TrajectoryError("trajectory arrays must be finite")
        if abs(times[0]) > 0 or np.any(np.diff(times) <= 0):
            raise TrajectoryError("times must start at 0 and increase strictly")
        try:
            passing = tuple(float(t) for t in self.waypoint_times_s)
        except (TypeError, ValueError):
            raise TrajectoryError(
                f"waypoint_times_s must be numbers, got {self.waypoint_times_s!r}"
            ) from None
        inside = np.concatenate([[times[0]], passing, [times[-1]]])
        if not (np.all(np.isfinite(passing)) and np.all(np.diff(inside) > 0)):
            raise TrajectoryError(
                f"waypoint_times_s must increase strictly within (0, {times[-1]:g}) s, "
                f"got {passing!r}"
            )
        object.__setattr__(self, "waypoint_times_s", passing)
        for name in ("times", "states", "inputs", "state_derivatives"):
            array = np.array(getattr(self, name), dtype=float)
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        spline = CubicHermite(self.times, self.states, self.state_derivatives)
        object.__setattr__(self, "_spline", spline)

    def then(self, other: Trajectory) -> Trajectory:
        """This plan, then `other` from this one's end (its first knot, which must be
        this one's last state within `JOIN_TOLERANCE`, dropped); the stats and settings
        are this one's. TrajectoryError if `other` starts elsewhere."""
        gap = float(np.max(np.abs(other.states[0] - self.states[-1])))
        if gap > JOIN_TOLERANCE:
            raise TrajectoryError(
                f"the plan joined starts {gap:.2e} away from this plan's end (its first "
                f"state must be this plan's last, within {JOIN_TOLERANCE:g})"
            )
        return Trajectory(
            np.concatenate([self.times, self.times[-1] + other.times[1:]]),
            np.concatenate([self.states, other.states[1:]]),
            np.concatenate([self.inputs, other.inputs[1:]]),
            np.concatenate([self.state_derivatives, other.state_derivatives[1:]]),
            self.min_time_s,
            self.cost,
            self.solver_stats,
            self.settings,
            self.waypoint_times_s,
        )

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    @property
    def knots(self) -> int:
        return len(self.times)

    def state_at(self, t: float) -> np.ndarray:
        """State (7,) at t s: the Hermite cubic between knots; the final state after the end."""
        if t > self.duration_s:
            final = self.states[-1].copy()
            final[3:6] = 0.0
            return final
        return self._spline(t)

    def input_at(self, t: float) -> np.ndarray:
        """Input (1 + n,) at t s: linear between knots; zero after the end."""
        if t > self.duration_s:
            return np.zeros(self.inputs.shape[1])
        k, _, s = self._spline.segment(t)
        return (1.0 - s) * self.inputs[k] + s * self.inputs[k + 1]

    def sample(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States (len, 7) and inputs (len, 1 + n) at each of `times_s`."""
        states = np.array([self.state_at(float(t)) for t in times_s])
        inputs = np.array([self.input_at(float(t)) for t in times_s])
        return states, inputs

    def valve_on_time_s(self, nominal_thrust_n: float, until_s: float = math.inf) -> np.ndarray:
        """Planned on-time per valve (s): its thrust integrated up to `until_s` (default: the
        whole plan), over nominal thrust."""
        thrust = self.inputs[:, 1:]
        if until_s >= self.duration_s:
            return np.trapezoid(thrust, self.times, axis=0) / nominal_thrust_n
        inside = self.times < until_s
        times = np.append(self.times[inside], until_s)
        thrust = np.vstack([thrust[inside], self.input_at(until_s)[1:]])
        return np.trapezoid(thrust, times, axis=0) / nominal_thrust_n

    # ------------------------------------------------------------------ save and load

    def save(self, path: str | Path) -> Path:
        """Write the trajectory to an ``.npz`` file (arrays, plus metadata as JSON)."""
        path = Path(path)
        metadata = {
            "min_time_s": self.min_time_s,
            "cost": self.cost,
            "solver_stats": self.solver_stats,
            "settings": self.settings,
            "waypoint_times_s": list(self.waypoint_times_s),
        }
        with path.open("wb") as handle:
            np.savez(
                handle,
                times=self.times,
                states=self.states,
                inputs=self.inputs,
                state_derivatives=self.state_derivatives,
                metadata=np.array(json.dumps(metadata)),
            )
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a trajectory written by `save`; a malformed file raises TrajectoryError."""
        try:
            with np.load(Path(path), allow_pickle=False) as data:
                arrays = {
                    name: data[name] for name in ("times", "states", "inputs", "state_derivatives")
                }
                metadata = json.loads(str(data["metadata"]))
        except (OSError, KeyError, ValueError) as error:
            raise TrajectoryError(f"cannot read trajectory file {path}: {error}") from error
        try:
            return cls(**arrays, **metadata)
        except TypeError as error:  # metadata with missing or unknown keys
            raise TrajectoryError(f"trajectory file {path} has bad metadata: {error}") from error
