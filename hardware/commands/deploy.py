"""``ff-gym deploy``: a policy on the hardware env (`hardware.deploy`), against the emulator
or the lab."""

from __future__ import annotations

import argparse
from pathlib import Path

from baselines.commands.options import add_stack_arguments, stack_config
from ff_gym.arguments import (
    add_body_start_argument,
    add_floor_arguments,
    add_platform_argument,
    floor_options,
    out_dir,
    platform_file,
)
from ff_gym.params import load_platform
from ff_gym.tasks.docking import docking_platform
from hardware.commands.options import (
    POSE_METAVAR,
    Command,
    add_secure_argument,
    check_config_beside_target,
    check_link_certificates,
    check_poses,
    positive_seconds,
    print_run,
    secured_rehearsal,
)
from hardware.deploy import DeploySpec, run_deploy
from hardware.emulator import SCENE_TASKS, outage_window


def add_arguments(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--policy",
        default="reference",
        help="reference, reference:mpc, a shipped agent's name (ppo-goal) or an agent DIR",
    )
    command.add_argument(
        "--target", default="emulator", help="'emulator' or the lab's link CONFIG (TOML)"
    )
    command.add_argument(
        "--config",
        type=platform_file,
        default=None,
        metavar="FILE",
        help="with --target emulator: the rehearsal's link TOML (topics, QoS, safety bounds; "
        "default: the lab's)",
    )
    add_secure_argument(command)
    add_platform_argument(command, "platform TOML (default: REACSA's)")
    for name, default, text in (
        (
            "--start",
            (0.3, 0.2, 0.0),
            "where the platform starts (checked; the emulator starts there)",
        ),
        ("--goal", (0.0, 0.0, 0.0), "the goal pose, at rest"),
    ):
        command.add_argument(
            name, type=float, nargs=3, default=default, metavar=POSE_METAVAR, help=text
        )
    add_floor_arguments(command)
    command.set_defaults(floor="flat")
    command.add_argument(
        "--emulator-platform",
        type=platform_file,
        default=None,
        help="the platform the emulator emulates (--target emulator; default: --platform): "
        "a hidden truth the policy's --platform file may not match",
    )
    command.add_argument(
        "--pose-outage",
        type=outage_window,
        action="append",
        default=[],
        metavar="START:DURATION",
        help="with --target emulator: no pose from START s after the emulator starts for "
        "DURATION s (repeatable; a rehearsal of a motion-capture outage)",
    )
    command.add_argument(
        "--max-seconds",
        type=positive_seconds,
        default=None,
        help="episode time limit (default: the task's, 150 s to reach a goal)",
    )
    command.add_argument(
        "--task",
        choices=("goal", *SCENE_TASKS),
        default="goal",
        help="the env's task: goal (to --goal), or a docking task (the emulator runs its "
        "scene, a lab's link config names its [scene] topics; --goal unused: the target's "
        "port is the goal)",
    )
    add_body_start_argument(
        command,
        "with --target emulator and a docking --task: its target starts here instead of "
        "being drawn (a rehearsal's scenario)",
    )
    command.add_argument(
        "--seed",
        type=int,
        default=0,
        help="with --target emulator: its seed (floor, sensor noise, the docking target's draw)",
    )
    command.add_argument("--dry-run", action="store_true", help="never open a valve")
    add_stack_arguments(command, thrust_spread=False)
    command.add_argument(
        "--out",
        type=out_dir,
        default=Path("out") / "deploy",
        help="folder for summary.json, trace.npz and the MCAP log",
    )


def run(args: argparse.Namespace) -> None:
    """Check the options, run the episode, print its summary; exit with its status."""
    check_config_beside_target(args)
    if args.pose_outage and args.target != "emulator":
        args.parser.error("--pose-outage goes with --target emulator (the emulator's outage)")
    scene = args.task in SCENE_TASKS
    if args.body_start is not None and not (scene and args.target == "emulator"):
        args.parser.error("--body-start goes with --target emulator and a docking --task")
    params = docking_platform(args.platform) if scene else load_platform(args.platform)
    check_poses(args, params, ("start", "goal"))
    check_link_certificates(args, "deploy")
    with secured_rehearsal(args, "deploy") as identities:
        spec = DeploySpec(
            target=args.target,
            policy=args.policy,
            platform=params,
            start=tuple(args.start),
            goal=tuple(args.goal),
            out=args.out,
            stack=stack_config(args),
            config=args.config,
            identities=identities,
            emulator_platform=args.emulator_platform or args.platform,
            pose_outages=tuple(args.pose_outage),
            floor=floor_options(args),
            max_seconds=args.max_seconds,
            dry_run=args.dry_run,
            task=args.task,
            body_start=None if args.body_start is None else tuple(args.body_start),
            seed=args.seed,
        )
        summary, status = run_deploy(spec)
    print_run(summary, status, args.out, "deploy")
    raise SystemExit(0)  # deploy always ends with its exit status, 0 too


COMMAND = Command(
    name="deploy",
    help="run a policy on the hardware env",
    example="ff-gym deploy --target emulator --secure --policy reference --start 0.3 0.2 0",
    add_arguments=add_arguments,
    run=run,
)
