"""BagWriter's own MCAP record writer (bags/mcap_stream.py) against mcap's Writer and readers.

The same calls through mcap.writer.Writer (the reference implementation) and BagWriter give the
same bytes; a bag written by BagWriter reads back, message by message, as what was written
through mcap's indexed and streaming readers and through ours. No ROS."""

from __future__ import annotations

import io
import random
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from dvrk_impedance.bags import BagError, BagWriter, iter_raw_messages, read_bag
from dvrk_impedance.bags.schemas import message_definition, normalise_qos, qos_profiles_yaml
from dvrk_impedance.bags.writer import LIBRARY, rosbag2_metadata

T0 = 1_700_000_000_000_000_000
TOPICS = {
    "/MTMR/measured_js": ("sensor_msgs/msg/JointState", None),
    "/MTMR/servo_jf": ("sensor_msgs/msg/JointState", {"depth": 1}),  # schema shared
    "/MTMR/measured_cp": ("geometry_msgs/msg/PoseStamped", {"reliability": "best_effort"}),
    "/chatter": ("std_msgs/msg/String", None),
}
LATE_TOPIC = ("/MTMR/spatial/measured_cf", "geometry_msgs/msg/WrenchStamped")


def script(seed: int = 7) -> list[tuple]:
    """Calls on a bag: ("write", topic, data, log, publish | None), ("flush",), ("metadata", name,
    dict), ("add_topic", topic, type): sizes from 4 B to several chunks, log times out of order
    and repeated, publish times before and after, a topic and metadata added mid-chunk."""
    rng = random.Random(seed)
    calls: list[tuple] = []
    names = list(TOPICS)
    for i in range(1500):
        if i == 400:
            calls.append(("metadata", "run", {"scenario": "disturbance_mtm", "k": str(i)}))
        if i == 700:
            calls.append(("add_topic", *LATE_TOPIC))
            names.append(LATE_TOPIC[0])
        if i in (300, 301, 900):  # 301: a flush with nothing pending
            calls.append(("flush",))
        topic = rng.choice(names)
        size = rng.choice((4, 5, 60, 200, 1000)) if i != 1000 else 9000  # > 2 chunks
        data = b"\x00\x01\x00\x00" + bytes(rng.randrange(256) for _ in range(size - 4))
        log = T0 + i * 10**6 + rng.choice((0, 0, 0, -3 * 10**6, 5))  # some out of order
        publish = rng.choice((None, log - 17, log + 4))
        calls.append(("write", topic, data, log, publish))
    return calls


def play_bag_writer(path: Path, calls: list[tuple], chunk_size: int, background=False) -> None:
    with BagWriter(path, chunk_size=chunk_size, chunk_span=None, background=background) as bag:
        for topic, (msg_type, qos) in TOPICS.items():
            bag.add_topic(topic, msg_type, qos)
        for call in calls:
            if call[0] == "write":
                bag.write(*call[1:])
            elif call[0] == "flush":
                bag.flush()
            elif call[0] == "metadata":
                bag.add_metadata(*call[1:])
            else:
                bag.add_topic(*call[1:])


def play_mcap_writer(path: Path, calls: list[tuple], chunk_size: int) -> None:
    """The same calls through mcap's own Writer, as BagWriter used to make them."""
    with open(path, "wb") as f:
        mcap = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        mcap.start(profile="ros2", library=LIBRARY)
        schemas: dict[str, int] = {}
        channels: dict[str, tuple[int, str, list, int]] = {}

        def add_topic(topic, msg_type, qos=None):
            profiles = [normalise_qos(qos)]
            if msg_type not in schemas:
                text = message_definition(msg_type).encode()
                schemas[msg_type] = mcap.register_schema(msg_type, "ros2msg", text)
            metadata = {"offered_qos_profiles": qos_profiles_yaml(profiles)}
            channel = mcap.register_channel(topic, "cdr", schemas[msg_type], metadata)
            channels[topic] = [channel, msg_type, profiles, 0]

        for topic, (msg_type, qos) in TOPICS.items():
            add_topic(topic, msg_type, qos)
        logs = []
        for call in calls:
            if call[0] == "write":
                _, topic, data, log, publish = call
                state = channels[topic]
                pub = log if publish is None else publish
                mcap.add_message(state[0], log, data, pub, sequence=state[3])
                state[3] += 1
                logs.append(log)
            elif call[0] == "flush":
                mcap.flush()
            elif call[0] == "metadata":
                mcap.add_metadata(*call[1:])
            else:
                add_topic(*call[1:])
        mcap.flush()
        topics = [(name, t, qos, n) for name, (_c, t, qos, n) in channels.items()]
        text = rosbag2_metadata(path.name, topics, min(logs), max(logs))
        mcap.add_metadata("rosbag2", {"serialized_metadata": text})
        mcap.finish()


@pytest.mark.parametrize("background", [False, True], ids=["inline", "background"])
@pytest.mark.parametrize("chunk_size", [1, 1000, 4096, 256 * 1024])
def test_same_bytes_as_mcap_writer(tmp_path, chunk_size, background):
    """Also with the chunks compressed and written on the worker thread."""
    calls = script()
    (tmp_path / "ours").mkdir()
    (tmp_path / "mcap").mkdir()
    ours, reference = tmp_path / "ours" / "run.mcap", tmp_path / "mcap" / "run.mcap"
    play_bag_writer(ours, calls, chunk_size, background)
    play_mcap_writer(reference, calls, chunk_size)
    a, b = ours.read_bytes(), reference.read_bytes()
    first_difference = next((k for k, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), None)
    assert (len(a), first_difference) == (len(b), None)


class _Pipe(io.RawIOBase):
    def __init__(self, data: bytes):
        self._data = io.BytesIO(data)

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        return self._data.readinto(buffer)


def expected_messages(calls):
    """(topic, msg_type, sequence, log, publish, data) per write, in call order."""
    types = {topic: t for topic, (t, _q) in TOPICS.items()} | {LATE_TOPIC[0]: LATE_TOPIC[1]}
    counts: dict[str, int] = {}
    out = []
    for call in calls:
        if call[0] == "write":
            _, topic, data, log, publish = call
            seq = counts.get(topic, 0)
            counts[topic] = seq + 1
            out.append((topic, types[topic], seq, log, log if publish is None else publish, data))
    return out


def test_mcap_readers_and_ours_read_what_was_written(tmp_path):
    calls = script(seed=11)
    path = tmp_path / "run.mcap"
    play_bag_writer(path, calls, chunk_size=2048)
    expected = expected_messages(calls)

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        indexed = [
            (c.topic, s.name, m.sequence, m.log_time, m.publish_time, m.data)
            for s, c, m in reader.iter_messages()
        ]
        file_metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    # in log-time order (ties in any order)
    assert [m[3] for m in indexed] == sorted(m[3] for m in expected)
    assert sorted(indexed) == sorted(expected)
    streamed = [  # a pipe: no seeking, so no summary, file order
        (c.topic, s.name, m.sequence, m.log_time, m.publish_time, m.data)
        for s, c, m in make_reader(_Pipe(path.read_bytes())).iter_messages(log_time_order=False)
    ]
    assert streamed == expected
    ours = [
        (m.topic, m.msg_type, m.sequence, m.log_time, m.publish_time, bytes(m.data))
        for m in iter_raw_messages(path)
    ]
    assert ours == expected

    stats = summary.statistics
    assert stats.message_count == len(expected)
    assert (stats.message_start_time, stats.message_end_time) == (
        min(m[3] for m in expected),
        max(m[3] for m in expected),
    )
    per_topic = {c.topic: stats.channel_message_counts[c.id] for c in summary.channels.values()}
    assert per_topic == {t: sum(m[0] == t for m in expected) for t in per_topic}
    assert stats.chunk_count == len(summary.chunk_indexes) > 10
    assert {s.name: s.data.decode() for s in summary.schemas.values()} == {
        t: message_definition(t) for t in {m[1] for m in expected}
    }
    assert {s.id for s in summary.schemas.values()} == {
        c.schema_id for c in summary.channels.values()
    }
    qos = {
        c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"])[0]
        for c in summary.channels.values()
    }
    assert qos["/MTMR/measured_cp"]["reliability"] == "best_effort"
    assert qos["/MTMR/servo_jf"]["depth"] == 1
    assert file_metadata["run"] == {"scenario": "disturbance_mtm", "k": "400"}
    info = yaml.safe_load(file_metadata["rosbag2"]["serialized_metadata"])
    assert info["message_count"] == len(expected)
    assert info["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time

    bag = read_bag(path)
    assert bag.complete and not bag.truncated
    assert bag.metadata["run"] == file_metadata["run"]
    assert {name: t.count for name, t in bag.topics.items()} == per_topic


def test_bad_timestamps_and_data_are_named_and_leave_the_bag_as_it_was(tmp_path):
    with BagWriter(tmp_path / "t.mcap") as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
        with pytest.raises(BagError, match="/chatter: negative timestamp"):
            bag.write("/chatter", b"\x00\x01\x00\x00", 5, -1)
        with pytest.raises(BagError, match="/chatter: out of range timestamp"):
            bag.write("/chatter", b"\x00\x01\x00\x00", 1 << 64)
        for data in (123, "text", [0, 1, 0, 0]):
            with pytest.raises(BagError, match="/chatter: data must be bytes"):
                bag.write("/chatter", data, 6)
        with pytest.raises(BagError, match="/chatter: 3 bytes is not a CDR message"):
            bag.write("/chatter", b"\x00\x01\x00", 6)
        bag.write("/chatter", b"\x00\x01\x00\x00", 7)
        assert bag.message_counts == {"/chatter": 1}
    messages = list(iter_raw_messages(tmp_path / "t.mcap"))
    assert [(m.log_time, m.sequence) for m in messages] == [(7, 0)]
