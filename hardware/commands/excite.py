"""``ff-gym excite``: the identification maneuver (`hardware.excite`) on the simulated
plant, the emulator or the lab, logged to MCAP."""

from __future__ import annotations

import argparse
from pathlib import Path

from baselines.policies.excitation import ExcitationSettings
from ff_gym.arguments import (
    add_floor_arguments,
    add_platform_argument,
    floor_options,
    floor_spec,
    out_dir,
    platform_file,
    positive_float,
    seed_int,
)
from ff_gym.env import check_on_floor, floor_fence
from ff_gym.params import PlatformParams, load_platform
from hardware.commands.options import (
    LINK_TARGETS,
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
from hardware.excite import DEFAULT_DURATION_S, ExciteSpec, run_excite


def add_arguments(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--target", default="sim", help="'sim', 'emulator' or the lab's link CONFIG (TOML)"
    )
    add_platform_argument(
        command,
        "the platform simulated or emulated (sim, emulator), or the lab's file "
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
        metavar=POSE_METAVAR,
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
    add_secure_argument(command)
    command.add_argument(
        "--out", type=out_dir, default=Path("out") / "excite", help="output folder"
    )


def run(args: argparse.Namespace) -> None:
    """Check the options, run the maneuver, print its summary (a failure's exit status).

    ``--platform`` is what is simulated or emulated, the lab's on a lab; ``--model`` is what
    the maneuver's controller uses (default: the shipped file, on a lab ``--platform``)."""
    check_config_beside_target(args)
    platform = load_platform(args.platform)
    check_poses(args, platform, ("start",))  # the goal is the start
    settings = _settings(args, platform)
    lab = args.target not in LINK_TARGETS
    model_file = args.platform if lab and args.model is None else args.model
    model = platform if model_file == args.platform else load_platform(model_file)
    if args.target == "sim":
        floor_spec(args, platform)  # the simulated floor's usage errors, before the run
    else:
        check_link_certificates(args, "excite")
    with secured_rehearsal(args, "excite") as identities:
        spec = ExciteSpec(
            target=args.target,
            platform=platform,
            platform_file=args.platform,
            model=model,
            model_file=model_file,
            start=tuple(args.start),
            out=args.out,
            floor=floor_options(args),
            settings=settings,
            duration_s=args.duration_s,
            seed=args.seed,
            config=args.config,
            identities=identities,
        )
        summary, status = run_excite(spec)
    print_run(summary, status, args.out, "excite")


def _settings(args: argparse.Namespace, platform: PlatformParams) -> ExcitationSettings:
    """The maneuver: the square, or with ``--survey`` the survey, whose corners must lie on
    the floor (a usage error otherwise)."""
    if args.survey is None:
        return ExcitationSettings()
    size_x, size_y = args.survey
    fence = floor_fence(platform)
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        corner = (args.start[0] + sx * size_x / 2, args.start[1] + sy * size_y / 2)
        try:
            check_on_floor(corner, fence, "a corner of --survey around --start")
        except ValueError as error:
            args.parser.error(str(error))
    return ExcitationSettings(survey_x_m=size_x, survey_y_m=size_y)


COMMAND = Command(
    name="excite",
    help="the identification maneuver, logged to MCAP (sim, emulator or the lab)",
    example="ff-gym excite --target sim --floor tilted --duration-s 600 --out out/excite",
    add_arguments=add_arguments,
    run=run,
)
