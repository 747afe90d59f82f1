"""Link configuration of the hardware env and the emulator: one TOML file, frozen dataclasses.

The lab's defaults are in ``hardware/config/orbit_lab.toml``; `load_link_config` reads it
(or another file) with dotted-key overrides, e.g. ``{"link.connect": ["tcp/10.0.0.2:7447"]}``.
Plain data, checked when built: what a session makes of it (multicast scouting as the file
says, off by default, only the endpoints it lists and, with ``[link.security]`` on, mutual
TLS and a router's access control) is `hardware.link.session`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ff_gym.params import ParameterError, load_dataclass

DEFAULT_LINK_FILE = Path(__file__).parents[1] / "config" / "orbit_lab.toml"
QOS_CHOICES = ("reliable", "best_effort")
MODES = ("peer", "client", "router")
ROS_DISTRO = (
    "jazzy"  # the rmw_zenoh wire format of `hardware.link.messages` and `hardware.link.rmw_zenoh`
)
CERTIFICATE_FILES = ("ca_certificate", "certificate", "private_key")


# The roles of the router's access control; a role's identities are the certificate common
# names of ``link.security.<role>_names``.
ROLES = ("controller", "mocap", "platform", "monitor")
# Who may publish and who may read each topic of `TopicNames` (its field name): the roles.
# The e-stop's publishers are ``link.security.estop_roles`` (the lab's choice).
TOPIC_ROLES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "pose": (("mocap",), ("controller", "monitor")),
    "wheel_state": (("platform",), ("controller", "monitor")),
    "imu": (("platform",), ("controller", "monitor")),
    "valve_command": (("controller",), ("platform", "monitor")),
    "valve_state": (("platform",), ("controller", "monitor")),
    "wheel_torque": (("controller",), ("platform", "monitor")),
    "heartbeat": (("controller",), ("platform", "monitor")),
    "estop": ((), ("platform", "monitor")),
    "rearm": (("controller",), ("platform", "monitor")),
}
# The same for the topics of a scene (`SceneTopics`: its field name; each body's pose is
# motion capture's, the latch and the contact sensor the platform's).
SCENE_ROLES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "bodies": (("mocap",), ("controller", "monitor")),
    "latch": (("platform",), ("controller", "monitor")),
    "contact": (("platform",), ("controller", "monitor")),
}


@dataclass(frozen=True)
class SecuritySettings:
    """Mutual TLS and the router's access control (see hardware/SECURITY.md).

    On (``enabled``): every endpoint is ``tls/``; this process proves its identity with
    ``certificate`` and ``private_key`` (PEM; the identity is the certificate's common name)
    and trusts only peers whose certificate ``ca_certificate`` signed; a client accepts as
    its router only a server whose certificate's common name is one of ``router_names``
    (and which that CA issued for the endpoint's host). A certificate that expires within
    ``expiry_warning_days`` (days) is warned of when a command starts. A process in router
    mode lets each topic be published and read only by the roles `TOPIC_ROLES` names (the
    e-stop published by ``estop_roles``), a role being the common names of
    ``<role>_names``; an identity of no role may do nothing. Relative paths are relative to
    the link TOML's folder (`load_link_config`).
    """

    enabled: bool
    ca_certificate: str
    certificate: str
    private_key: str
    router_names: tuple[str, ...]
    expiry_warning_days: float
    controller_names: tuple[str, ...]
    mocap_names: tuple[str, ...]
    platform_names: tuple[str, ...]
    monitor_names: tuple[str, ...]
    estop_roles: tuple[str, ...]

    def names(self, role: str) -> tuple[str, ...]:
        """The certificate common names of `role` (one of `ROLES`)."""
        return getattr(self, f"{role}_names")

    def __post_init__(self) -> None:
        for name in ("router_names", *(f"{role}_names" for role in ROLES)):
            if not all(getattr(self, name)):
                raise ParameterError(f"{name}: common names must not be empty strings")
        for role in self.estop_roles:
            if role not in ROLES:
                raise ParameterError(f"estop_roles: {role!r} is not one of {ROLES}")
        if not (math.isfinite(self.expiry_warning_days) and self.expiry_warning_days >= 0):
            raise ParameterError(
                f"expiry_warning_days: must be finite and >= 0, got {self.expiry_warning_days}"
            )
        if not self.enabled:
            return
        for name in CERTIFICATE_FILES:
            if not getattr(self, name):
                raise ParameterError(f"{name}: give a PEM file when security is enabled")
        if not self.router_names:
            raise ParameterError("router_names: give at least one common name")


@dataclass(frozen=True)
class LinkSettings:
    """Which transport (`hardware.link.transport.TRANSPORTS`), and where and how it reaches the
    lab's ROS 2 graph."""

    transport: str
    domain_id: int
    ros_distro: str
    mode: str
    connect: tuple[str, ...]
    listen: tuple[str, ...]
    multicast_scouting: bool
    node_name: str
    security: SecuritySettings

    def __post_init__(self) -> None:
        if self.ros_distro != ROS_DISTRO:
            raise ParameterError(
                f"ros_distro: the link speaks {ROS_DISTRO!r} (its type hashes and key "
                f"expressions), got {self.ros_distro!r}"
            )
        if not 0 <= self.domain_id <= 232:
            raise ParameterError(f"domain_id: must be in [0, 232], got {self.domain_id}")
        if self.mode not in MODES:
            raise ParameterError(f"mode: must be one of {MODES}, got {self.mode!r}")
        if not (self.connect or self.listen):
            raise ParameterError("connect: give at least one endpoint to connect or listen on")
        for endpoint in (*self.connect, *self.listen):
            if "/" not in endpoint:
                raise ParameterError(f"connect: {endpoint!r} is not an endpoint like tcp/host:port")
            port = endpoint.rsplit(":", 1)[-1]
            if not (port.isdigit() and 1 <= int(port) <= 65535):
                raise ParameterError(f"connect: {endpoint!r} needs a port in 1..65535")
            if self.security.enabled and not endpoint.startswith("tls/"):
                raise ParameterError(
                    f"connect: {endpoint!r} is not a tls/ endpoint, and security is enabled"
                )


@dataclass(frozen=True)
class TopicNames:
    """ROS 2 topic names (absolute, e.g. ``/ff_gym/mocap/pose``)."""

    pose: str
    wheel_state: str
    imu: str
    valve_command: str
    valve_state: str
    wheel_torque: str
    heartbeat: str
    estop: str
    rearm: str

    def __post_init__(self) -> None:
        for name, topic in vars(self).items():
            check_topic(name, topic)


def check_topic(name: str, topic: str) -> None:
    """ParameterError naming the key `name` unless `topic` is an absolute ROS 2 topic name."""
    if not (topic.startswith("/") and len(topic) > 1 and " " not in topic):
        raise ParameterError(f"{name}: {topic!r} is not an absolute ROS 2 topic name")


@dataclass(frozen=True)
class SceneTopics:
    """The ``[scene]`` table: the other bodies on the floor and the docking signals, read
    only on a task with other bodies (the docking tasks; see hardware/README.md).

    ``bodies``: each body's pose topic by its name (the name the task gives it, e.g.
    ``target``; ``geometry_msgs/msg/PoseStamped`` from motion capture, as the platform's
    ``topics.pose``). ``latch``: ``std_msgs/msg/Bool``, the docking mechanism's latch, true
    once the probe is latched in a receptacle. ``contact``: ``std_msgs/msg/Bool``, true
    when a hull touches another body away from the docking ports (a bumper). Both at the
    physics rate, stamped by the rmw attachment's source time stamp. Empty or None: not
    on this lab's wire (a task with other bodies then refuses to start)."""

    bodies: dict[str, str] = field(default_factory=dict)
    latch: str | None = None
    contact: str | None = None

    def __post_init__(self) -> None:
        for name, topic in self.bodies.items():
            if not name.isidentifier():
                raise ParameterError(f"bodies.{name}: a body's name must be an identifier")
            check_topic(f"bodies.{name}", topic)
        for name in ("latch", "contact"):
            if getattr(self, name) is not None:
                check_topic(name, getattr(self, name))


@dataclass(frozen=True)
class QosSettings:
    """Reliability of commands and of measurements."""

    commands: str
    measurements: str

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if value not in QOS_CHOICES:
                raise ParameterError(f"{name}: must be one of {QOS_CHOICES}, got {value!r}")


@dataclass(frozen=True)
class SafetySettings:
    """Bounds the hardware env and the emulator enforce (SI units); ``max_pose_gap_s``:
    with an IMU, how long the pose may be missing (`hardware.plant.pose_age_bound_s`)."""

    deadman_s: float
    max_measurement_age_s: float
    max_pose_gap_s: float
    max_future_stamp_s: float
    max_speed_m_s: float
    stopping_distance_m: float
    propellant_budget_valve_s: float
    start_tolerance_m: float
    start_tolerance_rad: float
    wheel_spin_up_tolerance_rad_s: float
    max_command_age_s: float
    max_loop_overrun_s: float

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"{name}: must be finite and > 0, got {value}")


@dataclass(frozen=True)
class LinkConfig:
    """A link TOML: ``[link]``, ``[topics]``, ``[qos]``, ``[safety]`` and the optional
    ``[scene]`` (a file without it has no scene on its wire)."""

    link: LinkSettings
    topics: TopicNames
    qos: QosSettings
    safety: SafetySettings
    scene: SceneTopics = SceneTopics()

    def on_loopback_port(self, port: int, listen: bool = False) -> LinkConfig:
        """This config on ``127.0.0.1:port`` (``tls/`` with security on, else ``tcp/``): the
        router listening there (as the emulator is, standing in for the lab's rmw_zenoh
        router), or a client of it."""
        scheme = "tls" if self.link.security.enabled else "tcp"
        endpoint = (f"{scheme}/127.0.0.1:{port}",)
        link = replace(
            self.link,
            mode="router" if listen else "client",
            connect=() if listen else endpoint,
            listen=endpoint if listen else (),
            multicast_scouting=False,
        )
        return replace(self, link=link)


def load_link_config(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> LinkConfig:
    """Read a link TOML file (default: the lab's) and apply dotted-key overrides; the
    security section's relative paths are taken relative to the file's folder."""
    path = Path(path) if path is not None else DEFAULT_LINK_FILE
    config = load_dataclass(LinkConfig, path, overrides, "link config file")
    security = config.link.security
    files = {
        name: str(path.parent / Path(getattr(security, name)).expanduser())
        for name in CERTIFICATE_FILES
        if getattr(security, name)
    }
    return replace(config, link=replace(config.link, security=replace(security, **files)))
