"""ROS 2 over zenoh without a ROS install: rmw_zenoh's key expressions and attachments.

A topic ``/ff_gym/mocap/pose`` of type ``geometry_msgs/msg/PoseStamped`` on domain 0 is the
zenoh key expression (rmw_zenoh's convention)::

    0/ff_gym/mocap/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_<sha256 hex>

Payloads are CDR (`hardware.link.messages.MessageCodec`, rosbags). Each sample carries
rmw_zenoh's attachment (`hardware.link.transport.Attachment`): the publisher's sequence
number (int64), the source time stamp (int64, ns) and its 16-byte GID, serialized with
zenoh's ext serializer (`encode_attachment`, as rmw_zenoh 0.2+ writes it; the older keyed
form, with the field names before each value, is read too: `decode_attachment`).

Subscriptions listen on every type hash of their topic and type, so a publisher with
another definition of the type is seen, counted and dropped rather than silently missed.
Per subscription, `TopicStats` counts what arrived and why anything was dropped: a wrong
type hash, a bad attachment, CDR that does not decode, a duplicate or an out-of-order
sequence number (per publisher GID). Content checks (NaN, time stamps) are the receiver's.

`RosLink` is the ``zenoh`` transport of `hardware.link.transport.TRANSPORTS` (the `Link`
seam); its session is opened with the options of `hardware.link.session`.

Not done: rmw_zenoh's liveliness tokens (graph discovery), so ``ros2 topic list`` on the
lab's side does not show these endpoints; ``ros2 topic echo <topic> <type>`` with the type
given receives them (see hardware/README.md).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import zenoh
import zenoh.ext as zenoh_ext

from hardware.at_exit import close_at_exit, forget_at_exit
from hardware.link import identity
from hardware.link.config import LinkConfig
from hardware.link.messages import MessageCodec, MessageError, default_codec
from hardware.link.session import zenoh_options
from hardware.link.transport import Attachment, LinkError, Received, TopicStats, TrafficHook

GID_SIZE = 16  # RMW_GID_STORAGE_SIZE
_KEYED_PREFIX = b"\x0fsequence_number"  # the older attachment form starts with this key
_ATTACHMENT_TYPE = tuple[zenoh_ext.Int64, zenoh_ext.Int64, bytes]
_KEYED_ATTACHMENT_TYPE = tuple[str, zenoh_ext.Int64, str, zenoh_ext.Int64, str, bytes]
MAX_PUBLISHERS = 256  # per subscription: the publishers whose sequence numbers are kept


def encode_attachment(attachment: Attachment) -> zenoh.ZBytes:
    """rmw_zenoh's attachment of a sample (the ext-serialized form of rmw_zenoh 0.2+)."""
    return zenoh_ext.z_serialize(
        (
            zenoh_ext.Int64(attachment.sequence),
            zenoh_ext.Int64(attachment.source_timestamp_ns),
            attachment.gid,
        )
    )


def decode_attachment(data: bytes) -> Attachment:
    """Parse either attachment form; ValueError when it is neither."""
    try:
        if data.startswith(_KEYED_PREFIX):
            keyed = zenoh_ext.z_deserialize(_KEYED_ATTACHMENT_TYPE, zenoh.ZBytes(data))
            names = (keyed[0], keyed[2], keyed[4])
            if names != ("sequence_number", "source_timestamp", "source_gid"):
                raise ValueError(f"unexpected attachment keys {names}")
            sequence, stamp, gid = keyed[1], keyed[3], keyed[5]
        else:
            if len(data) != 8 + 8 + 1 + GID_SIZE:
                raise ValueError(f"attachment of {len(data)} bytes")
            sequence, stamp, gid = zenoh_ext.z_deserialize(_ATTACHMENT_TYPE, zenoh.ZBytes(data))
    except zenoh_ext.ZDeserializeError as error:
        raise ValueError(f"attachment does not deserialize: {error}") from None
    if len(gid) != GID_SIZE:
        raise ValueError(f"GID of {len(gid)} bytes, need {GID_SIZE}")
    return Attachment(int(sequence), int(stamp), bytes(gid))


def zenoh_config(config: LinkConfig) -> zenoh.Config:
    """A `zenoh.Config` of `config`'s link (`hardware.link.session.zenoh_options`): these
    endpoints and scouting, nothing else contacted, and security when it is enabled."""
    options = zenoh.Config()
    for path, value in zenoh_options(config).items():
        options.insert_json5(path, json.dumps(value))
    return options


def session_error(config: LinkConfig, error: str) -> str:
    """One line for a zenoh session that would not open: what failed, on which endpoints,
    and what to do (zenoh's own text without its source paths)."""
    link = config.link
    reason = re.sub(r" at /\S+\.rs:\d+\.?", "", error).strip()
    if "Address already in use" in error:
        return (
            f"cannot listen on {', '.join(link.listen)}: the port is in use (another "
            "emulator or router?); choose another port or stop that process"
        )
    if "Unable to connect" in error:
        return (
            f"no zenoh router reachable at {', '.join(link.connect)}: start the lab's router "
            "(rmw_zenohd) or the emulator, or check [link] connect in the link config"
        )
    return f"cannot open the zenoh session ({link.mode}, {link.listen or link.connect}): {reason}"


def open_session(config: LinkConfig) -> zenoh.Session:
    """A zenoh session of `config`; with security on, a client's only when its router is
    the lab's (`hardware.link.identity`). LinkError with one line when it cannot open."""
    link = config.link
    pinned = link.security.enabled and link.mode == "client"
    try:
        session = zenoh.open(zenoh_config(config))
    except zenoh.ZError as error:
        if pinned and "Unable to connect" in str(error):
            for endpoint in link.connect:
                problem = identity.server_problem(endpoint, link.security)
                if problem is not None:
                    raise LinkError(identity.not_router_line(endpoint, problem)) from None
        raise LinkError(session_error(config, str(error))) from None
    if pinned:
        links = session.info.links()
        problem = identity.router_problem([each.auth_identifier for each in links], link.security)
        if problem is not None:
            session.close()
            raise LinkError(identity.not_router_line(links[0].dst, problem))
    return session


class RosLink:
    """One zenoh session speaking rmw_zenoh's conventions for the configured topics.

    ``on_traffic(topic, typename, cdr_bytes, time_ns)``, if given, sees every message sent
    (the MCAP log hooks in here; a receiver logs what it accepts from ``Received.data``,
    after its own checks). Per subscription, sequence numbers are kept for the
    `MAX_PUBLISHERS` most recent publishers. `close` is idempotent, and no callback runs
    after it.
    """

    def __init__(
        self,
        config: LinkConfig,
        codec: MessageCodec | None = None,
        on_traffic: TrafficHook | None = None,
    ):
        self.config = config
        self.codec = codec or default_codec()
        self.on_traffic = on_traffic
        self.session = open_session(config)
        self._entity_ids = itertools.count(1)
        self._zid = str(self.session.zid())
        self._closed = False
        self._subscribers: list[Any] = []
        close_at_exit(self.close)  # zenoh's callback threads end only when the session does

    def key_expression(self, topic: str, typename: str, type_hash: str | None = None) -> str:
        """rmw_zenoh's key expression of a topic and type (its own hash by default)."""
        name = topic.strip("/")
        dds_type = self.codec.dds_type_name(typename)
        type_hash = type_hash or self.codec.type_hash(typename)
        return f"{self.config.link.domain_id}/{name}/{dds_type}/{type_hash}"

    def publisher(self, topic: str, typename: str, reliable: bool) -> RosPublisher:
        """A publisher of `typename` messages on `topic`."""
        gid = hashlib.sha256(f"{self._zid}/{next(self._entity_ids)}".encode()).digest()[:GID_SIZE]
        reliability = zenoh.Reliability.RELIABLE if reliable else zenoh.Reliability.BEST_EFFORT
        key = self.key_expression(topic, typename)
        publisher = self.session.declare_publisher(key, reliability=reliability)
        return RosPublisher(self, publisher, topic, typename, gid)

    def subscribe(
        self, topic: str, typename: str, callback: Callable[[Received], None]
    ) -> TopicStats:
        """Deliver each good sample of `topic` to `callback` (on zenoh's thread); the
        returned `TopicStats` counts what was accepted and dropped."""
        stats = TopicStats()
        expected_hash = self.codec.type_hash(typename)
        last_sequence: OrderedDict[bytes, int] = OrderedDict()  # bounded, least recent out
        lock = threading.Lock()

        def on_sample(sample: zenoh.Sample) -> None:
            if self._closed:
                return  # zenoh may still deliver while the session closes
            with lock:
                if str(sample.key_expr).rsplit("/", 1)[-1] != expected_hash:
                    stats.dropped["wrong_type_hash"] += 1
                    return
                try:
                    attachment = decode_attachment(
                        sample.attachment.to_bytes() if sample.attachment is not None else b""
                    )
                except ValueError:
                    stats.dropped["bad_attachment"] += 1
                    return
                data = sample.payload.to_bytes()
                try:
                    message = self.codec.decode(typename, data)
                except MessageError:
                    stats.dropped["malformed_cdr"] += 1
                    return
                previous = last_sequence.get(attachment.gid)
                if previous is not None and attachment.sequence <= previous:
                    reason = "duplicate" if attachment.sequence == previous else "reordered"
                    stats.dropped[reason] += 1
                    return
                last_sequence[attachment.gid] = attachment.sequence
                last_sequence.move_to_end(attachment.gid)
                if len(last_sequence) > MAX_PUBLISHERS:
                    last_sequence.popitem(last=False)
                stats.publishers = len(last_sequence)
                stats.accepted += 1
            callback(Received(message, attachment, time.time_ns(), data, time.monotonic_ns()))

        key = self.key_expression(topic, typename, type_hash="*")
        self._subscribers.append(self.session.declare_subscriber(key, on_sample))
        return stats

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        forget_at_exit(self.close)
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self.session.close()


class RosPublisher:
    """Publishes one topic: CDR payload plus rmw_zenoh attachment, sequence from 1."""

    def __init__(self, link: RosLink, publisher: Any, topic: str, typename: str, gid: bytes):
        self._link, self._publisher = link, publisher
        self.topic, self.typename, self.gid = topic, typename, gid
        self._sequence = 0

    def publish(self, message: Any) -> bytes:
        """Encode and send `message`; returns the CDR bytes sent."""
        data = self._link.codec.encode(self.typename, message)
        self.publish_bytes(data)
        return data

    def publish_bytes(self, data: bytes, attachment: Attachment | None = None) -> None:
        """Send raw CDR bytes (the next sequence number unless an attachment is given)."""
        now = time.time_ns()
        if attachment is None:
            self._sequence += 1
            attachment = Attachment(self._sequence, now, self.gid)
        self._publisher.put(data, attachment=encode_attachment(attachment))
        hook = self._link.on_traffic
        if hook is not None:
            hook(self.topic, self.typename, data, now)
