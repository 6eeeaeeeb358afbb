"""Bag throughput: BagWriter write rate, read_bag decode rate, and dvrk-record loss over DDS.

    .venv/bin/python bench/bags.py [--messages 200000] [--dds-seconds 3] [--no-dds]

Targets: BagWriter.write <= 2 us CPU per message (the in-process engine writes ~6 a 1 ms step);
reader >= 50,000 JointState msg/s; recorder loses nothing at 4 topics x 1 kHz.
Also: the same stream with 1 kHz log times (chunks closed every 0.2 s, as recorded) and the
rate of dvrk-reindex on it cut in half.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

READER_TARGET = 50_000  # JointState msg/s
WRITE_TARGET_US = 2.0  # CPU us per BagWriter.write, chunk closes and file end included
DDS_TOPICS = 4
DDS_RATE = 1000  # Hz per topic


def joint_state_messages(count: int) -> list[bytes]:
    """``count`` distinct JointState CDR messages of 7 joints (as the simulator publishes)."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    msg = JointState(name=[f"MTMR_joint_{j}" for j in range(7)])
    out = []
    for i in range(count):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * 1_000_000, 10**9)
        msg.position = [0.001 * i + j for j in range(7)]
        msg.velocity = [0.01 * j for j in range(7)]
        msg.effort = [-0.1 * j for j in range(7)]
        out.append(serialize_message(msg))
    return out


def bench_write_cost(messages: list[bytes], workdir: Path, repeats: int = 5) -> None:
    """CPU time per BagWriter.write as the in-process engine writes: 6 topics a 1 ms step
    (default chunking: 0.2 s chunks), best of ``repeats`` (process time: the machine is shared)."""
    from dvrk_impedance.bags import BagWriter

    topics = [f"/MTMR/t{k}" for k in range(6)]
    steps = 10_000
    best = float("inf")
    for k in range(repeats):
        with BagWriter(workdir / f"cost{k}.mcap", overwrite=True) as bag:
            for topic in topics:
                bag.add_topic(topic, "sensor_msgs/msg/JointState")
            start = time.process_time()
            for i in range(steps):
                t = 1_700_000_000_000_000_000 + i * 10**6
                data = messages[i % len(messages)]
                for topic in topics:
                    bag.write(topic, data, t)
            bag.close()
            best = min(best, time.process_time() - start)
    per_message = best / (steps * len(topics)) * 1e6
    print(
        f"BagWriter.write us per message {per_message:10.2f} us  target <= {WRITE_TARGET_US:g}  "
        f"ratio {WRITE_TARGET_US / per_message:.2f}  ({len(topics)} topics x {steps} steps "
        f"at 1 kHz, CPU time, best of {repeats})"
    )


def bench_files(n: int, workdir: Path) -> None:
    from dvrk_impedance.bags import BagWriter, read_bag

    messages = joint_state_messages(1000)
    bench_write_cost(messages, workdir)
    path = workdir / "bench.mcap"
    start = time.perf_counter()
    with BagWriter(path, overwrite=True) as bag:
        bag.add_topic("/MTMR/measured_js", "sensor_msgs/msg/JointState")
        for i in range(n):
            bag.write("/MTMR/measured_js", messages[i % 1000], 1_700_000_000_000_000_000 + i)
    write_rate = n / (time.perf_counter() - start)
    size = path.stat().st_size

    start = time.perf_counter()
    js = read_bag(path).topic("/MTMR/measured_js")
    read_rate = n / (time.perf_counter() - start)
    assert js.position.shape == (n, 7)

    print(
        f"BagWriter: {n} JointState ({len(messages[0])} B CDR, 7 joints) -> "
        f"{size / 1e6:.1f} MB zstd MCAP"
    )
    print(
        f"  write: {write_rate:>10,.0f} msg/s  "
        f"({write_rate / (DDS_TOPICS * DDS_RATE):.0f}x the 4 x 1 kHz stream)"
    )
    print(
        f"  read:  {read_rate:>10,.0f} msg/s  "
        f"(target {READER_TARGET:,}: {read_rate / READER_TARGET:.1f}x)"
    )
    bench_recorded(messages, n, workdir)


def bench_recorded(messages: list[bytes], n: int, workdir: Path) -> None:
    """As recorded: 1 kHz log times, so chunks close every 0.2 s (200 messages); then repair."""
    from dvrk_impedance.bags import BagWriter, read_bag
    from dvrk_impedance.bags.reindex import reindex

    path = workdir / "recorded.mcap"
    start = time.perf_counter()
    with BagWriter(path, overwrite=True) as bag:
        bag.add_topic("/MTMR/measured_js", "sensor_msgs/msg/JointState")
        for i in range(n):
            t = 1_700_000_000_000_000_000 + i * 10**6
            bag.write("/MTMR/measured_js", messages[i % 1000], t)
    write_rate = n / (time.perf_counter() - start)
    start = time.perf_counter()
    read_bag(path).topic("/MTMR/measured_js")
    read_rate = n / (time.perf_counter() - start)
    cut = workdir / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # as a SIGKILL leaves it
    start = time.perf_counter()
    repaired = reindex(cut, workdir / "cut.reindexed.mcap", overwrite=True)
    reindex_rate = repaired.message_count / (time.perf_counter() - start)
    size = path.stat().st_size / 1e6
    print(f"1 kHz log times ({n / 1000:g} s recorded, 0.2 s chunks): {size:.1f} MB")
    print(f"  write: {write_rate:>10,.0f} msg/s   read: {read_rate:>10,.0f} msg/s")
    print(
        f"  dvrk-reindex of the file cut in half: {repaired.message_count} messages recovered, "
        f"{reindex_rate:,.0f} msg/s"
    )


PUBLISHER = textwrap.dedent(
    """
    import sys, time
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from sensor_msgs.msg import JointState

    ns, seconds, rate = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [
        (node.create_publisher(JointState, ns + "/measured_js", qos), JointState),
        (node.create_publisher(JointState, ns + "/servo_jf", qos), JointState),
        (node.create_publisher(PoseStamped, ns + "/measured_cp", qos), PoseStamped),
        (node.create_publisher(WrenchStamped, ns + "/spatial/measured_cf", qos), WrenchStamped),
    ]
    give_up = time.monotonic() + 20
    while any(p.get_subscription_count() == 0 for p, _ in pubs) and time.monotonic() < give_up:
        time.sleep(0.01)
    js = JointState(name=[f"j{k}" for k in range(7)], position=[0.0] * 7, velocity=[0.0] * 7,
                    effort=[0.0] * 7)
    msgs = [js, js, PoseStamped(), WrenchStamped()]
    published, late = 0, 0
    t0 = time.perf_counter()
    for i in range(int(seconds * rate)):
        deadline = t0 + i / rate  # absolute deadlines: no drift
        wait = deadline - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        else:
            late += wait < -0.001
        for (pub, _), msg in zip(pubs, msgs):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * 10**6, 10**9)
            pub.publish(msg)
            published += 1
    elapsed = time.perf_counter() - t0
    acked = all(p.wait_for_all_acked(Duration(seconds=5)) for p, _ in pubs)
    print(published, f"{published / elapsed:.0f}", late, acked, flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    """
)


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_dds(seconds: float, workdir: Path) -> bool:
    from dvrk_impedance.bags import read_bag

    scripts = [
        folder / "dvrk-record"
        for folder in (Path(sys.executable).parent, Path(sys.prefix) / "lib" / "dvrk_impedance")
        if (folder / "dvrk-record").exists()
    ]
    record_cmd = (
        [str(scripts[0])] if scripts else [sys.executable, "-m", "dvrk_impedance.ros.record"]
    )
    env = dict(os.environ, ROS_DOMAIN_ID=str(os.getpid() % 100 + 1))
    ns = f"/bench{os.getpid()}"
    out = workdir / "dds.mcap"
    recorder = subprocess.Popen(
        [
            *record_cmd,
            "--namespace",
            ns,
            "-o",
            str(out),
            "--overwrite",
            "--discovery-period",
            "0.1",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        publisher = subprocess.run(
            [sys.executable, "-c", PUBLISHER, ns, str(seconds), str(DDS_RATE)],
            env=env,
            capture_output=True,
            text=True,
            timeout=seconds + 60,
        )
        if publisher.returncode != 0:
            print(publisher.stderr, file=sys.stderr)
            return False
        recorder_cpu = cpu_seconds(recorder.pid)
        recorder.send_signal(signal.SIGINT)
        recorder.communicate(timeout=30)
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.communicate()
    published, pub_rate, late, acked = publisher.stdout.split()
    published = int(published)
    bag = read_bag(out)
    received = bag.message_count
    lost = published - received
    print(
        f"DDS: {DDS_TOPICS} topics x {DDS_RATE} Hz for {seconds:g} s -> dvrk-record "
        f"(publisher {float(pub_rate):,.0f} msg/s, {late} late ticks, all acked: {acked})"
    )
    print(
        f"  published {published}, recorded {received}, lost {lost} "
        f"({100 * lost / published:.3f} %; target 0: {'met' if lost == 0 else 'MISSED'})"
    )
    for name, info in sorted(bag.topics.items()):
        print(f"    {name}: {info.count}")
    print(
        f"  recorder CPU: {recorder_cpu:.2f} s for {seconds:g} s of traffic "
        f"({100 * recorder_cpu / seconds:.0f} % of one core, including start-up)"
    )
    return lost == 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=200_000)
    parser.add_argument("--dds-seconds", type=float, default=3.0)
    parser.add_argument("--no-dds", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bench_files(args.messages, Path(tmp))
        ok = True if args.no_dds else bench_dds(args.dds_seconds, Path(tmp))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
