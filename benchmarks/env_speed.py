"""Steps per second of FloatingPlatform-v0 against Gymnasium's Pendulum-v1, same loop.

Both envs come from `gym.make` (with their default wrappers), take random actions drawn
up front from their action spaces' bounds with one seeded generator (so the action
sampler's own cost is not what is measured), and reset when an
episode ends (resets included in the time). Each run's rates go to stderr as it ends.
Prints one JSON object: the best rates, ``ratio`` (FloatingPlatform-v0's best over
Pendulum-v1's, the machine's speed divided out) and ``reference_loop_s``
(`benchmarks.publish.reference_loop_s`, same run); with ``--doc`` also writes
``docs/results/env_speed.json`` (quoted in docs/architecture.md, "Decisions")::

    python -m benchmarks.env_speed --doc [--steps N] [--repeats R]
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym
import numpy as np

import ff_gym  # noqa: F401  (registers FloatingPlatform-v0)
from benchmarks.publish import add_doc_option, publish, reference_loop_s


def steps_per_second(env_id: str, steps: int, seed: int) -> float:
    """Random-action steps per second through gym.make, resets included."""
    env = gym.make(env_id)
    space = env.action_space
    rng = np.random.default_rng(seed)
    actions = rng.uniform(space.low, space.high, (steps, *space.shape)).astype(space.dtype)
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=3, help="best of R interleaved runs")
    add_doc_option(parser)
    args = parser.parse_args()
    ff, pendulum = [], []
    for repeat in range(args.repeats):  # interleaved, so both see the same machine load
        ff.append(steps_per_second("FloatingPlatform-v0", args.steps, seed=repeat))
        pendulum.append(steps_per_second("Pendulum-v1", args.steps, seed=repeat))
        print(
            f"run {repeat + 1}/{args.repeats}: FloatingPlatform-v0 {ff[-1]:,.0f} steps/s, "
            f"Pendulum-v1 {pendulum[-1]:,.0f} steps/s",
            file=sys.stderr,
        )
    result = {
        "ff_steps_per_s": max(ff),
        "pendulum_steps_per_s": max(pendulum),
        "ratio": max(ff) / max(pendulum),
        "reference_loop_s": reference_loop_s(),
        "steps": args.steps,
        "repeats": args.repeats,
    }
    publish("env_speed", result, args.doc)


if __name__ == "__main__":
    main()
