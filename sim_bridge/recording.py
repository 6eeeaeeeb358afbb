"""In-process MCAP recording of the simulator's own traffic (no rclpy at import)."""

from __future__ import annotations


class Recording:
    """The simulator's own traffic, written in-process to an MCAP bag (rosbag2 layout): every
    state it published and every command it received, so a lockstep run's record is complete
    whatever the load. Log times are simulated time; `record_topics` entries ("topic" or
    "topic:pkg/msg/Type") are recorded raw as they arrive. Thread-safe: in realtime the
    physics thread writes the states while the executor's thread writes the commands it
    receives (the bag writer is not: a chunk compressed in one thread while the other appended
    to it stopped the simulator with a BufferError)."""

    def __init__(self, node, path: str):
        from dvrk_impedance.bags import BagWriter
        from dvrk_impedance.bags.cdr import serialize

        # Our serializer, not rclpy's: its bytes are the wire's (rclpy pads differently).
        self._serialize = serialize
        self.node, self.path = node, path
        # Full chunks compressed and written on the writer's thread: never a stall of the
        # physics thread's period (a chunk's zstd took milliseconds there).
        self.writer = _LockedWriter(BagWriter(path, background=True))
        self.topic_of = {}  # id(publisher) -> topic
        self.type_of = {}
        self.now_ns = 0
        self.pending = {}

    def subscribe(self, extra: list[str]) -> None:
        """Also record other nodes' topics, raw as they arrive ("topic" or
        "topic:pkg/msg/Type"; without a type, once the graph shows it). Topics already
        recorded as our own are not subscribed twice."""
        for entry in extra:
            topic, _, msg_type = entry.partition(":")
            if topic not in self.type_of:
                self.pending[topic] = msg_type or None
        self._subscribe_pending()
        if self.pending:
            self.node.create_timer(0.2, self._subscribe_pending)

    def add(self, topic: str, msg_type: str, publisher=None) -> None:
        """Record `topic` (messages of `msg_type`, "pkg/msg/Type"); with its publisher, what
        goes through `write(publisher, ...)` lands on it."""
        if topic not in self.type_of:
            self.writer.add_topic(topic, msg_type)
            self.type_of[topic] = msg_type
        if publisher is not None:
            self.topic_of[id(publisher)] = topic

    def _subscribe_pending(self) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from dvrk_impedance.ros.common import message_class

        known = dict(self.node.get_topic_names_and_types())
        for topic, msg_type in list(self.pending.items()):
            msg_type = msg_type or (known.get(topic) or [None])[0]
            if msg_type is None:
                continue
            del self.pending[topic]
            self.add(topic, msg_type)
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
            self.node.create_subscription(
                message_class(msg_type),
                topic,
                lambda data, topic=topic: self.writer.write(topic, data, self.now_ns),
                qos,
                raw=True,
            )

    def write(self, publisher_or_topic, msg, t_ns: int) -> None:
        """One message (an rclpy message, or its CDR bytes as published or received)."""
        self.now_ns = t_ns
        topic = self.topic_of.get(id(publisher_or_topic), publisher_or_topic)
        data = msg if isinstance(msg, bytes) else self._serialize(msg, self.type_of[topic])
        self.writer.write(topic, data, t_ns)

    def close(self) -> dict:
        return self.writer.close()


class _LockedWriter:
    """A BagWriter's add_topic, write, add_metadata and close under one lock (the writer is not
    thread-safe); what the simulator's threads and its /tf recorder write through."""

    def __init__(self, writer):
        import threading

        self._writer, self._lock = writer, threading.Lock()

    def add_topic(self, *args, **kwargs):
        with self._lock:
            return self._writer.add_topic(*args, **kwargs)

    def write(self, *args, **kwargs) -> None:
        with self._lock:
            self._writer.write(*args, **kwargs)

    def add_metadata(self, *args, **kwargs) -> None:
        with self._lock:
            self._writer.add_metadata(*args, **kwargs)

    @property
    def message_counts(self) -> dict:
        with self._lock:
            return self._writer.message_counts

    def close(self) -> dict:
        """Close the bag; returns its message counts."""
        with self._lock:
            counts = dict(self._writer.message_counts)
            self._writer.close()
        return counts
