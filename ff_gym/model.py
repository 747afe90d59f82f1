"""The paper's continuous dynamics (eq. 3), built from the thruster geometry.

State ``x = [x, y, theta, xdot, ydot, thetadot, omega_rw]`` (world-frame velocities),
input ``u = [tau, f0 .. f(n-1)]`` (wheel torque in N m, thrust of each of the platform's
n valves in N).

    xdot = A x + B(theta) u

The same functions work on numpy arrays and on CasADi symbols (SX, MX, DM): the planner,
the TVLQR linearization, the estimator and the tests all use this one copy.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ff_gym.geometry import body_to_world
from ff_gym.params import PlatformParams

STATE_DIM = 7
STATE_NAMES = ("x", "y", "theta", "xdot", "ydot", "thetadot", "omega_rw")


def _is_casadi(value: Any) -> bool:
    return type(value).__module__.startswith("casadi")


@dataclass(frozen=True)
class PlatformModel:
    """Eq. 3 for one platform. Build with `PlatformModel(params)`."""

    params: PlatformParams

    @property
    def input_dim(self) -> int:
        return 1 + self.params.thrusters.count

    @cached_property
    def thruster_directions(self) -> np.ndarray:
        """Body-frame unit force direction of each valve, shape (n, 2)."""
        return np.array([unit.direction for unit in self.params.thrusters.units])

    @cached_property
    def thruster_torque_arms_m(self) -> np.ndarray:
        """Yaw torque per newton of each valve, shape (n,)."""
        return np.array([unit.torque_arm_m for unit in self.params.thrusters.units])

    @cached_property
    def body_wrench_matrix(self) -> np.ndarray:
        """Body-frame wrench [Fx, Fy, Tz] on the platform per unit input, shape (3, 1 + n).

        The wheel torque acts -tau on the body; thrusters act at their mount points.
        """
        wheel_column = np.array([[0.0], [0.0], [-1.0]])
        thruster_columns = np.vstack([self.thruster_directions.T, self.thruster_torque_arms_m])
        return np.hstack([wheel_column, thruster_columns])

    def input_matrix(self, theta: Any) -> Any:
        """B(theta) of eq. 3, shape (7, 1 + n); numpy for numbers, CasADi for symbols."""
        body = self.params.body
        wrench = self.body_wrench_matrix
        if _is_casadi(theta):
            import casadi  # symbols only (the planner's): a heavy import the env never needs

            zeros = casadi.DM.zeros(3, self.input_dim)
            wheel_row = casadi.DM(self._wheel_row()).T
            fx, fy, tz = (casadi.DM(row).T for row in wrench)
            rows = [r / body.mass_kg for r in body_to_world(fx, fy, theta, casadi)]
            return casadi.vertcat(zeros, *rows, tz / body.yaw_inertia_kg_m2, wheel_row)
        matrix = np.zeros((STATE_DIM, self.input_dim))
        force_x, force_y = body_to_world(wrench[0], wrench[1], theta, np)
        matrix[3] = force_x / body.mass_kg
        matrix[4] = force_y / body.mass_kg
        matrix[5] = wrench[2] / body.yaw_inertia_kg_m2
        matrix[6] = self._wheel_row()
        return matrix

    def _wheel_row(self) -> np.ndarray:
        row = np.zeros(self.input_dim)
        row[0] = 1.0 / self.params.wheel.inertia_kg_m2
        return row

    @staticmethod
    def state_matrix() -> np.ndarray:
        """A of eq. 3: positions integrate velocities, shape (7, 7)."""
        matrix = np.zeros((STATE_DIM, STATE_DIM))
        matrix[0:3, 3:6] = np.eye(3)
        return matrix

    def f(self, x: Any, u: Any) -> Any:
        """xdot = f(x, u) of eq. 3 for one state (7,) and input (1 + n,)."""
        if _is_casadi(x) or _is_casadi(u):
            import casadi  # symbols only (the planner's): a heavy import the env never needs

            x, u = (
                casadi.vcat([x[i] for i in range(STATE_DIM)]),
                casadi.vcat([u[i] for i in range(self.input_dim)]),
            )
            return casadi.mtimes(self.state_matrix(), x) + casadi.mtimes(self.input_matrix(x[2]), u)
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        return self.state_matrix() @ x + self.input_matrix(x[2]) @ u

    def integrate_held(
        self, x: np.ndarray, inputs: np.ndarray, dt: float, substeps: int
    ) -> np.ndarray:
        """States (k + 1, 7) from `x` through `inputs` (k, 1 + n), each held for `dt` s,
        by classical RK4 in `substeps` steps per input: eq. 3 integrated independently of
        the plant's own step (the yardstick of tests/ff_gym/test_physics.py and
        ``python -m benchmarks.integration_accuracy``)."""
        x = np.asarray(x, dtype=float)
        h = dt / substeps
        states = [x]
        for u in np.asarray(inputs, dtype=float):
            for _ in range(substeps):
                k1 = self.f(x, u)
                k2 = self.f(x + h / 2 * k1, u)
                k3 = self.f(x + h / 2 * k2, u)
                k4 = self.f(x + h * k3, u)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            states.append(x)
        return np.array(states)

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(df/dx, df/du) at (x, u), numpy; for linearization about a trajectory."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        theta = x[2]
        dfdx = self.state_matrix()
        derivative = self.input_matrix(theta + np.pi / 2)  # d/dtheta of (c, s) is (c, s) shifted
        dfdx[3:5, 2] = derivative[3:5] @ u
        return dfdx, self.input_matrix(theta)
