"""The link seam: what the hardware plant and the emulator talk through, and the registry of
lab transports.

`hardware.plant.LinkPlant` and `hardware.emulator.PlatformEmulator` need only a `Link`:
typed publishers, subscriptions that deliver decoded `Received` samples and count drops in
a `TopicStats`, the message codec, and ``close``. `open_link` opens the transport that the
link config names (``[link] transport``) from `TRANSPORTS`, which holds import strings, so
that a transport's middleware (zenoh for ``zenoh``) is imported only when it is used.
Another middleware is one more module with a class of `Link`'s shape (built as
``cls(config, codec, on_traffic)``, raising `LinkError` when it cannot open) and one entry
in `TRANSPORTS`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from hardware.link.config import LinkConfig
from hardware.link.messages import MessageCodec

TRANSPORTS: dict[str, str] = {"zenoh": "hardware.link.rmw_zenoh:RosLink"}  # name -> module:class

TrafficHook = Callable[[str, str, bytes, int], None]  # (topic, typename, cdr, time_ns)


class LinkError(RuntimeError):
    """The link cannot be opened or used."""


@dataclass(frozen=True)
class Attachment:
    """A sample's metadata (rmw's message info): the publisher's sequence number, the
    source time stamp (ns) and the publisher's GID."""

    sequence: int
    source_timestamp_ns: int
    gid: bytes


@dataclass(frozen=True)
class Received:
    """A decoded sample: its CDR ``data``, attachment, and the local receive time (ns) on
    the wall clock (``received_ns``, CLOCK_REALTIME, for stamps) and the monotonic one
    (``received_monotonic_ns``, for ages)."""

    message: Any
    attachment: Attachment
    received_ns: int
    data: bytes = b""
    received_monotonic_ns: int = 0


@dataclass
class TopicStats:
    """Counts of one subscription: accepted samples, each reason for a drop, and the
    publishers whose sequence numbers it keeps."""

    accepted: int = 0
    publishers: int = 0
    dropped: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(
            ("wrong_type_hash", "bad_attachment", "malformed_cdr", "duplicate", "reordered"), 0
        )
    )

    def as_dict(self) -> dict[str, int]:
        return {
            "accepted": self.accepted,
            "publishers": self.publishers,
            **{f"dropped_{k}": v for k, v in self.dropped.items()},
        }


class Publisher(Protocol):
    """Sends one topic's messages."""

    def publish(self, message: Any) -> bytes: ...


class Link(Protocol):
    """A lab transport: what `hardware.plant.LinkPlant` and the emulator talk through."""

    codec: MessageCodec

    def publisher(self, topic: str, typename: str, reliable: bool) -> Publisher: ...

    def subscribe(
        self, topic: str, typename: str, callback: Callable[[Received], None]
    ) -> TopicStats: ...

    def close(self) -> None: ...


def open_link(
    config: LinkConfig, codec: MessageCodec | None = None, on_traffic: TrafficHook | None = None
) -> Link:
    """The link of the transport `config` names, open."""
    target = TRANSPORTS.get(config.link.transport)
    if target is None:
        raise LinkError(
            f"link.transport {config.link.transport!r} is not one of {sorted(TRANSPORTS)}"
        )
    module, name = target.split(":")
    transport: Callable[..., Link] = getattr(importlib.import_module(module), name)
    return transport(config, codec, on_traffic)
