"""``ff-gym deploy`` against the emulator in a second process, zenoh on loopback.

Every policy kind runs through the same command: the paper's stack, the shipped agent; the
run ends by success, its time limit or a signal, and always leaves its summary, trace and
a complete MCAP log.
"""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hold_support import interrupt_at
from link_support import (
    SHARED_MACHINE_TIMING,
    START,
    Watcher,
    link_file,
    shared_machine_link_file,
)
from mcap.reader import make_reader

from baselines.commands import cli
from baselines.planning.planner import PlannerSettings, plan_trajectory
from baselines.policies import load_policy
from baselines.policies.reference import ReferencePolicy
from ff_gym.params import PLATFORMS_DIR, load_platform, platform_toml
from hardware.deploy import DeploySpec, run_deploy
from hardware.env import HardwareFloatingPlatformEnv
from hardware.link import messages
from hardware.link.config import load_link_config
from hardware.logs.mcap_log import TIMING_TOPIC, read_messages


def deploy(*arguments: str) -> int:
    """``ff-gym deploy ARGUMENTS`` in this process; its exit status."""
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["deploy", *arguments])
    return exit_info.value.code


def test_the_reference_policy_reaches_the_goal(tmp_path, capsys):
    timing = shared_machine_link_file(tmp_path)
    status = deploy("--config", str(timing), "--start", "0.1", "0.1", "0.0", "--out", str(tmp_path))
    output = capsys.readouterr()
    assert status == 0, output.err
    assert "Pre-run checklist" in output.err and "deadman" in output.err
    assert json.loads(output.out)["success"]  # stdout is the summary, as strict JSON
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success"] and summary["end_reason"] == "success"
    assert summary["errors"]["final_position_error_m"] < 0.05
    assert Path(summary["mcap_log"]).stat().st_size > 10_000
    # the log replays: the emulator's own platform file reproduces it to the sensor noise
    cli.main(["replay", summary["mcap_log"], "--out", str(tmp_path / "replay")])
    replay = json.loads(capsys.readouterr().out)
    assert replay["valve_source"] == "valve_state" and replay["duration_s"] > 2
    for name in ("position_m", "yaw_rad", "wheel_speed_rad_s"):
        assert replay["residuals"][name]["rms_over_noise"] < 1.5, name


def test_the_shipped_agent_reaches_the_goal_with_the_actions_evaluate_computes(tmp_path):
    """The agent runs with its estimator, normalization and 10 Hz decisions: the
    actions it sent are those the same loader's agent computes on a simulated env for the
    same observations (what ``ff-gym evaluate`` runs). From START, half the default start's
    distance: about 5 s of real time to the goal, 50 decisions, instead of 12 s."""
    timing = ["--config", str(shared_machine_link_file(tmp_path))]
    start = ["--start", *map(str, START)]
    argv = ["--policy", "ppo-goal", *start, "--max-seconds", "40", "--out", str(tmp_path)]
    status = deploy(*timing, *argv)
    assert status == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success"] and summary["errors"]["final_position_error_m"] < 0.05
    assert summary["wall_s"] >= 0.9 * summary["simulated_s"]  # real time, not faster
    assert summary["speed_limit_m_s"] is None  # it flies without a shield
    trace = np.load(tmp_path / "trace.npz")
    observations, actions = trace["observations"], trace["actions"]
    assert len(actions) == round(summary["simulated_s"] / 0.01) and len(actions) > 100
    replay = load_policy("ppo-goal", gym.make("FloatingPlatform-v0"))
    replay.reset(observations[0], {})
    replayed = np.array([replay(observation) for observation in observations])
    np.testing.assert_array_equal(replayed, actions)
    assert len({tuple(a) for a in actions[::10]}) > 5  # decisions, not one held action


def test_a_dry_run_ends_by_its_time_limit_without_opening_a_valve(tmp_path, capsys):
    timing = ["--config", str(shared_machine_link_file(tmp_path))]
    status = deploy(*timing, "--dry-run", "--max-seconds", "1.5", "--out", str(tmp_path))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert status == 0, summary
    assert summary["end_reason"] == "time_limit" and summary["simulated_s"] == pytest.approx(1.5)
    assert summary["propellant"]["valve_open_time_total_s"] == 0.0
    assert "time limit:        1.5 s" in capsys.readouterr().err


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_closes_the_valves_and_leaves_summary_trace_and_log(
    emulator, observer, tmp_path, signum, status
):
    topics = load_link_config().topics
    valve_state = Watcher(observer, topics.valve_state, messages.VALVE_COMMAND_TYPE)
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "baselines.commands.cli",
        "deploy",
        "--target",
        str(shared_machine_link_file(tmp_path, emulator[0])),
        "--start",
        *map(str, START),
        "--goal",
        "0.8",
        "0.6",
        "0.0",
        "--out",
        str(out),
    ]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert valve_state.wait_for(lambda m: any(m.open), timeout_s=30.0) is not None
        process.send_signal(signum)
        _, stderr = process.communicate(timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == status
    assert "Traceback" not in stderr
    assert (
        stderr.strip()
        .splitlines()[-1]
        .startswith(f"ff-gym deploy: stopped by {signal.Signals(signum).name}; valves closed")
    )
    time.sleep(0.5)  # the driver applies the close at its slot's end
    assert not any(valve_state.last().open)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["end_reason"] == "stopped" and summary["signal"] == signal.Signals(signum).name
    assert not summary["success"]
    trace = np.load(out / "trace.npz")
    assert trace["actions"].shape[1] == 9 and len(trace["actions"]) > 10
    with Path(summary["mcap_log"]).open("rb") as handle:
        log_summary = make_reader(handle).get_summary()
    assert log_summary is not None and log_summary.statistics.message_count > 30


def test_a_tracking_task_on_the_platform_tracks_its_reference(emulator):
    """The env's tracking task (its reference, its end) runs on the hardware as in the
    simulation: the error is to the moving reference, not to the end pose."""
    params = gym.make("FloatingPlatform-v0").unwrapped.params
    wheel = params.wheel.start_speed_rad_s
    start = np.array([*START, 0.0, 0.0, 0.0, wheel])
    end = np.array([START[0] + 0.4, START[1], 0.0, 0.0, 0.0, 0.0, wheel])
    plan = plan_trajectory(start, end, params)
    reference = {"times_s": plan.times, "states": plan.states}
    env = HardwareFloatingPlatformEnv(
        connect_port=emulator[0],
        task="tracking",
        reference=reference,
        max_episode_s=plan.duration_s + 1.0,
        link_overrides=SHARED_MACHINE_TIMING,
    )
    try:
        observation, info = env.reset()
        policy = load_policy("reference", env, trajectory=plan)
        policy.reset(observation, info)
        errors, to_end = [], []
        truncated = terminated = False
        while not (terminated or truncated):
            observation, _, terminated, truncated, info = env.step(policy(observation))
            errors.append(info["position_error_m"])
            to_end.append(np.hypot(*(info["state"][:2] - end[:2])))
        assert truncated and not terminated and info["safety_stop"] is None, info
        assert info["time_s"] == pytest.approx(plan.duration_s + 1.0, abs=0.011)
        halfway = len(errors) // 2
        assert to_end[halfway] > 0.1  # mid-move, far from the end pose ...
        assert max(errors) < 0.05 and np.mean(errors) < 0.02  # ... and on the reference
    finally:
        env.close()


@pytest.mark.parametrize("policy", ["reference", "reference:mpc"])
def test_the_six_valve_platform_runs_end_to_end_through_emulator_and_deploy(tmp_path, policy):
    """hexa.toml (six valves, 50 Hz): the emulator runs its plant, the link carries six
    valves, both followers reach the goal in real time."""
    hexa = PLATFORMS_DIR / "hexa.toml"
    status = deploy(
        "--config", str(shared_machine_link_file(tmp_path)),
        "--platform", str(hexa), "--policy", policy, "--start", "0.2", "0.1", "0.3",
        "--max-seconds", "30", "--out", str(tmp_path),
    )  # fmt: skip
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert status == 0, summary
    assert summary["success"] and summary["errors"]["final_position_error_m"] < 0.05
    assert len(summary["propellant"]["valve_open_time_s"]) == 6
    assert summary["wall_s"] >= 0.9 * summary["simulated_s"]
    trace = np.load(tmp_path / "trace.npz")
    assert trace["actions"].shape[1] == 7
    assert len(trace["actions"]) == round(summary["simulated_s"] * 50)  # 50 Hz steps
    topics = load_link_config().topics
    codec = messages.codec_for(6)
    commands = [
        codec.decode(messages.VALVE_COMMAND_TYPE, m.data).open
        for m in read_messages(Path(summary["mcap_log"]))
        if m.topic == topics.valve_command
    ]
    assert commands and all(len(c) == 6 for c in commands) and any(any(c) for c in commands)


def test_a_rehearsal_on_the_imu_flies_through_a_pose_outage_and_holds_in_it(tmp_path):
    """The IMU file's 20 Hz pose under the lab's link config but for the shared machine's
    timing, an emulator outage inside the episode: the run ends by its time limit, no stale
    fault; the log's loop timing has the pose's age over the gap and the stack held on its
    uncertainty (a tight ``hold_position_std_m``). The stack's plan is coarse (20 knots),
    built in a fraction of the paper's plan's time."""
    params = load_platform(
        PLATFORMS_DIR / "reacsa_imu.toml", {"sensors.pose.hold_position_std_m": 0.004}
    )
    platform = tmp_path / "reacsa_imu_hold.toml"
    platform.write_text(platform_toml(params))
    outage = (3.5, 1.5)  # s after the emulator starts: inside the 5 s episode that follows
    spec = DeploySpec(
        target="emulator",
        policy="reference",
        platform=params,
        start=(0.3, 0.2, 0.0),
        goal=(-0.6, -0.4, 0.0),
        out=tmp_path / "out",
        config=shared_machine_link_file(tmp_path),
        emulator_platform=platform,
        pose_outages=(outage,),
        max_seconds=5.0,
    )
    summary, status = run_deploy(
        spec, lambda env: ReferencePolicy(env, planner_settings=PlannerSettings(knots=20))
    )
    assert status == 0 and summary["end_reason"] == "time_limit", summary
    assert summary["safety_stop"] is None and summary["uncertainty_hold_steps"] > 0
    ages = [
        json.loads(m.data)["measurement_age_s"]
        for m in read_messages(summary["mcap_log"])
        if m.topic == TIMING_TOPIC
    ]
    assert outage[1] - 0.3 < max(a for a in ages if a is not None) < outage[1] + 0.5


def test_a_pose_outage_beside_a_lab_target_is_a_usage_error(tmp_path, capsys):
    link = link_file(tmp_path)
    assert deploy("--target", str(link), "--pose-outage", "1:2", "--out", str(tmp_path)) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert error.endswith("--pose-outage goes with --target emulator (the emulator's outage)")
    assert not (tmp_path / "summary.json").exists()


def test_a_policy_the_loader_cannot_name_ends_in_one_line_with_a_summary(tmp_path, capsys):
    assert deploy("--policy", "no-such-agent", "--out", str(tmp_path)) == 1
    stderr = capsys.readouterr().err
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1].startswith("ff-gym deploy: FileNotFoundError: policy")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["end_reason"] == "error" and "no-such-agent" in summary["error"]
    assert not (tmp_path / "trace.npz").exists()  # no policy, no trace
    assert Path(summary["mcap_log"]).is_file()  # the platform was connected: its log is there


def test_a_platform_away_from_the_start_is_refused_with_a_summary(emulator, tmp_path, capsys):
    link = link_file(tmp_path, emulator[0])
    status = deploy("--target", str(link), "--start", "1.0", "1.0", "0.0", "--out", str(tmp_path))
    assert status == 1
    assert "not at the start" in capsys.readouterr().err.strip().splitlines()[-1]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["end_reason"] == "error" and "SafetyStopError" in summary["error"]
    trace = np.load(tmp_path / "trace.npz")
    assert trace["actions"].shape == (0, 9) and trace["observations"].shape == (0, 11)


def test_a_signal_before_the_first_step_stops_the_run_with_its_summary(tmp_path):
    """Ctrl-C once the emulator has started, the policy loaded and the plan is made, before
    any step."""
    command = [sys.executable, "-m", "baselines.commands.cli", "deploy", "--out", str(tmp_path)]
    status, stderr = interrupt_at(command, "first-step")
    assert status == 130 and "Traceback" not in stderr
    assert stderr.startswith("Pre-run checklist")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["end_reason"] == "stopped" and summary["signal"] == "SIGINT"
    assert np.load(tmp_path / "trace.npz")["actions"].shape[0] == 0


def test_an_interrupted_simulated_excite_leaves_no_log_behind(tmp_path):
    """Its log goes unfinished and is deleted (`McapLog.discard`), not drained to its end."""
    out = tmp_path / "excite"
    command = [sys.executable, "-m", "baselines.commands.cli", "excite", "--target", "sim"]
    command += ["--duration-s", "60", "--out", str(out)]
    status, stderr = interrupt_at(command, "first-step")
    assert status == 130 and stderr.strip().endswith("ff-gym excite: interrupted"), stderr
    assert list(out.iterdir()) == []


def test_excite_on_an_emulated_hidden_truth_logs_what_replay_explains(tmp_path, capsys):
    """The emulator runs a platform file the maneuver's controller does not know; the log
    of ``excite --target emulator`` replays to the noise with that file, not the shipped.
    Four seconds are enough to tell them apart (the shipped file's wheel residual is some
    170 times the noise there, the truth's about 1)."""
    truth = Path(__file__).parents[1] / "hidden_truth.toml"
    cli.main(
        [
            *("excite", "--target", "emulator", "--platform", str(truth), "--floor", "tilted"),
            *("--duration-s", "4", "--out", str(tmp_path / "excite")),
            *("--config", str(shared_machine_link_file(tmp_path))),
        ]
    )
    summary = json.loads(capsys.readouterr().out)
    assert summary["end_reason"] == "time_limit" and summary["policy"] == "excitation"
    log = summary["mcap_log"]
    replays = {}
    for name, platform in (("truth", ["--platform", str(truth)]), ("shipped", [])):
        cli.main(["replay", log, *platform, "--floor", "tilted", "--out", str(tmp_path / name)])
        replays[name] = json.loads(capsys.readouterr().out)["residuals"]
    assert replays["truth"]["yaw_rad"]["rms_over_noise"] < 1.5
    assert replays["truth"]["position_m"]["rms_over_noise"] < 1.5
    assert replays["shipped"]["wheel_speed_rad_s"]["rms_over_noise"] > 5  # unknown friction
