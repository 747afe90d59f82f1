"""A training run's settings: `TrainConfig`, checked whole when it is made.

A config is everything a run depends on, written beside its agent as ``config.json`` (so
that a run can be repeated and a saved agent read back); a bad setting is a ValueError
naming it before any env or file is made. The algorithm's own settings come from its
`baselines.learning.algorithms.ALGORITHMS` entry.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.learning.algorithms import ALGORITHM_SETTINGS, ALGORITHMS
from ff_gym import TASK_IDS
from ff_gym.env import RewardWeights, checked_success_hold_s
from ff_gym.params import load_platform
from ff_gym.tasks import SuccessThresholds, make_task

BACKENDS = ("pymunk", "vector")  # one pymunk env per process, or the batched simulator
VECTOR_ENVS = 256  # the vector backend's default number of platforms


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on; written beside the model as config.json."""

    algo: str = "ppo"
    timesteps: int = 1_000_000
    seed: int = 0
    level: int = 0
    env_id: str = "FloatingPlatform-v0"
    envs: int = 0  # 0: one per CPU core
    eval_every_steps: int = 50_000
    eval_episodes: int = 5
    learning_rate: float = 3e-4
    gamma: float = 0.99
    net_arch: tuple[int, ...] = (64, 64)
    reward_weights: dict[str, float] = dataclasses.field(default_factory=dict)
    success_thresholds: dict[str, float] = dataclasses.field(default_factory=dict)  # training's
    success_hold_s: float = 0.0  # training's hold window after first entering the success set
    # the agent to continue: a shipped agent's name or a directory, relative to the working
    # directory when given to `train`, to the agent's own in its config.json
    init_from: str | None = None
    max_wall_s: float | None = None  # stop early once the run has taken this long (s)
    speed_limit_m_s: float | None = None  # a SpeedShield in the learning env (m/s), or none
    platform: str | None = None  # a platform TOML file; None: the env's default (REACSA)
    backend: str = "pymunk"  # "pymunk": one env per process; "vector": ff_gym.vector batched
    n_steps: int | None = None  # PPO's rollout steps per env; None: SB3's default
    batch_size: int | None = None  # minibatch; None: SB3's default
    n_epochs: int | None = None  # PPO's epochs per rollout; None: SB3's default
    history: int = 0  # past decisions in the observation (ff_gym.decision_history)
    processes: int = 1  # PPO on the vector backend: the envs split over this many processes

    def __post_init__(self) -> None:
        if self.env_id not in TASK_IDS:
            raise ValueError(f"env_id must be one of {tuple(TASK_IDS)}, got {self.env_id!r}")
        if self.algo not in ALGORITHMS:
            raise ValueError(f"algo must be one of {tuple(ALGORITHMS)}, got {self.algo!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        for name in ("timesteps", "eval_every_steps", "eval_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("n_steps", "batch_size", "n_epochs"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or int(value) != value or value < 1):
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.envs < 0 or self.seed < 0:
            raise ValueError("envs and seed must be >= 0")
        if isinstance(self.history, bool) or int(self.history) != self.history or self.history < 0:
            raise ValueError(f"history must be an integer >= 0, got {self.history!r}")
        self._check_processes()
        for name in ("max_wall_s", "speed_limit_m_s"):  # optional, positive when given
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        self._check_hold()
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"gamma must be in (0, 1), got {self.gamma}")
        if not (np.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise ValueError(f"learning_rate must be a positive number, got {self.learning_rate}")
        if isinstance(self.net_arch, list):
            object.__setattr__(self, "net_arch", tuple(self.net_arch))
        self.reward()  # unknown or non-finite reward weight names fail here, not in a worker
        self.success()
        self.algorithm_settings()  # settings the algorithm does not take fail here

    def _check_processes(self) -> None:
        processes = self.processes
        if isinstance(processes, bool) or int(processes) != processes or processes < 1:
            raise ValueError(f"processes must be an integer >= 1, got {processes!r}")
        object.__setattr__(self, "processes", int(processes))
        if processes == 1:
            return
        if not ALGORITHMS[self.algo].data_parallel or self.backend != "vector":
            splits = " or ".join(
                entry.label for entry in ALGORITHMS.values() if entry.data_parallel
            )
            raise ValueError(f"processes > 1 trains {splits} on the vector backend only")
        if self.batch_size is None:
            raise ValueError("processes > 1 needs batch_size (each process takes its share)")
        for name, value in (("envs", self.env_count), ("batch_size", self.batch_size)):
            if value % processes:
                raise ValueError(f"{name} {value} does not split over {processes} processes")

    def _check_hold(self) -> None:
        """The hold window: a finite number of seconds >= 0, and > 0 only on a task that
        ends on success (the env's own check, on the task of ``env_id``)."""
        hold = self.success_hold_s
        if isinstance(hold, bool) or not isinstance(hold, (int, float)):
            raise ValueError(f"success_hold_s must be a number of seconds, got {hold!r}")
        if not (np.isfinite(hold) and hold >= 0):
            raise ValueError(f"success_hold_s must be a finite number of seconds >= 0, got {hold}")
        if hold:
            checked_success_hold_s(hold, make_task(self.task, load_platform(self.platform)))
        object.__setattr__(self, "success_hold_s", float(hold))

    @property
    def task(self) -> str:
        """The task trained on: the one of ``env_id`` (`ff_gym.TASK_IDS`)."""
        return TASK_IDS[self.env_id]

    def reward(self) -> RewardWeights:
        """The env's `RewardWeights` with this config's overrides."""
        return _overridden(RewardWeights(), self.reward_weights, "reward weight")

    def success(self) -> SuccessThresholds:
        """The final thresholds of the task's first success set (the paper's) during
        training, with this config's overrides (a threshold the task does not judge, the
        position task's heading, stays unjudged unless overridden)."""
        task = make_task(self.task, load_platform(self.platform))
        paper = next(iter(task.success_sets.values())).final
        thresholds = _overridden(paper, self.success_thresholds, "success threshold")
        for name, value in self.success_thresholds.items():
            if value <= 0:
                raise ValueError(f"success threshold {name} must be > 0, got {value!r}")
        return thresholds

    def env_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of the training envs' `FloatingPlatformEnv` (on a platform
        file with an IMU the env observes its sensors, which the learning stack fuses)."""
        platform: dict[str, Any] = {} if self.platform is None else {"platform": self.platform}
        if self.platform is not None and load_platform(self.platform).sensors.imu is not None:
            platform["observe_sensors"] = True
        return {
            "task": self.task,
            "reward_weights": self.reward(),
            "success": self.success(),
            "success_hold_s": self.success_hold_s,
            **platform,
        }

    @property
    def env_count(self) -> int:
        """Envs trained on: `envs`, else one per CPU core (pymunk) or `VECTOR_ENVS`."""
        if self.envs:
            return self.envs
        return VECTOR_ENVS if self.backend == "vector" else os.cpu_count() or 1

    def algorithm_settings(self) -> dict[str, Any]:
        """The SB3 keyword arguments this config sets beyond the algorithm's defaults;
        ValueError for an `ALGORITHM_SETTINGS` entry the algorithm does not take."""
        algorithm = ALGORITHMS[self.algo]
        foreign = [name for name in ALGORITHM_SETTINGS if name not in algorithm.settings]
        if any(getattr(self, name) is not None for name in foreign):
            owners = " and ".join(
                entry.label for entry in ALGORITHMS.values() if set(foreign) <= set(entry.settings)
            )
            raise ValueError(
                f"{' and '.join(foreign)} are {owners}'s; {algorithm.label} has neither"
            )
        settings = {"batch_size": self.batch_size}
        settings |= {name: getattr(self, name) for name in algorithm.settings}
        return {name: value for name, value in settings.items() if value is not None}


def _overridden(base: Any, overrides: dict[str, float], what: str) -> Any:
    """`base` (a dataclass of floats) with `overrides`; one ValueError naming a bad one."""
    known = {field.name for field in dataclasses.fields(base)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown {what}s {unknown}; known: {sorted(known)}")
    for name, value in overrides.items():
        if isinstance(value, bool) or not (isinstance(value, (int, float)) and np.isfinite(value)):
            raise ValueError(f"{what} {name} must be a finite number, got {value!r}")
    return dataclasses.replace(base, **overrides)
