"""The platform's physics: pymunk rigid body, valves, reaction wheel, floor slope.

One `PlatformPhysics.step()` advances one physics step (1 / physics_hz, 10 ms by default):

1. valves (`ValveBank`): the command latched for the current 100 ms slot, shifted by the
   valve delay (fractional steps give fractional thrust), each valve's thrust (nominal, or
   drawn per episode with the spread; optional decay on long pulses); open time and
   impulse are accounted per valve;
2. wheel (`ReactionWheel`): motor torque within its limit, none past rated speed, optional
   viscous/Coulomb friction and stiction; the body gets minus the wheel's momentum change;
3. pymunk: each open valve's force at its mount point, the floor's slope force
   ``-m g grad h`` at the centre, disturbance impulses, the wheel reaction torque; one
   ``space.step(dt)`` (semi-implicit Euler, no damping, no gravity in the plane).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymunk

from ff_gym.disturbances import Disturbance
from ff_gym.floor import Heightmap
from ff_gym.params import PlatformParams, ThrusterParams, WheelParams


@dataclass(frozen=True)
class PhysicsOptions:
    """Fidelity switches; all off gives the paper's ideal model (eq. 3)."""

    thrust_spread: bool = False
    thrust_decay: bool = False
    valve_delay_s: float = 0.0
    wheel_friction: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.valve_delay_s) and self.valve_delay_s >= 0):
            raise ValueError(f"valve_delay_s must be finite and >= 0, got {self.valve_delay_s}")


class ValveBank:
    """Binary valves held for whole slots, with delay, per-valve thrust and accounting."""

    def __init__(self, thrusters: ThrusterParams, physics_dt_s: float, options: PhysicsOptions):
        self.params = thrusters
        self.dt = physics_dt_s
        self.options = options
        delay_steps = options.valve_delay_s / physics_dt_s
        self._delay_whole = math.floor(delay_steps + 1e-9)
        self._delay_fraction = max(delay_steps - self._delay_whole, 0.0)
        self.reset(np.full(thrusters.count, thrusters.nominal_thrust_n))

    def reset(self, thrust_n: np.ndarray) -> None:
        count = self.params.count
        self.thrust_n = [float(f) for f in thrust_n]
        closed = (False,) * count
        self._history = deque([closed] * (self._delay_whole + 2), maxlen=self._delay_whole + 2)
        self.commanded = closed
        self.open_fraction = [0.0] * count
        self.open_duration_s = [0.0] * count  # time each valve has been open without pause
        self.open_time_s = [0.0] * count
        self.impulse_n_s = [0.0] * count
        self.thrust_now_n = [0.0] * count

    def command(self, valves: Sequence[bool]) -> None:
        """Latch the command for the slot that starts now."""
        self.commanded = tuple(valves)

    def advance(self) -> list[float]:
        """Thrust (N) of each valve averaged over this step; updates the accounting."""
        history = self._history
        history.append(self.commanded)
        current = history[-1 - self._delay_whole]
        previous = history[-2 - self._delay_whole]
        lag = self._delay_fraction
        dt = self.dt
        decay = self.options.thrust_decay
        thrust_now = self.thrust_now_n
        for i in range(self.params.count):
            fraction = (lag * previous[i] + (1.0 - lag) * current[i]) if lag else float(current[i])
            self.open_fraction[i] = fraction
            if fraction == 0.0:
                self.open_duration_s[i] = 0.0
                thrust_now[i] = 0.0
                continue
            thrust = self.thrust_n[i]
            if decay:
                thrust *= self._decay_factor(self.open_duration_s[i])
            self.open_duration_s[i] += fraction * dt
            thrust_now[i] = thrust * fraction
            self.open_time_s[i] += fraction * dt
            self.impulse_n_s[i] += thrust * fraction * dt
        return thrust_now

    def _decay_factor(self, open_duration_s: float) -> float:
        params = self.params
        late = open_duration_s - params.decay_hold_s
        if late <= 0:
            return 1.0
        floor = params.decay_floor_fraction
        return floor + (1.0 - floor) * math.exp(-late / params.decay_time_constant_s)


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


class PlatformPhysics:
    """pymunk body of the platform with valves, wheel, floor and disturbances."""

    def __init__(self, params: PlatformParams, heightmap: Heightmap, options: PhysicsOptions):
        self.params = params
        self.options = options
        self.heightmap = heightmap
        self.dt = params.rates.physics_dt_s
        self.valves = ValveBank(params.thrusters, self.dt, options)
        self.wheel = ReactionWheel(params.wheel, self.dt, options.wheel_friction)
        self.disturbances: list[Disturbance] = []
        self.time_s = 0.0
        self._space = pymunk.Space()
        self._space.gravity = (0.0, 0.0)
        self._space.damping = 1.0
        body = params.body
        self._body = pymunk.Body(body.mass_kg, body.yaw_inertia_kg_m2)
        self._space.add(self._body, pymunk.Circle(self._body, body.radius_m))
        self._valve_forces = [tuple(unit.direction) for unit in params.thrusters.units]
        self._valve_points = [tuple(unit.mount_point) for unit in params.thrusters.units]
        self._slope_factor = -body.mass_kg * params.floor.gravity_m_s2
        self.wheel_torque_nm = 0.0

    def reset(self, state: Sequence[float], thrust_n: np.ndarray) -> None:
        """Place the platform at state [x, y, theta, xdot, ydot, thetadot, omega_rw]."""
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
        self.time_s = 0.0
        self.wheel_torque_nm = 0.0

    def step(self, wheel_torque_command_nm: float) -> None:
        """Advance one physics step with the latched valve command and a wheel torque."""
        t0, t1 = self.time_s, self.time_s + self.dt
        body = self._body
        impulse_x = impulse_y = impulse_tau = 0.0
        for disturbance in self.disturbances:  # first: a failing profile changes nothing
            jx, jy, jtau = disturbance.impulse(t0, t1)
            impulse_x += jx
            impulse_y += jy
            impulse_tau += jtau
        thrusts = self.valves.advance()
        self.wheel_torque_nm, wheel_body_torque = self.wheel.advance(wheel_torque_command_nm)
        position = body.position
        slope_x, slope_y = self.heightmap.gradient(position.x, position.y)
        dt = self.dt
        body.force = (
            self._slope_factor * slope_x + impulse_x / dt,
            self._slope_factor * slope_y + impulse_y / dt,
        )
        body.torque = wheel_body_torque + impulse_tau / dt
        for thrust, (dx, dy), point in zip(thrusts, self._valve_forces, self._valve_points):
            if thrust:
                body.apply_force_at_local_point((dx * thrust, dy * thrust), point)
        self._space.step(dt)
        self.time_s = t1

    @property
    def state(self) -> tuple[float, float, float, float, float, float, float]:
        """True state [x, y, theta, xdot, ydot, thetadot, omega_rw]; theta unwrapped."""
        body = self._body
        (x, y), (vx, vy) = body.position, body.velocity
        return x, y, body.angle, vx, vy, body.angular_velocity, self.wheel.speed_rad_s
