"""Closing the loop: the paper's stack with the identified platform file vs the shipped one,
on a platform that differs from the shipped file.

The hidden truth (as in tests/test_sim2real.py): valve thrusts spread by up to 10%, mass +8%,
yaw inertia -7%, a 37 ms valve delay, a floor tilted 0.5 mm/m, wheel friction. It runs as
the simulated plant the emulator runs (`ff_gym.simulated_plant.SimulatedPlant`, friction
on), faster than real time; the controllers see it only through the sensors.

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
feed-forward: what knowing the platform exactly gives). Writes the truth, the log and the
identified file to ``--out`` (default ``out/sim2real_loop``); the commands' own summaries
go to stderr.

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

from baselines.cli import main as ff_gym
from baselines.episode import run_episode
from baselines.policies import load_policy
from baselines.reference_policy import PAPER_STACK, StackConfig
from ff_gym.env import FloatingPlatformEnv
from ff_gym.params import PlatformParams, load_platform, platform_toml
from ff_gym.physics import PhysicsOptions
from ff_gym.simulated_plant import SimulatedPlant
from ff_gym.tasks import GoalPoseTask

TRUTH_THRUST_N = (10.5, 9.2, 11.0, 9.7, 10.0, 9.0, 10.3, 10.8)


def hidden_truth() -> PlatformParams:
    nominal = load_platform()
    return dataclasses.replace(
        nominal,
        name="REACSA (hidden truth)",
        body=dataclasses.replace(
            nominal.body,
            mass_kg=nominal.body.mass_kg * 1.08,
            yaw_inertia_kg_m2=nominal.body.yaw_inertia_kg_m2 * 0.93,
        ),
        thrusters=dataclasses.replace(
            nominal.thrusters, valve_thrust_n=TRUTH_THRUST_N, valve_delay_s=0.037
        ),
        wheel=dataclasses.replace(
            nominal.wheel, viscous_friction_nm_s_per_rad=2e-3, coulomb_friction_nm=0.01
        ),
        floor=dataclasses.replace(nominal.floor, tilt=(4e-4, -3e-4)),
    )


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
    truth = hidden_truth()
    truth_file = out / "truth.toml"
    truth_file.write_text(platform_toml(truth, "the hidden truth of benchmarks/sim2real_loop.py"))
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
    results = {
        f"{stack}/{model}": pooled(episodes(models[model], truth, starts, args.seed, config))
        for stack, config in stacks.items()
        for model in ("shipped", "identified", "truth")
        if not (stack == "paper" and model == "truth")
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
