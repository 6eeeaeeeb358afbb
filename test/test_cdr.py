"""Our CDR bytes are the DDS wire bytes: published by rclpy, taken raw, compared."""

import random
from pathlib import Path

import pytest
from crtk_msgs.msg import OperatingState
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String

from dvrk_impedance.bags import cdr

rng = random.Random(3)
OPERATING_STATE = (
    Path(__file__).resolve().parents[1] / "interfaces/crtk_msgs/msg/OperatingState.msg"
)


def joint_state():
    m = JointState(
        name=[f"joint_{i}" for i in range(rng.randint(0, 7))],
        position=[rng.random() for _ in range(rng.randint(0, 7))],
        velocity=[rng.random() for _ in range(rng.randint(0, 2))],
        effort=[rng.random() for _ in range(rng.randint(0, 7))],
    )
    m.header.frame_id = "MTMR_base"[: rng.randint(0, 9)]
    m.header.stamp.sec, m.header.stamp.nanosec = rng.randint(0, 99), rng.randint(0, 999_999_999)
    return m


def pose_stamped():
    m = PoseStamped()
    m.header.frame_id = "KUKA_base"[: rng.randint(0, 9)]
    m.pose.position.x, m.pose.orientation.w = rng.random(), rng.random()
    return m


def twist_stamped():
    m = TwistStamped()
    m.twist.linear.y, m.twist.angular.z = rng.random(), rng.random()
    return m


def wrench_stamped():
    m = WrenchStamped()
    m.header.frame_id = "b"
    m.wrench.force.z, m.wrench.torque.x = rng.random(), rng.random()
    return m


def string():
    return String(data="warning " * rng.randint(0, 3))


def boolean():
    return Bool(data=rng.random() < 0.5)


def operating_state():
    m = OperatingState(state=rng.choice(["DISABLED", "ENABLED", "FAULT", ""]))
    m.is_homed, m.is_busy = rng.random() < 0.5, rng.random() < 0.5
    m.header.stamp.sec, m.header.frame_id = rng.randint(0, 99), "MTMR"[: rng.randint(0, 4)]
    return m


def clock():
    m = Clock()
    m.clock.sec, m.clock.nanosec = rng.randint(0, 99), rng.randint(0, 999_999_999)
    return m


MAKERS = [joint_state, pose_stamped, twist_stamped, wrench_stamped, string, boolean, clock]
MAKERS += [operating_state]


@pytest.mark.parametrize("make", MAKERS, ids=[m.__name__ for m in MAKERS])
def test_serialize_equals_the_dds_wire_bytes(peer, make):
    msg_class = type(make())
    received = []
    topic = f"/cdr_{make.__name__}"
    peer.node.create_subscription(msg_class, topic, received.append, 100, raw=True)
    publisher = peer.node.create_publisher(msg_class, topic, 100)
    peer.spin_until(lambda: publisher.get_subscription_count() > 0, 10, "the raw subscription")
    sent = [make() for _ in range(20)]
    for msg in sent:
        publisher.publish(msg)
    peer.spin_until(lambda: len(received) == len(sent), 10, "the messages")
    for msg, wire in zip(sent, received, strict=True):
        assert cdr.serialize(msg) == wire
    # And a strict reader takes them: rosbags' own decoder and encoder give the bytes back.
    typestore = get_typestore(Stores.ROS2_JAZZY)
    typestore.register(
        get_types_from_msg(OPERATING_STATE.read_text(), "crtk_msgs/msg/OperatingState")
    )
    for msg in sent:
        data, msg_type = cdr.serialize(msg), cdr.message_type(msg)
        assert typestore.serialize_cdr(typestore.deserialize_cdr(data, msg_type), msg_type) == data


def test_read_joint_state_gives_the_message_rclpy_sent():
    """The controller's hot-path reader against rclpy's own serialization of random states
    (names, lengths and frames varying; a stream's next state with the names it repeats and
    arrays of other lengths, as the reader's names cache sees it), and bytes that are no
    JointState refused."""
    from rclpy.serialization import serialize_message

    from dvrk_impedance.bags.schemas import BagError

    for _ in range(200):
        first = joint_state()
        again = joint_state()
        again.header.frame_id, again.name = first.header.frame_id, first.name
        for m in (first, again):
            stamp_ns, names, q, v, effort = cdr.read_joint_state(serialize_message(m))
            assert stamp_ns == m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            assert names == list(m.name)
            assert q.tolist() == list(m.position) and v.tolist() == list(m.velocity)
            assert effort.tolist() == list(m.effort)
    with pytest.raises(BagError, match="not a sensor_msgs/JointState"):
        cdr.read_joint_state(serialize_message(String(data="x" * 40)))


def test_the_compiled_joint_state_reader_reads_what_the_reference_reads_or_nothing():
    """The nodes' compiled reader (measured_js, servo_jf) against `cdr.read_joint_state`: a
    message of the stream it learnt comes out in the receiver's order exactly as the
    reference reads it; anything else (new names, another length, a missing field, a
    non-finite value, an effort beyond its limit, cut bytes) is left to the reference path."""
    import numpy as np

    from dvrk_impedance.model.robot_terms import _compiled

    ours = [f"joint_{k}" for k in range(7)]
    sent = [ours[k] for k in (3, 0, 6, 1, 5, 2, 4)]  # the publisher's order
    order = np.array([sent.index(n) for n in ours], dtype=np.int32)
    limit = np.full(7, 5.0)

    def message(names=sent, position=None, velocity=None, effort=None, frame_id="MTMR_base"):
        m = JointState(name=list(names))
        m.header.frame_id = frame_id
        m.header.stamp.sec, m.header.stamp.nanosec = rng.randint(0, 99), rng.randint(0, 10**9 - 1)
        m.position = [rng.uniform(-3, 3) for _ in names] if position is None else position
        m.velocity = [rng.uniform(-3, 3) for _ in names] if velocity is None else velocity
        m.effort = [rng.uniform(-4.9, 4.9) for _ in names] if effort is None else effort
        return cdr.serialize(m, "sensor_msgs/msg/JointState")

    reader = _compiled.JointStateReader(7, "pv", limit)
    first = message()
    assert reader.read(first) is None  # nothing learnt yet
    assert reader.learn(first, order)
    for _ in range(50):
        data = message()
        stamp, names, *fields = cdr.read_joint_state(data)
        got = reader.read(data)
        assert got is not None and got[0] == stamp
        for mine, theirs in zip(got[1:], fields, strict=True):
            assert np.array_equal(mine, theirs[order])  # bit for bit, in our order

    nan, big = [float("nan")] + [0.0] * 6, [0.0] * 6 + [5.5]
    refused = {
        "other names": message(names=ours),
        "another frame_id": message(frame_id="MTML_base"),
        "six positions": message(position=[0.0] * 6),
        "no velocity (required)": message(velocity=[]),
        "a NaN position": message(position=nan),
        "an infinite velocity": message(velocity=[float("inf")] * 7),
        "an effort beyond its limit": message(effort=big),
    }
    for what, data in refused.items():
        assert reader.read(data) is None, what
    data = message()
    for cut in range(len(data)):
        assert reader.read(data[:cut]) is None, f"cut at {cut} of {len(data)} bytes"
    # No effort is fine when only positions and velocities are required; the empty field
    # stays empty. Learnt in the sender's own order (no names), read as sent.
    got = reader.read(message(effort=[]))
    assert got is not None and got[3].size == 0
    plain = _compiled.JointStateReader(7, "e")
    unnamed = message(names=[], position=[], velocity=[], effort=[1.0] * 7)
    assert plain.learn(unnamed)  # no order: the values are in ours
    assert np.array_equal(plain.read(unnamed)[3], np.ones(7))
    with pytest.raises(ValueError, match="letters of 'pve'"):
        _compiled.JointStateReader(7, "px")
