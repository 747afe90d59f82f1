"""Pose error and step time of the plant's integration against pymunk's own, same run.

Both step the same `PlatformPhysics` inputs (random valve slots at a given duty, random
wheel torque, flat floor, every imperfection off) for 60 s: the plant as it ships (the
exact step of `ff_gym.rigid_body` in pymunk's position callback) and the same body moved by
pymunk's own integrator (the world-frame force and torque handed to pymunk each step). Each is
held against eq. 3 integrated by RK4 with 2 substeps per physics step
(tests/ff_gym/test_physics.py bounds its own error). The errors are the worst over the
seeds, per valve duty (also in mm and mrad) and over both duties (``_max``). Step times
are the best of R interleaved runs; they depend on the machine, so ``step_time_ratio``
(the shipped step's over pymunk's own, same run) and ``reference_loop_s``
(`benchmarks.publish.reference_loop_s`, same run) come with them.
Prints one JSON object; with ``--doc`` also writes ``docs/results/integration_accuracy.json``
(quoted in docs/architecture.md, "Decisions")::

    python -m benchmarks.integration_accuracy --doc [--seeds 5] [--repeats 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np
import pymunk

from benchmarks.publish import LOOP_ITERATIONS, add_doc_option, publish, reference_loop_s
from ff_gym.floor import flat_heightmap
from ff_gym.geometry import body_to_world
from ff_gym.model import PlatformModel
from ff_gym.params import load_platform
from ff_gym.physics import PhysicsOptions, PlatformPhysics

PARAMS = load_platform()
MODEL = PlatformModel(PARAMS)
DT = PARAMS.rates.physics_dt_s
SLOT = PARAMS.rates.steps_per_valve_slot
NOMINAL = np.full(PARAMS.thrusters.count, PARAMS.thrusters.nominal_thrust_n)
START = (0.2, -0.4, 0.3, 0.01, -0.02, 0.05, PARAMS.wheel.start_speed_rad_s)


class PymunkIntegratedPhysics(PlatformPhysics):
    """The same plant, moved by pymunk's own integrator (the speed and accuracy reference)."""

    def __init__(self) -> None:
        super().__init__(PARAMS, flat_heightmap(PARAMS.floor), PhysicsOptions())
        self._body.position_func = self._pymunk_position

    def _pymunk_position(self, body: pymunk.Body, dt: float) -> None:
        """The step's wrench at the step's start (as `apply_force_at_local_point` would
        give it), then pymunk's own position and velocity updates."""
        (fbx, fby), (fwx, fwy), torque = self._held
        fx, fy = body_to_world(fbx, fby, body.angle)
        body.force = (fx + fwx, fy + fwy)
        body.torque = torque
        pymunk.Body.update_position(body, dt)

    def step(self, wheel_torque_command_nm: float) -> None:
        super().step(wheel_torque_command_nm)
        body = self._body
        (x, y), (vx, vy) = body.position, body.velocity
        self._state = (x, y, body.angle, vx, vy, body.angular_velocity, self.wheel.speed_rad_s)


def inputs(seed: int, duty: float, seconds: float) -> tuple[list[tuple[bool, ...]], np.ndarray]:
    rng = np.random.default_rng(seed)
    slots = round(seconds * PARAMS.rates.valve_hz)
    valve_slots = [tuple(rng.random(PARAMS.thrusters.count) < duty) for _ in range(slots)]
    return valve_slots, rng.uniform(-0.3, 0.3, slots * SLOT)


def simulate(physics: PlatformPhysics, valve_slots, torques) -> tuple[np.ndarray, float]:
    """States along the run and the seconds the stepping took."""
    physics.reset(START, NOMINAL)
    states = [physics.state]
    start = time.perf_counter()
    for i, torque in enumerate(torques):
        if i % SLOT == 0:
            physics.valves.command(valve_slots[i // SLOT])
        physics.step(float(torque))
        states.append(physics.state)
    return np.array(states, dtype=float), time.perf_counter() - start


def rk4(valve_slots, torques, substeps: int = 2) -> np.ndarray:
    slots = np.repeat(np.array(valve_slots, dtype=float), SLOT, axis=0)[: len(torques)]
    inputs = np.column_stack((torques, NOMINAL * slots))
    return MODEL.integrate_held(START, inputs, DT, substeps)


def errors(states: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """Largest position (m) and yaw (rad) error along the run."""
    position = np.max(np.hypot(*(states[:, :2] - reference[:, :2]).T))
    return float(position), float(np.max(np.abs(states[:, 2] - reference[:, 2])))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5, help="best of R for step times")
    parser.add_argument("--seconds", type=float, default=60.0)
    add_doc_option(parser)
    args = parser.parse_args()
    plants = {
        "exact": PlatformPhysics(PARAMS, flat_heightmap(PARAMS.floor), PhysicsOptions()),
        "pymunk": PymunkIntegratedPhysics(),
    }
    result: dict[str, Any] = {"seconds": args.seconds, "seeds": args.seeds}
    for duty in (0.1, 0.5):
        print(f"{duty:.0%} valve duty: {args.seeds} seeds", file=sys.stderr, flush=True)
        worst = {name: [0.0, 0.0] for name in plants}
        for seed in range(args.seeds):
            valve_slots, torques = inputs(seed, duty, args.seconds)
            reference = rk4(valve_slots, torques)
            for name, physics in plants.items():
                position, yaw = errors(simulate(physics, valve_slots, torques)[0], reference)
                worst[name] = [max(worst[name][0], position), max(worst[name][1], yaw)]
        for name, (position, yaw) in worst.items():
            percent = round(duty * 100)  # keys without a dot: the docs' markers are dotted paths
            result[f"{name}_position_error_m_duty_{percent}"] = position
            result[f"{name}_yaw_error_rad_duty_{percent}"] = yaw
            result[f"{name}_position_error_mm_duty_{percent}"] = position * 1e3
            result[f"{name}_yaw_error_mrad_duty_{percent}"] = yaw * 1e3
            for key, value in (("position_error_m", position), ("yaw_error_rad", yaw)):
                result[f"{name}_{key}_max"] = max(result.get(f"{name}_{key}_max", 0.0), value)
    valve_slots, torques = inputs(0, 0.5, args.seconds)
    best = {name: float("inf") for name in plants}
    for _ in range(args.repeats):  # interleaved, so both see the same machine load
        for name, physics in plants.items():
            best[name] = min(best[name], simulate(physics, valve_slots, torques)[1])
    steps = len(torques)
    loop_s = reference_loop_s()
    result["exact_step_us"] = best["exact"] / steps * 1e6
    result["pymunk_step_us"] = best["pymunk"] / steps * 1e6
    result["step_time_ratio"] = best["exact"] / best["pymunk"]
    result["reference_loop_s"] = loop_s
    # one step against one iteration of the empty loop
    result["exact_step_over_loop_iteration"] = best["exact"] / steps / (loop_s / LOOP_ITERATIONS)
    publish("integration_accuracy", result, args.doc)


if __name__ == "__main__":
    main()
