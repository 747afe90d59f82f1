"""The controllers in real time against the emulator, under the lab's link bounds.

For each policy (``reference``: the paper's stack with the TVLQR; ``reference:mpc``;
``ppo-goal``: the shipped agent), starts the emulator as the router on a free loopback
port and runs one goal episode of the hardware env (the lab's link TOML, its 50 ms
loop-overrun and pose-age bounds) from ``--start`` to the origin. Prints one JSON object:
per policy, the end (success, safety stop), and the p50, p99 and max of the policy's
compute time per step, of ``info["loop"]["jitter_s"]`` (wake minus deadline) and of
``info["loop"]["measurement_age_s"]``, in milliseconds. Run it with nothing else running:
the tests' runs of the same controllers use looser bounds because the suite shares the
machine (tests/support/link_support.py).

Run: ``python benchmarks/realtime_loop.py [--policies reference reference:mpc ppo-goal]``
(about 1 min).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from link_security import percentiles_ms

from baselines.policies import load_policy
from hardware.emulator import emulator_process, free_port
from hardware.env import HardwareFloatingPlatformEnv

POLICIES = ("reference", "reference:mpc", "ppo-goal")


def run(policy_spec: str, start: tuple[float, float, float]) -> dict[str, Any]:
    """One goal episode of `policy_spec` on a fresh emulator; its end and loop timing."""
    port = free_port()
    with emulator_process(port, start):
        env = HardwareFloatingPlatformEnv(connect_port=port, max_episode_s=60.0)
        try:
            observation, info = env.reset(options={"start_state": start})
            policy = load_policy(policy_spec, env)
            policy.reset(observation, info)
            compute, jitter, age = [], [], []
            terminated = truncated = False
            while not (terminated or truncated):
                began = time.perf_counter()
                action = policy(observation)
                compute.append(time.perf_counter() - began)
                observation, _, terminated, truncated, info = env.step(action)
                jitter.append(info["loop"]["jitter_s"])
                age.append(info["loop"]["measurement_age_s"])
        finally:
            env.close()
    return {
        "steps": len(jitter),
        "success": bool(info["is_success"]),
        "safety_stop": info["safety_stop"],
        "policy_compute_ms": percentiles_ms(compute),
        "jitter_ms": percentiles_ms(jitter),
        "measurement_age_ms": percentiles_ms(age),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policies", nargs="+", default=list(POLICIES))
    parser.add_argument("--start", type=float, nargs=3, default=(0.3, 0.2, 0.0))
    args = parser.parse_args()
    results = {}
    for spec in args.policies:
        print(f"{spec} ...", file=sys.stderr, flush=True)
        results[spec] = run(spec, tuple(args.start))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
