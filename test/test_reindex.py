"""dvrk-reindex: a crash-cut bag, unreadable by mcap / mcap_ros2 / rosbags, comes out readable
by all three with every recovered message, schema, channel and metadata record (no ROS)."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from test_bags import joint_state_cdr, js_values, string_cdr

from dvrk_impedance.bags import BagWriter, iter_raw_messages, read_bag
from dvrk_impedance.bags.scan import Scan

SCRIPT, MODULE = Path(sys.prefix) / "bin" / "dvrk-reindex", "dvrk_impedance.bags.reindex"
REINDEX = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", MODULE]
T0 = 1_700_000_000_000_000_000
N = 2000
RUN_INFO = {"scenario": "disturbance_mtm", "robot": "mtm"}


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


def _fails_or_reads_nothing(read) -> bool:
    try:
        return read() == 0
    except Exception:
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
    assert _fails_or_reads_nothing(lambda: _count_mcap(cut_bag))
    assert _fails_or_reads_nothing(lambda: sum(1 for _ in read_ros2_messages(str(cut_bag))))
    assert _fails_or_reads_nothing(lambda: _count_rosbags(cut_bag))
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
