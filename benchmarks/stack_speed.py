"""Speed of the reference stack: planning, TVLQR gains, and one 100 Hz controller tick.

Prints one JSON object (with ``--doc`` also ``docs/results/stack_speed.json``, rendered into
docs/results.md, "Speed", and docs/planner.md, "What it costs"):

- ``plan_s_median``, ``plan_s_max``: wall time of the planner's `plan` (both stages and
  the forward check) over ``--problems`` (20) seeded random Monte Carlo problems (starts
  drawn as the goal task draws them, in the platform's start box: on REACSA x~U[-2,2],
  y~U[-4,4], theta~U[-pi,pi]; goal the origin), the NLP built beforehand (``build_s``,
  once per platform and settings);
- ``tvlqr_s_median``: computing the TVLQR gains for each of those plans;
- ``tick_us_median``: one controller tick of the reference policy (estimator step,
  TVLQR control, and the modulator on slot starts), timed over the first ``--ticks``
  (3000) steps of an episode (or all of it, if shorter) with the env's observations
  recorded beforehand, median of per-block means;
- ``reference_loop_s``: `benchmarks.publish.reference_loop_s`, measured in the same run;
  ``over_reference_loop``: each timing in seconds above divided by it, and
  ``tick_over_loop_iteration``: the tick over one iteration of that loop (the machine's
  speed divided out).

Run (about a minute)::

    python -m benchmarks.stack_speed --doc [--platform FILE]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import gymnasium as gym
import numpy as np

import ff_gym  # noqa: F401  (registers the envs)
from baselines.control.planner import PlannerSettings, cached_planner
from baselines.control.tvlqr import TVLQRFollower
from baselines.policies import load_policy
from benchmarks.publish import LOOP_ITERATIONS as LOOP
from benchmarks.publish import add_doc_option, publish, reference_loop_s
from ff_gym.params import load_platform
from ff_gym.tasks import GoalPoseTask

BLOCK = 100
TIMINGS = ("build_s", "plan_s_median", "plan_s_max", "tvlqr_s_median")  # over the loop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--platform", default=None, help="platform TOML (default: REACSA's)")
    parser.add_argument("--problems", type=int, default=20, help="Monte Carlo problems")
    parser.add_argument("--ticks", type=int, default=3000, help="policy ticks timed")
    add_doc_option(parser)
    args = parser.parse_args()
    params = load_platform(args.platform)
    loop_s = reference_loop_s()
    started = time.perf_counter()
    planner = cached_planner(params, PlannerSettings())
    build_s = time.perf_counter() - started
    rng = np.random.default_rng(2024)
    wheel = params.wheel.start_speed_rad_s
    goal = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, wheel])
    task = GoalPoseTask.for_floor(params.floor)
    plan_times, gain_times, plans = [], [], []
    print(f"{args.problems} plans, then {args.ticks} policy ticks", file=sys.stderr, flush=True)
    for _ in range(args.problems):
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
    for _ in range(args.ticks):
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
    results = {
        "problems": args.problems,
        "ticks": len(block_means) * BLOCK,
        "knots": planner.settings.knots,
        "build_s": build_s,
        "plan_s_median": statistics.median(plan_times),
        "plan_s_max": max(plan_times),
        "plan_duration_s_median": statistics.median(p.duration_s for p in plans),
        "tvlqr_s_median": statistics.median(gain_times),
        "tick_us_median": statistics.median(block_means),
        "reference_loop_s": loop_s,
    }
    results["over_reference_loop"] = {key: results[key] / loop_s for key in TIMINGS}
    # a tick against one iteration of the loop
    results["tick_over_loop_iteration"] = results["tick_us_median"] * 1e-6 / (loop_s / LOOP)
    publish("stack_speed", results, args.doc)


if __name__ == "__main__":
    main()
