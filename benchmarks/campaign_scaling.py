"""Episodes/s of one fixed campaign through Ray and through the multiprocessing path.

The campaign: the reference stack and the shipped PPO agent, level 0, the env's floor,
Monte Carlo seed 0, ``--episodes`` episodes each. In one run, on the machine it runs on:

- ``multiprocessing``: each cell as ``ff-gym evaluate`` runs its episodes (a fork pool
  of that many processes, each with its env and policy; evaluate runs one worker in its
  own process instead, here a pool of one too, so that no measurement inherits what an
  earlier one built), without the files evaluate writes afterwards;
- ``ray``: `baselines.campaigns.run.run_campaign` on a local Ray instance of that many CPUs;
  the time from the first task's submission to the last result (``tasks_wall_s``), rows
  written as they arrive.

Both paths time the same work: before either is timed, its processes have imported what
an episode needs (`warm_imports`: torch, stable-baselines3, the policies), the pool's by
inheriting this process's imports through fork, Ray's workers in a warm-up task
(``warm_up_s``, not timed); within the time, each worker builds its env and policy for
every cell it runs, and runs its episodes.

Each at 1 and 2 workers; ``ray_time_ratio`` is Ray's time per episode over the
multiprocessing path's at each count (``ray_overhead`` that minus one), ``scaling`` each
path's speed-up from 1 to 2 workers, and ``rows_identical`` whether Ray's rows hold the
multiprocessing path's metrics bit for bit. ``machine_scaling_before`` and ``_after`` are
the machine's own speed-up from 1 to 2 processes, measured before and after the paths (a
pure-Python loop alone, then two at once), and ``reference_loop_s`` is
`benchmarks.publish.reference_loop_s`. Progress goes to stderr; the results go to stdout
as JSON, and with ``--doc`` to ``docs/results/campaign_scaling.json`` (docs/campaigns.md's
"Speed", rendered by `speed`)::

    python -m benchmarks.campaign_scaling --episodes 20 --doc
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from baselines.campaigns import run
from baselines.campaigns.grid import Campaign, load_campaign
from baselines.campaigns.table import csv_line, read_table
from baselines.evaluation import montecarlo
from benchmarks.publish import add_doc_option, publish, reference_loop_s
from benchmarks.regenerate import source

POLICIES = ("reference", "ppo-goal")
WORKERS = (1, 2)


def fixed_campaign(folder: Path, episodes: int) -> Campaign:
    file = folder / "campaign.toml"
    file.write_text(f"episodes = {episodes}\npolicies = {list(POLICIES)}\n")
    return load_campaign(file)


def warm_imports() -> None:
    """Import what an episode of either policy needs (a worker's start-up): torch,
    stable-baselines3 and the policies."""
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401

    import baselines.policies  # noqa: F401


def multiprocessing_rate(grid: Campaign, workers: int) -> tuple[float, list[dict]]:
    """(episodes/s, the episode rows) of the grid's cells run one after the other as
    `evaluate` runs a cell's episodes on `workers` processes (forked from this process,
    which has run `warm_imports`)."""
    rows, started = [], time.perf_counter()
    for cell in grid.cells():
        scenario = grid.scenario(cell, Path())
        seeds = montecarlo.montecarlo_seeds(grid.episodes, cell.base_seed)
        context = multiprocessing.get_context("fork")
        with context.Pool(workers, montecarlo._init_worker, (scenario,)) as pool:
            results = list(pool.imap(montecarlo._montecarlo_episode, seeds))
        rows += montecarlo.episode_rows(cell.policy, [record for record, _ in results])
    return len(rows) / (time.perf_counter() - started), rows


def _spin(iterations: int) -> float:
    """Seconds of a pure-Python loop of `iterations` additions."""
    started = time.perf_counter()
    total = 0
    for i in range(iterations):
        total += i
    return time.perf_counter() - started


def machine_scaling(iterations: int = 20_000_000) -> float:
    """The speed-up of the same work from 1 to 2 processes on the machine, at the call."""
    with multiprocessing.get_context("fork").Pool(2) as pool:
        alone = pool.apply(_spin, (iterations,))
        started = time.perf_counter()
        pool.map(_spin, [iterations, iterations], chunksize=1)
        both = time.perf_counter() - started
    return 2 * alone / both


def metrics_text(row: dict) -> list[str]:
    """The EPISODE_COLUMNS of `row` as the table's text (a table row is text already)."""
    values = [row[column] for column in montecarlo.EPISODE_COLUMNS]
    return next(csv.reader([csv_line(values)]))


def _warm_up() -> None:
    """A Ray task: `warm_imports`, then hold the CPU for a moment so that every worker
    gets one."""
    warm_imports()
    time.sleep(1.0)


def ray_rate(grid: Campaign, workers: int, out: Path) -> tuple[float, float, list]:
    """(episodes/s, warm-up s, the table's rows) of the grid on a local Ray instance."""
    ray = run.start_ray(workers=workers)
    try:
        started = time.perf_counter()
        ray.get([ray.remote(_warm_up).remote() for _ in range(workers)])
        warm_up_s = time.perf_counter() - started
        summary = run.run_campaign(grid, out)
    finally:
        run.shutdown_local_ray(ray)
    return summary["episodes_per_s"], warm_up_s, read_table(out / "episodes.csv")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20, help="episodes per policy")
    add_doc_option(parser)
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="campaign-scaling-"))
    grid = fixed_campaign(folder, args.episodes)
    results: dict[str, Any] = {
        "episodes_per_policy": grid.episodes,
        "episodes": len(grid.cells()) * grid.episodes,
        "policies": list(POLICIES),
        "reference_loop_s": reference_loop_s(),
        "machine_scaling_before": machine_scaling(),
    }
    warm_imports()  # the pool's workers inherit it: warm, as Ray's are
    paths: dict[str, dict[str, Any]] = {"multiprocessing": {}, "ray": {}}
    baseline_rows: list[dict] = []
    for workers in WORKERS:
        print(f"multiprocessing, {workers} workers", file=sys.stderr, flush=True)
        rate, baseline_rows = multiprocessing_rate(grid, workers)
        paths["multiprocessing"][str(workers)] = {"episodes_per_s": rate}
    identical = True
    for workers in WORKERS:
        print(f"ray, {workers} workers", file=sys.stderr, flush=True)
        rate, warm_up_s, rows = ray_rate(grid, workers, folder / f"ray-{workers}")
        paths["ray"][str(workers)] = {"episodes_per_s": rate, "warm_up_s": warm_up_s}
        by_key = {(row["policy"], row["episode"]): row for row in rows}
        for expected in baseline_rows:
            row = by_key[(expected["policy"], str(expected["episode"]))]
            identical &= metrics_text(row) == metrics_text(expected)
    results["machine_scaling_after"] = machine_scaling()
    for path in paths.values():
        path["scaling_1_to_2"] = path["2"]["episodes_per_s"] / path["1"]["episodes_per_s"]
    ratio = {
        str(workers): paths["multiprocessing"][str(workers)]["episodes_per_s"]
        / paths["ray"][str(workers)]["episodes_per_s"]
        for workers in WORKERS
    }
    results |= paths | {
        "ray_time_ratio": ratio,
        "ray_overhead": {workers: value - 1.0 for workers, value in ratio.items()},
        "rows_identical": identical,
    }
    publish("campaign_scaling", results, args.doc)


def speed(record: dict[str, Any]) -> str:
    """docs/campaigns.md's "Speed": the table of both paths and what it says."""
    results = record["results"]
    mp, ray = results["multiprocessing"], results["ray"]

    def rates(path: dict) -> str:
        return (
            f"{path['1']['episodes_per_s']:.2f} episodes/s | "
            f"{path['2']['episodes_per_s']:.2f} episodes/s | {path['scaling_1_to_2']:.2f}x"
        )

    ratio = results["ray_time_ratio"]
    same = "hold the same rows bit for bit" if results["rows_identical"] else "differ in rows"
    lines = [
        f"{source(record)} runs one fixed campaign, the reference stack and the PPO agent "
        f"with {results['episodes_per_policy']} episodes each ({results['episodes']} "
        "episodes), four ways:",
        "",
        "| path | 1 worker | 2 workers | speed-up 1 to 2 |",
        "|---|---|---|---|",
        f"| multiprocessing (`ff-gym evaluate`'s pool, cell after cell) | {rates(mp)} |",
        f"| Ray (`ff-gym campaign`, local instance) | {rates(ray)} |",
        "| the machine itself (a pure-Python loop alone, then two at once) | | | "
        f"{results['machine_scaling_before']:.2f}x before, "
        f"{results['machine_scaling_after']:.2f}x after |",
        "",
        f"Ray's time per episode is {ratio['1']:.3f}x the multiprocessing path's with one "
        f"worker (`ray_time_ratio`) and {ratio['2']:.3f}x with two; the two paths {same} "
        f"(`rows_identical`). Ray's workers took {ray['1']['warm_up_s']:.1f} s and "
        f"{ray['2']['warm_up_s']:.1f} s to start and import (`warm_up_s`, not counted). The "
        "same run timed an empty 10-million-iteration Python loop at "
        f"{results['reference_loop_s']:.3f} s (`benchmarks.publish.reference_loop_s`).",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
