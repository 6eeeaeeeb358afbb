"""dvrk-record: record ROS 2 topics, as received (serialized CDR), into an MCAP bag.

    dvrk-record /MTMR/measured_js /MTMR/servo_jf          # named topics
    dvrk-record --namespace /MTMR /clock -o run.mcap      # everything under /MTMR, plus /clock

Topics are subscribed once a publisher makes their type known (the graph is re-checked every
``--discovery-period`` s), with ``raw=True`` so the bytes go to :class:`~.bags.BagWriter`
untouched. log_time is the middleware's receive time, publish_time the sender's source time.
SIGINT / SIGTERM drain what is queued, finalise the file (summary + footer) and print the path
and per-topic counts. A SIGKILL leaves every chunk written so far readable: chunks close every
``--chunk-span`` s of log time (0.2), so the loss is under that; ``dvrk-reindex`` then repairs the
file for readers that need the summary. All file logic lives in :mod:`dvrk_impedance.bags`.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from dvrk_impedance.bags import BagError, BagWriter
from dvrk_impedance.errors import EXIT_BAD_INPUT
from dvrk_impedance.ros.common import message_class, set_fifo


def qos_to_dict(profile: Any) -> dict[str, Any]:
    """rclpy QoSProfile -> the rosbag2 QoS keys used by :func:`~.bags.qos_profiles_yaml`."""

    def policy(value: Any) -> str:
        return getattr(value, "name", str(value)).lower()

    return {
        "history": policy(profile.history),
        "depth": int(profile.depth),
        "reliability": policy(profile.reliability),
        "durability": policy(profile.durability),
        "deadline": int(profile.deadline.nanoseconds),
        "lifespan": int(profile.lifespan.nanoseconds),
        "liveliness": policy(profile.liveliness),
        "liveliness_lease_duration": int(profile.liveliness_lease_duration.nanoseconds),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def default_path(name: str) -> Path:
    return Path("bags") / f"{name}_{datetime.now().strftime('%Y%m%d-%H%M%S')}.mcap"


class Recorder:
    """Subscribes to the selected topics of ``node`` and writes every message to ``writer``.

    :param topics: absolute topic names to record once they appear.
    :param namespaces: record every topic under these prefixes ('/' = all topics).
    :param depth: subscription history depth (reliable, keep-last): large enough not to drop
        a burst while the executor is busy writing a chunk.
    """

    def __init__(
        self,
        node: Any,
        writer: BagWriter,
        topics: list[str],
        namespaces: list[str],
        depth: int = 1000,
    ):
        self.node = node
        self.writer = writer
        self.topics = set(topics)
        self.namespaces = [ns.rstrip("/") + "/" for ns in namespaces]
        self.depth = depth
        self.subscriptions: dict[str, Any] = {}
        self.received = 0
        self.error: Exception | None = None

    def _wanted(self, topic: str) -> bool:
        return topic in self.topics or any(topic.startswith(ns) for ns in self.namespaces)

    def _subscription_qos(self, topic: str) -> tuple[Any, list[dict[str, Any]]]:
        """Strictest QoS every current publisher is compatible with, like rosbag2, and the
        publishers' offered profiles (for the bag metadata)."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        offered = [info.qos_profile for info in self.node.get_publishers_info_by_topic(topic)]
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = bool(offered) and all(
            q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered
        )
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        return qos, [qos_to_dict(q) for q in offered] or [qos_to_dict(qos)]

    def discover(self) -> None:
        """Subscribe to wanted topics that appeared since the last call."""
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscriptions or not self._wanted(topic):
                continue
            if len(types) != 1:
                self.node.get_logger().warning(f"{topic}: {len(types)} types {types}, skipped")
                continue
            msg_type = types[0]
            try:
                msg_class = message_class(msg_type)
            except (ImportError, AttributeError, ValueError):
                self.node.get_logger().warning(f"{topic}: type {msg_type} not installed, skipped")
                self.subscriptions[topic] = None
                continue
            qos, offered = self._subscription_qos(topic)
            self.writer.add_topic(topic, msg_type, offered)
            self.subscriptions[topic] = self.node.create_subscription(
                msg_class, topic, self._callback(topic), qos, raw=True
            )
            print(f"dvrk-record: subscribed {topic} [{msg_type}]", file=sys.stderr, flush=True)

    def _callback(self, topic: str) -> Any:
        write = self.writer.write

        def on_message(data: bytes, info: dict[str, Any]) -> None:
            self.received += 1
            if self.error is not None:
                return
            try:
                write(topic, data, info["received_timestamp"], info["source_timestamp"])
            except (BagError, OSError) as exc:  # disk full, ...: stop recording, keep the file
                self.error = exc

        return on_message


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dvrk-record", description="Record ROS 2 topics into an MCAP bag (rosbag2 layout)."
    )
    parser.add_argument("topics", nargs="*", help="topics to record, e.g. /MTMR/measured_js")
    parser.add_argument(
        "-n",
        "--namespace",
        action="append",
        default=[],
        help="record every topic under this namespace (repeatable), e.g. /MTMR",
    )
    parser.add_argument("-a", "--all", action="store_true", help="record every topic")
    parser.add_argument("-o", "--output", help="bag path (default bags/<name>_<timestamp>.mcap)")
    parser.add_argument("--name", default="run", help="name for the default path (run)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing file")
    parser.add_argument("--qos-depth", type=int, default=1000, help="subscription depth (1000)")
    parser.add_argument(
        "--discovery-period", type=float, default=0.5, help="graph re-check period, s (0.5)"
    )
    parser.add_argument(
        "--chunk-size", type=int, default=256 * 1024, help="uncompressed bytes per chunk"
    )
    parser.add_argument(
        "--chunk-span",
        type=float,
        default=0.2,
        help="write a chunk once it spans this much log time, s (0.2): what a crash can lose",
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="middleware threads under SCHED_FIFO (needs CAP_SYS_NICE): receive times stay "
        "sub-ms on a loaded machine; the executor thread keeps normal priority",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    topics = [t if t.startswith("/") else f"/{t}" for t in args.topics]
    namespaces = (
        ["/"] if args.all else [n if n.startswith("/") else f"/{n}" for n in args.namespace]
    )
    if not topics and not namespaces:
        print("dvrk-record: error: give topics, --namespace NS or --all", file=sys.stderr)
        return EXIT_BAD_INPUT
    path = Path(args.output) if args.output else default_path(args.name)
    if not args.output:
        path.parent.mkdir(parents=True, exist_ok=True)
    try:
        writer = BagWriter(
            path,
            chunk_size=args.chunk_size,
            chunk_span=args.chunk_span,
            overwrite=args.overwrite,
            background=True,  # a chunk's compression never holds up the subscriptions
        )
    except BagError as exc:
        print(f"dvrk-record: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT

    stop = False

    def request_stop(signum: int, _frame: Any) -> None:
        nonlocal stop
        stop = True

    # our handlers, installed before the slow rclpy import so an early SIGINT still closes the
    # file; rclpy's own would shut the context down before the drain below
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    # --realtime: threads created from here on (the middleware's receive threads, stamping
    # received_timestamp) inherit SCHED_FIFO; this thread drops back once the node exists
    realtime = args.realtime and set_fifo(True, "dvrk-record")
    rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("dvrk_record", start_parameter_services=False)
    if realtime:
        set_fifo(False, "dvrk-record")
    # Not EventsExecutor: with raw (serialized) subscriptions its spin_once raises
    # "SystemError: null argument to internal routine" (rclpy 7.1.6).
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    recorder = Recorder(node, writer, topics, namespaces, depth=args.qos_depth)
    print(f"dvrk-record: recording to {path}", file=sys.stderr, flush=True)
    try:
        recorder.discover()
        node.create_timer(args.discovery_period, recorder.discover)
        while not stop and recorder.error is None:
            executor.spin_once(timeout_sec=0.1)
        # drain what is already queued in our readers: spin until 50 ms pass without a message
        deadline = time.monotonic() + 2.0
        count, quiet_since = recorder.received, time.monotonic()
        while recorder.error is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            if recorder.received != count:
                count, quiet_since = recorder.received, time.monotonic()
            elif time.monotonic() - quiet_since > 0.05:
                break
    finally:
        writer.close()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    print(f"bag: {path}")
    for topic, count in writer.message_counts.items():
        print(f"  {topic}: {count}")
    print(f"total: {writer.message_count}")
    if recorder.error is not None:
        print(f"dvrk-record: error: {recorder.error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
