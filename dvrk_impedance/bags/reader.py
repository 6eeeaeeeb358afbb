"""Reading ROS 2 MCAP bags into numpy arrays, fast, and tolerant of a crash-cut tail.

Pure Python (no rclpy), so the recorder, the analysis and the tests share one implementation.
:func:`read_bag` makes one sequential pass over the file (:class:`~.scan.Scan`, no summary
needed) and decodes a topic's messages into arrays when asked (:mod:`~.cdr`). A file cut by a
crash yields every complete chunk and reports ``truncated``; ``dvrk-reindex`` rewrites such a
file for readers that need a summary.

Times: ``log_time`` / ``publish_time`` are integer nanoseconds (the recorder uses the receive
time, Unix epoch); reader arrays are float seconds.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.records import Channel, Schema

from dvrk_impedance.bags import cdr
from dvrk_impedance.bags.scan import Scan, resolve_path
from dvrk_impedance.bags.schemas import BagError, parse_qos_profiles

CDR_LE = b"\x00\x01"  # encapsulation id of little-endian plain CDR


@dataclass(frozen=True)
class RawMessage:
    """One serialized message: ``data`` is CDR, times are int ns, ``sequence`` the MCAP one."""

    topic: str
    msg_type: str
    log_time: int
    publish_time: int
    data: bytes
    sequence: int = 0


@dataclass
class TopicInfo:
    """What the bag says about a topic."""

    name: str
    msg_type: str
    count: int
    qos: list[dict[str, Any]]
    schema_text: str


def _msg_type_of(scan: Scan, channel: Channel) -> str:
    schema = scan.schema_of(channel)
    return schema.name if schema is not None else ""


def iter_raw_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[RawMessage]:
    """Serialized messages in file order (a truncated tail ends the iteration cleanly)."""
    scan = Scan(resolve_path(path), topics)
    for channel, seq, log_time, publish_time, data in scan.messages():
        msg_type = _msg_type_of(scan, channel)
        yield RawMessage(channel.topic, msg_type, log_time, publish_time, data, seq)


class TopicData:
    """All messages of one topic as arrays.

    Always: ``t`` (N,) log (receive) time in s, ``publish_t`` (N,) in s, ``t_ns`` (N,) int64
    log time in ns (exact; float s of Unix-epoch times resolve ~0.2 µs), ``count``,
    ``msg_type``. Per type (``stamp`` (N,) is the header stamp in s where there is a header):

    - JointState: ``names`` (n joint names), ``position`` / ``velocity`` / ``effort`` (N, n)
      in rad or m, rad/s or m/s, N·m or N;
    - PoseStamped: ``position`` (N, 3) m, ``orientation`` (N, 4) quaternion x, y, z, w;
    - WrenchStamped: ``force`` (N, 3) N, ``torque`` (N, 3) N·m;
    - TwistStamped: ``linear`` (N, 3) m/s, ``angular`` (N, 3) rad/s;
    - Clock: ``clock`` (N,) s; other types: ``messages`` (decoded objects, mcap_ros2).

    Messages are in log-time order. Fields are also reachable as attributes
    (``data.position``) or items (``data["position"]``).
    """

    def __init__(
        self, name: str, msg_type: str, t_ns: Any, publish_ns: Any, fields: dict[str, Any]
    ):
        self.name = name
        self.msg_type = msg_type
        self.t_ns = t_ns
        self.t = t_ns * 1e-9
        self.publish_t = publish_ns * 1e-9
        self.fields = fields

    @property
    def count(self) -> int:
        return len(self.t)

    def __len__(self) -> int:
        return self.count

    def __getattr__(self, key: str) -> Any:
        fields = self.__dict__.get("fields", {})
        if key in fields:
            return fields[key]
        raise AttributeError(
            f"topic {self.__dict__.get('name')} ({self.__dict__.get('msg_type')})"
            f" has no field {key!r}; fields: {sorted(fields)}"
        )

    def __getitem__(self, key: str) -> Any:
        return getattr(self, key)

    def __contains__(self, key: str) -> bool:
        return key in self.fields

    def __repr__(self) -> str:
        return f"TopicData({self.name!r}, {self.msg_type}, {self.count} messages)"


class Bag:
    """A bag loaded in memory: topic metadata plus raw messages, decoded per topic on demand.

    Attributes: ``path``; ``topics`` (name -> :class:`TopicInfo`); ``complete`` (footer found);
    ``truncated``; ``metadata`` (MCAP metadata records, name -> dict);
    ``start_ns`` / ``end_ns`` (first / last log time, int ns; None when empty) and
    ``start_time`` / ``end_time`` (the same in s).
    """

    def __init__(self, path: Path, scan: Scan, raw: dict[str, tuple[list, list, list]]):
        self.path = path
        self.complete = scan.complete
        self.truncated = scan.truncated
        self.metadata = scan.metadata
        self.size = scan.size
        self._raw = raw
        self._schemas: dict[str, Schema] = {}
        self._decoded: dict[str, TopicData] = {}
        self.topics: dict[str, TopicInfo] = {}
        for channel in scan.channels.values():
            if scan.wanted is not None and channel.topic not in scan.wanted:
                continue
            schema = scan.schema_of(channel)
            msg_type = schema.name if schema else ""
            if schema is not None:
                self._schemas[channel.topic] = schema
            qos = parse_qos_profiles(channel.metadata.get("offered_qos_profiles", ""))
            count = len(raw.get(channel.topic, ([], [], []))[0])
            self.topics[channel.topic] = TopicInfo(
                channel.topic, msg_type, count, qos, schema.data.decode() if schema else ""
            )
        times = [
            t
            for log_times, _p, _d in raw.values()
            for t in (log_times[0], log_times[-1])
            if log_times
        ]
        self.start_ns = min(times) if times else None
        self.end_ns = max(times) if times else None
        self.start_time = self.start_ns * 1e-9 if times else None
        self.end_time = self.end_ns * 1e-9 if times else None

    @property
    def duration(self) -> float:
        """Last minus first log time over all topics, s (0 for an empty bag)."""
        return 0.0 if self.start_ns is None else (self.end_ns - self.start_ns) * 1e-9

    @property
    def message_count(self) -> int:
        return sum(info.count for info in self.topics.values())

    def __contains__(self, topic: str) -> bool:
        return topic in self.topics

    def topic(self, name: str) -> TopicData:
        """Decoded arrays of one topic (see :class:`TopicData`); BagError if absent."""
        if name not in self.topics:
            have = ", ".join(sorted(self.topics)) or "none"
            raise BagError(f"{self.path}: no topic {name} (topics: {have})")
        if name not in self._decoded:
            self._decoded[name] = self._decode(name)
        return self._decoded[name]

    def _decode(self, name: str) -> TopicData:
        import numpy as np

        log_times, publish_times, datas = self._raw.get(name, ([], [], []))
        msg_type = self.topics[name].msg_type
        order = None
        if any(b < a for a, b in zip(log_times, log_times[1:], strict=False)):
            order = sorted(range(len(log_times)), key=log_times.__getitem__)
            log_times = [log_times[i] for i in order]
            publish_times = [publish_times[i] for i in order]
            datas = [datas[i] for i in order]
        t_ns = np.array(log_times, dtype=np.int64)
        publish_ns = np.array(publish_times, dtype=np.int64)
        fields: dict[str, Any] = {}
        if datas:
            try:
                if msg_type in cdr.FAST_TYPES and all(d[:2] == CDR_LE for d in datas):
                    fields = cdr.decode_fixed(msg_type, datas)
                elif name in self._schemas:
                    fields = cdr.decode_generic(self._schemas[name], datas)
            except (struct.error, UnicodeDecodeError, ValueError, IndexError) as exc:
                raise BagError(
                    f"{self.path}: topic {name}: cannot decode {msg_type} ({exc})"
                ) from None
        elif msg_type in cdr.FAST_TYPES:
            fields = {"stamp": np.empty(0)}
        return TopicData(name, msg_type, t_ns, publish_ns, fields)

    def log_times(self, name: str) -> Any:
        """(N,) log (receive) times of a topic in s, sorted, without decoding the messages."""
        import numpy as np

        if name not in self.topics:
            self.topic(name)  # raises the usual BagError
        return np.sort(np.array(self._raw.get(name, ([], [], []))[0], dtype=np.int64)) * 1e-9

    def raw_messages(self, name: str) -> list[RawMessage]:
        """Serialized messages of one topic in log-time order."""
        if name not in self.topics:
            self.topic(name)  # raises the usual BagError
        log_times, publish_times, datas = self._raw.get(name, ([], [], []))
        msg_type = self.topics[name].msg_type
        items = [
            RawMessage(name, msg_type, lt, pt, d)
            for lt, pt, d in zip(log_times, publish_times, datas, strict=True)
        ]
        return sorted(items, key=lambda m: m.log_time)

    def __repr__(self) -> str:
        state = "complete" if self.complete else "truncated"
        return (
            f"Bag({str(self.path)!r}, {len(self.topics)} topics, {self.message_count} "
            f"messages, {state})"
        )


def read_bag(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Bag:
    """Load a bag (complete, or truncated by a crash) for analysis.

    :param path: ``.mcap`` file, or a rosbag2 directory holding one; or a loaded :class:`Bag`,
        returned as it is (with its decoded topics: one read serves a check and a drawing).
    :param topics: only keep these topics; each must be in the bag.
    :raises BagError: missing, empty, non-MCAP, truncated before any chunk, corrupt, or lacking
        a requested topic.
    """
    if isinstance(path, Bag) and topics is None:
        return path
    path = resolve_path(path)
    wanted = None if topics is None else list(topics)
    scan = Scan(path, wanted)
    bag = Bag(path, scan, scan.by_topic())
    if wanted is not None:
        missing = [name for name in wanted if name not in bag.topics]
        if missing:
            have = ", ".join(sorted(c.topic for c in scan.channels.values())) or "none"
            raise BagError(f"{path}: missing topics {', '.join(missing)} (bag has: {have})")
    return bag
