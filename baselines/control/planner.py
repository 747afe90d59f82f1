"""The paper's trajectory planner (sec. III-A): two-stage direct collocation with IPOPT.

Hermite-Simpson collocation (compressed form, the paper's eq. 4) on ``knots`` knots of
the model of `ff_gym.model` (eq. 3), solved by IPOPT with the exact Hessian through
CasADi's ``nlpsol`` on SX expressions:

1. stage one minimizes the final time t_f (the time-optimal, bang-bang plan, t_f*), with
   a small effort term that scales with t_f (``min_time_regularization``): t_f* is at most
   that fraction above the unregularized optimum, at any limits;
2. stage two fixes t_f = alpha * t_f* and minimizes sum_k u_k R u_k (propellant proxy),
   warm-started from stage one scaled in time (positions kept, velocities / alpha,
   inputs / alpha^2: an exact solution of the slower problem's dynamics).

Bounds (all in `PlannerSettings`, resolved from the platform's parameters when left
None): each valve's thrust in [0, its own thrust] (the platform file's
``thrust_per_valve_n``, scaled by ``thrust_max_n`` / nominal), wheel torque within its
limit, wheel speed in [min, rated] (the wheel is kept spinning one way, as the paper does
to avoid stiction), |xdot|, |ydot| <= max_speed and |thetadot| <= max_yaw_rate (slow,
smooth motion), and the platform's rim inside the floor with a margin. The state bounds
hold at the knots and at the collocation midpoints, so no motion (a turn, a burst of
speed) hides between knots.
A start past the margin (but on the floor) gets the margin as soon as it can reach it:
near the start the position bounds widen to hold the start and the distance it needs to
stop, then shrink back along a path the platform can fly (`_start_relaxation`). Start and
goal are boundary states; the goal must lie within the margin, and its wheel speed is
imposed too unless ``fix_final_wheel_speed`` is off. The goal yaw is taken within pi of
the start yaw (the short way round).

Start and goal are imposed as bounds of the first and last knot, the start's widening as
parameters, the final time of stage two as a fixed variable, so one NLP per (platform,
settings) serves every problem; `TrajectoryPlanner` builds it once and `plan_trajectory`
caches planners.

Each plan's ``solver_stats["timings_s"]`` says where its wall time went (`PLAN_TIMINGS`),
and each stage's ``ipopt_s`` and ``functions_s`` how much of IPOPT's time went to CasADi's
function evaluations; the planner's ``build_timings_s`` splits the NLP's construction.

Every plan returned has been integrated forward independently of the collocation (scipy's
``solve_ivp`` on eq. 3 with the plan's interpolated inputs, from its start): its end lies
within `TrajectoryPlanner.end_tolerance` of the goal and its rim stays on the floor.

A problem that cannot be solved raises a `PlanningError` subclass: `GoalOffFloorError`,
`InfeasibleBoundsError` (a boundary state outside the bounds, or bounds that contradict
each other), `SolverError` (IPOPT did not converge, or its answer fails the defect and
bound checks), `PlanVerificationError` (the forward integration misses the goal or leaves
the floor). An unconverged or unverified result is never returned.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi
import numpy as np
from scipy.integrate import solve_ivp

from baselines.control.trajectory import Trajectory
from ff_gym.geometry import wrap_angle
from ff_gym.model import STATE_DIM, STATE_NAMES, PlatformModel
from ff_gym.params import PlatformParams, load_platform

WHEEL_BAND = (0.25, 0.75)  # the default wheel speed bounds, fractions of rated speed (signed)
DEFECT_TOLERANCE = 1e-6  # largest accepted Hermite-Simpson defect of a returned plan
BOUND_TOLERANCE = 1e-6  # largest accepted bound violation, relative to the bound's scale
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
TIME_GUESS_SCALES = (1.0, 2.0, 0.6, 4.0)  # stage one's t_f guesses, times the physical one
VERIFY_RTOL, VERIFY_ATOL = 1e-8, 1e-9  # the forward check's integration tolerances
VERIFY_SAMPLES = 5  # instants per knot interval at which the forward check sees the floor
FLOOR_TOLERANCE_M = 1e-6  # how far past the floor's edge the forward check lets the rim go
RELAXATION_SIZE = 6  # the floor constraints' parameters, see `_floor_rows`
# Where a plan's wall time goes (s), ``solver_stats["timings_s"]``: the problem's checks,
# bounds and widening; the initial guesses (all of stage one's attempts, and stage two's
# scaled start); IPOPT's calls of each stage (all attempts); the defect and bound checks of
# the answers; the `Trajectory` (clipping, knot derivatives, cost); the forward check;
# ``other`` what is left of ``total`` (Python between them: stats, dicts).
PLAN_TIMINGS = (
    "problem",
    "guesses",
    "stage_one_ipopt",
    "stage_two_ipopt",
    "collocation_checks",
    "trajectory",
    "verification",
    "other",
)
# IPOPT's calls of CasADi's functions, by `solver.stats()`'s ``t_wall_nlp_*``: objective,
# constraints, objective gradient, constraint Jacobian, Lagrangian Hessian.
IPOPT_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


class PlanningError(ValueError):
    """A planning problem that cannot be solved; the message says why."""


class GoalOffFloorError(PlanningError):
    """The start or goal pose puts the platform's rim outside the floor (with margin)."""


class InfeasibleBoundsError(PlanningError):
    """A boundary state violates a bound, or the bounds contradict each other."""


class SolverError(PlanningError):
    """IPOPT did not converge, or its answer fails the collocation checks."""


class PlanVerificationError(PlanningError):
    """The plan's inputs, integrated forward independently of the collocation, miss the
    goal or take the platform's rim off the floor."""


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
    - ``thrust_max_n`` (None: nominal thrust): valve i's thrust bound is
      ``thrust_per_valve_n[i] * thrust_max_n / nominal_thrust_n``
      (`TrajectoryPlanner.valve_thrust_max_n`), by default each valve's own thrust.
    - ``wheel_torque_limit_nm`` (None: the wheel's limit), ``wheel_speed_min_rad_s``,
      ``wheel_speed_max_rad_s`` (None: 25% and 75% of rated: the plan leaves the follower
      a quarter of the wheel's range each way).
    - ``floor_margin_m``: clearance kept between the rim and the floor's edge; the centre
      stays within ``position_bounds_m`` (None: half the floor minus radius and margin).
      A start past them, still on the floor, is brought back within them as soon as the
      platform can (see the module).
    - ``fix_final_wheel_speed``: also impose the goal's wheel speed (default True: the
      wheel ends where the goal says, normally its start speed, so each plan leaves the
      wheel's momentum where it found it; False leaves it free within its bounds).
    - ``min_time_bounds_s``: the range stage one searches for t_f.
    - ``min_time_regularization``: w; stage one minimizes t_f (1 + w E), E the mean over
      knots and inputs of (u_i / u_max_i)^2 (in [0, 1]). Without it the minimum-time
      thruster split is not unique (singular arcs: IPOPT converges slowly to mixed,
      non-bang-bang thrust); with it the split is unique and IPOPT converges faster, and
      since E <= 1, t_f* is at most a factor 1 + w above the unregularized optimum
      (`docs/planner.md` measures both).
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
    min_time_regularization: float = 0.005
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
        for name in ("floor_margin_m", "min_time_regularization"):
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
                self.wheel_speed_min_rad_s, WHEEL_BAND[0] * wheel.rated_speed_rad_s
            ),
            wheel_speed_max_rad_s=_default(
                self.wheel_speed_max_rad_s, WHEEL_BAND[1] * wheel.rated_speed_rad_s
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
                f"in (0, {params.thrusters.nominal_thrust_n}] N (nominal thrust; each valve's "
                "bound is its own thrust times thrust_max_n / nominal)",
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


@dataclass
class _Problem:
    """One planning problem: boundary states, variable bounds, the start's widening of
    the position bounds (`TrajectoryPlanner._start_relaxation`)."""

    start: np.ndarray
    goal: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    relaxation: np.ndarray


def _floor_rows(
    positions: casadi.SX,
    times: casadi.SX,
    relaxation: casadi.SX,
    bounds: tuple[float, float],
) -> casadi.SX:
    """Rows in [-1, 1] exactly when each position (2, P) at its time (1, P) lies in the
    position bounds, widened on one side near the start: per axis, by ``excess`` (signed:
    the side) until ``delay``, then shrinking to nothing over ``duration`` along a
    smoothstep (zero slope at both ends, so a platform at rest can follow it).
    ``relaxation`` is (excess_x, excess_y, delay_x, delay_y, duration_x, duration_y)."""
    rows = []
    for axis, bound in enumerate(bounds):
        excess, delay, duration = relaxation[axis], relaxation[2 + axis], relaxation[4 + axis]
        progress = casadi.fmin(casadi.fmax((times - delay) / duration, 0.0), 1.0)
        widening = excess * (1 - progress**2 * (3 - 2 * progress))
        rows.append((positions[axis, :] - widening / 2) / (bound + casadi.fabs(widening) / 2))
    return casadi.vertcat(*rows)


def _default(value: float | None, fallback: float) -> float:
    return float(fallback) if value is None else float(value)


class TrajectoryPlanner:
    """Builds the collocation NLP once for a platform and settings; `plan` solves it.

    ``plan(start_state, goal_state)`` takes two 7-vectors ``[x, y, theta, xdot, ydot,
    thetadot, omega_rw]`` and returns a `Trajectory`, or raises a `PlanningError`.
    ``valve_thrust_max_n`` (N, (n,)) is each valve's thrust bound.
    """

    def __init__(self, params: PlatformParams, settings: PlannerSettings | None = None):
        self.params = params
        self.model = PlatformModel(params)
        self.settings = (settings or PlannerSettings()).resolved(params)
        thrusters = params.thrusters
        relative = np.array(thrusters.thrust_per_valve_n) / thrusters.nominal_thrust_n
        self.valve_thrust_max_n = self.settings.thrust_max_n * relative
        # One valve's bound (N) where a guess needs one valve's push: the median, which one
        # failed valve does not make zero.
        self._one_valve_n = float(np.median(self.valve_thrust_max_n))
        self._build()

    # ------------------------------------------------------------------ building

    def _build(self) -> None:
        started = time.perf_counter()
        settings, model = self.settings, self.model
        n, m = settings.knots, model.input_dim
        self._n, self._m = n, m
        states = casadi.SX.sym("x", STATE_DIM, n)
        inputs = casadi.SX.sym("u", m, n)
        final_time = casadi.SX.sym("t_f")
        relaxation = casadi.SX.sym("relaxation", RELAXATION_SIZE)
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
        # Positions are bounded by constraint rows at every midpoint and interior knot (the
        # first and last knots are fixed), at these fractions of the final time.
        fractions = np.concatenate([np.arange(n - 1) + 0.5, np.arange(1, n - 1)]) / (n - 1)
        floor_rows = _floor_rows(
            casadi.horzcat(midpoint_states[:2, :], states[:2, 1:-1]),
            final_time * casadi.DM(fractions).T,
            relaxation,
            settings.position_bounds_m,
        )
        rates = midpoint_states[3:, :]  # velocities and wheel speed, bounded like the knots'
        constraints = casadi.vertcat(casadi.vec(defects), casadi.vec(rates), casadi.vec(floor_rows))
        low, high = self._state_box()
        self._defect_count = defects.numel()
        zeros, ones = np.zeros(defects.numel()), np.ones(floor_rows.numel())
        self._constraint_lower = np.concatenate([zeros, np.tile(low[3:], n - 1), -ones])
        self._constraint_upper = np.concatenate([zeros, np.tile(high[3:], n - 1), ones])
        decision = casadi.vertcat(casadi.vec(states), casadi.vec(inputs), final_time)
        weights = casadi.DM([settings.wheel_torque_weight] + [settings.thrust_weight] * (m - 1))
        effort = casadi.sum2(casadi.sum1(weights * inputs**2))
        # u_max of E; a valve without thrust (bound 0, so u = 0) divides by 1 instead.
        thrust_scale = np.where(self.valve_thrust_max_n > 0, self.valve_thrust_max_n, 1.0)
        input_scale = casadi.DM([settings.wheel_torque_limit_nm, *thrust_scale])
        normalized_effort = casadi.sumsqr(inputs / input_scale) / (n * m)
        options = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "ipopt.max_iter": settings.max_iterations,
            "ipopt.tol": 1e-8,
            "ipopt.constr_viol_tol": 1e-9,
            "ipopt.acceptable_constr_viol_tol": 1e-9,
        }
        problem = {
            "x": decision,
            "p": relaxation,
            "f": final_time * (1 + settings.min_time_regularization * normalized_effort),
            "g": constraints,
        }
        expressions = time.perf_counter()
        # Measured on Monte Carlo problems: stage one converges fastest with the monotone
        # barrier update, stage two (warm-started) with the adaptive one.
        self._min_time_solver = casadi.nlpsol(
            "min_time", "ipopt", problem, {**options, "ipopt.mu_strategy": "monotone"}
        )
        problem = {**problem, "f": effort}
        self._min_effort_solver = casadi.nlpsol(
            "min_effort", "ipopt", problem, {**options, "ipopt.mu_strategy": "adaptive"}
        )
        self._constraints = casadi.Function("g", [decision, relaxation], [constraints])
        self._derivatives = casadi.Function("derivatives", [decision], [derivatives])
        self._effort = casadi.Function("effort", [decision], [effort])
        # seconds: the SX expressions, then the two nlpsol (derivatives) and helper functions
        self.build_timings_s = {
            "expressions": expressions - started,
            "solvers": time.perf_counter() - expressions,
        }

    # ------------------------------------------------------------------ solving

    def plan(
        self, start_state: Sequence[float] | np.ndarray, goal_state: Sequence[float] | np.ndarray
    ) -> Trajectory:
        """Two-stage plan from start to goal (7-vectors); raises `PlanningError` subclasses."""
        started = time.perf_counter()
        problem = self._problem(start_state, goal_state)
        posed = time.perf_counter()
        min_time, stats = self._min_time(problem)
        timings = stats["timings_s"]
        timings["problem"] = posed - started
        guessed = time.perf_counter()
        min_time_s = float(min_time[-1])
        target_time_s = self.settings.alpha * min_time_s
        problem.lower[-1] = problem.upper[-1] = target_time_s
        guess = self._time_scaled(min_time, self.settings.alpha)
        timings["guesses"] += time.perf_counter() - guessed
        solution, stage = self._solve(self._min_effort_solver, problem, guess)
        stats["min_effort"] = stage
        timings["stage_two_ipopt"] = stage["ipopt_s"]
        timings["collocation_checks"] += stage["check_s"]
        if not stage["converged"]:
            raise SolverError(
                f"stage two (minimum effort, t_f = {target_time_s:.2f} s) did not converge: "
                f"IPOPT says {stage['status']}"
            )
        trajectory = self._trajectory(solution, problem, min_time_s, stats)
        stats["wall_s"] = time.perf_counter() - started
        _close_timings(timings, stats["wall_s"])
        return trajectory

    def plan_min_time(
        self, start_state: Sequence[float] | np.ndarray, goal_state: Sequence[float] | np.ndarray
    ) -> Trajectory:
        """Stage one alone: the time-optimal (bang-bang) plan (``min_time_s`` and the
        duration are its t_f; ``cost`` is still sum u R u of it)."""
        started = time.perf_counter()
        problem = self._problem(start_state, goal_state)
        posed = time.perf_counter()
        solution, stats = self._min_time(problem)
        stats["timings_s"]["problem"] = posed - started
        trajectory = self._trajectory(solution, problem, float(solution[-1]), stats)
        stats["wall_s"] = time.perf_counter() - started
        _close_timings(stats["timings_s"], stats["wall_s"])
        return trajectory

    def _problem(self, start_state: object, goal_state: object) -> _Problem:
        """Checked start and goal (goal yaw the short way round), the variable bounds and
        the start's widening of the position bounds."""
        start = _as_state(start_state, "start_state")
        goal = _as_state(goal_state, "goal_state")
        goal[2] = start[2] + wrap_angle(goal[2] - start[2])
        lower, upper = self._bounds(start, goal)
        self._check_reachable(start, goal)
        return _Problem(start, goal, lower, upper, self._start_relaxation(start))

    def _check_reachable(self, start: np.ndarray, goal: np.ndarray) -> None:
        """Knots and midpoints within the rate limits move each coordinate by at most
        t_f times its limit (Simpson's rule): refuse a move that needs longer than stage
        one may search."""
        settings = self.settings
        limits = np.array([settings.max_speed_m_s] * 2 + [settings.max_yaw_rate_rad_s])
        needed = np.abs(goal[:3] - start[:3]) / limits
        worst = int(np.argmax(needed))
        if needed[worst] > settings.min_time_bounds_s[1]:
            raise InfeasibleBoundsError(
                f"moving {STATE_NAMES[worst]} by {abs(goal[worst] - start[worst]):.4g} within "
                f"its rate limit {limits[worst]:.4g} takes at least {needed[worst]:.1f} s, past "
                f"min_time_bounds_s = {settings.min_time_bounds_s!r}"
            )

    def _min_time(self, problem: _Problem) -> tuple[np.ndarray, dict[str, Any]]:
        """Stage one, retried from the next final-time guess of `TIME_GUESS_SCALES` while IPOPT
        does not converge."""
        timings = dict.fromkeys(("guesses", "stage_one_ipopt", "collocation_checks"), 0.0)
        stats: dict[str, Any] = {"timings_s": timings}
        start, goal = problem.start, problem.goal
        for attempt, scale in enumerate(TIME_GUESS_SCALES):
            guessed = time.perf_counter()
            guess = self._initial_guess(start, goal, scale * self._time_guess(start, goal))
            timings["guesses"] += time.perf_counter() - guessed
            solution, stage = self._solve(self._min_time_solver, problem, guess)
            timings["stage_one_ipopt"] += stage["ipopt_s"]
            timings["collocation_checks"] += stage["check_s"]
            stats["min_time"] = {**stage, "attempts": attempt + 1}
            if stage["converged"]:
                return solution, stats
        raise SolverError(
            f"stage one (minimum time) did not converge from {len(TIME_GUESS_SCALES)} initial "
            f"guesses: IPOPT says {stats['min_time']['status']}"
        )

    def _solve(
        self, solver: casadi.Function, problem: _Problem, guess: np.ndarray
    ) -> tuple[np.ndarray, dict[str, Any]]:
        started = time.perf_counter()
        result = solver(
            x0=guess,
            lbx=problem.lower,
            ubx=problem.upper,
            lbg=self._constraint_lower,
            ubg=self._constraint_upper,
            p=problem.relaxation,
        )
        solved = time.perf_counter()
        solution = np.asarray(result["x"]).ravel()
        info = solver.stats()
        status = info.get("return_status", "unknown")
        checking = time.perf_counter()
        defect, excess = self._violations(solution, problem)
        checked = time.perf_counter()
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
            "ipopt_s": solved - started,
            "check_s": checked - checking,
            "functions_s": {
                name: float(info.get(f"t_wall_{name}", 0.0)) for name in IPOPT_FUNCTIONS
            },
            "objective": float(result["f"]),
        }
        return solution, stage

    def _violations(self, solution: np.ndarray, problem: _Problem) -> tuple[float, float]:
        """Largest Hermite-Simpson defect, and largest excess over a variable's bound or a
        constraint row's (midpoint states, floor), relative to the bound."""
        if not np.all(np.isfinite(solution)):
            return math.inf, math.inf
        rows = np.asarray(self._constraints(solution, problem.relaxation)).ravel()
        defect = float(np.max(np.abs(rows[: self._defect_count])))
        bounded = slice(self._defect_count, None)
        values = np.concatenate([solution, rows[bounded]])
        lower = np.concatenate([problem.lower, self._constraint_lower[bounded]])
        upper = np.concatenate([problem.upper, self._constraint_upper[bounded]])
        with np.errstate(invalid="ignore"):  # infinite bounds (yaw) give inf - inf
            scale = 1.0 + np.maximum(np.abs(lower), np.abs(upper))
            excess = np.nan_to_num(np.maximum(lower - values, values - upper) / scale)
        return defect, max(float(np.max(excess)), 0.0)

    def _state_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bound of each state (positions: ``position_bounds_m``)."""
        settings = self.settings
        x_reach, y_reach = settings.position_bounds_m
        speed, yaw_rate = settings.max_speed_m_s, settings.max_yaw_rate_rad_s
        high = [x_reach, y_reach, np.inf, speed, speed, yaw_rate, settings.wheel_speed_max_rad_s]
        low = [-value for value in high[:-1]] + [settings.wheel_speed_min_rad_s]
        return np.array(low), np.array(high)

    def _bounds(self, start: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds: the first and last knots fixed to start and goal, the other
        knots' positions left to the floor rows (which may widen near the start)."""
        settings, n, m = self.settings, self._n, self._m
        state_low, state_high = self._state_box()
        self._check_boundary(start, "start", state_low, state_high)
        self._check_boundary(goal, "goal", state_low, state_high)
        state_lower = np.tile(state_low, (n, 1))
        state_upper = np.tile(state_high, (n, 1))
        state_lower[:, :2], state_upper[:, :2] = -np.inf, np.inf
        state_lower[0] = state_upper[0] = start
        final = slice(None) if settings.fix_final_wheel_speed else slice(0, STATE_DIM - 1)
        state_lower[-1, final] = state_upper[-1, final] = goal[final]
        input_low = np.array([-settings.wheel_torque_limit_nm] + [0.0] * (m - 1))
        input_high = np.array([settings.wheel_torque_limit_nm, *self.valve_thrust_max_n])
        lower = np.concatenate(
            [state_lower.ravel(), np.tile(input_low, n), [settings.min_time_bounds_s[0]]]
        )
        upper = np.concatenate(
            [state_upper.ravel(), np.tile(input_high, n), [settings.min_time_bounds_s[1]]]
        )
        return lower, upper

    def _start_relaxation(self, start: np.ndarray) -> np.ndarray:
        """The widening of the position bounds for this start (`_floor_rows`'s
        ``relaxation``). Per axis, the widened bound holds the start and the point where it
        stops if it moves outward (that one no closer to the floor's edge than half the
        margin: a plan may use all the room it is given, and must not graze the edge
        between knots); then the time it needs to stop and the time it needs to get back
        within the bound along the smoothstep from rest. Those use one valve's thrust (the
        median bound) over the mass as the acceleration and keep the speed limit: a return
        the platform can fly whatever its yaw (REACSA, with two co-located valves per
        direction, pushes at least twice as hard in any direction). No widening where start
        and stopping point lie within the bound."""
        settings = self.settings
        acceleration = self._one_valve_n / self.params.body.mass_kg
        floor_reach = np.asarray(self.params.floor.size_m) / 2 - self.params.body.radius_m
        relaxation = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 1.0])
        for axis, bound in enumerate(settings.position_bounds_m):
            side = 1.0 if start[axis] >= 0 else -1.0
            outward_speed = max(side * start[3 + axis], 0.0)
            stop = abs(start[axis]) + outward_speed**2 / (2 * acceleration)
            room = (floor_reach[axis] + bound) / 2
            excess = max(abs(start[axis]), min(stop, room)) - bound
            if excess > 0:
                relaxation[axis] = side * excess
                relaxation[2 + axis] = outward_speed / acceleration
                relaxation[4 + axis] = max(
                    math.sqrt(6 * excess / acceleration), 1.5 * excess / settings.max_speed_m_s
                )
        return relaxation

    def _check_boundary(
        self, state: np.ndarray, which: str, low: np.ndarray, high: np.ndarray
    ) -> None:
        """The goal must lie within the bounds; the start only on the floor (a start past
        the margin gets widened position bounds, `_start_relaxation`)."""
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
        accelerations of two valves at full thrust (the median bound; for yaw, on the mean
        torque arm)."""
        params, settings = self.params, self.settings
        two_valves = 2 * self._one_valve_n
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
        self, solution: np.ndarray, problem: _Problem, min_time_s: float, stats: dict[str, Any]
    ) -> Trajectory:
        """The solution as a `Trajectory`, once its inputs pass `verify`."""
        started = time.perf_counter()
        n, m = self._n, self._m
        states = solution[: n * STATE_DIM].reshape(n, STATE_DIM)
        inputs = solution[n * STATE_DIM : -1].reshape(n, m)
        # The solver may sit a hair outside a bound (within its tolerance): clip inputs.
        input_low = problem.lower[n * STATE_DIM : -1].reshape(n, m)
        input_high = problem.upper[n * STATE_DIM : -1].reshape(n, m)
        inputs = np.clip(inputs, input_low, input_high)
        derivatives = np.asarray(self._derivatives(solution)).T
        trajectory = Trajectory(
            times=np.linspace(0.0, solution[-1], n),
            states=states,
            inputs=inputs,
            state_derivatives=derivatives,
            min_time_s=min_time_s,
            cost=float(self._effort(solution)),
            solver_stats=stats,
            settings=self.settings.as_dict(),
        )
        built = time.perf_counter()
        stats["verification"] = self.verify(trajectory)
        stats["timings_s"]["trajectory"] = built - started
        stats["timings_s"]["verification"] = time.perf_counter() - built
        return trajectory

    def verify(self, trajectory: Trajectory) -> dict[str, float]:
        """Check a plan independently of the collocation: integrate its inputs
        (`Trajectory.input_at`) through eq. 3 with scipy's RK45 from its first state, one
        knot interval at a time (the inputs kink at the knots). Raises
        `PlanVerificationError` if the rim leaves the floor (by more than
        `FLOOR_TOLERANCE_M`, at any of `VERIFY_SAMPLES` instants per interval) or if the
        end misses the plan's final state (the goal) by more than `end_tolerance` in any
        component; returns what it measured."""
        started = time.perf_counter()
        floor_reach = np.asarray(self.params.floor.size_m) / 2 - self.params.body.radius_m
        state, clearance = trajectory.states[0], math.inf
        for t0, t1 in itertools.pairwise(trajectory.times):
            result = solve_ivp(
                lambda t, x: self.model.f(x, trajectory.input_at(t)),
                (t0, t1),
                state,
                rtol=VERIFY_RTOL,
                atol=VERIFY_ATOL,
                first_step=t1 - t0,
                dense_output=True,
            )
            if not result.success:
                raise PlanVerificationError(
                    f"integrating the plan's inputs failed at t = {t0:.2f} s: {result.message}"
                )
            state = result.y[:, -1]
            positions = result.sol(np.linspace(t0, t1, VERIFY_SAMPLES))[:2]
            clearance = min(clearance, float(np.min(floor_reach[:, None] - np.abs(positions))))
        miss = np.abs(state - trajectory.states[-1]) / self.end_tolerance
        checked = {
            "end_position_error_m": float(np.hypot(*(state[:2] - trajectory.states[-1, :2]))),
            "end_error_over_tolerance": float(np.max(miss)),
            "floor_clearance_m": clearance,
            "wall_s": time.perf_counter() - started,
        }
        if not clearance >= -FLOOR_TOLERANCE_M:  # also catches a diverged (nan) integration
            raise PlanVerificationError(
                f"the plan's inputs, integrated forward, take the platform's rim "
                f"{-clearance:.3g} m off the floor (tolerance {FLOOR_TOLERANCE_M:g} m)"
            )
        worst = int(np.argmax(miss))
        if not miss[worst] <= 1.0:
            raise PlanVerificationError(
                f"the plan's inputs, integrated forward, end off the goal: {STATE_NAMES[worst]} "
                f"misses by {miss[worst] * self.end_tolerance[worst]:.3g} (tolerance "
                f"{self.end_tolerance[worst]:.3g}), the position by "
                f"{checked['end_position_error_m']:.3g} m"
            )
        return checked

    @functools.cached_property
    def end_tolerance(self) -> np.ndarray:
        """Largest accepted miss, per state component, of a plan's integrated end: one
        standard deviation of the platform's pose and wheel-speed sensor noise, and for the
        velocities the rate that drifts the pose by that much in one second. A miss the
        platform's own sensors cannot tell from the goal; a sound plan misses by orders of
        magnitude less (`docs/planner.md`)."""
        sensors = self.params.sensors
        position = math.sqrt(sensors.pose_position_variance_m2)
        yaw = math.sqrt(sensors.pose_yaw_variance_rad2)
        wheel = math.sqrt(sensors.wheel_speed_variance_rad2_s2)
        return np.array([position, position, yaw, position, position, yaw, wheel])


def _close_timings(timings: dict[str, float], total_s: float) -> None:
    """`timings` (`PLAN_TIMINGS`) in their order, with ``other`` (the rest of ``total_s``)
    and ``total``."""
    measured = {name: timings.get(name, 0.0) for name in PLAN_TIMINGS[:-1]}
    timings.clear()
    timings.update(measured, other=total_s - sum(measured.values()), total=total_s)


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
