"""Flight log: every ROS 2 message in and out, and the loop timing, in one MCAP file.

The file opens in Foxglove: profile "ros2", one "ros2msg" schema per message
type (name like ``geometry_msgs/msg/PoseStamped``, data the concatenated definition text) and
one "cdr" channel per topic. The log is generic: callers pass serialized CDR bytes and the
definition text. Loop timing goes to ``/ff_gym/loop_timing`` as JSON (see `TIMING_SCHEMA`),
which Foxglove plots as it is (it parses JSON numbers as doubles, so it shows the ns fields
to about 0.3 us; Python readers get them exact). Chunks are zstd-compressed and indexed.

Threads. Callers (the control loop, zenoh callback threads) only put operations on a queue,
under a short re-entrant lock; one writer thread owns the mcap Writer and the file. The queue
is unbounded: the writer thread spends about 15 us per message, far less than the platform's
message rates allow for.

Crash safety. The open chunk ends, and the file is flushed to the OS, when the chunk passes
``chunk_size_bytes`` (uncompressed) or ``flush_interval_s`` after its first record, whichever
comes first; flushed bytes are fsynced within ``fsync_interval_s``. A crashed process loses
at most the open chunk (at most ``flush_interval_s`` of messages) plus what is still queued
(normally nothing); a power loss up to ``fsync_interval_s`` more. `read_messages`
reads such a file, which has no summary or footer, up to its last complete chunk.

Shutdown. `close` ends the last chunk and writes the summary (statistics, chunk and message
indexes) and footer; a closed file is complete. The owner closes the log on SIGTERM like
this: its handler raises an exception in the main thread, and the owner calls `close` in a
``finally`` (after closing the valves). The exception can interrupt a `write` only before or
after its message is queued, so that message is logged whole or not at all, never torn.
Calling `close` from the handler itself is also safe (the lock is re-entrant and guards a
queue put only). `close` also runs at interpreter exit for a log its owner did not close.
"""

from __future__ import annotations

import json
import math
import os
import queue
import struct
import threading
import time
from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path
from typing import NamedTuple

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from hardware.at_exit import close_at_exit, forget_at_exit

if not hasattr(Writer, "flush"):  # ends the open chunk on demand; mcap 1.6 has it
    raise ImportError("hardware.logs.mcap_log needs an mcap whose Writer has flush()")

TIMING_TOPIC = "/ff_gym/loop_timing"
TIMING_SCHEMA_NAME = "ff_gym/LoopTiming"
TIMING_SCHEMA = {
    "title": TIMING_SCHEMA_NAME,
    "description": "One control-loop step. Times in ns share the log clock of all messages.",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "description": "control step index"},
        "deadline_ns": {"type": "integer", "description": "when the step was due, ns"},
        "wake_ns": {
            "type": "integer",
            "description": "when the loop woke for the step, ns; the message's log time",
        },
        "jitter_s": {
            "type": ["number", "null"],
            "description": "wake lateness as the loop measured it (wake - deadline), s",
        },
        "overrun": {
            "type": "boolean",
            "description": "the loop flagged the step as overrun (work not done in its period)",
        },
        "measurement_age_s": {
            "type": ["number", "null"],
            "description": "age of the newest measurement at wake, s; null if there is none",
        },
        "clock_offset_s": {
            "type": ["number", "null"],
            "description": "the motion capture's stamps against this clock (arrival - stamp "
            "of the fastest recent pose), s; null before any",
        },
        "clock_steps": {
            "type": ["integer", "null"],
            "description": "steps of that offset seen so far (a clock set on either side)",
        },
    },
    "required": ["step", "deadline_ns", "wake_ns", "jitter_s", "overrun", "measurement_age_s"],
}
_TIMING_SCHEMA_DATA = json.dumps(TIMING_SCHEMA).encode()

_CLOSE = object()  # queue sentinel: finish the file and stop the writer thread


class McapLogError(RuntimeError):
    """The log is closed, or its writer thread failed (the failure is the chained cause)."""


class LoggedMessage(NamedTuple):
    """One message read back from a log."""

    topic: str
    typename: str  # the schema name, e.g. geometry_msgs/msg/PoseStamped
    log_time_ns: int
    data: bytes  # CDR for ROS 2 channels, UTF-8 JSON for the timing channel


class McapLog:
    """Writes ROS 2 (CDR) messages and loop timing to a new MCAP file; thread-safe.

    ``chunk_size_bytes`` (uncompressed) and ``flush_interval_s`` bound the open chunk, which is
    what a crash loses; ``fsync_interval_s`` bounds what a power loss loses. The defaults
    (64 KiB, 0.5 s, 2 s) keep chunks small enough that a crash costs half a second of log and
    large enough to compress well. An existing file is replaced only with ``overwrite=True``.
    Usable as a context manager, which closes the log.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        chunk_size_bytes: int = 64 * 1024,
        flush_interval_s: float = 0.5,
        *,
        fsync_interval_s: float = 2.0,
        overwrite: bool = False,
    ) -> None:
        if chunk_size_bytes <= 0:
            raise ValueError(f"chunk_size_bytes must be positive, got {chunk_size_bytes}")
        for name, value in (
            ("flush_interval_s", flush_interval_s),
            ("fsync_interval_s", fsync_interval_s),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and positive, got {value}")
        self.path = Path(path)
        try:  # the writer thread closes the file
            self._file = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115
        except FileExistsError:
            raise FileExistsError(
                f"{self.path} exists; pass overwrite=True to replace it"
            ) from None
        self._writer = Writer(
            self._file, chunk_size=chunk_size_bytes, compression=CompressionType.ZSTD
        )
        self._writer.start(profile="ros2", library="ff-gym")
        self._file.flush()
        self._flush_interval_s = flush_interval_s
        self._fsync_interval_s = fsync_interval_s
        self._lock = threading.RLock()
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._schemas: dict[str, tuple[str, bytes, int]] = {}  # name -> (encoding, data, id)
        self._channels: dict[str, tuple[str, int]] = {}  # topic -> (schema name, channel id)
        self._closed = False
        self._discarding = False  # `discard`: the writer drops what is queued
        self._error: BaseException | None = None
        self._thread = threading.Thread(
            target=self._run, name=f"McapLog {self.path.name}", daemon=True
        )
        self._thread.start()
        close_at_exit(self.close)

    def add_channel(self, topic: str, typename: str, schema_text: str) -> int:
        """Channel id of `topic` carrying `typename` (``pkg/msg/Type``) in CDR.

        `schema_text` is the ros2msg definition: the type's text, then one
        ``====...`` line and ``MSG: pkg/Type`` block per nested type. A type is registered once;
        the same topic with the same type returns the same id. Raises ValueError for a topic
        already logged with another type, or a type already registered with another text.
        """
        return self._channel(topic, typename, "ros2msg", schema_text.encode(), "cdr")

    def write(
        self,
        channel_id: int,
        cdr_bytes: bytes | bytearray | memoryview,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Queues one message (bytes copied). Times in ns on the log clock, e.g.
        `time.time_ns()`; publish time defaults to log time. Raises McapLogError once closed."""
        publish_time_ns = log_time_ns if publish_time_ns is None else publish_time_ns
        if log_time_ns < 0 or publish_time_ns < 0:
            raise ValueError(f"times must be >= 0 ns, got {log_time_ns}, {publish_time_ns}")
        if not 0 <= sequence < 2**32:
            raise ValueError(f"sequence must fit in uint32, got {sequence}")
        data = bytes(cdr_bytes)
        with self._lock:
            self._check_open()
            if not 0 < channel_id <= len(self._channels):
                raise ValueError(f"unknown channel id {channel_id}")
            self._queue.put(
                partial(
                    self._writer.add_message,
                    channel_id,
                    log_time_ns,
                    data,
                    publish_time_ns,
                    sequence,
                )
            )

    def write_timing(
        self,
        step: int,
        deadline_ns: int,
        wake_ns: int,
        jitter_s: float | None,
        overrun: bool,
        measurement_age_s: float | None,
        clock_offset_s: float | None = None,
        clock_steps: int | None = None,
    ) -> None:
        """Logs one loop step on `TIMING_TOPIC` at log time `wake_ns` (fields: `TIMING_SCHEMA`).

        `deadline_ns` and `wake_ns` are on the log clock; None or a non-finite float is
        written as null.
        """
        channel_id = self._channel(
            TIMING_TOPIC, TIMING_SCHEMA_NAME, "jsonschema", _TIMING_SCHEMA_DATA, "json"
        )
        record = {
            "step": int(step),
            "deadline_ns": int(deadline_ns),
            "wake_ns": int(wake_ns),
            "jitter_s": _finite_or_none(jitter_s),
            "overrun": bool(overrun),
            "measurement_age_s": _finite_or_none(measurement_age_s),
            "clock_offset_s": _finite_or_none(clock_offset_s),
            "clock_steps": clock_steps,
        }
        self.write(channel_id, json.dumps(record).encode(), int(wake_ns))

    def flush(self, timeout_s: float = 5.0) -> None:
        """Blocks until every message written before the call is in a finished chunk, flushed
        and fsynced. Raises TimeoutError after `timeout_s`, McapLogError once closed."""
        done = threading.Event()
        with self._lock:
            self._check_open()
            self._queue.put(done)
        if not done.wait(timeout_s):
            self._check_open()
            raise TimeoutError(f"{self.path}: flush took longer than {timeout_s} s")

    def discard(self, timeout_s: float = 5.0) -> None:
        """Stops at once for a file about to be deleted: what is queued is dropped and the
        file closed unfinished (a run's partial file, on an interrupt). After `close`, as
        `close`."""
        with self._lock:
            if not self._closed:
                self._discarding = True
        self.close(timeout_s)

    def close(self, timeout_s: float = 5.0) -> None:
        """Finishes the file (last chunk, summary, footer) and waits up to `timeout_s` for it.

        Idempotent; safe from a signal handler. Raises TimeoutError if the writer thread is
        still busy after `timeout_s` (a later call waits again), McapLogError if it failed.
        """
        with self._lock:
            if not self._closed:
                self._closed = True
                self._queue.put(_CLOSE)
        forget_at_exit(self.close)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise TimeoutError(f"{self.path}: not finished within {timeout_s} s")
        if self._error is not None:
            raise McapLogError(f"{self.path}: writing failed") from self._error

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _channel(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
    ) -> int:
        """Channel id of `topic`, registering its schema and channel on first use.

        The writer numbers schemas and channels 1, 2, ... in registration order; registering
        only here, in queue order, lets the caller know an id before the writer thread has
        registered it (the thread checks that the numbers agree).
        """
        with self._lock:
            self._check_open()
            known = self._channels.get(topic)
            if known is not None:
                if known[0] != schema_name:
                    raise ValueError(f"topic {topic} is logged as {known[0]}, not {schema_name}")
                return known[1]
            schema = self._schemas.get(schema_name)
            if schema is None:
                schema_id = len(self._schemas) + 1
                self._schemas[schema_name] = (schema_encoding, schema_data, schema_id)
                register_schema = partial(
                    self._writer.register_schema, schema_name, schema_encoding, schema_data
                )
                self._queue.put(partial(_expect_id, register_schema, schema_id))
            elif schema[:2] != (schema_encoding, schema_data):
                raise ValueError(f"type {schema_name} was registered with another definition")
            else:
                schema_id = schema[2]
            channel_id = len(self._channels) + 1
            self._channels[topic] = (schema_name, channel_id)
            register_channel = partial(
                self._writer.register_channel, topic, message_encoding, schema_id
            )
            self._queue.put(partial(_expect_id, register_channel, channel_id))
            return channel_id

    def _check_open(self) -> None:
        if self._error is not None:
            raise McapLogError(f"{self.path}: writing failed") from self._error
        if self._closed:
            raise McapLogError(f"{self.path}: the log is closed")

    def _next(self, *deadlines: float | None) -> object:
        """The next queued item; None if the earliest monotonic deadline (s) passes first."""
        deadline = min((d for d in deadlines if d is not None), default=None)
        try:
            if deadline is None:
                return self._queue.get()
            return self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            return None

    def _run(self) -> None:
        """Writer thread: applies queued operations, ends chunks and fsyncs on time, finishes
        the file on `_CLOSE`. Other queue items: a callable (a Writer operation) or an Event
        (a `flush` request, set when done).
        """
        chunk_deadline: float | None = None  # when the open chunk must end; None: none is open
        sync_deadline: float | None = None  # when written bytes must be fsynced; None: all are
        try:
            while (item := self._next(chunk_deadline, sync_deadline)) is not _CLOSE:
                if self._discarding:
                    if isinstance(item, threading.Event):
                        item.set()  # a flush waits no longer: nothing will be written
                    continue
                if isinstance(item, threading.Event):
                    self._writer.flush()  # ends the open chunk and flushes the file
                    os.fsync(self._file.fileno())
                    chunk_deadline = sync_deadline = None
                    item.set()
                    continue
                now = time.monotonic()
                wrote = callable(item)
                if callable(item):
                    item()
                    self._file.flush()  # hands out a chunk the writer ended at its size limit
                    if chunk_deadline is None:
                        chunk_deadline = now + self._flush_interval_s
                if chunk_deadline is not None and now >= chunk_deadline:
                    self._writer.flush()
                    chunk_deadline = None
                    wrote = True
                if sync_deadline is not None and now >= sync_deadline:
                    os.fsync(self._file.fileno())
                    sync_deadline = None
                elif wrote and sync_deadline is None:
                    sync_deadline = now + self._fsync_interval_s
            if not self._discarding:
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
        except BaseException as error:
            self._error = error
        finally:
            self._file.close()


def _expect_id(register: Callable[[], int], expected: int) -> None:
    """Runs a Writer registration and checks it gave the id the caller was promised."""
    actual = register()
    if actual != expected:
        raise RuntimeError(f"mcap Writer assigned id {actual}, McapLog promised {expected}")


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def read_messages(path: str | os.PathLike[str]) -> Iterator[LoggedMessage]:
    """The messages of an MCAP file in file (= write) order, CRCs checked.

    Also reads a file without summary and footer (a crash, or a log still being written):
    a record cut off by the end of the file, at most the chunk being written, is skipped.
    """
    schema_names: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}  # channel id -> (topic, schema id)
    with open(path, "rb") as file:
        records = StreamReader(file, validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (EndOfFile, struct.error):  # the file ends inside a record
                return
            if isinstance(record, Schema):
                schema_names[record.id] = record.name
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, record.schema_id)
            elif isinstance(record, Message):
                topic, schema_id = channels[record.channel_id]
                yield LoggedMessage(
                    topic, schema_names.get(schema_id, ""), record.log_time, record.data
                )
