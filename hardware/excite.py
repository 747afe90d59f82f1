"""``ff-gym excite``: the identification maneuver (`baselines.policies.excitation`), logged to MCAP.

``--target emulator`` or ``--target CONFIG`` (a lab's link TOML) runs it as ``ff-gym deploy``
runs a policy (`hardware.deploy.run_deploy`): on the hardware env with the deadman, the
geofence, the speed limit, the propellant budget and every other safety bound active, the
task ``hold`` (no success ends it), for ``--duration-s``. ``--target sim`` runs the same
policy on the simulated plant, faster than real time, and writes the same log format
(`hardware.logs.flight_log.FlightLogWriter`), stamps starting at 0 ns (a seed gives the same file).

``--survey X Y`` sweeps an X by Y m rectangle around ``--start`` instead of the 1 m square
(logs for the floor's heightmap; its corners must lie on the floor).
``--platform`` and ``--floor`` say what is simulated (``sim``) or emulated (``emulator``): the
hidden truth that identification should find; ``--model`` is the platform file the
maneuver's controller uses (default: the shipped REACSA file, or ``--platform`` on a lab).
The output folder gets ``excite.mcap`` (sim; written whole or not at all) or the deploy
runner's log, and ``summary.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from baselines.policies.excitation import ExcitationPolicy, ExcitationSettings
from ff_gym.params import load_platform

DEFAULT_DURATION_S = 600.0


def run_excite(args: argparse.Namespace) -> tuple[dict[str, Any], int]:
    """Run the maneuver on ``args.target``; (summary, exit status)."""
    from hardware.commands import check_poses

    args.goal = args.start
    check_poses(args)
    settings = _settings(args)
    if args.target != "sim":
        from hardware.deploy import run_deploy

        args.policy, args.max_seconds = "excitation", args.duration_s
        args.dry_run, args.task = False, "hold"
        args.emulator_platform = args.platform
        args.platform = args.model or (args.platform if args.target != "emulator" else None)
        summary, status = run_deploy(args, make_policy=lambda env: ExcitationPolicy(env, settings))
        return summary, status
    return _excite_sim(args, settings), 0


def _settings(args: argparse.Namespace) -> ExcitationSettings:
    """The maneuver: the square, or with ``--survey`` the survey, whose corners must lie on
    the floor (a usage error otherwise)."""
    from ff_gym.env import check_on_floor, floor_fence

    if args.survey is None:
        return ExcitationSettings()
    size_x, size_y = args.survey
    fence = floor_fence(load_platform(args.platform))
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        corner = (args.start[0] + sx * size_x / 2, args.start[1] + sy * size_y / 2)
        try:
            check_on_floor(corner, fence, "a corner of --survey around --start")
        except ValueError as error:
            args.parser.error(str(error))
    return ExcitationSettings(survey_x_m=size_x, survey_y_m=size_y)


def _excite_sim(args: argparse.Namespace, settings: ExcitationSettings) -> dict[str, Any]:
    from baselines.experiments import write_summary
    from ff_gym.arguments import floor_spec
    from ff_gym.env import FloatingPlatformEnv
    from ff_gym.physics import PhysicsOptions
    from ff_gym.simulated_plant import SimulatedPlant
    from hardware.link.config import load_link_config
    from hardware.logs.flight_log import FlightLogWriter, RecordingPlant

    truth = load_platform(args.platform)
    model = load_platform(args.model)
    floor = floor_spec(args)
    topics = load_link_config(args.config).topics
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "excite.mcap"
    partial = args.out / "excite.mcap.partial"
    partial.unlink(missing_ok=True)
    options = PhysicsOptions(wheel_friction=True)
    try:
        with FlightLogWriter(partial, truth, topics) as writer:

            def plant(_: Any) -> RecordingPlant:
                return RecordingPlant(SimulatedPlant(truth, floor, physics_options=options), writer)

            env = FloatingPlatformEnv(
                task="hold", platform=model, max_episode_s=args.duration_s, plant=plant
            )
            policy = ExcitationPolicy(env, settings)
            observation, info = env.reset(
                seed=args.seed, options={"start_state": tuple(args.start)}
            )
            policy.reset(observation, info)
            steps, end = 0, None
            while end is None:
                observation, _, terminated, truncated, info = env.step(policy(observation))
                steps += 1
                if terminated or truncated:
                    end = "time_limit" if truncated else info.get("end_reason", "terminated")
            env.close()
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    os.replace(partial, path)
    summary = {
        "target": "sim",
        "mcap_log": str(path),
        "end_reason": end,
        "duration_s": steps * truth.rates.physics_dt_s,
        "platform": str(args.platform) if args.platform else "REACSA (shipped)",
        "model": str(args.model) if args.model else "REACSA (shipped)",
        "floor": floor,
        "seed": args.seed,
        "valve_open_time_s": float(np.sum(info["valve_open_time_s"])),
        "excitation": policy.describe(),
    }
    write_summary(args.out, summary)
    return summary


def add_arguments(command: argparse.ArgumentParser) -> None:
    """The options of ``ff-gym excite``."""
    from ff_gym.arguments import (
        add_floor_arguments,
        out_dir,
        platform_file,
        positive_float,
        seed_int,
    )
    from hardware.deploy import positive_seconds

    command.add_argument(
        "--target", default="sim", help="'sim', 'emulator' or the lab's link CONFIG (TOML)"
    )
    command.add_argument(
        "--platform",
        type=platform_file,
        default=None,
        help="the platform simulated or emulated (sim, emulator), or the lab's file "
        "(default: REACSA's shipped file)",
    )
    command.add_argument(
        "--model",
        type=platform_file,
        default=None,
        help="the platform file the maneuver's controller uses (default: REACSA's shipped "
        "file; on a lab target --platform)",
    )
    add_floor_arguments(command)
    command.add_argument(
        "--start",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 0.0),
        metavar=("X_M", "Y_M", "YAW_RAD"),
        help="where the maneuver starts and circles around (m, m, rad)",
    )
    command.add_argument(
        "--survey",
        type=positive_float,
        nargs=2,
        default=None,
        metavar=("X_M", "Y_M"),
        help="sweep a rectangle of X by Y m centred on --start in lanes 0.5 m apart instead "
        "of the 1 m square: logs that cover the floor for its heightmap",
    )
    command.add_argument(
        "--duration-s", type=positive_seconds, default=DEFAULT_DURATION_S, help="length, s"
    )
    command.add_argument("--seed", type=seed_int, default=0, help="seed of the simulated noise")
    command.add_argument(
        "--config",
        type=Path,
        default=None,
        help="link TOML: the topic names (sim), the rehearsal's link settings (emulator)",
    )
    command.add_argument(
        "--out", type=out_dir, default=Path("out") / "excite", help="output folder"
    )


def print_result(summary: dict[str, Any], status: int, out: Path) -> None:
    """The summary on stdout; a failed run's one line (`hardware.deploy.exit_line`) on
    stderr and its exit status."""
    from baselines.commands.options import print_json
    from hardware.deploy import exit_line

    print_json(summary)
    if status:
        print(exit_line(summary, status, out, "excite"), file=sys.stderr)
        raise SystemExit(status)
