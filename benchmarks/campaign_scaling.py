"""Episodes/s of one fixed campaign through Ray and through the multiprocessing path.

The campaign: the reference stack and the shipped PPO agent, level 0, the env's floor,
Monte Carlo seed 0, ``--episodes`` episodes each. In one run, on this machine:

- ``multiprocessing``: each cell as ``ff-gym evaluate`` runs its episodes (a fork pool
  of that many processes, each with its env and policy; evaluate runs one worker in its
  own process instead, here a pool of one too, so that no measurement inherits what an
  earlier one built), without the files evaluate writes afterwards;
- ``ray``: `baselines.campaigns.run.run_campaign` on a local Ray instance of that many CPUs,
  its workers started (and the episode code imported) beforehand; the time from the first
  task's submission to the last result (``tasks_wall_s``), rows written as they arrive.

Each at 1 and 2 workers; ``ray_overhead`` is Ray's time over the multiprocessing path's,
minus one, at each count, ``scaling`` each path's speed-up from 1 to 2 workers, and
``rows_identical`` whether Ray's rows hold the multiprocessing path's metrics bit for bit.
``machine_scaling_before`` and ``_after`` are the machine's own speed-up from 1 to 2
processes, measured before and after the paths (a pure-Python loop alone, then two at
once): the ceiling of either path's scaling on a shared machine.
Progress goes to stderr; the last line on stdout is one JSON object.

    python benchmarks/campaign_scaling.py [--episodes 10]
"""

from __future__ import annotations

import argparse
import csv
import json
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path

from baselines.campaigns import run
from baselines.campaigns.grid import Campaign, load_campaign
from baselines.campaigns.table import csv_line, read_table
from baselines.evaluation import montecarlo

POLICIES = ("reference", "ppo-goal")
WORKERS = (1, 2)


def fixed_campaign(folder: Path, episodes: int) -> Campaign:
    file = folder / "campaign.toml"
    file.write_text(f"episodes = {episodes}\npolicies = {list(POLICIES)}\n")
    return load_campaign(file)


def multiprocessing_rate(grid: Campaign, workers: int) -> tuple[float, list[dict]]:
    """(episodes/s, the episode rows) of the grid's cells run one after the other as
    `evaluate` runs a cell's episodes on `workers` processes."""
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
    """The speed-up of the same work from 1 to 2 processes on this machine now."""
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
    """A Ray task: import what an episode needs (a worker's start-up), then hold the CPU
    for a moment so that every worker gets one."""
    import stable_baselines3  # noqa: F401

    import baselines.policies  # noqa: F401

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
        ray.shutdown()
    return summary["episodes_per_s"], warm_up_s, read_table(out / "episodes.csv")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10, help="episodes per policy")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="campaign-scaling-"))
    grid = fixed_campaign(folder, args.episodes)
    result = {"episodes": len(grid.cells()) * grid.episodes, "policies": list(POLICIES)}
    baseline_rows = None
    identical = True
    result["machine_scaling_before"] = machine_scaling()
    for workers in WORKERS:
        print(f"multiprocessing, {workers} workers", file=sys.stderr)
        rate, baseline_rows = multiprocessing_rate(grid, workers)
        result[f"multiprocessing_{workers}_episodes_per_s"] = rate
    for workers in WORKERS:
        print(f"ray, {workers} workers", file=sys.stderr)
        rate, warm_up_s, rows = ray_rate(grid, workers, folder / f"ray-{workers}")
        result[f"ray_{workers}_episodes_per_s"] = rate
        result[f"ray_{workers}_warm_up_s"] = warm_up_s
        by_key = {(row["policy"], row["episode"]): row for row in rows}
        for expected in baseline_rows:
            row = by_key[(expected["policy"], str(expected["episode"]))]
            identical &= metrics_text(row) == metrics_text(expected)
    result["rows_identical"] = identical
    result["machine_scaling_after"] = machine_scaling()
    for workers in WORKERS:
        result[f"ray_overhead_{workers}"] = (
            result[f"multiprocessing_{workers}_episodes_per_s"]
            / result[f"ray_{workers}_episodes_per_s"]
            - 1.0
        )
    for path in ("multiprocessing", "ray"):
        result[f"{path}_scaling_1_to_2"] = (
            result[f"{path}_2_episodes_per_s"] / result[f"{path}_1_episodes_per_s"]
        )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
