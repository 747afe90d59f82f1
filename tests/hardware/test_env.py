"""The hardware env against the platform emulator: two real processes, zenoh on loopback.

The emulator (`hardware.emulator`) runs in its own process as the zenoh router on a free
port of 127.0.0.1, as the lab's rmw_zenoh router would; the env and the test's own
observer connect to it as clients. Multicast scouting is off everywhere.
"""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from link_support import (
    SHARED_MACHINE_TIMING,
    START,
    Watcher,
    check_a_lost_platform_ends_the_episode_within_100_ms,
)
from mcap.reader import make_reader

from baselines.policies.reference import ReferencePolicy
from ff_gym.sensors import Sensors
from ff_gym.simulated_plant import SimulatedPlant
from hardware.env import HardwareFloatingPlatformEnv, SafetyStopError
from hardware.link import messages
from hardware.link.config import load_link_config
from hardware.link.rmw_zenoh import RosLink, encode_attachment
from hardware.link.transport import Attachment
from hardware.logs.mcap_log import read_messages
from hardware.plant import LinkPlant

GOAL = (0.0, 0.0, 0.0)
ENV_PROCESS = Path(__file__).parents[1] / "support" / "hardware_env_process.py"
IDLE = np.array([0.0] + [-1.0] * 8, dtype=np.float32)


@pytest.mark.parametrize("follower", ["tvlqr", "mpc"])
def test_reference_policy_drives_the_emulator_to_the_goal(emulator, tmp_path, follower):
    """Either follower drives the platform to the goal through the link (the loop's timing
    under the lab's bounds is measured by benchmarks/realtime_loop.py)."""
    env = HardwareFloatingPlatformEnv(
        connect_port=emulator[0],
        log_path=tmp_path / "run.mcap",
        link_overrides=SHARED_MACHINE_TIMING,
    )
    try:
        observation, info = env.reset(options={"start_state": START, "goal_state": GOAL})
        assert set(info) >= {"state", "valves_open", "valve_open_time_s", "loop", "link"}
        policy = ReferencePolicy(env, follower=follower)
        policy.reset(observation)
        assert policy.trajectory.duration_s < 10.0
        for _ in range(1500):
            observation, _, terminated, truncated, info = env.step(policy(observation))
            if terminated or truncated:
                break
        assert info["safety_stop"] is None, info["safety_stop"]
        assert info["is_success"] and info["position_error_m"] < 0.05
        assert info["link"]["pose"]["accepted"] > 300
        assert env.observation_space.contains(observation)
    finally:
        env.close()
    topics = {m.topic for m in read_messages(tmp_path / "run.mcap")}
    config = load_link_config().topics
    assert {config.pose, config.valve_command, config.wheel_torque, "/ff_gym/loop_timing"} <= topics


def test_registered_for_gym_make_with_the_simulated_spaces(emulator):
    import gymnasium as gym

    env = gym.make("hardware:FloatingPlatformHardware-v0", connect_port=emulator[0])
    simulated = gym.make("FloatingPlatform-v0")
    try:
        assert env.observation_space == simulated.observation_space
        assert env.action_space == simulated.action_space
        # The platform behind the link: no simulation built, the parent's reset and step.
        base = env.unwrapped
        assert isinstance(base.plant, LinkPlant) and base.heightmap is None
        assert not any(isinstance(v, (SimulatedPlant, Sensors)) for v in vars(base.plant).values())
        assert "reset" not in vars(HardwareFloatingPlatformEnv)
        assert "step" not in vars(HardwareFloatingPlatformEnv)
        _, reset_info = env.reset()
        simulated.reset(seed=0)
        simulated_info = simulated.step(IDLE)[4]
        hardware_info = env.step(IDLE)[4]
        assert set(simulated_info) <= set(reset_info) and set(simulated_info) <= set(hardware_info)
        for key, value in simulated_info.items():
            assert np.shape(hardware_info[key]) == np.shape(value), key
    finally:
        env.close()
        simulated.close()


def test_killing_the_emulator_ends_the_episode_within_100_ms(emulator):
    port, process = emulator
    check_a_lost_platform_ends_the_episode_within_100_ms(process, connect_port=port)


def _env_process(port, log=None, *arguments):
    command = [sys.executable, str(ENV_PROCESS), "--port", str(port)]
    if log is not None:
        command += ["--log", str(log)]
    command += list(arguments)
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "stepping"
    return process


def test_sigkill_of_the_env_closes_the_emulator_valves_within_400_ms(emulator, observer):
    topics = load_link_config().topics
    valve_state = Watcher(observer, topics.valve_state, messages.VALVE_COMMAND_TYPE)
    process = _env_process(emulator[0])
    try:
        assert valve_state.wait_for(lambda m: all(m.open), timeout_s=2.0) is not None
        os.kill(process.pid, signal.SIGKILL)
        killed = time.monotonic()
        process.wait(timeout=5)
        valve_state.samples.clear()
        closed_at = valve_state.wait_for(lambda m: not any(m.open), timeout_s=2.0)
        assert closed_at is not None and closed_at - killed < 0.4
    finally:
        if process.poll() is None:
            process.kill()


def test_sigterm_of_the_env_sends_all_closed_and_completes_its_log(emulator, observer, tmp_path):
    topics = load_link_config().topics
    commands = Watcher(observer, topics.valve_command, messages.VALVE_COMMAND_TYPE)
    log = tmp_path / "env.mcap"
    process = _env_process(emulator[0], log)
    assert commands.wait_for(lambda m: all(m.open), timeout_s=2.0) is not None
    time.sleep(0.3)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=10)
    assert process.returncode == 128 + signal.SIGTERM
    assert "Traceback" not in stderr, stderr  # nothing raised while closing, or after
    time.sleep(0.1)
    assert not any(commands.samples[-1][1].open), "the last valve command was not all-closed"
    with log.open("rb") as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None and summary.statistics.message_count > 30
    logged = [m for m in read_messages(log) if m.topic == topics.valve_command]
    last = messages.default_codec().decode(messages.VALVE_COMMAND_TYPE, logged[-1].data)
    assert not any(last.open)
    # One timebase: every channel's log times span the same 50 ms-wide window of the run.
    spans = {}
    for message in read_messages(log):
        first, last_ns = spans.get(message.topic, (message.log_time_ns, message.log_time_ns))
        spans[message.topic] = (min(first, message.log_time_ns), max(last_ns, message.log_time_ns))
    assert {topics.pose, topics.valve_command, "/ff_gym/loop_timing"} <= set(spans)
    for channel in (topics.pose, "/ff_gym/loop_timing"):
        assert abs(spans[channel][1] - spans[topics.valve_command][1]) < 50_000_000, channel
    timing = [json.loads(m.data) for m in read_messages(log) if m.topic == "/ff_gym/loop_timing"]
    assert timing[-1]["clock_steps"] == 0 and abs(timing[-1]["clock_offset_s"]) < 0.05


def test_a_script_that_never_closes_the_env_exits_with_valves_closed_and_log_complete(
    emulator, observer, tmp_path
):
    """zenoh's callback threads end only with their session, and Python joins threads before
    `atexit`: the env's close must run before that join (hardware/at_exit.py), or the script
    hangs at its end with its closing command never sent."""
    topics = load_link_config().topics
    commands = Watcher(observer, topics.valve_command, messages.VALVE_COMMAND_TYPE)
    log = tmp_path / "env.mcap"
    process = _env_process(emulator[0], log, "--steps", "50")
    try:
        assert process.stdout.readline().strip() == "leaving"
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, process.stderr.read()
    assert any(all(m.open) for _, m in commands.samples)
    assert commands.wait_for(lambda m: not any(m.open), timeout_s=1.0) is not None
    logged = [m for m in read_messages(log) if m.topic == topics.valve_command]
    last = messages.default_codec().decode(messages.VALVE_COMMAND_TYPE, logged[-1].data)
    assert len(logged) >= 5 and not any(last.open)


def test_malformed_and_stale_input_is_counted_dropped_and_never_observed(emulator, observer):
    port, process = emulator
    topics = load_link_config().topics
    codec = observer.codec
    env = HardwareFloatingPlatformEnv(connect_port=port)
    try:
        env.reset()
        intruder = observer.publisher(topics.pose, messages.POSE_TYPE, reliable=True)
        far = 1.9  # a pose far from the platform: it must never show up

        def pose(stamp_ns, x=far):
            message = messages.pose_stamped(far, far, 1.0, stamp_ns)
            message.pose.position.x = x  # the constructor refuses NaN; a faulty sender does not
            return codec.encode(messages.POSE_TYPE, message)

        now = time.time_ns()
        intruder.publish_bytes(pose(now)[:-9])  # truncated CDR
        intruder.publish_bytes(pose(now), attachment=Attachment(1, now, b"short"))
        wrong_hash = observer.session.declare_publisher(
            observer.key_expression(topics.pose, messages.POSE_TYPE, "RIHS01_" + "0" * 64)
        )
        wrong_hash.put(pose(now), attachment=encode_attachment(Attachment(1, now, bytes(16))))
        intruder.publish_bytes(pose(now, x=math.nan))  # NaN pose
        intruder.publish_bytes(pose(now + 10**8))  # 0.1 s ahead of the sender's clock
        intruder.publish_bytes(pose(now - 10**9))  # a second behind: nothing can vouch for it
        old = now - 2 * 10**8  # 0.2 s old: behind the emulator's newest pose
        intruder.publish_bytes(pose(old), attachment=Attachment(7, now, intruder.gid))
        intruder.publish_bytes(pose(old), attachment=Attachment(7, now, intruder.gid))  # duplicate
        intruder.publish_bytes(pose(old), attachment=Attachment(6, now, intruder.gid))  # reordered
        seen = []
        for _ in range(40):
            observation, *_, info = env.step(IDLE)
            seen.append(observation[:2])
        dropped = info["link"]["pose"]
        for reason in (
            "malformed_cdr",
            "bad_attachment",
            "wrong_type_hash",
            "non_finite",
            "future_stamp",
            "unverified_stamp",
            "duplicate",
            "reordered",
            "old_stamp",
        ):
            assert dropped[f"dropped_{reason}"] >= 1, reason
        # Nothing of the intruder's reached the observation (all at x = y = 1.9 m).
        assert np.all(np.isfinite(seen)) and np.max(np.abs(np.array(seen))) < 1.0
        # A stall of the pose stream (the emulator stopped) trips the staleness bound.
        process.send_signal(signal.SIGSTOP)
        try:
            for _ in range(30):
                *_, terminated, _, info = env.step(IDLE)
                if terminated:
                    break
            assert terminated and info["safety_stop"].startswith("stale_measurement")
        finally:
            process.send_signal(signal.SIGCONT)
    finally:
        env.close()


def test_reset_refuses_a_platform_away_from_the_start_and_dry_run_never_opens(emulator, observer):
    topics = load_link_config().topics
    commands = Watcher(observer, topics.valve_command, messages.VALVE_COMMAND_TYPE)
    env = HardwareFloatingPlatformEnv(connect_port=emulator[0], dry_run=True)
    try:
        with pytest.raises(SafetyStopError, match="not at the start"):
            env.reset(options={"start_state": (1.0, 1.0, 0.0)})
        with pytest.raises(ValueError, match=r"unknown reset option .floor.; known: .*reference"):
            env.reset(options={"floor": "flat"})
        env.reset(options={"start_state": START})
        open_all = np.ones(9, dtype=np.float32)
        for _ in range(30):
            *_, info = env.step(open_all)
        assert not info["valves_open"].any() and info["dry_run"]
        assert commands.samples and not any(any(m.open) for _, m in commands.samples)
    finally:
        env.close()


@pytest.mark.parametrize(
    ("overrides", "action", "reason"),
    [
        (
            {"safety.propellant_budget_valve_s": 0.5},
            np.ones(9, dtype=np.float32),
            "propellant_budget",
        ),
        ({"safety.stopping_distance_m": 2.1}, IDLE, "geofence"),
        ({"safety.max_speed_m_s": 1e-4}, IDLE, "speed_limit"),
    ],
)
def test_safety_bounds_end_the_episode_with_valves_closed(emulator, overrides, action, reason):
    env = HardwareFloatingPlatformEnv(connect_port=emulator[0], link_overrides=overrides)
    try:
        env.reset()
        for _ in range(200):
            *_, terminated, _, info = env.step(action)
            if terminated:
                break
        assert terminated and info["safety_stop"].startswith(reason)
        assert not info["valves_open"].any()
        with pytest.raises(RuntimeError, match="reset"):
            env.step(action)
    finally:
        env.close()


def test_the_estop_closes_at_once_and_latches_until_the_operator_rearms(emulator, observer):
    topics = load_link_config().topics
    valve_state = Watcher(observer, topics.valve_state, messages.VALVE_COMMAND_TYPE)
    estop = observer.publisher(topics.estop, messages.ESTOP_TYPE, reliable=True)
    rearm = observer.publisher(topics.rearm, messages.ESTOP_TYPE, reliable=True)
    process = _env_process(emulator[0])
    try:
        assert valve_state.wait_for(lambda m: all(m.open), timeout_s=2.0) is not None
        estop.publish(messages.estop(True))
        pressed = time.monotonic()
        valve_state.samples.clear()
        closed_at = valve_state.wait_for(lambda m: not any(m.open), timeout_s=1.0)
        assert closed_at is not None and closed_at - pressed < 0.015  # within a step
        # A network "false" and the controller's re-arm do not clear it; commands still ask open.
        estop.publish(messages.estop(False))
        rearm.publish(messages.estop(True))
        time.sleep(0.5)
        # every valve state after the close (those before it arrived between the clear and it)
        assert not any(any(m.open) for at, m in valve_state.samples if at > closed_at)
        emulator[1].send_signal(signal.SIGUSR1)  # the operator's re-arm at the driver
        valve_state.samples.clear()
        assert valve_state.wait_for(lambda m: all(m.open), timeout_s=1.0) is not None
    finally:
        process.kill()
        process.wait()


def test_an_exception_inside_step_closes_the_valves(emulator, observer, monkeypatch):
    topics = load_link_config().topics
    commands = Watcher(observer, topics.valve_command, messages.VALVE_COMMAND_TYPE)
    env = HardwareFloatingPlatformEnv(connect_port=emulator[0])
    try:
        env.reset()
        open_all = np.ones(9, dtype=np.float32)
        env.step(open_all)
        assert commands.wait_for(lambda m: all(m.open), timeout_s=1.0) is not None

        def broken(*args, **kwargs):
            raise ZeroDivisionError("a bug in the loop")

        monkeypatch.setattr(env.estimator, "step", broken)
        with pytest.raises(ZeroDivisionError):
            env.step(open_all)
        time.sleep(0.2)
        assert not any(commands.samples[-1][1].open)
    finally:
        env.close()


def test_an_unknown_transport_is_refused_in_one_line():
    from hardware.link.transport import LinkError

    config = load_link_config(overrides={"link.transport": "dds"})
    with pytest.raises(LinkError, match=r"link.transport 'dds' is not one of \['zenoh'\]"):
        HardwareFloatingPlatformEnv(link_config=config)


def test_overrides_of_an_already_loaded_link_config_are_refused_not_ignored():
    with pytest.raises(ValueError, match="link_overrides apply to a link TOML"):
        HardwareFloatingPlatformEnv(
            link_config=load_link_config(), link_overrides=SHARED_MACHINE_TIMING
        )


def test_a_stop_latches_until_the_next_reset(emulator, observer):
    """After `stop` (a signal, a safety stop) no step reopens a valve or drives the wheel."""
    topics = load_link_config().topics
    commands = Watcher(observer, topics.valve_command, messages.VALVE_COMMAND_TYPE)
    torques = Watcher(observer, topics.wheel_torque, messages.WHEEL_TORQUE_TYPE)
    env = HardwareFloatingPlatformEnv(connect_port=emulator[0])
    try:
        env.reset(options={"start_state": START})
        open_all = np.ones(9, dtype=np.float32)
        env.step(open_all)
        assert commands.wait_for(lambda m: all(m.open), timeout_s=1.0) is not None
        env.stop()
        for _ in range(15):
            env.step(open_all)
        time.sleep(0.1)
        assert not any(commands.last().open) and torques.last().torque_nm == 0.0
        env.reset(options={"start_state": START})
        env.step(open_all)
        assert commands.wait_for(lambda m: all(m.open), timeout_s=1.0) is not None
    finally:
        env.close()


def test_a_stalled_controller_ends_its_episode_with_the_valves_closed(emulator, observer):
    """SIGSTOP of the env for 1 s: the driver's deadman closes and latches the valves; on
    resuming, the env sends no stale action, ends the episode (loop overrun) and the valves
    stay closed until its next reset re-arms the driver."""
    topics = load_link_config().topics
    valve_state = Watcher(observer, topics.valve_state, messages.VALVE_COMMAND_TYPE)
    process = _env_process(emulator[0], None, "--once")
    try:
        assert valve_state.wait_for(lambda m: all(m.open), timeout_s=2.0) is not None
        process.send_signal(signal.SIGSTOP)
        stalled = time.monotonic()
        time.sleep(1.0)
        process.send_signal(signal.SIGCONT)
        line = process.stdout.readline().strip()
        # The step the stall interrupted ends it: woken late, or on the stale pose it reads.
        assert line.startswith(("terminated: loop_overrun", "terminated: stale_meas")), line
        process.wait(timeout=10)  # --once: it closes the link and exits, no new episode
        time.sleep(0.3)
        ended = time.monotonic()
        with valve_state._lock:
            during = [m for t, m in valve_state.samples if stalled + 0.45 < t < ended]
        assert len(during) > 50 and not any(any(m.open) for m in during)
    finally:
        process.kill()
        process.wait()


def test_the_emulator_joins_no_router_unless_told():
    result = subprocess.run(
        [sys.executable, "-m", "hardware.emulator"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2
    assert "--listen-port" in result.stderr and "--join-lab-router" in result.stderr


def test_a_subscription_keeps_sequence_state_for_a_bounded_number_of_publishers(emulator, observer):
    from hardware.link.rmw_zenoh import MAX_PUBLISHERS

    topic = "/ff_gym/test/many_publishers"
    subscriber = RosLink(load_link_config().on_loopback_port(emulator[0]))
    try:
        received = []
        stats = subscriber.subscribe(topic, messages.ESTOP_TYPE, received.append)
        publisher = observer.publisher(topic, messages.ESTOP_TYPE, reliable=True)
        data = observer.codec.encode(messages.ESTOP_TYPE, messages.estop(False))
        now = time.time_ns()
        for gid in range(20_000):  # 20,000 publisher ids, one sample each
            publisher.publish_bytes(data, attachment=Attachment(1, now, gid.to_bytes(16, "big")))
        deadline, seen = time.monotonic() + 20.0, -1
        while stats.accepted != seen and time.monotonic() < deadline:  # until delivery stops
            seen = stats.accepted
            time.sleep(0.5)
        # A burst this dense may lose a few samples on a loaded machine; the bound is the point.
        assert stats.accepted > 10 * MAX_PUBLISHERS and stats.publishers == MAX_PUBLISHERS
    finally:
        subscriber.close()


@pytest.mark.parametrize("step_s", [-1.0, 1.0])
def test_a_step_of_the_env_clock_neither_blinds_nor_stops_a_healthy_run(emulator, observer, step_s):
    """The env's wall clock steps by 1 s mid-run (its stamps and arrival times with it):
    staleness is on the monotonic clock, and the stamp clocks re-anchor, so the run goes
    on, the driver keeps the valves open, and the step is reported."""
    topics = load_link_config().topics
    valve_state = Watcher(observer, topics.valve_state, messages.VALVE_COMMAND_TYPE)
    process = _env_process(emulator[0], None, "--clock-step-s", str(step_s))
    stepping = time.monotonic()
    try:
        time.sleep(2.5)  # the step comes 0.5 s in
        assert process.poll() is None
        stopped = time.monotonic()
        process.send_signal(signal.SIGTERM)
        output, _ = process.communicate(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    assert "terminated" not in output, output
    pose = json.loads(output.strip().splitlines()[-1])
    assert pose["clock_steps"] == 1
    assert pose["last_clock_step_s"] == pytest.approx(step_s, abs=0.05)  # arrivals moved
    with valve_state._lock:
        states = [m.open for t, m in valve_state.samples if stepping + 0.2 < t < stopped]
    assert len(states) > 150
    closed = sum(1 for s in states if not all(s))
    assert closed <= 10, closed  # a slot at most, while the step confirms


def test_an_all_closed_command_closes_the_valves_within_15_ms_of_receipt(emulator, observer):
    topics = load_link_config().topics
    valve_state = Watcher(observer, topics.valve_state, messages.VALVE_COMMAND_TYPE)
    commands = observer.publisher(topics.valve_command, messages.VALVE_COMMAND_TYPE, True)
    delays = []
    for _ in range(5):
        commands.publish(messages.valve_command([True] * 8, time.time_ns()))
        assert valve_state.wait_for(lambda m: all(m.open), timeout_s=1.0) is not None
        time.sleep(0.12)  # mid-slot or past it: closing never waits
        valve_state.samples.clear()
        commands.publish(messages.valve_command([False] * 8, time.time_ns()))
        sent = time.monotonic()
        closed_at = valve_state.wait_for(lambda m: not any(m.open), timeout_s=1.0)
        delays.append(closed_at - sent)
        time.sleep(0.12)
    assert max(delays) < 0.015, delays
