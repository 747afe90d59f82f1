"""Training: `train(config, out)` trains an `ALGORITHMS` entry on the learning env and saves it.

It trains on `ff_gym.wrappers.make_learning_env` (10 Hz decisions, estimator observations
relative to the goal, domain randomization level), vectorized over the machine's cores or
on the batched simulator (``backend``; on a platform file with an IMU both observe its
sensors and fuse them, `TrainConfig.env_kwargs`), with observation (and, for algorithms that say so,
reward) normalization, periodic evaluation on the pymunk env, TensorBoard logs and a
progress bar. It writes to ``out``: ``model.zip``, ``vecnormalize.pkl`` (the normalization
statistics, needed to run the agent), ``config.json`` (the exact `TrainConfig`, so a run can
be repeated), ``evaluations.npz`` (the periodic evaluations: the learning curve), ``tb/``
and ``train_summary.json``; each file but SB3's logs is written whole (`ff_gym.files`).

A run can continue a saved agent (``init_from``: a shipped agent's name or a directory,
relative to the working directory): its policy, value function and observation
normalization are the start, trained further under this config's reward weights, discount
and learning rate, on its task or another: a parent without task entries starts a task
with entries, widened onto them (`baselines.learning.widening`). It is a fine-tuning stage:
``config.json`` records the parent by name or by its path relative to ``out``
(`baselines.learning.agent.recorded_parent`) and ``train_summary.json`` the whole lineage.
The reward normalization starts afresh: new weights or discount change the return's scale,
so the value function re-fits in the first updates. Training may use a tighter success set
than the paper's (``success_thresholds``), so that an agent aims inside the set it is
evaluated on. A run can have a wall-time budget
(``max_wall_s``): it stops at the first rollout's end past it (after the update on that
rollout) and saves as usual; ``train_summary.json`` records the timesteps it really
trained. Ctrl-C or SIGTERM saves the agent as the signal found it (an update it cut short
stays partly applied; the decisions of a rollout it cut short count in ``timesteps_done``
untrained; in a group of processes, rank 0's agent and normalization, the group's
decisions counted as rank 0's times the group's size) with a summary marked
``incomplete``, and then raises KeyboardInterrupt; a continued run can go on from it. An
algorithm that can (PPO) split its envs over processes on the vector backend
(``processes``, `baselines.learning.data_parallel`): one agent, its gradients averaged
over the processes at every minibatch, the processes paced at every rollout's end.

SB3 trains whole rollouts (PPO: envs x ``n_steps`` decisions; SAC: envs x its ``train_freq``
steps), so a run trains ``timesteps`` rounded up to a whole number of them, and says so in
one line on stderr before it starts (`planned_timesteps`). The progress bar counts the
training's decisions up to that total with its own rate; each evaluation has a bar of its
own (episodes, with their rate), and the training's clock stands still while it runs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from baselines.learning.agent import (
    SavedAgent,
    parent_directory,
    recorded_parent,
    training_lineage,
)
from baselines.learning.algorithms import ALGORITHMS
from baselines.learning.config import TrainConfig
from baselines.learning.data_parallel import Rendezvous, TrainingGroup
from baselines.learning.widening import parent_columns, widen_policy, widen_statistics
from ff_gym.files import write_json, written_whole
from ff_gym.hold import hold
from ff_gym.params import load_platform
from ff_gym.tasks import make_task
from ff_gym.vector.learning import LearningVectorEnv
from ff_gym.wrappers import GOAL_RELATIVE_SCALES, make_learning_env

EVAL_RANK = 10_000  # the evaluation env's seed offset, apart from every training env's


def train(config: TrainConfig, out: Path) -> dict[str, Any]:
    """Train, save the agent, its normalization and config to `out`; returns a summary.

    With ``config.processes`` > 1 the training runs as a `TrainingGroup`: this process is
    its rank 0 and saves; the others are spawned here and end with it."""
    parent = None
    if config.init_from is not None:  # checked before any env or file is made
        parent = SavedAgent.load(parent_directory(config.init_from, Path.cwd()))
        check_parent(config, parent)
        config = dataclasses.replace(config, init_from=recorded_parent(parent.directory, out))
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "config.json", dataclasses.asdict(config))
    directory = None if parent is None else parent.directory  # for the other processes
    with TrainingGroup.start(config.processes, _follow, (config, directory)) as group:
        return _learn(config, group, parent, out)


def _follow(config: TrainConfig, parent: Path | None, rendezvous: Rendezvous) -> None:
    """A spawned process of a `TrainingGroup`: trains its share (continuing the agent in
    the directory `parent`, if any) and saves nothing."""
    group = TrainingGroup.join(rendezvous)
    _learn(config, group, None if parent is None else SavedAgent.load(parent), None)


def _learn(
    config: TrainConfig, group: TrainingGroup, parent: SavedAgent | None, out: Path | None
) -> dict[str, Any] | None:
    """This process's part of `train`; rank 0 (with `out`) evaluates, saves, summarizes."""
    # torch and SB3: the rl extra, imported when a training runs
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecNormalize

    leader = group.rank == 0
    torch.set_num_threads(1)
    started = time.perf_counter()
    count = config.env_count // group.size
    algorithm = ALGORITHMS[config.algo]
    train_env = VecNormalize(
        _vector_env(config, count, group.rank * count, config.backend),
        norm_obs=True,
        norm_reward=algorithm.normalize_reward,
        gamma=config.gamma,
    )
    model = _model(config, group, parent, train_env, out)
    group.average_gradients(model.policy)
    steps_before = model.num_timesteps
    planned, rounding = planned_timesteps(config.timesteps, group.size, count, model)
    deadline = None if config.max_wall_s is None else started + config.max_wall_s
    callbacks = [_group_pace(group, deadline)]
    if leader:
        print(rounding, file=sys.stderr, flush=True)
        eval_env = VecNormalize(
            _vector_env(config, 1, EVAL_RANK, "pymunk"),  # on the reference implementation
            norm_obs=True,
            norm_reward=False,
            training=False,
        )
        evaluation = _evaluation(config, group, train_env, eval_env, steps_before, out)
        callbacks += [_progress_bar(planned, evaluation, group.size), evaluation]
    interrupted = False
    try:
        model.learn(
            total_timesteps=-(-config.timesteps // group.size),  # this process's share
            reset_num_timesteps=config.init_from is None,  # a continued run counts on
            callback=CallbackList(callbacks),
        )
    except KeyboardInterrupt:
        # In a group, rank 0 saves its agent as it stood; the others end without a word
        # more (no collective step after a signal: `TrainingGroup.start` ends the others).
        interrupted = True
    if not interrupted:
        group.check_same_weights(model.policy)
    if not leader:
        train_env.close()
        return None
    timesteps_done = (model.num_timesteps - steps_before) * group.size
    model.num_timesteps = steps_before + timesteps_done  # the group's count, saved with it
    if interrupted:
        print(
            f"training interrupted after {timesteps_done} of {config.timesteps} decisions; "
            "saving what it learned",
            file=sys.stderr,
        )
    elif timesteps_done < config.timesteps:
        print(
            f"training stopped by its wall budget of {config.max_wall_s:g} s after "
            f"{timesteps_done} of {config.timesteps} decisions; saving what it learned",
            file=sys.stderr,
        )
    with written_whole(out / "model.zip") as partial:  # (a .zip name: SB3 adds no suffix)
        model.save(partial, exclude=["tensorboard_log"])  # the path of --out stays out
    with written_whole(out / "vecnormalize.pkl") as partial:
        train_env.save(str(partial))
    # After a terminal's Ctrl-C the envs' worker processes may be gone already.
    gone = (BrokenPipeError, EOFError, ConnectionError) if interrupted else ()
    with contextlib.suppress(*gone):
        train_env.close()
    eval_env.close()
    wall_s = time.perf_counter() - started
    own = {"config": dataclasses.asdict(config), "wall_s": wall_s, "timesteps_done": timesteps_done}
    parents = [] if parent is None else training_lineage(parent.directory)
    summary = {
        "config": own["config"],
        "wall_s": wall_s,
        "timesteps_done": timesteps_done,
        "decisions_per_s": timesteps_done / wall_s,
        "stopped_by_wall_budget": timesteps_done < config.timesteps and not interrupted,
        "incomplete": interrupted,  # Ctrl-C or SIGTERM: saved as it stood, then stopped
        "lineage": [*parents, own],  # every run this agent continued, then this one
        # None before any evaluation (SB3 starts it at -inf, which is not JSON)
        "best_mean_reward": _finite_or_none(evaluation.best_mean_reward),
        "evaluations": len(evaluation.evaluations_timesteps),
    }
    write_json(out / "train_summary.json", summary)
    if interrupted:
        raise KeyboardInterrupt  # saved; now stop as asked
    return summary


def planned_timesteps(timesteps: int, processes: int, envs: int, model: Any) -> tuple[int, str]:
    """The decisions a run of `timesteps` really trains, over `processes` of `envs` envs
    each with `model` (each process takes its share, rounded up to whole rollouts: PPO's
    ``n_steps`` or an off-policy algorithm's ``train_freq`` steps per env), and the line
    that says so."""
    steps = getattr(model, "n_steps", None)  # on-policy: the rollout's steps per env
    if steps is None:  # off-policy: the steps collected between updates (episodes: 1)
        frequency = getattr(model, "train_freq", None)
        unit = getattr(getattr(frequency, "unit", None), "value", "step")
        steps = frequency.frequency if frequency is not None and unit == "step" else 1
    share = -(-timesteps // processes)
    rollouts = math.ceil(share / (envs * steps))
    rollout = envs * processes * steps
    planned = rollouts * rollout
    whole = f"{rollouts:,} whole rollout{'s' if rollouts > 1 else ''}"
    group = envs * processes
    shape = f"{group:,} env{'s' if group > 1 else ''} x {steps:,} step{'s' if steps > 1 else ''}"
    if planned == timesteps:
        return planned, f"training {planned:,} decisions: {whole} of {shape}"
    return planned, (
        f"training {planned:,} decisions: {timesteps:,} rounded up to {whole} of {shape} "
        f"({rollout:,} decisions each)"
    )


def _model(
    config: TrainConfig,
    group: TrainingGroup,
    parent: SavedAgent | None,
    train_env: Any,
    out: Path | None,
) -> Any:
    """The SB3 model on `train_env`: new (the same initial weights in every process), or
    the parent's continued; each process with its own exploration noise."""
    algorithm = ALGORITHMS[config.algo].load_class()
    settings = {
        **config.algorithm_settings(),
        "learning_rate": config.learning_rate,
        "gamma": config.gamma,
        "tensorboard_log": str(out / "tb") if out is not None else None,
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
    columns = None if parent is None else widened_columns(config, parent, train_env)
    if parent is None or columns is not None:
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
        if parent is not None:  # a parent without the task's entries: widened onto them
            widen_policy(model.policy, parent.model.policy, columns)
            size = train_env.observation_space.shape[0]
            train_env.obs_rms = widen_statistics(parent.normalization.obs_rms, columns, size)
    else:
        model = algorithm.load(parent.directory / "model.zip", env=train_env, **settings)
        model.set_random_seed(seed)
        train_env.obs_rms = parent.normalization.obs_rms.copy()
    return model


def task_entries(config: TrainConfig) -> int:
    """The observation entries the task of `config` adds (``extra_observation_size``)."""
    return make_task(config.task, load_platform(config.platform)).extra_observation_size


def widened_columns(config: TrainConfig, parent: SavedAgent, train_env: Any) -> np.ndarray | None:
    """Where the parent's observation entries sit in `train_env`'s (`parent_columns`) when
    `config`'s task adds entries the parent's never had; None when the parent sees this
    observation already (`check_parent` refused every other case)."""
    extra = task_entries(config) - task_entries(parent.config)
    if not extra:
        return None
    commands = train_env.action_space.shape[0]
    base = len(GOAL_RELATIVE_SCALES)
    return parent_columns(base, extra, config.history, commands)


def check_parent(config: TrainConfig, parent: SavedAgent) -> None:
    """ValueError unless `config` can continue `parent`: the same algorithm, network and
    history, and either the parent's task or one whose observation holds the parent's
    (a parent without task entries: the new ones are widened in, `widening`)."""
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
    own = task_entries(parent.config)
    if parent.config.task != config.task and own:
        raise ValueError(
            f"init_from {config.init_from} was trained on the {parent.config.task!r} task, "
            f"whose {own} observation entries the {config.task!r} task does not have; start "
            f"from an agent of a task without entries (the goal task's)"
        )
    if task_entries(config) > own and config.algo != "ppo":
        raise ValueError(
            f"the {config.task!r} task adds observation entries; widening a parent onto "
            f"them is built for ppo (its networks take the observation alone), not {config.algo}"
        )


def _make_env(config: TrainConfig, rank: int) -> Callable[[], gym.Env]:
    """A maker of training env `rank` (pymunk), reset with its own seed."""

    def make() -> gym.Env:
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


def _vector_env(config: TrainConfig, count: int, offset: int, backend: str) -> Any:
    """`count` training envs (ranks from `offset`) on `backend` as one monitored SB3 VecEnv."""
    # SB3, the rl extra (sb3_vector_env imports it too), imported when a training runs
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from baselines.learning.sb3_vector_env import SB3VectorEnv

    if backend == "vector":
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


# ------------------------------------------------------------- callbacks (SB3's)


def _evaluation(
    config: TrainConfig,
    group: TrainingGroup,
    train_env: Any,
    eval_env: Any,
    steps_before: int,
    out: Path,
) -> Any:
    """SB3's `EvalCallback` on `eval_env`, every ``eval_every_steps`` of the group's
    decisions, with the training normalization of the moment and the group's decisions on
    the learning curve (``evaluations.npz`` in `out`)."""
    from stable_baselines3.common.callbacks import EvalCallback  # the rl extra

    class GroupEvaluation(EvalCallback):
        progress: Any = None  # the progress bar's callback, which shows each evaluation

        def _on_step(self) -> bool:  # the group's decisions on the learning curve
            self.num_timesteps = steps_before + (self.num_timesteps - steps_before) * group.size
            due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if not due:
                return super()._on_step()
            eval_env.obs_rms = train_env.obs_rms.copy()
            if self.progress is not None:
                self.progress.begin_evaluation(self.n_eval_episodes)
            try:
                return super()._on_step()
            finally:
                if self.progress is not None:
                    self.progress.end_evaluation()

        def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
            super()._log_success_callback(locals_, globals_)
            if locals_["done"] and self.progress is not None:
                self.progress.episode_evaluated()

    return GroupEvaluation(
        eval_env,
        n_eval_episodes=config.eval_episodes,
        eval_freq=max(config.eval_every_steps // config.env_count, 1),
        log_path=str(out),
        deterministic=True,
        verbose=0,
    )


def _progress_bar(total: int, evaluation: Any, processes: int = 1) -> Any:
    """A tqdm bar over the group's `total` training decisions (never past it) with
    decisions/s of training alone, the mean return of the last episodes and the last
    evaluation's success rate; each evaluation of `evaluation` its own bar of episodes,
    during which the training's clock stands still (an SB3 callback, before `evaluation`
    in the callback list)."""
    from stable_baselines3.common.callbacks import BaseCallback  # the rl extra

    class ProgressBar(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, unit="decision", desc="training", file=sys.stderr)
            self.shown = 0.0
            self.evaluating: tqdm | None = None
            self.paused = 0.0
            evaluation.progress = self

        def begin_evaluation(self, episodes: int) -> None:
            """An evaluation starts: the training's clock stops, the evaluation's bar opens
            (the last one, at the training's end, stays on its line)."""
            self.bar.refresh()
            self.paused = time.time()  # tqdm's clock
            final = self.bar.n >= self.bar.total
            self.evaluating = tqdm(
                total=episodes, unit="episode", desc="evaluating", leave=final, file=sys.stderr
            )

        def episode_evaluated(self) -> None:
            if self.evaluating is not None:
                self.evaluating.update(min(1, self.evaluating.total - self.evaluating.n))

        def end_evaluation(self) -> None:
            """The evaluation's bar closes; the training's clock moves on from where it stood."""
            if self.evaluating is not None:
                self.evaluating.close()
                self.evaluating = None
            pause = time.time() - self.paused
            self.bar.start_t += pause
            self.bar.last_print_t += pause
            self.bar.set_postfix_str(_progress_text(self.model, evaluation))

        def _on_step(self) -> bool:
            self.bar.update(min(self.training_env.num_envs * processes, total - self.bar.n))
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


def _group_pace(group: TrainingGroup, deadline: float | None) -> Any:
    """Keeps `group` in step at every rollout's end (an SB3 callback): shares rank 0's
    normalization and stops every process once rank 0 is past `deadline` (a
    `time.perf_counter` value, or None), after the update on the rollout just collected."""
    from stable_baselines3.common.callbacks import BaseCallback  # the rl extra

    class GroupPace(BaseCallback):
        stop = False
        rollouts = 0

        def _on_rollout_end(self) -> None:
            self.rollouts += 1
            if group.rank == 0:  # the command's own process: a test's signal lands here
                hold(f"rollout:{self.rollouts}")
            group.share_normalization(self.training_env)
            late = deadline is not None and time.perf_counter() >= deadline
            self.stop = group.broadcast_flag(late)

        def _on_step(self) -> bool:
            return not self.stop

    return GroupPace()


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None
