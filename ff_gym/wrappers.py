"""Wrappers of the floating-platform env."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ff_gym.estimation import EstimatorTuning, StateEstimator
from ff_gym.sensors import wrap_angle

MEASUREMENT_SIZE = 4  # env observation: [x, y, theta, omega_rw] measured, then the reference
REFERENCE_SIZE = 7


class EstimatedState(gym.Wrapper):
    """Gives the agent the estimated full state instead of the raw measurement.

    Wraps a `ff_gym.env.FloatingPlatformEnv` (possibly already wrapped, e.g. by
    ``gym.make``). A `ff_gym.estimation.StateEstimator` is reset from the first
    measurement at every ``reset`` and, after every ``step``, predicts with
    ``info["commanded_input"]`` (the input that acted during that step) and corrects with
    the new measurement unless ``info["measurement_fresh"]`` is False (a dropped sample).

    Observation ``Box(float64, (14,))``:

    | index | meaning | unit |
    |---|---|---|
    | 0, 1 | estimated x, y | m |
    | 2 | estimated yaw, wrapped to [-pi, pi) | rad |
    | 3, 4 | estimated xdot, ydot (world frame) | m/s |
    | 5 | estimated thetadot | rad/s |
    | 6 | estimated wheel speed | rad/s |
    | 7 .. 13 | the env's reference: x, y, yaw (wrapped), xdot, ydot, thetadot, wheel speed | |

    Bounds: the estimated pose and wheel speed as the env's measured ones, the estimated
    velocities as the env's reference velocities, the reference as in the env; the
    estimate is clipped into them (a filter transient can overshoot). ``info
    ["estimated_state"]`` adds the estimate unclipped, its yaw continuous (unwrapped).
    Actions, rewards, termination and the rest of ``info`` pass through unchanged.
    """

    def __init__(self, env: gym.Env, tuning: EstimatorTuning | None = None):
        super().__init__(env)
        inner = env.observation_space
        size = MEASUREMENT_SIZE + REFERENCE_SIZE
        if not (isinstance(inner, spaces.Box) and inner.shape == (size,)):
            raise ValueError(
                f"EstimatedState needs the floating-platform observation Box({size},), got {inner}"
            )
        params = getattr(env.unwrapped, "params", None)
        if params is None:
            raise ValueError("EstimatedState needs an env with platform `params`")
        self.estimator = StateEstimator(params, tuning)
        low, high = inner.low.astype(np.float64), inner.high.astype(np.float64)
        # The estimate is bounded like the env's measured pose and wheel speed and its
        # reference velocities: [x, y, theta, omega_rw] from 0..3, velocities from 7..9.
        order = [0, 1, 2, 7, 8, 9, 3]
        self._state_low, self._state_high = low[order], high[order]
        self.observation_space = spaces.Box(
            np.concatenate((self._state_low, low[MEASUREMENT_SIZE:])),
            np.concatenate((self._state_high, high[MEASUREMENT_SIZE:])),
            dtype=np.float64,
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        self.estimator.reset(observation[:MEASUREMENT_SIZE])
        return self._observation(observation, info), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.estimator.step(
            observation[:MEASUREMENT_SIZE],
            info["commanded_input"],
            fresh=bool(info["measurement_fresh"]),
        )
        return self._observation(observation, info), reward, terminated, truncated, info

    def _observation(self, observation: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        state = self.estimator.state
        info["estimated_state"] = state
        estimate = state.copy()
        estimate[2] = wrap_angle(estimate[2])
        np.clip(estimate, self._state_low, self._state_high, out=estimate)
        return np.concatenate((estimate, observation[MEASUREMENT_SIZE:]))
