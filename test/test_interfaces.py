"""The interface packages under interfaces/ (crtk_msgs, ambf_msgs, tf2_msgs), as ./dev builds them.

Every type imports with the fields of its .msg/.srv file, round-trips through rclpy's
serialisation, and crosses real DDS from a separate process started with nothing but the
venv's interpreter (no LD_LIBRARY_PATH, no AMENT_PREFIX_PATH, nothing sourced): the bytes
received are decoded a second time, independently of rclpy, by rosbags from the schema text
the bags module finds for the type.
"""

from __future__ import annotations

import base64
import contextlib
import importlib
import os
import random
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosidl_parser import definition

from dvrk_impedance.bags import message_definition

ROOT = Path(__file__).resolve().parents[1]
INTERFACES = ROOT / "interfaces"
PACKAGES = ("crtk_msgs", "ambf_msgs", "tf2_msgs")
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def interface_files(kind: str) -> list[Path]:
    return sorted(INTERFACES.glob(f"*/{kind}/*.{kind}"))


def interface_class(path: Path):
    """The generated class of interfaces/<pkg>/<kind>/<Name>.<kind>."""
    package, kind = path.parts[-3], path.parts[-2]
    return getattr(importlib.import_module(f"{package}.{kind}"), path.stem)


def declared_fields(text: str) -> list[str]:
    """Field names of a .msg text in order (constants and comments left out)."""
    names = []
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) >= 2 and "=" not in "".join(tokens):
            names.append(tokens[1])
    return names


def random_value(slot, rng: random.Random):
    """A random value of a rosidl slot type, exactly representable in the field's type."""
    if isinstance(slot, definition.NamespacedType):
        cls = getattr(importlib.import_module(".".join(slot.namespaces)), slot.name)
        return fill(cls(), rng)
    if isinstance(slot, definition.AbstractSequence):
        return [random_value(slot.value_type, rng) for _ in range(rng.randint(0, 4))]
    if isinstance(slot, definition.AbstractGenericString):
        return "".join(rng.choice("abcxyz _/") for _ in range(rng.randint(0, 12)))
    kind = slot.typename
    if kind == "boolean":
        return rng.random() < 0.5
    if kind in ("float", "double"):
        return rng.randint(-4000, 4000) / 64  # exact in float32
    bits = int(kind.removeprefix("u").removeprefix("int"))
    low = 0 if kind.startswith("u") else -(2 ** (bits - 1))
    return rng.randint(low, low + 2**bits - 1)


def fill(msg, rng: random.Random):
    for name, slot in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES, strict=True):
        setattr(msg, name, random_value(slot, rng))
    return msg


def plain(value):
    """rclpy messages and rosbags dataclasses alike as nested dicts and lists of numbers."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if hasattr(value, "__dataclass_fields__"):
        fields = [n for n in value.__dataclass_fields__ if not n.startswith("__")]
        return {name: plain(getattr(value, name)) for name in fields}
    if isinstance(value, (str, bytes)):
        return value
    if hasattr(value, "__len__"):
        return [plain(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return value.item()
    return value


def rosbags_decode(raw: bytes, msg_type: str):
    """Decode wire bytes with rosbags, its types built from message_definition(msg_type) alone."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(message_definition(msg_type), msg_type))
    return store.deserialize_cdr(raw, msg_type)


# ------------------------------------------------------------------------------------------
# types, fields, serialisation (no DDS)


@pytest.mark.parametrize("path", interface_files("msg"), ids=lambda p: f"{p.parts[-3]}/{p.stem}")
def test_message_has_the_fields_of_its_msg_file_and_round_trips(path):
    cls = interface_class(path)
    assert list(cls.get_fields_and_field_types()) == declared_fields(path.read_text())
    rng = random.Random(path.stem)
    for _ in range(5):
        msg = fill(cls(), rng)
        back = deserialize_message(serialize_message(msg), cls)
        assert back == msg and plain(back) == plain(msg)


@pytest.mark.parametrize("path", interface_files("srv"), ids=lambda p: f"{p.parts[-3]}/{p.stem}")
def test_service_has_the_fields_of_its_srv_file_and_round_trips(path):
    cls = interface_class(path)
    request_text, response_text = path.read_text().split("---")
    rng = random.Random(path.stem)
    for part, text in ((cls.Request, request_text), (cls.Response, response_text)):
        assert list(part.get_fields_and_field_types()) == declared_fields(text)
        msg = fill(part(), rng)
        assert deserialize_message(serialize_message(msg), part) == msg


def test_types_are_those_of_the_upstream_packages():
    """Names, order and types clients of the dVRK, AMBF and tf2 rely on (FACTS §2, §5)."""
    from ambf_msgs.msg import RigidBodyCmd, WorldCmd
    from crtk_msgs.msg import CartesianImpedance, OperatingState
    from crtk_msgs.srv import QueryInverseKinematics
    from tf2_msgs.msg import TFMessage

    assert OperatingState.get_fields_and_field_types() == {
        "header": "std_msgs/Header",
        "state": "string",
        "is_homed": "boolean",
        "is_busy": "boolean",
    }
    assert (
        list(CartesianImpedance.get_fields_and_field_types().values())[4:]
        == ["crtk_msgs/CartesianImpedanceHalfPlaneGains"] * 4
    )
    assert list(QueryInverseKinematics.Request.get_fields_and_field_types()) == ["cp", "jp"]
    assert list(QueryInverseKinematics.Response.get_fields_and_field_types()) == [
        "jp",
        "result",
        "message",
    ]
    assert (RigidBodyCmd.TYPE_FORCE, RigidBodyCmd.TYPE_POSITION, RigidBodyCmd.TYPE_VELOCITY) == (
        0,
        1,
        2,
    )
    assert WorldCmd.get_fields_and_field_types() == {
        "enable_step_throttling": "boolean",
        "step_clock": "boolean",
        "n_skip_steps": "uint8",
    }
    assert TFMessage.get_fields_and_field_types() == {
        "transforms": "sequence<geometry_msgs/TransformStamped>"
    }


def test_bag_schemas_are_found_for_the_built_types():
    text = message_definition("crtk_msgs/msg/CartesianImpedance")
    own = (INTERFACES / "crtk_msgs/msg/CartesianImpedance.msg").read_text()
    assert text.startswith(own)
    for dep in ("crtk_msgs/msg/CartesianImpedanceHalfPlaneGains", "std_msgs/msg/Header"):
        assert f"\nMSG: {dep}\n" in text
    state = message_definition("crtk_msgs/msg/OperatingState")
    assert state.startswith((INTERFACES / "crtk_msgs/msg/OperatingState.msg").read_text())
    assert "\nMSG: geometry_msgs/msg/TransformStamped\n" in message_definition(
        "tf2_msgs/msg/TFMessage"
    )


def test_colcon_finds_the_interfaces_and_orders_them_before_the_python_package():
    """What a ROS machine's `colcon build --base-paths <repo> <repo>/interfaces` does."""
    from argparse import Namespace

    from colcon_core.package_augmentation import augment_packages
    from colcon_core.package_discovery import discover_packages
    from colcon_core.package_identification import get_package_identification_extensions
    from colcon_core.topological_order import topological_order_packages

    args = Namespace(base_paths=[str(ROOT), str(INTERFACES)], paths=None)
    descriptors = discover_packages(args, get_package_identification_extensions())
    augment_packages(descriptors)  # reads package.xml dependencies
    order = [d.descriptor.name for d in topological_order_packages(descriptors)]
    assert sorted(order) == sorted([*PACKAGES, "dvrk_impedance"])
    assert order[-1] == "dvrk_impedance", order
    types = {d.name: d.type for d in descriptors}
    assert all(types[p] == "ros.ament_cmake" for p in PACKAGES), types


# ------------------------------------------------------------------------------------------
# over DDS, from a process that has only the venv's interpreter

RELAY = textwrap.dedent(
    """
    import base64, sys
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from ambf_msgs.msg import RigidBodyState
    from crtk_msgs.msg import OperatingState
    from crtk_msgs.srv import QueryForwardKinematics, TriggerOperatingState
    from tf2_msgs.msg import TFMessage

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    payload = [base64.b64decode(p) for p in sys.argv[1:]]
    rclpy.init()
    node = rclpy.create_node("interfaces_relay")
    sent = {}
    for (topic, cls), raw in zip(
        [("operating_state", OperatingState), ("ambf/env/base/State", RigidBodyState),
         ("tf", TFMessage)], payload):
        sent[topic] = deserialize_message(raw, cls)
        node.create_publisher(cls, topic, latched).publish(sent[topic])

    def trigger(request, response):
        response.operating_state = sent["operating_state"]
        return response

    def forward(request, response):
        response.cp = request.cp
        response.cp.position.x += sum(request.jp)
        response.result, response.message = True, f"{len(request.jp)} joints"
        return response

    node.create_service(TriggerOperatingState, "trigger_operating_state", trigger)
    node.create_service(QueryForwardKinematics, "query_cp", forward)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):  # SIGINT inside or outside a wait
        pass
    except RuntimeError:  # SIGINT while spin made its wait set: RCLError, context shut down
        if rclpy.ok():
            raise
    node.destroy_node()
    rclpy.try_shutdown()
    """
)


@pytest.fixture
def relay(ros_domain, tmp_path):
    """start(*messages): the relay process publishing them; stopped with SIGINT at the end."""
    procs = []

    def start(*messages):
        log = tmp_path / "relay.log"
        # A fresh shell's environment: the venv's interpreter must find the built packages and
        # their typesupport libraries by itself.
        env = {
            "PATH": "/usr/bin:/bin",
            "HOME": os.environ.get("HOME", "/root"),
            "ROS_DOMAIN_ID": str(ros_domain),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        }
        payload = [base64.b64encode(serialize_message(m)).decode() for m in messages]
        procs.append(
            subprocess.Popen(
                [sys.executable, "-c", RELAY, *payload],
                env=env,
                stdout=log.open("w"),
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        )
        procs[-1].log = log
        return procs[-1]

    yield start
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(20) == 0, proc.log.read_text()


class _Running:
    def __init__(self, proc):
        self.proc, self.name = proc, "relay"

    def running(self):
        return self.proc.poll() is None

    def output(self, tail: int = 1500):
        return self.proc.log.read_text()[-tail:]


def test_one_message_of_each_package_crosses_dds_from_a_bare_process(peer, relay):
    from ambf_msgs.msg import RigidBodyState
    from crtk_msgs.msg import OperatingState
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    rng = random.Random(11)
    sent = {
        "operating_state": fill(OperatingState(), rng),
        "ambf/env/base/State": fill(RigidBodyState(), rng),
        "tf": fill(TFMessage(), rng),
    }
    sent["tf"].transforms = [fill(TransformStamped(), rng) for _ in range(2)]
    proc = _Running(relay(*sent.values()))
    received: dict[str, bytes] = {}
    for topic, msg in sent.items():
        peer.node.create_subscription(
            type(msg), topic, lambda raw, t=topic: received.setdefault(t, raw), LATCHED, raw=True
        )
    peer.spin_until(
        lambda: len(received) == len(sent), 30, f"{sorted(sent)} from the relay", [proc]
    )
    for topic, msg in sent.items():
        cls = type(msg)
        msg_type = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
        assert deserialize_message(received[topic], cls) == msg, topic
        assert plain(rosbags_decode(received[topic], msg_type)) == plain(msg), topic


def test_crtk_services_answer_over_dds(peer, relay):
    from crtk_msgs.msg import OperatingState
    from crtk_msgs.srv import QueryForwardKinematics, TriggerOperatingState
    from geometry_msgs.msg import Pose

    state = OperatingState(state="ENABLED", is_homed=True, is_busy=False)
    state.header.frame_id = "MTMR"
    proc = _Running(relay(state))
    trigger = peer.node.create_client(TriggerOperatingState, "trigger_operating_state")
    query = peer.node.create_client(QueryForwardKinematics, "query_cp")
    peer.spin_until(
        lambda: trigger.service_is_ready() and query.service_is_ready(), 30, "services", [proc]
    )
    cp = Pose()
    cp.position.x, cp.orientation.w = 0.25, 1.0
    # A service is "ready" once its request reader matched ours; its response writer may
    # match our reader later, and a response sent before that is lost: ask again until
    # both have answered (the services have no state).
    asked = {}
    for _ in range(15):
        if "trigger" not in asked or not asked["trigger"].done():
            asked["trigger"] = trigger.call_async(TriggerOperatingState.Request())
        if "fk" not in asked or not asked["fk"].done():
            request = QueryForwardKinematics.Request(jp=[0.5, -0.125, 1.0], cp=cp)
            asked["fk"] = query.call_async(request)
        with contextlib.suppress(AssertionError):
            peer.spin_until(lambda: all(f.done() for f in asked.values()), 2.0, "answers")
            break
    peer.spin_until(lambda: all(f.done() for f in asked.values()), 1.0, "answers", [proc])
    answer, fk = asked["trigger"], asked["fk"]
    assert answer.result().operating_state == state
    result = fk.result()
    assert (result.cp.position.x, result.cp.orientation.w) == (0.25 + 1.375, 1.0)
    assert (result.result, result.message) == (True, "3 joints")
