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
