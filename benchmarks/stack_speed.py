"""Speed of the reference stack: planning, TVLQR gains, and one 100 Hz controller tick.

Prints one JSON object:

- ``plan_s_median``, ``plan_s_max``: wall time of `plan_trajectory` (both stages) over 20
  seeded random Monte Carlo problems (starts drawn as the goal task draws them, in the
  platform's start box: on REACSA x~U[-2,2], y~U[-4,4], theta~U[-pi,pi]; goal the
  origin), the NLP built beforehand (``build_s``, once per platform and settings);
- ``tvlqr_s_median``: computing the TVLQR gains for each of those plans;
- ``tick_us_median``: one controller tick of the reference policy (estimator step,
  TVLQR control, and the modulator on slot starts), timed over the first 3000 steps of
  an episode (or all of it, if shorter) with the env's observations recorded beforehand,
  median of per-block means.

Run: ``python benchmarks/stack_speed.py [--platform FILE]`` (about a minute).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import gymnasium as gym
import numpy as np

import ff_gym  # noqa: F401  (registers the envs)
from baselines.control.planner import PlannerSettings, cached_planner
from baselines.control.tvlqr import TVLQRFollower
from baselines.policies import load_policy
from ff_gym.params import load_platform
from ff_gym.tasks import GoalPoseTask

PROBLEMS = 20
TICKS = 3000
BLOCK = 100


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--platform", default=None, help="platform TOML (default: REACSA's)")
    args = parser.parse_args()
    params = load_platform(args.platform)
    started = time.perf_counter()
    planner = cached_planner(params, PlannerSettings())
    build_s = time.perf_counter() - started
    rng = np.random.default_rng(2024)
    wheel = params.wheel.start_speed_rad_s
    goal = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, wheel])
    task = GoalPoseTask.for_floor(params.floor)
    plan_times, gain_times, plans = [], [], []
    print(f"{PROBLEMS} plans, then {TICKS} policy ticks", file=sys.stderr, flush=True)
    for _ in range(PROBLEMS):
        start = np.array(task.sample_start(rng, wheel))
        started = time.perf_counter()
        plan = planner.plan(start, goal)
        plan_times.append(time.perf_counter() - started)
        started = time.perf_counter()
        TVLQRFollower(plan, params)
        gain_times.append(time.perf_counter() - started)
        plans.append(plan)

    env = gym.make("FloatingPlatform-v0", platform=params)
    policy = load_policy("reference", env)
    observation, info = env.reset(seed=3)
    observations = [observation]
    policy.reset(observation, info)
    for _ in range(TICKS):
        observation, _, terminated, truncated, _ = env.step(policy(observation))
        observations.append(observation)
        if terminated or truncated:
            break
    policy.reset(observations[0], trajectory=policy.trajectory)
    block_means = []
    for block in range(len(observations) // BLOCK):
        chunk = observations[block * BLOCK : (block + 1) * BLOCK]
        started = time.perf_counter()
        for observation in chunk:
            policy(observation)
        block_means.append((time.perf_counter() - started) / BLOCK * 1e6)
    env.close()
    print(
        json.dumps(
            {
                "problems": PROBLEMS,
                "knots": planner.settings.knots,
                "build_s": round(build_s, 3),
                "plan_s_median": round(statistics.median(plan_times), 4),
                "plan_s_max": round(max(plan_times), 4),
                "plan_duration_s_median": round(statistics.median(p.duration_s for p in plans), 2),
                "tvlqr_s_median": round(statistics.median(gain_times), 4),
                "tick_us_median": round(statistics.median(block_means), 2),
            }
        )
    )


if __name__ == "__main__":
    main()
