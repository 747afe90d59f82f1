"""The reference stack on the docking tasks: plan to a moving port, close in, capture, hold.

`DockingPolicy` flies `ff_gym.tasks.docking.DockTask` (``dock`` and ``debris``) with the
paper's planner and any registered follower, reading the target from the observation's six
task entries (its motion-capture estimate: the receptacle's mouth, its axis, the target's
velocity and yaw rate). The target is predicted to move as it moves now (`predicted`: its
yaw rate constant, its centre at the acceleration its velocity estimate showed over the
last three replanning periods, at most the floor's steepest slope's pull, for
`ACCELERATING_S` ahead). An episode has three phases:

1. **Approach.** At reset the planner plans from the measured start, at rest, to the
   standoff: the platform's pose with its probe's tip `DockingSettings.standoff_m` out of
   the mouth on the receptacle's axis, facing it, moving with the target and already
   closing at ``closing_speed_m_s`` (`on_axis`); the target is a row of keep-out discs
   (its bounding radius) along its predicted way until the plan's end (`SWEEP`). Every
   ``replan_period_s`` the plan is solved again
   (`baselines.planning.planner.TrajectoryPlanner.replan`: stage two from the current
   estimate, warm-started from the last plan, arriving when it does) to the standoff
   and discs as the target's newest estimate predicts them, until ``last_replan_s``
   before the arrival; where IPOPT does not solve that in the time left (a
   `SolverError`: infeasible, or its iterations spent), a plan of its own time (both
   stages) from the estimate, its end then moved onto the standoff predicted for it,
   which moves the arrival. A renewal that fails keeps the last plan (counted). A
   first plan that fails (a standoff off the floor, say) holds the platform where it
   is, and each renewal tries a plan of its own time until one works.
2. **Final approach.** From the standoff, a straight approach along the moving axis at the
   closing speed, the last ``contact_m`` at the contact speed, to ``past_m`` inside the
   mouth, then held there with the target (``dwell_s``): a reference built from the
   prediction (`final_approach`), rebuilt every ``replan_period_s`` from the newest
   estimate. It lies in the corridor the discs leave
   out: they keep the planned approach off the target, the final approach meets it only
   at the port.
3. **Hold.** From the first valve slot after the capture (the env's course says it
   happened: on the platform, the latch's own sensor) `baselines.control.rest_hold.RestHold`
   brings the combined body to rest (`ff_gym.scene.stack_params`: its mass, its inertia
   about the new centre, the thrusters seen from there): each valve slot the valve set and
   wheel torque that leave the stack slowest, on a `DisturbanceEstimator` of the stack fed
   its centre's pose (`ff_gym.tasks.docking.StackFrame`) and started at the approach
   estimate's velocity there, going on from the valves the approach left
   (`SlotPolicy.continue_valves`: the commands in flight, how long each valve has been
   open or closed, so that under timing limits its first slots are legal). The paper's
   followers track a pose; at rest they spend the yaw-rate bound on pulses whose torque
   the stack's off-centre valves cannot cancel.

``episode_stats()`` has the approach's followers' stats (pooled over the episode's
renewals) and ``replanning``: each renewal's wall time and those that failed
(`ReplanStats`; a failed first plan counts too).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from baselines.control.mpc import MPCStats
from baselines.control.rest_hold import RestHold, RestHoldSettings
from baselines.planning.planner import PlannerSettings, PlanningError, SolverError
from baselines.planning.trajectory import Trajectory
from baselines.policies.reference import (
    StackConfig,
    hold_trajectory,
    reference_plan,
    rest_state,
)
from baselines.policies.slot import SlotPolicy
from ff_gym.disturbance_estimation import DisturbanceEstimator
from ff_gym.env import MEASUREMENT_SIZE
from ff_gym.geometry import body_to_world, wrap_angle
from ff_gym.model import STATE_DIM, PlatformModel
from ff_gym.params import PlatformParams, PortParams
from ff_gym.tasks import ReferenceTrajectory
from ff_gym.tasks.docking import DockTask, StackFrame, docked_pose, rigid_velocity

TASK_ENTRIES = MEASUREMENT_SIZE + STATE_DIM  # where the observation's task entries start
# The floor's slope changes over about a metre (its bumps' correlation length): a target's
# acceleration is carried this far ahead, its velocity then kept.
ACCELERATING_S = 10.0
VELOCITY_HISTORY = 4  # the acceleration is the velocity's change over this many replans
SWEEP = (0.0, 1 / 3, 2 / 3, 1.0)  # where the target's keep-out discs stand: shares of the way


@dataclass(frozen=True)
class DockingSettings:
    """The approach's shape (m, m/s, s): the standoff on the port's axis, the closing speed
    of the final approach, how far past the mouth it aims, how often the plan is renewed,
    and how long before the arrival at the standoff the last replan may be."""

    standoff_m: float = 0.2
    closing_speed_m_s: float = 0.02
    contact_m: float = 0.04  # the last stretch before the mouth, closed at contact speed
    contact_speed_m_s: float = 0.01
    past_m: float = 0.02
    replan_period_s: float = 1.0
    last_replan_s: float = 3.0
    sample_s: float = 0.5  # the final approach reference's sample spacing
    dwell_s: float = 20.0  # how long the final approach holds past the mouth, moving with it
    hold: RestHoldSettings = field(default_factory=RestHoldSettings)  # after the capture
    # The approach's planner: faster than the paper's 0.1 m/s (a target on a sloped floor
    # slides, and the approach must catch it), the disc's margin half the default (the
    # standoff lies this close to the target's bounding circle).
    planner: PlannerSettings = field(
        default_factory=lambda: PlannerSettings(
            max_speed_m_s=0.2, max_yaw_rate_rad_s=0.2, obstacle_margin_m=0.05, max_iterations=150
        )
    )


class ReplanStats(MPCStats):
    """Per-episode counters: wall time of every replan (s), and the replans that failed
    (``fallbacks``: the last plan kept)."""


def observed_target(observation: np.ndarray, receptacle: PortParams) -> np.ndarray:
    """The target's state (x, y, yaw, x rate, y rate, yaw rate) from the observation's
    task entries (the mouth, its axis, the velocity, the yaw rate)."""
    mouth_x, mouth_y, axis, vx, vy, rate = observation[TASK_ENTRIES : TASK_ENTRIES + 6]
    yaw = axis - receptacle.axis_rad
    mx, my = body_to_world(*receptacle.position_m, yaw)
    return np.array([mouth_x - mx, mouth_y - my, yaw, vx, vy, rate])


def predicted(
    target: np.ndarray, after_s: float, acceleration: np.ndarray | None = None
) -> np.ndarray:
    """The target `after_s` s on, moving as it moves now: its yaw rate constant, its
    centre at `acceleration` (x, y, m/s^2; None: zero; a passive body on a sloped floor
    slides downhill) for the first `ACCELERATING_S` s, at the velocity reached after."""
    moved = np.array(target, dtype=float)
    moved[:3] += after_s * moved[3:6]
    if acceleration is not None:
        pushed_s = min(after_s, ACCELERATING_S)
        moved[:2] += pushed_s * (after_s - 0.5 * pushed_s) * acceleration
        moved[3:5] += pushed_s * acceleration
    return moved


def on_axis(
    target: np.ndarray,
    receptacle: PortParams,
    probe: PortParams,
    out_m: float,
    out_rate_m_s: float,
    wheel_speed_rad_s: float,
) -> np.ndarray:
    """The platform's state (7,) with its probe's tip `out_m` out of the mouth on the
    receptacle's axis (negative: inside), facing it, moving with the target and that
    distance changing at `out_rate_m_s` (negative: closing)."""
    x, y, yaw = docked_pose(target, receptacle, probe, depth_m=-out_m)
    vx, vy = rigid_velocity(target, (x, y))
    axis = target[2] + receptacle.axis_rad
    vx += out_rate_m_s * math.cos(axis)
    vy += out_rate_m_s * math.sin(axis)
    return np.array([x, y, yaw, vx, vy, target[5], wheel_speed_rad_s])


def closing_schedule(out_m: float, settings: DockingSettings) -> tuple[np.ndarray, np.ndarray]:
    """The final approach's probe tip distance from the mouth (m) over time (s), as the
    corners of a piecewise linear schedule from `out_m`: ``closing_speed_m_s`` until
    ``contact_m`` out, ``contact_speed_m_s`` from there to ``past_m`` inside."""
    slow_from = min(out_m, settings.contact_m)
    fast_s = max(out_m - slow_from, 0.0) / settings.closing_speed_m_s
    slow_s = max(slow_from + settings.past_m, 0.0) / settings.contact_speed_m_s
    corners = np.array([0.0, fast_s, fast_s + slow_s])
    outs = np.array([out_m, slow_from, -settings.past_m])
    keep = np.concatenate([[True], np.diff(corners) > 0.0])  # no zero-length segment
    return corners[keep], outs[keep]


def final_approach(
    target: np.ndarray,
    from_s: float,
    receptacle: PortParams,
    probe: PortParams,
    out_m: float,
    settings: DockingSettings,
    wheel_speed_rad_s: float,
    model: PlatformModel,
    yaw_near_rad: float,
    acceleration: np.ndarray | None = None,
) -> Trajectory:
    """From the probe's tip `out_m` out of the mouth, closing as `closing_schedule` says
    to ``past_m`` inside, then ``dwell_s`` s there, all moving with the `target` as
    predicted from now (`predicted`, with `acceleration`); its time 0 is `from_s` s from
    now, and its yaw starts within pi of `yaw_near_rad` (the plan it continues, or the
    platform's)."""
    corners_s, outs_m = closing_schedule(out_m, settings)
    end_s = corners_s[-1] + settings.dwell_s
    times = np.arange(0.0, end_s + settings.sample_s / 2, settings.sample_s)
    apart = np.min(np.abs(times[:, None] - corners_s), axis=1) > settings.sample_s / 4
    times = np.union1d(times[apart], corners_s)
    states = []
    for t in times:
        out = float(np.interp(t, corners_s, outs_m))
        segment = np.searchsorted(corners_s, t, side="right") - 1
        rate = 0.0
        if segment < len(corners_s) - 1:
            rate = (outs_m[segment + 1] - outs_m[segment]) / (
                corners_s[segment + 1] - corners_s[segment]
            )
        there = predicted(target, from_s + t, acceleration)
        states.append(on_axis(there, receptacle, probe, out, rate, wheel_speed_rad_s))
    states = np.array(states)
    states[:, 2] = np.unwrap(states[:, 2])
    states[:, 2] += yaw_near_rad + wrap_angle(states[0, 2] - yaw_near_rad) - states[0, 2]
    return reference_plan(ReferenceTrajectory(times, states), model)


class StackHold(SlotPolicy):
    """The stack brought to rest (`RestHold`) on its own estimate and disturbance; called
    with the stack's measurement (`StackFrame.measurement`)."""

    def __init__(self, env: Any, params: PlatformParams, settings: RestHoldSettings):
        super().__init__(env, params, DisturbanceEstimator(params))
        self.rest = RestHold(params, self._slot_s, settings)

    def reset(
        self,
        observation: np.ndarray,
        info: dict[str, Any] | None = None,
        rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        super().reset(observation, info, rates)
        self.rest.reset(observation[:2])

    def _decide(
        self, observation: np.ndarray, time_s: float
    ) -> tuple[float, tuple[bool, ...], np.ndarray]:
        torque, valves = self.rest.decide(self.estimator.state, self.estimator.disturbance_wrench)
        return torque, valves, self.action_form.encode(torque, valves)


@dataclass(frozen=True)
class _StackEnv:
    """What a `ReferencePolicy` reads of an env, for the stack: the env's own, with the
    stack's parameters."""

    params: PlatformParams
    action_form: Any
    dt: float
    task: Any

    @property
    def unwrapped(self) -> _StackEnv:
        return self


class DockingPolicy:
    """The reference stack on a docking task (see the module docstring); `stack` as
    `StackConfig` (its follower flies every phase; no warm-start table: the approach plans
    with its own settings)."""

    def __init__(self, env: Any, stack: StackConfig, settings: DockingSettings | None = None):
        base = env.unwrapped
        if not isinstance(base.task, DockTask):
            raise ValueError(f"DockingPolicy flies the docking tasks, not {base.task.name!r}")
        if stack.warm_starts is not None:
            raise ValueError(
                "the docking stack plans with its own planner settings: it takes no "
                "warm-start table"
            )
        self._base, self.stack = base, stack
        self.settings = settings = settings or DockingSettings()
        self._task: DockTask = base.task
        self._check_standoff()
        self._approach = stack.policy(env, planner_settings=settings.planner)
        self.planner = self._approach.planner
        self.model = self._approach.model
        self._frame: StackFrame = self._task.stack_frame(base.params)
        stack_env = _StackEnv(self._frame.params, base.action_form, base.dt, base.task)
        self._hold = StackHold(stack_env, self._frame.params, settings.hold)
        self._holding = False
        self._steps_per_slot = base.params.rates.steps_per_valve_slot
        self.replanning = ReplanStats()
        self.plan_time_s = 0.0
        self._followed: list[Any] = []  # the approach's followers' stats, one per renewal

    @property
    def estimator(self) -> Any:
        """The estimator of the phase flying now (the hold's estimates the stack's
        centre)."""
        return (self._hold if self._holding else self._approach).estimator

    def describe(self) -> dict[str, Any]:
        """JSON-ready: the stack (`StackConfig.describe`) and the approach's settings."""
        docking = {
            **vars(self.settings),
            "planner": self.settings.planner.as_dict(),
            "hold": dataclasses.asdict(self.settings.hold),
        }
        return {"policy": "reference", **self.stack.describe(), "docking": docking}

    def episode_stats(self) -> dict[str, Any]:
        """The approach's followers' stats pooled under the follower's name, and the
        replanning's."""
        followed = self._followed
        return {
            "replanning": self.replanning,
            self.stack.follower: type(followed[0]).pooled(followed),
        }

    def reset(self, observation: np.ndarray, info: dict[str, Any] | None = None) -> None:
        """Plan the approach from the first observation (`info` is not read)."""
        observation = np.asarray(observation, dtype=float)
        started = time.perf_counter()
        self._holding = False
        self.replanning = ReplanStats()
        self._followed = []
        self._steps = 0
        target = observed_target(observation, self._task.receptacle)
        self._acceleration = np.zeros(2)
        # when and how fast the target was seen at the replans (not at reset: the
        # filter's first velocity is its prior, zero)
        self._seen: deque[tuple[float, np.ndarray]] = deque(maxlen=VELOCITY_HISTORY)
        start = rest_state(observation)
        self._wheel_rad_s = float(start[6])
        goal, discs = self._standoff(target, 0.0, start[:2])
        self._approach_from_s = 0.0
        try:
            plan = self.planner.plan(start, goal, obstacles=discs)
        except PlanningError:  # e.g. the standoff off the floor: wait for the target
            self._approach_plan, self._arrival_s = None, math.inf
            self.replanning.fallbacks += 1
            self._approach.reset(observation, trajectory=hold_trajectory(start, self.model))
        else:
            self._approach_plan, self._arrival_s = plan, plan.duration_s
            self._approach.reset(observation, trajectory=self._joined(plan, target, 0.0))
        self._followed.append(self._approach.follower.stats)
        self.plan_time_s = time.perf_counter() - started
        self._next_replan_s = self.settings.replan_period_s

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """The action for this observation (one env step)."""
        step = self._steps
        now_s = step * self._base.dt
        self._steps += 1
        captured = self._base.course.live.get("capture") is not None
        if not self._holding and captured and step % self._steps_per_slot == 0:
            self._start_hold(observation)  # at a valve slot's start, as the env's
        if self._holding:
            return self._hold(self._frame.measurement(observation))
        if now_s >= self._next_replan_s and not captured:
            self._next_replan_s += self.settings.replan_period_s
            self._replan(np.asarray(observation, dtype=float), now_s)
        return self._approach(observation)

    # ---------------------------------------------------------------- the phases

    def _check_standoff(self) -> None:
        """ValueError unless the standoff clears the target's keep-out disc by the
        approach planner's margin (the standoff is the plan's goal)."""
        task, settings = self._task, self.settings
        x, y, _ = docked_pose(np.zeros(3), task.receptacle, task.probe, -settings.standoff_m)
        rim_m = math.hypot(x, y) - task.target.radius_m - self._base.params.body.radius_m
        if rim_m <= settings.planner.obstacle_margin_m:
            raise ValueError(
                f"the standoff ({settings.standoff_m} m out) leaves the platform's rim "
                f"{rim_m:.3f} m from the target's keep-out disc, within the planner's "
                f"margin {settings.planner.obstacle_margin_m} m: stand off further"
            )

    def _standoff(
        self, target: np.ndarray, after_s: float, start_xy: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The standoff state (7,) `after_s` s on, and the target's keep-out discs (k, 3):
        where it is predicted at `SWEEP` fractions of that time (one where they stand
        apart less than its radius), each kept unless the platform's start at
        `start_xy` or the standoff lies within the planner's margin of it. The standoff
        clears the one at the end (`_check_standoff`); a start within its margin means the
        target comes to where the platform is now, where a disc standing for the whole
        plan makes the plan infeasible (and the last plan, stale, would be flown into the
        target): it is dropped then, the discs before it keeping the way clear, unless
        no other is kept."""
        task, settings = self._task, self.settings
        centres = [predicted(target, share * after_s, self._acceleration) for share in SWEEP]
        there = centres[-1]
        goal = on_axis(
            there,
            task.receptacle,
            task.probe,
            settings.standoff_m,
            -settings.closing_speed_m_s,
            self._wheel_rad_s,
        )
        radius = task.target.radius_m
        clear_m = radius + self._base.params.body.radius_m + settings.planner.obstacle_margin_m
        discs = [there[:2]]
        for centre in reversed(centres[:-1]):
            apart = [np.hypot(*(centre[:2] - disc)) for disc in discs]
            away = [np.hypot(*(centre[:2] - point)) for point in (start_xy, goal[:2])]
            if min(apart) >= radius and min(away) > clear_m:
                discs.append(centre[:2])
        if len(discs) > 1 and np.hypot(*(there[:2] - start_xy)) <= clear_m:
            discs.pop(0)
        return goal, np.array([[x, y, radius] for x, y in discs])

    def _joined(self, approach: Trajectory, target: np.ndarray, offset_s: float) -> Trajectory:
        """The planned approach, then the final approach from its end, both on the
        target predicted from `target`, its estimate now (the approach starting
        `offset_s` s from now: 0 but for a plan made at reset)."""
        end_s = offset_s + approach.duration_s
        closing = self._final(target, end_s, self.settings.standoff_m, approach.states[-1, 2])
        return approach.then(closing)

    def _final(
        self, target: np.ndarray, from_s: float, out_m: float, yaw_near_rad: float
    ) -> Trajectory:
        task = self._task
        return final_approach(
            target,
            from_s,
            task.receptacle,
            task.probe,
            out_m,
            self.settings,
            self._wheel_rad_s,
            self.model,
            yaw_near_rad,
            self._acceleration,
        )

    def _follow(self, trajectory: Trajectory) -> None:
        """The approach follows `trajectory` from now; its new follower's stats join the
        episode's."""
        self._approach.follow(trajectory)
        self._followed.append(self._approach.follower.stats)

    def _replan(self, observation: np.ndarray, now_s: float) -> None:
        """Renew the plan from the newest estimate of the target (module docstring)."""
        target = observed_target(observation, self._task.receptacle)
        self._seen.append((now_s, target[3:5]))
        if len(self._seen) > 1:
            (first_s, first), (last_s, last) = self._seen[0], self._seen[-1]
            acceleration = (last - first) / (last_s - first_s)
            floor = self._base.params.floor
            most = floor.gravity_m_s2 * floor.max_slope  # the steepest slope's pull
            scale = min(1.0, most / max(float(np.hypot(*acceleration)), 1e-12))
            self._acceleration = acceleration * scale
        to_arrival_s = self._arrival_s - now_s
        if self._approach_plan is not None and to_arrival_s <= self.settings.last_replan_s:
            if to_arrival_s <= 0.0:
                self._close_in(target, to_arrival_s)
            return
        state = self._within_rate_bounds(self.estimator.state)
        started = time.perf_counter()
        plan = self._renewed(target, state, now_s, to_arrival_s)
        self.replanning.solve_times_s.append(time.perf_counter() - started)
        if plan is None:
            self.replanning.fallbacks += 1
            return
        self._approach_plan, self._approach_from_s = plan, now_s
        self._arrival_s = now_s + plan.duration_s
        self._follow(self._joined(plan, target, 0.0))

    def _renewed(
        self, target: np.ndarray, state: np.ndarray, now_s: float, to_arrival_s: float
    ) -> Trajectory | None:
        """The approach renewed from `state`: the last plan replanned to the moved
        standoff; where that is unsolved in the time left (or there is no plan yet), a
        plan of its own time, its end then moved onto the standoff predicted for it; None
        if neither works."""
        waiting = self._approach_plan is None
        if not waiting:
            goal, discs = self._standoff(target, to_arrival_s, state[:2])
            try:
                return self.planner.replan(
                    self._approach_plan,
                    now_s - self._approach_from_s,
                    state,
                    obstacles=discs,
                    goal_state=goal,
                )
            except SolverError:
                pass
            except PlanningError:
                return None
        try:
            guess_s = 0.0 if waiting else to_arrival_s
            goal, discs = self._standoff(target, guess_s, state[:2])
            plan = self.planner.plan(state, goal, obstacles=discs)
            goal, discs = self._standoff(target, plan.duration_s, state[:2])
            return self.planner.replan(plan, 0.0, state, obstacles=discs, goal_state=goal)
        except PlanningError:
            return None

    def _close_in(self, target: np.ndarray, to_arrival_s: float) -> None:
        """The final approach from now, on the target's newest estimate."""
        settings = self.settings
        corners_s, outs_m = closing_schedule(settings.standoff_m, settings)
        out_m = float(np.interp(-to_arrival_s, corners_s, outs_m))
        trajectory = self._final(target, 0.0, out_m, self.estimator.state[2])
        self._follow(trajectory)

    def _within_rate_bounds(self, state: np.ndarray) -> np.ndarray:
        """`state` with its rates and wheel speed clipped to the planner's bounds (the
        estimate of a platform flying at a bound lies a hair past it half the time)."""
        settings = self.planner.settings
        clipped = np.array(state, dtype=float)
        clipped[3:5] = np.clip(clipped[3:5], -settings.max_speed_m_s, settings.max_speed_m_s)
        clipped[5] = np.clip(clipped[5], -settings.max_yaw_rate_rad_s, settings.max_yaw_rate_rad_s)
        clipped[6] = np.clip(
            clipped[6], settings.wheel_speed_min_rad_s, settings.wheel_speed_max_rad_s
        )
        return clipped

    def _start_hold(self, observation: np.ndarray) -> None:
        """From the capture on: the stack brought to rest, from the approach's estimate of
        its motion."""
        rates = self._frame.rates(self._approach.estimator.state)
        self._hold.reset(self._frame.measurement(observation), rates=rates)
        self._hold.continue_valves(self._approach.estimator_loop)
        self._holding = True
