"""The docking tasks over the link: the emulator runs the scene in a second process, zenoh
on loopback; the env reads each body's pose, the latch and the contact sensor.

Scenarios are built close to their event (`--body-start`): a target drifting 5 cm onto the
platform's hull, a static target a final approach ahead of the probe.
"""

import json
import math
import threading
import time

import gymnasium as gym
import numpy as np
import pytest
from link_support import SHARED_MACHINE_TIMING, shared_machine_link_file

from baselines.commands import cli
from baselines.policies.scripted import ScriptedPolicy
from ff_gym.geometry import wrap_angle
from ff_gym.params import ParameterError
from ff_gym.tasks.docking import PROBE_OVERRIDES, TARGET_NAME, docking_platform
from hardware.deploy import DeploySpec, run_deploy
from hardware.emulator import emulator_process, free_port
from hardware.env import HardwareFloatingPlatformEnv, SafetyStopError
from hardware.link import messages
from hardware.link.config import DEFAULT_LINK_FILE, load_link_config
from hardware.link.rmw_zenoh import RosLink
from hardware.link.session import topic_roles
from hardware.link.transport import Attachment
from hardware.logs.mcap_log import read_messages

START = (0.0, 0.0, 0.0)
SEED = 3
# A target 5 cm above the platform's rim, drifting onto it at 1 cm/s: its hull meets the
# platform's at (0, 0.35), far from its receptacle (on its -x face).
ONTO_THE_HULL = (0.0, 0.65, 0.0, 0.0, -0.01, 0.0)
# A static target whose receptacle (on its -x face, 0.25 m from its centre) is 0.25 m
# ahead of REACSA's probe (its rim at +x): just beyond the docking stack's standoff.
AHEAD_OF_THE_PROBE = (0.85, 0.0, 0.0, 0.0, 0.0, 0.0)
ALL_OPEN = np.array([0.0] + [1.0] * 8, dtype=np.float32)  # the pairs cancel: no net push
IDLE = np.array([0.0] + [-1.0] * 8, dtype=np.float32)


def old_link_file(directory):
    """The shipped link TOML without its [scene] tables: a lab's file from before them."""
    text = DEFAULT_LINK_FILE.read_text()
    head, _, rest = text.partition("[scene]")
    _, _, tail = rest.partition("[qos]")
    path = directory / "old_link.toml"
    path.write_text(f"{head}[qos]{tail}")
    return path


def dock_env(port, overrides=None):
    """The hardware env made as a user makes it, on the dock task with the probe its
    simulated id gives REACSA, a client of the emulator on `port`."""
    return gym.make(
        "hardware:FloatingPlatformHardware-v0",
        task="dock",
        platform_overrides=PROBE_OVERRIDES,
        connect_port=port,
        link_overrides={**SHARED_MACHINE_TIMING, **(overrides or {})},
    )


def test_an_old_link_config_loads_unchanged_and_a_bad_scene_is_one_line(tmp_path):
    old, shipped = load_link_config(old_link_file(tmp_path)), load_link_config()
    assert old.scene.bodies == {} and old.scene.latch is None and old.scene.contact is None
    assert (old.link, old.topics, old.qos, old.safety) == (
        shipped.link,
        shipped.topics,
        shipped.qos,
        shipped.safety,
    )
    assert [row[0] for row in topic_roles(old)] == [
        row[0] for row in topic_roles(shipped) if not row[0].startswith("scene.")
    ]
    assert {row[0]: row[2] for row in topic_roles(shipped)}["scene.bodies.target"] == ("mocap",)
    with pytest.raises(ParameterError, match=r"^scene\.bodies\.target: 'relative' is not"):
        load_link_config(overrides={"scene.bodies.target": "relative"})


def test_the_bodies_pose_is_the_seeded_draw_and_checked_as_the_platforms(tmp_path):
    """The emulator draws the target as the simulated plant does for the same seed and
    start; its pose reaches the env as ``measured_bodies`` with the pose's checks."""
    simulated = gym.make("FloatingPlatformDock-v0")
    _, info = simulated.reset(seed=SEED, options={"start_state": START})
    drawn = np.array(info["bodies"][TARGET_NAME])
    port = free_port()
    with emulator_process(port, START, task="dock", seed=SEED):
        config = load_link_config().on_loopback_port(port)
        observer = RosLink(config)
        env = dock_env(port)
        try:
            started = time.monotonic()
            env.reset(options={"start_state": START})
            intruder = observer.publisher(
                config.scene.bodies[TARGET_NAME], messages.POSE_TYPE, reliable=True
            )
            latch = observer.publisher(config.scene.latch, messages.ESTOP_TYPE, reliable=True)
            far = (1.9, -1.9)  # never seen in measured_bodies

            def pose(stamp_ns, x=far[0]):
                message = messages.pose_stamped(*far, 1.0, stamp_ns)
                message.pose.position.x = x  # the constructor refuses NaN; a sender may not
                return observer.codec.encode(messages.POSE_TYPE, message)

            now = time.time_ns()
            intruder.publish_bytes(pose(now, x=math.nan))
            intruder.publish_bytes(pose(now + 10**8))  # 0.1 s ahead of the sender's clock
            intruder.publish_bytes(pose(now - 2 * 10**8))  # behind the newest
            closed = observer.codec.encode(messages.ESTOP_TYPE, messages.flag(True))
            latch.publish_bytes(closed, attachment=Attachment(1, now + 10**8, latch.gid))
            fresh, seen = [], []
            for _ in range(50):
                *_, terminated, _, info = env.step(IDLE)
                assert not terminated, info.get("safety_stop")
                seen.append(info["measured_bodies"][TARGET_NAME])
                fresh.append(info["measured_bodies_fresh"][TARGET_NAME])
                assert info["dockings"] == [] and info["contacts"] == []
            elapsed_s = time.monotonic() - started + 2.0  # and the emulator's own start
        finally:
            env.close()
            observer.close()
    scene = info["link"]["scene"]
    target = scene[f"bodies.{TARGET_NAME}"]
    assert target["dropped_non_finite"] == 1 and target["dropped_future_stamp"] == 1
    # the pose behind the newest is dropped (old, or unverified where the sender's clock is
    # not yet vouched for); under load the emulator's own late poses may join it there
    assert target["dropped_old_stamp"] + target["dropped_unverified_stamp"] >= 1
    assert scene["latch"]["dropped_future_stamp"] == 1  # the Bool's stamp: its attachment's
    assert scene["latch"]["accepted"] > 40 and scene["contact"]["accepted"] > 40
    assert 20 < sum(fresh) <= 50  # a pose a step, give or take the shared machine
    seen = np.array(seen)
    assert np.all(np.hypot(*(seen[:, :2] - far).T) > 1.0)
    # where the sim's draw put it, moved by at most its drift since then (and the noise)
    drift_m = math.hypot(*drawn[3:5]) * elapsed_s + 0.01
    assert np.all(np.hypot(*(seen[:, :2] - drawn[:2]).T) < drift_m)
    assert np.all(np.abs(wrap_angle(seen[:, 2] - drawn[2])) < abs(drawn[5]) * elapsed_s + 0.01)


def test_a_body_without_poses_or_topics_keeps_a_docking_episode_from_starting(tmp_path):
    port = free_port()
    with emulator_process(port, START, task="dock", body_start=AHEAD_OF_THE_PROBE):
        ghost = {"scene.bodies": {TARGET_NAME: "/ff_gym/mocap/ghost/pose"}}
        env = HardwareFloatingPlatformEnv(
            task="dock",
            platform=docking_platform(),
            connect_port=port,
            link_overrides=ghost,
            data_timeout_s=0.5,
        )
        try:
            with pytest.raises(SafetyStopError, match=r"nothing received on .*ghost/pose"):
                env.reset(options={"start_state": START})
        finally:
            env.close()
        old_file = old_link_file(tmp_path)
        old = HardwareFloatingPlatformEnv(
            task="dock", platform=docking_platform(), link_config=old_file, connect_port=port
        )
        try:
            with pytest.raises(ValueError, match=r"needs the link config's \[scene\] table"):
                old.reset(options={"start_state": START})
        finally:
            old.close()
        goal = HardwareFloatingPlatformEnv(
            link_config=old_file, connect_port=port, link_overrides=SHARED_MACHINE_TIMING
        )
        try:  # the goal task on the old file: the platform alone, as before
            goal.reset(options={"start_state": START, "goal_state": (0.3, 0.0, 0.0)})
            for _ in range(10):
                *_, terminated, _, info = goal.step(IDLE)
                assert not terminated, info.get("safety_stop")
            assert "measured_bodies" not in info and info["link"]["scene"] == {}
        finally:
            goal.close()


def test_a_body_pose_that_stops_coming_ends_the_episode():
    """The target's pose from a sender of the test's, which falls silent after the reset:
    the episode ends on the platform pose's staleness bound."""
    port = free_port()
    topic = "/ff_gym/test/target/pose"
    with emulator_process(port, START, task="dock", body_start=AHEAD_OF_THE_PROBE):
        sender = RosLink(load_link_config().on_loopback_port(port))
        publisher = sender.publisher(topic, messages.POSE_TYPE, reliable=True)
        silent = threading.Event()

        def send():
            while not silent.wait(0.01):
                publisher.publish(messages.pose_stamped(0.85, 0.0, 0.0, time.time_ns()))

        thread = threading.Thread(target=send, daemon=True)
        thread.start()
        env = dock_env(port, {"scene.bodies": {TARGET_NAME: topic}})
        try:
            env.reset(options={"start_state": START})
            silent.set()
            steps, terminated = 0, False
            while not terminated and steps < 100:
                *_, terminated, _, info = env.step(IDLE)
                steps += 1
        finally:
            silent.set()
            thread.join()
            env.close()
            sender.close()
    assert info["safety_stop"].startswith("stale_scene") and topic in info["safety_stop"]
    bound_s = env.unwrapped.plant.pose_age_bound_s
    assert bound_s / 0.01 - 5 <= steps <= bound_s / 0.01 + 10  # at its bound, give or take


def test_a_contact_away_from_the_ports_is_a_safety_stop_with_the_valves_closed(tmp_path, capsys):
    spec = DeploySpec(
        target="emulator",
        policy="scripted",
        platform=docking_platform(),
        start=START,
        goal=START,
        out=tmp_path,
        config=shared_machine_link_file(tmp_path),
        task="dock",
        body_start=ONTO_THE_HULL,
        max_seconds=15.0,
    )
    every_valve_open = [ALL_OPEN] * 1500  # the whole time limit: what the stop must close
    summary, status = run_deploy(spec, lambda env: ScriptedPolicy(env, every_valve_open))
    assert status == 1 and summary["end_reason"] == "safety_stop"
    assert summary["safety_stop"].startswith("contact: a hull touched a body away from the docking")
    assert summary["docking"]["failure"].startswith("contact away from the ports")
    assert 1.0 < summary["simulated_s"] < 10.0  # the drift's 5 cm, not the time limit
    topics, scene = load_link_config().topics, load_link_config().scene
    logged = list(read_messages(summary["mcap_log"]))
    codec = messages.default_codec()
    contact = [codec.decode(m.typename, m.data).data for m in logged if m.topic == scene.contact]
    assert contact[0] is False and contact[-1] is True

    def valves(topic):
        return [
            (m.log_time_ns, codec.decode(m.typename, m.data).open)
            for m in logged
            if m.topic == topic
        ]

    touched_ns = next(
        m.log_time_ns
        for m in logged
        if m.topic == scene.contact and codec.decode(m.typename, m.data).data
    )
    assert any(all(state) for _, state in valves(topics.valve_state))  # the driver opened them
    sent = valves(topics.valve_command)
    assert any(all(command) for time_ns, command in sent if time_ns < touched_ns)
    assert not any(sent[-1][1]) and sent[-1][0] > touched_ns  # closed after the contact
    assert any(m.topic == scene.bodies[TARGET_NAME] for m in logged)
    # the log replays with the scene's channels beside the platform's
    cli.main(["replay", summary["mcap_log"], "--out", str(tmp_path / "replay")])
    replay = json.loads(capsys.readouterr().out)
    assert replay["valve_source"] == "valve_state" and replay["duration_s"] > 1.0


@pytest.mark.slow  # a real-time deploy of up to 35 s: outside the default suite's budget
def test_the_reference_stack_captures_the_target_on_the_emulator_and_holds_the_stack(
    tmp_path, capsys
):
    """``ff-gym deploy --task dock --policy reference``: the final approach from the
    standoff (its length at the stack's closing speeds; no replan, whose solve in the
    control step would outlast the loop's bounds) ends in the latch, and the stack's hold
    succeeds judged on the env's estimate of the latched stack."""
    timing = shared_machine_link_file(tmp_path)
    start = ("--start", *map(str, START))
    scene = ("--task", "dock", "--body-start", *map(str, AHEAD_OF_THE_PROBE), "--seed", "1")
    argv = ("--config", str(timing), *start, *scene, "--max-seconds", "35", "--out", str(tmp_path))
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["deploy", *argv])
    output = capsys.readouterr()
    assert exit_info.value.code == 0, output.err
    assert "scene:" in output.err  # the checklist names the scene's topics
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["end_reason"] == "success"
    capture = summary["docking"]["capture"]
    assert summary["docking"]["captured"] and summary["docking"]["failure"] is None
    assert 0.0 < capture["time_s"] < 25.0 and capture["receptacle"] == TARGET_NAME
    assert summary["time_to_success_s"] >= capture["time_s"] + 10.0  # the hold's 10 s
    scene = load_link_config().scene
    logged = list(read_messages(summary["mcap_log"]))
    codec = messages.default_codec()
    latch = [codec.decode(m.typename, m.data).data for m in logged if m.topic == scene.latch]
    assert latch[0] is False and latch[-1] is True
    assert sum(m.topic == scene.bodies[TARGET_NAME] for m in logged) > 100
