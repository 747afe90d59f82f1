"""``ff-gym replay`` and ``ff-gym identify``: the model held against flight logs.

`run_replay` re-simulates a log with a platform file (`ff_gym.sysid.replay`) and writes, to
its folder, ``summary.json`` (residual statistics), ``replay.csv`` (the time series) and the
figures (`baselines.figures.sysid.plot_replay`). `run_identify` fits the platform's
parameters to logs (`ff_gym.sysid.identification`) and writes the platform file, the floor
map beside it (``FILE_floor.csv``: the identified heightmap, or with a heightmap spacing of
0 the tilt on the floor's grid; read with ``--floor FILE_floor.csv --floor-spacing`` the
spacing the report states), its figure (``FILE_floor.png`` and ``.pdf``) and the report
(``FILE_report.md``). Every file is written whole or not at all.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.evaluation.results import markdown_table, write_summary
from baselines.figures.sysid import plot_floor_fit, plot_replay
from ff_gym.files import write_text_whole
from ff_gym.floor import planar_heightmap
from ff_gym.params import PlatformParams, platform_toml
from ff_gym.simulated_plant import resolve_floor
from ff_gym.sysid.flight_record import FlightRecord
from ff_gym.sysid.identification import IdentificationOptions, identify
from ff_gym.sysid.replay import Replay, replay
from hardware.link.config import TopicNames
from hardware.logs.flight_log import read_flight_log


@dataclass(frozen=True)
class ReplaySpec:
    """One replay: the flight ``log`` and its ``topics``, the ``platform`` and the
    ``floor`` (a spec of `ff_gym.simulated_plant.resolve_floor`) it is re-simulated with,
    the ``out`` folder, ``fit_s`` (the seconds at the log's start whose poses fix the
    initial velocity) and ``allow_truncated`` (read a log that did not close up to its
    last complete chunk)."""

    log: Path
    topics: TopicNames
    platform: PlatformParams
    floor: str | dict[str, Any]
    out: Path
    fit_s: float = 20.0
    allow_truncated: bool = False


@dataclass(frozen=True)
class IdentifySpec:
    """One identification: the flight ``logs`` and their ``topics``, the ``platform`` it
    starts from and its ``platform_file`` (None: the shipped REACSA; named in the written
    file), ``out`` (the platform file to write, .toml), ``segment_s`` (multiple-shooting
    segment, s), ``heightmap_spacing_m`` (None: half the platform's
    ``floor.correlation_length_m``; 0: the tilt alone), ``allow_truncated``,
    ``fit_directions`` (fit each valve's direction angle), ``fit_mount`` (their mount
    offsets too) and ``direction_segment_s`` (the segments the direction fit ends on, s)."""

    logs: tuple[Path, ...]
    topics: TopicNames
    platform: PlatformParams
    platform_file: Path | None
    out: Path
    segment_s: float = 3.0
    heightmap_spacing_m: float | None = None
    allow_truncated: bool = False
    fit_directions: bool = False
    fit_mount: bool = False
    direction_segment_s: float = IdentificationOptions.direction_segment_s


def run_replay(spec: ReplaySpec) -> dict[str, Any]:
    """Replay the log and write the files (see the module docstring); the summary."""
    heightmap = resolve_floor(spec.floor, spec.platform, rng=None)
    record = read_flight_log(spec.log, spec.platform, spec.topics, spec.allow_truncated)
    result = replay(record, spec.platform, heightmap, spec.fit_s)
    spec.out.mkdir(parents=True, exist_ok=True)
    write_text_whole(spec.out / "replay.csv", _replay_csv(result))
    summary = result.summary()
    summary["figures"] = [str(p) for p in plot_replay(result, spec.out, heightmap)]
    summary["data"] = [str(spec.out / "replay.csv")]
    write_summary(spec.out, summary)
    return summary


def _replay_csv(result: Replay) -> str:
    header = (
        "time_s,x_log_m,y_log_m,yaw_log_rad,wheel_log_rad_s,"
        "x_sim_m,y_sim_m,yaw_sim_rad,xdot_sim_m_s,ydot_sim_m_s,yawdot_sim_rad_s,wheel_sim_rad_s"
    )
    record = result.record
    imu = [] if record.imu is None else [record.imu]
    if imu:
        header += ",gyro_log_rad_s,fx_log_m_s2,fy_log_m_s2"
    columns = np.column_stack(
        [
            record.times_s,
            record.pose,
            record.wheel_speed_rad_s,
            result.states,
            result.wheel_speed_rad_s,
            *imu,
        ]
    )
    lines = [header] + [",".join(f"{v:.9g}" for v in row) for row in columns]
    return "\n".join(lines) + "\n"


def run_identify(spec: IdentifySpec) -> dict[str, Any]:
    """Identify the platform from the logs and write the files (see the module docstring);
    the summary, with the paths written."""
    params = spec.platform
    records: list[FlightRecord] = [
        read_flight_log(path, params, spec.topics, spec.allow_truncated) for path in spec.logs
    ]
    options = IdentificationOptions(
        spec.segment_s,
        spec.heightmap_spacing_m,
        fit_directions=spec.fit_directions,
        fit_mount=spec.fit_mount,
        direction_segment_s=spec.direction_segment_s,
    )
    result = identify(records, params, options)
    out = spec.out
    floor_path = out.with_name(f"{out.stem}_floor.csv")
    report_path = out.with_name(f"{out.stem}_report.md")
    if result.floor is not None:
        heightmap = result.floor.heightmap
    else:
        heightmap = planar_heightmap(result.params.floor, result.tilt)
    header = (
        f"Identified by ff-gym identify from {len(records)} log(s), starting from "
        f"{spec.platform_file or 'the shipped REACSA file'}:\n"
        + "\n".join(f"  {path}" for path in spec.logs)
        + f"\nFloor: --floor {floor_path} --floor-spacing {heightmap.spacing_m:g} "
        f"(or --floor tilted with this file)"
    )
    summary = {
        "platform_file": str(out),
        "floor_map": str(floor_path),
        "floor_spacing_m": heightmap.spacing_m,
        "floor_origin_m": list(heightmap.origin_m),
        "report": str(report_path),
        "logs": [str(path) for path in spec.logs],
        **result.summary(),
    }
    write_text_whole(out, platform_toml(result.params, header))
    write_text_whole(
        floor_path, "\n".join(",".join(repr(float(h)) for h in row) for row in heightmap.heights_m)
    )
    write_text_whole(report_path, _report(summary))
    if result.floor is not None:
        figures = plot_floor_fit(
            result.floor, floor_path.with_suffix(""), params.floor.size_m, records
        )
        summary["figures"] = [str(path) for path in figures]
    return summary


_KEPT = {
    "never fired": ": the file's thrust and geometry kept",
    "not identifiable": ": the file's geometry kept",
}


def _valve_table(valves: list[dict]) -> list[str]:
    """The report's lines on each valve's fitted direction (`ff_gym.sysid.identifiability`)."""
    lines = ["", "Valve directions (Fisher information at the last stage's start, unit noise):", ""]
    return lines + markdown_table(
        ("valve", "open samples", "yaw span (deg)", "rank", "angle std (deg)", "status"),
        (
            (
                str(v["valve"]),
                str(v["open_samples"]),
                f"{np.degrees(v['yaw_span_rad']):.1f}",
                str(v["rank"]),
                f"{np.degrees(v['direction_std_rad']):.3g}",
                v["status"] + _KEPT.get(v["status"], ""),
            )
            for v in valves
        ),
        format_cell=str,
    )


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
    ]
    lines += markdown_table(
        ("parameter", "file", "identified", "std", "95% interval"),
        (
            (
                name,
                f"{estimate['nominal']:.6g}",
                f"{estimate['value']:.6g}",
                f"{estimate['std']:.3g}",
                "[{:.6g}, {:.6g}]".format(*estimate["interval_95"]),
            )
            for name, estimate in summary["estimates"].items()
        ),
        format_cell=str,
    )
    if "valves_never_fired" in summary:
        listed = ", ".join(str(i) for i in summary["valves_never_fired"])
        lines += ["", f"Never fired in the log(s): valve {listed} (its thrust is the file's)."]
    if "valve_identifiability" in summary:
        lines += _valve_table(summary["valve_identifiability"])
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
