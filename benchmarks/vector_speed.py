"""Speed of the batched simulator against the pymunk env, and of PPO on both backends.

In one run, on this machine:

- physics steps/s of `FloatingPlatform-v0` through ``gym.make`` (pymunk) and of
  `ff_gym.vector.FloatingPlatformVectorEnv` at N = 1, 64, 256, 1024, 2048;
- decisions/s (10 Hz) of the learning env: `make_learning_env(level=0)` (pymunk) and
  `ff_gym.vector.learning.LearningVectorEnv(level=0)` at the same N;
- end to end, PPO training decisions/s of ``ff-gym train``
  (`baselines.learning.train.train`, no evaluations) with ``--backend pymunk`` (one env
  per core) and ``--backend vector``, in one process and split over two
  (``--processes 2``).

Random actions are drawn up front from one seeded generator; resets are included.
Progress goes to stderr; the last line on stdout is one JSON object.

    python benchmarks/vector_speed.py [--seconds 3] [--ppo-vector 2000000] [--ppo-pymunk 40000]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import ff_gym  # noqa: F401  (registers FloatingPlatform-v0)
from baselines.learning.config import TrainConfig
from baselines.learning.train import train
from ff_gym.vector import FloatingPlatformVectorEnv
from ff_gym.vector.learning import LearningVectorEnv
from ff_gym.wrappers import make_learning_env

NUM_ENVS = (1, 64, 256, 1024, 2048)


def per_second(step, actions: np.ndarray, seconds: float, per_call: int) -> float:
    """Calls of `step` on the actions in turn, until `seconds` have passed; items per s."""
    calls, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        step(actions[calls % len(actions)])
        calls += 1
    return calls * per_call / (time.perf_counter() - started)


def pymunk_rate(env: gym.Env, seconds: float) -> float:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (1000, *env.action_space.shape)).astype(np.float32)
    env.reset(seed=0)

    def step(action):
        if any(env.step(action)[2:4]):
            env.reset()

    return per_second(step, actions, seconds, 1)


def vector_rate(envs: gym.vector.VectorEnv, seconds: float) -> float:
    rng = np.random.default_rng(0)
    shape = (envs.num_envs, *envs.single_action_space.shape)
    actions = rng.uniform(-1, 1, (20, *shape)).astype(np.float32)
    envs.reset(seed=0)
    return per_second(envs.step, actions, seconds, envs.num_envs)


def ppo_rate(backend: str, timesteps: int, **settings) -> float:
    config = TrainConfig(timesteps=timesteps, backend=backend, eval_every_steps=10**12, **settings)
    with tempfile.TemporaryDirectory() as out:
        return train(config, Path(out))["decisions_per_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="per measurement")
    parser.add_argument("--ppo-vector", type=int, default=2_000_000, help="decisions")
    parser.add_argument("--ppo-pymunk", type=int, default=40_000, help="decisions")
    args = parser.parse_args()

    def report(name: str, value: float) -> None:
        print(f"{name}: {value:,.0f}", file=sys.stderr)

    result: dict[str, object] = {}
    result["pymunk_steps_per_s"] = pymunk_rate(gym.make("FloatingPlatform-v0"), args.seconds)
    report("pymunk physics steps/s", result["pymunk_steps_per_s"])
    result["pymunk_decisions_per_s"] = pymunk_rate(make_learning_env(level=0), args.seconds)
    report("pymunk learning env decisions/s", result["pymunk_decisions_per_s"])
    steps, decisions = {}, {}
    for count in NUM_ENVS:
        steps[count] = vector_rate(FloatingPlatformVectorEnv(num_envs=count), args.seconds)
        decisions[count] = vector_rate(LearningVectorEnv(num_envs=count), args.seconds)
        report(f"vector N={count} physics steps/s", steps[count])
        report(f"vector N={count} learning decisions/s", decisions[count])
    best = max(decisions, key=decisions.get)
    result["vector_steps_per_s"] = {str(n): round(v) for n, v in steps.items()}
    result["vector_decisions_per_s_by_num_envs"] = {str(n): round(v) for n, v in decisions.items()}
    result["vector_decisions_per_s"] = round(decisions[best])
    result["best_num_envs"] = best
    result["ratio"] = round(decisions[best] / result["pymunk_decisions_per_s"], 1)
    vector_settings = {"envs": 512, "n_steps": 64, "batch_size": 1024, "n_epochs": 5}  # shipped
    result["ppo_vector_settings"] = vector_settings
    result["ppo_vector_decisions_per_s"] = ppo_rate("vector", args.ppo_vector, **vector_settings)
    report("PPO, vector backend, decisions/s", result["ppo_vector_decisions_per_s"])
    result["ppo_vector_two_processes_decisions_per_s"] = ppo_rate(
        "vector", args.ppo_vector, processes=2, **vector_settings
    )
    report("PPO, vector backend, 2 processes", result["ppo_vector_two_processes_decisions_per_s"])
    result["ppo_pymunk_decisions_per_s"] = ppo_rate("pymunk", args.ppo_pymunk)
    report("PPO, pymunk backend, decisions/s", result["ppo_pymunk_decisions_per_s"])
    result["ppo_ratio"] = round(
        result["ppo_vector_decisions_per_s"] / result["ppo_pymunk_decisions_per_s"], 1
    )
    for key in ("pymunk_steps_per_s", "pymunk_decisions_per_s"):
        result[key] = round(result[key])
    result["ppo_two_processes_speedup"] = round(
        result["ppo_vector_two_processes_decisions_per_s"] / result["ppo_vector_decisions_per_s"],
        2,
    )
    for key in (
        "ppo_vector_decisions_per_s",
        "ppo_vector_two_processes_decisions_per_s",
        "ppo_pymunk_decisions_per_s",
    ):
        result[key] = round(result[key])
    print(json.dumps(result))


if __name__ == "__main__":
    main()
