"""Speed of the batched simulator on every task: physics steps/s and 10 Hz decisions/s.

For every Gymnasium id of `ff_gym.TASK_IDS` but the unbatched (`ff_gym.UNBATCHED_TASKS`),
`ff_gym.vector.FloatingPlatformVectorEnv`
through ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` with every success
set of its task judged, at N = 1024 and 2048 platforms (``--num-envs``), in this one
process: random actions drawn up front from one seeded generator, resets (and the courses
they draw) included, as `benchmarks.vector_speed` measures the goal task. Decisions/s are
physics steps/s over the platform's steps per valve slot (10 on REACSA: an agent decides
once a 100 ms slot, `ff_gym.wrappers.ValveRateDecisions`). ``target_decisions_per_s`` is
what every task should reach at its best N. A measurement shorter than a task's episodes
sees few of its resets, so ``reset_s`` gives the time of one reset of all N platforms
(each drawing its course), to be spread over their episodes.
`benchmarks.publish.reference_loop_s` is timed in the same run. Progress goes to stderr;
the results go to stdout as JSON, and with ``--doc`` to its results file in
docs/results/::

    python -m benchmarks.task_speed --seconds 3
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym

import ff_gym
from benchmarks.publish import add_doc_option, publish, reference_loop_s
from benchmarks.vector_speed import vector_rate
from ff_gym.params import load_platform

NUM_ENVS = (1024, 2048)
TARGET_DECISIONS_PER_S = 100_000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="per task and N")
    parser.add_argument("--num-envs", type=int, nargs="+", default=list(NUM_ENVS))
    add_doc_option(parser)
    args = parser.parse_args()
    steps_per_decision = load_platform().rates.steps_per_valve_slot
    results: dict = {
        "seconds": args.seconds,
        "num_envs": list(args.num_envs),
        "steps_per_decision": steps_per_decision,
        "target_decisions_per_s": TARGET_DECISIONS_PER_S,
        "reference_loop_s": reference_loop_s(),
        "tasks": {},
    }
    for env_id, task in ff_gym.TASK_IDS.items():
        if task in ff_gym.UNBATCHED_TASKS:
            continue
        sets = tuple(gym.make(env_id).unwrapped.task.success_sets)
        steps, resets = {}, {}
        for count in args.num_envs:
            envs = gym.make_vec(
                env_id, count, vectorization_mode="vector_entry_point", success_sets=sets
            )
            steps[str(count)] = vector_rate(envs, args.seconds)
            started = time.perf_counter()
            envs.reset(seed=1)
            resets[str(count)] = time.perf_counter() - started
            print(
                f"{env_id} N={count}: {steps[str(count)]:,.0f} physics steps/s, "
                f"{steps[str(count)] / steps_per_decision:,.0f} decisions/s, "
                f"a reset of all {resets[str(count)]:.2f} s",
                file=sys.stderr,
                flush=True,
            )
        decisions = {count: rate / steps_per_decision for count, rate in steps.items()}
        results["tasks"][env_id] = {
            "task": task,
            "success_sets": list(sets),
            "steps_per_s": steps,
            "decisions_per_s": decisions,
            "reset_s": resets,
            "best_decisions_per_s": max(decisions.values()),
        }
    best = {env_id: row["best_decisions_per_s"] for env_id, row in results["tasks"].items()}
    slowest = min(best, key=best.get)
    results["slowest"] = {"env_id": slowest, "decisions_per_s": best[slowest]}
    results["every_task_meets_target"] = best[slowest] >= TARGET_DECISIONS_PER_S
    publish("task_speed", results, args.doc)


if __name__ == "__main__":
    main()
