"""Least privilege per topic: the router lets each topic be published and read only by the
roles hardware/link/config.py's TOPIC_ROLES names (the e-stop's publishers the lab's
``estop_roles``), and nothing to an identity of no role (hardware/link/session.py).

The emulator runs in its own process as the TLS router (the router's TEST identity) with
the access control. One client session per TEST identity (controller, mocap, platform,
monitor, and the intruder: an identity of the CA with no role) subscribes to every topic
and publishes on every topic; each sample heard is traced to its publisher by its GID
(the emulator's own session's samples count as "router"). One exchange serves every test
of a topic and a role. Multicast scouting is off everywhere.
"""

import time

import numpy as np
import pytest
from link_support import SHARED_MACHINE_TIMING, START

from hardware.emulator import emulator_process, free_port
from hardware.env import HardwareFloatingPlatformEnv
from hardware.link import messages
from hardware.link.config import ROLES, TOPIC_ROLES, load_link_config
from hardware.link.rmw_zenoh import RosLink
from hardware.link.session import access_control, access_table, topic_roles
from hardware.logs.mcap_log import read_messages

IDENTITIES = (*ROLES, "intruder")
IDLE = np.array([0.0] + [-1.0] * 8, dtype=np.float32)
TYPES = messages.TOPIC_TYPES


def _message(field, now):
    """A harmless message of topic `field` (closed valves, zero torque, e-stop pressed)."""
    return {
        "pose": lambda: messages.pose_stamped(0.15, 0.1, 0.0, now),
        "wheel_state": lambda: messages.joint_state(0.0, 0.0, now),
        "imu": lambda: messages.imu(0.0, (0.0, 0.0), now),
        "valve_command": lambda: messages.valve_command([False] * 8, now),
        "valve_state": lambda: messages.valve_command([False] * 8, now),
        "wheel_torque": lambda: messages.wheel_torque_command(0.0, now),
        "heartbeat": lambda: messages.heartbeat(1, 0, now),
        "estop": lambda: messages.estop(True),
        "rearm": lambda: messages.estop(True),
    }[field]()


def exchange(link_file_of, port):
    """Every identity publishes on every topic while every identity listens: {(field,
    listener): the identities heard}, a listener's own samples left out."""
    topics = load_link_config().topics
    links = {
        i: RosLink(load_link_config(link_file_of(i)).on_loopback_port(port)) for i in IDENTITIES
    }
    heard = {(field, i): set() for field in TYPES for i in IDENTITIES}
    gids = {}
    try:
        for listener, link in links.items():
            for field, typename in TYPES.items():

                def on_sample(received, field=field, listener=listener):
                    speaker = gids.get(received.attachment.gid, "router")
                    if speaker != listener:
                        heard[field, listener].add(speaker)

                link.subscribe(getattr(topics, field), typename, on_sample)
        publishers = []
        for speaker, link in links.items():
            for field, typename in TYPES.items():
                publisher = link.publisher(getattr(topics, field), typename, True)
                gids[publisher.gid] = speaker
                publishers.append((field, publisher))
        time.sleep(0.5)  # the declarations reach the router and back
        for _ in range(5):
            for field, publisher in publishers:
                publisher.publish(_message(field, time.time_ns()))
            time.sleep(0.02)
        time.sleep(0.3)
    finally:
        for link in links.values():
            link.close()
    return heard


@pytest.fixture(scope="module")
def heard(certs):
    """The exchange through the emulator with the lab's shipped rules."""
    port = free_port()
    with emulator_process(port, START, config=certs / "test-link-router.toml"):
        return exchange(lambda identity: certs / f"test-link-{identity}.toml", port)


ROWS = {
    field: (publishers, readers)
    for field, _, publishers, readers in topic_roles(load_link_config())
}


@pytest.mark.parametrize("identity", IDENTITIES)
@pytest.mark.parametrize("field", TYPES)
def test_a_topic_is_published_only_by_its_roles(heard, field, identity):
    publishers, readers = ROWS[field]
    for reader in set(readers) - {identity}:  # a session hears itself without the router
        assert (identity in heard[field, reader]) == (identity in publishers), (field, reader)


@pytest.mark.parametrize("identity", IDENTITIES)
@pytest.mark.parametrize("field", TYPES)
def test_a_topic_is_read_only_by_its_roles(heard, field, identity):
    publishers, readers = ROWS[field]
    if identity in readers:
        assert set(publishers) - {identity} <= heard[field, identity]
    else:  # nothing at all, the emulator's own samples included
        assert heard[field, identity] == set()


def test_the_platform_side_topics_come_from_the_emulator_and_the_platform_only(heard):
    """The emulator (the router's own session) publishes the pose, wheel state and valve
    state, which its readers hear beside the platform's and the mocap's identities."""
    assert heard["valve_state", "controller"] == {"router", "platform"}
    assert heard["wheel_state", "monitor"] == {"router", "platform"}
    assert heard["pose", "controller"] == {"router", "mocap"}


def test_the_estop_press_is_allowed_to_the_roles_a_lab_chooses(certs, tmp_path):
    text = (certs / "test-link-router.toml").read_text()
    chosen = 'estop_roles = ["controller"]'
    text = text.replace('estop_roles = ["controller", "platform", "monitor"]', chosen)
    assert chosen in text
    router = tmp_path / "router.toml"
    router.write_text(text.replace('"test-', f'"{certs}/test-'))
    port = free_port()
    with emulator_process(port, START, config=router):
        chosen_heard = exchange(lambda identity: certs / f"test-link-{identity}.toml", port)
    assert chosen_heard["estop", "platform"] == {"controller"}
    assert chosen_heard["estop", "monitor"] == {"controller"}


def test_every_topic_has_its_roles_and_the_table_shows_them():
    assert set(TOPIC_ROLES) == set(vars(load_link_config().topics))
    table = access_table()
    for field, topic, publishers, readers in topic_roles(load_link_config()):
        row = next(line for line in table.splitlines() if f"`{topic}`" in line)
        assert ", ".join(publishers) in row and ", ".join(readers) in row, field


def test_a_spoofed_valve_state_does_not_land_in_the_flight_log(certs, tmp_path):
    """The drill: identities other than the platform's publish an all-open valve state while
    the env (the controller) runs idle and logs what the driver reports; the log holds the
    emulator's closed valves only."""
    topics = load_link_config().topics
    port = free_port()
    log = tmp_path / "run.mcap"
    with emulator_process(port, START, config=certs / "test-link-router.toml"):
        spoofers = [
            RosLink(load_link_config(certs / f"test-link-{i}.toml").on_loopback_port(port))
            for i in ("controller", "mocap", "monitor", "intruder")
        ]
        env = HardwareFloatingPlatformEnv(
            link_config=certs / "test-link-controller.toml",
            link_overrides=SHARED_MACHINE_TIMING,
            connect_port=port,
            log_path=log,
        )
        try:
            env.reset()
            spoofed = [
                s.publisher(topics.valve_state, messages.VALVE_COMMAND_TYPE, True) for s in spoofers
            ]
            time.sleep(0.3)
            for _ in range(30):
                for publisher in spoofed:
                    publisher.publish(messages.valve_command([True] * 8, time.time_ns()))
                env.step(IDLE)
        finally:
            env.close()
            for spoofer in spoofers:
                spoofer.close()
    codec = messages.default_codec()
    states = [
        codec.decode(m.typename, m.data)
        for m in read_messages(log)
        if m.topic == topics.valve_state
    ]
    assert len(states) > 10 and not any(any(state.open) for state in states)


def test_a_role_without_names_gets_no_subject_and_no_policy():
    # zenoh refuses a subject with no common names: a lab without a monitor names none.
    config = load_link_config(overrides={"link.security.monitor_names": []})
    rules = access_control(config)
    assert "monitor" not in {subject["id"] for subject in rules["subjects"]}
    assert "monitor" not in {policy["id"] for policy in rules["policies"]}
    assert all(subject["cert_common_names"] for subject in rules["subjects"])
