"""The paper's trajectory planner (sec. III-A): two-stage direct collocation with IPOPT.

Hermite-Simpson collocation (compressed form, the paper's eq. 4) on ``knots`` knots of
the model of `ff_gym.model` (eq. 3), solved by IPOPT with the exact Hessian through
CasADi's ``nlpsol`` on SX expressions:

1. stage one minimizes the final time t_f (the time-optimal, bang-bang plan, t_f*);
2. stage two fixes t_f = alpha * t_f* and minimizes sum_k u_k R u_k (propellant proxy),
   warm-started from stage one scaled in time (positions kept, velocities / alpha,
   inputs / alpha^2: an exact solution of the slower problem's dynamics).

Bounds (all in `PlannerSettings`, resolved from the platform's parameters when left
None): thrust in [0, nominal], wheel torque within its limit, wheel speed in
[min, rated] (the wheel is kept spinning one way, as the paper does to avoid stiction),
|xdot|, |ydot| <= max_speed and |thetadot| <= max_yaw_rate (slow, smooth motion), and the
platform's rim inside the floor with a margin. Start and goal are boundary states; the
goal's wheel speed is imposed too unless ``fix_final_wheel_speed`` is off. The goal
yaw is taken within pi of the start yaw (the short way round).

Start and goal are imposed as bounds of the first and last knot, the final time of stage
two as a fixed variable, so one NLP per (platform, settings) serves every problem;
`TrajectoryPlanner` builds it once and `plan_trajectory` caches planners.

A problem that cannot be solved raises a `PlanningError` subclass: `GoalOffFloorError`,
`InfeasibleBoundsError` (a boundary state outside the bounds, or bounds that contradict
each other), `SolverError` (IPOPT did not converge, or its answer fails the defect check).
An unconverged result is never returned.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi
import numpy as np

from baselines.trajectory import Trajectory
from ff_gym.geometry import wrap_angle
from ff_gym.model import STATE_DIM, STATE_NAMES, PlatformModel
from ff_gym.params import PlatformParams, load_platform

DEFECT_TOLERANCE = 1e-6  # largest accepted Hermite-Simpson defect of a returned plan
BOUND_TOLERANCE = 1e-6  # largest accepted bound violation, relative to the bound's scale
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
TIME_GUESS_SCALES = (1.0, 2.0, 0.6, 4.0)  # stage one's t_f guesses, times the physical one


class PlanningError(ValueError):
    """A planning problem that cannot be solved; the message says why."""


class GoalOffFloorError(PlanningError):
    """The start or goal pose puts the platform's rim outside the floor (with margin)."""


class InfeasibleBoundsError(PlanningError):
    """A boundary state violates a bound, or the bounds contradict each other."""


class SolverError(PlanningError):
    """IPOPT did not converge, or its answer fails the collocation checks."""


@dataclass(frozen=True)
class PlannerSettings:
    """Every choice of the planning problem. None means "from the platform parameters".

    - ``knots``: collocation knots N (the paper: 100).
    - ``alpha``: stage two's final time over the time-optimal one (>= 1; the paper's buffer).
    - ``thrust_weight``, ``wheel_torque_weight``: the diagonal of R (1/N^2, 1/(N m)^2). A
      large thrust weight and a small wheel weight: the wheel does what it can first.
    - ``max_speed_m_s``, ``max_yaw_rate_rad_s``: per-axis bounds on the world velocities
      and on the yaw rate. Default 0.1 m/s and 0.1 rad/s: on REACSA the body rate the wheel
      alone can absorb from half rated speed is 0.105 rad/s.
    - ``thrust_max_n`` (None: nominal thrust), ``wheel_torque_limit_nm`` (None: the
      wheel's limit), ``wheel_speed_min_rad_s``, ``wheel_speed_max_rad_s`` (None: 25% and
      75% of rated: the plan leaves the follower a quarter of the wheel's range each way).
    - ``floor_margin_m``: clearance kept between the rim and the floor's edge; the centre
      stays within ``position_bounds_m`` (None: half the floor minus radius and margin).
    - ``fix_final_wheel_speed``: also impose the goal's wheel speed (default True: the
      wheel ends where the goal says, normally its start speed, so each plan leaves the
      wheel's momentum where it found it; False leaves it free within its bounds).
    - ``min_time_bounds_s``: the range stage one searches for t_f.
    - ``min_time_regularization_s``: stage one minimizes t_f + this * mean over knots of
      sum_i (u_i / u_max_i)^2. Without it the minimum-time thruster split is not unique
      (singular arcs: IPOPT converges slowly to mixed, non-bang-bang thrust); with the
      default 1 s it is unique and bang-bang, t_f* within 0.5% of the unregularized one
      and IPOPT 3-10x faster (measured on 12 Monte Carlo problems).
    - ``max_iterations``: IPOPT's limit per stage.
    """

    knots: int = 100
    alpha: float = 1.5
    thrust_weight: float = 1.0
    wheel_torque_weight: float = 0.01
    max_speed_m_s: float = 0.1
    max_yaw_rate_rad_s: float = 0.1
    thrust_max_n: float | None = None
    wheel_torque_limit_nm: float | None = None
    wheel_speed_min_rad_s: float | None = None
    wheel_speed_max_rad_s: float | None = None
    floor_margin_m: float = 0.05
    position_bounds_m: tuple[float, float] | None = None
    fix_final_wheel_speed: bool = True
    min_time_bounds_s: tuple[float, float] = (0.5, 1000.0)
    min_time_regularization_s: float = 1.0
    max_iterations: int = 1000

    def __post_init__(self) -> None:
        if isinstance(self.position_bounds_m, list):
            object.__setattr__(self, "position_bounds_m", tuple(self.position_bounds_m))
        if isinstance(self.min_time_bounds_s, list):
            object.__setattr__(self, "min_time_bounds_s", tuple(self.min_time_bounds_s))
        if not (isinstance(self.knots, int) and self.knots >= 3):
            raise InfeasibleBoundsError(f"knots must be an integer >= 3, got {self.knots!r}")
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise InfeasibleBoundsError(f"max_iterations must be >= 1, got {self.max_iterations!r}")
        if not (math.isfinite(self.alpha) and self.alpha >= 1.0):
            raise InfeasibleBoundsError(f"alpha must be >= 1, got {self.alpha!r}")
        for name in ("thrust_weight", "wheel_torque_weight", "max_speed_m_s", "max_yaw_rate_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InfeasibleBoundsError(f"{name} must be finite and > 0, got {value!r}")
        for name in ("floor_margin_m", "min_time_regularization_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise InfeasibleBoundsError(f"{name} must be finite and >= 0, got {value!r}")
        low, high = self.min_time_bounds_s
        if not (0 < low < high < math.inf):
            raise InfeasibleBoundsError(
                f"min_time_bounds_s must satisfy 0 < low < high, got {self.min_time_bounds_s!r}"
            )

    def resolved(self, params: PlatformParams) -> PlannerSettings:
        """These settings with every None replaced by the platform's number."""
        wheel, half_floor = params.wheel, np.asarray(params.floor.size_m) / 2
        reach = half_floor - params.body.radius_m - self.floor_margin_m
        settings = dataclasses.replace(
            self,
            thrust_max_n=_default(self.thrust_max_n, params.thrusters.nominal_thrust_n),
            wheel_torque_limit_nm=_default(self.wheel_torque_limit_nm, wheel.torque_limit_nm),
            wheel_speed_min_rad_s=_default(
                self.wheel_speed_min_rad_s, 0.25 * wheel.rated_speed_rad_s
            ),
            wheel_speed_max_rad_s=_default(
                self.wheel_speed_max_rad_s, 0.75 * wheel.rated_speed_rad_s
            ),
            position_bounds_m=self.position_bounds_m or (round(reach[0], 9), round(reach[1], 9)),
        )
        settings._check_resolved(params)
        return settings

    def _check_resolved(self, params: PlatformParams) -> None:
        """Bounds must agree with each other and stay within what the platform can do."""
        wheel = params.wheel
        reach = np.asarray(params.floor.size_m) / 2 - params.body.radius_m
        checks = {
            "thrust_max_n": (
                0 < self.thrust_max_n <= params.thrusters.nominal_thrust_n,
                f"in (0, {params.thrusters.nominal_thrust_n}] N (nominal thrust)",
            ),
            "wheel_torque_limit_nm": (
                0 < self.wheel_torque_limit_nm <= wheel.torque_limit_nm,
                f"in (0, {wheel.torque_limit_nm}] N m (the wheel's limit)",
            ),
            "wheel_speed_min_rad_s": (
                0 <= self.wheel_speed_min_rad_s < self.wheel_speed_max_rad_s,
                f"in [0, wheel_speed_max_rad_s = {self.wheel_speed_max_rad_s})",
            ),
            "wheel_speed_max_rad_s": (
                self.wheel_speed_max_rad_s <= wheel.rated_speed_rad_s,
                f"at most the rated {wheel.rated_speed_rad_s} rad/s",
            ),
            "position_bounds_m": (
                min(self.position_bounds_m) > 0
                and all(b <= r + 1e-9 for b, r in zip(self.position_bounds_m, reach)),
                f"positive and within the floor, +-({reach[0]:.3f}, {reach[1]:.3f}) m",
            ),
        }
        for name, (ok, requirement) in checks.items():
            if not ok:
                raise InfeasibleBoundsError(
                    f"{name} = {getattr(self, name)!r}: must be {requirement}"
                )

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields; ``PlannerSettings(**settings.as_dict())`` rebuilds it."""
        return {
            name: list(value) if isinstance(value, tuple) else value
            for name, value in dataclasses.asdict(self).items()
        }


def _default(value: float | None, fallback: float) -> float:
    return float(fallback) if value is None else float(value)


class TrajectoryPlanner:
    """Builds the collocation NLP once for a platform and settings; `plan` solves it.

    ``plan(start_state, goal_state)`` takes two 7-vectors ``[x, y, theta, xdot, ydot,
    thetadot, omega_rw]`` and returns a `Trajectory`, or raises a `PlanningError`.
    """

    def __init__(self, params: PlatformParams, settings: PlannerSettings | None = None):
        self.params = params
        self.model = PlatformModel(params)
        self.settings = (settings or PlannerSettings()).resolved(params)
        self._build()

    # ------------------------------------------------------------------ building

    def _build(self) -> None:
        settings, model = self.settings, self.model
        n, m = settings.knots, model.input_dim
        self._n, self._m = n, m
        states = casadi.SX.sym("x", STATE_DIM, n)
        inputs = casadi.SX.sym("u", m, n)
        final_time = casadi.SX.sym("t_f")
        h = final_time / (n - 1)
        x_sym, u_sym = casadi.SX.sym("xs", STATE_DIM), casadi.SX.sym("us", m)
        dynamics = casadi.Function("f", [x_sym, u_sym], [model.f(x_sym, u_sym)])
        derivatives = dynamics.map(n)(states, inputs)
        left, right = states[:, :-1], states[:, 1:]
        f_left, f_right = derivatives[:, :-1], derivatives[:, 1:]
        midpoint_states = (left + right) / 2 + h / 8 * (f_left - f_right)
        midpoint_inputs = (inputs[:, :-1] + inputs[:, 1:]) / 2
        f_mid = dynamics.map(n - 1)(midpoint_states, midpoint_inputs)
        defects = right - left - h / 6 * (f_left + 4 * f_mid + f_right)
        decision = casadi.vertcat(casadi.vec(states), casadi.vec(inputs), final_time)
        weights = casadi.DM([settings.wheel_torque_weight] + [settings.thrust_weight] * (m - 1))
        effort = casadi.sum2(casadi.sum1(weights * inputs**2))
        input_scale = casadi.DM(
            [settings.wheel_torque_limit_nm] + [settings.thrust_max_n] * (m - 1)
        )
        regularization = (
            settings.min_time_regularization_s / n * casadi.sumsqr(inputs / input_scale)
        )
        constraints = casadi.vec(defects)
        options = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "ipopt.max_iter": settings.max_iterations,
            "ipopt.tol": 1e-8,
            "ipopt.constr_viol_tol": 1e-9,
            "ipopt.acceptable_constr_viol_tol": 1e-9,
        }
        problem = {"x": decision, "f": final_time + regularization, "g": constraints}
        # Measured on Monte Carlo problems: stage one converges fastest with the monotone
        # barrier update, stage two (warm-started) with the adaptive one.
        self._min_time_solver = casadi.nlpsol(
            "min_time", "ipopt", problem, {**options, "ipopt.mu_strategy": "monotone"}
        )
        problem = {"x": decision, "f": effort, "g": constraints}
        self._min_effort_solver = casadi.nlpsol(
            "min_effort", "ipopt", problem, {**options, "ipopt.mu_strategy": "adaptive"}
        )
        self._defects = casadi.Function("defects", [decision], [defects])
        self._derivatives = casadi.Function("derivatives", [decision], [derivatives])
        self._effort = casadi.Function("effort", [decision], [effort])
        self._decision_size = decision.numel()

    # ------------------------------------------------------------------ solving

    def plan(
        self, start_state: Sequence[float] | np.ndarray, goal_state: Sequence[float] | np.ndarray
    ) -> Trajectory:
        """Two-stage plan from start to goal (7-vectors); raises `PlanningError` subclasses."""
        started = time.perf_counter()
        start, goal, lower, upper = self._problem(start_state, goal_state)
        min_time, stats = self._min_time(start, goal, lower, upper)
        min_time_s = float(min_time[-1])
        target_time_s = self.settings.alpha * min_time_s
        lower[-1] = upper[-1] = target_time_s
        guess = self._time_scaled(min_time, self.settings.alpha)
        solution, stage = self._solve(self._min_effort_solver, guess, lower, upper)
        stats["min_effort"] = stage
        if not stage["converged"]:
            raise SolverError(
                f"stage two (minimum effort, t_f = {target_time_s:.2f} s) did not converge: "
                f"IPOPT says {stage['status']}"
            )
        stats["wall_s"] = time.perf_counter() - started
        return self._trajectory(solution, lower, upper, min_time_s, stats)

    def plan_min_time(
        self, start_state: Sequence[float] | np.ndarray, goal_state: Sequence[float] | np.ndarray
    ) -> Trajectory:
        """Stage one alone: the time-optimal (bang-bang) plan (``min_time_s`` and the
        duration are its t_f; ``cost`` is still sum u R u of it)."""
        start, goal, lower, upper = self._problem(start_state, goal_state)
        solution, stats = self._min_time(start, goal, lower, upper)
        return self._trajectory(solution, lower, upper, float(solution[-1]), stats)

    def _problem(
        self, start_state: object, goal_state: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Checked start and goal (goal yaw the short way round) and the variable bounds."""
        start = _as_state(start_state, "start_state")
        goal = _as_state(goal_state, "goal_state")
        goal[2] = start[2] + wrap_angle(goal[2] - start[2])
        return start, goal, *self._bounds(start, goal)

    def _min_time(
        self, start: np.ndarray, goal: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Stage one, retried from other final-time guesses (DESIGN: it can collapse)."""
        stats: dict[str, Any] = {}
        for attempt, scale in enumerate(TIME_GUESS_SCALES):
            guess = self._initial_guess(start, goal, scale * self._time_guess(start, goal))
            solution, stage = self._solve(self._min_time_solver, guess, lower, upper)
            stats["min_time"] = {**stage, "attempts": attempt + 1}
            if stage["converged"]:
                return solution, stats
        raise SolverError(
            f"stage one (minimum time) did not converge from {len(TIME_GUESS_SCALES)} initial "
            f"guesses: IPOPT says {stats['min_time']['status']}"
        )

    def _solve(
        self, solver: casadi.Function, guess: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> tuple[np.ndarray, dict[str, Any]]:
        started = time.perf_counter()
        result = solver(x0=guess, lbx=lower, ubx=upper, lbg=0.0, ubg=0.0)
        solution = np.asarray(result["x"]).ravel()
        info = solver.stats()
        status = info.get("return_status", "unknown")
        defect, excess = self._violations(solution, lower, upper)
        checks_pass = defect <= DEFECT_TOLERANCE and excess <= BOUND_TOLERANCE
        converged = status in CONVERGED and checks_pass
        if status in CONVERGED and not checks_pass:
            status = (
                f"{status}, but its answer fails the checks (largest defect {defect:.2e}, "
                f"tolerance {DEFECT_TOLERANCE:.0e}; bound excess {excess:.2e}, tolerance "
                f"{BOUND_TOLERANCE:.0e})"
            )
        stage = {
            "status": status,
            "max_defect": defect,
            "max_bound_excess": excess,
            "converged": bool(converged),
            "iterations": int(info.get("iter_count", -1)),
            "wall_s": time.perf_counter() - started,
            "objective": float(result["f"]),
        }
        return solution, stage

    def _violations(
        self, solution: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> tuple[float, float]:
        """Largest Hermite-Simpson defect, and largest bound excess relative to the bound."""
        if not np.all(np.isfinite(solution)):
            return math.inf, math.inf
        defect = float(np.max(np.abs(np.asarray(self._defects(solution)))))
        with np.errstate(invalid="ignore"):  # infinite bounds (yaw) give inf - inf
            scale = 1.0 + np.maximum(np.abs(lower), np.abs(upper))
            excess = np.nan_to_num(np.maximum(lower - solution, solution - upper) / scale)
        return defect, max(float(np.max(excess)), 0.0)

    def _bounds(self, start: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        settings, n, m = self.settings, self._n, self._m
        x_reach, y_reach = settings.position_bounds_m
        speed, yaw_rate = settings.max_speed_m_s, settings.max_yaw_rate_rad_s
        state_low = np.array(
            [-x_reach, -y_reach, -np.inf, -speed, -speed, -yaw_rate, settings.wheel_speed_min_rad_s]
        )
        state_high = np.array(
            [x_reach, y_reach, np.inf, speed, speed, yaw_rate, settings.wheel_speed_max_rad_s]
        )
        self._check_boundary(start, "start", state_low, state_high)
        self._check_boundary(goal, "goal", state_low, state_high)
        state_lower = np.tile(state_low, (n, 1))
        state_upper = np.tile(state_high, (n, 1))
        state_lower[0] = state_upper[0] = start
        final = slice(None) if settings.fix_final_wheel_speed else slice(0, STATE_DIM - 1)
        state_lower[-1, final] = state_upper[-1, final] = goal[final]
        input_low = np.array([-settings.wheel_torque_limit_nm] + [0.0] * (m - 1))
        input_high = np.array([settings.wheel_torque_limit_nm] + [settings.thrust_max_n] * (m - 1))
        lower = np.concatenate(
            [state_lower.ravel(), np.tile(input_low, n), [settings.min_time_bounds_s[0]]]
        )
        upper = np.concatenate(
            [state_upper.ravel(), np.tile(input_high, n), [settings.min_time_bounds_s[1]]]
        )
        return lower, upper

    def _check_boundary(
        self, state: np.ndarray, which: str, low: np.ndarray, high: np.ndarray
    ) -> None:
        """The goal must lie within the bounds; the start only on the floor (a measured
        start may sit a few mm past the margin: the plan's next knot is back inside)."""
        floor_reach = np.asarray(self.params.floor.size_m) / 2 - self.params.body.radius_m
        for index in (0, 1):
            reach = high[index] if which == "goal" else floor_reach[index]
            if not -reach <= state[index] <= reach:
                raise GoalOffFloorError(
                    f"{which} {STATE_NAMES[index]} = {state[index]:.3f} m is off the floor: "
                    f"the {which} must lie within +-{reach:.3f} m ("
                    + (
                        f"the planner's position bounds, margin {self.settings.floor_margin_m} m)"
                        if which == "goal"
                        else f"half the floor minus the radius {self.params.body.radius_m} m)"
                    )
                )
        for index in range(3, STATE_DIM):
            if which == "goal" and index == 6 and not self.settings.fix_final_wheel_speed:
                continue
            if not low[index] <= state[index] <= high[index]:
                raise InfeasibleBoundsError(
                    f"{which} {STATE_NAMES[index]} = {state[index]:.4g} is outside its bounds "
                    f"[{low[index]:.4g}, {high[index]:.4g}]"
                )

    def _time_guess(self, start: np.ndarray, goal: np.ndarray) -> float:
        """A physically sensible t_f: accelerate, cruise at the speed limit, brake; the
        accelerations of two valves at full thrust (for yaw, on the mean torque arm)."""
        params, settings = self.params, self.settings
        two_valves = 2 * settings.thrust_max_n
        arm_m = float(np.mean(np.abs(self.model.thruster_torque_arms_m)))
        linear = _rest_to_rest_time(
            float(np.hypot(*(goal[:2] - start[:2]))),
            two_valves / params.body.mass_kg,
            settings.max_speed_m_s,
        )
        angular = _rest_to_rest_time(
            abs(goal[2] - start[2]),
            two_valves * arm_m / params.body.yaw_inertia_kg_m2,
            settings.max_yaw_rate_rad_s,
        )
        return 1.2 * max(linear, angular, 1.0)

    def _initial_guess(self, start: np.ndarray, goal: np.ndarray, final_time: float) -> np.ndarray:
        """Smoothstep from start to goal over final_time, zero inputs."""
        s = np.linspace(0.0, 1.0, self._n)
        progress = 3 * s**2 - 2 * s**3
        rate = (6 * s - 6 * s**2) / final_time
        states = start + np.outer(progress, goal - start)
        states[:, 3:6] = np.outer(rate, goal[:3] - start[:3])
        states[:, 6] = start[6]
        low, high = self.settings.min_time_bounds_s
        final_time = min(max(final_time, low), high)
        return np.concatenate([states.ravel(), np.zeros(self._n * self._m), [final_time]])

    def _time_scaled(self, solution: np.ndarray, alpha: float) -> np.ndarray:
        """The solution slowed down by alpha: still satisfies the dynamics exactly."""
        n, m = self._n, self._m
        states = solution[: n * STATE_DIM].reshape(n, STATE_DIM).copy()
        inputs = solution[n * STATE_DIM : -1].reshape(n, m) / alpha**2
        states[:, 3:6] /= alpha
        states[:, 6] = states[0, 6] + (states[:, 6] - states[0, 6]) / alpha
        return np.concatenate([states.ravel(), inputs.ravel(), [solution[-1] * alpha]])

    def _trajectory(
        self,
        solution: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        min_time_s: float,
        stats: dict[str, Any],
    ) -> Trajectory:
        n, m = self._n, self._m
        states = solution[: n * STATE_DIM].reshape(n, STATE_DIM)
        inputs = solution[n * STATE_DIM : -1].reshape(n, m)
        # The solver may sit a hair outside a bound (within its tolerance): clip inputs.
        input_low = lower[n * STATE_DIM : -1].reshape(n, m)
        input_high = upper[n * STATE_DIM : -1].reshape(n, m)
        inputs = np.clip(inputs, input_low, input_high)
        derivatives = np.asarray(self._derivatives(solution)).T
        return Trajectory(
            times=np.linspace(0.0, solution[-1], n),
            states=states,
            inputs=inputs,
            state_derivatives=derivatives,
            min_time_s=min_time_s,
            cost=float(self._effort(solution)),
            solver_stats=stats,
            settings=self.settings.as_dict(),
        )


def _rest_to_rest_time(distance: float, acceleration: float, max_speed: float) -> float:
    if distance * acceleration <= max_speed**2:
        return 2.0 * math.sqrt(distance / acceleration)
    return distance / max_speed + max_speed / acceleration


def _as_state(value: object, name: str) -> np.ndarray:
    try:
        state = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise PlanningError(f"{name} must be {STATE_DIM} numbers, got {value!r}") from None
    if state.shape != (STATE_DIM,):
        raise PlanningError(f"{name} must have shape ({STATE_DIM},), got {state.shape}")
    for index in np.flatnonzero(~np.isfinite(state)):
        raise PlanningError(f"{name}[{index}] ({STATE_NAMES[index]}) is {state[index]}")
    return state


@functools.lru_cache(maxsize=8)
def cached_planner(params: PlatformParams, settings: PlannerSettings) -> TrajectoryPlanner:
    """One `TrajectoryPlanner` per (platform, settings), built on first use."""
    return TrajectoryPlanner(params, settings)


def plan_trajectory(
    start_state: Sequence[float] | np.ndarray,
    goal_state: Sequence[float] | np.ndarray,
    params: PlatformParams | None = None,
    settings: PlannerSettings | None = None,
) -> Trajectory:
    """Plan from start to goal (7-vectors) on a platform (default REACSA); see the module."""
    params = params or load_platform()
    return cached_planner(params, settings or PlannerSettings()).plan(start_state, goal_state)
