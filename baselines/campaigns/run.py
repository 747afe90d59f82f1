"""A campaign's Ray runner: `run_campaign` runs each episode (and each training run) of a
`Campaign` as one Ray task and appends each result to the campaign's table as it arrives.

Ray is a local instance (`start_ray`: loopback only, no dashboard) or a cluster. Each
episode task runs `baselines.evaluation.montecarlo.scenario_episode`, the episode
function of evaluate's workers, so a cell's rows hold evaluate's ``episodes.csv`` values
bit for bit, whatever the number of workers and the order the tasks ran in.

Files in ``out``:

- ``episodes.csv``: one row per finished episode, columns `baselines.campaigns.table.TABLE`;
- ``failures.csv``: one row per episode that failed (an exception in the episode, or its
  worker lost more often than Ray retries it), columns `baselines.campaigns.table.FAILURES`;
- ``agents/NAME/``: the agents of the training runs;
- ``summary.json``: what the last run did; the report of `baselines.campaigns.report`.

Resuming: a rerun into the same ``out`` runs only the episodes (and training runs) that
have no result yet, failed ones included; the table is only ever appended to (see
`baselines.campaigns.table`), so a crash or Ctrl-C leaves every finished episode in it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import shutil
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from baselines.campaigns.grid import Campaign, Cell
from baselines.campaigns.report import write_report
from baselines.campaigns.table import EXTRA_METRICS, FAILURES, TABLE, Table, row_key
from baselines.evaluation.montecarlo import (
    Scenario,
    episode_rows,
    montecarlo_seeds,
    scenario_episode,
)
from baselines.evaluation.results import write_summary
from baselines.learning.config import TrainConfig
from baselines.learning.train import train
from ff_gym.hold import hold

RETRIES = 3  # Ray reruns a task this often when its worker dies under it
SERVERS_GRACE_S = 0.1  # a local instance's processes get this long after SIGTERM, then SIGKILL
WAIT_S = 0.1  # the longest the driver waits inside Ray at once: a Ctrl-C lands this soon
MISSING_RAY = "needs Ray, the [scale] extra: pip install 'ff-gym[scale]'"


def import_ray(local: bool) -> Any:
    """Ray, with its usage reporting off; for a local instance (`local`) also with every
    Ray server on the loopback: Ray then takes this node's address as 127.0.0.1, and its
    servers bind to it alone. ImportError when Ray is not installed."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if local:
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # Ray's switch to stay local
    import ray  # the scale extra, imported only once the switches above are set

    return ray


def start_ray(address: str | None = None, workers: int | None = None) -> Any:
    """Connect to the Ray cluster at `address`, or start a local instance of `workers` CPUs
    (default: this machine's) on the loopback, with no dashboard; returns the module."""
    ray = import_ray(local=address is None)
    if address is None and ray.util.get_node_ip_address() != "127.0.0.1":
        raise RuntimeError(
            "Ray was imported before a local instance could be kept on the loopback: "
            "call baselines.campaigns.run.start_ray before importing ray"
        )
    quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
    if address is not None:
        ray.init(address=address, **quiet)
    else:
        ray.init(
            num_cpus=workers or os.cpu_count() or 1,
            include_dashboard=False,
            object_store_memory=100 * 2**20,  # results are small dicts
            **quiet,
        )
    return ray


def _episode_task(scenario: Scenario, seed: int, *trained: Any) -> dict[str, Any]:
    """A Ray task: the record of one episode (`scenario_episode`) and the worker that
    ran it; `trained` are the results of the training runs it waited for."""
    return {"record": scenario_episode(scenario, seed), "worker": _worker_name()}


def _training_task(config: TrainConfig, out: str) -> dict[str, Any]:
    """A Ray task: `baselines.learning.train.train` into `out` (its partial files removed
    first)."""
    shutil.rmtree(out, ignore_errors=True)
    return {**train(config, Path(out)), "worker": _worker_name()}


def _worker_name() -> str:
    """HOST:PID of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _one_line(error: BaseException) -> str:
    """An exception of a task as one line: the task's own exception when Ray wraps it."""
    cause = getattr(error, "cause", None) or error
    while getattr(cause, "cause", None) is not None:  # a failed training under an episode
        cause = cause.cause
    return " ".join(f"{type(cause).__name__}: {cause}".split())[:1000]


def episode_row(cell: Cell, episode: int, result: dict[str, Any]) -> dict[str, Any]:
    """The `TABLE` row of episode `episode` of `cell` from its task's result."""
    record = result["record"]
    metrics = episode_rows(cell.policy, [record])[0]
    return {
        **metrics,
        **dataclasses.asdict(cell),
        "episode": episode,
        **{name: record.get(name) for name in EXTRA_METRICS},
        "worker": result["worker"],
    }


def run_campaign(
    campaign: Campaign,
    out: Path,
    address: str | None = None,
    workers: int | None = None,
    progress: Callable[[int], Any] | None = None,
) -> dict[str, Any]:
    """Run what `campaign` still lacks in `out` as Ray tasks, appending each result to its
    table as it arrives; then write ``summary.json`` and the report; returns the summary
    (``wall_s``: all of it; ``tasks_wall_s``: from the first task's submission to the last
    result, what ``episodes_per_s`` divides by).

    Ray is the one already initialized in this process, else a cluster at `address`,
    else a local instance of `workers` CPUs (`start_ray`); `workers` with an `address`
    caps the episodes in flight. `progress(total)` makes a bar with ``update(n)`` and
    ``close()``. A worker lost mid-task has its task rerun (up to `RETRIES` times); an
    episode that raises is a row of ``failures.csv`` and the others go on. Ctrl-C raises
    KeyboardInterrupt, every row written stays; Ray ends the tasks in flight when this
    process leaves it (`ray.shutdown`; an instance it did not start runs them to their
    end, their results unwritten).
    """
    started = time.perf_counter()
    started_s = time.time()  # what `shutdown_local_ray` ends is younger than this
    out.mkdir(parents=True, exist_ok=True)
    table = Table.open(out / "episodes.csv", TABLE)
    failures = Table.open(out / "failures.csv", FAILURES)
    done = {row_key(row) for row in table.rows}
    agents = out / "agents"
    cells = campaign.cells()
    todo = [
        (cell, episode, seed)
        for cell in cells
        for episode, seed in enumerate(montecarlo_seeds(campaign.episodes, cell.base_seed))
        if cell.key(episode) not in done
    ]
    owned = not _ray_initialized()
    try:
        ray = start_ray(address, workers) if owned else import_ray(local=False)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        options = {"max_retries": RETRIES, "retry_exceptions": False}
        episode_task = ray.remote(num_cpus=1, **options)(_episode_task)
        training_task = ray.remote(_training_task)
        trainings = {
            name: training_task.options(num_cpus=_training_cpus(config, cpus), **options).remote(
                config, str(agents / name)
            )
            for name, config in campaign.trainings.items()
            if not (agents / name / "train_summary.json").exists()
        }

        def submit(item: tuple[Cell, int, int]) -> Any:
            cell, _, seed = item
            waits = [trainings[cell.policy]] if cell.policy in trainings else []
            return episode_task.remote(campaign.scenario(cell, agents), seed, *waits)

        def finished(item: tuple[Cell, int, int], result: dict[str, Any]) -> None:
            table.append(episode_row(item[0], item[1], result))
            hold(f"result:{len(table.rows) - len(done)}")

        def failed(item: tuple[Cell, int, int], error: str) -> None:
            cell, episode, seed = item
            row = {**dataclasses.asdict(cell), "episode": episode, "seed": seed, "error": error}
            failures.append(row)

        in_flight = workers if address is not None and workers else 2 * cpus
        bar = progress(len(todo)) if progress is not None else None
        tasks_started = time.perf_counter()
        _run_tasks(ray, todo, submit, finished, failed, in_flight, bar)
        tasks_wall_s = time.perf_counter() - tasks_started
        if bar is not None:
            bar.close()
        trained = {}
        for name, ref in trainings.items():
            with contextlib.suppress(ray.exceptions.RayError):  # its episodes record why
                trained[name] = ray.get(ref)["wall_s"]
    finally:
        if owned and "ray" in sys.modules:  # also when a Ctrl-C came while Ray started
            shutdown_local_ray(sys.modules["ray"], started_s)
    wall_s = time.perf_counter() - started
    ran = len(table.rows) - len(done)
    summary = {
        "campaign": str(campaign.path),
        "out": str(out),
        "cells": len(cells),
        "episodes": len(cells) * campaign.episodes,
        "already_done": len(done),
        "ran": ran,
        "failed": len(todo) - ran,
        "trained_wall_s": trained,
        "ray": address or f"local, {cpus} CPUs",
        "wall_s": wall_s,
        "tasks_wall_s": tasks_wall_s,
        "episodes_per_s": ran / tasks_wall_s if tasks_wall_s > 0 else None,
    }
    write_summary(out, summary)
    summary["report"] = [str(path) for path in write_report(out)]
    write_summary(out, summary)
    return summary


def shutdown_local_ray(ray: Any, started_s: float | None = None) -> None:
    """`ray.shutdown` of the instance `start_ray` started at `started_s` (``time.time()``),
    with its processes (servers, agents, workers) ended together: SIGTERM to all, SIGKILL
    to those left after `SERVERS_GRACE_S`. Ray's own shutdown ends its servers one after
    another, giving each up to a second. With `started_s`, also this process's Ray
    descendants started since (with the servers: those Ray had not listed yet), and then the
    processes started since whose raylet is gone: a terminal's Ctrl-C ends the raylet too,
    and its agents, which ignore it, would outlive it."""
    node = ray._private.worker._global_node  # the processes Ray started, None if none
    if node is not None:
        tree = _process_tree(node)
        if started_s is not None:
            tree += _ray_children(started_s)
        node.kill_all_processes = lambda **_: _end_together(tree)
    ray.shutdown()  # disconnects, then ends the processes
    if started_s is not None:
        _end_together(_left_behind(started_s))


def _process_tree(node: Any) -> list[Any]:
    """The processes Ray's `node` started (its servers) and their children."""
    import psutil  # Ray's dependency (its own copy is on the path once Ray is imported)

    servers = []
    for infos in node.all_processes.values():
        for info in infos:
            with contextlib.suppress(psutil.NoSuchProcess):
                servers.append(psutil.Process(info.process.pid))
    tree = list(servers)
    for server in servers:
        with contextlib.suppress(psutil.NoSuchProcess):
            tree += server.children(recursive=True)
    return tree


def _left_behind(started_s: float) -> list[Any]:
    """Ray's processes started since `started_s` that would outlive this process: its
    children's trees (Ray's servers, when a Ctrl-C came before Ray knew them), and those
    whose raylet (``RAY_RAYLET_PID`` in their environment) is gone."""
    import psutil  # as in `_process_tree`

    found = _ray_children(started_s)
    for process in psutil.process_iter(["create_time"]):
        if process.info["create_time"] < started_s:
            continue
        with contextlib.suppress(psutil.Error):
            raylet = int(process.environ().get("RAY_RAYLET_PID", 0))
            if raylet and not _alive(raylet):
                found.append(process)
    return found


def _ray_children(started_s: float) -> list[Any]:
    """This process's descendants started since `started_s` that are Ray's."""
    import psutil  # as in `_process_tree`

    found = []
    for child in psutil.Process().children(recursive=True):
        with contextlib.suppress(psutil.Error):
            if child.create_time() >= started_s and _is_ray(child):
                found.append(child)
    return found


def _is_ray(process: Any) -> bool:
    """Whether `process` is one of Ray's (its servers, agents, workers, Python daemons)."""
    name = process.name()
    cmdline = process.cmdline()
    return (
        name in ("raylet", "gcs_server")
        or name.startswith("ray::")
        or any("/ray/" in part for part in cmdline)
    )


def _alive(pid: int) -> bool:
    """Whether process `pid` runs (a zombie does not)."""
    import psutil  # as in `_process_tree`

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _end_together(processes: list[Any]) -> None:
    """SIGTERM to each of `processes`, SIGKILL to those alive `SERVERS_GRACE_S` later."""
    import psutil  # as in `_process_tree`

    for process in processes:
        with contextlib.suppress(psutil.NoSuchProcess):
            process.terminate()
    _, alive = psutil.wait_procs(processes, timeout=SERVERS_GRACE_S)
    for process in alive:
        with contextlib.suppress(psutil.NoSuchProcess):
            process.kill()


def _ray_initialized() -> bool:
    """Whether this process is already connected to Ray (never importing it for that)."""
    ray = sys.modules.get("ray")
    return ray is not None and ray.is_initialized()


def _training_cpus(config: TrainConfig, cpus: int) -> int:
    """The CPUs a training run takes: one per env process (pymunk), else one per training
    process (``processes``); at most the cluster's."""
    taken = config.env_count if config.backend == "pymunk" else config.processes
    return max(1, min(taken, cpus))


def _run_tasks(
    ray: Any,
    todo: list[Any],
    submit: Callable[[Any], Any],
    finished: Callable[[Any, Any], None],
    failed: Callable[[Any, str], None],
    in_flight: int,
    bar: Any,
) -> None:
    """`submit` each item of `todo` (at most `in_flight` pending at once) and hand each
    result to `finished` as it arrives, or its error (one line) to `failed`."""
    pending: dict[Any, Any] = {}
    queue = iter(todo)
    while True:
        while len(pending) < in_flight and (item := next(queue, None)) is not None:
            pending[submit(item)] = item
        if not pending:
            return
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=WAIT_S)
        for ref in ready:
            item = pending.pop(ref)
            try:
                result = ray.get(ref)
            except ray.exceptions.RayError as error:
                failed(item, _one_line(error))
            else:
                finished(item, result)
            if bar is not None:
                bar.update(1)
