"""The link's security: mutual TLS and the router's access control (hardware/link/session.py),
and the TEST certificates (hardware/link/certificates.py).

The emulator runs in its own process as the zenoh router on ``tls/127.0.0.1:PORT`` with the
motion capture's TEST identity and a link config whose ``[link.security]`` is on, so it
applies the access control a lab's router would; the test's clients connect with TEST
identities (controller, mocap, intruder) made by `make_test_certificates`. Multicast
scouting is off everywhere.
"""

import json
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID
from link_support import (
    SHARED_MACHINE_TIMING,
    START,
    Watcher,
    check_a_lost_platform_ends_the_episode_within_100_ms,
)

from baselines.commands import cli
from ff_gym.params import ParameterError
from hardware.emulator import emulator_process, free_port
from hardware.env import HardwareFloatingPlatformEnv
from hardware.link import messages
from hardware.link.certificates import (
    IDENTITIES,
    LINK_FILE_IDENTITIES,
    README_FILE,
    ROUTER_FILE,
    common_name,
    make_test_certificates,
)
from hardware.link.config import load_link_config
from hardware.link.identity import CertificateError
from hardware.link.rmw_zenoh import RosLink, zenoh_config
from hardware.link.session import tls_options, zenoh_options
from hardware.link.transport import LinkError

OPEN_ALL = np.ones(9, dtype=np.float32)


@pytest.fixture
def link_files(certs):
    """The link TOMLs with security on, one per identity, beside the certificates."""
    return {identity: certs / f"test-link-{identity}.toml" for identity in LINK_FILE_IDENTITIES}


@pytest.fixture
def secure_emulator(link_files):
    """The emulator as the TLS router with access control (the router identity); its port."""
    port = free_port()
    with emulator_process(port, START, config=link_files["router"]):
        yield port


def link_as(link_files, identity, port):
    """A RosLink client of the emulator's router with `identity`'s TEST certificate."""
    return RosLink(load_link_config(link_files[identity]).on_loopback_port(port))


def test_security_is_off_by_default_and_its_options_when_on(link_files, certs):
    default = load_link_config()
    assert not default.link.security.enabled
    assert set(zenoh_options(default.on_loopback_port(7447))) == {
        "mode",
        "connect/endpoints",
        "listen/endpoints",
        "scouting/multicast/enabled",
    }
    secure = load_link_config(link_files["controller"])
    security = secure.link.security
    assert security.certificate == str(certs / "test-controller.pem")  # beside the TOML
    assert secure.link.connect == ("tls/127.0.0.1:7447",)
    port = free_port()
    client = secure.on_loopback_port(port)
    router = secure.on_loopback_port(port, listen=True)
    assert client.link.connect == (f"tls/127.0.0.1:{port}",)
    assert router.link.listen == client.link.connect
    client_options, router_options = zenoh_options(client), zenoh_options(router)
    assert client_options["transport/link/protocols"] == ["tls"]
    tls = client_options["transport/link/tls"]
    assert tls["enable_mtls"] and tls["verify_name_on_connect"]
    assert tls["connect_certificate"] == security.certificate
    pin = client_options["access_control"]  # a client talks to the router's identity only
    assert pin["default_permission"] == "deny"
    assert pin["subjects"] == [{"id": "router", "cert_common_names": ["ff-gym-router"]}]
    rules = {rule["id"]: rule for rule in router_options["access_control"]["rules"]}
    assert router_options["access_control"]["default_permission"] == "deny"
    assert "0/ff_gym/valves/command/*/*" in rules["controller_publishes"]["key_exprs"]
    # the platform's pose and the docking target's ([scene.bodies]) are the mocap's
    assert rules["mocap_publishes"]["key_exprs"] == [
        "0/ff_gym/mocap/pose/*/*",
        "0/ff_gym/mocap/target/pose/*/*",
    ]
    assert rules["platform_publishes"]["key_exprs"] == [
        "0/ff_gym/wheel/state/*/*",
        "0/ff_gym/imu/*/*",
        "0/ff_gym/valves/state/*/*",
        "0/ff_gym/estop/*/*",
        "0/ff_gym/docking/latch/*/*",
        "0/ff_gym/docking/contact/*/*",
    ]
    assert "monitor_publishes" in rules and "mocap_subscribes" not in rules
    assert {rule["permission"] for rule in rules.values()} == {"allow"}
    zenoh.open(zenoh_config(router)).close()  # zenoh accepts every key, and the rules


def test_security_refuses_plain_endpoints_unprotected_commands_and_missing_files(link_files):
    path = link_files["controller"]
    with pytest.raises(ParameterError, match="not a tls/ endpoint"):
        load_link_config(path, {"link.connect": ["tcp/127.0.0.1:7447"]})
    with pytest.raises(ParameterError, match="estop_roles: 'operator' is not one of"):
        load_link_config(path, {"link.security.estop_roles": ["controller", "operator"]})
    with pytest.raises(ParameterError, match="private_key: give a PEM file"):
        load_link_config(path, {"link.security.private_key": ""})
    missing = load_link_config(path, {"link.security.certificate": "nowhere.pem"})
    with pytest.raises(ParameterError, match="certificate: no file"):
        zenoh_config(missing)


def test_make_test_certs_writes_a_test_ca_and_one_identity_each(tmp_path):
    cli.main(["make-test-certs", str(tmp_path), "--host", "10.0.0.2", "--days", "5"])
    ca = x509.load_pem_x509_certificate((tmp_path / "test-ca.pem").read_bytes())
    assert "TEST" in ca.subject.rfc4514_string()
    assert not list(tmp_path.glob("test-ca*.key"))  # the CA's key is not kept
    for identity in IDENTITIES:
        certificate = x509.load_pem_x509_certificate(
            (tmp_path / f"test-{identity}.pem").read_bytes()
        )
        certificate.verify_directly_issued_by(ca)
        names = certificate.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)
        assert names[0].value == common_name(identity)
        usage = certificate.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        if identity == "router":  # the one server certificate, for the router's hosts
            alt = certificate.extensions.get_extension_for_class(x509.SubjectAlternativeName)
            assert {str(ip) for ip in alt.value.get_values_for_type(x509.IPAddress)} == {
                "127.0.0.1",
                "10.0.0.2",
            }
            assert ExtendedKeyUsageOID.SERVER_AUTH in usage
        else:  # a client's only: no names a client checks, no server usage
            with pytest.raises(x509.ExtensionNotFound):
                certificate.extensions.get_extension_for_class(x509.SubjectAlternativeName)
            assert list(usage) == [ExtendedKeyUsageOID.CLIENT_AUTH]
        key_mode = stat.S_IMODE((tmp_path / f"test-{identity}.key").stat().st_mode)
        assert key_mode == 0o600
    assert "TEST CERTIFICATES" in (tmp_path / README_FILE).read_text()
    router_text = (tmp_path / ROUTER_FILE).read_text()
    router = json.loads("".join(ln for ln in router_text.splitlines() if not ln.startswith("//")))
    assert router["transport"]["link"]["tls"]["listen_certificate"].endswith("test-router.pem")
    assert router["access_control"]["enabled"] and router["listen"]["endpoints"]
    for identity in LINK_FILE_IDENTITIES:
        link = load_link_config(tmp_path / f"test-link-{identity}.toml").link
        assert link.security.enabled and link.connect == ("tls/127.0.0.1:7447",)
        assert link.security.private_key == str(tmp_path / f"test-{identity}.key")


def test_a_client_without_a_valid_certificate_cannot_connect(secure_emulator, certs, tmp_path):
    port = secure_emulator
    plain = load_link_config().on_loopback_port(port)  # tcp/, no TLS at all
    with pytest.raises(LinkError):
        RosLink(plain)
    no_certificate = zenoh.Config()  # TLS trusting the lab's CA, but no client certificate
    no_certificate.insert_json5("mode", '"client"')
    no_certificate.insert_json5("connect/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    no_certificate.insert_json5("scouting/multicast/enabled", "false")
    ca_file = certs / "test-ca.pem"
    no_certificate.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(ca_file)))
    with pytest.raises(zenoh.ZError):
        zenoh.open(no_certificate)
    rogue = tmp_path / "rogue"  # the controller's common name, signed by another CA
    make_test_certificates(rogue)
    rogue_file = rogue / "test-link-controller.toml"
    text = rogue_file.read_text().replace('"test-ca.pem"', f'"{ca_file}"')
    rogue_file.write_text(text)  # it trusts the lab's CA, the lab's router does not trust it
    rogue_link = load_link_config(rogue_file).on_loopback_port(port)
    with pytest.raises(CertificateError, match="is not signed by the CA in"):
        RosLink(rogue_link)  # the link's own check refuses it before connecting
    raw = zenoh.Config()  # the same files straight to zenoh: the router refuses the client
    for path, value in (
        ("mode", "client"),
        ("connect/endpoints", [f"tls/127.0.0.1:{port}"]),
        ("scouting/multicast/enabled", False),
        ("transport/link/protocols", ["tls"]),
        ("transport/link/tls", tls_options(rogue_link.link.security)),
    ):
        raw.insert_json5(path, json.dumps(value))
    with pytest.raises(zenoh.ZError):
        zenoh.open(raw)


def test_another_identity_cannot_command_the_valves_nor_rearm(secure_emulator, link_files):
    port = secure_emulator
    topics = load_link_config().topics
    observer = link_as(link_files, "monitor", port)  # reads every topic
    intruder = link_as(link_files, "intruder", port)
    try:
        valve_state = Watcher(observer, topics.valve_state, messages.VALVE_COMMAND_TYPE)
        commands = Watcher(observer, topics.valve_command, messages.VALVE_COMMAND_TYPE)
        command_stats = observer.subscribe(
            topics.valve_command, messages.VALVE_COMMAND_TYPE, lambda _: None
        )
        rearms = Watcher(observer, topics.rearm, messages.ESTOP_TYPE)
        estops = Watcher(observer, topics.estop, messages.ESTOP_TYPE)
        estop = intruder.publisher(topics.estop, messages.ESTOP_TYPE, True)
        valves = intruder.publisher(topics.valve_command, messages.VALVE_COMMAND_TYPE, True)
        rearm = intruder.publisher(topics.rearm, messages.ESTOP_TYPE, True)
        torque = intruder.publisher(topics.wheel_torque, messages.WHEEL_TORQUE_TYPE, True)
        wrong_hash = intruder.key_expression(
            topics.valve_command, messages.VALVE_COMMAND_TYPE, type_hash="RIHS01_" + "0" * 64
        )
        time.sleep(0.3)
        for _ in range(150):  # 1.5 s at 100 Hz
            now = time.time_ns()
            rearm.publish(messages.estop(True))
            sent = valves.publish(messages.valve_command([True] * 8, now))
            intruder.session.put(wrong_hash, sent)
            torque.publish(messages.wheel_torque_command(0.1, now))
            time.sleep(0.01)
        time.sleep(0.2)
        assert len(valve_state.samples) > 100  # the authorized subscriber hears the driver
        assert not any(any(m.open) for _, m in valve_state.samples)
        assert not commands.samples and not rearms.samples
        assert command_stats.accepted == 0 and command_stats.dropped["wrong_type_hash"] == 0
        estop.publish(messages.estop(True))  # an identity of no role may not press it
        assert estops.wait_for(lambda m: m.data, timeout_s=0.5) is None
    finally:
        intruder.close()
        observer.close()


def test_poses_reach_subscribers_only_from_the_mocap_identity(secure_emulator, link_files):
    port = secure_emulator
    topics = load_link_config().topics
    observer = link_as(link_files, "controller", port)
    intruder = link_as(link_files, "intruder", port)
    mocap = link_as(link_files, "mocap", port)
    try:
        poses = Watcher(observer, topics.pose, messages.POSE_TYPE)
        wheel = Watcher(observer, topics.wheel_state, messages.WHEEL_STATE_TYPE)
        spoofed = intruder.publisher(topics.pose, messages.POSE_TYPE, False)
        spoofed_wheel = intruder.publisher(topics.wheel_state, messages.WHEEL_STATE_TYPE, False)
        genuine = mocap.publisher(topics.pose, messages.POSE_TYPE, False)
        time.sleep(0.3)
        for _ in range(50):
            ahead = time.time_ns() + 30_000_000
            spoofed.publish(messages.pose_stamped(1.75, 1.75, 0.0, ahead))
            spoofed_wheel.publish(messages.joint_state(123.0, 0.0, ahead))
            genuine.publish(messages.pose_stamped(-1.25, -1.25, 0.0, time.time_ns()))
            time.sleep(0.01)
        time.sleep(0.2)
        xs = [m.pose.position.x for _, m in poses.samples]
        assert -1.25 in xs  # another mocap-identity publisher is heard
        assert len(xs) > 100 and 1.75 not in xs  # the emulator's poses, no spoofed one
        assert wheel.samples and all(m.velocity[0] != 123.0 for _, m in wheel.samples)
    finally:
        mocap.close()
        intruder.close()
        observer.close()


def test_the_controller_drives_the_platform_and_another_identity_cannot_take_over(
    secure_emulator, link_files
):
    """The controller identity resets and opens the valves; after it stops, another
    identity's re-arm and commands do not open a valve."""
    port = secure_emulator
    topics = load_link_config().topics
    observer = link_as(link_files, "monitor", port)
    intruder = None
    try:
        valve_state = Watcher(observer, topics.valve_state, messages.VALVE_COMMAND_TYPE)
        env = HardwareFloatingPlatformEnv(
            link_config=link_files["controller"],
            link_overrides=SHARED_MACHINE_TIMING,
            connect_port=port,
        )
        try:
            env.reset(options={"start_state": START, "goal_state": (0.0, 0.0, 0.0)})
            for _ in range(30):
                *_, info = env.step(OPEN_ALL)
            assert info["safety_stop"] is None and info["valves_open"].all()
            assert valve_state.wait_for(lambda m: all(m.open), timeout_s=1.0) is not None
        finally:
            env.close()
        intruder = link_as(link_files, "intruder", port)
        valves = intruder.publisher(topics.valve_command, messages.VALVE_COMMAND_TYPE, True)
        rearm = intruder.publisher(topics.rearm, messages.ESTOP_TYPE, True)
        time.sleep(0.5)  # past the deadman
        valve_state.samples.clear()
        for _ in range(100):
            rearm.publish(messages.estop(True))
            valves.publish(messages.valve_command([True] * 8, time.time_ns()))
            time.sleep(0.01)
        assert len(valve_state.samples) > 50
        assert not any(any(m.open) for _, m in valve_state.samples)
    finally:
        if intruder is not None:
            intruder.close()
        observer.close()


def _secure_env_process(port, controller_file, *arguments):
    """tests/support/hardware_env_process.py as the controller identity, over TLS."""
    script = str(Path(__file__).parents[2] / "support" / "hardware_env_process.py")
    command = [sys.executable, script, "--port", str(port), "--config", str(controller_file)]
    process = subprocess.Popen([*command, *arguments], stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "stepping"
    return process


@pytest.mark.parametrize(("signum", "bound_s"), [(signal.SIGKILL, 0.4), (signal.SIGTERM, 0.15)])
def test_with_tls_on_a_killed_or_terminated_controller_still_closes_the_valves(
    secure_emulator, link_files, signum, bound_s
):
    """The fail-safe paths hold over TLS: SIGKILL (the driver's deadman) and SIGTERM (the
    env's all-closed command) close the valves within their bounds."""
    mocap = RosLink(load_link_config(link_files["monitor"]).on_loopback_port(secure_emulator))
    try:
        topics = mocap.config.topics
        valve_state = Watcher(mocap, topics.valve_state, messages.VALVE_COMMAND_TYPE)
        process = _secure_env_process(secure_emulator, link_files["controller"])
        try:
            assert valve_state.wait_for(lambda m: all(m.open), timeout_s=3.0) is not None
            process.send_signal(signum)
            sent = time.monotonic()
            valve_state.samples.clear()
            closed_at = valve_state.wait_for(lambda m: not any(m.open), timeout_s=2.0)
            assert closed_at is not None and closed_at - sent < bound_s
            process.wait(timeout=10)
            assert process.returncode == (-signal.SIGKILL if signum == signal.SIGKILL else 143)
        finally:
            if process.poll() is None:
                process.kill()
    finally:
        mocap.close()


def test_with_tls_on_a_lost_platform_ends_the_episode_within_100_ms(link_files):
    port = free_port()
    with emulator_process(port, START, config=link_files["router"]) as process:
        check_a_lost_platform_ends_the_episode_within_100_ms(
            process, link_config=link_files["controller"], connect_port=port
        )
