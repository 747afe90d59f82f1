"""Closing the loop: the paper's stack with the identified platform file vs the shipped one,
on a platform that differs from the shipped file.

The hidden truth (tests/hidden_truth.toml, also the tests'): valve thrusts spread by up to
10%, mass +8%, yaw inertia -7%, a 37 ms valve delay, a floor tilted 0.5 mm/m, wheel
friction. It runs as the simulated plant the emulator runs
(`ff_gym.simulated_plant.SimulatedPlant`, friction on), faster than real time; the
controllers see it only through the sensors.

1. ``ff-gym excite --target sim`` on the truth's tilted floor for ``--excite-s`` seconds
   (the maneuver's controller knows only the shipped file);
2. ``ff-gym identify`` on that log: the identified platform file (the default joint fit
   with the floor's heightmap), and for comparison the tilt alone
   (``--heightmap-spacing 0``);
3. the replay check: ``ff-gym excite --target sim`` again for ``--check-s`` seconds with
   another seed (``--check-seed``), replayed (``ff-gym replay --floor tilted``) with the
   truth file, the identified file and the shipped file;
4. ``--starts`` goal episodes from seeded random starts on the truth (same seeds, same
   sensor noise) for each stack and platform file the stack is built from: the paper's
   stack (``paper``: it uses the file's valve thrusts, delay, mass and inertia) and the
   same with the floor feed-forward (``floor_feedforward``: it also cancels the file's
   floor tilt), each from the shipped file, the identified one and (the bound) the truth;
   the online disturbance estimate on the shipped file (``disturbance_feedforward``); and
   ``truth_ablations``: the truth without its valve delay, its wheel friction or its thrust
   spread, each followed with its own file and the floor feed-forward.

Prints progress on stderr and the results as JSON (`benchmarks.publish`): the platform
files' parameters (``platform``), both identifications (``identification``: estimates with
95% intervals, residuals and the body's errors against the truth), the replay residuals
(``replay_check``), per stack and file the mean over episodes of the mean tracking error
against the plan (m), the propellant (valve-s) and the success rate (``stacks``), and the
ratios the docs quote (``ratios``). Writes the logs, the identified files and the replays to
``--out``; with ``--doc`` also ``docs/results/sim2real_loop.json`` (rendered into
docs/sim2real.md and README.md) and the replay figures of docs/sim2real/::

    python -m benchmarks.sim2real_loop --starts 10 --excite-s 600 --seed 0 --doc
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import shutil
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

from baselines.commands.cli import main as ff_gym
from baselines.evaluation.episode import run_episode
from baselines.evaluation.results import markdown_table
from baselines.policies import load_policy
from baselines.policies.reference import PAPER_STACK, StackConfig
from benchmarks.publish import add_doc_option, publish
from benchmarks.regenerate import source
from ff_gym.env import FloatingPlatformEnv
from ff_gym.params import PlatformParams, load_platform
from ff_gym.physics import PhysicsOptions
from ff_gym.simulated_plant import SimulatedPlant
from ff_gym.tasks import GoalPoseTask

ROOT = Path(__file__).resolve().parents[1]
HIDDEN_TRUTH_FILE = ROOT / "tests" / "hidden_truth.toml"
FIGURES = ROOT / "docs" / "sim2real"
REPLAYED = ("truth", "identified", "shipped")  # the platform files of the replay check
STACK_ROWS = (  # (stack, file, label of the stack in the table)
    ("paper", "shipped", "paper's (TVLQR, Sigma-Delta)"),
    ("paper", "identified", "paper's"),
    ("floor_feedforward", "shipped", "paper's + floor feed-forward"),
    ("floor_feedforward", "identified", "paper's + floor feed-forward"),
    ("floor_feedforward", "truth", "paper's + floor feed-forward"),
    ("disturbance_feedforward", "shipped", "paper's + disturbance feed-forward (online estimate)"),
)
REPLAY_LABELS = {"truth": "the truth", "identified": "identified", "shipped": "shipped"}
FILE_LABELS = {"shipped": "shipped", "identified": "identified", "truth": "the truth itself"}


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


def command(*argv: str) -> dict[str, Any]:
    """An ``ff-gym`` command's JSON summary (its stdout); its stderr passes through."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        ff_gym(list(argv))
    return json.loads(out.getvalue())


def platform_values(params: PlatformParams) -> dict[str, Any]:
    """The parameters a platform file gives that identification estimates."""
    thrusters, wheel = params.thrusters, params.wheel
    return {
        "valve_thrust_n": list(thrusters.thrust_per_valve_n),
        "mass_kg": params.body.mass_kg,
        "yaw_inertia_kg_m2": params.body.yaw_inertia_kg_m2,
        "valve_delay_s": thrusters.valve_delay_s,
        "floor_tilt": list(params.floor.tilt),
        "viscous_friction_nm_s_per_rad": wheel.viscous_friction_nm_s_per_rad,
        "coulomb_friction_nm": wheel.coulomb_friction_nm,
    }


def identification(summary: dict[str, Any], truth: PlatformParams) -> dict[str, Any]:
    """An ``ff-gym identify`` summary's figures, with the body's errors against `truth`."""
    estimates = summary["estimates"]
    count = len(truth.thrusters.thrust_per_valve_n)
    thrust = [estimates[f"valve_thrust_n[{i}]"] for i in range(count)]
    ratios = np.array([e["value"] for e in thrust]) / truth.thrusters.thrust_per_valve_n
    floor = summary["floor_heightmap"]
    return {
        "estimates": estimates,
        "valve_thrust_n": [e["value"] for e in thrust],
        "valve_thrust_std_n": [e["std"] for e in thrust],
        "pose_residual_rms_over_noise": summary["pose_residual_rms_over_noise"],
        "floor_heightmap": None
        if floor is None
        else {key: floor[key] for key in ("covered_fraction", "pose_residual_rms_over_noise")},
        "segments": summary["segments"],
        "errors": {
            "thrust_error_max": float(np.max(np.abs(ratios - 1))),
            "mass_error": estimates["mass_kg"]["value"] / truth.body.mass_kg - 1,
            "yaw_inertia_error": estimates["yaw_inertia_kg_m2"]["value"]
            / truth.body.yaw_inertia_kg_m2
            - 1,
            "valve_delay_error_s": estimates["valve_delay_s"]["value"]
            - truth.thrusters.valve_delay_s,
            "tilt_error": float(
                np.hypot(
                    estimates["floor_tilt_x"]["value"] - truth.floor.tilt[0],
                    estimates["floor_tilt_y"]["value"] - truth.floor.tilt[1],
                )
            ),
        },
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
        "successes": sum(bool(r["success"]) for r in results),
        "episodes": results,
    }


def excite(out: Path, duration_s: float, seed: int) -> str:
    """``ff-gym excite --target sim`` on the truth's tilted floor; the log's path."""
    print(f"excite {duration_s:g} s, seed {seed}", file=sys.stderr)
    return command(
        *("excite", "--target", "sim", "--platform", str(HIDDEN_TRUTH_FILE), "--floor", "tilted"),
        *("--duration-s", str(duration_s), "--seed", str(seed), "--out", str(out)),
    )["mcap_log"]


def run(args: argparse.Namespace) -> dict:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    truth = load_platform(HIDDEN_TRUTH_FILE)
    shipped = load_platform()
    log = excite(out / "excite", args.excite_s, args.seed)
    identified_file = out / "identified.toml"
    fits = {}
    print("identify", file=sys.stderr)
    fits["heightmap"] = identification(
        command("identify", log, "--out", str(identified_file)), truth
    )
    fits["tilt_only"] = identification(
        command("identify", log, "--heightmap-spacing", "0", "--out", str(out / "tilt_only.toml")),
        truth,
    )
    identified = load_platform(identified_file)
    check_log = excite(out / "check", args.check_s, args.check_seed)
    platform_files = {"truth": HIDDEN_TRUTH_FILE, "identified": identified_file, "shipped": None}
    replays = {}
    for name in REPLAYED:
        file = platform_files[name]
        platform = () if file is None else ("--platform", str(file))
        replay = command(
            *("replay", check_log, *platform, "--floor", "tilted"),
            *("--out", str(out / f"replay_{name}")),
        )
        replays[name] = replay["residuals"]
    rng = np.random.default_rng(args.seed)
    task = GoalPoseTask.for_floor(truth.floor)
    wheel = truth.wheel.start_speed_rad_s
    starts = [task.sample_start(rng, wheel) for _ in range(args.starts)]
    models = {"shipped": shipped, "identified": identified, "truth": truth}
    configs = {
        "paper": PAPER_STACK,
        "floor_feedforward": StackConfig(floor_feedforward=True),
        "disturbance_feedforward": StackConfig(disturbance_feedforward=True),
    }
    stacks: dict[str, dict] = {}
    for stack, model, _ in STACK_ROWS:
        print(f"{stack} / {model}", file=sys.stderr)
        stacks.setdefault(stack, {})[model] = pooled(
            episodes(models[model], truth, starts, args.seed, configs[stack])
        )
    ablations = {
        name: pooled(episodes(variant, variant, starts, args.seed, configs["floor_feedforward"]))
        for name, variant in truth_ablations(truth).items()
    }
    tracking = {
        (stack, model): row["tracking_error_m"]
        for stack, rows in stacks.items()
        for model, row in rows.items()
    }
    ratios = {
        "paper_identified_over_shipped": tracking["paper", "identified"]
        / tracking["paper", "shipped"],
        "floor_feedforward_identified_over_shipped": tracking["floor_feedforward", "identified"]
        / tracking["floor_feedforward", "shipped"],
        "floor_feedforward_truth_over_shipped": tracking["floor_feedforward", "truth"]
        / tracking["floor_feedforward", "shipped"],
        "floor_feedforward_identified_over_truth": tracking["floor_feedforward", "identified"]
        / tracking["floor_feedforward", "truth"],
        "disturbance_feedforward_propellant_over_paper": stacks["disturbance_feedforward"][
            "shipped"
        ]["valve_open_time_s"]
        / stacks["paper"]["shipped"]["valve_open_time_s"],
    }
    return {
        "starts": args.starts,
        "excite_s": args.excite_s,
        "seed": args.seed,
        "check_s": args.check_s,
        "check_seed": args.check_seed,
        "platform": {"truth": platform_values(truth), "shipped": platform_values(shipped)},
        "identification": fits,
        "replay_check": replays,
        "stacks": stacks,
        "truth_ablations": ablations,
        "ratios": ratios,
    }


def copy_figures(out: Path) -> None:
    """The replay check's time series, identified and shipped, into docs/sim2real/."""
    FIGURES.mkdir(parents=True, exist_ok=True)
    for name in ("identified", "shipped"):
        shutil.copyfile(
            out / f"replay_{name}" / "replay_series.png",
            FIGURES / f"replay_{name}_series.png",
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--starts", type=int, default=10, help="goal episodes per model")
    parser.add_argument("--excite-s", type=float, default=600.0, help="excitation length, s")
    parser.add_argument("--seed", type=int, default=0, help="seed of starts, noise, maneuver")
    parser.add_argument("--check-s", type=float, default=120.0, help="replay check's log, s")
    parser.add_argument("--check-seed", type=int, default=1, help="replay check's seed")
    parser.add_argument("--out", default="out/sim2real_loop", help="folder for the files")
    add_doc_option(parser)
    args = parser.parse_args()
    results = run(args)
    if args.doc:
        copy_figures(Path(args.out))
    publish("sim2real_loop", results, args.doc)


def _percent(value: float) -> str:
    return f"{100 * value:+.2f}%"


def identification_table(record: dict) -> str:
    """docs/sim2real.md's table: each parameter, the truth, the shipped file, identified."""
    results = record["results"]
    truth, shipped = results["platform"]["truth"], results["platform"]["shipped"]
    fit = results["identification"]["heightmap"]
    estimates, errors = fit["estimates"], fit["errors"]

    def interval(name: str, scale: float = 1.0, digits: str = ".2f") -> str:
        estimate = estimates[name]
        low, high = (scale * v for v in estimate["interval_95"])
        return f"{scale * estimate['value']:{digits}} [{low:{digits}}, {high:{digits}}]"

    def joined(values: list[float], digits: str) -> str:
        return ", ".join(f"{v:{digits}}" for v in values)

    def half_width(estimate: dict) -> float:
        low, high = estimate["interval_95"]
        return (high - low) / 2

    tilt = [estimates[f"floor_tilt_{axis}"] for axis in "xy"]
    count = len(fit["valve_thrust_n"])
    widths = [half_width(estimates[f"valve_thrust_n[{i}]"]) for i in range(count)]
    rows = [
        (
            "valve thrusts (N)",
            joined(truth["valve_thrust_n"], ".1f"),
            joined(shipped["valve_thrust_n"], ".1f"),
            f"{joined(fit['valve_thrust_n'], '.3f')} (+-{min(widths):.3f} to {max(widths):.3f}); "
            f"largest error {100 * errors['thrust_error_max']:.2f}%",
        ),
        (
            "mass (kg)",
            f"{truth['mass_kg']:.2f}",
            f"{shipped['mass_kg']:.2f}",
            f"{interval('mass_kg')} ({_percent(errors['mass_error'])})",
        ),
        (
            "yaw inertia (kg m^2)",
            f"{truth['yaw_inertia_kg_m2']:.3f}",
            f"{shipped['yaw_inertia_kg_m2']:.3f}",
            f"{interval('yaw_inertia_kg_m2', digits='.3f')} "
            f"({_percent(errors['yaw_inertia_error'])})",
        ),
        (
            "valve delay (ms)",
            f"{1e3 * truth['valve_delay_s']:.1f}",
            f"{1e3 * shipped['valve_delay_s']:.1f}",
            interval("valve_delay_s", 1e3),
        ),
        (
            "floor tilt (mm/m)",
            joined([1e3 * t for t in truth["floor_tilt"]], ".3f"),
            joined([1e3 * t for t in shipped["floor_tilt"]], ".3f"),
            f"{joined([1e3 * t['value'] for t in tilt], '.4f')} "
            f"(+-{1e3 * max(half_width(t) for t in tilt):.4f})",
        ),
        (
            "wheel viscous friction (N m s/rad)",
            f"{truth['viscous_friction_nm_s_per_rad']:.4f}",
            f"{shipped['viscous_friction_nm_s_per_rad']:g}",
            interval("viscous_friction_nm_s_per_rad", digits=".5f"),
        ),
        (
            "wheel Coulomb friction (N m)",
            f"{truth['coulomb_friction_nm']:.3f}",
            f"{shipped['coulomb_friction_nm']:g}",
            interval("coulomb_friction_nm", digits=".4f"),
        ),
    ]
    lines = [
        f"From {source(record)}: its identification of a {results['excite_s']:g} s "
        f"`excite --target sim` log on the tilted floor, seed {results['seed']}.",
        "",
    ]
    lines += markdown_table(
        ("parameter", "truth", "shipped file", "identified [95% interval]"), rows, str
    )
    return "\n".join(lines)


def replay_table(record: dict) -> str:
    """docs/sim2real.md's replay check: residual RMS per platform file, next to the noise."""
    results = record["results"]
    rows = []
    for name in REPLAYED:
        residuals = results["replay_check"][name]
        cells = [REPLAY_LABELS[name]]
        for key in ("position_m", "yaw_rad", "wheel_speed_rad_s"):
            stats = residuals[key]
            over = stats["rms_over_noise"]
            shown = f"{over:.3g}" if over < 1000 else f"{over:,.0f}"
            cells.append(f"{stats['rms']:.3g} ({shown}x noise)")
        rows.append(cells)
    lines = [
        f"A {results['check_s']:g} s maneuver of seed {results['check_seed']} on the truth, "
        f"replayed with `--floor tilted`; from {source(record)}.",
        "",
    ]
    lines += markdown_table(
        ("platform file", "position RMS (m)", "yaw RMS (rad)", "wheel speed RMS (rad/s)"),
        rows,
        str,
    )
    return "\n".join(lines)


def loop_table(record: dict) -> str:
    """docs/sim2real.md's closed-loop table: per stack and platform file, on the truth."""
    results = record["results"]
    rows = []
    for stack, model, label in STACK_ROWS:
        row = results["stacks"][stack][model]
        rows.append(
            (
                label,
                FILE_LABELS[model],
                f"{row['tracking_error_m']:.4f}",
                f"{row['valve_open_time_s']:.2f}",
                f"{row['successes']}/{len(row['episodes'])}",
            )
        )
    lines = [
        f"{results['starts']} goal episodes from seeded random starts on the hidden truth "
        f"(seed {results['seed']}), the same seeds for each file; from {source(record)}.",
        "",
    ]
    lines += markdown_table(
        (
            "stack",
            "platform file",
            "mean tracking error (m)",
            "propellant (valve-s)",
            "success",
        ),
        rows,
        str,
    )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
