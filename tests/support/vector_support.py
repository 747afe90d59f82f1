"""Inputs shared by the batched simulator's tests."""

from __future__ import annotations

import numpy as np


def random_inputs(
    seed: int, steps: int, count: int, slot_steps: int, duty: float = 0.3
) -> np.ndarray:
    """Continuous actions (steps, count, 9) for `count` platforms: a random wheel torque per
    step and random valve bits (open with probability `duty`) held for each valve slot of
    `slot_steps` steps."""
    rng = np.random.default_rng(seed)
    actions = np.empty((steps, count, 9), dtype=np.float32)
    actions[:, :, 0] = rng.uniform(-1, 1, (steps, count))
    valves = rng.random((steps // slot_steps + 1, count, 8)) < duty
    actions[:, :, 1:] = np.where(np.repeat(valves, slot_steps, axis=0)[:steps], 1.0, -1.0)
    return actions
