"""Campaign files (baselines/campaigns/grid.py): a bad file is one line naming the key, a
sweep crosses its grid into named training runs, the shipped files load."""

from __future__ import annotations

import importlib.util
import textwrap
from pathlib import Path

import pytest

from baselines.campaigns.grid import load_campaign
from baselines.commands import cli
from baselines.evaluation.montecarlo import Scenario

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs ray")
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
        ("episodes = 3\npolicies = ['reference']\ntasks = ['nope']\n", "tasks: expected tasks of"),
        ("episodes = 3\npolicies = ['reference']\ntasks = []\n", "tasks: empty"),
        (
            "episodes = 3\npolicies = ['reference']\ntasks = ['goal', 'stabilize']\n"
            "success_sets = ['paper', 'roboran']\n",
            "success_sets: the stabilize task has no success set 'roboran'; it has paper",
        ),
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
    file = tmp_path / "sweep.toml"
    file.write_text(
        textwrap.dedent(
            """
        episodes = 1
        [sweep.goal]
        timesteps = 1000
        [sweep.goal.grid]
        algo = ["ppo", "sac"]
        seed = [0, 1]
        reward_weights = [{}, {propellant_per_valve_s = 0.3}]
        """
        )
    )
    trainings = load_campaign(file).trainings
    assert len(trainings) == 8
    config = trainings["goal-algo=sac-seed=1-reward_weights#1"]
    assert (config.algo, config.seed, config.timesteps) == ("sac", 1, 1000)
    assert config.reward_weights == {"propellant_per_valve_s": 0.3}
    assert trainings["goal-algo=ppo-seed=0-reward_weights#0"].reward_weights == {}


@pytest.mark.parametrize("file", sorted((ROOT / "baselines" / "campaigns").glob("*.toml")))
def test_the_shipped_campaign_files_load(file):
    loaded = load_campaign(file)
    assert loaded.cells() and loaded.episodes >= 1


def test_a_task_axis_crosses_the_grid_with_each_tasks_success_sets(tmp_path):
    """``tasks``: a cell per task, judged by every set it has (as ``evaluate --task``), or
    by the file's ``success_sets``; without ``tasks`` a cell is the paper's Monte Carlo
    (evaluate without ``--task``)."""
    file = tmp_path / "tasks.toml"
    grid = "episodes = 1\npolicies = ['reference']\nlevels = [0, 1]\n"
    file.write_text(grid + "tasks = ['goal', 'stabilize']\n")
    campaign = load_campaign(file)
    cells = campaign.cells()
    assert [(c.task, c.success_sets, c.level) for c in cells] == [
        ("goal", "paper roboran", 0),
        ("goal", "paper roboran", 1),
        ("stabilize", "paper", 0),
        ("stabilize", "paper", 1),
    ]
    scenario = campaign.scenario(cells[0], tmp_path)
    assert (scenario.task, scenario.success_sets) == ("goal", ("paper", "roboran"))
    file.write_text(grid + "tasks = ['goal', 'velocity']\nsuccess_sets = ['roboran']\n")
    assert {c.success_sets for c in load_campaign(file).cells()} == {"roboran"}
    file.write_text(grid)
    plain = load_campaign(file)
    assert {(c.task, c.success_sets) for c in plain.cells()} == {("goal", "paper")}
    assert plain.scenario(plain.cells()[0], tmp_path) == Scenario(policy="reference")
