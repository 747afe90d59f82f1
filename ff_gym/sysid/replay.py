"""Replay: a logged run re-simulated with a platform file, and where model and log part.

`simulate_logged_inputs` is the model of a `FlightRecord`: eq. 3 stepped as the plant steps
it (`ff_gym.rigid_body.step_rigid_body`; valves delayed as `ff_gym.physics.ValveBank`
delays them, fractional steps giving fractional thrust; the floor's slope force at the
step's start), many rows at once, each row with its own start sample, initial state and
parameters (valve thrusts, mass, yaw inertia, valve delay, an added floor tilt and,
optionally, the valves' directions and torque arms; without them, the platform file's). The
wheel enters as the torque it puts on the body, one value per step (`wheel_body_torque_nm`).
Identification (`ff_gym.sysid.identification`) fits its parameters; `replay` holds them at a
platform file's and fits only the initial state.

`replay` simulates the whole record from one initial state: the logged pose at the first
sample and the velocity that best explains the first ``fit_s`` seconds (least squares), and
the wheel through the logged motor torques with the file's friction
(`ff_gym.physics.ReactionWheel`), from the speed that fits its logged samples best, and
afresh after each lost wheel sample (`_modelled_wheel`). Thrust decay is not modelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from ff_gym.floor import Heightmap
from ff_gym.imu import channel_constants
from ff_gym.model import PlatformModel
from ff_gym.params import PlatformParams
from ff_gym.physics import ReactionWheel
from ff_gym.rigid_body import step_rigid_body
from ff_gym.sysid.flight_record import FlightRecord, FlightRecordError
from ff_gym.vector.physics import BatchedFloors

VELOCITY_WINDOW_S = 0.5  # smoothing window of velocities derived from logged poses
# finite-difference steps of an initial state (m, m, rad, m/s, m/s, rad/s)
INITIAL_STATE_STEPS = np.array([1e-5, 1e-5, 1e-5, 1e-6, 1e-6, 1e-6])


@dataclass(frozen=True)
class RowParameters:
    """Model parameters, one row each: ``thrust_n`` (R, n) N, ``mass_kg`` (R,),
    ``yaw_inertia_kg_m2`` (R,), ``valve_delay_s`` (R,), ``tilt`` (R, 2) floor gradient added
    to the heightmap's (dh/dx, dh/dy), and the valves' geometry: body-frame unit
    ``directions`` (R, n, 2) and ``torque_arms_m`` (R, n) (yaw torque per newton, m), both
    or neither (None: the platform file's for every row, stepped as one matrix product)."""

    thrust_n: np.ndarray
    mass_kg: np.ndarray
    yaw_inertia_kg_m2: np.ndarray
    valve_delay_s: np.ndarray
    tilt: np.ndarray
    directions: np.ndarray | None = None
    torque_arms_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        if (self.directions is None) != (self.torque_arms_m is None):
            raise ValueError("RowParameters: give both directions and torque_arms_m, or neither")

    @classmethod
    def of_platform(cls, params: PlatformParams, rows: int = 1) -> RowParameters:
        """The platform file's values in `rows` rows, no added tilt, its geometry."""
        thrusters, body = params.thrusters, params.body
        return cls(
            np.tile(np.array(thrusters.thrust_per_valve_n), (rows, 1)),
            np.full(rows, body.mass_kg),
            np.full(rows, body.yaw_inertia_kg_m2),
            np.full(rows, thrusters.valve_delay_s),
            np.zeros((rows, 2)),
        )


def wheel_body_torque_nm(wheel_speed_rad_s: np.ndarray, params: PlatformParams) -> np.ndarray:
    """Torque (N m) the wheel puts on the body during each step, from its speed at each
    sample: minus its momentum change (sample 0: zero), as `ff_gym.physics` applies it."""
    torque = np.zeros(len(wheel_speed_rad_s))
    dt = params.rates.physics_dt_s
    torque[1:] = -np.diff(wheel_speed_rad_s) * params.wheel.inertia_kg_m2 / dt
    return torque


def simulate_logged_inputs(
    record: FlightRecord,
    params: PlatformParams,
    heightmap: Heightmap | None,
    wheel_torque_nm: np.ndarray,
    starts: np.ndarray,
    length: int,
    initial: np.ndarray,
    rows: RowParameters,
) -> np.ndarray:
    """States (R, length + 1, 6) (x, y, theta, xdot, ydot, thetadot) at samples
    ``starts[r] .. starts[r] + length`` of each row r from its `initial` state (R, 6) at
    sample ``starts[r]``, through the record's valves and `wheel_torque_nm` (the wheel's
    torque on the body per step, `wheel_body_torque_nm`), on `heightmap` (None: level) plus
    each row's tilt."""
    model = PlatformModel(params)
    directions, arms = model.thruster_directions, model.thruster_torque_arms_m
    per_row = rows.directions is not None
    dt = params.rates.physics_dt_s
    count = len(starts)
    delay_steps = rows.valve_delay_s / dt
    whole = np.floor(delay_steps + 1e-9).astype(np.intp)
    lag = np.maximum(delay_steps - whole, 0.0)[:, None]
    pad = int(whole.max(initial=0)) + 1  # closed valves before the record's first sample
    valves = np.vstack([np.zeros((pad, record.valves.shape[1])), record.valves.astype(float)])
    floors = _floor_gradient(heightmap, count)
    weight = -rows.mass_kg * params.floor.gravity_m_s2
    state = tuple(np.array(initial[:, i], dtype=float) for i in range(6))
    out = np.empty((count, length + 1, 6))
    out[:, 0] = initial
    for j in range(length):
        k = starts + j + 1  # the step that ends at sample k
        current = valves[k - whole + pad]
        previous = valves[k - whole - 1 + pad]
        thrust = rows.thrust_n * ((1.0 - lag) * current + lag * previous)
        if per_row:
            force_body = np.einsum("rn,rnk->rk", thrust, rows.directions)
            torque = np.einsum("rn,rn->r", thrust, rows.torque_arms_m) + wheel_torque_nm[k]
        else:
            force_body = thrust @ directions
            torque = thrust @ arms + wheel_torque_nm[k]
        slope_x, slope_y = floors(state[0], state[1])
        force_world = (
            weight * (slope_x + rows.tilt[:, 0]),
            weight * (slope_y + rows.tilt[:, 1]),
        )
        state = step_rigid_body(
            state,
            (force_body[:, 0], force_body[:, 1]),
            force_world,
            torque,
            dt,
            rows.mass_kg,
            rows.yaw_inertia_kg_m2,
            np,
        )
        out[:, j + 1] = np.column_stack(state)
    return out


def _floor_gradient(heightmap: Heightmap | None, count: int):
    """(x, y) -> the heightmap's (dh/dx, dh/dy) at each row's position."""
    if heightmap is None or not np.any(heightmap.heights_m - heightmap.heights_m.flat[0]):
        zeros = np.zeros(count)
        return lambda x, y: (zeros, zeros)
    floors = BatchedFloors(count, heightmap)
    floors.set_heightmap(np.arange(count), heightmap)
    return floors.gradient


def pose_velocities(record: FlightRecord) -> np.ndarray:
    """Velocities (T, 3) (xdot, ydot, thetadot) from the logged poses: Savitzky-Golay
    derivative over `VELOCITY_WINDOW_S`, missing samples interpolated."""
    times = record.times_s
    filled = np.empty_like(record.pose)
    for axis in range(3):
        values = record.pose[:, axis]
        valid = np.isfinite(values)
        filled[:, axis] = np.interp(times, times[valid], values[valid])
    longest = record.steps if record.steps % 2 else record.steps - 1
    window = min(max(5, round(VELOCITY_WINDOW_S / record.dt_s) | 1), longest)
    return savgol_filter(filled, window, 2, deriv=1, delta=record.dt_s, axis=0)


def pose_residuals(
    measured: np.ndarray, simulated: np.ndarray, params: PlatformParams
) -> np.ndarray:
    """Measured minus simulated pose, each axis divided by its sensor noise std (NaN
    where no sample came becomes 0)."""
    sensors = params.sensors
    sigma = np.sqrt(
        [
            sensors.pose_position_variance_m2,
            sensors.pose_position_variance_m2,
            sensors.pose_yaw_variance_rad2,
        ]
    )
    return np.nan_to_num((measured - simulated[..., :3]) / np.maximum(sigma, 1e-12))


@dataclass(frozen=True)
class Replay:
    """A record and its re-simulation: ``states`` (T, 6) simulated body states,
    ``wheel_speed_rad_s`` (T,) simulated wheel, ``logged_velocities`` (T, 3) from the
    logged poses (`pose_velocities`), ``initial_state`` (7,) the state it started from."""

    record: FlightRecord
    params: PlatformParams
    states: np.ndarray
    wheel_speed_rad_s: np.ndarray
    logged_velocities: np.ndarray
    initial_state: np.ndarray

    @property
    def position_residual_m(self) -> np.ndarray:
        """Distance (T,) between logged and simulated position (NaN: no sample)."""
        delta = self.record.pose[:, :2] - self.states[:, :2]
        return np.hypot(delta[:, 0], delta[:, 1])

    @property
    def yaw_residual_rad(self) -> np.ndarray:
        return self.record.pose[:, 2] - self.states[:, 2]

    @property
    def wheel_residual_rad_s(self) -> np.ndarray:
        return self.record.wheel_speed_rad_s - self.wheel_speed_rad_s

    @property
    def gyro_residual_rad_s(self) -> np.ndarray | None:
        """The logged gyro minus the simulated yaw rate (T,) (NaN: no sample; None: no IMU
        in the log). The simulated rate is the end of each step's, the gyro's the mean
        over its interval, with its bias and scale-factor error."""
        imu = self.record.imu
        return None if imu is None else imu[:, 0] - self.states[:, 5]

    def summary(self) -> dict[str, object]:
        """Residual statistics (JSON-ready), next to the sensor noise they compare with."""
        sensors = self.params.sensors
        noise = {
            "position_m": math.sqrt(2 * sensors.pose_position_variance_m2),
            "yaw_rad": math.sqrt(sensors.pose_yaw_variance_rad2),
            "wheel_speed_rad_s": math.sqrt(sensors.wheel_speed_variance_rad2_s2),
        }
        residuals = {
            "position_m": self.position_residual_m,
            "yaw_rad": np.abs(self.yaw_residual_rad),
            "wheel_speed_rad_s": np.abs(self.wheel_residual_rad_s),
        }
        gyro = self.gyro_residual_rad_s
        if gyro is not None and sensors.imu is not None:
            residuals["gyro_rad_s"] = np.abs(gyro)
            dt = self.params.rates.physics_dt_s
            noise["gyro_rad_s"] = channel_constants(sensors.imu.gyro, dt, noise=True).white_std
        stats = {}
        for name, values in residuals.items():
            valid = values[np.isfinite(values)]
            rms = float(np.sqrt(np.mean(valid**2)))
            stats[name] = {
                "rms": rms,
                "max": float(np.max(valid)),
                "final": float(valid[-1]),
                "noise_rms": noise[name],
                "rms_over_noise": rms / noise[name] if noise[name] > 0 else None,
            }
        return {
            "log": self.record.source,
            "duration_s": self.record.duration_s,
            "samples": self.record.steps,
            "missing_pose_samples": int(np.sum(~np.isfinite(self.record.pose[:, 0]))),
            "valve_source": self.record.valve_source,
            "platform": self.params.name,
            "initial_state": self.initial_state.tolist(),
            "residuals": stats,
        }


def replay(
    record: FlightRecord,
    params: PlatformParams,
    heightmap: Heightmap | None = None,
    fit_s: float = 20.0,
) -> Replay:
    """Re-simulate `record` with `params` on `heightmap` (None: level); see the module
    docstring. Raises `FlightRecordError` for a record too short to replay."""
    dt = record.dt_s
    if not math.isclose(dt, params.rates.physics_dt_s, rel_tol=1e-9):
        raise FlightRecordError(
            f"{record.source}: logged at a {dt * 1e3:g} ms step, the platform file's step "
            f"is {params.rates.physics_dt_s * 1e3:g} ms"
        )
    if record.steps < 10 or not np.isfinite(record.pose[0]).all():
        raise FlightRecordError(f"{record.source}: too short to replay (needs a first pose)")
    wheel = _modelled_wheel(record, params)
    torque = wheel_body_torque_nm(wheel, params)
    velocities = pose_velocities(record)
    fit_steps = min(record.steps - 1, max(10, round(fit_s / dt)))
    measured = record.pose[: fit_steps + 1]

    def simulate(initial: np.ndarray, steps: int) -> np.ndarray:
        count = len(initial)
        rows = RowParameters.of_platform(params, count)
        starts = np.zeros(count, dtype=np.intp)
        return simulate_logged_inputs(
            record, params, heightmap, torque, starts, steps, initial, rows
        )

    def residuals(initial: np.ndarray) -> np.ndarray:
        return pose_residuals(measured, simulate(initial[None], fit_steps)[0], params).ravel()

    def jacobian(initial: np.ndarray) -> np.ndarray:  # forward differences in one batch
        batch = np.repeat(initial[None], 7, axis=0)
        batch[1:] += np.diag(INITIAL_STATE_STEPS)
        columns = pose_residuals(measured, simulate(batch, fit_steps), params)
        return ((columns[1:] - columns[0]).reshape(6, -1) / INITIAL_STATE_STEPS[:, None]).T

    guess = np.concatenate([record.pose[0], velocities[0]])
    fitted = least_squares(residuals, guess, jac=jacobian, x_scale=1e3 * INITIAL_STATE_STEPS).x
    states = simulate(fitted[None], record.steps - 1)[0]
    return Replay(record, params, states, wheel, velocities, np.append(fitted, wheel[0]))


def _modelled_wheel(record: FlightRecord, params: PlatformParams) -> np.ndarray:
    """Wheel speed (T,) through the logged motor torques. A wheel sample that did not arrive
    took its step's torque with it, so the model restarts at the first logged sample after
    a lost one (and at the first of all); each such segment starts from the speed that fits
    its logged samples best (the first sample plus the segment's mean residual: one sample
    alone would carry its sensor noise through the whole segment)."""
    speeds = record.wheel_speed_rad_s
    logged = np.isfinite(speeds)
    if not logged.any():
        raise FlightRecordError(f"{record.source}: no wheel speed sample")
    restarts = np.flatnonzero(logged & ~np.concatenate([[False], logged[:-1]]))
    ends = [*restarts[1:], record.steps]
    out = np.empty(record.steps)
    out[: restarts[0]] = speeds[restarts[0]]

    def run(start: int, end: int, speed: float) -> np.ndarray:
        wheel = ReactionWheel(params.wheel, record.dt_s, friction=True)
        wheel.speed_rad_s = speed
        segment = [speed]
        for k in range(start + 1, end):
            wheel.advance(float(record.wheel_torque_nm[k]))
            segment.append(wheel.speed_rad_s)
        return np.array(segment)

    for start, end in zip(restarts, ends):
        first = run(start, end, float(speeds[start]))
        inside = logged[start:end]
        offset = float(np.mean(speeds[start:end][inside] - first[inside]))
        out[start:end] = run(start, end, float(speeds[start]) + offset)
    return out
