"""The controllers in real time against the emulator, under the lab's link bounds.

For each policy (``reference``: the paper's stack with the TVLQR; ``reference:mpc``;
``ppo-goal``: the shipped agent), starts the emulator as the router on a free loopback
port and runs one goal episode of the hardware env (the lab's link TOML, its 50 ms
loop-overrun and pose-age bounds) from ``--start`` to the origin. Per policy: the end
(success, safety stop), the policy's reset (its plan or first solve, before the loop's
clock starts), the steps that began past their deadline (``overruns``,
``info["loop"]["overrun"]``), and the p50, p99 and max of the policy's compute time per
step, of ``info["loop"]["jitter_s"]`` (wake minus deadline) and of
``info["loop"]["measurement_age_s"]``, in milliseconds and as a share of the loop's period
(10 ms). These are wall-clock times: run it with nothing else running (the tests' runs of
the same controllers use looser bounds because the suite shares the machine,
tests/support/link_support.py). The results go to stdout as JSON, and with ``--doc`` to
``docs/results/realtime_loop.json`` (hardware/README.md's real-time margins, rendered by
`margins`)::

    python -m benchmarks.realtime_loop --policies reference reference:mpc ppo-goal --doc
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from baselines.evaluation.results import markdown_table
from baselines.policies import load_policy
from benchmarks.link_security import timing
from benchmarks.publish import add_doc_option, publish
from benchmarks.regenerate import source
from hardware.emulator import emulator_process, free_port
from hardware.env import HardwareFloatingPlatformEnv

POLICIES = ("reference", "reference:mpc", "ppo-goal")


def run(policy_spec: str, start: tuple[float, float, float]) -> dict[str, Any]:
    """One goal episode of `policy_spec` on a fresh emulator; its end and loop timing."""
    port = free_port()
    with emulator_process(port, start):
        env = HardwareFloatingPlatformEnv(connect_port=port, max_episode_s=60.0)
        try:
            period_s = env.plant.dt
            observation, info = env.reset(options={"start_state": start})
            policy = load_policy(policy_spec, env)
            began = time.perf_counter()
            policy.reset(observation, info)
            reset_s = time.perf_counter() - began
            compute, jitter, age, overruns = [], [], [], 0
            terminated = truncated = False
            while not (terminated or truncated):
                began = time.perf_counter()
                action = policy(observation)
                compute.append(time.perf_counter() - began)
                observation, _, terminated, truncated, info = env.step(action)
                jitter.append(info["loop"]["jitter_s"])
                age.append(info["loop"]["measurement_age_s"])
                overruns += int(info["loop"]["overrun"])
        finally:
            env.close()
    return {
        "steps": len(jitter),
        "period_s": period_s,
        "success": bool(info["is_success"]),
        "safety_stop": info["safety_stop"],
        "overruns": overruns,
        "reset_ms": reset_s * 1e3,
        **timing("policy_compute", compute, period_s),
        **timing("jitter", jitter, period_s),
        **timing("measurement_age", age, period_s),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policies", nargs="+", default=list(POLICIES))
    parser.add_argument("--start", type=float, nargs=3, default=(0.3, 0.2, 0.0))
    add_doc_option(parser)
    args = parser.parse_args()
    runs = {}
    for spec in args.policies:
        print(f"{spec} ...", file=sys.stderr, flush=True)
        runs[spec] = run(spec, tuple(args.start))
    results = {"start": list(args.start), "policies": runs}
    publish("realtime_loop", results, args.doc)


def _timing(run: dict[str, Any], name: str, figures: tuple[str, ...]) -> str:
    return " / ".join(
        f"{run[f'{name}_ms'][figure]:.2f} ms ({run[f'{name}_period_share'][figure]:.0%})"
        for figure in figures
    )


def margins(record: dict[str, Any]) -> str:
    """hardware/README.md's real-time margins: each policy's episode and loop timing."""
    results = record["results"]
    start = ", ".join(f"{value:g}" for value in results["start"])
    rows = []
    for spec, run in results["policies"].items():
        end = "success" if run["success"] else (run["safety_stop"] or "no success")
        rows.append(
            [
                f"`{spec}`",
                f"{run['steps']} steps, {end}",
                run["overruns"],
                f"{run['reset_ms']:.1f} ms",
                _timing(run, "policy_compute", ("p50", "p99", "max")),
                _timing(run, "jitter", ("p99", "max")),
                _timing(run, "measurement_age", ("p99", "max")),
            ]
        )
    header = [
        "policy",
        "episode",
        "steps past their deadline",
        "policy reset (before the clock)",
        "compute per step p50 / p99 / max (share of the period)",
        "jitter p99 / max",
        "pose age p99 / max",
    ]
    lines = [
        f"One goal episode each from ({start}) to the origin against the emulator, "
        f"measured by {source(record)}; shares are of the loop's "
        f"{next(iter(results['policies'].values()))['period_s'] * 1e3:g} ms period:",
        "",
        *markdown_table(header, rows),
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
