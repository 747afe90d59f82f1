"""The identification maneuver: a policy that makes a platform's parameters observable.

`ExcitationPolicy` acts on the env's observation like every policy (`baselines.policies`),
so ``ff-gym excite`` runs it unchanged in simulation, on the emulator and on the platform,
behind every safety bound of the env it runs on. Each valve slot it commands:

- **a hold**: a PD law on the estimated state (`baselines.policies.slot.SlotPolicy`: the
  paper's Kalman filter) toward a setpoint that visits the corners of a square
  of side ``square_m`` around the start, ``dwell_s`` at each, with the yaw setpoint
  alternating by ``yaw_swing_rad``; or, with ``survey_x_m`` and ``survey_y_m`` both > 0, a
  **floor survey**: the setpoint sweeps a rectangle of that size centred on the start in
  lanes along x ``lane_spacing_m`` apart, at ``survey_speed_m_s`` (with its velocity fed
  forward), there and back, the yaw setpoint alternating by lane, so the logs cover the
  floor a heightmap is identified on. The commanded acceleration is bounded by
  ``max_acceleration_m_s2`` and the speed by ``max_speed_m_s``. The wrench goes to the valves
  as in the reference stack: least-squares thrusts, negative ones moved to the opposite valve
  (`baselines.control.modulator.ThrustRedistribution`), Sigma-Delta pulses;
- **probe pulses**: one valve more for one slot every ``probe_every_slots`` slots, the
  valves in turn, so that each valve fires alone many times (its thrust, and with the
  wheel's known torque the mass and inertia, become separable);
- **a wheel torque square wave**: ``+wheel_torque_nm``, 0, ``-wheel_torque_nm``, 0, each
  for ``wheel_phase_s``: a known torque on the body (the yaw inertia) and coasting phases
  (the wheel's friction).

Which parameter each part identifies is in docs/sim2real.md.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from baselines.control.modulator import SigmaDeltaModulator, ThrustRedistribution
from baselines.policies.slot import SlotPolicy
from ff_gym.geometry import world_to_body
from ff_gym.model import PlatformModel


@dataclass(frozen=True)
class ExcitationSettings:
    """The maneuver's shape; SI units. See the module docstring."""

    square_m: float = 1.0
    dwell_s: float = 20.0
    yaw_swing_rad: float = 0.4
    position_gain_1_s2: float = 0.04
    velocity_gain_1_s: float = 0.3
    yaw_gain_1_s2: float = 0.08
    yaw_rate_gain_1_s: float = 0.5
    max_acceleration_m_s2: float = 0.05
    max_speed_m_s: float = 0.1
    probe_every_slots: int = 7
    wheel_torque_nm: float = 0.2
    wheel_phase_s: float = 4.0
    settle_s: float = 2.0  # hold still at the start first: the initial state
    survey_x_m: float = 0.0
    survey_y_m: float = 0.0
    lane_spacing_m: float = 0.5
    survey_speed_m_s: float = 0.08

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"excitation {name} must be finite and >= 0, got {value}")
        if self.probe_every_slots < 1 or self.wheel_phase_s <= 0 or self.dwell_s <= 0:
            raise ValueError("excitation probe_every_slots, wheel_phase_s, dwell_s must be > 0")
        if self.surveys and not (self.lane_spacing_m > 0 and self.survey_speed_m_s > 0):
            raise ValueError("a survey's lane_spacing_m and survey_speed_m_s must be > 0")

    @property
    def surveys(self) -> bool:
        """True when the hold sweeps the survey rectangle instead of the square."""
        return self.survey_x_m > 0 and self.survey_y_m > 0

    def survey_path(self) -> np.ndarray:
        """The survey's lanes as a closed polyline (K, 2) of offsets from the start (m):
        along x on each lane, y stepping by at most ``lane_spacing_m``, then back."""
        lanes = max(2, math.ceil(self.survey_y_m / self.lane_spacing_m) + 1)
        half_x, half_y = self.survey_x_m / 2, self.survey_y_m / 2
        points = []
        for k, y in enumerate(np.linspace(-half_y, half_y, lanes)):
            ends = (-half_x, half_x) if k % 2 == 0 else (half_x, -half_x)
            points += [(ends[0], y), (ends[1], y)]
        there = np.array(points)
        return np.vstack([there, there[-2::-1]])


class ExcitationPolicy(SlotPolicy):
    """The maneuver of the module docstring on `env` (its nominal platform file)."""

    def __init__(self, env: Any, settings: ExcitationSettings | None = None):
        self.settings = settings = settings or ExcitationSettings()
        self.params = params = env.unwrapped.nominal_params
        limit = params.wheel.torque_limit_nm
        if settings.wheel_torque_nm > limit:
            raise ValueError(
                f"excitation wheel_torque_nm {settings.wheel_torque_nm} exceeds the wheel's "
                f"torque limit {limit} N m"
            )
        super().__init__(env, params)
        self._allocation = np.linalg.pinv(PlatformModel(params).body_wrench_matrix[:, 1:])
        if settings.surveys:
            self._path = settings.survey_path()
            steps = np.hypot(*np.diff(self._path, axis=0).T)
            self._path_lengths = np.concatenate([[0.0], np.cumsum(steps)])
            self._lanes_y = np.unique(self._path[:, 1])
        self._redistribute = ThrustRedistribution.for_platform(params)
        self._count = params.thrusters.count

    def describe(self) -> dict[str, Any]:
        return {"policy": "excitation", **asdict(self.settings)}

    def episode_stats(self) -> dict[str, Any]:
        return {}

    def reset(self, observation: np.ndarray, info: dict[str, Any] | None = None) -> None:
        super().reset(observation, info)
        self._start = np.array(observation[:3], dtype=float)
        self._modulator = SigmaDeltaModulator.for_platform(self.params)

    def setpoint(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(x, y, yaw) the hold steers to at `time_s` and its velocity (xdot, ydot): the
        start while settling, then the square's corners in turn or the survey's lanes."""
        s = self.settings
        if time_s < s.settle_s:
            return self._start, np.zeros(2)
        if s.surveys:
            return self._survey_setpoint(s.survey_speed_m_s * (time_s - s.settle_s))
        corner = int((time_s - s.settle_s) // s.dwell_s) % 4
        offsets = ((0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5), (0.5, -0.5))[corner]
        swing = s.yaw_swing_rad * (1 if corner % 2 == 0 else -1)
        dx, dy = (s.square_m * offset for offset in offsets)
        return self._start + np.array([dx, dy, swing]), np.zeros(2)

    def _survey_setpoint(self, distance_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The point `distance_m` along the survey's closed path, and its velocity."""
        path, lengths = self._path, self._path_lengths
        distance = distance_m % lengths[-1]
        k = min(int(np.searchsorted(lengths, distance, side="right")) - 1, len(path) - 2)
        step = path[k + 1] - path[k]
        direction = step / np.hypot(*step)
        position = path[k] + direction * (distance - lengths[k])
        lane = int(np.argmin(np.abs(self._lanes_y - position[1])))
        swing = self.settings.yaw_swing_rad * (1 if lane % 2 == 0 else -1)
        pose = self._start + np.array([position[0], position[1], swing])
        return pose, direction * self.settings.survey_speed_m_s

    def wheel_torque_nm(self, time_s: float) -> float:
        """The square wave: +torque, 0, -torque, 0, each for ``wheel_phase_s``."""
        s = self.settings
        if time_s < s.settle_s:
            return 0.0
        phase = int((time_s - s.settle_s) // s.wheel_phase_s) % 4
        return (s.wheel_torque_nm, 0.0, -s.wheel_torque_nm, 0.0)[phase]

    def _decide(
        self, observation: np.ndarray, time_s: float
    ) -> tuple[float, tuple[bool, ...], np.ndarray]:
        s = self.settings
        x, y, theta, vx, vy, omega, _ = self.estimator.state
        goal, goal_velocity = self.setpoint(time_s)
        acceleration = s.position_gain_1_s2 * (goal[:2] - (x, y)) + s.velocity_gain_1_s * (
            goal_velocity - (vx, vy)
        )
        speed = math.hypot(vx, vy)
        if speed > s.max_speed_m_s:  # only brake past the speed bound
            acceleration = -s.velocity_gain_1_s * np.array((vx, vy))
        norm = float(np.hypot(*acceleration))
        if norm > s.max_acceleration_m_s2:
            acceleration *= s.max_acceleration_m_s2 / norm
        angular = s.yaw_gain_1_s2 * (goal[2] - theta) - s.yaw_rate_gain_1_s * omega
        body = self.params.body
        force_x, force_y = world_to_body(*(body.mass_kg * acceleration), theta, math)
        wheel_torque = self.wheel_torque_nm(time_s)
        torque = body.yaw_inertia_kg_m2 * angular + wheel_torque  # the wheel pushes back
        thrust = self._redistribute(self._allocation @ np.array([force_x, force_y, torque]))
        valves = list(self._modulator.step(thrust))
        if time_s >= s.settle_s and self._slot % s.probe_every_slots == 0:
            valves[(self._slot // s.probe_every_slots) % self._count] = True
        valves = tuple(bool(v) for v in valves)
        return wheel_torque, valves, self.action_form.encode(wheel_torque, valves)
