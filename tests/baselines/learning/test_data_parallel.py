"""Data-parallel training: real spawned processes handing over in shared memory."""

import os

import numpy as np
import pytest
import torch

from baselines.learning.agent import SavedAgent
from baselines.learning.config import TrainConfig
from baselines.learning.data_parallel import Rendezvous, TrainingGroup
from baselines.learning.train import train

SAMPLES = 8  # split evenly over two processes


def _module_and_batch(weights_seed: int) -> tuple[torch.nn.Module, torch.Tensor]:
    torch.manual_seed(weights_seed)
    module = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh(), torch.nn.Linear(4, 2))
    batch = torch.from_numpy(np.random.default_rng(7).normal(size=(SAMPLES, 3))).float()
    return module, batch


def _loss(module: torch.nn.Module, batch: torch.Tensor) -> torch.Tensor:
    return (module(batch) ** 2).sum(dim=1).mean()


def _backward_on_share(group: TrainingGroup, module: torch.nn.Module, batch: torch.Tensor):
    group.average_gradients(module)
    share = SAMPLES // group.size
    _loss(module, batch[group.rank * share : (group.rank + 1) * share]).backward()


def _gradient_follower(rendezvous: Rendezvous) -> None:
    group = TrainingGroup.join(rendezvous)
    module, batch = _module_and_batch(weights_seed=group.rank + 100)  # rank 0's weights win
    _backward_on_share(group, module, batch)


def test_averaged_gradients_are_the_whole_batch_gradient_of_rank_0s_weights():
    with TrainingGroup.start(2, _gradient_follower, ()) as group:
        module, batch = _module_and_batch(weights_seed=0)
        _backward_on_share(group, module, batch)
    whole, _ = _module_and_batch(weights_seed=0)
    _loss(whole, batch).backward()
    for averaged, expected in zip(module.parameters(), whole.parameters(), strict=True):
        torch.testing.assert_close(averaged.grad, expected.grad, rtol=1e-6, atol=1e-7)
    alone, _ = _module_and_batch(weights_seed=0)  # its own half only: not the same
    _loss(alone, batch[: SAMPLES // 2]).backward()
    assert not torch.allclose(alone[0].weight.grad, whole[0].weight.grad)


def _ending_follower(rendezvous: Rendezvous) -> None:
    TrainingGroup.join(rendezvous)
    os._exit(3)  # ends without a word, as a killed process would


def _fence_holding_follower(rendezvous: Rendezvous) -> None:
    TrainingGroup.join(rendezvous)
    rendezvous.fence.acquire()
    os._exit(5)  # killed while holding the group's lock


def _failing_follower(rendezvous: Rendezvous) -> None:
    raise SystemExit(4)  # before joining


def test_a_process_that_ends_early_fails_the_training_with_its_code():
    ended = pytest.raises(RuntimeError, match="process 1 ended with code 3")
    with ended, TrainingGroup.start(2, _ending_follower, ()) as group:
        while True:
            group.broadcast_flag(False)
    holding = pytest.raises(RuntimeError, match="process 1 ended with code 5")
    with holding, TrainingGroup.start(2, _fence_holding_follower, ()) as group:
        while True:
            group.broadcast_flag(False)
    failed = pytest.raises(RuntimeError, match="process 1 ended with code 4")
    with failed, TrainingGroup.start(2, _failing_follower, ()):
        pass


def _small_config(**overrides) -> TrainConfig:
    settings = {
        "backend": "vector",
        "envs": 8,
        "n_steps": 16,
        "batch_size": 32,
        "n_epochs": 2,
        "timesteps": 512,
        "eval_every_steps": 256,
        "eval_episodes": 1,
        "seed": 5,
        "processes": 2,
    }
    return TrainConfig(**(settings | overrides))


def test_two_processes_train_one_agent_reproducibly(tmp_path):
    config = _small_config()
    first = train(config, tmp_path / "a")
    train(config, tmp_path / "b")
    assert first["timesteps_done"] == 512  # both processes' decisions
    assert first["evaluations"] >= 1  # rank 0 evaluated while the other waited
    curve = np.load(tmp_path / "a" / "evaluations.npz")["timesteps"]
    assert curve[0] == 256  # the group's decisions, not rank 0's alone
    one, two = SavedAgent.load(tmp_path / "a"), SavedAgent.load(tmp_path / "b")
    assert one.model.num_timesteps == 512
    assert one.model.n_envs == 4 and one.model.batch_size == 16  # each process's share
    for a, b in zip(one.model.policy.parameters(), two.model.policy.parameters(), strict=True):
        assert torch.equal(a, b)
    assert np.array_equal(one.normalization.obs_rms.mean, two.normalization.obs_rms.mean)


def test_a_whole_number_of_processes_given_as_a_float_is_an_int():
    config = _small_config(processes=2.0)
    assert config.processes == 2 and isinstance(config.processes, int)
