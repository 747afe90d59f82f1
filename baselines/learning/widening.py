"""Starting an agent on a task whose observation has entries its parent never saw.

A parent trained on a task without entries of its own (the goal task: the eight
goal-relative entries, and its decision history) can start an agent on a task that adds
k entries after them (the next waypoint, the keep-out discs). The new network is the
parent's with the weights of its first layers widened: the parent's columns where its
entries now sit (`parent_columns`), zeros for the new ones, so that the new agent starts
deciding exactly as the parent does and learns from there what the new entries mean. The
observation normalization keeps the parent's statistics for the entries it had and starts
the new ones at mean 0 and variance 1 (they are metres, radians and counts, near that
scale already).
"""

from __future__ import annotations

from typing import Any

import numpy as np


class WideningError(ValueError):
    """A parent's network cannot be widened onto this observation."""


def parent_columns(base_size: int, extra_size: int, history: int, command_size: int) -> np.ndarray:
    """Where each entry of the parent's observation sits in the wider one: both are
    `ff_gym.decision_history`'s ``[o_t, ..., o_t-history, c_t-1, ..., c_t-history]``, the
    parent's observations `base_size` entries each, the new ones `extra_size` more."""
    size = base_size + extra_size
    blocks = [block * size + np.arange(base_size) for block in range(history + 1)]
    commands = (history + 1) * size + np.arange(command_size * history)
    return np.concatenate((*blocks, commands))


def widen_policy(policy: Any, parent_policy: Any, columns: np.ndarray) -> None:
    """Load `parent_policy`'s weights (a torch module's state) into `policy`: tensors of
    the same shape as they are, first-layer weights (out, parent inputs) into (out, new
    inputs) at `columns`, zeros elsewhere. WideningError naming a tensor that fits
    neither way (a critic that also takes the action, SAC's)."""
    import torch  # the rl extra, imported when a training runs

    state = policy.state_dict()
    parent = parent_policy.state_dict()
    if set(state) != set(parent):
        raise WideningError("the parent's network has other layers than this one")
    for name, tensor in state.items():
        old = parent[name]
        if old.shape == tensor.shape:
            state[name] = old.clone()
        elif old.ndim == 2 and old.shape == (tensor.shape[0], len(columns)):
            wide = torch.zeros_like(tensor)
            wide[:, torch.as_tensor(columns)] = old
            state[name] = wide
        else:
            raise WideningError(
                f"the parent's {name} {tuple(old.shape)} does not widen to {tuple(tensor.shape)}"
            )
    policy.load_state_dict(state)


def widen_statistics(parent: Any, columns: np.ndarray, size: int) -> Any:
    """A `RunningMeanStd` of `size` entries: the parent's at `columns`, mean 0 and
    variance 1 elsewhere, the parent's count."""
    from stable_baselines3.common.running_mean_std import RunningMeanStd  # the rl extra

    statistics = RunningMeanStd(shape=(size,))
    statistics.mean[columns] = parent.mean
    statistics.var[columns] = parent.var
    statistics.count = parent.count
    return statistics
