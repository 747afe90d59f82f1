"""The algorithm registry (baselines/learning/algorithms.py): every entry names a real SB3
class and settings `TrainConfig` has, and ``ff-gym train --algo`` offers exactly its entries."""

import dataclasses

import pytest

from baselines.commands import cli
from baselines.learning.algorithms import ALGORITHM_SETTINGS, ALGORITHMS
from baselines.learning.config import TrainConfig


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_every_entry_names_an_sb3_class_and_train_config_fields(name):
    from stable_baselines3.common.base_class import BaseAlgorithm

    algorithm = ALGORITHMS[name]
    assert issubclass(algorithm.load_class(), BaseAlgorithm)
    assert algorithm.label == algorithm.load_class().__name__
    assert set(algorithm.settings) <= set(ALGORITHM_SETTINGS)
    fields = {field.name for field in dataclasses.fields(TrainConfig)}
    assert set(ALGORITHM_SETTINGS) <= fields
    config = TrainConfig(algo=name, **{setting: 4 for setting in algorithm.settings})
    assert config.algorithm_settings() == {setting: 4 for setting in algorithm.settings}


def test_the_train_command_offers_the_registry():
    parser = cli.build_parser()
    commands = next(a for a in parser._actions if a.dest == "command")
    algo = next(a for a in commands.choices["train"]._actions if a.dest == "algo")
    assert algo.choices == tuple(ALGORITHMS) and algo.default == TrainConfig.algo
    labels = " or ".join(algorithm.label for algorithm in ALGORITHMS.values())
    assert commands.choices["train"].description == f"train a {labels} agent (needs the rl extra)"
