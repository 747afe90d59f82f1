"""The paper's stack as one policy: planner, follower (TVLQR), Sigma-Delta modulator, estimator.

Point it at a `ff_gym.env.FloatingPlatformEnv` (simulated or the hardware subclass: it
only needs the env's ``params``, ``dt`` and ``action_form``) and call it with each
observation::

    policy = ReferencePolicy(env)
    observation, info = env.reset(seed=1)
    policy.reset(observation, info)           # plans from the measured start to the goal
    while True:
        observation, reward, terminated, truncated, info = env.step(policy(observation))

It reads only what the sensors give (the observation's measured pose and wheel speed
and the reference), never ``info``. Per env step (100 Hz on REACSA; section III-B, fig. 2):

1. the estimator (`ff_gym.estimation.StateEstimator`) predicts with the input it
   commanded on the previous step, as the platform file models it (each valve's thrust
   and delay, `ff_gym.physics.CommandedInput`), and corrects with the new measurement; a
   measurement equal to the previous one bit for bit is taken as a dropped sample (noisy
   sensors never repeat exactly; under a ``[sensors.pose]`` schedule, one whose pose is)
   and only predicted over. On a platform file with an IMU it is
   `ff_gym.inertial_estimation.InertialEstimator`, fed the observation's
   ``observe_sensors`` entries (the env must observe them; `baselines.policies.slot.InertialLoop`);
   while the estimate's position std passes the file's ``sensors.pose.hold_position_std_m``
   the stack holds: each slot's valves closed, the plan's clock stopped (docs/sensors.md);
2. the follower (`baselines.control.followers`: TVLQR by default, ``follower="tvlqr"``) gives the
   continuous input about the plan from x_fb, the estimate plus the velocity change the
   modulator still owes: B(theta) times each valve's integrator (desired minus
   delivered impulse, N s). A pulse delivers its impulse in one lump; without this term
   the follower sees the ripple of its own pulses as tracking error and fires opposing
   valves against it. This is an addition to the paper (``quantization_feedback=False``
   gives the paper's plain loop; docs/results.md measures what it changes). With the disturbance
   feed-forward (the follower's registered default unless ``disturbance_feedforward``
   says; off for TVLQR, the paper's stack has none) the estimator is
   `ff_gym.disturbance_estimation.DisturbanceEstimator` and the follower gets its
   estimated force and torque (the floor's slope, valve mismatch): TVLQR adds the thrust
   that cancels it, the MPC takes it into its prediction (on a file with an IMU the
   inertial filter's unfelt acceleration is that force, and it estimates no torque).
   Without it, the floor
   feed-forward (``floor_feedforward``, off in the paper's stack) gives the follower the
   slope force of the platform file's floor tilt (``floor.tilt``, e.g. identified by
   ``ff-gym identify``) as a known disturbance;
3. the wheel gets its torque every step (clipped to its limit); at the start of each
   valve slot the thrust commands, with negative ones moved to the co-located opposite
   valve (`baselines.control.modulator.redistribute_negative_thrust`), go through the
   Sigma-Delta modulator, whose pulses are held for the slot (``modulation="wrench"``:
   `baselines.control.modulator.WrenchModulator` picks the valve set jointly, so that paired
   valves fire together; the MPC's default). A follower that decides the valves itself
   (`baselines.control.followers.ValveFollower`: the mixed-integer MPC) has no modulator:
   its valves are sent as they are, and nothing is owed.

On reset it plans with `baselines.planning.planner` from the measured pose, at rest, to the
observation's reference (the goal), or where the env's episode (``env.unwrapped.course``)
has several targets to its last one, through the earlier ones in order (the waypoint
tasks; as poses where the env's first success set judges a waypoint's heading), and
around the course's keep-out discs; where the first success set does not judge the
goal's heading (the position task) the goal keeps the start's heading. A start
already within the success set of the goal (the stabilize task) holds it; a task that
follows a reference in time (tracking, velocity) follows `reference_plan` of it; a given
``trajectory`` skips both.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.control.followers import FOLLOWER_VALVES, Follower, follower_entry
from baselines.control.modulator import (
    SigmaDeltaModulator,
    ThrustRedistribution,
    WrenchModulator,
)
from baselines.control.tvlqr import NO_WRENCH
from baselines.planning.planner import PlannerSettings, cached_planner, cached_warm_planner
from baselines.planning.trajectory import Trajectory
from baselines.policies.slot import estimator_loop
from ff_gym.disturbance_estimation import DisturbanceEstimator
from ff_gym.env import MEASUREMENT_SIZE
from ff_gym.estimation import EstimatorTuning, StateEstimator
from ff_gym.geometry import body_to_world, world_to_body
from ff_gym.inertial_estimation import POSE_ENTRIES, SENSOR_ENTRIES
from ff_gym.model import STATE_DIM, PlatformModel
from ff_gym.params import PlatformParams
from ff_gym.tasks import SceneTask, SuccessThresholds, task_errors

MODULATIONS = ("valve", "wrench")  # per-valve Sigma-Delta (paper), or jointly in wrench space


@dataclass(frozen=True)
class StackConfig:
    """How the reference stack is assembled: the follower (a name in
    `baselines.control.followers.FOLLOWERS`; "tvlqr" is the paper's), the disturbance feed-forward
    and the modulation ("valve": per-valve Sigma-Delta, the paper's; "wrench":
    `baselines.control.modulator.WrenchModulator`). None means the follower's registered default
    (`baselines.control.followers.FOLLOWER_VALVES` for a follower that decides the valves
    itself, which takes no other).
    ``floor_feedforward``: cancel the platform file's floor tilt as a known force (when
    the disturbance feed-forward is off; its estimate includes the floor).
    ``warm_starts``: plan with a warm-start table (`baselines.planning.warm_start`;
    ``"cached"``, the goal task's table in the cache, or a table's file; None: none, the
    paper's planner as it is)."""

    follower: str = "tvlqr"
    disturbance_feedforward: bool | None = None
    modulation: str | None = None
    floor_feedforward: bool = False
    warm_starts: str | None = None

    def __post_init__(self) -> None:
        entry = follower_entry(self.follower)
        if self.modulation not in (None, *MODULATIONS):
            raise ValueError(f"modulation must be one of {MODULATIONS}, got {self.modulation!r}")
        if entry.modulation == FOLLOWER_VALVES and self.modulation is not None:
            raise ValueError(
                f"follower {self.follower!r} decides the valves itself: it takes no modulation"
            )

    @property
    def feedforward(self) -> bool:
        """The disturbance feed-forward this config resolves to."""
        if self.disturbance_feedforward is None:
            return follower_entry(self.follower).disturbance_feedforward
        return self.disturbance_feedforward

    @property
    def modulator(self) -> str:
        """The modulation this config resolves to."""
        if self.modulation is None:
            return follower_entry(self.follower).modulation
        return self.modulation

    def policy(
        self,
        env: Any,
        trajectory: Trajectory | None = None,
        planner_settings: PlannerSettings | None = None,
    ) -> ReferencePolicy:
        """A `ReferencePolicy` on `env` assembled this way (following `trajectory` in
        every episode instead of planning, if given; planning with `planner_settings`,
        None: the paper's)."""
        return ReferencePolicy(
            env,
            planner_settings=planner_settings,
            follower=self.follower,
            disturbance_feedforward=self.disturbance_feedforward,
            modulation=self.modulation,
            trajectory=trajectory,
            floor_feedforward=self.floor_feedforward,
            warm_starts=self.warm_starts,
        )

    def describe(self) -> dict[str, Any]:
        """JSON-ready: the follower, the resolved feed-forward and modulation (and the
        warm-start table, where one is given)."""
        described = {
            "follower": self.follower,
            "disturbance_feedforward": self.feedforward,
            "modulation": self.modulator,
            "floor_feedforward": self.floor_feedforward,
        }
        if self.warm_starts is not None:
            described["warm_starts"] = self.warm_starts
        return described


PAPER_STACK = StackConfig()  # the paper's: TVLQR, no disturbance feed-forward


def floor_wrench(params: PlatformParams) -> tuple[float, float, float]:
    """The slope force (N, world frame) of the platform file's floor tilt on the body,
    ``-m g grad h``, and no torque: the floor feed-forward's known disturbance."""
    weight = params.body.mass_kg * params.floor.gravity_m_s2
    slope_x, slope_y = params.floor.tilt
    return (-weight * slope_x, -weight * slope_y, 0.0)


def reference_plan(reference: Any, model: PlatformModel) -> Trajectory:
    """A plan along a tracking reference (`ff_gym.tasks.ReferenceTrajectory`): its samples
    as knots, and at each the valve thrusts (signed; the least-norm split, the wheel torque
    zero) that give the body wrench its acceleration asks, m a and I alpha."""
    times = reference.times_s
    states = reference.states
    body = model.params.body
    velocity_slopes = np.array([reference.acceleration(t) for t in times])
    wrench = model.body_wrench_matrix
    inputs = np.zeros((len(times), model.input_dim))
    for row, (state, acceleration) in enumerate(zip(states, velocity_slopes)):
        force = world_to_body(*(body.mass_kg * acceleration[:2]), state[2], np)
        needed = np.array([*force, body.yaw_inertia_kg_m2 * acceleration[2]])
        inputs[row, 1:] = np.linalg.lstsq(wrench[:, 1:], needed, rcond=None)[0]
    derivatives = np.array([model.f(x, u) for x, u in zip(states, inputs)])
    return Trajectory(times, states, inputs, derivatives)


def rest_state(observation: np.ndarray) -> np.ndarray:
    """The state (7,) at rest at the observation's measured pose and wheel speed."""
    state = np.zeros(STATE_DIM)
    state[[0, 1, 2, 6]] = observation[:MEASUREMENT_SIZE]
    return state


def hold_trajectory(state: np.ndarray, model: PlatformModel, duration_s: float = 1.0) -> Trajectory:
    """A plan that stays at `state` at rest with zero input (TVLQR then holds it)."""
    rest = np.array(state, dtype=float)
    rest[3:6] = 0.0
    states = np.array([rest, rest])
    inputs = np.zeros((2, model.input_dim))
    derivatives = np.array([model.f(rest, inputs[0])] * 2)
    return Trajectory(np.array([0.0, duration_s]), states, inputs, derivatives, 0.0, 0.0)


class ReferencePolicy:
    """Planner + follower + modulator + estimator, acting on the env's observations.

    `reset(observation, info)` before each episode, then ``policy(observation)`` returns
    the action for the env's default continuous action form. ``follower`` names a
    `baselines.control.followers.FOLLOWERS` entry, built with ``follower_settings`` (its
    registered settings type; None: its defaults); ``trajectory``, if given, is followed
    in every episode instead of planning (a tracking task's plan); ``warm_starts`` names
    a warm-start table the planner starts from (`StackConfig`; None: none). Attributes after
    reset: ``trajectory`` (the plan followed), ``plan_time_s`` (wall time of planning and
    the follower's construction), ``follower``; after each call ``holding`` (whether it
    held for uncertainty, past ``hold_position_std_m``, m, None: no bound).
    """

    def __init__(
        self,
        env: Any,
        planner_settings: PlannerSettings | None = None,
        estimator_tuning: EstimatorTuning | None = None,
        success: SuccessThresholds | None = None,
        quantization_feedback: bool = True,
        disturbance_feedforward: bool | None = None,
        follower: str = "tvlqr",
        follower_settings: Any = None,
        modulation: str | None = None,
        trajectory: Trajectory | None = None,
        floor_feedforward: bool = False,
        warm_starts: str | None = None,
    ):
        base = env.unwrapped
        self.params = params = base.params
        self.action_form = base.action_form
        if self.action_form.name != "continuous":
            raise ValueError(
                f"ReferencePolicy drives the continuous action form (a continuous wheel "
                f"torque); the env has {self.action_form.name!r}: use action_type='continuous'"
            )
        self.dt = base.dt
        self.model = PlatformModel(params)
        settings = planner_settings or PlannerSettings()
        self.planner = (
            cached_planner(params, settings)
            if warm_starts is None
            else cached_warm_planner(params, settings, str(warm_starts))
        )
        self.stack = stack = StackConfig(
            follower, disturbance_feedforward, modulation, floor_feedforward, warm_starts
        )
        entry = follower_entry(follower)
        self._make_follower = entry.factory
        self.follower_settings = follower_settings or entry.settings()
        self.disturbance_feedforward = disturbance_feedforward = stack.feedforward
        self.modulation = modulation = stack.modulator
        if params.sensors.imu is not None and estimator_tuning:
            raise ValueError(
                "on a platform file with an IMU the stack runs InertialEstimator, which "
                "takes no estimator_tuning (its own is InertialTuning): pass none"
            )
        self._loop = estimator_loop(
            env,
            params,
            lambda: (
                DisturbanceEstimator(params, estimator_tuning)
                if disturbance_feedforward
                else StateEstimator(params, estimator_tuning)
            ),
        )
        self.estimator = self._loop.estimator
        self.estimator_loop = self._loop  # what it commanded: another policy may go on from it
        pose = params.sensors.pose
        self.hold_position_std_m = None if pose is None else pose.hold_position_std_m
        observed = getattr(base, "observe_sensors", False)
        imu = params.sensors.imu is not None
        self._sensor_size = (SENSOR_ENTRIES if imu else POSE_ENTRIES) if observed else 0
        self._known_wrench = floor_wrench(params) if floor_feedforward else NO_WRENCH
        self.success = success or SuccessThresholds()
        self.quantization_feedback = quantization_feedback
        self._base = base  # its task, this episode's (a reset may give it a new reference)
        self._given_trajectory = trajectory
        thrusters = params.thrusters
        self._torque_limit = params.wheel.torque_limit_nm
        self._redistribute = ThrustRedistribution.for_platform(params)
        self.modulator: SigmaDeltaModulator | WrenchModulator | None = None
        if modulation == "wrench":
            self.modulator = WrenchModulator.for_platform(params)
        elif modulation == "valve":
            self.modulator = SigmaDeltaModulator.for_platform(params)
        self.trajectory: Trajectory | None = None
        self.follower: Follower | None = None
        self.plan_time_s = 0.0
        self._valves: tuple[bool, ...] = (False,) * thrusters.count

    def describe(self) -> dict[str, Any]:
        """JSON-ready: ``{"policy": "reference"}`` and the stack (`StackConfig.describe`)."""
        return {"policy": "reference", **self.stack.describe()}

    def episode_stats(self) -> dict[str, Any]:
        """The follower's stats of this episode, under the follower's name; with a
        ``hold_position_std_m`` bound, ``uncertainty_hold_steps``: the env steps held."""
        stats = {} if self.follower is None else {self.stack.follower: self.follower.stats}
        if self.hold_position_std_m is not None:
            stats["uncertainty_hold_steps"] = self.hold_steps
        return stats

    def reset(
        self,
        observation: np.ndarray,
        info: dict[str, Any] | None = None,
        trajectory: Trajectory | None = None,
    ) -> None:
        """Start an episode from its first observation (`info` is not read); plan unless
        given a `trajectory` (here or at construction).

        A tracking task needs its trajectory (the observation shows only the reference's
        current state). If planning fails (a `baselines.planning.planner.PlanningError`) the policy
        is left unusable until a reset succeeds, never on the previous episode's plan.
        """
        observation = self._checked(observation)
        self.follower = self.trajectory = None
        started = time.perf_counter()
        if trajectory is None:
            trajectory = self._given_trajectory
        if trajectory is None:
            trajectory = self._plan(observation)
        follower = self._make_follower(trajectory, self.params, self.follower_settings)
        self.plan_time_s = time.perf_counter() - started
        self._loop.reset(observation)
        if self.modulator is not None:
            self.modulator.reset()
        self.trajectory, self.follower = trajectory, follower
        self._plan_start_s = 0.0
        self._owed_velocity = [0.0, 0.0, 0.0]
        self._valves = (False,) * self.params.thrusters.count
        self.holding = False
        self.hold_steps = 0

    def follow(self, trajectory: Trajectory) -> None:
        """Follow `trajectory` from now on (its time 0 is now), its follower built anew;
        the estimate, the modulator and the valves held carry on (a replanned course)."""
        self.follower = self._make_follower(trajectory, self.params, self.follower_settings)
        self.trajectory = trajectory
        self._plan_start_s = self._loop.step * self.dt

    def _plan(self, observation: np.ndarray) -> Trajectory:
        """The plan of this episode's course from the measured start, at rest, to the
        observation's reference where that is the goal (see the module docstring)."""
        if isinstance(self._base.task, SceneTask):
            raise ValueError(
                f"the {self._base.task.name!r} task's port moves: its plan is "
                "baselines.policies.docking.DockingPolicy's (load_policy picks it)"
            )
        course = self._base.course
        if course.reference is not None:
            return reference_plan(course.reference, self.model)
        start = rest_state(observation)
        single = len(course.targets) == 1
        reference = observation[MEASUREMENT_SIZE : MEASUREMENT_SIZE + STATE_DIM]
        goal = np.array(reference if single else course.goal)
        first = self._base.success_sets[0]
        if not math.isfinite(first.final.yaw_rad):
            goal[2] = start[2]  # the goal's heading is free: keep the start's
        if single and task_errors(tuple(start), tuple(goal)).within(self.success):
            return hold_trajectory(goal, self.model)
        extra: dict[str, np.ndarray] = {}
        if len(course.targets) > 1:
            poses = math.isfinite(first.waypoint.yaw_rad)
            extra["waypoints"] = course.targets[:-1, : 3 if poses else 2]
        if len(course.discs):
            extra["obstacles"] = course.discs
        return self.planner.plan(start, goal, **extra)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """The action for this observation (one env step of ``dt`` s)."""
        if self.follower is None:
            raise RuntimeError("call reset(observation) before using the policy")
        slot_start = self._loop.observe(self._checked(observation, check_reference=False))
        self.holding = self._uncertain()
        if self.holding:
            self._plan_start_s += self.dt  # the plan's clock stands still
            self.hold_steps += 1
        state = self.estimator.state
        if self.quantization_feedback:
            owed_x, owed_y, owed_yaw_rate = self._owed_velocity
            state[3] += owed_x
            state[4] += owed_y
            state[5] += owed_yaw_rate
        t = self._loop.step * self.dt - self._plan_start_s
        wrench = (
            self.estimator.disturbance_wrench
            if self.disturbance_feedforward
            else self._known_wrench
        )
        command = self.follower.control(t, state, wrench)
        torque = min(max(float(command[0]), -self._torque_limit), self._torque_limit)
        if slot_start and self.holding:
            self._valves = (False,) * self.params.thrusters.count
        elif slot_start and self.modulator is None:  # a ValveFollower: its own valves
            self._valves = self.follower.valves
        elif slot_start:
            self._start_slot(command)
        self._loop.commanded(torque, self._valves if slot_start else None)
        return self.action_form.encode(torque, self._valves)  # the valves held for the slot

    def _uncertain(self) -> bool:
        """Whether the estimate's position std along its worst direction (the largest
        eigenvalue of its 2 x 2 covariance, m^2) passes ``hold_position_std_m``."""
        if self.hold_position_std_m is None:
            return False
        cov = self.estimator.covariance
        xx, xy, yy = float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])
        worst = 0.5 * (xx + yy) + math.hypot(0.5 * (xx - yy), xy)
        return worst > self.hold_position_std_m**2

    def _start_slot(self, command: np.ndarray) -> None:
        """Modulate the valves for the slot that starts now, and hold them."""
        thrust = self._redistribute(command[1:])
        self._valves = self.modulator.step(thrust)
        # The velocity the modulator still owes (desired minus delivered impulse), as a
        # body wrench impulse rotated to the world at the current yaw; once per slot.
        force_x, force_y, torque = self.modulator.owed_wrench_n_s
        world_x, world_y = body_to_world(force_x, force_y, self.estimator.state[2])
        body = self.params.body
        self._owed_velocity = [
            world_x / body.mass_kg,
            world_y / body.mass_kg,
            torque / body.yaw_inertia_kg_m2,
        ]

    def _checked(self, observation: Any, check_reference: bool = True) -> np.ndarray:
        """The observation as float64 (the env's size); ValueError on a wrong shape or a
        non-finite entry (per step only the measurement is used, and only it is checked)."""
        task_size = self._base.task.extra_observation_size
        size = MEASUREMENT_SIZE + STATE_DIM + task_size + self._sensor_size
        if not (type(observation) is np.ndarray and observation.dtype == np.float64):
            observation = np.asarray(observation, dtype=float)
        if observation.shape != (size,):
            raise ValueError(f"observation must have shape ({size},), got {observation.shape}")
        checked = observation if check_reference else observation[:MEASUREMENT_SIZE]
        if not all(map(math.isfinite, checked.tolist())):
            raise ValueError("observation has non-finite entries")
        return observation
