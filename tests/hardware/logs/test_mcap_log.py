"""The MCAP flight log: every message and field survives, mcap and mcap-ros2 read it, a
crashed writer leaves a file readable up to its last chunk, SIGTERM leaves a complete file.

Run as a script (``python test_mcap_log.py MODE PATH``) this module is the child process
of the crash and SIGTERM tests.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore

from hardware.logs.mcap_log import (
    TIMING_SCHEMA_NAME,
    TIMING_TOPIC,
    LoggedMessage,
    McapLog,
    McapLogError,
    read_messages,
)

TS = get_typestore(Stores.ROS2_JAZZY)
POSE = "geometry_msgs/msg/PoseStamped"
ARRAY = "std_msgs/msg/Float64MultiArray"
POSE_TOPIC = "/mocap/pose"
VALVES_TOPIC = "/ff_gym/valves"
T0_NS = 1_700_000_000_000_000_000
PERIOD_NS = 10_000_000
MCAP_MAGIC = b"\x89MCAP0\r\n"
REPO = Path(__file__).resolve().parents[3]


def schema_text(typename: str) -> str:
    return TS.generate_msgdef(typename, ros_version=2)[0]


def pose(i: int):
    t = TS.types
    return t[POSE](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=i, nanosec=1000 * i), frame_id=f"mocap{i}"
        ),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=0.1 * i, y=-0.2 * i, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(0.01 * i), w=math.cos(0.01 * i)
            ),
        ),
    )


def valves(i: int):
    t = TS.types
    dim = t["std_msgs/msg/MultiArrayDimension"](label="valves", size=8, stride=8)
    return t[ARRAY](
        layout=t["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0),
        data=np.array([(i >> k) & 1 for k in range(8)], dtype=np.float64),
    )


def timing(i: int) -> dict:
    deadline = T0_NS + i * PERIOD_NS
    return {
        "step": i,
        "deadline_ns": deadline,
        "wake_ns": deadline + 1000 * i,
        "jitter_s": 1e-6 * i,
        "overrun": i % 7 == 0,
        "measurement_age_s": None if i == 0 else 0.004,
        "clock_offset_s": None if i == 0 else 0.0021,
        "clock_steps": 0,
    }


def step_messages(i: int) -> list[LoggedMessage]:
    """What step `i` logs: a pose, a valve command and the loop timing (JSON payload)."""
    log_time = T0_NS + i * PERIOD_NS
    record = timing(i)
    record_json = json.dumps(record).encode()
    return [
        LoggedMessage(POSE_TOPIC, POSE, log_time, bytes(TS.serialize_cdr(pose(i), POSE))),
        LoggedMessage(VALVES_TOPIC, ARRAY, log_time, bytes(TS.serialize_cdr(valves(i), ARRAY))),
        LoggedMessage(TIMING_TOPIC, TIMING_SCHEMA_NAME, record["wake_ns"], record_json),
    ]


def open_channels(log: McapLog) -> dict[str, int]:
    return {
        POSE_TOPIC: log.add_channel(POSE_TOPIC, POSE, schema_text(POSE)),
        VALVES_TOPIC: log.add_channel(VALVES_TOPIC, ARRAY, schema_text(ARRAY)),
    }


def write_step(log: McapLog, channels: dict[str, int], i: int) -> None:
    for message in step_messages(i)[:2]:
        log.write(channels[message.topic], message.data, message.log_time_ns, sequence=i)
    log.write_timing(**timing(i))


def comparable(message: LoggedMessage) -> tuple:
    """A message with its JSON payload parsed, so that key order and spacing do not matter."""
    data = json.loads(message.data) if message.topic == TIMING_TOPIC else bytes(message.data)
    return (message.topic, message.typename, message.log_time_ns, data)


def expected(steps: int) -> list[tuple]:
    return [comparable(m) for i in range(steps) for m in step_messages(i)]


def plain(value):
    """A rosbags or mcap-ros2 message as nested dicts and lists."""
    if dataclasses.is_dataclass(value):
        names = [f.name for f in dataclasses.fields(value) if f.name != "__msgtype__"]
        return {name: plain(getattr(value, name)) for name in names}
    if isinstance(value, SimpleNamespace):
        return {name: plain(getattr(value, name)) for name in type(value).__slots__}
    if isinstance(value, list | tuple | np.ndarray):
        return [plain(item) for item in value]
    return value


def test_every_message_and_field_survives(tmp_path):
    path = tmp_path / "log.mcap"
    steps = 150
    with McapLog(path, chunk_size_bytes=4096) as log:
        channels = open_channels(log)
        assert log.add_channel(POSE_TOPIC, POSE, schema_text(POSE)) == channels[POSE_TOPIC]
        estimate = log.add_channel("/estimate", POSE, schema_text(POSE))  # shares the schema
        for i in range(steps):
            write_step(log, channels, i)
        log.write(estimate, TS.serialize_cdr(pose(0), POSE), T0_NS)
    estimate_message = LoggedMessage("/estimate", POSE, T0_NS, step_messages(0)[0].data)
    want = [*expected(steps), comparable(estimate_message)]

    assert [comparable(m) for m in read_messages(path)] == want
    with path.open("rb") as file:
        reader = make_reader(file, validate_crcs=True, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert (header.profile, header.library) == ("ros2", "ff-gym")
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(want) == 3 * steps + 1
        assert len(summary.chunk_indexes) > 1  # small chunks
        schemas = {s.name: s.encoding for s in summary.schemas.values()}
        assert schemas == {POSE: "ros2msg", ARRAY: "ros2msg", TIMING_SCHEMA_NAME: "jsonschema"}
        encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
        assert encodings == {
            POSE_TOPIC: "cdr",
            VALVES_TOPIC: "cdr",
            "/estimate": "cdr",
            TIMING_TOPIC: "json",
        }
        read = [
            comparable(LoggedMessage(c.topic, s.name, m.log_time, m.data))
            for s, c, m in reader.iter_messages(log_time_order=False)
        ]
        assert read == want
        decoded = reader.iter_decoded_messages([POSE_TOPIC, VALVES_TOPIC], log_time_order=False)
        for n, (_, channel, message, value) in enumerate(decoded):
            i = n // 2
            original = pose(i) if channel.topic == POSE_TOPIC else valves(i)
            assert plain(value) == plain(original)
            assert message.sequence == i
        assert n == 2 * steps - 1


def test_a_quiet_log_is_flushed_after_the_interval(tmp_path):
    """One message and no more: it reaches the file after flush_interval_s, before close."""
    path = tmp_path / "log.mcap"
    with McapLog(path, flush_interval_s=0.05) as log:
        channels = open_channels(log)
        log.write(channels[POSE_TOPIC], step_messages(0)[0].data, T0_NS)
        deadline = time.monotonic() + 2.0
        while not list(read_messages(path)) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert [comparable(m) for m in read_messages(path)] == expected(1)[:1]


def test_a_file_cut_anywhere_reads_as_a_prefix(tmp_path):
    """Wherever a crash stops the file, the reader returns a prefix of the messages."""
    path = tmp_path / "log.mcap"
    with McapLog(path, chunk_size_bytes=1024) as log:
        channels = open_channels(log)
        for i in range(20):
            write_step(log, channels, i)
    data = path.read_bytes()
    want = expected(20)
    cut = tmp_path / "cut.mcap"
    counts = []
    for end in range(0, len(data), 29):  # hits cuts inside record headers and bodies
        cut.write_bytes(data[:end])
        read = [comparable(m) for m in read_messages(cut)]
        assert read == want[: len(read)]
        counts.append(len(read))
    assert counts == sorted(counts)
    assert counts[-1] == len(want)


def run_child(mode: str, path: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, __file__, mode, str(path)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        text=True,
    )


@pytest.mark.parametrize("death", ["exit", "kill"])
def test_a_crashed_log_is_readable_up_to_its_last_chunk(tmp_path, death):
    path = tmp_path / "crash.mcap"
    child = run_child(death, path)
    try:
        flushed = int(child.stdout.readline().split()[1])  # steps in flushed chunks
        if death == "kill":
            assert child.stdout.readline().strip() == "writing"  # chunks past the flush
            child.send_signal(signal.SIGKILL)
        assert child.wait(timeout=10) != 0
    finally:
        child.kill()
        child.stdout.close()
    data = path.read_bytes()
    assert not data.endswith(MCAP_MAGIC)  # no footer: the writer never finished
    read = [comparable(m) for m in read_messages(path)]
    assert len(read) > 3 * flushed  # chunks ended at their size limit after the flush too
    assert read == expected(len(read) // 3 + 1)[: len(read)]  # in order, none torn


def test_sigterm_leaves_a_complete_file(tmp_path):
    path = tmp_path / "term.mcap"
    child = run_child("sigterm", path)
    try:
        assert child.stdout.readline().strip() == "ready"
        time.sleep(0.2)
        child.send_signal(signal.SIGTERM)
        out, _ = child.communicate(timeout=10)
    finally:
        child.kill()
    assert child.returncode == 0
    written = int(out.split()[1])  # steps the child saw completed
    with path.open("rb") as file:
        summary = make_reader(file, validate_crcs=True).get_summary()
    assert summary is not None and summary.statistics is not None
    read = [comparable(m) for m in read_messages(path)]
    # The signal may land after a step is logged but before the child counted it.
    assert 3 * written <= len(read) <= 3 * written + 3
    assert read == expected(written + 1)[: len(read)]
    assert summary.statistics.message_count == len(read)


def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "log.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match=str(path)):
        McapLog(path)
    assert path.read_bytes() == b"precious"
    McapLog(path, overwrite=True).close()
    assert path.read_bytes().endswith(MCAP_MAGIC)


def test_discard_drops_the_queue_and_leaves_the_file_unfinished(tmp_path):
    """For a partial file about to be deleted (an interrupted simulated run): no summary or
    footer is written, the log is closed for writing."""
    log = McapLog(tmp_path / "log.mcap")
    channels = open_channels(log)
    for i in range(2000):
        write_step(log, channels, i)
    log.discard()
    assert not (tmp_path / "log.mcap").read_bytes().endswith(MCAP_MAGIC)
    with pytest.raises(McapLogError, match="closed"):
        write_step(log, channels, 0)
    finished = McapLog(tmp_path / "finished.mcap")
    finished.close()
    finished.discard()  # after close: as close, the file stays finished
    assert (tmp_path / "finished.mcap").read_bytes().endswith(MCAP_MAGIC)


def test_misuse_raises(tmp_path):
    log = McapLog(tmp_path / "log.mcap")
    channels = open_channels(log)
    with pytest.raises(ValueError, match=POSE):
        log.add_channel(VALVES_TOPIC, POSE, schema_text(POSE))
    with pytest.raises(ValueError, match="another definition"):
        log.add_channel("/other", POSE, schema_text(ARRAY))
    with pytest.raises(ValueError, match="unknown channel"):
        log.write(99, b"", T0_NS)
    log.close()
    log.close()  # idempotent
    with pytest.raises(McapLogError, match="closed"):
        log.write(channels[POSE_TOPIC], step_messages(0)[0].data, T0_NS)
    with pytest.raises(McapLogError, match="closed"):
        log.add_channel("/new", POSE, schema_text(POSE))
    with pytest.raises(McapLogError, match="closed"):
        log.write_timing(**timing(0))


class TerminatedError(Exception):
    """Raised in the main thread by the SIGTERM handler: the documented shutdown pattern."""


def on_sigterm(signum, frame):
    raise TerminatedError


def child(mode: str, path: str) -> None:
    """Crash modes: write 100 steps, flush, report, write on in 1 KiB chunks until the file
    holds two more of them, then die (``exit``: os._exit(1); ``kill``: say "writing", write
    on and wait for SIGKILL). ``sigterm``: write until SIGTERM, close in ``finally``, report
    the steps written."""
    if mode == "sigterm":
        signal.signal(signal.SIGTERM, on_sigterm)
        log = McapLog(path)
        written = 0
        try:
            channels = open_channels(log)
            print("ready", flush=True)
            for i in range(100_000):
                write_step(log, channels, i)
                written = i + 1
                time.sleep(0.0005)
        except TerminatedError:
            pass
        finally:
            log.close()
        print("written", written, flush=True)
        return
    log = McapLog(path, chunk_size_bytes=1024, flush_interval_s=60.0)
    channels = open_channels(log)
    for i in range(100):
        write_step(log, channels, i)
    log.flush()
    print("flushed", 100, flush=True)
    grown = Path(path).stat().st_size + 2 * 1024  # two chunks past the flush
    for i in range(100, 10_000):
        write_step(log, channels, i)
        if grown is not None and Path(path).stat().st_size >= grown:  # the writer thread's
            if mode == "exit":
                os._exit(1)
            print("writing", flush=True)
            grown = None
        time.sleep(0.0005)


if __name__ == "__main__":
    child(sys.argv[1], sys.argv[2])
