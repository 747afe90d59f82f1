"""Saved agents: `SavedAgent.load(directory)` reads what `train` wrote, `training_lineage`
and `training_totals` the runs that made it, `parent_directory` and `recorded_parent` the
two forms of a continued agent's parent.

A saved agent's directory holds ``model.zip`` (the SB3 model), ``vecnormalize.pkl`` (the
observation normalization, needed to run it), ``config.json`` (its `TrainConfig`) and
``train_summary.json`` (its runs); `baselines.policies.AgentPolicy` runs it on the env's
own observation. A continued agent's config records its parent (``init_from``) by a shipped
agent's name or by a path relative to the agent's own directory, so that the record names
no machine and still leads to the parent when both folders move together.
"""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from baselines.learning import SHIPPED_AGENTS
from baselines.learning.algorithms import ALGORITHMS
from baselines.learning.config import TrainConfig


def parent_directory(init_from: str, base: str | Path) -> Path:
    """The directory `init_from` names: a shipped agent's name (a folder of `SHIPPED_AGENTS`,
    no ``/`` in it), else a path relative to `base` (an absolute path as it is). `base` is
    the agent's own directory for a recorded ``init_from``, the working directory for one
    typed on the command line."""
    shipped = SHIPPED_AGENTS / init_from
    if "/" not in init_from and init_from not in ("", ".", "..") and shipped.is_dir():
        return shipped
    return Path(base) / init_from


def recorded_parent(parent: str | Path, out: str | Path) -> str:
    """How the agent trained into `out` records its `parent` directory: a shipped agent by
    name, any other by its path relative to `out` (``./NAME`` for a folder inside `out`, so
    that it never reads as a shipped agent's name)."""
    parent = Path(parent).resolve()
    if parent.parent == SHIPPED_AGENTS.resolve():
        return parent.name
    relative = Path(os.path.relpath(parent, Path(out).resolve())).as_posix()
    return relative if "/" in relative or relative in (".", "..") else f"./{relative}"


def training_lineage(directory: str | Path) -> list[dict[str, Any]]:
    """The runs that made the agent in `directory`, first to last: each ``{"config",
    "wall_s"}``. Read from its ``train_summary.json``'s ``lineage`` (written by `train`, so
    a shipped agent carries it without its parents' directories), else by following
    ``init_from`` back through the parents' summaries (`parent_directory`)."""
    summary = json.loads((Path(directory) / "train_summary.json").read_text())
    if "lineage" in summary:
        return summary["lineage"]
    parent = summary["config"].get("init_from")
    own = {"config": summary["config"], "wall_s": summary["wall_s"]}
    return [*(training_lineage(parent_directory(parent, directory)) if parent else []), own]


def training_totals(directory: str | Path) -> tuple[int, float]:
    """Timesteps trained and wall time (s) of every run in the agent's `training_lineage`
    (a run stopped by its wall budget counts the timesteps it did)."""
    lineage = training_lineage(directory)
    return (
        sum(run.get("timesteps_done", run["config"]["timesteps"]) for run in lineage),
        sum(run["wall_s"] for run in lineage),
    )


class SavedAgent:
    """A saved agent's parts: the SB3 ``model``, its observation ``normalization`` (a
    `VecNormalize`) and its `TrainConfig`. It decides on the goal-relative observation of
    `make_learning_env`; to run it on the env's own observation use
    `baselines.policies.AgentPolicy`, which puts it behind everything it was trained behind;
    ``directory`` is where it was loaded from (None for one built in memory)."""

    def __init__(
        self, model: Any, normalization: Any, config: TrainConfig, directory: Path | None = None
    ):
        self.model, self.normalization, self.config = model, normalization, config
        self.directory = directory

    @classmethod
    def load(cls, directory: str | Path) -> SavedAgent:
        """Load ``model.zip``, ``vecnormalize.pkl`` and ``config.json`` from `directory`.

        FileNotFoundError if one is missing; ValueError (one line naming the file) if one
        cannot be read. Sets torch to one thread: the nets are tiny, and a process that
        forks workers after loading (`baselines.evaluation.montecarlo.evaluate`) must not have
        started torch's thread pool (its forked children would hang)."""
        import torch  # the rl extra, imported only to run an agent

        torch.set_num_threads(1)

        directory = Path(directory)
        missing = [
            name
            for name in ("model.zip", "vecnormalize.pkl", "config.json")
            if not (directory / name).is_file()
        ]
        if missing:
            raise FileNotFoundError(f"{directory} is not a saved agent: missing {missing}")
        try:
            config = TrainConfig(**json.loads((directory / "config.json").read_text()))
        except (ValueError, TypeError) as error:
            raise ValueError(f"{directory / 'config.json'} is not a TrainConfig: {error}") from None
        algorithm = ALGORITHMS[config.algo].load_class()
        try:
            model = algorithm.load(directory / "model.zip", device="cpu")
        except Exception as error:  # a truncated or foreign zip fails in many ways inside SB3
            raise ValueError(
                f"{directory / 'model.zip'} is not a readable {config.algo} model: "
                f"{type(error).__name__}: {error}"
            ) from None
        try:
            with (directory / "vecnormalize.pkl").open("rb") as handle:
                normalization = pickle.load(handle)
        except Exception as error:
            raise ValueError(
                f"{directory / 'vecnormalize.pkl'} is not readable: {type(error).__name__}: {error}"
            ) from None
        return cls(model, normalization, config, directory)

    def decide(self, observation: np.ndarray) -> np.ndarray:
        """The deterministic action for one observation of `make_learning_env` (the
        goal-relative (8,), then the history its config asks for)."""
        normalized = self.normalization.normalize_obs(observation[None, :])
        action, _ = self.model.predict(normalized, deterministic=True)
        return action[0]
