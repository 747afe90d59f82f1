"""The docking task on a plant without true state: after the capture the env estimates the
latched stack (`ff_gym.env.FloatingPlatformEnv`, `ff_gym.tasks.docking.StackFrame`) and
still reports the platform's state, so the reference stack's hold succeeds there, where the
platform-only filter sees the held stack turning past the hold's bound.

The plant is the real `SimulatedPlant` (pymunk, sensors) with its true states hidden from
the env (`PlantStep.true_state` None, no ``bodies`` entry), as the link plant gives none: a
test double only in hiding those fields; the test keeps the hidden truth aside to check
the env's estimate against it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium as gym
import numpy as np

import ff_gym  # noqa: F401  (registers the ids)
from baselines.policies import load_policy
from ff_gym.estimation import StateEstimator
from ff_gym.plant import PlantStep
from ff_gym.scene import SceneBody, load_body
from ff_gym.simulated_plant import SimulatedPlant
from ff_gym.tasks.docking import HOLD, TARGET_FILE, TARGET_NAME

START = (0.0, 0.0, 0.0)
# A static target whose receptacle is 0.25 m ahead of REACSA's probe: the docking stack's
# final approach from its standoff (tests/hardware/test_docking_link.py's scenario).
AHEAD_OF_THE_PROBE = (0.85, 0.0, 0.0, 0.0, 0.0, 0.0)
BOUNDS = HOLD.final  # the hold's: speed 1 cm/s, yaw rate 0.5 deg/s


class TruthHiddenPlant:
    """`SimulatedPlant` whose steps carry no true state (kept in ``truth`` for the test)."""

    def __init__(self, plant: SimulatedPlant):
        self._plant = plant
        self.truth: tuple[float, ...] = ()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)

    def reset(self, rng: np.random.Generator, start: Any, episode: Any) -> PlantStep:
        return self._hidden(self._plant.reset(rng, start, episode))

    def step(self, torque_nm: float, valves: tuple[bool, ...] | None) -> PlantStep:
        return self._hidden(self._plant.step(torque_nm, valves))

    def _hidden(self, step: PlantStep) -> PlantStep:
        self.truth = step.true_state
        extra = {key: value for key, value in step.extra.items() if key != "bodies"}
        return dataclasses.replace(step, true_state=None, extra=extra)


def docking_from_the_standoff(**make: Any) -> tuple[Any, Any, np.ndarray]:
    """The dock env (`make`: gym.make's keyword arguments), reset on seed 1 with the
    target ahead of the probe, and the reference stack reset on it: env, policy, the first
    observation."""
    env = gym.make("FloatingPlatformDock-v0", **make)
    _, body = load_body(TARGET_FILE)
    target = SceneBody(TARGET_NAME, body, AHEAD_OF_THE_PROBE)
    observation, info = env.reset(seed=1, options={"start_state": START, "bodies": [target]})
    policy = load_policy("reference", env)
    policy.reset(observation, info)
    return env, policy, observation


def test_the_held_stack_is_judged_on_the_stacks_estimate_where_the_platforms_fails():
    env, policy, observation = docking_from_the_standoff(
        plant=lambda p: TruthHiddenPlant(SimulatedPlant(p))
    )
    base = env.unwrapped
    alone = StateEstimator(base.params)  # the env's filter before the capture, kept on
    alone.reset(observation[:4])
    frame = base.task.stack_frame(base.params)
    rows = []  # after the capture: time, the env's state, the platform-only one, the truth
    terminated = truncated = False
    while not (terminated or truncated):
        observation, _, terminated, truncated, info = env.step(policy(observation))
        alone.step(observation[:4], info["commanded_input"], fresh=info["measurement_fresh"])
        if info["docking"]["captured"]:
            rows.append((info["time_s"], info["state"], alone.state, base.plant.truth))
    assert terminated and info["is_success"], info["docking"]
    assert base._stack is not None and base._stack[0] == frame  # the docked stack's filter
    times = np.array([row[0] for row in rows])
    held = times > info["success_time_s"] - HOLD.hold_s  # the hold's 10 s, to its end
    estimated, platform_only, truth = (np.array([row[k] for row in rows]) for k in (1, 2, 3))

    def worst(states):  # the largest speed (m/s) and yaw rate (rad/s) in the hold
        return np.hypot(*states[held, 3:5].T).max(), np.abs(states[held, 5]).max()

    speed, rate = worst(estimated)
    assert speed <= BOUNDS.speed_m_s and rate <= BOUNDS.yaw_rate_rad_s
    assert worst(platform_only)[1] > BOUNDS.yaw_rate_rad_s  # it would not have held
    assert worst(truth)[1] <= BOUNDS.yaw_rate_rad_s  # the stack did rest
    # the reported state is the platform's (not the stack centre's, 0.13 m off it)
    assert math.hypot(*frame.offset_m) > 0.1
    assert np.hypot(*(estimated[:, :2] - truth[:, :2]).T).max() < 0.01
    assert np.abs(estimated[:, 2] - truth[:, 2]).max() < 0.01
    assert np.hypot(*(estimated[held, 3:5] - truth[held, 3:5]).T).max() < BOUNDS.speed_m_s
    assert np.abs(estimated[held, 5] - truth[held, 5]).max() < BOUNDS.yaw_rate_rad_s
    # the switch carried the estimate over: no jump at the capture's next step
    step_apart = np.hypot(*(estimated[1, :2] - estimated[0, :2]))
    assert step_apart < 0.002


def test_in_simulation_the_env_judges_on_the_true_state_and_builds_no_estimator():
    env, policy, observation = docking_from_the_standoff()
    base = env.unwrapped
    steps_captured = 0
    for _ in range(1200):  # to 1 s past the capture (about 10.6 s in)
        observation, _, terminated, truncated, info = env.step(policy(observation))
        assert tuple(info["state"]) == base.plant.physics.state
        assert not (terminated or truncated), info["docking"]
        steps_captured += info["docking"]["captured"]
        if steps_captured == 100:
            break
    assert steps_captured == 100 and base.estimator is None and base._stack is None
