"""The platform's physics: pymunk rigid body, valves, reaction wheel, floor slope.

One `PlatformPhysics.step()` advances one physics step (1 / physics_hz; 10 ms on REACSA):

1. valves (`ValveBank`): the command latched for the current valve slot (1 / valve_hz),
   made legal by the platform file's valve timing limits where it gives them
   (`ff_gym.valve_timing`), shifted by the valve delay (the platform file's
   ``valve_delay_s`` plus the option's; fractional steps give fractional thrust), each
   valve's thrust (the file's ``thrust_per_valve_n``, or drawn per episode with the
   spread around it; optional decay on long pulses); open time and impulse are accounted
   per valve;
2. wheel (`ReactionWheel`): motor torque within its limit, none past rated speed, optional
   viscous/Coulomb friction and stiction; the body gets minus the wheel's momentum change;
3. the body: moved exactly for the step's held inputs (`ff_gym.rigid_body`): the open
   valves' body-frame force and their torque about the centre, the floor's slope force
   ``-m g grad h`` at the centre (its gradient taken at the step's start), disturbance
   impulses spread over the step, and the wheel's reaction torque. pymunk's own integrator
   (position advanced with the step's starting velocity) is not used; docs/architecture.md
   has the two compared.

Other bodies (`ff_gym.scene.SceneBody`, passive) share the platform's pymunk space when a
reset places them; then the step is one ``space.step(dt)`` whose position callbacks move
every body by that exact step (each other body under its own floor slope force), and
pymunk resolves the contacts between outlines: its impulses change the velocities after
the step, its position correction moves the bodies at the next one
(`ff_gym.scene.corrected_start`), and each contact is recorded as it begins
(`contacts`). Alone, the platform is moved without pymunk's step (the same arithmetic, no
callback from C, where pymunk would print and drop a Ctrl-C landing in its own wrapper).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
import pymunk

from ff_gym.disturbances import Disturbance
from ff_gym.floor import Heightmap
from ff_gym.geometry import world_to_body
from ff_gym.params import PlatformParams, ThrusterParams, WheelParams
from ff_gym.rigid_body import step_rigid_body
from ff_gym.scene import (
    CONTACT_SLOP_M,
    BodyState,
    ContactEvent,
    ContactRecorder,
    DockingEvent,
    SceneBody,
    collision_shape,
    corrected_start,
)
from ff_gym.valve_timing import TimingSlots, ValveTimer

_ONE = np.ones(1, dtype=bool)  # a ValveTimer of one platform: it latches


@dataclass(frozen=True)
class PhysicsOptions:
    """Fidelity switches beyond the platform file; all off gives the file's model (eq. 3
    with each valve's thrust and delay as the file gives them). ``valve_delay_s`` is extra
    delay (s) added to the file's ``thrusters.valve_delay_s``."""

    thrust_spread: bool = False
    thrust_decay: bool = False
    valve_delay_s: float = 0.0
    wheel_friction: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.valve_delay_s) and self.valve_delay_s >= 0):
            raise ValueError(f"valve_delay_s must be finite and >= 0, got {self.valve_delay_s}")


def valve_delay_s(thrusters: ThrusterParams, options: PhysicsOptions) -> float:
    """Delay (s) from a valve command's slot start to its thrust: the platform file's plus
    the option's extra."""
    return thrusters.valve_delay_s + options.valve_delay_s


class ValveBank:
    """Binary valves held for whole slots, with delay, per-valve thrust and accounting.

    The delay is `valve_delay_s` (file plus option); each valve's thrust is the file's
    ``thrust_per_valve_n`` unless `reset` gives others. With `timing` (the file's limits in
    slots, `TimingSlots.of`) each slot's command is made legal by its `timer`.
    """

    def __init__(
        self,
        thrusters: ThrusterParams,
        physics_dt_s: float,
        options: PhysicsOptions,
        timing: TimingSlots | None = None,
    ):
        self.params = thrusters
        self.timer = None if timing is None else ValveTimer(timing, 1, thrusters.count)
        self.dt = physics_dt_s
        self.options = options
        delay_steps = valve_delay_s(thrusters, options) / physics_dt_s
        self._delay_whole = math.floor(delay_steps + 1e-9)
        self._delay_fraction = max(delay_steps - self._delay_whole, 0.0)
        self.reset()

    def reset(self, thrust_n: Sequence[float] | np.ndarray | None = None) -> None:
        """Close every valve, zero the accounting; `thrust_n` is each valve's thrust (N;
        None: the platform file's ``thrust_per_valve_n``)."""
        count = self.params.count
        if thrust_n is None:
            thrust_n = self.params.thrust_per_valve_n
        self.thrust_n = np.array(thrust_n, dtype=float)
        closed = (False,) * count
        self._history = deque([closed] * (self._delay_whole + 2), maxlen=self._delay_whole + 2)
        self.commanded = closed
        self._fractions: Sequence[float] = closed
        self.open_fraction = np.zeros(count)  # fraction of this step each valve was open
        self.open_valve_seconds = 0.0  # sum of open_fraction * dt
        self.open_duration_s = np.zeros(count)  # how long each valve has been open without pause
        self.open_time_s = np.zeros(count)
        self.impulse_n_s = np.zeros(count)
        self.thrust_now_n = np.zeros(count)  # thrust averaged over this step (N)
        self._thrust_now = [0.0] * count  # the same as floats, for the physics loop
        self._step_open_time_s = self._step_impulse_n_s = np.zeros(count)  # this step's
        if self.timer is not None:
            self.timer.reset(np.arange(1))

    def command(self, valves: Sequence[bool]) -> None:
        """Latch the command for the slot that starts now (made legal by the timer);
        ``commanded`` is what the valves do in the slot."""
        if self.timer is not None:
            valves = self.timer.latch(_ONE, np.array([valves], dtype=bool))[0].tolist()
        self.commanded = tuple(valves)

    def hold(self) -> None:
        """A step that starts no slot: the slot's command holds."""
        if self.timer is not None:
            self.timer.hold()

    def close(self) -> None:
        """Close every valve now, whatever the timing limits (a fail-safe stop)."""
        if self.timer is not None:
            self.timer.close(np.arange(1))
        self.commanded = (False,) * self.params.count

    def advance(self) -> list[float]:
        """Thrust (N) of each valve averaged over this step; updates the accounting."""
        fractions: Sequence[float] = self.commanded  # bools count as 0.0 and 1.0
        if self._delay_whole or self._delay_fraction:
            history = self._history
            history.append(self.commanded)
            current, previous = history[-1 - self._delay_whole], history[-2 - self._delay_whole]
            lag = self._delay_fraction
            fractions = tuple(lag * p + (1.0 - lag) * c for p, c in zip(previous, current))
        dt = self.dt
        decay = self.options.thrust_decay
        if fractions != self._fractions or decay:  # otherwise nothing changed since last step
            self._fractions = fractions
            self.open_fraction = np.array(fractions, dtype=float)
            self.open_valve_seconds = float(sum(fractions)) * dt
            thrust = self.thrust_n
            if decay:
                late = np.maximum(self.open_duration_s - self.params.decay_hold_s, 0.0)
                floor = self.params.decay_floor_fraction
                thrust = thrust * (
                    floor + (1.0 - floor) * np.exp(-late / self.params.decay_time_constant_s)
                )
                self.open_duration_s = np.where(
                    self.open_fraction > 0, self.open_duration_s + self.open_fraction * dt, 0.0
                )
            self.thrust_now_n = thrust * self.open_fraction
            self._thrust_now = self.thrust_now_n.tolist()
            self._step_open_time_s = self.open_fraction * dt
            self._step_impulse_n_s = self.thrust_now_n * dt
        self.open_time_s += self._step_open_time_s
        self.impulse_n_s += self._step_impulse_n_s
        return self._thrust_now


class CommandedInput:
    """The input u = [tau, f_0 .. f_n-1] (N m, N) that acted during each physics step as
    the platform file models it: what an estimator predicts with.

    The wheel torque commanded, and each valve's thrust as a `ValveBank` of the file alone
    gives it (``thrust_per_valve_n``, the file's ``valve_delay_s`` and valve timing limits;
    no spread, decay or extra delay: the model does not know them), averaged over the step.
    A command the timing limits change acts as the plant applies it; one they leave (the
    plant's own legal valves) acts as given.
    """

    def __init__(self, params: PlatformParams):
        self._valves = ValveBank(
            params.thrusters, params.rates.physics_dt_s, PhysicsOptions(), TimingSlots.of(params)
        )
        self.value = np.zeros(1 + params.thrusters.count)
        self._thrust: list[float] | None = None  # the valve bank's last list, copied to value

    @property
    def timer(self) -> ValveTimer | None:
        """The timing limits' state of the valves as they were applied (how long each has
        been open or closed); None without limits."""
        return self._valves.timer

    def reset(self) -> None:
        """Valves closed and nothing in flight (a new episode)."""
        self._valves.reset()
        self.value[:] = 0.0
        self._thrust = None

    def step(self, torque_nm: float, valves: Sequence[bool] | None) -> np.ndarray:
        """The input (1 + n,) of the step that starts now; `valves` is the command latched
        at this step (a slot start), None on the slot's other steps. Returns `value`, which
        the next step overwrites."""
        if valves is not None:
            self._valves.command(valves)
        self.value[0] = torque_nm
        thrust = self._valves.advance()
        if thrust is not self._thrust:  # the bank returns the same list until it changes
            self._thrust = thrust
            self.value[1:] = thrust
        return self.value


def felt_at_centre(
    yaw_rad: Any,
    yaw_rate_rad_s: Any,
    force_body_n: tuple[Any, Any],
    push_world_m_s2: tuple[Any, Any],
    torque_nm: Any,
    mass_kg: Any,
    inertia_kg_m2: Any,
    dt_s: float,
    trig: ModuleType = math,
) -> tuple[Any, Any, Any]:
    """What an IMU at the body's centre felt over one step with its inputs held, from the
    step's end (yaw and yaw rate): (mean yaw rate rad/s, specific force body x, y m/s^2).

    The mean yaw rate is the end's less half the step's change (the rate is linear in time
    under the held `torque_nm`); the specific force is the held body-frame force over the
    mass plus `push_world_m_s2` (pushes and contacts, world frame, turned into the body
    frame at the step's end). Floats, or arrays with ``trig=numpy`` (one entry per body).
    """
    push_x, push_y = world_to_body(*push_world_m_s2, yaw_rad, trig)
    fbx, fby = force_body_n
    yaw_rate = yaw_rate_rad_s - 0.5 * dt_s * torque_nm / inertia_kg_m2
    return yaw_rate, fbx / mass_kg + push_x, fby / mass_kg + push_y


class ReactionWheel:
    """Wheel speed under motor torque, speed saturation and optional friction."""

    def __init__(self, wheel: WheelParams, physics_dt_s: float, friction: bool):
        self.params = wheel
        self.dt = physics_dt_s
        self.friction = friction
        self.speed_rad_s = wheel.start_speed_rad_s

    def advance(self, torque_command_nm: float) -> tuple[float, float]:
        """Apply a motor torque for one step; returns (motor torque applied, body torque).

        No motor torque that would push past rated speed; the body always receives minus
        the wheel's momentum change over the step, so body plus wheel conserve momentum.
        """
        p = self.params
        speed = self.speed_rad_s
        limit = p.torque_limit_nm
        torque = min(max(torque_command_nm, -limit), limit)
        rated = p.rated_speed_rad_s
        if abs(speed) >= rated and torque * speed > 0:
            torque = 0.0
        new_speed = speed + torque * self.dt / p.inertia_kg_m2
        if self.friction:
            new_speed = self._with_friction(speed, torque)
        if abs(new_speed) > rated and abs(new_speed) > abs(speed):
            new_speed = math.copysign(max(rated, abs(speed)), new_speed)
            torque = (new_speed - speed) * p.inertia_kg_m2 / self.dt  # only what reaches rated
        body_torque = -(new_speed - speed) * p.inertia_kg_m2 / self.dt
        self.speed_rad_s = new_speed
        return torque, body_torque

    def _with_friction(self, speed: float, torque: float) -> float:
        p = self.params
        coulomb = p.coulomb_friction_nm
        if abs(speed) <= p.stiction_speed_rad_s and abs(torque) <= coulomb:
            return 0.0  # stuck: the motor cannot break the static friction
        direction = speed if speed != 0.0 else torque
        friction = -p.viscous_friction_nm_s_per_rad * speed - math.copysign(coulomb, direction)
        new_speed = speed + (torque + friction) * self.dt / p.inertia_kg_m2
        if new_speed * direction < 0 and abs(torque) <= coulomb:
            return 0.0  # friction stops the wheel; it does not reverse it
        return new_speed


# pymunk's Body routes attribute writes through a generic __setattr__; calling the property
# setters directly halves the cost of the writes made every step.
_set_position = pymunk.Body.position.fset
_set_angle = pymunk.Body.angle.fset
_set_velocity = pymunk.Body.velocity.fset
_set_angular_velocity = pymunk.Body.angular_velocity.fset


class PlatformPhysics:
    """pymunk body of the platform with valves, wheel, floor and disturbances."""

    def __init__(self, params: PlatformParams, heightmap: Heightmap, options: PhysicsOptions):
        self.params = params
        self.options = options
        self.heightmap = heightmap
        self.dt = params.rates.physics_dt_s
        self.valves = ValveBank(params.thrusters, self.dt, options, TimingSlots.of(params))
        self.wheel = ReactionWheel(params.wheel, self.dt, options.wheel_friction)
        self.disturbances: list[Disturbance] = []
        self._space = pymunk.Space()
        self._space.gravity = (0.0, 0.0)
        self._space.damping = 1.0
        self._space.collision_slop = CONTACT_SLOP_M
        body = params.body
        self._body = pymunk.Body(body.mass_kg, body.yaw_inertia_kg_m2)
        shape = collision_shape(self._body, body)
        self._space.add(self._body, shape)
        self._body.position_func = self._integrate
        self._raised: BaseException | None = None
        self._others: list[tuple[SceneBody, pymunk.Body, pymunk.Shape]] = []
        self._other_states: dict[str, BodyState] = {}
        self._recorder = ContactRecorder(
            self._space,
            {shape: (params.name, body)},
            lambda: (self._steps + 1) * self.dt,
            self._keep,
        )
        units = params.thrusters.units
        self._valve_wrenches = [(*unit.direction, unit.torque_arm_m) for unit in units]
        self._slope_factor = -body.mass_kg * params.floor.gravity_m_s2
        self._mass_kg, self._inertia_kg_m2 = body.mass_kg, body.yaw_inertia_kg_m2
        self.reset((0.0,) * 6 + (params.wheel.start_speed_rad_s,), self.valves.thrust_n)

    def reset(
        self, state: Sequence[float], thrust_n: np.ndarray, others: Sequence[SceneBody] = ()
    ) -> None:
        """Place the platform at state [x, y, theta, xdot, ydot, thetadot, omega_rw], and
        `others` at their starts (the bodies of the last reset leave the floor)."""
        self._place_others(others)
        x, y, theta, vx, vy, omega, wheel_speed = (float(v) for v in state)
        body = self._body
        body.position = (x, y)
        body.angle = theta
        body.velocity = (vx, vy)
        body.angular_velocity = omega
        body.force = (0.0, 0.0)
        body.torque = 0.0
        self._space.reindex_shapes_for_body(body)
        self.wheel.speed_rad_s = wheel_speed
        self.valves.reset(thrust_n)
        self._thrusts: list[float] | None = None
        self._steps = 0
        self.time_s = 0.0
        self.wheel_torque_nm = 0.0
        self._read_state()

    def _place_others(self, others: Sequence[SceneBody]) -> None:
        names = [self.params.name, *(other.name for other in others)]
        if len(set(names)) < len(names):
            raise ValueError(f"the bodies of a scene need distinct names, got {names}")
        self._recorder.clear()
        for _, body, shape in self._others:
            self._space.remove(body, shape)
            del self._recorder.members[shape]
        self._others = []
        for other in others:
            body = pymunk.Body(other.body.mass_kg, other.body.yaw_inertia_kg_m2)
            shape = collision_shape(body, other.body)
            _write_body(body, *other.start)
            body.position_func = lambda body, dt, other=other: self._integrate_other(
                other, body, dt
            )
            self._space.add(body, shape)
            self._recorder.members[shape] = (other.name, other.body)
            self._others.append((other, body, shape))
        self._other_states = {other.name: other.start for other in others}
        self._new_contacts = self._new_dockings = 0

    def step(self, wheel_torque_command_nm: float) -> None:
        """Advance one physics step with the latched valve command and a wheel torque."""
        t0, t1 = self.time_s, (self._steps + 1) * self.dt
        impulse_x = impulse_y = impulse_tau = 0.0
        for disturbance in self.disturbances:  # first: a failing profile changes nothing
            jx, jy, jtau = disturbance.impulse(t0, t1)
            impulse_x += jx
            impulse_y += jy
            impulse_tau += jtau
        thrusts = self.valves.advance()
        if thrusts is not self._thrusts:  # the valve bank returns the same list until it changes
            self._thrusts = thrusts
            fx = fy = torque = 0.0
            for thrust, (dx, dy, arm) in zip(thrusts, self._valve_wrenches):
                fx += dx * thrust
                fy += dy * thrust
                torque += arm * thrust
            self._valve_wrench = (fx, fy), torque
        self.wheel_torque_nm, wheel_body_torque = self.wheel.advance(wheel_torque_command_nm)
        slope_x, slope_y = self.heightmap.gradient(self._state[0], self._state[1])
        dt = self.dt
        valve_force, valve_torque = self._valve_wrench
        self._impulse_n_s = impulse_x, impulse_y
        self._held = (
            valve_force,
            (
                self._slope_factor * slope_x + impulse_x / dt,
                self._slope_factor * slope_y + impulse_y / dt,
            ),
            float(valve_torque + wheel_body_torque + impulse_tau / dt),
        )
        if self._others:
            self._step_scene(dt)
        else:
            self._move(self._body, dt)
        self._steps += 1
        self.time_s = self._steps * dt

    def _step_scene(self, dt: float) -> None:
        """One ``space.step`` of the scene: every body's exact step, the contacts."""
        contacts_before, dockings_before = len(self._recorder.events), len(self._recorder.dockings)
        self._space.step(dt)  # the position callbacks move the bodies
        self._new_contacts, self._new_dockings = contacts_before, dockings_before
        if self._raised is not None:  # raised in a callback: carried out of pymunk's C
            raised, self._raised = self._raised, None
            raise raised
        self._moved = self._state  # before the contact solver's change (`felt`)
        self._read_state()  # the contact solver changed the velocities after the callbacks
        for other, body, _ in self._others:
            self._other_states[other.name] = _body_state(body)

    def _move(self, body: pymunk.Body, dt: float, start: Sequence[float] | None = None) -> None:
        """The platform's exact step for the held inputs, from `start` (default: its state):
        the body's pose and velocity written, the state updated."""
        force_body, force_world, torque = self._held
        x, y, theta, vx, vy, omega = step_rigid_body(
            self._state[:6] if start is None else start,
            force_body,
            force_world,
            torque,
            dt,
            self._mass_kg,
            self._inertia_kg_m2,
        )
        _write_body(body, x, y, theta, vx, vy, omega)
        self._state = (x, y, theta, vx, vy, omega, self.wheel.speed_rad_s)

    def _integrate(self, body: pymunk.Body, dt: float) -> None:
        """pymunk's position callback in a scene: `_move` from the pose its contact solver
        corrected. The body carries no force, so pymunk's own velocity update that follows
        leaves the velocity written as it is (no gravity, no damping). An exception raised
        here (a Ctrl-C among them) is kept for `step` to raise: pymunk's C callback would
        print it and drop it."""
        try:
            self._move(body, dt, corrected_start(body, dt))
        except BaseException as error:
            self._keep(error)

    def _integrate_other(self, other: SceneBody, body: pymunk.Body, dt: float) -> None:
        """Another body's position callback: the exact step under its floor slope force."""
        try:
            start = corrected_start(body, dt)
            slope_x, slope_y = self.heightmap.gradient(start[0], start[1])
            weight = -other.body.mass_kg * self.params.floor.gravity_m_s2
            moved = step_rigid_body(
                start,
                (0.0, 0.0),
                (weight * slope_x, weight * slope_y),
                0.0,
                dt,
                other.body.mass_kg,
                other.body.yaw_inertia_kg_m2,
            )
            _write_body(body, *moved)
        except BaseException as error:
            self._keep(error)

    def _keep(self, error: BaseException) -> None:
        """Keep the first exception raised in a pymunk callback for `step` to raise."""
        if self._raised is None:
            self._raised = error

    @property
    def felt(self) -> tuple[float, float, float]:
        """What an IMU at the body's centre felt during the last `step` (read after one),
        each the mean over the step: the yaw rate (rad/s) and the specific force (m/s^2,
        body frame x, y).

        The specific force is the valves' force (held in the body frame), the disturbances'
        pushes and the contacts' impulses (world frame, turned into the body frame at the
        step's end), over the mass. Not the floor's slope force: that is gravity along the
        floor, which an accelerometer riding parallel to the floor does not feel, as it
        does not feel the weight the air bearing carries.
        """
        scene = bool(self._others)
        moved = self._moved if scene else self._state  # the step's motion, contacts aside
        dt, mass = self.dt, self._mass_kg
        jx, jy = self._impulse_n_s
        push_x, push_y = jx / (dt * mass), jy / (dt * mass)
        if scene:
            push_x += (self._state[3] - moved[3]) / dt
            push_y += (self._state[4] - moved[4]) / dt
        force_body, _, torque = self._held
        return felt_at_centre(
            moved[2], moved[5], force_body, (push_x, push_y), torque, mass, self._inertia_kg_m2, dt
        )

    @property
    def others(self) -> dict[str, BodyState]:
        """Each other body's state (x, y, yaw unwrapped, x rate, y rate, yaw rate), by name."""
        return self._other_states

    @property
    def contacts(self) -> list[ContactEvent]:
        """The contacts that began since reset, in order."""
        return self._recorder.events

    @property
    def new_contacts(self) -> list[ContactEvent]:
        """The contacts that began at the last step."""
        return self._recorder.events[self._new_contacts :]

    @property
    def dockings(self) -> list[DockingEvent]:
        """Each meeting of a probe with a receptacle since reset, in order."""
        return self._recorder.dockings

    @property
    def new_dockings(self) -> list[DockingEvent]:
        """The meetings of a probe with a receptacle at the last step."""
        return self._recorder.dockings[self._new_dockings :]

    def _read_state(self) -> None:
        self._state = (*_body_state(self._body), self.wheel.speed_rad_s)

    @property
    def state(self) -> tuple[float, float, float, float, float, float, float]:
        """True state [x, y, theta, xdot, ydot, thetadot, omega_rw]; theta unwrapped."""
        return self._state


def _body_state(body: pymunk.Body) -> BodyState:
    (x, y), (vx, vy) = body.position, body.velocity
    return x, y, body.angle, vx, vy, body.angular_velocity


def _write_body(
    body: pymunk.Body, x: float, y: float, yaw: float, vx: float, vy: float, spin: float
) -> None:
    """Set `body`'s pose and velocity (the counterpart of `_body_state`)."""
    _set_position(body, (x, y))
    _set_angle(body, yaw)
    _set_velocity(body, (vx, vy))
    _set_angular_velocity(body, spin)
