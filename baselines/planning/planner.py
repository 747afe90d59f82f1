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
caches planners. A planner given a table of solved problems (``warm_starts``,
`baselines.planning.warm_start`) starts each stage of a problem the table covers from the
blend of the primal and dual optima of the entries around its start first, and falls back
to that stage's usual start if that does not converge; everything else is the same.

A plan may also pass ``waypoints`` in order before the goal and keep clear of
``obstacles``, keep-out discs (`baselines.planning.course_planning` transcribes such a
course; the problem above is its one-leg case). Each waypoint is a position (x, y; heading
free) or a pose (x, y, yaw), passed at a free time with a free velocity within the rate
bounds: the plan does not stop there. The plan has one leg per stretch between start,
waypoints and goal, each with its own duration; consecutive legs share the knot where the
waypoint is imposed, as bounds. A waypoint's yaw is taken within pi of the yaw imposed
before it, the goal's within pi of the last one. Stage one minimizes the sum over legs of
duration times (1 + w E), E the leg's own, on ``waypoint_min_time_knots`` knots a leg (it
only decides the durations); stage two fixes each leg's duration at alpha times its
stage-one value and minimizes the effort on ``waypoint_knots`` knots a leg, from stage
one's answer slowed down and sampled on that grid, keeping the heading stage one chose at
a position waypoint (the effort hardly depends on it, and IPOPT stalls on so flat a
direction). The start's widening holds in the first leg; the others begin at a waypoint,
within the margin. Each disc (x, y, radius) is kept ``obstacle_margin_m`` from the
platform's rim at every knot and collocation midpoint. Discs enter as parameters, so one
NLP per (settings, legs, disc count) serves every course, built on first use and kept by
the planner (`TrajectoryPlanner.collocations`). Stage one's guesses take the shortest way
round the discs, then that way with each disc it passes on the other side, from each
final-time guess in turn. Waypoints must lie within the floor margin; start, goal and
waypoints must keep the obstacle margin from every disc, and a way round the discs must
join them. The plan says when it passes each waypoint (``Trajectory.waypoint_times_s``).
Without waypoints and discs the problem, its NLP and its answer are the ones above.

Each plan's ``solver_stats["timings_s"]`` says where its wall time went (`PLAN_TIMINGS`),
and each stage's ``ipopt_s`` and ``functions_s`` how much of IPOPT's time went to CasADi's
function evaluations; the planner's ``build_timings_s`` splits the NLP's construction.

Every plan returned has been integrated forward independently of the collocation
(fixed-step RK4 on eq. 3 with the plan's interpolated inputs, from its start, refined
until its error bound cannot change the verdict: `baselines.planning.forward_check`): its end lies
within `TrajectoryPlanner.end_tolerance` of the goal, its rim stays on the floor and off
every disc, and it passes each waypoint within `WAYPOINT_TOLERANCE_M` and
`WAYPOINT_TOLERANCE_RAD` of the plan.

A problem that cannot be solved raises a `PlanningError` subclass: `GoalOffFloorError`
(also a waypoint off the floor), `ObstacleError` (a start, goal or waypoint within the
obstacle margin of a disc, or no way round the discs), `InfeasibleBoundsError` (a
boundary state outside the bounds, or bounds that contradict each other), `SolverError`
(IPOPT did not converge, or its answer fails the defect and bound checks),
`PlanVerificationError` (the forward integration misses the goal or a waypoint, leaves
the floor or touches a disc). A plain `PlanningError` says that an input is malformed. An
unconverged or unverified result is never returned.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import itertools
import math
import signal
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi
import numpy as np

from baselines.planning.course_planning import (
    DISC_SIZE,
    STAGES,
    ClosedCourseError,
    Collocation,
    GuessPath,
    guess_paths,
    initial_guess,
    resample,
    transcribe,
)
from baselines.planning.forward_check import (
    Course,
    ForwardCheckError,
    ForwardIntegrator,
    Tolerances,
    check_plan,
)
from baselines.planning.trajectory import Trajectory
from baselines.planning.warm_start import (
    WarmStart,
    WarmStartKeyError,
    WarmStartTable,
    table_for,
    table_key,
)
from ff_gym.geometry import wrap_angle
from ff_gym.model import STATE_DIM, STATE_NAMES, PlatformModel
from ff_gym.params import PlatformParams, load_platform

# A table's entries around a problem's start with their weights (`WarmStartTable.neighbours`)
Neighbours = list[tuple[float, WarmStart]]
WHEEL_BAND = (0.25, 0.75)  # the default wheel speed bounds, fractions of rated speed (signed)
DEFECT_TOLERANCE = 1e-6  # largest accepted Hermite-Simpson defect of a returned plan
BOUND_TOLERANCE = 1e-6  # largest accepted bound violation, relative to the bound's scale
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
TIME_GUESS_SCALES = (1.0, 2.0, 0.6, 4.0)  # stage one's t_f guesses, times the physical one
FLOOR_TOLERANCE_M = 1e-6  # how far past the floor's edge the forward check lets the rim go
OBSTACLE_TOLERANCE_M = 1e-6  # how far into a disc the forward check lets the rim go
# How far the forward check lets the integrated path pass from the plan at a waypoint:
# three millimetres in position, three milliradians in yaw, about one standard deviation
# of REACSA's pose noise (the end's tolerance there). The open-loop integration drifts from
# the collocation's cubics as a plan goes on, most where the body turns under thrust; a
# sound plan's drift at its waypoints stays well under these, a bang-bang one's
# (`plan_min_time`) too, though less far (benchmarks/course_planning.py reports the
# largest of `plan`'s).
WAYPOINT_TOLERANCE_M = 3e-3
WAYPOINT_TOLERANCE_RAD = 3e-3
# Where a plan's wall time goes (s), ``solver_stats["timings_s"]``: the problem's checks,
# bounds and widening (and building its NLPs, on the first plan of a course's shape); the
# initial guesses (stage one's paths and all its attempts, and stage two's scaled start);
# IPOPT's calls of each stage (all attempts); the defect and bound checks of the answers;
# the `Trajectory` (clipping, knot derivatives, cost); the forward check; ``other`` what
# is left of ``total`` (Python between them: stats, dicts).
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
    """The start, goal or a waypoint puts the platform's rim outside the floor (the goal
    and waypoints: with margin)."""


class ObstacleError(PlanningError):
    """A start, goal or waypoint puts the platform's rim within the obstacle margin of a
    disc (or inside it), or no way round the discs joins two of them."""


class InfeasibleBoundsError(PlanningError):
    """A boundary state violates a bound, or the bounds contradict each other."""


class SolverError(PlanningError):
    """IPOPT did not converge, or its answer fails the collocation checks."""


class PlanVerificationError(PlanningError):
    """The plan's inputs, integrated forward independently of the collocation, miss the
    goal or a waypoint, or take the platform's rim off the floor or into a disc."""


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
    - ``min_time_bounds_s``: the range stage one searches for t_f (with waypoints, for
      each leg's duration).
    - ``min_time_regularization``: w; stage one minimizes t_f (1 + w E), E the mean over
      knots and inputs of (u_i / u_max_i)^2 (in [0, 1]). Without it the minimum-time
      thruster split is not unique (singular arcs: IPOPT converges slowly to mixed,
      non-bang-bang thrust); with it the split is unique and IPOPT converges faster, and
      since E <= 1, t_f* is at most a factor 1 + w above the unregularized optimum
      (`docs/planner.md` measures both). With waypoints: the sum over legs of each leg's
      duration times (1 + w E), E the leg's own, and the same bound.
    - ``max_iterations``: IPOPT's limit per stage.
    - ``waypoint_knots``: knots per leg of a plan through waypoints (a plan without has
      one leg of ``knots``); consecutive legs share a knot. Dense enough for the follower
      and for the forward check on long courses (the integration's drift grows with the
      interval), few enough for a plan in about a second.
    - ``waypoint_min_time_knots``: knots per leg of stage one's NLP through waypoints.
      Stage one only decides the legs' durations: a coarse grid decides them in a
      fraction of the time, its t_f* a little longer than the plan's grid would give;
      stage two then solves on the plan's grid from stage one's answer sampled on it.
    - ``obstacle_margin_m``: clearance kept between the rim and every keep-out disc, at
      the knots and midpoints (default 0.1 m: several times the stack's mean tracking
      error in simulation, and twice the floor margin, since a disc is something to hit,
      another platform or equipment; a lab whose platform tracks worse raises it).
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
    waypoint_knots: int = 30
    waypoint_min_time_knots: int = 8
    obstacle_margin_m: float = 0.1

    def __post_init__(self) -> None:
        if isinstance(self.position_bounds_m, list):
            object.__setattr__(self, "position_bounds_m", tuple(self.position_bounds_m))
        if isinstance(self.min_time_bounds_s, list):
            object.__setattr__(self, "min_time_bounds_s", tuple(self.min_time_bounds_s))
        for name in ("knots", "waypoint_knots", "waypoint_min_time_knots"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 3):
                raise InfeasibleBoundsError(f"{name} must be an integer >= 3, got {value!r}")
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise InfeasibleBoundsError(f"max_iterations must be >= 1, got {self.max_iterations!r}")
        if not (math.isfinite(self.alpha) and self.alpha >= 1.0):
            raise InfeasibleBoundsError(f"alpha must be >= 1, got {self.alpha!r}")
        for name in ("thrust_weight", "wheel_torque_weight", "max_speed_m_s", "max_yaw_rate_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InfeasibleBoundsError(f"{name} must be finite and > 0, got {value!r}")
        for name in ("floor_margin_m", "obstacle_margin_m", "min_time_regularization"):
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
class _Grid:
    """A problem on one NLP: the NLP and its variable bounds."""

    collocation: Collocation
    lower: np.ndarray
    upper: np.ndarray


@dataclass
class _Problem:
    """One planning problem: boundary states, the course (start, waypoints, goal: x, y,
    yaw, nan where free), the discs as given (x, y, radius), the NLP parameters (the
    start's widening, `TrajectoryPlanner._start_relaxation`, then each disc's centre and
    keep-out radius), and the problem on stage one's NLP and on the plan's (stage two's;
    the same where they share their grid)."""

    start: np.ndarray
    goal: np.ndarray
    course: np.ndarray
    obstacles: np.ndarray
    parameters: np.ndarray
    min_time: _Grid
    plan: _Grid


def _default(value: float | None, fallback: float) -> float:
    return float(fallback) if value is None else float(value)


class TrajectoryPlanner:
    """Builds the collocation NLP once for a platform and settings; `plan` solves it.

    ``plan(start_state, goal_state, waypoints, obstacles)`` takes two 7-vectors ``[x, y,
    theta, xdot, ydot, thetadot, omega_rw]``, optional waypoints ((m, 2) positions or
    (m, 3) poses, m >= 1) and keep-out discs ((k, 3): x, y, radius, k >= 1), and returns a
    `Trajectory`, or raises a `PlanningError`. ``valve_thrust_max_n`` (N, (n,)) is each
    valve's thrust bound. The NLP of a plan without waypoints and discs is built here,
    the others on first use (`collocations`) or ahead of it (`prepare`).
    ``replan(previous, elapsed_s, state)`` re-solves stage two from where the platform is
    to ``previous``'s goal and arrival time. ``ipopt_options`` go over the planner's own
    (`baselines.planning.course_planning.IPOPT_OPTIONS`, and each stage's). With
    ``warm_starts``, a `WarmStartTable` built for this platform, settings and IPOPT
    options (else `WarmStartKeyError`), each stage of a problem the table covers starts
    from the blend of the entries around its start first (`baselines.planning.warm_start`);
    without, every plan is the same as without the argument.
    """

    def __init__(
        self,
        params: PlatformParams,
        settings: PlannerSettings | None = None,
        ipopt_options: Mapping[str, Any] | None = None,
        warm_starts: WarmStartTable | None = None,
    ):
        self.params = params
        self.ipopt_options = dict(ipopt_options or {})
        self.model = PlatformModel(params)
        self.settings = (settings or PlannerSettings()).resolved(params)
        thrusters = params.thrusters
        relative = np.array(thrusters.thrust_per_valve_n) / thrusters.nominal_thrust_n
        self.valve_thrust_max_n = self.settings.thrust_max_n * relative
        # One valve's bound (N) where a guess needs one valve's push: the median, which one
        # failed valve does not make zero.
        self._one_valve_n = float(np.median(self.valve_thrust_max_n))
        self._collocations: dict[tuple[int, int, int], Collocation] = {}
        self.warm_starts = warm_starts
        # The key hashes only the platform, the settings and the IPOPT options: a table of
        # another key is refused before any NLP or solver is built.
        if warm_starts is not None:
            table = warm_starts
            if table.key != table_key(self, table.goal, table.grid, table.x.dtype):
                raise WarmStartKeyError(
                    f"warm-start table {table.file_name} was built for another platform, "
                    "settings, IPOPT options or storage than this planner's"
                )
        single = self._collocation(1, 0, self.settings.knots)
        for stage in STAGES:
            single.solver(stage)
        if warm_starts is not None:
            single.solver("min_time", warm=True)
            single.solver("min_effort", warm=True)
        self._integrator.prepare(single.knots, single.input_dim)
        self.build_timings_s = single.build_timings_s

    def collocations(self, waypoints: int, obstacles: int) -> tuple[Collocation, Collocation]:
        """Stage one's NLP and the plan's (stage two's) for plans through this many
        waypoints around this many discs, built on first use and kept (waypoints of either
        kind share them): without waypoints both are one, of ``knots``; with waypoints,
        of ``waypoint_min_time_knots`` and ``waypoint_knots`` per leg. Their solvers are
        built on a stage's first use (`Collocation.solver`), or all at once by `prepare`."""
        settings, legs = self.settings, waypoints + 1
        if not waypoints:
            both = self._collocation(legs, obstacles, settings.knots)
            return both, both
        return (
            self._collocation(legs, obstacles, settings.waypoint_min_time_knots),
            self._collocation(legs, obstacles, settings.waypoint_knots),
        )

    def prepare(self, waypoints: int, obstacles: int) -> float:
        """Build now what plans through this many waypoints around this many discs need
        (`collocations`, and their stages' solvers); returns the seconds it took."""
        started = time.perf_counter()
        first, second = self.collocations(waypoints, obstacles)
        first.solver("min_time")
        second.solver("min_effort")
        self._integrator.prepare(second.knots, second.input_dim)
        return time.perf_counter() - started

    def _collocation(self, legs: int, discs: int, leg_knots: int) -> Collocation:
        key = (legs, discs, leg_knots)
        if key not in self._collocations:
            self._collocations[key] = transcribe(
                self.model,
                self.settings,
                self.valve_thrust_max_n,
                self._state_box(),
                legs=legs,
                leg_knots=leg_knots,
                discs=discs,
                ipopt_options=self.ipopt_options,
            )
        return self._collocations[key]

    # ------------------------------------------------------------------ solving

    def plan(
        self,
        start_state: Sequence[float] | np.ndarray,
        goal_state: Sequence[float] | np.ndarray,
        waypoints: Sequence[Sequence[float]] | np.ndarray | None = None,
        obstacles: Sequence[Sequence[float]] | np.ndarray | None = None,
    ) -> Trajectory:
        """Two-stage plan from start to goal (7-vectors), through the waypoints in order
        and clear of the discs; raises `PlanningError` subclasses."""
        started = time.perf_counter()
        problem = self._problem(start_state, goal_state, waypoints, obstacles)
        posed = time.perf_counter()
        warm = self._warm_start(problem)
        min_time, _, stats = self._min_time(problem, problem.min_time, warm)
        timings = stats["timings_s"]
        timings["problem"] = posed - started
        min_time_s = float(min_time[-problem.min_time.collocation.legs :].sum())
        solution, stage, _ = self._min_effort(problem, min_time, timings, warm)
        stats["min_effort"] = stage
        if not stage["converged"]:
            raise SolverError(
                f"stage two (minimum effort, t_f = {self.settings.alpha * min_time_s:.2f} s) "
                f"did not converge: IPOPT says {stage['status']}"
            )
        grid = problem.plan
        trajectory = self._trajectory(solution, problem, grid, min_time_s, stats)
        stats["wall_s"] = time.perf_counter() - started
        _close_timings(timings, stats["wall_s"])
        return trajectory

    def _min_effort(
        self,
        problem: _Problem,
        min_time: np.ndarray,
        timings: dict[str, float],
        warm: Neighbours | None = None,
    ) -> tuple[np.ndarray, dict[str, Any], tuple[np.ndarray, np.ndarray]]:
        """Stage two of `problem` after stage one's answer `min_time`: each leg's duration
        fixed at alpha times stage one's, from stage one's answer scaled in time (and
        resampled onto the plan's grid); its solution and stats. With `warm` (a table's
        entries around the start, `_warm_start`) first from their stage-two optima, each
        scaled in time to this problem's duration and moved onto its start, blended by
        their weights (`_blended`), with the warm solver; if that does not converge,
        from stage one's answer as without. Returns the solution, its stats and its
        multipliers (bounds, rows); the stats say in ``warm_start`` what was tried and
        how it went (None: nothing was). Adds its parts to `timings`."""
        guessed = time.perf_counter()
        first, grid = problem.min_time.collocation, problem.plan
        legs = first.legs
        target_s = self.settings.alpha * min_time[-legs:]
        grid.lower[-legs:] = grid.upper[-legs:] = target_s
        guess = self._time_scaled(min_time, self.settings.alpha, first)
        if grid.collocation is not first:
            guess = resample(guess, first, grid.collocation)
        # The effort hardly depends on the heading (the thrust pattern turns with the body
        # at equal cost): left free at a waypoint, it is a flat direction IPOPT stalls on.
        free = grid.collocation.boundaries[1:-1][np.isnan(problem.course[1:-1, 2])]
        headings = free * STATE_DIM + 2
        grid.lower[headings] = grid.upper[headings] = guess[headings]
        timings["guesses"] += time.perf_counter() - guessed
        tried = None
        ipopt_s = check_s = 0.0
        if warm and grid.collocation is first and all(e.effort is not None for _, e in warm):
            guessed = time.perf_counter()
            duration_s = float(target_s[0])
            warm_guess, warm_duals = self._blended(
                [
                    (weight, entry.pose, self._time_scaled(x, duration_s / x[-1], first), lam)
                    for weight, entry in warm
                    for x, *lam in [entry.effort]
                ],
                problem.start,
                first,
            )
            warm_guess[-1] = duration_s
            timings["guesses"] += time.perf_counter() - guessed
            solution, stage, duals = self._solve(
                grid.collocation.solver("min_effort", warm=True),
                grid,
                problem.parameters,
                warm_guess,
                warm_duals,
            )
            ipopt_s, check_s = stage["ipopt_s"], stage["check_s"]
            tried = _tried(warm, stage)
        if tried is None or not tried["converged"]:
            solution, stage, duals = self._solve(
                grid.collocation.solver("min_effort"), grid, problem.parameters, guess
            )
            ipopt_s, check_s = ipopt_s + stage["ipopt_s"], check_s + stage["check_s"]
        timings["stage_two_ipopt"] = ipopt_s
        timings["collocation_checks"] += check_s
        return solution, {**stage, "warm_start": tried}, duals

    def replan(
        self,
        previous: Trajectory,
        elapsed_s: float,
        state: Sequence[float] | np.ndarray,
        obstacles: Sequence[Sequence[float]] | np.ndarray | None = None,
        goal_state: Sequence[float] | np.ndarray | None = None,
    ) -> Trajectory:
        """A plan from ``state`` (7,), where the platform is ``elapsed_s`` s into
        ``previous``, to ``previous``'s goal (or ``goal_state``, a goal that moved: its yaw
        unwrapped onto the branch of ``previous``'s), arriving when ``previous`` does: stage two
        alone (minimum effort) over the remaining ``previous.duration_s - elapsed_s`` s on
        ``knots`` knots, started from ``previous`` shifted in time (its state and input at
        each new knot's time, ``state`` at the first). ``previous`` must be a plan without
        waypoints; ``obstacles`` are the discs it keeps clear of. The result's times start
        at 0 (now), its yaws lie on ``previous``'s branch (the measured yaw unwrapped onto
        it, so a turn of more than pi still to go keeps its way round), its ``min_time_s``
        is ``previous``'s, and it passes the same checks as a plan. Raises `PlanningError`
        subclasses: an ``elapsed_s`` outside the plan, or a remaining time in which the
        start cannot reach the goal (`SolverError`)."""
        started = time.perf_counter()
        if previous.waypoint_times_s:
            raise PlanningError("replan takes a plan without waypoints")
        remaining_s = previous.duration_s - float(elapsed_s)
        if not (math.isfinite(remaining_s) and elapsed_s >= 0.0 and remaining_s > 0.0):
            raise PlanningError(
                f"elapsed_s must lie in [0, {previous.duration_s:.3f}) s (the previous plan's "
                f"duration), got {elapsed_s!r}"
            )
        # The measured yaw on the plan's branch, and the plan's goal as it is: the turn
        # still to go may exceed pi (a platform lagging on a long turn keeps its way round).
        start = _as_state(state, "state")
        planned_yaw = previous.state_at(float(elapsed_s))[2]
        start[2] = planned_yaw + wrap_angle(start[2] - planned_yaw)
        goal = previous.states[-1]
        if goal_state is not None:
            goal = _as_state(goal_state, "goal_state")
            goal[2] = previous.states[-1, 2] + wrap_angle(goal[2] - previous.states[-1, 2])
        problem = self._problem(start, goal, None, obstacles, goal_yaw_as_given=True)
        grid = problem.plan
        collocation = grid.collocation
        grid.lower[-1] = grid.upper[-1] = remaining_s
        times = float(elapsed_s) + np.linspace(0.0, remaining_s, collocation.knots)
        states, inputs = previous.sample(times)
        states[0] = problem.start
        guess = np.concatenate([states.ravel(), inputs.ravel(), [remaining_s]])
        guessed = time.perf_counter()
        solution, stage, _ = self._solve(
            collocation.solver("min_effort"), grid, problem.parameters, guess
        )
        timings = {"problem": guessed - started, "stage_two_ipopt": stage["ipopt_s"]}
        timings["collocation_checks"] = stage["check_s"]
        stats: dict[str, Any] = {"min_effort": stage, "timings_s": timings}
        if not stage["converged"]:
            raise SolverError(
                f"replanning (minimum effort over the remaining {remaining_s:.2f} s) did not "
                f"converge: IPOPT says {stage['status']}"
            )
        trajectory = self._trajectory(solution, problem, grid, previous.min_time_s, stats)
        stats["wall_s"] = time.perf_counter() - started
        _close_timings(timings, stats["wall_s"])
        return trajectory

    def plan_min_time(
        self,
        start_state: Sequence[float] | np.ndarray,
        goal_state: Sequence[float] | np.ndarray,
        waypoints: Sequence[Sequence[float]] | np.ndarray | None = None,
        obstacles: Sequence[Sequence[float]] | np.ndarray | None = None,
    ) -> Trajectory:
        """Stage one alone: the time-optimal (bang-bang) plan, on the plan's grid
        (``min_time_s`` and the duration are its t_f; ``cost`` is still sum u R u of
        it)."""
        started = time.perf_counter()
        problem = self._problem(start_state, goal_state, waypoints, obstacles)
        posed = time.perf_counter()
        grid = problem.plan
        solution, _, stats = self._min_time(problem, grid, self._warm_start(problem))
        stats["timings_s"]["problem"] = posed - started
        min_time_s = float(solution[-grid.collocation.legs :].sum())
        trajectory = self._trajectory(solution, problem, grid, min_time_s, stats)
        stats["wall_s"] = time.perf_counter() - started
        _close_timings(stats["timings_s"], stats["wall_s"])
        return trajectory

    def _problem(
        self,
        start_state: object,
        goal_state: object,
        waypoints: object,
        obstacles: object,
        goal_yaw_as_given: bool = False,
    ) -> _Problem:
        """Checked start, goal, waypoints and discs (each yaw the short way round from the
        one imposed before it, the goal's too unless `goal_yaw_as_given`), the NLPs with
        their variable bounds, the parameters."""
        start = _as_state(start_state, "start_state")
        goal = _as_state(goal_state, "goal_state")
        points = _as_waypoints(waypoints)
        discs = _as_obstacles(obstacles)
        heading = start[2]
        for point in points:
            if np.isfinite(point[2]):
                point[2] = heading = heading + wrap_angle(point[2] - heading)
        if not goal_yaw_as_given:
            goal[2] = heading + wrap_angle(goal[2] - heading)
        course = np.vstack([start[:3], points, goal[:3]])
        state_low, state_high = self._state_box()
        self._check_boundary(start, "start", state_low, state_high)
        self._check_boundary(goal, "goal", state_low, state_high)
        for index, point in enumerate(points):
            self._check_on_floor(point, f"waypoint {index}")
        self._check_clear(course, discs)
        self._check_reachable(course)
        first, second = self.collocations(len(points), len(discs))
        plan = _Grid(second, *self._bounds(start, goal, points, second))
        min_time = (
            plan if first is second else _Grid(first, *self._bounds(start, goal, points, first))
        )
        parameters = np.concatenate([self._start_relaxation(start), self._keep_out(discs).ravel()])
        return _Problem(start, goal, course, discs, parameters, min_time, plan)

    def _keep_out(self, obstacles: np.ndarray) -> np.ndarray:
        """Discs (k, 3) as the NLP takes them: centre, and the keep-out radius of the
        platform's centre (the disc's radius plus the platform's plus the margin)."""
        keep_out = obstacles.copy()
        keep_out[:, 2] += self.params.body.radius_m + self.settings.obstacle_margin_m
        return keep_out

    def _check_clear(self, course: np.ndarray, obstacles: np.ndarray) -> None:
        """Start, waypoints and goal must keep the obstacle margin from every disc."""
        keep_out = self._keep_out(obstacles)
        for index, point in enumerate(course):
            for disc, (cx, cy, radius) in enumerate(keep_out):
                distance = math.hypot(point[0] - cx, point[1] - cy)
                if distance < radius:
                    raise ObstacleError(
                        f"{_course_label(index, len(course))} at ({point[0]:.3f}, "
                        f"{point[1]:.3f}) m is {distance:.3f} m from the centre of obstacle "
                        f"{disc} (disc at ({cx:.3f}, {cy:.3f}) m, radius "
                        f"{obstacles[disc, 2]:.3f} m): the platform (radius "
                        f"{self.params.body.radius_m} m) must keep obstacle_margin_m = "
                        f"{self.settings.obstacle_margin_m} m from it, {radius:.3f} m "
                        "between centres"
                    )

    def _check_reachable(self, course: np.ndarray) -> None:
        """Knots and midpoints within the rate limits move each coordinate by at most a
        leg's duration times its limit (Simpson's rule): refuse a move between imposed
        values (x, y at every course point, yaw where imposed) that needs longer than
        stage one may search over the legs between them."""
        settings = self.settings
        limits = np.array([settings.max_speed_m_s] * 2 + [settings.max_yaw_rate_rad_s])
        legs = len(course) - 1
        worst = (0.0, 0, 0, 0)  # needed over allowed, coordinate, from, to
        for index in range(3):
            imposed = np.flatnonzero(np.isfinite(course[:, index]))
            for first, last in itertools.pairwise(imposed):
                needed = abs(course[last, index] - course[first, index]) / limits[index]
                allowed = (last - first) * settings.min_time_bounds_s[1]
                worst = max(worst, (needed / allowed, index, first, last))
        ratio, index, first, last = worst
        if ratio > 1.0:
            move = abs(course[last, index] - course[first, index])
            where = (
                ""
                if legs == 1
                else f" from the {_course_label(first, legs + 1)} to the "
                f"{_course_label(last, legs + 1)}"
            )
            per_leg = "" if legs == 1 else f" per leg, over {last - first} leg(s)"
            raise InfeasibleBoundsError(
                f"moving {STATE_NAMES[index]} by {move:.4g}{where} within its rate limit "
                f"{limits[index]:.4g} takes at least {move / limits[index]:.1f} s, past "
                f"min_time_bounds_s = {settings.min_time_bounds_s!r}{per_leg}"
            )

    def optimum(
        self, start_state: Sequence[float] | np.ndarray, goal_state: Sequence[float] | np.ndarray
    ) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]] | None:
        """Both stages' optima from start to goal (7-vectors, no waypoints or discs), as a
        plan without a table finds them (its own guesses, never a table's): per stage the
        decision vector and the multipliers of bounds and constraint rows; None if a
        stage does not converge (`baselines.planning.warm_start.build_table` tabulates
        these)."""
        problem = self._problem(start_state, goal_state, None, None)
        try:
            min_time, duals, stats = self._min_time(problem, problem.min_time, None)
        except SolverError:
            return None
        effort, stage, effort_duals = self._min_effort(problem, min_time, stats["timings_s"])
        if not stage["converged"]:
            return None
        return (min_time, *duals), (effort, *effort_duals)

    def _warm_start(self, problem: _Problem) -> Neighbours | None:
        """The table's entries around the start of `problem`, with their weights
        (`WarmStartTable.neighbours`): only for one without waypoints and discs; None
        where there are none."""
        if self.warm_starts is None or len(problem.course) > 2 or len(problem.obstacles):
            return None
        return self.warm_starts.neighbours(problem.start, problem.goal) or None

    def _min_time(
        self, problem: _Problem, grid: _Grid, warm: Neighbours | None
    ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray], dict[str, Any]]:
        """Stage one: its solution, multipliers (bounds, rows) and stats. First from
        `warm` (a table's entries around the start, `_warm_start`: their optima moved
        onto the start and blended by their weights, `_blended`) with the warm solver,
        if there are any; then, while IPOPT does not converge, from each final-time guess
        of `TIME_GUESS_SCALES`, each path of `guess_paths` (one without discs). The stats
        say in ``min_time["warm_start"]`` what was tried and how it went (None: nothing
        was)."""
        timings = dict.fromkeys(("guesses", "stage_one_ipopt", "collocation_checks"), 0.0)
        stats: dict[str, Any] = {"timings_s": timings}
        tried = None
        if warm:
            guessed = time.perf_counter()
            guess, starting = self._blended(
                [
                    (weight, entry.pose, entry.x, (entry.lam_x, entry.lam_g))
                    for weight, entry in warm
                ],
                problem.start,
                grid.collocation,
            )
            timings["guesses"] += time.perf_counter() - guessed
            solution, stage, duals = self._solve(
                grid.collocation.solver("min_time", warm=True),
                grid,
                problem.parameters,
                guess,
                starting,
            )
            timings["stage_one_ipopt"] += stage["ipopt_s"]
            timings["collocation_checks"] += stage["check_s"]
            tried = _tried(warm, stage)
            if stage["converged"]:
                stats["min_time"] = {**stage, "attempts": 1, "warm_start": tried}
                return solution, duals, stats
        guessed = time.perf_counter()
        box = np.array(self.settings.position_bounds_m)
        try:
            paths = guess_paths(problem.course, self._keep_out(problem.obstacles), box)
        except ClosedCourseError as closed:
            stretch = closed.args[0]
            raise ObstacleError(
                f"no way from the {_course_label(stretch, len(problem.course))} to the "
                f"{_course_label(stretch + 1, len(problem.course))} keeps obstacle_margin_m = "
                f"{self.settings.obstacle_margin_m} m from every disc within the position "
                f"bounds +-{box[0]:.3f}, +-{box[1]:.3f} m"
            ) from None
        timings["guesses"] += time.perf_counter() - guessed
        attempts = [(path, scale) for scale in TIME_GUESS_SCALES for path in paths]
        for attempt, (path, scale) in enumerate(attempts, start=1 + (tried is not None)):
            guessed = time.perf_counter()
            durations = [
                scale * self._time_guess(path.leg(leg)) for leg in range(grid.collocation.legs)
            ]
            guess = self._initial_guess(grid.collocation, problem, path, durations)
            timings["guesses"] += time.perf_counter() - guessed
            solution, stage, duals = self._solve(
                grid.collocation.solver("min_time"), grid, problem.parameters, guess
            )
            timings["stage_one_ipopt"] += stage["ipopt_s"]
            timings["collocation_checks"] += stage["check_s"]
            stats["min_time"] = {**stage, "attempts": attempt, "warm_start": tried}
            if stage["converged"]:
                return solution, duals, stats
        raise SolverError(
            f"stage one (minimum time) did not converge from "
            f"{len(attempts) + (tried is not None)} initial guesses: IPOPT says "
            f"{stats['min_time']['status']}"
        )

    def _solve(
        self,
        solver: casadi.Function,
        grid: _Grid,
        parameters: np.ndarray,
        guess: np.ndarray,
        duals: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any], tuple[np.ndarray, np.ndarray]]:
        """IPOPT from `guess` (and multipliers `duals`: bounds, rows, for a warm solver):
        the solution, its stats (converged: IPOPT says so and the answer passes the
        defect and bound checks) and its multipliers."""
        started = time.perf_counter()
        collocation = grid.collocation
        starting = {} if duals is None else {"lam_x0": duals[0], "lam_g0": duals[1]}
        with signals_raised_after():
            result = solver(
                x0=guess,
                **starting,
                lbx=grid.lower,
                ubx=grid.upper,
                lbg=collocation.constraint_lower,
                ubg=collocation.constraint_upper,
                p=parameters,
            )
        solved = time.perf_counter()
        solution = np.asarray(result["x"]).ravel()
        multipliers = (np.asarray(result["lam_x"]).ravel(), np.asarray(result["lam_g"]).ravel())
        info = solver.stats()
        status = info.get("return_status", "unknown")
        checking = time.perf_counter()
        defect, excess = self._violations(solution, grid, parameters)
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
        return solution, stage, multipliers

    def _violations(
        self, solution: np.ndarray, grid: _Grid, parameters: np.ndarray
    ) -> tuple[float, float]:
        """Largest Hermite-Simpson defect, and largest excess over a variable's bound or a
        constraint row's (midpoint states, floor, discs), relative to the bound's finite
        side."""
        if not np.all(np.isfinite(solution)):
            return math.inf, math.inf
        collocation = grid.collocation
        rows = np.asarray(collocation.constraints(solution, parameters)).ravel()
        defect = float(np.max(np.abs(rows[: collocation.defect_count])))
        bounded = slice(collocation.defect_count, None)
        values = np.concatenate([solution, rows[bounded]])
        lower = np.concatenate([grid.lower, collocation.constraint_lower[bounded]])
        upper = np.concatenate([grid.upper, collocation.constraint_upper[bounded]])
        scale = 1.0 + np.maximum(
            np.abs(np.where(np.isfinite(lower), lower, 0.0)),
            np.abs(np.where(np.isfinite(upper), upper, 0.0)),
        )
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

    def _bounds(
        self, start: np.ndarray, goal: np.ndarray, points: np.ndarray, collocation: Collocation
    ) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds: the first and last knots fixed to start and goal, each
        waypoint's knot to its position (and yaw, if given), the other knots' positions
        left to the floor rows (which may widen near the start)."""
        settings, n, m = self.settings, collocation.knots, collocation.input_dim
        state_low, state_high = self._state_box()
        state_lower = np.tile(state_low, (n, 1))
        state_upper = np.tile(state_high, (n, 1))
        state_lower[:, :2], state_upper[:, :2] = -np.inf, np.inf
        state_lower[0] = state_upper[0] = start
        final = slice(None) if settings.fix_final_wheel_speed else slice(0, STATE_DIM - 1)
        state_lower[-1, final] = state_upper[-1, final] = goal[final]
        knots, imposed = collocation.boundaries[1:-1], np.isfinite(points)
        state_lower[knots, :3] = np.where(imposed, points, state_lower[knots, :3])
        state_upper[knots, :3] = np.where(imposed, points, state_upper[knots, :3])
        input_low = np.array([-settings.wheel_torque_limit_nm] + [0.0] * (m - 1))
        input_high = np.array([settings.wheel_torque_limit_nm, *self.valve_thrust_max_n])
        legs = collocation.legs
        lower = np.concatenate(
            [state_lower.ravel(), np.tile(input_low, n), [settings.min_time_bounds_s[0]] * legs]
        )
        upper = np.concatenate(
            [state_upper.ravel(), np.tile(input_high, n), [settings.min_time_bounds_s[1]] * legs]
        )
        return lower, upper

    def _start_relaxation(self, start: np.ndarray) -> np.ndarray:
        """The widening of the position bounds for this start (the floor rows' ``relaxation``,
        `baselines.planning.course_planning`). Per axis, the widened bound holds the start
        and the point where it stops if it moves outward (that one no closer to the floor's
        edge than half the margin: a plan may use all the room it is given, and must not
        graze the edge between knots); then the time it needs to stop and the time it needs
        to get back within the bound along the smoothstep from rest. Those use one valve's
        thrust (the median bound) over the mass as the acceleration and keep the speed
        limit: a return the platform can fly whatever its yaw (REACSA, with two co-located
        valves per direction, pushes at least twice as hard in any direction). No widening
        where start and stopping point lie within the bound."""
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
        self._check_on_floor(state, which)
        for index in range(3, STATE_DIM):
            if which == "goal" and index == 6 and not self.settings.fix_final_wheel_speed:
                continue
            if not low[index] <= state[index] <= high[index]:
                raise InfeasibleBoundsError(
                    f"{which} {STATE_NAMES[index]} = {state[index]:.4g} is outside its bounds "
                    f"[{low[index]:.4g}, {high[index]:.4g}]"
                )

    def _check_on_floor(self, point: np.ndarray, which: str) -> None:
        """The goal and waypoints (``waypoint i``) must lie within the position bounds;
        the start only on the floor."""
        floor_reach = np.asarray(self.params.floor.size_m) / 2 - self.params.body.radius_m
        kind = which.split()[0]
        for index in (0, 1):
            reach = (
                floor_reach[index] if kind == "start" else self.settings.position_bounds_m[index]
            )
            if not -reach <= point[index] <= reach:
                raise GoalOffFloorError(
                    f"{which} {STATE_NAMES[index]} = {point[index]:.3f} m is off the floor: "
                    f"the {kind} must lie within +-{reach:.3f} m ("
                    + (
                        f"half the floor minus the radius {self.params.body.radius_m} m)"
                        if kind == "start"
                        else "the planner's position bounds, margin "
                        f"{self.settings.floor_margin_m} m)"
                    )
                )

    def _time_guess(self, path: GuessPath) -> float:
        """A physically sensible t_f: accelerate, cruise at the speed limit, brake, over the
        path's length and its turns; the accelerations of two valves at full thrust (the
        median bound; for yaw, on the mean torque arm)."""
        params, settings = self.params, self.settings
        two_valves = 2 * self._one_valve_n
        arm_m = float(np.mean(np.abs(self.model.thruster_torque_arms_m)))
        linear = _rest_to_rest_time(
            path.length_m, two_valves / params.body.mass_kg, settings.max_speed_m_s
        )
        angular = _rest_to_rest_time(
            path.turn_rad,
            two_valves * arm_m / params.body.yaw_inertia_kg_m2,
            settings.max_yaw_rate_rad_s,
        )
        return 1.2 * max(linear, angular, 1.0)

    def _initial_guess(
        self, collocation: Collocation, problem: _Problem, path: GuessPath, durations: list[float]
    ) -> np.ndarray:
        """Stage one's start on `collocation`: `path` flown leg by leg along smoothsteps
        over `durations`, zero inputs (`initial_guess`)."""
        settings = self.settings
        return initial_guess(
            collocation,
            path,
            durations,
            problem.start[6],
            (settings.max_speed_m_s, settings.max_yaw_rate_rad_s),
            settings.min_time_bounds_s,
        )

    def _blended(
        self,
        entries: Sequence[tuple[float, Sequence[float], np.ndarray, Sequence[np.ndarray]]],
        start: np.ndarray,
        collocation: Collocation,
    ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """A warm start from table entries, each (weight, the pose it was solved from, its
        decision vector, its multipliers of bounds and rows): each decision vector moved
        onto `start` (`_moved`), then the vectors and the multipliers averaged with the
        weights. Measured on the goal task: the blend of the entries around a start took
        fewer iterations than the nearest entry alone, in either stage."""
        guess = sum(
            weight * self._moved(x, pose, start, collocation) for weight, pose, x, _ in entries
        )
        duals = tuple(sum(weight * lam[part] for weight, _, _, lam in entries) for part in (0, 1))
        return guess, duals

    def _moved(
        self,
        solution: np.ndarray,
        pose: Sequence[float],
        start: np.ndarray,
        collocation: Collocation,
    ) -> np.ndarray:
        """A decision vector solved from `pose` (at rest) moved onto `start`: its poses by
        the start's offset from `pose`, fading linearly over the knots to none at the
        goal, and the velocities between by that fade's rate (the ends stay at rest); its
        wheel speeds, where the start's differs from the vector's, by that difference,
        fading alike. Measured on the goal task: fewer iterations in the tail than the
        entry as it is."""
        n = collocation.knots
        guess = solution.copy()
        states = guess[: n * STATE_DIM].reshape(n, STATE_DIM)
        offset = start[:3] - np.asarray(pose)
        fade = np.linspace(1.0, 0.0, n)
        states[:, :3] += fade[:, None] * offset
        states[1:-1, 3:6] -= offset / guess[-1]
        # a measured start's wheel speed, within the table's tolerance of the entry's
        wheel_offset = start[6] - states[0, 6]
        if wheel_offset:
            states[:, 6] += fade * wheel_offset
        return guess

    def _time_scaled(
        self, solution: np.ndarray, alpha: float, collocation: Collocation
    ) -> np.ndarray:
        """The solution slowed down by alpha: still satisfies the dynamics exactly."""
        n, m, legs = collocation.knots, collocation.input_dim, collocation.legs
        states = solution[: n * STATE_DIM].reshape(n, STATE_DIM).copy()
        inputs = solution[n * STATE_DIM : -legs].reshape(n, m) / alpha**2
        states[:, 3:6] /= alpha
        states[:, 6] = states[0, 6] + (states[:, 6] - states[0, 6]) / alpha
        return np.concatenate([states.ravel(), inputs.ravel(), solution[-legs:] * alpha])

    def _trajectory(
        self,
        solution: np.ndarray,
        problem: _Problem,
        grid: _Grid,
        min_time_s: float,
        stats: dict[str, Any],
    ) -> Trajectory:
        """The solution on `grid` as a `Trajectory`, once its inputs pass `verify`."""
        started = time.perf_counter()
        collocation = grid.collocation
        n, m, legs = collocation.knots, collocation.input_dim, collocation.legs
        states = solution[: n * STATE_DIM].reshape(n, STATE_DIM)
        inputs = solution[n * STATE_DIM : -legs].reshape(n, m)
        # The solver may sit a hair outside a bound (within its tolerance): clip inputs.
        input_low = grid.lower[n * STATE_DIM : -legs].reshape(n, m)
        input_high = grid.upper[n * STATE_DIM : -legs].reshape(n, m)
        inputs = np.clip(inputs, input_low, input_high)
        derivatives = np.asarray(collocation.derivatives(solution)).T
        times = collocation.times(solution[-legs:])
        trajectory = Trajectory(
            times=times,
            states=states,
            inputs=inputs,
            state_derivatives=derivatives,
            min_time_s=min_time_s,
            cost=float(collocation.effort(solution)),
            solver_stats=stats,
            settings=self.settings.as_dict(),
            waypoint_times_s=tuple(float(t) for t in times[collocation.boundaries[1:-1]]),
        )
        built = time.perf_counter()
        discs = problem.obstacles if len(problem.obstacles) else None
        stats["verification"] = self.verify(trajectory, discs)
        stats["timings_s"]["trajectory"] = built - started
        stats["timings_s"]["verification"] = time.perf_counter() - built
        return trajectory

    def verify(
        self,
        trajectory: Trajectory,
        obstacles: Sequence[Sequence[float]] | np.ndarray | None = None,
    ) -> dict[str, float]:
        """Check a plan independently of the collocation: integrate its inputs
        (`Trajectory.input_at`) through eq. 3 from its first state with fixed-step RK4
        and an error bound that cannot change the verdict (`baselines.planning.forward_check`).
        Raises `PlanVerificationError` if the rim leaves the floor (by more than
        `FLOOR_TOLERANCE_M`) or enters a disc of `obstacles` ((k, 3): x, y, radius; by more
        than `OBSTACLE_TOLERANCE_M`), at any substep instant; if
        at a waypoint time the integrated pose misses the plan's by more than
        `WAYPOINT_TOLERANCE_M` or `WAYPOINT_TOLERANCE_RAD`; or if the end misses the
        plan's final state (the goal) by more than `end_tolerance` in any component;
        returns what it measured (the discs' and waypoints' entries only where there are
        any)."""
        discs = _as_obstacles(obstacles)
        floor_reach = np.asarray(self.params.floor.size_m) / 2 - self.params.body.radius_m
        passing = np.array(trajectory.waypoint_times_s, dtype=float)
        course = Course(
            floor_reach_m=floor_reach,
            discs=discs,
            radius_m=self.params.body.radius_m,
            waypoint_knots=_knots_at(trajectory.times, passing),
            waypoint_times_s=passing,
        )
        try:
            return check_plan(
                self._integrator,
                trajectory.times,
                trajectory.states,
                trajectory.inputs,
                course,
                self._tolerances,
            )
        except ForwardCheckError as failed:
            raise PlanVerificationError(str(failed)) from None

    @functools.cached_property
    def _integrator(self) -> ForwardIntegrator:
        return ForwardIntegrator(self.model)

    @functools.cached_property
    def _tolerances(self) -> Tolerances:
        return Tolerances(
            end=self.end_tolerance,
            floor_m=FLOOR_TOLERANCE_M,
            obstacle_m=OBSTACLE_TOLERANCE_M,
            waypoint_m=WAYPOINT_TOLERANCE_M,
            waypoint_rad=WAYPOINT_TOLERANCE_RAD,
        )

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


@contextlib.contextmanager
def signals_raised_after() -> Iterator[None]:
    """Around a CasADi solve: CasADi stops IPOPT on a Python signal's exception and swallows
    it (the solve ends as "NonIpopt_Exception_Thrown" and the planner would try its next
    guess). Here SIGINT and SIGTERM stop the solve and are delivered again, to the
    handlers they had, once it has returned: Ctrl-C raises KeyboardInterrupt, a SIGTERM
    does what the process's handler does. Off the main thread, and for a signal the
    process ignores, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def stop(signum: int, _frame: object) -> None:
        caught.append(signum)
        raise KeyboardInterrupt  # what makes CasADi end the solve

    # A handler installed outside Python (None) cannot be put back: left alone.
    previous = {
        signum: handler
        for signum in (signal.SIGINT, signal.SIGTERM)
        if (handler := signal.getsignal(signum)) not in (signal.SIG_IGN, None)
    }
    for signum in previous:
        signal.signal(signum, stop)
    try:
        yield
    except KeyboardInterrupt:
        if not caught:  # not this context's: a handler of the caller's raised it
            raise
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if caught:  # whether CasADi swallowed the stop or it escaped: delivered as it came
        signal.raise_signal(caught[0])


def _tried(warm: Neighbours, stage: dict[str, Any]) -> dict[str, Any]:
    """What a warm solve from `warm` tried and how it went: the heaviest entry's grid
    index and pose, how many entries were blended, and the solve's outcome."""
    _, heaviest = warm[0]
    return {
        "index": heaviest.index,
        "pose": list(heaviest.pose),
        "entries": len(warm),
        "converged": stage["converged"],
        "iterations": stage["iterations"],
        "ipopt_s": stage["ipopt_s"],
    }


def _knots_at(times: np.ndarray, passing: np.ndarray) -> np.ndarray:
    """The knot index of each waypoint time (a plan passes its waypoints at knots);
    raises `PlanVerificationError` for a time that is not a knot's."""
    knots = np.clip(np.searchsorted(times, passing), 0, len(times) - 1)
    off = ~np.isclose(times[knots], passing, rtol=0.0, atol=1e-9)
    if np.any(off):
        raise PlanVerificationError(
            f"waypoint {int(np.argmax(off))} is passed at t = {passing[off][0]:.6g} s, not at a "
            "knot of the plan: the forward check compares plan and integration at knots"
        )
    return knots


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


def _as_points(value: object, name: str, columns: tuple[str, ...], widths: set[int]) -> np.ndarray:
    """`value` as an array (count, width) of finite numbers, count >= 1 and width one of
    `widths` (its columns named by `columns`); otherwise a one-line `PlanningError`."""
    shapes = " or ".join(f"(count, {width})" for width in sorted(widths))
    try:
        points = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise PlanningError(f"{name} must be an array of shape {shapes}, got {value!r}") from None
    if points.ndim != 2 or points.shape[1] not in widths or len(points) < 1:
        raise PlanningError(f"{name} must have shape {shapes}, count >= 1, got {points.shape}")
    for row, column in np.argwhere(~np.isfinite(points)):
        raise PlanningError(f"{name}[{row}, {column}] ({columns[column]}) is {points[row, column]}")
    return points


def _as_waypoints(value: object) -> np.ndarray:
    """Waypoints (m, 3): x, y (m), yaw (rad; nan where free); (0, 3) for None."""
    if value is None:
        return np.empty((0, 3))
    points = _as_points(value, "waypoints", ("x", "y", "yaw"), {2, 3})
    if points.shape[1] == 2:
        points = np.column_stack([points, np.full(len(points), np.nan)])
    return points


def _as_obstacles(value: object) -> np.ndarray:
    """Discs (k, DISC_SIZE): centre x, y and radius (m, > 0); (0, DISC_SIZE) for None."""
    if value is None:
        return np.empty((0, DISC_SIZE))
    discs = _as_points(value, "obstacles", ("x", "y", "radius"), {DISC_SIZE})
    for row in np.flatnonzero(discs[:, 2] <= 0):
        raise PlanningError(f"obstacles[{row}, 2] (radius) must be > 0 m, got {discs[row, 2]}")
    return discs


def _course_label(index: int, count: int) -> str:
    """The name of course point `index` of `count` (start, waypoints, goal) in messages."""
    return "start" if index == 0 else "goal" if index == count - 1 else f"waypoint {index - 1}"


@functools.lru_cache(maxsize=8)
def cached_planner(params: PlatformParams, settings: PlannerSettings) -> TrajectoryPlanner:
    """One `TrajectoryPlanner` per (platform, settings), built on first use."""
    return TrajectoryPlanner(params, settings)


@functools.lru_cache(maxsize=4)
def cached_warm_planner(
    params: PlatformParams, settings: PlannerSettings, warm_starts: str
) -> TrajectoryPlanner:
    """One `TrajectoryPlanner` per (platform, settings, table) with the warm-start table
    `warm_starts` names (`baselines.planning.warm_start.table_for`: ``"cached"`` or a
    table's file), built on first use."""
    table = table_for(cached_planner(params, settings), warm_starts)
    return TrajectoryPlanner(params, settings, warm_starts=table)


def plan_trajectory(
    start_state: Sequence[float] | np.ndarray,
    goal_state: Sequence[float] | np.ndarray,
    params: PlatformParams | None = None,
    settings: PlannerSettings | None = None,
    waypoints: Sequence[Sequence[float]] | np.ndarray | None = None,
    obstacles: Sequence[Sequence[float]] | np.ndarray | None = None,
) -> Trajectory:
    """Plan from start to goal (7-vectors), through the waypoints and clear of the discs,
    on a platform (default REACSA); see the module."""
    params = params or load_platform()
    planner = cached_planner(params, settings or PlannerSettings())
    return planner.plan(start_state, goal_state, waypoints, obstacles)
