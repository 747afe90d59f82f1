"""``ff-gym replay`` and ``ff-gym identify``: the model held against flight logs.

``replay LOG.mcap`` re-simulates a log with a platform file (`ff_gym.sysid.replay`) and writes,
to ``--out``, ``summary.json`` (residual statistics), ``replay.csv`` (the time series) and
the figures (`baselines.figures.plot_replay`). ``identify LOG.mcap [...] --out FILE.toml``
fits the platform's parameters (`ff_gym.sysid.identification`) and writes the platform file, the
floor map beside it (``FILE_floor.csv``: the identified heightmap, or with
``--heightmap-spacing 0`` the tilt on the floor's grid; read with ``--floor FILE_floor.csv
--floor-spacing`` the spacing the report states), its figure (``FILE_floor.png`` and
``.pdf``) and the report (``FILE_report.md``). Every file is written whole or not at all.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from ff_gym.params import PlatformParams, load_platform, platform_toml
from ff_gym.sysid.flight_record import FlightRecord


def _records(args: argparse.Namespace, params: PlatformParams) -> list[FlightRecord]:
    from hardware.link.config import load_link_config
    from hardware.logs.flight_log import read_flight_log

    topics = load_link_config(args.config).topics
    return [read_flight_log(path, params, topics, args.allow_truncated) for path in args.logs]


def run_replay(args: argparse.Namespace) -> dict:
    from baselines.experiments import write_summary
    from baselines.figures import plot_replay
    from ff_gym.arguments import floor_spec
    from ff_gym.simulated_plant import resolve_floor
    from ff_gym.sysid.replay import replay

    params = load_platform(args.platform)
    heightmap = resolve_floor(floor_spec(args), params, rng=None)
    (record,) = _records(args, params)
    result = replay(record, params, heightmap, args.fit_s)
    args.out.mkdir(parents=True, exist_ok=True)
    _write_atomic(args.out / "replay.csv", _replay_csv(result))
    summary = result.summary()
    summary["figures"] = [str(p) for p in plot_replay(result, args.out, heightmap)]
    summary["data"] = [str(args.out / "replay.csv")]
    write_summary(args.out, summary)
    return summary


def _replay_csv(result) -> str:
    header = (
        "time_s,x_log_m,y_log_m,yaw_log_rad,wheel_log_rad_s,"
        "x_sim_m,y_sim_m,yaw_sim_rad,xdot_sim_m_s,ydot_sim_m_s,yawdot_sim_rad_s,wheel_sim_rad_s"
    )
    record = result.record
    columns = np.column_stack(
        [
            record.times_s,
            record.pose,
            record.wheel_speed_rad_s,
            result.states,
            result.wheel_speed_rad_s,
        ]
    )
    lines = [header] + [",".join(f"{v:.9g}" for v in row) for row in columns]
    return "\n".join(lines) + "\n"


def run_identify(args: argparse.Namespace) -> dict:
    from ff_gym.floor import planar_heightmap
    from ff_gym.sysid.identification import IdentificationOptions, identify

    params = load_platform(args.platform)
    records = _records(args, params)
    result = identify(
        records, params, IdentificationOptions(args.segment_s, args.heightmap_spacing)
    )
    out: Path = args.out
    floor_path = out.with_name(f"{out.stem}_floor.csv")
    report_path = out.with_name(f"{out.stem}_report.md")
    if result.floor is not None:
        heightmap = result.floor.heightmap
    else:
        heightmap = planar_heightmap(result.params.floor, result.tilt)
    header = (
        f"Identified by ff-gym identify from {len(records)} log(s), starting from "
        f"{args.platform or 'the shipped REACSA file'}:\n"
        + "\n".join(f"  {path}" for path in args.logs)
        + f"\nFloor: --floor {floor_path} --floor-spacing {heightmap.spacing_m:g} "
        f"(or --floor tilted with this file)"
    )
    summary = {
        "platform_file": str(out),
        "floor_map": str(floor_path),
        "floor_spacing_m": heightmap.spacing_m,
        "floor_origin_m": list(heightmap.origin_m),
        "report": str(report_path),
        "logs": [str(path) for path in args.logs],
        **result.summary(),
    }
    _write_atomic(out, platform_toml(result.params, header))
    _write_atomic(
        floor_path, "\n".join(",".join(repr(float(h)) for h in row) for row in heightmap.heights_m)
    )
    _write_atomic(report_path, _report(summary))
    if result.floor is not None:
        from baselines.figures import plot_floor_fit

        figures = plot_floor_fit(
            result.floor, floor_path.with_suffix(""), params.floor.size_m, records
        )
        summary["figures"] = [str(path) for path in figures]
    return summary


def _report(summary: dict) -> str:
    """The fit's report in markdown: estimates with intervals, residuals before/after."""
    residual = summary["pose_residual_rms_over_noise"]
    lines = [
        "# Identification report",
        "",
        f"Logs: {', '.join(summary['logs'])} ({summary['duration_s']:.0f} s, "
        f"{summary['pose_samples']} pose samples, {summary['segments']} segments).",
        "",
        "Pose residual RMS in units of the sensor noise (1.0: the model explains the log "
        f"to the noise): {residual['before']:.3f} with the starting file, "
        f"{residual['after']:.3f} identified.",
        "",
        "| parameter | file | identified | std | 95% interval |",
        "|---|---|---|---|---|",
    ]
    for name, estimate in summary["estimates"].items():
        low, high = estimate["interval_95"]
        lines.append(
            f"| {name} | {estimate['nominal']:.6g} | {estimate['value']:.6g} | "
            f"{estimate['std']:.3g} | [{low:.6g}, {high:.6g}] |"
        )
    floor = summary["floor_heightmap"]
    if floor is None:
        lines += ["", "Floor: the tilt alone (no heightmap asked for)."]
    else:
        residual = floor["pose_residual_rms_over_noise"]
        lines += [
            "",
            f"Floor heightmap ({floor['spacing_m']:g} m nodes, fitted jointly with the body's "
            f"parameters): {100 * floor['covered_fraction']:.0f}% of the floor's "
            "nodes covered (slope known to 5% of the floor's max_slope); elsewhere the map "
            f"is the tilt. Pose residual RMS over noise: {residual['tilt_only']:.3f} with the "
            f"tilt alone, {residual['heightmap']:.3f} with the map. Steepest slope "
            f"{floor['max_slope']:.3g}.",
        ]
    lines += [
        "",
        f"Platform file: {summary['platform_file']}; floor map: {summary['floor_map']} "
        f"(spacing {summary['floor_spacing_m']:g} m, rows y, columns x).",
    ]
    return "\n".join(lines) + "\n"


def _write_atomic(path: Path, text: str) -> None:
    partial = path.with_name(path.name + ".partial")
    partial.write_text(text)
    os.replace(partial, path)


def toml_out(text: str) -> Path:
    """argparse type: a .toml file to write, in a writable directory."""
    path = Path(text)
    if path.suffix != ".toml":
        raise argparse.ArgumentTypeError(f"the platform file to write must end in .toml: {text}")
    parent = path.absolute().parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{parent} is not a writable directory")
    return path


def register(commands: argparse._SubParsersAction) -> None:
    """Add ``replay`` and ``identify`` to the ``ff-gym`` subparsers."""
    from ff_gym.arguments import (
        add_floor_arguments,
        non_negative_float,
        out_dir,
        platform_file,
        positive_float,
    )

    def common(command: argparse.ArgumentParser) -> None:
        command.add_argument(
            "--platform",
            type=platform_file,
            default=None,
            help="platform TOML (default: REACSA's shipped file)",
        )
        command.add_argument(
            "--config", type=Path, default=None, help="link TOML naming the log's topics"
        )
        command.add_argument(
            "--allow-truncated",
            action="store_true",
            help="read a log that did not close (a crash) up to its last complete chunk",
        )

    replay = commands.add_parser(
        "replay",
        help="re-simulate a flight log with a platform file; where model and log part",
        epilog="example: ff-gym replay out/excite/excite.mcap --floor tilted --out out/replay",
    )
    replay.add_argument("logs", nargs=1, type=Path, metavar="LOG.mcap")
    common(replay)
    add_floor_arguments(replay)
    replay.set_defaults(floor="flat")
    replay.add_argument(
        "--fit-s",
        type=positive_float,
        default=20.0,
        help="seconds at the log's start whose poses fix the initial velocity",
    )
    replay.add_argument("--out", type=out_dir, default=Path("out") / "replay", help="folder")
    replay.set_defaults(func=lambda args: _print(run_replay(args)))

    identify = commands.add_parser(
        "identify",
        help="fit valve thrusts, mass, inertia, valve delay, floor tilt, wheel friction",
        epilog="example: ff-gym identify out/excite/excite.mcap --out identified.toml",
    )
    identify.add_argument("logs", nargs="+", type=Path, metavar="LOG.mcap")
    common(identify)
    identify.add_argument(
        "--segment-s", type=positive_float, default=3.0, help="multiple-shooting segment, s"
    )
    identify.add_argument(
        "--heightmap-spacing",
        type=non_negative_float,
        default=None,
        metavar="M",
        help="node spacing of the floor's heightmap, m (default: half the platform file's "
        "floor.correlation_length_m; 0: the tilt alone)",
    )
    identify.add_argument(
        "--out", type=toml_out, required=True, help="the platform file to write (.toml)"
    )
    identify.set_defaults(func=lambda args: _print(run_identify(args)))


def _print(summary: dict) -> None:
    from baselines.commands.options import print_json

    print_json(summary)
    print("written: " + ", ".join(_written(summary)), file=sys.stderr)


def _written(summary: dict) -> list[str]:
    keys = ("platform_file", "floor_map", "report")
    return [summary[k] for k in keys if k in summary] + summary.get("figures", [])
