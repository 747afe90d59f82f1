"""Closing the loop: the paper's stack with the identified platform file vs the shipped one,
on a platform that differs from the shipped file.

The hidden truth (tests/hidden_truth.toml, also the tests'): valve thrusts spread by up to
10%, mass +8%, yaw inertia -7%, a 37 ms valve delay, a floor tilted 0.5 mm/m, wheel
friction. It runs as the simulated plant the emulator runs
(`ff_gym.simulated_plant.SimulatedPlant`, friction on), faster than real time; the
controllers see it only through the sensors.

1. ``ff-gym excite --target sim`` on the truth for ``--excite-s`` seconds (the maneuver's
   controller knows only the shipped file);
2. ``ff-gym identify`` on that log: the identified platform file;
3. ``--starts`` goal episodes from seeded random starts on the truth (same seeds, same
   sensor noise) for each stack and platform file the stack is built from: the paper's
   stack (``paper``: it uses the file's valve thrusts, delay, mass and inertia) and the
   same with the floor feed-forward (``floor_feedforward``: it also cancels the file's
   floor tilt), each from the shipped file, the identified one and (the bound) the truth.

Prints progress on stderr and one JSON object on its last line: per stack and file the
mean over episodes of the mean tracking error against the plan (m), the propellant
(valve-s) and the success rate; ``tracking_error_ratio`` per stack (identified over
shipped) and ``truth_model_ratio`` (the truth file over the shipped one, with the floor
feed-forward: what knowing the platform exactly gives); ``disturbance_feedforward/shipped``
(the online disturbance estimate on the shipped file) and ``truth_ablations`` (the truth
without its valve delay, its wheel friction or its thrust spread, each followed with its
own file and the floor feed-forward: what each imperfection costs when it is known).
Writes the log and the identified file to ``--out`` (default
``out/sim2real_loop``); the commands' own summaries go to stderr.

Run: ``python benchmarks/sim2real_loop.py [--starts 10] [--excite-s 600] [--seed 0]``
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from baselines.commands.cli import main as ff_gym
from baselines.evaluation.episode import run_episode
from baselines.policies import load_policy
from baselines.policies.reference import PAPER_STACK, StackConfig
from ff_gym.env import FloatingPlatformEnv
from ff_gym.params import PlatformParams, load_platform
from ff_gym.physics import PhysicsOptions
from ff_gym.simulated_plant import SimulatedPlant
from ff_gym.tasks import GoalPoseTask

HIDDEN_TRUTH_FILE = Path(__file__).parents[1] / "tests" / "hidden_truth.toml"


def truth_ablations(truth: PlatformParams) -> dict[str, PlatformParams]:
    """The truth with one imperfection removed each: what it costs the stack that knows it."""
    replace = dataclasses.replace
    return {
        "no_valve_delay": replace(truth, thrusters=replace(truth.thrusters, valve_delay_s=0.0)),
        "no_wheel_friction": replace(
            truth,
            wheel=replace(truth.wheel, viscous_friction_nm_s_per_rad=0.0, coulomb_friction_nm=0.0),
        ),
        "nominal_valve_thrusts": replace(
            truth, thrusters=replace(truth.thrusters, valve_thrust_n=())
        ),
    }


def episodes(
    model: PlatformParams, truth: PlatformParams, starts: list, seed: int, stack: StackConfig
) -> list:
    """The reference stack `stack` built from `model` on the truth plant, one episode per
    start."""
    options = PhysicsOptions(wheel_friction=True)

    def plant(_: PlatformParams) -> SimulatedPlant:
        return SimulatedPlant(truth, {"tilt": truth.floor.tilt}, physics_options=options)

    env = FloatingPlatformEnv(task="goal", platform=model, plant=plant)
    policy = load_policy("reference", env, stack)
    results = []
    for index, start in enumerate(starts):
        log = run_episode(env, policy, seed=seed + index, options={"start_state": start})
        summary = log.summary()
        results.append(
            {
                "tracking_error_m": summary["errors"]["tracking_error_m"],
                "valve_open_time_s": summary["propellant"]["valve_open_time_total_s"],
                "success": summary["success"],
                "final_position_error_m": summary["errors"]["final_position_error_m"],
            }
        )
        print(f"  {model.name}: start {index + 1}/{len(starts)} done", file=sys.stderr)
    env.close()
    return results


def pooled(results: list) -> dict:
    return {
        "tracking_error_m": statistics.fmean(r["tracking_error_m"] for r in results),
        "valve_open_time_s": statistics.fmean(r["valve_open_time_s"] for r in results),
        "success_rate": statistics.fmean(float(r["success"]) for r in results),
        "episodes": results,
    }


def run(args: argparse.Namespace) -> dict:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    truth_file = HIDDEN_TRUTH_FILE
    truth = load_platform(truth_file)
    excite = [
        *("excite", "--target", "sim", "--platform", str(truth_file), "--floor", "tilted"),
        *("--duration-s", str(args.excite_s), "--seed", str(args.seed)),
        *("--out", str(out / "excite")),
    ]
    identified_file = out / "identified.toml"
    identify = ["identify", str(out / "excite" / "excite.mcap"), "--out", str(identified_file)]
    wall = {}
    with contextlib.redirect_stdout(sys.stderr):  # stdout: this benchmark's JSON only
        for name, argv in (("excite", excite), ("identify", identify)):
            print(name, file=sys.stderr)
            started = time.perf_counter()
            ff_gym(argv)
            wall[name] = time.perf_counter() - started
    identified = load_platform(identified_file)
    rng = np.random.default_rng(args.seed)
    task = GoalPoseTask.for_floor(truth.floor)
    wheel = truth.wheel.start_speed_rad_s
    starts = [task.sample_start(rng, wheel) for _ in range(args.starts)]
    models = {"shipped": load_platform(), "identified": identified, "truth": truth}
    stacks = {"paper": PAPER_STACK, "floor_feedforward": StackConfig(floor_feedforward=True)}
    disturbance = StackConfig(disturbance_feedforward=True)
    results = {
        f"{stack}/{model}": pooled(episodes(models[model], truth, starts, args.seed, config))
        for stack, config in stacks.items()
        for model in ("shipped", "identified", "truth")
        if not (stack == "paper" and model == "truth")
    }
    results["disturbance_feedforward/shipped"] = pooled(
        episodes(load_platform(), truth, starts, args.seed, disturbance)
    )
    ablations = {
        name: pooled(episodes(variant, variant, starts, args.seed, stacks["floor_feedforward"]))
        for name, variant in truth_ablations(truth).items()
    }
    ratios = {
        stack: results[f"{stack}/identified"]["tracking_error_m"]
        / results[f"{stack}/shipped"]["tracking_error_m"]
        for stack in stacks
    }
    return {
        "benchmark": "sim2real_loop",
        "starts": args.starts,
        "excite_s": args.excite_s,
        "seed": args.seed,
        "excite_wall_s": wall["excite"],
        "identify_wall_s": wall["identify"],
        "results": results,
        "tracking_error_ratio": ratios,
        "truth_model_ratio": results["floor_feedforward/truth"]["tracking_error_m"]
        / results["floor_feedforward/shipped"]["tracking_error_m"],
        "truth_ablations": ablations,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--starts", type=int, default=10, help="goal episodes per model")
    parser.add_argument("--excite-s", type=float, default=600.0, help="excitation length, s")
    parser.add_argument("--seed", type=int, default=0, help="seed of starts, noise, maneuver")
    parser.add_argument("--out", default="out/sim2real_loop", help="folder for the files")
    result = run(parser.parse_args())
    print(json.dumps(result))


if __name__ == "__main__":
    main()
