"""dvrk-record / dvrk-replay over real DDS (Fast DDS), each test in its own ROS_DOMAIN_ID."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from conftest import new_domain
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dvrk_impedance.bags import BagWriter, read_bag
from dvrk_impedance.experiments.runner import executable

RECORD = executable("dvrk-record")
REPLAY = executable("dvrk-replay")
NS = f"/t{os.getpid()}"  # topic prefix unique to this test run
JOINTS = [f"joint_{i}" for i in range(7)]


def shm_ports(domain: int) -> list[str]:
    """Fast DDS shared-memory port files belonging to ``domain`` (ports 7400 + 250 d ...)."""
    low = 7400 + 250 * domain
    found = []
    for name in os.listdir("/dev/shm"):
        match = re.fullmatch(r"(?:sem\.)?fastrtps_port(\d+)(?:_el|_mutex)?", name)
        if match and low <= int(match.group(1)) < low + 250:
            found.append(name)
    return found


def shm_mapped(pid: int) -> set[str]:
    """Fast DDS segments (not port files) process ``pid`` has mapped, with their ``_el``."""
    maps = Path(f"/proc/{pid}/maps").read_text().split()
    found = {p for p in maps if re.fullmatch(r"/dev/shm/fastrtps_[0-9a-f]{16}", p)}
    return found | {f"{p}_el" for p in found}


@contextlib.contextmanager
def ros_node(domain: int, name: str):
    """An rclpy node in its own context on ``domain``, shut down on exit."""
    context = Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name, context=context, start_parameter_services=False)
    try:
        yield node
    finally:
        node.destroy_node()
        context.try_shutdown()


class Proc:
    """A node subprocess on ``domain``, stopped with SIGINT (then killed) on exit."""

    def __init__(self, args: list[str], domain: int, env: dict[str, str] | None = None):
        env = dict(os.environ, **(env or {}), ROS_DOMAIN_ID=str(domain))
        self.popen = subprocess.Popen(
            args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.stdout = self.stderr = ""

    def stop(self, timeout: float = 20.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
        return self.wait(timeout)

    def wait(self, timeout: float) -> int:
        try:
            self.stdout, self.stderr = self.popen.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.stdout, self.stderr = self.popen.communicate()
            raise
        return self.popen.returncode

    def __enter__(self) -> Proc:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.popen.poll() is None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.stop(timeout=10)
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.communicate()


@pytest.fixture
def domain():
    domain_id = new_domain()
    before = set(shm_ports(domain_id))  # a killed process of another run may have left some
    yield domain_id
    deadline = time.monotonic() + 3.0  # Fast DDS removes its segments as participants close
    while set(shm_ports(domain_id)) - before and time.monotonic() < deadline:
        time.sleep(0.05)
    assert sorted(set(shm_ports(domain_id)) - before) == [], "Fast DDS shared-memory files left"


def wait_until(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


def joint_state(i: int) -> JointState:
    msg = JointState(name=JOINTS)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + i // 1000, (i % 1000) * 1_000_000
    msg.position = [float(i) + 0.1 * j for j in range(7)]
    msg.velocity = [float(-i)] * 7
    msg.effort = [0.5 * j for j in range(7)]
    return msg


def pose(i: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = float(i), 2.0 * i, -1.0
    msg.pose.orientation.w = 1.0
    return msg


# ------------------------------------------------------------------------------------------


def test_record_named_topics_and_namespace(tmp_path, domain):
    """Every published message is in the bag, exactly once, with its values, in order."""
    n_js, n_pose, n_other = 500, 200, 50
    js_topic, pose_topic, other_topic = f"{NS}/rec/measured_js", f"{NS}/extra/pose", f"{NS}/x"
    out = tmp_path / "rec.mcap"
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    with ros_node(domain, "test_publisher") as node:
        js_pub = node.create_publisher(JointState, js_topic, qos)
        pose_pub = node.create_publisher(PoseStamped, pose_topic, qos)
        other_pub = node.create_publisher(String, other_topic, qos)
        args = [*RECORD, "--namespace", f"{NS}/rec", pose_topic, "-o", str(out)]
        with Proc([*args, "--discovery-period", "0.1"], domain) as recorder:
            wait_until(
                lambda: js_pub.get_subscription_count() and pose_pub.get_subscription_count(),
                20,
                "the recorder to subscribe",
            )
            for i in range(n_js):
                js_pub.publish(joint_state(i))
                if i < n_pose:
                    pose_pub.publish(pose(i))
                if i < n_other:
                    other_pub.publish(String(data=f"ignored {i}"))
            for pub in (js_pub, pose_pub):
                assert pub.wait_for_all_acked(Duration(seconds=10))
            assert recorder.stop() == 0, recorder.stderr
            assert other_pub.get_subscription_count() == 0  # not under the namespace
    assert str(out) in recorder.stdout and f"{js_topic}: {n_js}" in recorder.stdout

    bag = read_bag(out)
    assert bag.complete
    assert set(bag.topics) == {js_topic, pose_topic}
    js = bag.topic(js_topic)
    assert js.count == n_js and js.names == JOINTS
    i = np.arange(n_js)
    np.testing.assert_array_equal(js.position, i[:, None] + 0.1 * np.arange(7)[None, :])
    np.testing.assert_array_equal(js.velocity, np.repeat(-i[:, None], 7, axis=1))
    np.testing.assert_allclose(js.stamp, 100 + i * 1e-3, atol=1e-9)
    assert np.all(np.diff(js.t_ns) >= 0)  # receive order
    assert np.all(js.publish_t <= js.t + 1e-6)  # source time before receive time
    cp = bag.topic(pose_topic)
    assert cp.count == n_pose
    np.testing.assert_array_equal(cp.position[:, 0], np.arange(n_pose))
    assert bag.topics[js_topic].qos[0]["reliability"] == "reliable"


def _source_bag(path: Path) -> list[tuple[str, int, bytes]]:
    """60 JointState + 20 PoseStamped at irregular times 3..25 ms apart; returns them in order."""
    rng = np.random.default_rng(7)
    log_ns = 1_700_000_000_000_000_000 + np.cumsum(rng.integers(3_000_000, 25_000_000, size=80))
    messages = []
    with BagWriter(path) as bag:
        bag.add_topic(f"{NS}/play/measured_js", "sensor_msgs/msg/JointState")
        bag.add_topic(f"{NS}/play/measured_cp", "geometry_msgs/msg/PoseStamped")
        for k, t in enumerate(log_ns):
            if k % 4 == 3:
                topic, data = f"{NS}/play/measured_cp", serialize_message(pose(k))
            else:
                topic, data = f"{NS}/play/measured_js", serialize_message(joint_state(k))
            bag.write(topic, data, int(t))
            messages.append((topic, int(t), data))
    return messages


def _recorded(path: Path) -> list[tuple[str, int, bytes]]:
    bag = read_bag(path)
    items = [(m.topic, m.log_time, m.data) for name in bag.topics for m in bag.raw_messages(name)]
    return sorted(items, key=lambda m: m[1])


def _interval_errors(source_ns: list[int], recorded_ns: list[int], rate: float) -> np.ndarray:
    """|recorded offset from its first message - source offset / rate| per message, s."""
    src = (np.array(source_ns) - source_ns[0]) / rate
    rec = np.array(recorded_ns) - recorded_ns[0]
    return np.abs(rec - src) * 1e-9


# Timing is checked on the re-recorded log (receive) times. Both nodes run with --realtime
# (SCHED_FIFO for the replay and for the recorder's middleware threads): on a loaded 2-core
# machine a normal-priority thread wakes up 1-3 ms late now and then. Each attempt is strict
# (every message within TOLERANCE); a rare VM stall gets up to TIMING_ATTEMPTS tries, while a
# systematic error (drift from accumulated sleeps, a wrong rate) fails every attempt.
TIMING_ATTEMPTS = 3
# About 1 ms on a quiet machine; a loaded 2-core CI machine measured 2.3 ms at best of three
# attempts and up to 5.5 ms. A drift or a wrong rate grows over the bag's seconds, far past this.
TOLERANCE = 10e-3  # s


def record_replay(workdir: Path, domain: int, record: list[str], replay: list[str]):
    """Run dvrk-record, then dvrk-replay to completion, then stop the recorder.

    Returns (recorded bag path, replay stdout)."""
    out = workdir / f"replayed_{len(list(workdir.glob('replayed_*.mcap')))}.mcap"
    rec_args = [*RECORD, *record, "-o", str(out), "--discovery-period", "0.1", "--realtime"]
    with Proc(rec_args, domain) as rec:
        replay_args = [*REPLAY, *replay, "--wait-subscribers", "1", "--delay", "0.5", "--realtime"]
        with Proc(replay_args, domain) as rp:
            assert rp.wait(timeout=30) == 0, rp.stderr
        assert rec.stop() == 0, rec.stderr
    return out, rp.stdout


@pytest.mark.wall_clock
def test_replay_timing(tmp_path, domain):
    """Replayed messages arrive complete, in order, each within TOLERANCE of its original
    offset (every attempt strict; a systematic error fails all three)."""
    source = _source_bag(tmp_path / "source.mcap")
    worst = []
    for _attempt in range(TIMING_ATTEMPTS):
        out, stdout = record_replay(
            tmp_path, domain, ["-n", f"{NS}/play"], [str(tmp_path / "source.mcap")]
        )
        assert f"published: {len(source)}" in stdout
        recorded = _recorded(out)
        assert [(topic, data) for topic, _t, data in recorded] == [(t, d) for t, _l, d in source]
        errors = _interval_errors([t for _, t, _ in source], [t for _, t, _ in recorded], 1.0)
        worst.append(errors.max())
        if errors.max() < TOLERANCE:
            break
    assert min(worst) < TOLERANCE, (
        f"max timing error per attempt, ms: {np.round(np.array(worst) * 1e3, 3)}"
    )


def test_replay_rate_offset_filter_remap_clock(tmp_path, domain):
    """--rate 2 --start-offset 0.2 --topics --remap --clock."""
    source = _source_bag(tmp_path / "source.mcap")
    js_src = [(t, d) for topic, t, d in source if topic.endswith("measured_js")]
    start = source[0][1] + 200_000_000
    expected = [(t, d) for t, d in js_src if t >= start]
    replay_args = [
        str(tmp_path / "source.mcap"),
        "--rate",
        "2.0",
        "--start-offset",
        "0.2",
        "--topics",
        f"{NS}/play/measured_js",
        "--remap",
        f"{NS}/play/measured_js:={NS}/remapped/js",
        "--clock",
    ]
    worst = []
    for _attempt in range(TIMING_ATTEMPTS):
        out, _stdout = record_replay(
            tmp_path, domain, ["-n", f"{NS}/remapped", "/clock"], replay_args
        )
        bag = read_bag(out)
        assert set(bag.topics) == {f"{NS}/remapped/js", "/clock"}
        replayed = bag.raw_messages(f"{NS}/remapped/js")
        assert [m.data for m in replayed] == [d for _t, d in expected]
        clocks = [m.clock.sec * 10**9 + m.clock.nanosec for m in bag.topic("/clock").messages]
        assert clocks[0] == expected[0][0]  # bag log time of the first replayed message
        assert set(clocks) <= {t for t, _ in expected} and len(clocks) >= len(expected) // 2
        assert np.all(np.diff(clocks) >= 10_000_000)  # at most 100 Hz in bag time
        errors = _interval_errors([t for t, _ in expected], [m.log_time for m in replayed], 2.0)
        worst.append(errors.max())
        if errors.max() < TOLERANCE:
            break
    assert min(worst) < TOLERANCE, (
        f"max timing error per attempt, ms: {np.round(np.array(worst) * 1e3, 3)}"
    )


def test_replay_of_a_cut_bag_warns_and_plays_what_was_recovered(tmp_path, domain):
    """A crash-cut bag is replayed, its complete chunks, with a warning naming dvrk-reindex."""
    full = tmp_path / "full.mcap"
    with BagWriter(full, chunk_size=2048) as bag:
        bag.add_topic(f"{NS}/cut/measured_js", "sensor_msgs/msg/JointState")
        for i in range(300):
            bag.write(f"{NS}/cut/measured_js", serialize_message(joint_state(i)), 10**9 + i * 10**5)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    recovered = read_bag(cut).message_count
    assert 0 < recovered < 300
    results = {}
    for path in (cut, full):
        with Proc([*REPLAY, str(path)], domain) as rp:
            assert rp.wait(timeout=60) == 0, rp.stderr
        results[path.name] = rp
    assert f"published: {recovered}" in results["cut.mcap"].stdout
    warning = results["cut.mcap"].stderr
    assert "dvrk-replay: warning:" in warning and str(cut) in warning
    assert "truncated" in warning and f"dvrk-reindex {cut}" in warning
    assert "published: 300" in results["full.mcap"].stdout
    assert "warning" not in results["full.mcap"].stderr


def test_sigkilled_recorder_keeps_all_but_the_last_quarter_second(tmp_path, domain):
    """dvrk-record killed mid-recording keeps every message it received but the last < 0.25 s.

    The publisher sends 1.7 s of messages, waits until the recorder has acknowledged all and
    has had a second to write them, then the recorder is SIGKILLed: the reference for "what it
    wrote" is the publisher's own count and clock."""
    topic, out = f"{NS}/kill/measured_js", tmp_path / "killed.mcap"
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    sent_at: list[int] = []  # wall time of each publish, ns; index = the message's position
    args = [*RECORD, topic, "-o", str(out), "--discovery-period", "0.1"]
    with ros_node(domain, "test_publisher") as node:
        pub = node.create_publisher(JointState, topic, qos)
        with Proc(args, domain) as rec:
            wait_until(lambda: pub.get_subscription_count(), 20, "the recorder to subscribe")
            start = time.monotonic()
            while time.monotonic() - start < 1.7:  # past several 0.2 s chunk spans
                pub.publish(joint_state(len(sent_at)))
                sent_at.append(time.time_ns())
                time.sleep(0.002)
            assert pub.wait_for_all_acked(Duration(seconds=10))
            time.sleep(1.0)
            assert rec.popen.poll() is None, rec.stderr
            segments = shm_mapped(rec.popen.pid)
            rec.popen.send_signal(signal.SIGKILL)
            assert rec.wait(timeout=10) == -signal.SIGKILL
    # a killed participant cannot unlink its Fast DDS files: its segments, and the port files
    # of this test's own domain (every other participant of it has closed)
    for path in [*segments, *(f"/dev/shm/{name}" for name in shm_ports(domain))]:
        with contextlib.suppress(FileNotFoundError):
            os.remove(path)
    bag = read_bag(out)
    assert bag.truncated and not bag.complete
    js = bag.topic(topic)
    # a prefix of what was published, in order
    np.testing.assert_array_equal(js.position[:, 0], np.arange(js.count))
    lost = (sent_at[-1] - sent_at[js.count - 1]) * 1e-9
    assert lost < 0.25, f"lost the last {lost:.3f} s ({len(sent_at) - js.count} messages)"
