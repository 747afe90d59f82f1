"""An independent two-stage planner: the planner's problem written plainly, for comparison.

The same problem as `baselines.planning.planner` poses for a plan without waypoints or
discs, written apart from it (nothing here imports ``baselines.planning``) with CasADi's
``nlpsol`` on SX expressions and IPOPT at its default options:

1. minimum time: minimize t_f (1 + w E), E the mean over knots and inputs of
   (u_i / u_max_i)^2 and w ``min_time_regularization`` (the planner's stage one; w = 0 is
   the plain minimum time, t_f* at most a factor 1 + w below), subject to Hermite-Simpson
   collocation (compressed form) of `ff_gym.model.PlatformModel.f` on ``knots`` knots;
2. minimum effort: t_f fixed at ``alpha`` times stage one's, minimize sum_k u_k R u_k,
   started from stage one's answer as it is (same knot values, the t_f changed).

Bounds, at every knot and at every collocation midpoint: |xdot|, |ydot| <= ``max_speed``,
|thetadot| <= ``max_yaw_rate``, the wheel speed within [``wheel_band``] of rated, the
centre within half the floor minus the platform's radius and ``floor_margin``; inputs: the
wheel torque within its limit, each valve's thrust in [0, its own thrust]; t_f within
``time_bounds``. Start and goal are fixed (the goal's yaw taken within pi of the start's,
its wheel speed too). The numbers are the planner's defaults, written out here again
(`IndependentSettings`; ``tests/benchmarks/test_independent_planner.py`` holds them equal
to the planner's). A start outside the position bounds is not handled (the planner
widens them near such a start): the goal task's starts lie inside.

Stage one starts from the straight line between start and goal, flown at a constant
velocity over a time guess (the longer of the move and the turn at the rate limits, times
two), zero inputs.

`IndependentPlanner.plan(start, goal)` returns an `IndependentPlan`: t_f* (stage one),
stage two's cost, both stages' IPOPT iterations and status, and its wall time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi
import numpy as np

from ff_gym.model import STATE_DIM, PlatformModel
from ff_gym.params import PlatformParams

IPOPT_DEFAULTS = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False}


@dataclass(frozen=True)
class IndependentSettings:
    """The problem's numbers (the planner's defaults)."""

    knots: int = 100
    alpha: float = 1.5
    thrust_weight: float = 1.0
    wheel_torque_weight: float = 0.01
    max_speed: float = 0.1  # m/s, per axis
    max_yaw_rate: float = 0.1  # rad/s
    wheel_band: tuple[float, float] = (0.25, 0.75)  # of the rated wheel speed
    floor_margin: float = 0.05  # m, between the rim and the floor's edge
    time_bounds: tuple[float, float] = (0.5, 1000.0)  # s
    min_time_regularization: float = 0.005  # w


@dataclass(frozen=True)
class IndependentPlan:
    """What a plan found: t_f* (s), stage two's cost sum u R u, its states (knots, 7) and
    inputs (knots, 1 + n), each stage's IPOPT iterations and return status, wall time (s)."""

    min_time_s: float
    cost: float
    states: np.ndarray
    inputs: np.ndarray
    iterations: tuple[int, int]
    status: tuple[str, str]
    wall_s: float

    @property
    def converged(self) -> bool:
        return all(status == "Solve_Succeeded" for status in self.status)


class IndependentPlanner:
    """Both stages' NLPs built once (start and goal as parameters); `plan` solves them."""

    def __init__(self, params: PlatformParams, settings: IndependentSettings | None = None):
        self.params = params
        self.settings = s = settings or IndependentSettings()
        model = PlatformModel(params)
        n, m = s.knots, model.input_dim
        self.input_dim = m
        x = casadi.SX.sym("x", STATE_DIM, n)
        u = casadi.SX.sym("u", m, n)
        t_f = casadi.SX.sym("t_f")
        xs, us = casadi.SX.sym("xs", STATE_DIM), casadi.SX.sym("us", m)
        f = casadi.Function("f", [xs, us], [model.f(xs, us)])
        h = t_f / (n - 1)
        rows = []
        midpoints = []
        for k in range(n - 1):
            f_k, f_next = f(x[:, k], u[:, k]), f(x[:, k + 1], u[:, k + 1])
            x_mid = (x[:, k] + x[:, k + 1]) / 2 + h / 8 * (f_k - f_next)
            f_mid = f(x_mid, (u[:, k] + u[:, k + 1]) / 2)
            rows.append(x[:, k + 1] - x[:, k] - h / 6 * (f_k + 4 * f_mid + f_next))
            midpoints.append(x_mid)
        defects = casadi.vertcat(*rows)
        mids = casadi.horzcat(*midpoints)
        # midpoint rows: x, y, and the four rates (velocities, wheel speed)
        midpoint_rows = casadi.vec(casadi.vertcat(mids[:2, :], mids[3:, :]))
        g = casadi.vertcat(defects, midpoint_rows)
        low, high = self._state_box()
        mid_low = np.concatenate([low[:2], low[3:]])
        mid_high = np.concatenate([high[:2], high[3:]])
        self.lbg = np.concatenate([np.zeros(defects.numel()), np.tile(mid_low, n - 1)])
        self.ubg = np.concatenate([np.zeros(defects.numel()), np.tile(mid_high, n - 1)])
        weights = casadi.DM([s.wheel_torque_weight] + [s.thrust_weight] * (m - 1))
        effort = casadi.sum2(casadi.sum1(weights * u**2))
        decision = casadi.vertcat(casadi.vec(x), casadi.vec(u))
        _, input_high = self._input_box()
        # u_max of E; a valve without thrust (bound 0) divides by 1 instead
        scale = casadi.DM(np.where(input_high > 0, input_high, 1.0))
        normalized = casadi.sumsqr(u / scale) / (n * m)
        min_time = t_f * (1 + s.min_time_regularization * normalized)
        self._effort = casadi.Function("effort", [u], [effort])
        # stage one: t_f a variable (the last); stage two: t_f a parameter
        self.min_time = casadi.nlpsol(
            "independent_min_time",
            "ipopt",
            {"x": casadi.vertcat(decision, t_f), "f": min_time, "g": g},
            IPOPT_DEFAULTS,
        )
        self.min_effort = casadi.nlpsol(
            "independent_min_effort",
            "ipopt",
            {"x": decision, "p": t_f, "f": effort, "g": g},
            IPOPT_DEFAULTS,
        )

    def _state_box(self) -> tuple[np.ndarray, np.ndarray]:
        s, params = self.settings, self.params
        reach = np.asarray(params.floor.size_m) / 2 - params.body.radius_m - s.floor_margin
        rated = params.wheel.rated_speed_rad_s
        high = np.array([reach[0], reach[1], np.inf, s.max_speed, s.max_speed, s.max_yaw_rate, 0.0])
        low = -high
        low[6], high[6] = s.wheel_band[0] * rated, s.wheel_band[1] * rated
        return low, high

    def _input_box(self) -> tuple[np.ndarray, np.ndarray]:
        thrusters = self.params.thrusters
        torque = self.params.wheel.torque_limit_nm
        low = np.array([-torque] + [0.0] * thrusters.count)
        high = np.array([torque, *thrusters.thrust_per_valve_n])
        return low, high

    def _variable_bounds(
        self, start: np.ndarray, goal: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        n = self.settings.knots
        low, high = self._state_box()
        state_low, state_high = np.tile(low, (n, 1)), np.tile(high, (n, 1))
        state_low[0] = state_high[0] = start
        state_low[-1] = state_high[-1] = goal
        input_low, input_high = self._input_box()
        return (
            np.concatenate([state_low.ravel(), np.tile(input_low, n)]),
            np.concatenate([state_high.ravel(), np.tile(input_high, n)]),
        )

    def _guess(self, start: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, float]:
        """The straight line at a constant velocity over twice the time the rate limits
        allow; zero inputs."""
        s, n = self.settings, self.settings.knots
        move = math.hypot(goal[0] - start[0], goal[1] - start[1]) / s.max_speed
        turn = abs(goal[2] - start[2]) / s.max_yaw_rate
        t_f = min(max(2.0 * max(move, turn), 2 * s.time_bounds[0]), s.time_bounds[1])
        share = np.linspace(0.0, 1.0, n)[:, None]
        states = start + share * (goal - start)
        states[1:-1, 3:6] = (goal[:3] - start[:3]) / t_f
        inputs = np.zeros((n, self.input_dim))
        return np.concatenate([states.ravel(), inputs.ravel()]), t_f

    def plan(self, start: np.ndarray, goal: np.ndarray) -> IndependentPlan:
        """Both stages from `start` to `goal` (7-vectors: x, y, theta, xdot, ydot,
        thetadot, wheel speed)."""
        started = time.perf_counter()
        s, n, m = self.settings, self.settings.knots, self.input_dim
        start = np.asarray(start, dtype=float).copy()
        goal = np.asarray(goal, dtype=float).copy()
        goal[2] = start[2] + math.remainder(goal[2] - start[2], 2 * math.pi)
        lower, upper = self._variable_bounds(start, goal)
        guess, t_guess = self._guess(start, goal)
        one = self.min_time(
            x0=np.append(guess, t_guess),
            lbx=np.append(lower, s.time_bounds[0]),
            ubx=np.append(upper, s.time_bounds[1]),
            lbg=self.lbg,
            ubg=self.ubg,
        )
        one_stats = self.min_time.stats()
        first = np.asarray(one["x"]).ravel()
        min_time_s = float(first[-1])
        two = self.min_effort(
            x0=first[:-1],
            p=s.alpha * min_time_s,
            lbx=lower,
            ubx=upper,
            lbg=self.lbg,
            ubg=self.ubg,
        )
        two_stats = self.min_effort.stats()
        second = np.asarray(two["x"]).ravel()
        return IndependentPlan(
            min_time_s=min_time_s,
            cost=float(two["f"]),
            states=second[: n * STATE_DIM].reshape(n, STATE_DIM),
            inputs=second[n * STATE_DIM :].reshape(n, m),
            iterations=(int(one_stats["iter_count"]), int(two_stats["iter_count"])),
            status=(one_stats["return_status"], two_stats["return_status"]),
            wall_s=time.perf_counter() - started,
        )
