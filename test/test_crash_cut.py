"""Crash-cut bags: what a killed writer leaves (complete chunks, at most 0.2 s of log time
lost) and dvrk-reindex, which rewrites such a file, unreadable by mcap / mcap_ros2 / rosbags,
into one all three read, with every recovered message, schema, channel and metadata record.
No ROS."""

from __future__ import annotations

import hashlib
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader, AnyReaderError
from test_bags import (
    _messages_per_chunk,
    joint_state_cdr,
    js_values,
    string_cdr,
    write_sample_bag,
)

from dvrk_impedance.bags import BagWriter, iter_raw_messages, read_bag
from dvrk_impedance.bags.scan import Scan

SCRIPT, MODULE = Path(sys.prefix) / "bin" / "dvrk-reindex", "dvrk_impedance.bags.reindex"
REINDEX = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", MODULE]
T0 = 1_700_000_000_000_000_000
N = 2000
RUN_INFO = {"scenario": "disturbance_mtm", "robot": "mtm"}


@pytest.fixture(scope="module")
def sample_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bags") / "sample.mcap"
    write_sample_bag(path)
    return path


# ------------------------------------------------------------------------------------------
# What a cut leaves
# ------------------------------------------------------------------------------------------


def test_truncated_file_yields_every_complete_chunk(sample_bag, tmp_path):
    data = sample_bag.read_bytes()
    chunks = _messages_per_chunk(sample_bag)
    ends = [end for end, _n in chunks]
    cuts = {ends[0] + 1, ends[2] - 7, ends[2], ends[3] + 30, ends[-1] + 1, len(data) - 3}
    cuts |= {(ends[4] + ends[5]) // 2}
    for cut in sorted(cuts):
        path = tmp_path / f"cut_{cut}.mcap"
        path.write_bytes(data[:cut])
        expected = sum(n for end, n in chunks if end <= cut)
        bag = read_bag(path)
        assert bag.truncated and not bag.complete
        assert bag.message_count == expected, f"cut at {cut}"
        # topics interleave in write order, so every topic holds a prefix of its messages
        js = bag.topic("/MTMR/measured_js")
        k = js.count
        np.testing.assert_array_equal(js.position, [js_values(i)[0] for i in range(k)])


SIGKILL_WRITER = textwrap.dedent(
    """
    import struct, sys, time
    from dvrk_impedance.bags import BagWriter
    # JointState CDR with one joint: header stamp, frame "", names ["j"], position [i], no vel/eff
    def cdr(i):
        return (b"\\x00\\x01\\x00\\x00" + struct.pack("<iII", i, 0, 1) + b"\\x00\\x00\\x00\\x00"
                + struct.pack("<II", 1, 2) + b"j\\x00\\x00\\x00" + struct.pack("<I", 1)
                + struct.pack("<d", float(i)) + struct.pack("<II", 0, 0))
    # no flush(): chunks are completed by size alone, as in a long recording
    with BagWriter(sys.argv[1], chunk_size=4096, chunk_span=None) as bag:
        bag.add_topic("/js", "sensor_msgs/msg/JointState")
        i = 0
        while True:
            bag.write("/js", cdr(i), 1_000_000 + i)
            i += 1
            if i % 250 == 0:
                print(i, flush=True)
                time.sleep(0.002)
    """
)


def test_sigkilled_writer_leaves_readable_chunks(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", SIGKILL_WRITER, str(path)], stdout=subprocess.PIPE, text=True
    )
    try:
        written = 0
        while written < 2000:
            line = proc.stdout.readline()
            assert line, "writer died early"
            written = int(line)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    bag = read_bag(path)
    assert bag.truncated
    js = bag.topic("/js")
    # all but the chunk in progress: a 4 KiB chunk holds ~50 of these 83-byte records
    assert written - 60 <= js.count <= written + 250 * 20, js.count
    np.testing.assert_array_equal(js.position[:, 0], np.arange(js.count))
    assert js.names == ["j"]


def test_chunks_close_by_log_time_span(tmp_path):
    """With chunks far larger than the data, the 0.2 s log-time span alone closes them."""
    path = tmp_path / "span.mcap"
    template = joint_state_cdr(0, *js_values(1))
    with BagWriter(path, chunk_size=64 << 20) as bag:
        bag.add_topic("/js", "sensor_msgs/msg/JointState")
        for i in range(2000):  # 2 s of log time at 1 kHz, written in a few ms of wall time
            bag.write("/js", template, T0 + i * 10**6)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    starts = [c.message_start_time for c in chunks]
    ends = [c.message_end_time for c in chunks]
    # each chunk closes with the first message 0.2 s after the previous chunk's last one
    assert len(chunks) == 10, [(s - T0, e - T0) for s, e in zip(starts, ends, strict=True)]
    gaps = np.diff(ends[:-1]) * 1e-9
    np.testing.assert_allclose(gaps, 0.2, atol=1e-9)
    assert all(e - s < 0.2e9 + 1 for s, e in zip(starts, ends, strict=True))


SPAN_WRITER = textwrap.dedent(
    """
    import os, struct, sys, time
    from dvrk_impedance.bags import BagWriter
    def cdr(i):  # JointState: stamp i ms, one joint "j", position [i]
        return (b"\\x00\\x01\\x00\\x00" + struct.pack("<iII", 0, i * 1000000, 1)
                + b"\\x00\\x00\\x00\\x00" + struct.pack("<II", 1, 2) + b"j\\x00\\x00\\x00"
                + struct.pack("<I", 1) + struct.pack("<d", float(i)) + struct.pack("<II", 0, 0))
    side = os.open(sys.argv[2], os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    with BagWriter(sys.argv[1]) as bag:  # the recorder's defaults: 256 KiB, 0.2 s
        bag.add_topic("/js", "sensor_msgs/msg/JointState")
        i = 0
        while True:
            t = time.time_ns()  # log time = wall clock, as dvrk-record's receive time
            bag.write("/js", cdr(i), t)
            os.write(side, b"%d %d\\n" % (i, t))  # written: straight to the OS, survives the kill
            i += 1
            time.sleep(0.001)
    """
)


def test_sigkill_loses_at_most_a_quarter_second(tmp_path):
    """A recording killed mid-run keeps all but the last < 0.25 s of what it had written."""
    path, side = tmp_path / "killed.mcap", tmp_path / "written.txt"
    proc = subprocess.Popen([sys.executable, "-c", SPAN_WRITER, str(path), str(side)])
    try:
        deadline = time.monotonic() + 60
        first = None
        while time.monotonic() < deadline:  # kill 1.7 s of log time into the run
            lines = side.read_text().splitlines() if side.exists() else []
            if lines and first is None:
                first = int(lines[0].split()[1])
            if first is not None and len(lines) > 1 and int(lines[-2].split()[1]) - first > 1.7e9:
                break
            assert proc.poll() is None, "writer died early"
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    written = [tuple(map(int, line.split())) for line in side.read_text().splitlines()[:-1]]
    bag = read_bag(path)
    assert bag.truncated
    js = bag.topic("/js")
    # a prefix of what was written, in order, times exact
    np.testing.assert_array_equal(js.position[:, 0], np.arange(js.count))
    np.testing.assert_array_equal(js.t_ns, [t for _i, t in written[: js.count]])
    lost = (written[-1][1] - js.t_ns[-1]) * 1e-9
    assert 0 <= lost < 0.25, f"lost the last {lost:.3f} s ({len(written) - js.count} messages)"


# ------------------------------------------------------------------------------------------
# dvrk-reindex
# ------------------------------------------------------------------------------------------


def _write_full(path: Path) -> None:
    """Two topics at 1 kHz and 100 Hz of log time, a metadata record, a topic left empty."""
    with BagWriter(path, chunk_size=8192) as bag:
        bag.add_metadata("run", RUN_INFO)
        bag.add_topic("/MTMR/measured_js", "sensor_msgs/msg/JointState")
        bag.add_topic("/note", "std_msgs/msg/String", qos={"reliability": "best_effort"})
        bag.add_topic("/never", "std_msgs/msg/String")
        for i in range(N):
            t = T0 + i * 10**6
            bag.write("/MTMR/measured_js", joint_state_cdr(i * 10**6, *js_values(i)), t, t - 7)
            if i % 10 == 0:
                bag.write("/note", string_cdr(f"note {i}"), t + 1)


@pytest.fixture
def cut_bag(tmp_path) -> Path:
    """The file as a SIGKILL mid-run leaves it: complete chunks, then a partial one."""
    full = tmp_path / "full.mcap"
    _write_full(full)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    return cut


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _fails_or_reads_nothing(read, error: type[Exception]) -> bool:
    """The reader gets no message out of the file, or refuses it with `error`, its own
    exception for a damaged file (any other exception is a broken test and propagates)."""
    try:
        return read() == 0
    except error:
        return True


def _count_mcap(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def _count_rosbags(path: Path) -> int:
    with AnyReader([path]) as reader:
        return sum(1 for _ in reader.messages())


def test_cut_bag_is_rewritten_for_every_reader(cut_bag, tmp_path):
    recovered = list(iter_raw_messages(cut_bag))
    assert read_bag(cut_bag).truncated and 0 < len(recovered) < N + N // 10
    # the problem being solved: the other readers get nothing out of the cut file
    assert _fails_or_reads_nothing(lambda: _count_mcap(cut_bag), McapError)
    assert _fails_or_reads_nothing(
        lambda: sum(1 for _ in read_ros2_messages(str(cut_bag))), McapError
    )
    assert _fails_or_reads_nothing(lambda: _count_rosbags(cut_bag), AnyReaderError)
    before = _digest(cut_bag)
    out = tmp_path / "fixed.mcap"
    done = subprocess.run([*REINDEX, str(cut_bag), "-o", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert f"total: {len(recovered)}" in done.stdout and "truncated" in done.stdout
    assert _digest(cut_bag) == before  # the original is untouched

    # mcap's indexed reader: a summary, and through it every message, bytes and times
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        indexed = [
            (c.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _s, c, m in reader.iter_messages(log_time_order=False)
        ]
    assert summary.statistics.message_count == len(recovered)
    assert indexed == [(m.topic, m.log_time, m.publish_time, m.sequence, m.data) for m in recovered]
    # schemas and channels (with their QoS metadata) as the source has them; the empty topic too
    source = Scan(cut_bag, None)
    list(source.messages())
    assert sorted((s.name, s.encoding, s.data) for s in summary.schemas.values()) == sorted(
        (s.name, s.encoding, s.data) for s in source.schemas.values()
    )
    assert sorted((c.topic, c.message_encoding, c.metadata) for c in summary.channels.values()) == (
        sorted((c.topic, c.message_encoding, c.metadata) for c in source.channels.values())
    )
    assert {c.topic for c in summary.channels.values()} == {"/MTMR/measured_js", "/note", "/never"}
    assert metadata["run"] == RUN_INFO
    info = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    topics = info["topics_with_message_count"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in topics}
    by_topic = {t: sum(m.topic == t for m in recovered) for t in ("/MTMR/measured_js", "/note")}
    assert counts == {**by_topic, "/never": 0}
    assert info["message_count"] == len(recovered)

    # mcap_ros2 and rosbags decode every recovered message to the values written
    js = [m.ros_msg for m in read_ros2_messages(str(out)) if m.channel.topic == "/MTMR/measured_js"]
    assert len(js) == by_topic["/MTMR/measured_js"]
    expected = [js_values(i)[0] for i in range(len(js))]
    np.testing.assert_array_equal([list(m.position) for m in js], expected)
    with AnyReader([out]) as reader:
        notes = [
            reader.deserialize(raw, c.msgtype).data
            for c, _t, raw in reader.messages()
            if c.topic == "/note"
        ]
        assert _count_rosbags(out) == len(recovered)
    assert notes == [f"note {10 * k}" for k in range(by_topic["/note"])]
    assert read_bag(out).complete


def test_in_place_replaces_the_bag_through_a_temporary_file(cut_bag):
    recovered = [(m.topic, m.log_time, m.data) for m in iter_raw_messages(cut_bag)]
    done = subprocess.run([*REINDEX, str(cut_bag), "--in-place"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in cut_bag.parent.iterdir()) == ["cut.mcap", "full.mcap"]
    bag = read_bag(cut_bag)
    assert bag.complete and not bag.truncated
    assert [(m.topic, m.log_time, m.data) for m in iter_raw_messages(cut_bag)] == recovered
    assert _count_mcap(cut_bag) == len(recovered)


def test_default_output_and_refusals(cut_bag, tmp_path):
    before = _digest(cut_bag)
    done = subprocess.run([*REINDEX, str(cut_bag)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    default = tmp_path / "cut.reindexed.mcap"
    assert read_bag(default).complete
    cases = [
        ([str(cut_bag)], "cut.reindexed.mcap: file exists (pass --overwrite"),
        ([str(cut_bag), "-o", str(cut_bag)], "is the input bag; pass --in-place"),
        ([str(cut_bag), "-o", str(tmp_path / "x.mcap"), "--in-place"], "not both"),
        ([str(tmp_path / "nope.mcap")], "nope.mcap: no such file"),
        ([str(tmp_path / "full.mcap"), "-o", str(tmp_path / "no" / "x.mcap")], "does not exist"),
    ]
    text = tmp_path / "text.mcap"
    text.write_bytes(b"not a bag\n" * 20)
    cases.append(([str(text)], "text.mcap: not an MCAP file"))
    for args, problem in cases:
        done = subprocess.run([*REINDEX, *args], capture_output=True, text=True)
        assert done.returncode == 2 and problem in done.stderr, (args, done.stderr)
        assert done.stderr.startswith("dvrk-reindex: error: ")
    assert _digest(cut_bag) == before
    leftovers = sorted(p.name for p in tmp_path.iterdir())
    assert leftovers == ["cut.mcap", "cut.reindexed.mcap", "full.mcap", "text.mcap"]
    assert subprocess.run([*REINDEX, str(cut_bag), "--overwrite"]).returncode == 0
