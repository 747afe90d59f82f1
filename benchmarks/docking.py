"""The reference stack on the docking tasks: capture, its envelope, collisions, the hold.

Runs each policy (``--policies``, default ``reference`` and ``reference:mpc``) on each task
(``--tasks``, default ``dock``) over ``--episodes`` scenarios: episode seeds drawn from
``--seed`` (the reserved `SEED` by default: never used to choose a setting of the docking
stack, which was tuned on the development seeds 0-15), each reset drawing its own start,
target motion and floor map (``floor="random"``, from the episode's seed). Per episode it
records whether the probe was captured inside the envelope, the capture's lateral offset,
misalignment, closing speed and relative yaw rate, how the episode ended (success: the
stack held at rest for the task's 10 s; a failure line: a contact away from the ports, or
the ports meeting outside the envelope; off the floor; the time limit; the target
leaving the floor before the capture, which ends the scenario), the time to
capture and to success, the valve time, and each replan's wall time (also over
`benchmarks.publish.reference_loop_s`, the machine's speed). ``--workers`` processes
share the episodes.

Per task, a figure of every policy on the first scenario (`baselines.figures.docking`:
both bodies' tracks, the keep-out disc and corridor, distance and closing speed over time;
``docking_TASK.png`` in ``--out``, with ``--doc`` also in docs/docking/).

Prints the results as JSON; with ``--doc`` writes ``docs/results/docking.json``, which
docs/docking.md renders (`table`)::

    python -m benchmarks.docking --episodes 100 --workers 2 --doc
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import ff_gym  # noqa: F401  (registers the docking ids)
from baselines.evaluation.results import lookup, markdown_table
from baselines.figures.docking import DockingTrack, plot_docking
from baselines.policies import load_policy
from benchmarks.publish import ROOT, add_doc_option, publish, reference_loop_s
from benchmarks.regenerate import source
from ff_gym.tasks.docking import (
    AWAY_FROM_PORTS,
    OUTSIDE_ENVELOPE,
    STACK_LEFT_FLOOR,
    TARGET_LEFT_FLOOR,
)

SEED = 20261225  # the reserved seed of the docking scenarios
TASKS = {"dock": "FloatingPlatformDock-v0", "debris": "FloatingPlatformDebris-v0"}
CAPTURE_KEYS = ("lateral_m", "misalignment_rad", "closing_speed_m_s", "yaw_rate_rad_s")
_WORKER: dict[tuple[str, str], Any] = {}  # each worker process's env and policy
FIGURES = ROOT / "docs" / "docking"


FAILURE_KINDS = {
    AWAY_FROM_PORTS: "collision",
    OUTSIDE_ENVELOPE: "outside_envelope",
    STACK_LEFT_FLOOR: "off_floor",
}


def failure_kind(failure: str | None) -> str | None:
    """``collision`` (a contact away from the ports), ``outside_envelope`` (the ports
    met outside it), ``off_floor`` (the captured target's rim off the floor), or None, of
    the task's failure line (``info["docking"]["failure"]``)."""
    return next(
        (kind for start, kind in FAILURE_KINDS.items() if (failure or "").startswith(start)),
        None,
    )


def episode(spec: str, task: str, seed: int, drawn: bool = False) -> dict[str, Any]:
    """One seeded episode of `spec` on `task` (see the module docstring); when `drawn`,
    with its ``track`` (`DockingTrack`) and the episode's ``heightmap``."""
    key = (spec, task)
    if key not in _WORKER:
        env = gym.make(TASKS[task])
        _WORKER[key] = (env, load_policy(spec, env))
    env, policy = _WORKER[key]
    observation, info = env.reset(seed=seed, options={"floor": "random"})
    policy.reset(observation, info)
    course = env.unwrapped.course
    track = DockingTrack(policy.settings.standoff_m) if drawn else None
    capture_s, terminated, truncated = None, False, False
    while not (terminated or truncated):
        observation, _, terminated, truncated, info = env.step(policy(observation))
        if capture_s is None and course.live.get("capture") is not None:
            capture_s = info["time_s"]
        if track is not None:
            track.record(env.unwrapped.task, info)
    capture = course.live.get("capture")
    failure = info["docking"]["failure"]
    kind = failure_kind(failure)
    replans = policy.episode_stats()["replanning"]
    return {
        "seed": seed,
        "captured": capture is not None,
        "capture": {k: capture[k] for k in CAPTURE_KEYS} if capture else None,
        "success": info["success_time_s"] is not None,
        "failure": failure,
        "collision": kind == "collision",
        "outside_envelope": kind == "outside_envelope",
        "off_floor": bool(info["off_floor"]) or kind == "off_floor",
        "target_left_floor": (info["docking"]["ended"] or "").startswith(TARGET_LEFT_FLOOR),
        "time_to_capture_s": capture_s,
        "time_to_success_s": info["success_time_s"],
        "valve_open_time_s": float(np.sum(info["valve_open_time_s"])),
        "replan_times_s": list(replans.solve_times_s),
        "replans_failed": replans.fallbacks,
        **({"track": track, "heightmap": env.unwrapped.heightmap} if drawn else {}),
    }


def summary(episodes: list[dict[str, Any]], loop_s: float) -> dict[str, Any]:
    """The rates, the capture's figures and the replanning's over `episodes`."""
    captures = [e["capture"] for e in episodes if e["capture"]]
    replans = np.array([t for e in episodes for t in e["replan_times_s"]])
    times = [e["time_to_capture_s"] for e in episodes if e["captured"]]

    def share(key: str) -> float:
        return float(np.mean([bool(e[key]) for e in episodes]))

    figures = {
        f"capture_{k}_{stat}": float(f(np.array([c[k] for c in captures]))) if captures else None
        for k in CAPTURE_KEYS
        for stat, f in (("median", np.median), ("max", np.max))
    }
    p99 = float(np.percentile(replans, 99)) if replans.size else math.nan
    median = float(np.median(replans)) if replans.size else math.nan
    return {
        "episodes": len(episodes),
        "capture_rate": share("captured"),
        "success_rate": share("success"),
        "collision_rate": share("collision"),
        "outside_envelope_rate": share("outside_envelope"),
        "off_floor_rate": share("off_floor"),
        "target_left_floor_rate": share("target_left_floor"),
        **figures,
        "time_to_capture_s_median": float(np.median(times)) if times else None,
        "valve_open_time_s_median": float(np.median([e["valve_open_time_s"] for e in episodes])),
        "replans": int(replans.size),
        "replans_failed": int(sum(e["replans_failed"] for e in episodes)),
        "replan_ms_median": median * 1e3,
        "replan_ms_p99": p99 * 1e3,
        "replan_loops_median": median / loop_s,
        "replan_loops_p99": p99 / loop_s,
    }


def first_scenario_figure(
    task: str, drawn: dict[str, dict[str, Any]], seed: int, out: Path
) -> list[Path]:
    """``out/docking_TASK.png`` (and .pdf) of the first scenario's episodes (`drawn`:
    policy -> its `episode` with ``track`` and ``heightmap``; `seed` for the title)."""
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make(TASKS[task])
    base = env.unwrapped
    files = plot_docking(
        {spec: run["track"] for spec, run in drawn.items()},
        out / f"docking_{task}",
        base.params.floor.size_m,
        next(iter(drawn.values()))["heightmap"],
        base.task.target.capture.closing_speed_m_s,
        f"{task}: the first scenario (seed {seed})",
    )
    env.close()
    return files


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.docking", description=__doc__)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--policies", nargs="+", default=["reference", "reference:mpc"])
    parser.add_argument("--tasks", nargs="+", choices=sorted(TASKS), default=["dock"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "docking", help="figures")
    add_doc_option(parser)
    args = parser.parse_args()
    seeds = np.random.default_rng(args.seed).integers(0, 2**31 - 1, args.episodes).tolist()
    loop_s = reference_loop_s()
    runs, figures = {}, []
    drawn = [index == 0 for index in range(len(seeds))]  # the first scenario's track
    with ProcessPoolExecutor(args.workers) as pool:
        for task in args.tasks:
            first = {}
            for spec in args.policies:
                count = len(seeds)
                done = list(pool.map(episode, [spec] * count, [task] * count, seeds, drawn))
                first[spec] = done[0]
                done[0] = {k: v for k, v in done[0].items() if k not in ("track", "heightmap")}
                runs[task, spec] = done
                captured = np.mean([run["captured"] for run in done])
                print(f"{task} {spec}: captured {captured:.0%}", file=sys.stderr)
            figures += first_scenario_figure(task, first, seeds[0], args.out)
    loop_s = min(loop_s, reference_loop_s())  # the machine's speed, before and after
    if args.doc:
        FIGURES.mkdir(parents=True, exist_ok=True)
        for path in figures:
            if path.suffix == ".png":
                shutil.copyfile(path, FIGURES / path.name)
    rows = [
        {"task": task, "policy": spec, **summary(done, loop_s), "runs": done}
        for (task, spec), done in runs.items()
    ]
    results = {"seed": args.seed, "reference_loop_s": loop_s, "rows": rows}
    publish("docking", results, args.doc)


COLUMNS = (
    ("capture_rate", "captured"),
    ("success_rate", "held 10 s"),
    ("collision_rate", "collisions"),
    ("outside_envelope_rate", "met outside the envelope"),
    ("off_floor_rate", "off the floor"),
    ("target_left_floor_rate", "target left the floor first"),
    ("capture_lateral_m_max", "lateral max (m)"),
    ("capture_misalignment_rad_max", "misalignment max (rad)"),
    ("capture_closing_speed_m_s_max", "closing max (m/s)"),
    ("capture_yaw_rate_rad_s_max", "yaw rate max (rad/s)"),
    ("time_to_capture_s_median", "time to capture (s)"),
    ("valve_open_time_s_median", "valve time (s)"),
    ("replan_ms_median", "replan median (ms)"),
    ("replan_ms_p99", "replan p99 (ms)"),
    ("replans_failed", "replans failed"),
)


def table(record: dict[str, Any]) -> str:
    """The docking table: task x policy (see the module docstring)."""
    results = record["results"]
    rows = results["rows"]
    lines = [
        f"{rows[0]['episodes']} scenarios per row (reserved seed {results['seed']}, each with "
        f"its own floor map), sensor noise on; from {source(record)}.",
        "",
    ]
    lines += markdown_table(
        ["task", "policy", *(name for _, name in COLUMNS)],
        [[r["task"], r["policy"], *(lookup(r, key) for key, _ in COLUMNS)] for r in rows],
    )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
