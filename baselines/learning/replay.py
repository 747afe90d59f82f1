"""An agent's recipe, run again: every training run of its lineage, first to last.

A saved agent's ``train_summary.json`` holds its lineage (`training_lineage`): the exact
`TrainConfig` of every run that made it, its parents' included, and the decisions each
really trained. `replay` trains them again into ``out/run1`` ... ``out/runK``, each run
continuing the one before (``init_from``), each for the decisions its record says it
trained (a run that a wall budget stopped is replayed to the same count, without the
budget), so the recipe of a shipped agent is its own record: nothing to keep in step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from baselines.learning.agent import training_lineage
from baselines.learning.config import TrainConfig
from baselines.learning.train import train


def replayed_configs(directory: str | Path, out: str | Path) -> list[TrainConfig]:
    """The runs of the agent in `directory` as configs that train them again into
    ``out/run1`` ... (each ``init_from`` the run before, absolute; ValueError naming a
    lineage that does not start from scratch; FileNotFoundError for a folder that holds no
    agent's record)."""
    if not (Path(directory) / "train_summary.json").is_file():
        raise FileNotFoundError(f"{directory} is not a saved agent: no train_summary.json")
    runs = training_lineage(directory)
    configs = []
    for number, run in enumerate(runs, start=1):
        recorded = dict(run["config"])
        if number == 1 and recorded.get("init_from") is not None:
            raise ValueError(f"{directory}: its lineage starts from {recorded['init_from']!r}")
        recorded["init_from"] = None if number == 1 else str(run_directory(out, number - 1))
        recorded["timesteps"] = run.get("timesteps_done", recorded["timesteps"])
        recorded["max_wall_s"] = None
        configs.append(TrainConfig(**recorded))
    return configs


def run_directory(out: str | Path, number: int) -> Path:
    """Where run `number` (from 1) of a replay into `out` is written."""
    return Path(out) / f"run{number}"


def replay(directory: str | Path, out: str | Path) -> list[dict[str, Any]]:
    """Train every run of the agent in `directory` again into `out` (see the module
    docstring); returns each run's summary. The last run's folder is the agent."""
    configs = replayed_configs(directory, out)
    return [
        train(config, run_directory(out, number)) for number, config in enumerate(configs, start=1)
    ]
