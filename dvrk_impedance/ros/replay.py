"""dvrk-replay BAG: publish a bag's messages (serialized CDR, untouched) with their timing.

Message i is published at the absolute deadline ``wall0 + (log_time_i - start) / rate`` on a
monotonic clock, so sleep overshoot never accumulates. Options: ``--rate``,
``--start-offset``, ``--loop``, ``--topics``, ``--remap old:=new``, ``--clock`` (publish
rosgraph_msgs/Clock carrying the bag's log time), ``--wait-subscribers`` / ``--delay``
(let readers match first, as reliable samples sent before a match are not delivered).

A truncated bag (a recording killed before it closed: no summary, no footer) is replayed, all
its complete chunks, with a warning on stderr that names it and suggests ``dvrk-reindex``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Callable
from typing import Any

from dvrk_impedance.bags import BagError, RawMessage, read_bag
from dvrk_impedance.errors import EXIT_BAD_INPUT
from dvrk_impedance.ros.common import message_class, set_fifo

# s: sleep until this close to a deadline, then busy-wait, since a sleeping process wakes up
# late on a loaded machine; under SCHED_FIFO (--realtime) wake-ups are prompt and it can be small
SPIN_WAIT = 1e-3
SPIN_WAIT_REALTIME = 5e-5


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dvrk-replay", description="Replay an MCAP bag with its original timing."
    )
    parser.add_argument("bag", help="bag file (.mcap) or rosbag2 directory")
    parser.add_argument("--rate", type=float, default=1.0, help="time scale factor (1.0)")
    parser.add_argument(
        "--start-offset", type=float, default=0.0, help="skip the first S seconds of the bag"
    )
    parser.add_argument("--loop", action="store_true", help="replay until interrupted")
    parser.add_argument("--topics", nargs="+", help="only these topics (bag names)")
    parser.add_argument(
        "--remap", action="append", default=[], metavar="OLD:=NEW", help="rename a topic"
    )
    parser.add_argument("--clock", action="store_true", help="publish /clock from log time")
    parser.add_argument(
        "--clock-rate", type=float, default=100.0, help="max /clock rate in bag time, Hz (100)"
    )
    parser.add_argument(
        "--wait-subscribers",
        type=int,
        default=0,
        metavar="N",
        help="wait until every publisher has N subscribers (up to --wait-timeout)",
    )
    parser.add_argument("--wait-timeout", type=float, default=10.0, help="s (10)")
    parser.add_argument("--delay", type=float, default=0.0, help="s to wait before playing (0)")
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="run under SCHED_FIFO (needs CAP_SYS_NICE) for sub-ms timing on a loaded machine",
    )
    return parser


def _make_realtime() -> float:
    """Switch this process to SCHED_FIFO; returns the busy-wait margin to use."""
    return SPIN_WAIT_REALTIME if set_fifo(True, "dvrk-replay") else SPIN_WAIT


def _parse_remaps(items: list[str]) -> dict[str, str]:
    remaps = {}
    for item in items:
        old, sep, new = item.partition(":=")
        if not sep or not old or not new:
            raise BagError(f"--remap {item!r}: expected OLD:=NEW")
        remaps[old] = new
    return remaps


def _publisher_qos(profiles: list[dict[str, Any]]) -> Any:
    """Reliable / transient-local only if the recorded publishers offered it, depth 1000."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    best_effort = any(p.get("reliability") == "best_effort" for p in profiles)
    latched = bool(profiles) and all(p.get("durability") == "transient_local" for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1000,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _sleep_until(deadline: float, stopped: Any, spin: float = SPIN_WAIT) -> bool:
    """Wait for perf_counter() >= deadline; False if ``stopped()`` became true meanwhile."""
    while True:
        remaining = deadline - time.perf_counter()
        if stopped():
            return False
        if remaining <= 0:
            return True
        if remaining > spin:
            time.sleep(min(remaining - spin, 0.1))  # wake up for signals at least at 10 Hz


def _load(args: argparse.Namespace) -> tuple[Any, list[RawMessage], dict[str, Any], int]:
    """(bag, messages to play in log-time order, message class per topic, start log time ns);
    BagError naming what is wrong."""
    if args.rate <= 0:
        raise BagError(f"--rate must be > 0, got {args.rate}")
    bag = read_bag(args.bag, args.topics)
    try:
        classes = {name: message_class(info.msg_type) for name, info in bag.topics.items()}
    except (ImportError, AttributeError, ValueError) as exc:
        raise BagError(f"{args.bag}: message type not installed ({exc})") from None
    messages = sorted(
        (m for name in bag.topics for m in bag.raw_messages(name)), key=lambda m: m.log_time
    )
    if not messages:
        raise BagError(f"{bag.path}: no messages to replay")
    start_ns = messages[0].log_time + int(args.start_offset * 1e9)
    messages = [m for m in messages if m.log_time >= start_ns]
    if not messages:
        raise BagError(f"{bag.path}: no messages after --start-offset {args.start_offset}")
    return bag, messages, classes, start_ns


def _wait_for_subscribers(
    publishers: list[Any], count: int, timeout: float, stopped: Callable[[], bool]
) -> None:
    give_up = time.monotonic() + timeout
    while not stopped() and time.monotonic() < give_up:
        if all(p.get_subscription_count() >= count for p in publishers):
            return
        time.sleep(0.01)


def _play(
    node: Any,
    args: argparse.Namespace,
    loaded: tuple,
    remaps: dict[str, str],
    stopped: Callable[[], bool],
    spin: float,
) -> dict[str, int]:
    """Publish the messages at their deadlines (see the module docstring); counts per topic."""
    from rclpy.duration import Duration

    bag, messages, classes, start_ns = loaded
    counts = dict.fromkeys(bag.topics, 0)
    publishers = {
        name: node.create_publisher(
            classes[name], remaps.get(name, name), _publisher_qos(bag.topics[name].qos)
        )
        for name in bag.topics
    }
    clock_pub = None
    if args.clock:
        from rosgraph_msgs.msg import Clock

        clock_pub = node.create_publisher(Clock, "/clock", 10)
        clock_msg = Clock()
    if args.wait_subscribers > 0:
        waiting = [*publishers.values(), *([clock_pub] if clock_pub else [])]
        _wait_for_subscribers(waiting, args.wait_subscribers, args.wait_timeout, stopped)
    if args.delay > 0:
        _sleep_until(time.perf_counter() + args.delay, stopped)
    clock_period_ns = int(1e9 / args.clock_rate) if args.clock_rate > 0 else 0
    last_clock_ns = None
    while not stopped():
        wall0 = time.perf_counter()
        for msg in messages:
            deadline = wall0 + (msg.log_time - start_ns) * 1e-9 / args.rate
            if not _sleep_until(deadline, stopped, spin):
                break
            if clock_pub is not None and (
                last_clock_ns is None or msg.log_time - last_clock_ns >= clock_period_ns
            ):
                clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(msg.log_time, 10**9)
                clock_pub.publish(clock_msg)
                last_clock_ns = msg.log_time
            publishers[msg.topic].publish(msg.data)
            counts[msg.topic] += 1
        if not args.loop:
            break
        last_clock_ns = None
    for publisher in publishers.values():  # let reliable readers get the tail
        publisher.wait_for_all_acked(Duration(seconds=2))
    return counts


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        remaps = _parse_remaps(args.remap)
        loaded = _load(args)
    except BagError as exc:
        print(f"dvrk-replay: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    bag = loaded[0]
    if bag.truncated:
        print(
            f"dvrk-replay: warning: {bag.path} is truncated (no summary / footer: the recording "
            f"did not close); replaying the {bag.message_count} messages of its complete chunks. "
            f"`dvrk-reindex {bag.path}` repairs it for other readers.",
            file=sys.stderr,
            flush=True,
        )

    stop = False

    def request_stop(signum: int, _frame: Any) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGINT, request_stop)  # ours, not rclpy's: finish cleanly
    signal.signal(signal.SIGTERM, request_stop)

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    spin = _make_realtime() if args.realtime else SPIN_WAIT  # before init: DDS threads inherit
    rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("dvrk_replay", start_parameter_services=False)
    try:
        counts = _play(node, args, loaded, remaps, lambda: stop, spin)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    for name, count in counts.items():
        print(f"  {remaps.get(name, name)}: {count}")
    print(f"published: {sum(counts.values())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
