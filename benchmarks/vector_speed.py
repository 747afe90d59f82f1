"""Speed of the batched simulator against the pymunk env, and of PPO on both backends.

In one run, on the machine it runs on:

- physics steps/s of `FloatingPlatform-v0` through ``gym.make`` (pymunk) and of
  `ff_gym.vector.FloatingPlatformVectorEnv` at N = 1, 64, 256, 1024, 2048;
- decisions/s (10 Hz) of the learning env: `make_learning_env(level=0)` (pymunk) and
  `ff_gym.vector.learning.LearningVectorEnv(level=0)` at the same N;
- end to end, PPO training decisions/s of ``ff-gym train``
  (`baselines.learning.train.train`, no evaluations, setup included) with
  ``--backend vector`` (in one process, and split over two: ``--processes 2``) and
  ``--backend pymunk`` (one env process per core), all with the same PPO work: the
  shipped agent's second training stage (``baselines/learning/agents/ppo-goal/
  config.json``: level 3, history 2, its reward weights, success thresholds, discount
  and learning rate), its rollout of 512 x 64 = 32,768 decisions per update, minibatch
  1024 and 5 epochs. The pymunk backend collects the same rollout on fewer envs (the
  largest count up to the machine's cores that divides it, e.g. 2 x 16,384); each
  backend runs whole rollouts and their updates (``--rollouts-vector``,
  ``--rollouts-pymunk``).

Random actions are drawn up front from one seeded generator; resets are included.
`benchmarks.publish.reference_loop_s` is timed in the same run. Progress goes to stderr;
the results go to stdout as JSON, and with ``--doc`` to ``docs/results/vector_speed.json``
(docs/benchmarks.md's "Training speed", rendered by `training_speed`)::

    python -m benchmarks.vector_speed --seconds 3 --rollouts-vector 30 --rollouts-pymunk 2 --doc
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import ff_gym  # noqa: F401  (registers FloatingPlatform-v0)
from baselines.learning import SHIPPED_AGENTS
from baselines.learning.config import TrainConfig
from baselines.learning.train import train
from benchmarks.publish import add_doc_option, publish, reference_loop_s
from benchmarks.regenerate import source
from ff_gym.vector import FloatingPlatformVectorEnv
from ff_gym.vector.learning import LearningVectorEnv
from ff_gym.wrappers import make_learning_env

NUM_ENVS = (1, 64, 256, 1024, 2048)
RECIPE = SHIPPED_AGENTS / "ppo-goal" / "config.json"  # the shipped agent's last stage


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


def recipe() -> TrainConfig:
    """The shipped agent's last training stage, from scratch and without evaluations."""
    shipped = TrainConfig(**json.loads(RECIPE.read_text()))
    return dataclasses.replace(shipped, init_from=None, max_wall_s=None, eval_every_steps=10**12)


def pymunk_envs(rollout: int, cores: int) -> int:
    """The pymunk backend's env count: the largest divisor of `rollout` up to `cores`."""
    return max(count for count in range(1, max(cores, 1) + 1) if rollout % count == 0)


def ppo_run(config: TrainConfig, rollouts: int) -> dict[str, Any]:
    """`rollouts` whole rollouts of `config` and their updates: decisions, wall, rate."""
    rollout = config.envs * config.n_steps
    config = dataclasses.replace(config, timesteps=rollouts * rollout)
    with tempfile.TemporaryDirectory() as out:
        summary = train(config, Path(out))
    return {
        "backend": config.backend,
        "envs": config.envs,
        "n_steps": config.n_steps,
        "processes": config.processes,
        "rollouts": summary["timesteps_done"] // rollout,
        "decisions": summary["timesteps_done"],
        "wall_s": summary["wall_s"],
        "decisions_per_s": summary["decisions_per_s"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="per env measurement")
    parser.add_argument("--rollouts-vector", type=int, default=30, help="PPO rollouts, batched")
    parser.add_argument("--rollouts-pymunk", type=int, default=2, help="PPO rollouts, pymunk")
    parser.add_argument(
        "--pymunk-envs", type=int, default=0, help="pymunk env processes (0: up to one a core)"
    )
    parser.add_argument("--num-envs", type=int, nargs="+", default=list(NUM_ENVS))
    add_doc_option(parser)
    args = parser.parse_args()
    if min(args.rollouts_vector, args.rollouts_pymunk) < 1:
        parser.error("each backend needs at least one rollout")

    def report(name: str, value: float) -> None:
        print(f"{name}: {value:,.0f}", file=sys.stderr, flush=True)

    results: dict[str, Any] = {"seconds": args.seconds, "reference_loop_s": reference_loop_s()}
    pymunk = {
        "steps_per_s": pymunk_rate(gym.make("FloatingPlatform-v0"), args.seconds),
        "decisions_per_s": pymunk_rate(make_learning_env(level=0), args.seconds),
    }
    report("pymunk physics steps/s", pymunk["steps_per_s"])
    report("pymunk learning env decisions/s", pymunk["decisions_per_s"])
    steps, decisions = {}, {}
    for count in args.num_envs:
        steps[str(count)] = vector_rate(FloatingPlatformVectorEnv(num_envs=count), args.seconds)
        decisions[str(count)] = vector_rate(LearningVectorEnv(num_envs=count), args.seconds)
        report(f"vector N={count} physics steps/s", steps[str(count)])
        report(f"vector N={count} learning decisions/s", decisions[str(count)])
    best = max(decisions, key=decisions.get)
    results["env"] = {
        "pymunk": pymunk,
        "vector": {
            "num_envs": list(args.num_envs),
            "steps_per_s": steps,
            "decisions_per_s": decisions,
        },
        "best_num_envs": int(best),
        "best_ratio": decisions[best] / pymunk["decisions_per_s"],
        "one_env_ratio": decisions[str(args.num_envs[0])] / pymunk["decisions_per_s"],
        "one_env_num_envs": args.num_envs[0],
    }

    vector = recipe()
    rollout = vector.envs * vector.n_steps
    envs = args.pymunk_envs or pymunk_envs(rollout, os.cpu_count() or 1)
    if rollout % envs:
        parser.error(f"--pymunk-envs {envs} does not divide the rollout of {rollout} decisions")
    pymunk_config = dataclasses.replace(
        vector, backend="pymunk", envs=envs, n_steps=rollout // envs
    )
    runs = {}
    for name, config, rollouts in (
        ("vector", vector, args.rollouts_vector),
        ("vector_two_processes", dataclasses.replace(vector, processes=2), args.rollouts_vector),
        ("pymunk", pymunk_config, args.rollouts_pymunk),
    ):
        print(f"PPO, {name}, {rollouts} rollouts of {rollout}", file=sys.stderr, flush=True)
        runs[name] = ppo_run(config, rollouts)
        report(f"PPO, {name}, decisions/s", runs[name]["decisions_per_s"])
    results["ppo"] = {
        "settings": {
            "rollout": rollout,
            "batch_size": vector.batch_size,
            "n_epochs": vector.n_epochs,
            "level": vector.level,
            "history": vector.history,
            "gamma": vector.gamma,
            "learning_rate": vector.learning_rate,
            "reward_weights": vector.reward_weights,
            "success_thresholds": vector.success_thresholds,
        },
        **runs,
        "ratio": runs["vector"]["decisions_per_s"] / runs["pymunk"]["decisions_per_s"],
        "two_processes_ratio": (
            runs["vector_two_processes"]["decisions_per_s"] / runs["vector"]["decisions_per_s"]
        ),
    }
    publish("vector_speed", results, args.doc)


def _rates(values: list[float]) -> str:
    return " / ".join(f"{value:,.0f}" for value in values)


def _rollouts(run: dict[str, Any]) -> str:
    return f"{run['rollouts']} rollout{'s' if run['rollouts'] != 1 else ''}"


def _flags(run: dict[str, Any]) -> str:
    processes = f" --processes {run['processes']}" if run["processes"] > 1 else ""
    return (
        f"`--backend {run['backend']} --envs {run['envs']} --n-steps {run['n_steps']}{processes}`"
    )


def training_speed(record: dict[str, Any]) -> str:
    """docs/benchmarks.md's "Training speed": the table and what it says."""
    results = record["results"]
    env, ppo = results["env"], results["ppo"]
    settings = ppo["settings"]
    counts = env["vector"]["num_envs"]
    at = " / ".join(str(count) for count in counts)
    vector_steps = [env["vector"]["steps_per_s"][str(count)] for count in counts]
    vector_decisions = [env["vector"]["decisions_per_s"][str(count)] for count in counts]
    weights = ", ".join(f"{k}={v:g}" for k, v in settings["reward_weights"].items())
    thresholds = ", ".join(f"{k}={v:g}" for k, v in settings["success_thresholds"].items())
    pymunk, vector, two = ppo["pymunk"], ppo["vector"], ppo["vector_two_processes"]
    lines = [
        f"Measured by {source(record)}; random actions, resets included, each env rate "
        f"over {results['seconds']:g} s.",
        "",
        "| what | pymunk | batched (`ff_gym.vector`) |",
        "|---|---|---|",
        f"| physics steps/s, 100 Hz env | {env['pymunk']['steps_per_s']:,.0f} (`gym.make`) "
        f"| {_rates(vector_steps)} at N = {at} |",
        "| learning env decisions/s (10 Hz, level 0) "
        f"| {env['pymunk']['decisions_per_s']:,.0f} (`make_learning_env`) "
        f"| {_rates(vector_decisions)} at the same N |",
        "| PPO end to end, decisions/s (`ff-gym train`) "
        f"| {pymunk['decisions_per_s']:,.0f} ({_flags(pymunk)}, {_rollouts(pymunk)}) "
        f"| {vector['decisions_per_s']:,.0f} ({_flags(vector)}, {_rollouts(vector)}); "
        f"{two['decisions_per_s']:,.0f} with `--processes 2` |",
        "",
        f"The batched learning env is {env['best_ratio']:.0f}x the pymunk one at its best N "
        f"({env['best_num_envs']}). At N = {env['one_env_num_envs']} its fixed cost per step "
        f"dominates: one platform runs at {env['one_env_ratio']:.2f}x the pymunk env's rate.",
        "",
        "The three PPO runs do the same work per decision: the shipped agent's second "
        "training stage (the README's second `ff-gym train` command, "
        "`baselines/learning/agents/ppo-goal/config.json`: level "
        f"{settings['level']}, `--history {settings['history']}`, reward weights {weights}, "
        f"success thresholds {thresholds}, gamma {settings['gamma']:g}, learning rate "
        f"{settings['learning_rate']:g}), started from scratch, with the same rollout of "
        f"{settings['rollout']:,} decisions per update, minibatch {settings['batch_size']} and "
        f"{settings['n_epochs']} epochs, whole rollouts and their updates, no evaluations, "
        "setup included. On these settings PPO trains "
        f"{ppo['ratio']:.1f}x faster end to end on the batched backend than on pymunk. "
        f"`--processes 2` runs at {ppo['two_processes_ratio']:.2f}x the one-process rate: "
        "the two processes meet at every minibatch's gradient average, so every minibatch "
        "waits for the slower of the two.",
        "",
        f"The same run timed an empty 10-million-iteration Python loop at "
        f"{results['reference_loop_s']:.3f} s (`benchmarks.publish.reference_loop_s`), the "
        "machine's speed for comparing these rates with another machine's.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
