"""Campaigns (baselines/campaigns/campaign.py) on a local Ray instance of 2 CPUs, loopback only: a
grid's rows are `ff-gym evaluate`'s, a killed worker and a failing cell stop no other
cell, an interrupted run resumes with only what was missing, a bad file is one line,
training runs join the grid, and without Ray every other command still works."""

from __future__ import annotations

import importlib.util
import itertools
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from hold_support import wait_for_hold

from baselines.campaigns import campaign
from baselines.campaigns.table import Table, read_table
from baselines.commands import cli
from baselines.experiments import EPISODE_COLUMNS

# Not imported here: `campaign.start_ray` imports it, so as to keep it on the loopback.
pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs ray")

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def ray_instance():
    ray = campaign.start_ray(workers=2)
    yield ray
    ray.shutdown()


def _write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


def _listening_sockets(pids: set[int]) -> list[str]:
    """The local addresses (hex, as /proc/net has them) of the TCP sockets that `pids`
    listen on."""
    inodes = set()
    for pid in pids:
        with_fds = Path(f"/proc/{pid}/fd")
        for fd in with_fds.glob("*") if with_fds.exists() else ():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    addresses = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # LISTEN
                addresses.append(fields[1].rsplit(":", 1)[0])
    return addresses


def _descendants(root: int) -> set[int]:
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(text.rsplit(")", 1)[1].split()[1])
    found, frontier = set(), {root}
    while frontier:
        frontier = {pid for pid, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def test_the_local_instance_listens_on_the_loopback_only(ray_instance):
    addresses = _listening_sockets(_descendants(os.getpid()) | {os.getpid()})
    assert addresses, "the Ray instance should listen somewhere"
    loopback = ("0100007F", "0000000000000000FFFF00000100007F", "00000000000000000000000001000000")
    assert all(address in loopback for address in addresses), addresses


def test_a_grid_is_evaluate_bit_for_bit(ray_instance, tmp_path):
    """2 policies x 2 levels x 2 floors x 2 episodes on 2 workers: every row's metrics are
    the text of `ff-gym evaluate`'s episodes.csv for that cell (run with 2 processes).
    Evaluate runs half the cells, chosen so that every pair of two factors' values is
    among them once."""
    file = _write(
        tmp_path / "grid.toml",
        """
        episodes = 2
        policies = ["reference", "ppo-goal"]
        levels = [0, 1]
        floors = ["random", 5]
        seeds = [0]
        """,
    )
    out = tmp_path / "out"
    summary = campaign.run_campaign(campaign.load_campaign(file), out)
    assert (summary["cells"], summary["ran"], summary["failed"]) == (8, 16, 0)
    rows = {campaign.row_key(row): row for row in read_table(out / "episodes.csv")}
    assert len(rows) == 16 and len({row["worker"] for row in rows.values()}) == 2
    floors = (("random", []), ("seed=5", ["--floor-seed", "5"]))
    grid = itertools.product(enumerate(("reference", "ppo-goal")), (0, 1), enumerate(floors))
    for (policy_index, policy), level, (floor_index, (floor, arguments)) in grid:
        if (policy_index + level + floor_index) % 2:
            continue
        folder = tmp_path / f"{policy}-{level}-{floor}"
        options = ["--episodes", "2", "--workers", "2", "--out", str(folder)]
        cli.main(["evaluate", "--policy", policy, "--level", str(level), *arguments, *options])
        for expected in read_table(folder / "episodes.csv"):
            key = (policy, str(level), floor, "0", "", "False", expected["episode"])
            row = rows[key]
            assert {c: row[c] for c in EPISODE_COLUMNS} == {
                c: expected[c] for c in EPISODE_COLUMNS
            }, key
    cells = read_table(out / "cells.csv")
    assert len(cells) == 8 and all(cell["episodes"] == "2" for cell in cells)
    assert (out / "report.md").read_text().count("| reference |") == 4
    assert (out / "success_rate.png").stat().st_size > 10_000


def test_a_killed_worker_and_a_failing_cell_stop_no_other_cell(ray_instance, tmp_path):
    """The worker that wrote the first row is killed (SIGKILL) while it runs its next
    episode: Ray reruns that task; a policy that cannot load fails its own cell, recorded
    with its error, and no other."""
    (tmp_path / "broken").mkdir()  # a directory, but no agent in it
    file = _write(
        tmp_path / "grid.toml",
        """
        episodes = 4
        policies = ["ppo-goal", "broken"]
        levels = [0, 1]
        """,
    )
    out = tmp_path / "out"
    killed = []

    def kill_first_worker() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            rows = read_table(out / "episodes.csv") if (out / "episodes.csv").exists() else []
            if rows:
                pid = int(rows[0]["worker"].rsplit(":", 1)[1])
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            time.sleep(0.05)

    killer = threading.Thread(target=kill_first_worker)
    killer.start()
    summary = campaign.run_campaign(campaign.load_campaign(file), out)
    killer.join()
    assert killed, "no worker was killed"
    rows = read_table(out / "episodes.csv")
    assert sorted((r["level"], r["episode"]) for r in rows) == [
        (level, episode) for level in "01" for episode in "0123"
    ]
    assert {r["policy"] for r in rows} == {"ppo-goal"}
    failures = read_table(out / "failures.csv")
    assert len(failures) == 8 and {f["policy"] for f in failures} == {"broken"}
    assert all("FileNotFoundError" in f["error"] for f in failures), failures[0]
    assert (summary["ran"], summary["failed"]) == (8, 8)
    report = (out / "report.md").read_text()
    assert "## Failures" in report and "broken, level 1" in report


def test_a_rerun_after_ctrl_c_runs_only_what_was_missing(ray_instance, tmp_path):
    """Ctrl-C when the second row is written (the command holds there, `baselines.evaluation.hold`):
    exactly two whole rows stay, and the rerun runs the other four."""
    file = _write(
        tmp_path / "grid.toml",
        """
        episodes = 3
        policies = ["ppo-goal"]
        levels = [0, 1]
        """,
    )
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "baselines.commands.cli",
        "campaign",
        str(file),
        "--out",
        str(out),
    ]
    process = subprocess.Popen(
        [*command, "--workers", "1"],
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "FF_GYM_HOLD": "result:2"},
    )
    try:
        wait_for_hold(process, "result:2")
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, stderr
    assert "ff-gym campaign: interrupted" in stderr
    lines = (out / "episodes.csv").read_text().splitlines()
    interrupted = read_table(out / "episodes.csv")
    assert len(interrupted) == 2 and len(lines) == 3
    assert all(row["worker"] and row["wall_s"] for row in interrupted)  # no torn row
    summary = campaign.run_campaign(campaign.load_campaign(file), out)
    assert summary["already_done"] == 2 and summary["ran"] == 4
    rows = read_table(out / "episodes.csv")
    assert rows[:2] == interrupted
    assert len({campaign.row_key(row) for row in rows}) == len(rows) == 6


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("episodes = 3\npolices = ['reference']\n", "polices: unknown key"),
        ("episodes = 3\npolicies = ['reference']\nlevels = [0, 5]\n", "levels: expected"),
        ("policies = ['reference']\n", "episodes: missing"),
        ("episodes = 3\npolicies = ['nope']\n", "policies: 'nope' is neither"),
        ("episodes = 3\npolicies = ['reference']\nfloors = ['bumpy']\n", "floors: expected"),
        ("episodes = 3\n[train.a]\nalgo = 'dqn'\n", "train.a: algo must be one of"),
        ("episodes = 3\n[train.a]\nsteps = 5\n", "train.a.steps: unknown setting"),
        ("episodes = 3\n[sweep.s]\nseed = 1\n", "sweep.s: expected a [sweep.NAME.grid]"),
        ("episodes = 3\n[sweep.s.grid]\nsteps = [1]\n", "sweep.s.grid.steps: unknown setting"),
        ("episodes = 3\n[sweep.s.grid]\nseed = 1\n", "sweep.s.grid.seed: expected a non-empty"),
        ("episodes = 3\n[sweep.s]\nseed = 1\n[sweep.s.grid]\nseed = [2]\n", "also a fixed"),
        ("episodes = 3\n[sweep.s.grid]\nalgo = ['dqn']\n", "sweep.s: s-algo=dqn: algo must"),
        ("episodes = [\n", "not TOML"),
    ],
)
def test_a_malformed_campaign_file_is_one_line_naming_the_key(tmp_path, text, named):
    file = tmp_path / "bad.toml"
    file.write_text(text)
    with pytest.raises(SystemExit) as raised:
        cli.main(["campaign", str(file), "--out", str(tmp_path / "out")])
    message = str(raised.value.code)
    assert message.startswith(f"ff-gym campaign: {file}: ") and "\n" not in message
    assert named in message
    assert not (tmp_path / "out").exists()


def test_a_sweep_crosses_its_grid_into_named_training_runs(tmp_path):
    file = _write(
        tmp_path / "sweep.toml",
        """
        episodes = 1
        [sweep.goal]
        timesteps = 1000
        [sweep.goal.grid]
        algo = ["ppo", "sac"]
        seed = [0, 1]
        reward_weights = [{}, {propellant_per_valve_s = 0.3}]
        """,
    )
    trainings = campaign.load_campaign(file).trainings
    assert len(trainings) == 8
    config = trainings["goal-algo=sac-seed=1-reward_weights#1"]
    assert (config.algo, config.seed, config.timesteps) == ("sac", 1, 1000)
    assert config.reward_weights == {"propellant_per_valve_s": 0.3}
    assert trainings["goal-algo=ppo-seed=0-reward_weights#0"].reward_weights == {}


def test_training_runs_are_trained_once_then_evaluated(ray_instance, tmp_path):
    """A sweep of two seeds: each run trains once, its agent is evaluated as a policy; a
    run that cannot start fails alone; a rerun trains nothing."""
    file = _write(
        tmp_path / "train.toml",
        """
        episodes = 1
        [sweep.tiny]
        algo = "ppo"
        timesteps = 128
        n_steps = 64
        batch_size = 64
        n_epochs = 1
        eval_every_steps = 1000000
        eval_episodes = 1
        grid = { seed = [0, 1] }
        [train.broken]
        env_id = "NoSuchEnv-v0"
        """,
    )
    out = tmp_path / "out"
    first = campaign.run_campaign(campaign.load_campaign(file), out)
    trained = {"tiny-seed=0", "tiny-seed=1"}
    assert (first["ran"], first["failed"]) == (2, 1) and set(first["trained_wall_s"]) == trained
    assert all((out / "agents" / name / "model.zip").is_file() for name in trained)
    assert {row["policy"] for row in read_table(out / "episodes.csv")} == trained
    (failure,) = read_table(out / "failures.csv")
    assert failure["policy"] == "broken" and "NoSuchEnv" in failure["error"], failure
    again = campaign.run_campaign(campaign.load_campaign(file), out)
    assert (again["ran"], again["failed"], again["trained_wall_s"]) == (0, 1, {})


@pytest.mark.parametrize("file", sorted((ROOT / "baselines" / "campaigns").glob("*.toml")))
def test_the_shipped_campaign_files_load(file):
    loaded = campaign.load_campaign(file)
    assert loaded.cells() and loaded.episodes >= 1


def test_a_torn_last_row_is_dropped_and_the_table_goes_on(tmp_path):
    path = tmp_path / "table.csv"
    table = Table.open(path, ("a", "b"))
    table.append({"a": 1, "b": 0.1 + 0.2})
    with path.open("a") as file:
        file.write("2,0.")  # a crash mid-row
    table = Table.open(path, ("a", "b"))
    assert table.rows == [{"a": "1", "b": "0.30000000000000004"}]
    table.append({"a": 3})
    assert read_table(path) == [{"a": "1", "b": "0.30000000000000004"}, {"a": "3", "b": ""}]
    with pytest.raises(ValueError, match="columns"):
        Table.open(path, ("a", "c"))


def test_without_ray_campaign_names_the_extra_and_the_rest_works(tmp_path):
    """Ray made unimportable: ``campaign`` is one line naming the extra; ``evaluate``
    and ``campaign-report`` run (several commands a process: each start imports torch)."""
    shim = r"""
import contextlib, io, json, sys
sys.modules['ray'] = None
from baselines.commands.cli import main
results = []
for argv in json.loads(sys.argv[1]):
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
            main(argv)
        code = 0
    except SystemExit as error:  # as the interpreter exits: a message is printed, status 1
        code = 0 if error.code is None else error.code
        if isinstance(code, str):
            stderr.write(code + "\n")
            code = 1
    results.append((code, stderr.getvalue()))
print(json.dumps(results))
"""

    def ff_gym(*commands: list[str]) -> list[tuple[int, str]]:
        done = subprocess.run(
            [sys.executable, "-c", shim, json.dumps(commands)],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=300,
            check=True,
        )
        return json.loads(done.stdout.splitlines()[-1])

    example = ROOT / "baselines" / "campaigns" / "example.toml"
    evaluate = tmp_path / "evaluate"
    (campaign_code, campaign_error), (evaluate_code, evaluate_error) = ff_gym(
        ["campaign", str(example), "--out", str(tmp_path / "campaign")],
        ["evaluate", "--policy", "ppo-goal", "--episodes", "1", "--out", str(evaluate)],
    )
    assert campaign_code == 1
    assert campaign_error.strip() == f"ff-gym campaign: {campaign.MISSING_RAY}"
    assert evaluate_code == 0, evaluate_error
    table = Table.open(evaluate / "campaign" / "episodes.csv", campaign.TABLE)
    table.append({"policy": "ppo-goal", "level": 0, "floor": "random", "episode": 0})
    ((report_code, report_error),) = ff_gym(["campaign-report", str(evaluate / "campaign")])
    assert report_code == 0, report_error
    assert (evaluate / "campaign" / "report.md").is_file()


def test_a_training_asks_the_cluster_for_the_cpus_it_uses():
    from baselines.campaigns.campaign import _training_cpus
    from baselines.learning.rl import TrainConfig

    assert _training_cpus(TrainConfig(envs=3), 8) == 3  # pymunk: a process per env
    assert _training_cpus(TrainConfig(envs=3), 2) == 2  # never more than the cluster has
    assert _training_cpus(TrainConfig(backend="vector", envs=8), 8) == 1
    vector_over_two = TrainConfig(backend="vector", envs=8, batch_size=64, processes=2)
    assert _training_cpus(vector_over_two, 8) == 2
