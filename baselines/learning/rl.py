"""RL agents on the floating platform: training (stable-baselines3) and running saved agents.

`train(config, out)` trains PPO or SAC on `ff_gym.wrappers.make_learning_env` (10 Hz
decisions, estimator observations relative to the goal, domain randomization level),
vectorized over the machine's cores, with observation (and, for PPO, reward)
normalization, periodic evaluation, TensorBoard logs and a progress bar. It writes to
``out``: ``model.zip``, ``vecnormalize.pkl`` (the normalization statistics, needed to run
the agent), ``config.json`` (the exact `TrainConfig`, so a run can be repeated),
``evaluations.npz`` (the periodic evaluations: the learning curve) and ``tb/``.
A run can continue a saved agent (``init_from``): its policy, value function and
observation normalization are the start, trained further under this config's reward
weights, discount and learning rate (a fine-tuning stage; the config records the parent,
``train_summary.json`` the whole lineage). The reward normalization (PPO) starts afresh:
new weights or discount change the return's scale, so the value function re-fits in the
first updates. Training may use a tighter success set than the paper's
(``success_thresholds``), so that an agent aims inside the set it is evaluated on. A run
can have a wall-time budget (``max_wall_s``): it stops at the first rollout's end past it
(after the update on that rollout) and saves as usual; ``train_summary.json`` records
the timesteps it really trained. PPO on the vector backend can split its envs over
processes (``processes``, `baselines.learning.data_parallel`): one agent, its gradients averaged
over the processes at every minibatch.

`SavedAgent.load(directory)` reads a saved agent; `baselines.policies.AgentPolicy` runs it
on the env's own observation.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.learning.data_parallel import Rendezvous, TrainingGroup

ALGORITHMS = ("ppo", "sac")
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
    init_from: str | None = None  # a saved agent's directory to continue training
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
        if self.algo not in ALGORITHMS:
            raise ValueError(f"algo must be one of {ALGORITHMS}, got {self.algo!r}")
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
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"gamma must be in (0, 1), got {self.gamma}")
        if not (np.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise ValueError(f"learning_rate must be a positive number, got {self.learning_rate}")
        if isinstance(self.net_arch, list):
            object.__setattr__(self, "net_arch", tuple(self.net_arch))
        self.reward()  # unknown or non-finite reward weight names fail here, not in a worker
        self.success()
        self.algorithm_settings()  # PPO-only settings on SAC fail here

    def _check_processes(self) -> None:
        processes = self.processes
        if isinstance(processes, bool) or int(processes) != processes or processes < 1:
            raise ValueError(f"processes must be an integer >= 1, got {processes!r}")
        object.__setattr__(self, "processes", int(processes))
        if processes == 1:
            return
        if self.algo != "ppo" or self.backend != "vector":
            raise ValueError("processes > 1 trains PPO on the vector backend only")
        if self.batch_size is None:
            raise ValueError("processes > 1 needs batch_size (each process takes its share)")
        for name, value in (("envs", self.env_count), ("batch_size", self.batch_size)):
            if value % processes:
                raise ValueError(f"{name} {value} does not split over {processes} processes")

    def reward(self) -> Any:
        """The env's `RewardWeights` with this config's overrides."""
        from ff_gym.env import RewardWeights

        return _overridden(RewardWeights, self.reward_weights, "reward weight")

    def success(self) -> Any:
        """The env's `SuccessThresholds` during training, with this config's overrides."""
        from ff_gym.tasks import SuccessThresholds

        thresholds = _overridden(SuccessThresholds, self.success_thresholds, "success threshold")
        for name, value in self.success_thresholds.items():
            if value <= 0:
                raise ValueError(f"success threshold {name} must be > 0, got {value!r}")
        return thresholds

    def env_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of the training envs' `FloatingPlatformEnv`."""
        platform = {} if self.platform is None else {"platform": self.platform}
        return {"reward_weights": self.reward(), "success": self.success(), **platform}

    @property
    def env_count(self) -> int:
        """Envs trained on: `envs`, else one per CPU core (pymunk) or `VECTOR_ENVS`."""
        if self.envs:
            return self.envs
        return VECTOR_ENVS if self.backend == "vector" else os.cpu_count() or 1

    def algorithm_settings(self) -> dict[str, Any]:
        """The SB3 keyword arguments this config sets beyond the algorithm's defaults."""
        settings = {"batch_size": self.batch_size}
        if self.algo == "ppo":
            settings |= {"n_steps": self.n_steps, "n_epochs": self.n_epochs}
        elif self.n_steps is not None or self.n_epochs is not None:
            raise ValueError("n_steps and n_epochs are PPO's; SAC has neither")
        return {name: value for name, value in settings.items() if value is not None}


def _overridden(kind: type, overrides: dict[str, float], what: str) -> Any:
    """`kind()` (a dataclass of floats) with `overrides`; one ValueError naming a bad one."""
    known = {field.name for field in dataclasses.fields(kind)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown {what}s {unknown}; known: {sorted(known)}")
    for name, value in overrides.items():
        if isinstance(value, bool) or not (isinstance(value, (int, float)) and np.isfinite(value)):
            raise ValueError(f"{what} {name} must be a finite number, got {value!r}")
    return kind(**overrides)


def _make_env(config: TrainConfig, rank: int):
    def make():
        from ff_gym.wrappers import make_learning_env

        env = make_learning_env(
            config.env_id,
            config.level,
            config.speed_limit_m_s,
            history=config.history,
            **config.env_kwargs(),
        )
        env.reset(seed=config.seed * 1000 + rank)
        return env

    return make


def _vector_env(config: TrainConfig, count: int, offset: int, backend: str):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if backend == "vector":
        from baselines.learning.sb3_vector_env import SB3VectorEnv
        from ff_gym.vector.learning import LearningVectorEnv

        envs = LearningVectorEnv(
            count,
            config.level,
            config.speed_limit_m_s,
            history=config.history,
            **config.env_kwargs(),
        )
        return VecMonitor(SB3VectorEnv(envs, seed=config.seed * 1000 + offset))
    makers = [_make_env(config, offset + i) for i in range(count)]
    vector = SubprocVecEnv(makers, start_method="fork") if count > 1 else DummyVecEnv(makers)
    return VecMonitor(vector)


class _ProgressBar:
    """A tqdm bar over training timesteps with decisions/s, the mean return of the last
    episodes and the last evaluation's success rate (an SB3 callback)."""

    def __new__(cls, total: int, evaluation: Any, processes: int = 1):
        from stable_baselines3.common.callbacks import BaseCallback
        from tqdm import tqdm

        class ProgressBar(BaseCallback):
            def _on_training_start(self) -> None:
                self.bar = tqdm(total=total, unit="decision", desc="training", file=sys.stderr)
                self.shown = 0.0

            def _on_step(self) -> bool:
                self.bar.update(self.training_env.num_envs * processes)
                now = time.perf_counter()
                if now - self.shown >= 1.0:  # the postfix at most once a second
                    self.shown = now
                    self.bar.set_postfix_str(_progress_text(self.model, evaluation), refresh=False)
                return True

            def _on_training_end(self) -> None:
                self.bar.set_postfix_str(_progress_text(self.model, evaluation), refresh=False)
                self.bar.close()

        return ProgressBar()


def _progress_text(model: Any, evaluation: Any) -> str:
    """``return R | eval success S`` for the progress bar (tqdm adds the rate)."""
    parts = []
    episodes = model.ep_info_buffer
    if episodes:
        parts.append(f"return {np.mean([episode['r'] for episode in episodes]):.1f}")
    successes = evaluation.evaluations_successes
    if successes:
        parts.append(f"eval success {np.mean(successes[-1]):.0%}")
    return " | ".join(parts)


class _GroupPace:
    """Keeps a `TrainingGroup` in step at every rollout's end (an SB3 callback): shares rank
    0's normalization and stops every process once rank 0 is past `deadline` (a
    `time.perf_counter` value, or None), after the update on the rollout just collected."""

    def __new__(cls, group: TrainingGroup, deadline: float | None):
        from stable_baselines3.common.callbacks import BaseCallback

        class GroupPace(BaseCallback):
            stop = False

            def _on_rollout_end(self) -> None:
                group.share_normalization(self.training_env)
                late = deadline is not None and time.perf_counter() >= deadline
                self.stop = group.broadcast_flag(late)

            def _on_step(self) -> bool:
                return not self.stop

        return GroupPace()


def train(config: TrainConfig, out: Path) -> dict[str, Any]:
    """Train, save the agent, its normalization and config to `out`; returns a summary.

    With ``config.processes`` > 1 the training runs as a `TrainingGroup`: this process is
    its rank 0 and saves; the others are spawned here and end with it."""
    parent = None
    if config.init_from is not None:  # checked before any env or file is made
        parent = SavedAgent.load(config.init_from)
        if parent.config.algo != config.algo or tuple(parent.config.net_arch) != config.net_arch:
            raise ValueError(
                f"init_from {config.init_from} is a {parent.config.algo} {parent.config.net_arch}"
                f" agent; this config asks for {config.algo} {config.net_arch}"
            )
        if parent.config.history != config.history:
            raise ValueError(
                f"init_from {config.init_from} sees {parent.config.history} past decisions; "
                f"this config asks for {config.history} (a continued agent keeps its "
                f"observation: history={parent.config.history})"
            )
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(dataclasses.asdict(config), indent=2) + "\n")
    with TrainingGroup.start(config.processes, _follow, (config,)) as group:
        return _learn(config, group, parent, out)


def _follow(config: TrainConfig, rendezvous: Rendezvous) -> None:
    """A spawned process of a `TrainingGroup`: trains its share and saves nothing."""
    group = TrainingGroup.join(rendezvous)
    parent = None if config.init_from is None else SavedAgent.load(config.init_from)
    _learn(config, group, parent, None)


def _learn(
    config: TrainConfig, group: TrainingGroup, parent: SavedAgent | None, out: Path | None
) -> dict[str, Any] | None:
    """This process's part of `train`; rank 0 (with `out`) evaluates, saves, summarizes."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList, EvalCallback
    from stable_baselines3.common.vec_env import VecNormalize

    leader = group.rank == 0
    torch.set_num_threads(1)
    started = time.perf_counter()
    count = config.env_count // group.size
    train_env = VecNormalize(
        _vector_env(config, count, group.rank * count, config.backend),
        norm_obs=True,
        norm_reward=config.algo == "ppo",
        gamma=config.gamma,
    )
    algorithm = PPO if config.algo == "ppo" else SAC
    settings = {
        **config.algorithm_settings(),
        "learning_rate": config.learning_rate,
        "gamma": config.gamma,
        "tensorboard_log": str(out / "tb") if leader else None,
        "device": "cpu",
        "verbose": 0,
    }
    if group.size > 1:
        settings["batch_size"] = config.batch_size // group.size
    seed = (  # the processes' own exploration noise, apart from other runs' seeds too
        config.seed
        if group.rank == 0
        else int(np.random.SeedSequence([config.seed, group.rank]).generate_state(1)[0])
    )
    if parent is None:
        model = algorithm(
            "MlpPolicy",
            train_env,
            seed=config.seed,  # the same initial weights in every process
            policy_kwargs={
                "net_arch": list(config.net_arch),
                "optimizer_kwargs": {"fused": True},  # Adam's formula in one fused kernel
            },
            **settings,
        )
        if group.rank:
            model.set_random_seed(seed)
    else:
        model = algorithm.load(Path(config.init_from) / "model.zip", env=train_env, **settings)
        model.set_random_seed(seed)
        train_env.obs_rms = parent.normalization.obs_rms.copy()
    group.average_gradients(model.policy)
    steps_before = model.num_timesteps
    deadline = None if config.max_wall_s is None else started + config.max_wall_s
    callbacks = [_GroupPace(group, deadline)]
    if leader:
        eval_env = VecNormalize(
            _vector_env(config, 1, 10_000, "pymunk"),  # evaluated on the reference implementation
            norm_obs=True,
            norm_reward=False,
            training=False,
        )

        class SyncNormalization(EvalCallback):
            def _on_step(self) -> bool:  # the group's decisions on the learning curve
                self.num_timesteps = steps_before + (self.num_timesteps - steps_before) * group.size
                if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                    eval_env.obs_rms = train_env.obs_rms.copy()
                return super()._on_step()

        evaluation = SyncNormalization(
            eval_env,
            n_eval_episodes=config.eval_episodes,
            eval_freq=max(config.eval_every_steps // config.env_count, 1),
            log_path=str(out),
            deterministic=True,
            verbose=0,
        )
        callbacks += [evaluation, _ProgressBar(config.timesteps, evaluation, group.size)]
    model.learn(
        total_timesteps=-(-config.timesteps // group.size),  # this process's share
        reset_num_timesteps=config.init_from is None,  # a continued run counts on
        callback=CallbackList(callbacks),
    )
    group.check_same_weights(model.policy)
    if not leader:
        train_env.close()
        return None
    timesteps_done = (model.num_timesteps - steps_before) * group.size
    model.num_timesteps = steps_before + timesteps_done  # the group's count, saved with it
    if timesteps_done < config.timesteps:
        print(
            f"training stopped by its wall budget of {config.max_wall_s:g} s after "
            f"{timesteps_done} of {config.timesteps} decisions; saving what it learned",
            file=sys.stderr,
        )
    model.save(out / "model.zip")
    train_env.save(str(out / "vecnormalize.pkl"))
    train_env.close()
    eval_env.close()
    wall_s = time.perf_counter() - started
    own = {"config": dataclasses.asdict(config), "wall_s": wall_s, "timesteps_done": timesteps_done}
    parents = [] if config.init_from is None else training_lineage(config.init_from)
    summary = {
        "config": own["config"],
        "wall_s": wall_s,
        "timesteps_done": timesteps_done,
        "decisions_per_s": timesteps_done / wall_s,
        "stopped_by_wall_budget": timesteps_done < config.timesteps,
        "lineage": [*parents, own],  # every run this agent continued, then this one
        # None before any evaluation (SB3 starts it at -inf, which is not JSON)
        "best_mean_reward": _finite_or_none(evaluation.best_mean_reward),
        "evaluations": len(evaluation.evaluations_timesteps),
    }
    (out / "train_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def training_lineage(directory: str | Path) -> list[dict[str, Any]]:
    """The runs that made the agent in `directory`, first to last: each ``{"config",
    "wall_s"}``. Read from its ``train_summary.json``'s ``lineage`` (written by `train`, so
    a shipped agent carries it without its parents' directories), else by following
    ``init_from`` back through the parents' summaries."""
    summary = json.loads((Path(directory) / "train_summary.json").read_text())
    if "lineage" in summary:
        return summary["lineage"]
    parent = summary["config"].get("init_from")
    own = {"config": summary["config"], "wall_s": summary["wall_s"]}
    return [*(training_lineage(parent) if parent else []), own]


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
    `baselines.policies.AgentPolicy`, which puts it behind everything it was trained behind."""

    def __init__(self, model: Any, normalization: Any, config: TrainConfig):
        self.model, self.normalization, self.config = model, normalization, config

    @classmethod
    def load(cls, directory: str | Path) -> SavedAgent:
        """Load ``model.zip``, ``vecnormalize.pkl`` and ``config.json`` from `directory`.

        FileNotFoundError if one is missing; ValueError (one line naming the file) if one
        cannot be read. Sets torch to one thread: the nets are tiny, and a process that
        forks workers after loading (`baselines.experiments.run_montecarlo`) must not have
        started torch's thread pool (its forked children would hang)."""
        import pickle

        import torch
        from stable_baselines3 import PPO, SAC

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
        algorithm = PPO if config.algo == "ppo" else SAC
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
        return cls(model, normalization, config)

    def decide(self, observation: np.ndarray) -> np.ndarray:
        """The deterministic action for one observation of `make_learning_env` (the
        goal-relative (8,), then the history its config asks for)."""
        normalized = self.normalization.normalize_obs(observation[None, :])
        action, _ = self.model.predict(normalized, deterministic=True)
        return action[0]
