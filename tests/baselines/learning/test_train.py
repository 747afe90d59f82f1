"""Training end to end (baselines/learning/train.py): short PPO and SAC runs, saved, loaded,
evaluated; continued runs, wall budgets and the vector backend."""

import dataclasses
import json
import re
import shutil
import signal
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hold_support import interrupt_at

from baselines.commands import cli
from baselines.learning import SHIPPED_AGENTS
from baselines.learning.agent import (
    SavedAgent,
    parent_directory,
    recorded_parent,
    training_lineage,
    training_totals,
)
from baselines.learning.config import TrainConfig
from baselines.learning.replay import replayed_configs
from baselines.learning.train import train
from baselines.learning.widening import parent_columns, widen_statistics
from ff_gym.inertial_estimation import InertialEstimator
from ff_gym.params import PLATFORMS_DIR
from ff_gym.wrappers import make_learning_env

IMU_FILE = PLATFORMS_DIR / "reacsa_imu.toml"
SHORT_PPO = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}  # rollouts of 64, not 2048


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_short_training_saves_loads_and_evaluates(algo, tmp_path):
    speed_limit_m_s = 0.1 if algo == "ppo" else None  # the shield, trained and evaluated
    config = TrainConfig(
        **(SHORT_PPO if algo == "ppo" else {}),
        algo=algo,
        timesteps=256,
        envs=1,
        eval_every_steps=128,
        eval_episodes=1,
        seed=3,
        speed_limit_m_s=speed_limit_m_s,
    )
    summary = train(config, tmp_path / "agent")
    assert summary["evaluations"] >= 1
    saved = json.loads((tmp_path / "agent" / "config.json").read_text())
    assert TrainConfig(**saved) == config  # the exact config, to repeat the run
    assert (tmp_path / "agent" / "evaluations.npz").exists()
    assert any((tmp_path / "agent" / "tb").iterdir())
    agent = SavedAgent.load(tmp_path / "agent")
    env = make_learning_env()
    observation, _ = env.reset(seed=0)
    action = agent.decide(observation)
    assert env.action_space.contains(action)
    assert np.array_equal(action, agent.decide(observation))  # deterministic
    cli.main(
        [
            "evaluate",
            "--policy",
            str(tmp_path / "agent"),
            "--episodes",
            "1",
            "--no-figures",
            "--out",
            str(tmp_path / "ev"),
        ]
    )
    result = json.loads((tmp_path / "ev" / "summary.json").read_text())
    for key in (
        "success_rate",
        "time_to_success_s",
        "final_position_error_m_mean",
        "valve_open_time_s_median",
        "wheel_saturated_s_max",
        "episodes_detail",
    ):
        assert key in result
    assert result["episodes"] == 1 and result["algo"] == algo
    assert result["speed_limit_m_s"] == speed_limit_m_s
    assert "valve_time_shielded_s" in result["episodes_detail"][0]["shield"]


def test_training_continues_a_saved_agent_under_new_weights(tmp_path):
    """init_from: the child starts from the parent's policy and normalization, trains under
    its own reward weights and discount, and records the lineage (steps, wall time)."""
    parent_config = TrainConfig(
        timesteps=256, envs=1, eval_every_steps=256, eval_episodes=1, **SHORT_PPO
    )
    train(parent_config, tmp_path / "parent")
    parent = SavedAgent.load(tmp_path / "parent")
    child_config = TrainConfig(
        **SHORT_PPO,
        timesteps=128,
        envs=1,
        eval_every_steps=128,
        eval_episodes=1,
        gamma=0.998,
        learning_rate=1e-12,  # so that the child's weights stay the parent's
        reward_weights={"propellant_per_valve_s": 0.3},
        init_from=str(tmp_path / "parent"),
    )
    train(child_config, tmp_path / "child")
    child = SavedAgent.load(tmp_path / "child")
    assert child.model.gamma == 0.998
    # the parent recorded relative to the child's folder, the rest of the config as given
    assert child.config == dataclasses.replace(child_config, init_from="../parent")
    assert child.model.num_timesteps > parent.model.num_timesteps  # it counted on
    parent_weights = parent.model.policy.state_dict()
    for name, weights in child.model.policy.state_dict().items():
        assert np.allclose(weights.numpy(), parent_weights[name].numpy(), atol=1e-6), name
    # the parent's observation statistics were the start, then updated by the child's steps
    assert child.normalization.obs_rms.count > parent.normalization.obs_rms.count
    lineage = training_lineage(tmp_path / "child")
    assert [run["config"]["timesteps"] for run in lineage] == [256, 128]
    # PPO collects whole rollouts, so each run did at least what it asked for
    assert all(run["timesteps_done"] >= run["config"]["timesteps"] for run in lineage)
    steps, wall_s = training_totals(tmp_path / "child")
    assert steps == child.model.num_timesteps == sum(run["timesteps_done"] for run in lineage)
    assert wall_s == pytest.approx(sum(run["wall_s"] for run in lineage))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_the_vector_backend_trains_on_the_batched_simulator(algo, tmp_path, capsys):
    """A short run on 16 batched platforms: the same saved agent as the pymunk backend's,
    evaluated (on the pymunk env) during training; the bar shows the rate and the return."""
    ppo = {"n_steps": 32, "n_epochs": 2} if algo == "ppo" else {}
    config = TrainConfig(
        algo=algo,
        backend="vector",
        envs=16,
        timesteps=4096,
        eval_every_steps=2048,
        eval_episodes=1,
        batch_size=256,
        speed_limit_m_s=0.1,
        **ppo,
    )
    summary = train(config, tmp_path / "agent")
    assert summary["timesteps_done"] >= config.timesteps and summary["evaluations"] == 2
    assert summary["decisions_per_s"] > 0
    agent = SavedAgent.load(tmp_path / "agent")
    assert agent.config.backend == "vector" and agent.model.n_envs == 16
    if algo == "ppo":
        assert agent.model.n_steps == 32 and agent.model.batch_size == 256
    progress = capsys.readouterr().err
    assert "decision/s" in progress and "return" in progress


def test_the_vector_backend_trains_on_a_platform_file_with_an_imu(tmp_path, monkeypatch):
    """A short run on 16 batched platforms of `reacsa_imu.toml`: the learning env fuses the
    IMU (the sensors observed, the batched inertial filter), the agent is evaluated on
    pymunk during training, and after it by ``ff-gym evaluate --policy``, where it flies on
    the inertial filter too, with the default observation's layout."""
    config = TrainConfig(
        backend="vector",
        envs=16,
        timesteps=2048,
        eval_every_steps=2048,
        eval_episodes=1,
        n_steps=64,
        batch_size=256,
        n_epochs=1,
        platform=str(IMU_FILE),
    )
    assert config.env_kwargs()["observe_sensors"]
    summary = train(config, tmp_path / "agent")
    assert summary["timesteps_done"] >= 2048 and summary["evaluations"] == 1
    agent = SavedAgent.load(tmp_path / "agent")
    assert agent.config.platform == str(IMU_FILE)
    assert agent.model.observation_space.shape == (8,)  # as the shipped goal agent's
    steps = []
    step = InertialEstimator.step
    monkeypatch.setattr(  # in this process (--workers 1): count the filter's steps
        InertialEstimator, "step", lambda self, *a, **k: steps.append(1) or step(self, *a, **k)
    )
    argv = ["evaluate", "--platform", str(IMU_FILE), "--policy", str(tmp_path / "agent")]
    cli.main([*argv, "--episodes", "1", "--workers", "1", "--no-figures", "--out", str(tmp_path)])
    detail = json.loads((tmp_path / "summary.json").read_text())["episodes_detail"][0]
    assert len(steps) == round(detail["simulated_s"] * 100) - 1


def test_timesteps_round_up_to_whole_rollouts_said_at_start_and_the_bar_stops_at_them(
    tmp_path, capsys
):
    """3,000 decisions on 16 batched envs with rollouts of 64 steps train 3 rollouts,
    3,072 decisions, and one line says so before training; the training bar counts to
    3,072 and never past it, and the evaluation at the end has its own bar of episodes."""
    config = TrainConfig(
        backend="vector",
        envs=16,
        timesteps=3000,
        eval_every_steps=3072,  # once, at the last step
        eval_episodes=1,
        n_steps=64,
        batch_size=256,
        n_epochs=1,
    )
    summary = train(config, tmp_path / "agent")
    assert summary["timesteps_done"] == 3072 and summary["evaluations"] == 1
    err = capsys.readouterr().err
    first = err.splitlines()[0]
    assert first == (
        "training 3,072 decisions: 3,000 rounded up to 3 whole rollouts of 16 envs x 64 steps "
        "(1,024 decisions each)"
    )
    counts = [
        (int(n), int(total))
        for n, total in re.findall(r"training:[^|]*\|[^|]*\| *(\d+)/(\d+)", err)
    ]
    assert counts and all(total == 3072 and n <= total for n, total in counts)
    assert counts[-1] == (3072, 3072)
    assert re.search(r"evaluating: 100%[^\n\r]*1/1", err)  # the final evaluation's own line


def test_a_whole_number_of_rollouts_is_said_as_it_is(tmp_path, capsys):
    config = TrainConfig(timesteps=128, envs=1, eval_every_steps=128, eval_episodes=1, **SHORT_PPO)
    train(config, tmp_path / "agent")
    assert capsys.readouterr().err.splitlines()[0] == (
        "training 128 decisions: 2 whole rollouts of 1 env x 64 steps"
    )


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_training_saves_what_it_learned_marked_incomplete(tmp_path, signum):
    """``ff-gym train`` in its own process, signalled when its second rollout is collected:
    the agent as it stood (one update) is saved, its summary marked incomplete, its
    TensorBoard events written, exit 130 (Ctrl-C) or 143 (SIGTERM) in
    one line."""
    out = tmp_path / "agent"
    command = [sys.executable, "-m", "baselines.commands.cli", "train", "--envs", "1"]
    command += ["--n-steps", "64", "--batch-size", "64", "--timesteps", "100000"]
    command += ["--eval-every", "100000", "--out", str(out)]
    status, stderr = interrupt_at(command, "rollout:2", signum)
    assert status == (130 if signum == signal.SIGINT else 143) and "Traceback" not in stderr
    assert "training interrupted after 128 of 100000 decisions" in stderr
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["incomplete"] is True and summary["timesteps_done"] == 128
    assert not summary["stopped_by_wall_budget"]
    assert SavedAgent.load(out).model.num_timesteps == 128
    assert "time/fps" in _tensorboard_tags(out / "tb")  # logged as the first update began


def _tensorboard_tags(folder: Path) -> set[str]:
    """Every scalar's tag in the TensorBoard event files under `folder`."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader  # rl extra

    return {
        value.tag
        for path in folder.rglob("events.out.tfevents.*")
        for event in EventFileLoader(str(path)).Load()
        for value in event.summary.value
    }


@pytest.mark.parametrize(
    ("signum", "to_group"), [(signal.SIGINT, True), (signal.SIGTERM, False)], ids=["ctrl-c", "kill"]
)
def test_an_interrupted_group_of_processes_saves_rank_zeros_agent(tmp_path, signum, to_group):
    """``ff-gym train --processes 2`` signalled as a terminal's Ctrl-C does (every process)
    or as a supervisor's SIGTERM does (rank 0 alone, the other blocked waiting for it):
    rank 0 saves the agent of the group's 2 x 128 decisions, marked incomplete; the other
    process ends with the command."""
    out = tmp_path / "agent"
    command = [sys.executable, "-m", "baselines.commands.cli", "train", "--envs", "2"]
    command += ["--backend", "vector", "--processes", "2", "--n-steps", "64", "--batch-size", "64"]
    command += ["--timesteps", "100000", "--eval-every", "100000", "--out", str(out)]
    status, stderr = interrupt_at(command, "rollout:2", signum, to_group=to_group)
    assert status == 128 + signum and "Traceback" not in stderr, stderr[-2000:]
    assert "training interrupted after 256 of 100000 decisions" in stderr
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["incomplete"] is True and summary["timesteps_done"] == 256
    assert SavedAgent.load(out).model.num_timesteps == 256


def test_a_wall_budget_stops_training_early_and_still_saves(tmp_path, capsys):
    config = TrainConfig(
        timesteps=10_000_000, envs=1, eval_every_steps=512, max_wall_s=1.0, **SHORT_PPO
    )
    summary = train(config, tmp_path / "agent")
    assert summary["stopped_by_wall_budget"]
    assert "stopped by its wall budget of 1 s after" in capsys.readouterr().err
    assert 0 < summary["timesteps_done"] < config.timesteps
    assert summary["wall_s"] < 60.0  # stopped near the 1 s budget, not after 10M steps
    agent = SavedAgent.load(tmp_path / "agent")
    assert agent.model.num_timesteps == summary["timesteps_done"]
    assert training_totals(tmp_path / "agent")[0] == summary["timesteps_done"]


def test_a_parent_of_another_algorithm_or_history_is_refused(tmp_path):
    parent = TrainConfig(timesteps=128, envs=1, eval_every_steps=128, eval_episodes=1, **SHORT_PPO)
    train(parent, tmp_path / "p")
    config = TrainConfig(algo="sac", timesteps=64, envs=1, init_from=str(tmp_path / "p"))
    with pytest.raises(ValueError, match="init_from"):
        train(config, tmp_path / "child")
    config = TrainConfig(timesteps=64, envs=1, init_from=str(tmp_path / "p"), history=1)
    with pytest.raises(ValueError, match="sees 0 past decisions; this config asks for 1"):
        train(config, tmp_path / "child")
    assert not (tmp_path / "child").exists()  # refused before anything was written


def test_a_continued_agent_records_its_parent_relative_to_itself_and_finds_it_moved(
    tmp_path, monkeypatch
):
    """``init_from`` as typed (relative to the working directory) is recorded relative to
    the child's folder: no path of this machine in config.json, train_summary.json or
    model.zip, and the child finds its parent's history after both folders move."""
    monkeypatch.chdir(tmp_path)
    short = {"envs": 1, "eval_every_steps": 128, "eval_episodes": 1, **SHORT_PPO}
    train(TrainConfig(timesteps=128, **short), tmp_path / "runs" / "stage1")
    child = TrainConfig(timesteps=64, init_from="runs/stage1", **short)
    train(child, tmp_path / "runs" / "nested" / "stage2")
    written = tmp_path / "runs" / "nested" / "stage2"
    assert json.loads((written / "config.json").read_text())["init_from"] == "../../stage1"
    summary = json.loads((written / "train_summary.json").read_text())
    assert [run["config"]["init_from"] for run in summary["lineage"]] == [None, "../../stage1"]
    with zipfile.ZipFile(written / "model.zip") as model:
        assert str(tmp_path) not in model.read("data").decode()  # (SB3 keeps the tb path)
    for name in ("config.json", "train_summary.json"):
        assert str(tmp_path) not in (written / name).read_text()
    moved = shutil.move(tmp_path / "runs", tmp_path / "elsewhere")
    del summary["lineage"]  # so that the parent's history is read from the parent
    (moved / "nested" / "stage2" / "train_summary.json").write_text(json.dumps(summary))
    lineage = training_lineage(moved / "nested" / "stage2")
    assert [run["config"]["timesteps"] for run in lineage] == [128, 64]
    assert training_totals(moved / "nested" / "stage2")[0] >= 128 + 64


def test_a_parent_is_recorded_by_a_shipped_agents_name_or_a_path_that_is_not_one(tmp_path):
    out = tmp_path / "child"
    assert recorded_parent(SHIPPED_AGENTS / "ppo-goal", out) == "ppo-goal"
    assert parent_directory("ppo-goal", out) == SHIPPED_AGENTS / "ppo-goal"
    # a folder inside the output named like a shipped agent stays a path
    assert recorded_parent(out / "ppo-goal", out) == "./ppo-goal"
    assert parent_directory("./ppo-goal", out) == out / "ppo-goal"
    assert parent_directory("../stage1", out).resolve() == tmp_path / "stage1"
    assert parent_directory(str(tmp_path / "a"), "/elsewhere") == tmp_path / "a"  # absolute
    for not_a_name in ("", ".", ".."):
        assert parent_directory(not_a_name, out) == out / not_a_name


@pytest.mark.parametrize("agent", sorted(p.name for p in SHIPPED_AGENTS.iterdir() if p.is_dir()))
def test_a_shipped_agent_records_its_parents_by_no_machines_path(agent):
    """Every parent in a shipped agent's files is a shipped agent's name or a path relative
    to the run's folder (``../stage1``), never an absolute one; the lineage starts from
    scratch."""
    directory = SHIPPED_AGENTS / agent
    lineage = training_lineage(directory)
    assert lineage[0]["config"]["init_from"] is None
    own = SavedAgent.load(directory).config.init_from
    assert (own is None) == (len(lineage) == 1)
    parents = [run["config"]["init_from"] for run in lineage[1:]]
    for parent in parents:
        assert parent is not None and not Path(parent).is_absolute(), parent
        assert "/" not in parent or parent.startswith(("../", "./")), parent


def test_parent_columns_keep_the_history_layout():
    """Eight entries and four new ones, two decisions of history, nine commands: the
    parent's entries at the head of each observation block, then the commands."""
    columns = parent_columns(8, 4, 2, 9)
    expected = [*range(8), *range(12, 20), *range(24, 32), *range(36, 54)]
    assert columns.tolist() == expected


def test_a_goal_agent_starts_a_task_with_entries_deciding_as_it_did(tmp_path):
    """A goal-task parent (history 1) continued on the waypoints task, whose observation
    adds four entries: the child's first-layer weights are the parent's at its columns and
    zero on the new ones, so that (learning rate ~0) its network decides as the parent's
    on every observation whatever the new entries hold. A parent of a task with entries of
    its own is refused on another task."""
    short = {"envs": 1, "eval_every_steps": 128, "eval_episodes": 1, **SHORT_PPO, "history": 1}
    train(TrainConfig(timesteps=128, **short), tmp_path / "goal")
    child_config = TrainConfig(
        timesteps=64,
        learning_rate=1e-12,
        env_id="FloatingPlatformWaypoints-v0",
        init_from=str(tmp_path / "goal"),
        **short,
    )
    train(child_config, tmp_path / "waypoints")
    parent = SavedAgent.load(tmp_path / "goal")
    child = SavedAgent.load(tmp_path / "waypoints")
    columns = parent_columns(8, 4, 1, 9)
    assert child.model.observation_space.shape == (8 * 2 + 4 * 2 + 9,)
    first = child.model.policy.state_dict()["mlp_extractor.policy_net.0.weight"].numpy()
    new = np.setdiff1d(np.arange(first.shape[1]), columns)
    assert np.abs(first[:, new]).max() < 1e-9 and np.abs(first[:, columns]).min() > 1e-6
    rng = np.random.default_rng(0)
    for _ in range(5):  # the networks on the same normalized entries
        wide = rng.uniform(-3, 3, (1, *child.model.observation_space.shape)).astype(np.float32)
        decided, _ = child.model.predict(wide, deterministic=True)
        expected, _ = parent.model.predict(wide[:, columns], deterministic=True)
        np.testing.assert_allclose(decided, expected, atol=1e-5)
    env = make_learning_env("FloatingPlatformWaypoints-v0", history=1)
    assert env.observation_space.shape == child.model.observation_space.shape
    again = dataclasses.replace(
        child_config, env_id="FloatingPlatformObstacles-v0", init_from=str(tmp_path / "waypoints")
    )
    with pytest.raises(ValueError, match="trained on the 'waypoints' task, whose 4 observation"):
        train(again, tmp_path / "obstacles")
    assert not (tmp_path / "obstacles").exists()


def test_widened_statistics_keep_the_parents_and_start_the_new_entries_at_unit_scale():
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    parent = RunningMeanStd(shape=(3,))
    parent.update(np.random.default_rng(1).normal(5.0, 2.0, (100, 3)))
    wide = widen_statistics(parent, np.array([0, 2, 4]), 5)
    np.testing.assert_array_equal(wide.mean[[0, 2, 4]], parent.mean)
    np.testing.assert_array_equal(wide.var[[0, 2, 4]], parent.var)
    assert wide.mean[[1, 3]].tolist() == [0.0, 0.0] and wide.var[[1, 3]].tolist() == [1.0, 1.0]
    assert wide.count == parent.count


def test_train_task_trains_on_that_task_and_its_agent_runs_there(tmp_path):
    """``ff-gym train --task obstacles``: the config names the task's id, the agent sees
    the discs (its observation is wider than the goal task's) and ``evaluate --task
    obstacles`` runs it; on the goal task it is refused."""
    out = tmp_path / "agent"
    argv = ["train", "--task", "obstacles", "--backend", "vector", "--envs", "8", "--n-steps"]
    cli.main([*argv, "8", "--timesteps", "64", "--eval-every", "64", "--out", str(out)])
    agent = SavedAgent.load(out)
    assert agent.config.env_id == "FloatingPlatformObstacles-v0"
    assert agent.model.observation_space.shape == (8 + 15,)
    evaluate = ["evaluate", "--task", "obstacles", "--policy", str(out), "--episodes", "1"]
    cli.main([*evaluate, "--workers", "1", "--no-figures", "--out", str(tmp_path / "ev")])
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["episodes"] == 1 and summary["task"]["name"] == "obstacles"
    with pytest.raises(SystemExit, match="trained on the 'obstacles' task"):
        cli.main(
            ["evaluate", "--policy", str(out), "--episodes", "1", "--out", str(tmp_path / "g")]
        )


def test_retrain_replays_an_agents_lineage_to_the_same_weights(tmp_path):
    """``ff-gym retrain DIR``: a two-run agent (the second continued from the first on
    another task, stopped by its decisions) trained again run by run gives the same
    configs (each continuing the run before) and, training being seeded, the same
    weights bit for bit."""
    short = {"envs": 1, "eval_every_steps": 128, "eval_episodes": 1, **SHORT_PPO}
    train(TrainConfig(timesteps=128, seed=4, **short), tmp_path / "first")
    second = TrainConfig(
        timesteps=64,
        seed=5,
        env_id="FloatingPlatformWaypoints-v0",
        init_from=str(tmp_path / "first"),
        **short,
    )
    train(second, tmp_path / "agent")
    cli.main(["retrain", str(tmp_path / "agent"), "--out", str(tmp_path / "again")])
    original = SavedAgent.load(tmp_path / "agent")
    replayed = SavedAgent.load(tmp_path / "again" / "run2")
    assert replayed.config == dataclasses.replace(original.config, init_from="../run1")
    weights = original.model.policy.state_dict()
    for name, tensor in replayed.model.policy.state_dict().items():
        assert np.array_equal(tensor.numpy(), weights[name].numpy()), name
    np.testing.assert_array_equal(
        replayed.normalization.obs_rms.mean, original.normalization.obs_rms.mean
    )


@pytest.mark.parametrize("agent", sorted(p.name for p in SHIPPED_AGENTS.iterdir() if p.is_dir()))
def test_every_shipped_agent_has_a_recipe_to_retrain(agent, tmp_path):
    """Each shipped agent's lineage replays: one config per run, from scratch, each after
    the first continuing the run before, the last its own config but for the parent and
    the decisions (those it trained, without the wall budget)."""
    configs = replayed_configs(SHIPPED_AGENTS / agent, tmp_path)
    assert configs[0].init_from is None
    assert [c.init_from for c in configs[1:]] == [
        str(tmp_path / f"run{n}") for n in range(1, len(configs))
    ]
    shipped = SavedAgent.load(SHIPPED_AGENTS / agent).config
    last = dataclasses.replace(configs[-1], init_from=shipped.init_from)
    assert last == dataclasses.replace(shipped, timesteps=last.timesteps, max_wall_s=None)
    assert last.timesteps == training_lineage(SHIPPED_AGENTS / agent)[-1]["timesteps_done"]
