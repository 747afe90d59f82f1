"""Disturbance states: the estimate converges to a known force and torque, and the
reference policy's feed-forward option uses it."""

import gymnasium as gym
import numpy as np
import pytest

import ff_gym  # noqa: F401
from baselines.evaluation.episode import run_episode
from baselines.policies.reference import ReferencePolicy
from ff_gym.disturbance_estimation import DisturbanceEstimator, DisturbanceTuning
from ff_gym.disturbances import WrenchProfile

WRENCH = (1.5, -1.0, 0.2)  # N, N, N m: a tilt of ~0.8 mm/m and a valve mismatch


def test_disturbance_states_converge_to_a_known_constant_wrench():
    profile = WrenchProfile(np.array([0.0, 1000.0]), np.array([WRENCH, WRENCH]))
    env = gym.make("FloatingPlatform-v0", floor="flat", disturbances=[profile])
    observation, info = env.reset(
        seed=0, options={"start_state": (0, 0, 0), "goal_state": (1, 1, 0)}
    )
    estimator = DisturbanceEstimator(env.unwrapped.params)
    estimator.reset(observation[:4])
    assert estimator.disturbance_wrench == (0.0, 0.0, 0.0)
    idle = np.array([0.0] + [-1.0] * 8, dtype=np.float32)
    estimates = []
    for step in range(2000):
        observation, _, _, _, info = env.step(idle)
        estimator.step(observation[:4], info["commanded_input"], fresh=info["measurement_fresh"])
        if step >= 1000:
            estimates.append(estimator.disturbance_wrench)
    mean = np.mean(estimates, axis=0)
    assert mean[:2] == pytest.approx(WRENCH[:2], abs=0.15)
    assert mean[2] == pytest.approx(WRENCH[2], abs=0.03)
    assert np.allclose(estimator.state[:3], info["state"][:3], atol=0.01)
    assert estimator.covariance.shape == (10, 10)
    env.close()


def test_bad_tuning_and_bad_measurements_are_refused():
    with pytest.raises(ValueError, match="force_walk"):
        DisturbanceTuning(force_walk_n2_per_s=0.0)
    estimator = DisturbanceEstimator(gym.make("FloatingPlatform-v0").unwrapped.params)
    with pytest.raises(RuntimeError, match="reset"):
        estimator.disturbance_wrench  # noqa: B018
    estimator.reset([0.0, 0.0, 0.0, 27.2])
    with pytest.raises(ValueError, match="theta"):
        estimator.update([0.0, 0.0, float("nan"), 27.2])


def test_feedforward_cancels_a_tilted_floor():
    env = gym.make("FloatingPlatform-v0")
    options = {"floor": {"tilt": (7e-4, 7e-4)}, "start_state": (0.5, -0.5, 0.3)}
    errors = {}
    for feedforward in (False, True):
        policy = ReferencePolicy(env, disturbance_feedforward=feedforward)
        log = run_episode(env, policy, seed=4, options=options)
        assert np.isfinite(log.time_to_success_s)
        errors[feedforward] = log.tracking_errors()[0]
    assert errors[True] < 0.5 * errors[False]
    env.close()
