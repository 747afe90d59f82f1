"""A Gymnasium vector env with same-step autoreset as a stable-baselines3 `VecEnv`.

`SB3VectorEnv(envs, seed)` hands SB3 what its `DummyVecEnv` would: observations (num_envs,
...), rewards (float32), ``dones`` (terminated or truncated) and one info dict per env, with
``terminal_observation``, ``TimeLimit.truncated`` and ``is_success`` where an episode ended
(the vector env has already reset it: same-step autoreset). The first `reset` seeds the
vector env with ``seed``; later resets continue its generator. Attribute access goes to the
vector env itself (one object serves every sub-env).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv


class SB3VectorEnv(VecEnv):
    """`envs` (a Gymnasium `VectorEnv`, same-step autoreset) behind SB3's `VecEnv` API."""

    def __init__(self, envs: VectorEnv, seed: int | None = None):
        if envs.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
            raise ValueError("SB3VectorEnv needs a vector env with same-step autoreset")
        self.envs = envs
        self._first_seed = seed
        self._actions: np.ndarray | None = None
        super().__init__(envs.num_envs, envs.single_observation_space, envs.single_action_space)

    def reset(self) -> np.ndarray:
        observation, _ = self.envs.reset(seed=self._first_seed)
        self._first_seed = None
        return observation

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        observation, reward, terminated, truncated, info = self.envs.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_info = info["final_info"]
            for env in np.flatnonzero(dones):
                infos[env] = {
                    "terminal_observation": info["final_obs"][env],
                    "TimeLimit.truncated": bool(truncated[env] and not terminated[env]),
                    "is_success": bool(final_info["is_success"][env]),
                }
        return observation, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.envs.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.envs, attr_name, None)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.envs, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any):
        return [getattr(self.envs, method_name)(*args, **kwargs)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)
