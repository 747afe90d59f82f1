"""Link configuration of the hardware env and the emulator: one TOML file, frozen dataclasses.

The lab's defaults are in ``hardware/config/orbit_lab.toml``; `load_link_config` reads it
(or another file) with dotted-key overrides, e.g. ``{"link.connect": ["tcp/10.0.0.2:7447"]}``.
Every zenoh session is opened from `LinkSettings.zenoh_config`: multicast scouting as the
file says (off by default) and only the endpoints it lists.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ff_gym.params import ParameterError, load_dataclass

DEFAULT_LINK_FILE = Path(__file__).parent / "config" / "orbit_lab.toml"
QOS_CHOICES = ("reliable", "best_effort")
MODES = ("peer", "client", "router")


@dataclass(frozen=True)
class LinkSettings:
    """Which transport (`hardware.link.TRANSPORTS`), and where and how it reaches the
    lab's ROS 2 graph."""

    transport: str
    domain_id: int
    ros_distro: str
    mode: str
    connect: tuple[str, ...]
    listen: tuple[str, ...]
    multicast_scouting: bool
    node_name: str

    def __post_init__(self) -> None:
        if not 0 <= self.domain_id <= 232:
            raise ParameterError(f"domain_id: must be in [0, 232], got {self.domain_id}")
        if self.mode not in MODES:
            raise ParameterError(f"mode: must be one of {MODES}, got {self.mode!r}")
        if not (self.connect or self.listen):
            raise ParameterError("connect: give at least one endpoint to connect or listen on")
        for endpoint in (*self.connect, *self.listen):
            if "/" not in endpoint:
                raise ParameterError(f"connect: {endpoint!r} is not an endpoint like tcp/host:port")

    def zenoh_config(self) -> Any:
        """A `zenoh.Config` with these endpoints and scouting (nothing else is contacted)."""
        import zenoh

        config = zenoh.Config()
        config.insert_json5("mode", json.dumps(self.mode))
        config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        config.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        config.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        return config


@dataclass(frozen=True)
class TopicNames:
    """ROS 2 topic names (absolute, e.g. ``/ff_gym/mocap/pose``)."""

    pose: str
    wheel_state: str
    valve_command: str
    valve_state: str
    wheel_torque: str
    heartbeat: str
    estop: str

    def __post_init__(self) -> None:
        for name, topic in vars(self).items():
            if not (topic.startswith("/") and len(topic) > 1 and " " not in topic):
                raise ParameterError(f"{name}: {topic!r} is not an absolute ROS 2 topic name")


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
    """Bounds the hardware env and the emulator enforce (SI units)."""

    deadman_s: float
    max_measurement_age_s: float
    max_future_stamp_s: float
    max_speed_m_s: float
    stopping_distance_m: float
    propellant_budget_valve_s: float
    start_tolerance_m: float
    start_tolerance_rad: float
    wheel_spin_up_tolerance_rad_s: float

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"{name}: must be finite and > 0, got {value}")


@dataclass(frozen=True)
class LinkConfig:
    link: LinkSettings
    topics: TopicNames
    qos: QosSettings
    safety: SafetySettings

    def on_loopback_port(self, port: int, listen: bool = False) -> LinkConfig:
        """This config on ``tcp/127.0.0.1:port``: the router listening there (as the
        emulator is, standing in for the lab's rmw_zenoh router), or a client of it."""
        endpoint = (f"tcp/127.0.0.1:{port}",)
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
    """Read a link TOML file (default: the lab's) and apply dotted-key overrides."""
    path = Path(path) if path is not None else DEFAULT_LINK_FILE
    return load_dataclass(LinkConfig, path, overrides, "link config file")
