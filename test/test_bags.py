"""dvrk_impedance.bags: MCAP writer / reader, checked against mcap_ros2 and rosbags (no ROS)."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from dvrk_impedance import bags
from dvrk_impedance.bags import BagError, BagWriter, read_bag

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
JOINTS = [f"joint_{i}" for i in range(7)]
T0 = 1_700_000_000_000_000_000  # ns, log-time origin of the synthetic bags


def _header(stamp_ns: int, frame: str = "base"):
    sec, nanosec = divmod(stamp_ns, 10**9)
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame
    )


def joint_state_cdr(stamp_ns, position, velocity, effort, names=JOINTS) -> bytes:
    cls = T["sensor_msgs/msg/JointState"]
    msg = cls(
        header=_header(stamp_ns),
        name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64),
    )
    return bytes(TS.serialize_cdr(msg, cls.__msgtype__))


def pose_cdr(stamp_ns, p, q=(0.0, 0.0, 0.0, 1.0)) -> bytes:
    cls = T["geometry_msgs/msg/PoseStamped"]
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
        orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
    )
    return bytes(
        TS.serialize_cdr(cls(header=_header(stamp_ns, "world"), pose=pose), cls.__msgtype__)
    )


def vector3(v):
    return T["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2])


def wrench_cdr(stamp_ns, force, torque=(0.0, 0.0, 0.0)) -> bytes:
    cls = T["geometry_msgs/msg/WrenchStamped"]
    wrench = T["geometry_msgs/msg/Wrench"](force=vector3(force), torque=vector3(torque))
    return bytes(TS.serialize_cdr(cls(header=_header(stamp_ns), wrench=wrench), cls.__msgtype__))


def twist_cdr(stamp_ns, linear, angular) -> bytes:
    cls = T["geometry_msgs/msg/TwistStamped"]
    twist = T["geometry_msgs/msg/Twist"](linear=vector3(linear), angular=vector3(angular))
    return bytes(TS.serialize_cdr(cls(header=_header(stamp_ns), twist=twist), cls.__msgtype__))


def string_cdr(text: str) -> bytes:
    cls = T["std_msgs/msg/String"]
    return bytes(TS.serialize_cdr(cls(data=text), cls.__msgtype__))


def clock_cdr(stamp_ns: int) -> bytes:
    cls = T["rosgraph_msgs/msg/Clock"]
    sec, nanosec = divmod(stamp_ns, 10**9)
    clock = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    return bytes(TS.serialize_cdr(cls(clock=clock), cls.__msgtype__))


# ------------------------------------------------------------------------------------------
# A bag with every decoded type: the values of message i are functions of i
# ------------------------------------------------------------------------------------------
N_JS = 300
N_OTHER = 50


def js_values(i):
    position = [0.001 * i + j for j in range(7)]
    velocity = [0.5 * j - 0.01 * i for j in range(7)]
    effort = [-0.1 * j * i for j in range(7)]
    return position, velocity, effort


def write_sample_bag(path: Path, chunk_size: int = 4096) -> None:
    with BagWriter(path, chunk_size=chunk_size, chunk_span=None) as bag:
        bag.add_topic("/MTMR/measured_js", "sensor_msgs/msg/JointState")
        bag.add_topic(
            "/MTMR/measured_cp",
            "geometry_msgs/msg/PoseStamped",
            qos={"reliability": "best_effort", "depth": 5},
        )
        bag.add_topic("/MTMR/spatial/measured_cf", "geometry_msgs/msg/WrenchStamped")
        bag.add_topic("/MTMR/measured_cv", "geometry_msgs/msg/TwistStamped")
        bag.add_topic("/chatter", "std_msgs/msg/String")
        bag.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        for i in range(N_JS):
            stamp = 10**9 + i * 10**6  # simulation time: 1 s + i ms
            log = T0 + i * 10**6
            bag.write("/MTMR/measured_js", joint_state_cdr(stamp, *js_values(i)), log, log - 10)
            if i < N_OTHER:
                bag.write("/MTMR/measured_cp", pose_cdr(stamp, (i, 2.0 * i, -i)), log + 1)
                bag.write("/MTMR/spatial/measured_cf", wrench_cdr(stamp, (0.1 * i, 0, 1)), log + 2)
                bag.write("/MTMR/measured_cv", twist_cdr(stamp, (i, 0, 0), (0, 0, -i)), log + 3)
                bag.write("/chatter", string_cdr(f"hello {i}"), log + 4)
                bag.write("/clock", clock_cdr(stamp), log + 5)


@pytest.fixture(scope="module")
def sample_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bags") / "sample.mcap"
    write_sample_bag(path)
    return path


# ------------------------------------------------------------------------------------------
# Schemas and QoS
# ------------------------------------------------------------------------------------------


def test_message_definition_appends_each_dependency_once():
    text = bags.message_definition("geometry_msgs/msg/PoseStamped")
    sections = text.split("\n" + "=" * 80 + "\n")
    headers = [s.splitlines()[0] for s in sections[1:]]
    assert headers == [
        "MSG: std_msgs/msg/Header",
        "MSG: builtin_interfaces/msg/Time",
        "MSG: geometry_msgs/msg/Pose",
        "MSG: geometry_msgs/msg/Point",
        "MSG: geometry_msgs/msg/Quaternion",
    ]
    assert "std_msgs/Header header" in sections[0]
    # JointState: Header then Time, nothing else (strings / float64[] are primitives)
    js = bags.message_definition("sensor_msgs/msg/JointState")
    assert js.count("MSG: ") == 2 and "MSG: builtin_interfaces/msg/Time" in js


def test_message_definition_unknown_type_is_a_clear_error():
    with pytest.raises(BagError, match="no_such_pkg/msg/Nope"):
        bags.message_definition("no_such_pkg/msg/Nope")
    with pytest.raises(BagError, match="expected 'pkg/msg/Type'"):
        bags.message_definition("JointState")


def test_qos_yaml_round_trip_and_rosbag2_keys():
    text = bags.qos_profiles_yaml({"reliability": "best_effort", "deadline": 1_500_000_000})
    (profile,) = yaml.safe_load(text)
    assert list(profile) == [
        "history",
        "depth",
        "reliability",
        "durability",
        "deadline",
        "lifespan",
        "liveliness",
        "liveliness_lease_duration",
        "avoid_ros_namespace_conventions",
    ]
    assert profile["reliability"] == "best_effort"
    assert profile["deadline"] == {"sec": 1, "nsec": 500_000_000}
    assert profile["lifespan"] == {"sec": 9223372036, "nsec": 854775807}
    assert bags.parse_qos_profiles(text) == [profile]


# ------------------------------------------------------------------------------------------
# Round trip through three independent readers
# ------------------------------------------------------------------------------------------


def test_file_layout_is_rosbag2_mcap(sample_bag):
    with open(sample_bag, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    assert len(summary.chunk_indexes) > 5
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    qos = {
        c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"])
        for c in summary.channels.values()
    }
    assert qos["/MTMR/measured_cp"][0]["reliability"] == "best_effort"
    assert qos["/MTMR/measured_cp"][0]["depth"] == 5
    assert qos["/MTMR/measured_js"][0]["reliability"] == "reliable"
    info = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    assert info["storage_identifier"] == "mcap"
    assert info["version"] == 9
    assert info["message_count"] == N_JS + 5 * N_OTHER
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == (N_JS - 1) * 10**6
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    assert counts["/MTMR/measured_js"] == N_JS and counts["/clock"] == N_OTHER
    assert summary.statistics.message_count == N_JS + 5 * N_OTHER


def test_our_reader_decodes_every_field(sample_bag):
    bag = read_bag(sample_bag)
    assert bag.complete and not bag.truncated
    js = bag.topic("/MTMR/measured_js")
    assert js.count == N_JS and js.names == JOINTS
    expected = np.array([js_values(i) for i in range(N_JS)])  # (N, 3, 7)
    np.testing.assert_array_equal(js.position, expected[:, 0])
    np.testing.assert_array_equal(js.velocity, expected[:, 1])
    np.testing.assert_array_equal(js.effort, expected[:, 2])
    np.testing.assert_allclose(js.stamp, 1.0 + np.arange(N_JS) * 1e-3, rtol=0, atol=1e-12)
    np.testing.assert_allclose(js.t, (T0 + np.arange(N_JS) * 10**6) * 1e-9, rtol=0, atol=1e-6)
    cp = bag.topic("/MTMR/measured_cp")
    i = np.arange(N_OTHER)
    np.testing.assert_array_equal(cp.position, np.column_stack([i, 2.0 * i, -i]))
    np.testing.assert_array_equal(cp.orientation, np.tile([0.0, 0, 0, 1], (N_OTHER, 1)))
    cf = bag.topic("/MTMR/spatial/measured_cf")
    np.testing.assert_array_equal(cf.force[:, 0], 0.1 * i)
    np.testing.assert_array_equal(cf.torque, np.zeros((N_OTHER, 3)))
    cv = bag.topic("/MTMR/measured_cv")
    np.testing.assert_array_equal(cv.linear[:, 0], i)
    np.testing.assert_array_equal(cv.angular[:, 2], -i)
    chatter = bag.topic("/chatter")
    assert [m.data for m in chatter.messages] == [f"hello {k}" for k in range(N_OTHER)]
    np.testing.assert_allclose(bag.topic("/clock").clock, 1.0 + i * 1e-3, atol=1e-12)
    assert bag.topics["/MTMR/measured_cp"].qos[0]["reliability"] == "best_effort"


def test_mcap_ros2_decodes_the_same_values(sample_bag):
    seen: dict[str, list] = {}
    for m in read_ros2_messages(str(sample_bag)):
        seen.setdefault(m.channel.topic, []).append(m)
    assert len(seen["/MTMR/measured_js"]) == N_JS
    for i, m in enumerate(seen["/MTMR/measured_js"]):
        position, velocity, effort = js_values(i)
        assert list(m.ros_msg.position) == position
        assert list(m.ros_msg.velocity) == velocity
        assert list(m.ros_msg.effort) == effort
        assert list(m.ros_msg.name) == JOINTS
        assert m.log_time_ns == T0 + i * 10**6 and m.publish_time_ns == T0 + i * 10**6 - 10
    for i, m in enumerate(seen["/MTMR/measured_cp"]):
        p = m.ros_msg.pose.position
        assert (p.x, p.y, p.z) == (i, 2.0 * i, -i)
    assert [m.ros_msg.data for m in seen["/chatter"]] == [f"hello {k}" for k in range(N_OTHER)]
    assert [m.ros_msg.wrench.force.x for m in seen["/MTMR/spatial/measured_cf"]] == [
        0.1 * k for k in range(N_OTHER)
    ]


def test_rosbags_anyreader_decodes_the_same_values(sample_bag):
    with AnyReader([sample_bag]) as reader:
        by_topic: dict[str, list] = {}
        for connection, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            by_topic.setdefault(connection.topic, []).append((timestamp, msg))
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
    js = by_topic["/MTMR/measured_js"]
    assert len(js) == N_JS
    for i, (timestamp, msg) in enumerate(js):
        assert timestamp == T0 + i * 10**6
        np.testing.assert_array_equal(msg.position, js_values(i)[0])
        np.testing.assert_array_equal(msg.effort, js_values(i)[2])
        assert msg.header.stamp.nanosec == (i * 10**6) % 10**9
    assert [m.data for _t, m in by_topic["/chatter"]] == [f"hello {k}" for k in range(N_OTHER)]
    assert [m.twist.angular.z for _t, m in by_topic["/MTMR/measured_cv"]] == [
        -k for k in range(N_OTHER)
    ]
    assert qos["/MTMR/measured_cp"].reliability.name == "BEST_EFFORT"
    assert qos["/MTMR/measured_js"].depth == 1000


def test_ragged_joint_states_fall_back_to_per_message_parse(tmp_path):
    path = tmp_path / "ragged.mcap"
    with BagWriter(path) as bag:
        bag.add_topic("/j", "sensor_msgs/msg/JointState")
        bag.write("/j", joint_state_cdr(0, [1.0, 2.0], [], [3.0], names=["a", "b"]), 1)
        bag.write("/j", joint_state_cdr(5, [4.0], [5.0], [], names=["long_name"]), 2)
    js = read_bag(path).topic("/j")
    np.testing.assert_array_equal(js.position, [[1.0, 2.0], [4.0, np.nan]])
    np.testing.assert_array_equal(js.velocity, [[np.nan], [5.0]])
    np.testing.assert_array_equal(js.effort, [[3.0], [np.nan]])
    np.testing.assert_allclose(js.stamp, [0.0, 5e-9])


def test_reader_is_fast_enough(tmp_path):
    """>= 50,000 JointState messages/s through read_bag + topic()."""
    n = 50_000
    template = joint_state_cdr(0, *js_values(1))
    path = tmp_path / "big.mcap"
    with BagWriter(path, chunk_size=1 << 20) as bag:
        bag.add_topic("/MTMR/measured_js", "sensor_msgs/msg/JointState")
        for i in range(n):
            bag.write("/MTMR/measured_js", template, T0 + i * 10**6)
    start = time.perf_counter()
    js = read_bag(path).topic("/MTMR/measured_js")
    rate = n / (time.perf_counter() - start)
    assert js.position.shape == (n, 7)
    assert rate >= 50_000, f"reader: {rate:.0f} msg/s"


# ------------------------------------------------------------------------------------------
# Truncated files
# ------------------------------------------------------------------------------------------


def _messages_per_chunk(path: Path) -> list[tuple[int, int]]:
    """(end offset of the chunk record, messages in it), with mcap's own readers."""
    data = path.read_bytes()
    with open(path, "rb") as f:
        chunk_indexes = make_reader(f).get_summary().chunk_indexes
    out = []
    for index in chunk_indexes:
        start, end = index.chunk_start_offset, index.chunk_start_offset + index.chunk_length
        records = StreamReader(io.BytesIO(data[start:end]), skip_magic=True).records
        count = 0
        with contextlib.suppress(EndOfFile):  # a lone chunk has no footer
            for record in records:
                count += isinstance(record, Message)
        out.append((end, count))
    return out


# ------------------------------------------------------------------------------------------
# Errors
# ------------------------------------------------------------------------------------------


def test_bad_files_raise_one_clear_error(sample_bag, tmp_path):
    cases = {
        "missing.mcap": (None, "no such file"),
        "empty.mcap": (b"", "empty file"),
        "magic_only.mcap": (sample_bag.read_bytes()[:8], "truncated before the MCAP header"),
        "half_header.mcap": (sample_bag.read_bytes()[:20], "truncated before the MCAP header"),
        "text.mcap": (b"this is not a bag\n" * 10, "not an MCAP file"),
    }
    for name, (content, problem) in cases.items():
        path = tmp_path / name
        if content is not None:
            path.write_bytes(content)
        with pytest.raises(BagError) as info:
            read_bag(path)
        assert str(path) in str(info.value) and problem in str(info.value)
    # header and schema records, but the first chunk cut short
    first_chunk_end = _messages_per_chunk(sample_bag)[0][0]
    path = tmp_path / "first_chunk_cut.mcap"
    path.write_bytes(sample_bag.read_bytes()[: first_chunk_end - 10])
    with pytest.raises(BagError, match="truncated before the first complete chunk"):
        read_bag(path)


def test_missing_topic_names_file_and_topic(sample_bag):
    with pytest.raises(BagError, match=r"sample\.mcap: missing topics /KUKA/measured_cp"):
        read_bag(sample_bag, topics=["/MTMR/measured_js", "/KUKA/measured_cp"])
    bag = read_bag(sample_bag, topics=["/MTMR/measured_js"])
    assert list(bag.topics) == ["/MTMR/measured_js"]
    with pytest.raises(BagError, match="no topic /MTMR/measured_cp"):
        bag.topic("/MTMR/measured_cp")


def test_writer_rejects_bad_input(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        BagWriter(tmp_path / "no_dir" / "x.mcap")
    with pytest.raises(BagError, match="is a directory"):
        BagWriter(tmp_path)
    path = tmp_path / "w.mcap"
    with BagWriter(path) as bag:
        with pytest.raises(BagError, match="expected 'pkg/msg/Type'"):
            bag.add_topic("/a", "JointState")
        with pytest.raises(BagError, match="invalid topic name"):
            bag.add_topic("no_slash", "std_msgs/msg/String")
        bag.add_topic("/a", "std_msgs/msg/String")
        with pytest.raises(BagError, match="already added as std_msgs/msg/String"):
            bag.add_topic("/a", "sensor_msgs/msg/JointState")
        with pytest.raises(BagError, match="topic /b was not added"):
            bag.write("/b", string_cdr("x"), 0)
        with pytest.raises(BagError, match="must be bytes"):
            bag.write("/a", "text", 0)
        with pytest.raises(BagError, match="negative timestamp"):
            bag.write("/a", string_cdr("x"), -1)
        bag.write("/a", string_cdr("x"), 5)
    with pytest.raises(BagError, match="bag is closed"):
        bag.write("/a", string_cdr("y"), 6)
    with pytest.raises(BagError, match="file exists"):
        BagWriter(path)
    assert read_bag(path).topic("/a").messages[0].data == "x"


def test_module_imports_without_rclpy():
    code = (
        "import sys, dvrk_impedance.bags, dvrk_impedance.experiments.metrics;"
        " print('rclpy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    env = dict(os.environ, PYTHONPROFILEIMPORTTIME="1")
    err = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", "import dvrk_impedance.bags"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    ).stderr
    line = next(x for x in err.splitlines() if x.rstrip().endswith("dvrk_impedance.bags"))
    cumulative_us = int(line.split("|")[1])
    assert cumulative_us < 500_000, line
