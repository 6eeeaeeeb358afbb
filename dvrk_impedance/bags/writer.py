"""BagWriter: ROS 2 bags in MCAP, laid out as rosbag2's MCAP storage plugin writes them.

- profile ``ros2``; one schema per message type (:func:`~.schemas.message_definition`), one
  channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles``;
- zstd-compressed chunks; at close a ``rosbag2`` metadata record (``serialized_metadata``: the
  rosbag2 ``metadata.yaml`` content, version 9) and the usual summary and footer.

The records are written by :class:`~.mcap_stream.McapStream` (the bytes mcap's own Writer
writes, at ~1 us per message instead of ~20). Crash safety: every byte goes straight to the OS
(no user-space buffering) and only whole chunks are emitted, so a process killed with SIGKILL
leaves a file whose completed chunks :func:`~.reader.read_bag` reads (and ``dvrk-reindex``
repairs for other readers). A chunk is closed when it reaches ``chunk_size`` bytes or spans
``chunk_span`` seconds of log time, whichever comes first, which bounds what a kill loses.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dvrk_impedance.bags.mcap_stream import McapStream
from dvrk_impedance.bags.schemas import (
    BagError,
    message_definition,
    normalise_qos,
    qos_profiles_yaml,
    split_type,
)

LIBRARY = "dvrk_impedance.bags"
_NEVER = 1 << 64  # past any u64 log time: chunk_span=None never closes a chunk by time
_UNSET = -1  # before the first message: the first one sets when the chunk is due


@dataclass
class _TopicState:
    channel_id: int
    msg_type: str
    qos: list[dict[str, Any]]
    count: int = 0


class BagWriter:
    """Writes a ROS 2 MCAP bag (see module docstring for the layout).

    Usage::

        with BagWriter("run.mcap") as bag:
            bag.add_topic("/MTMR/measured_js", "sensor_msgs/msg/JointState")
            bag.write("/MTMR/measured_js", cdr_bytes, log_time_ns)

    :param path: output ``.mcap`` file; its directory must exist.
    :param chunk_size: uncompressed bytes per chunk before it is compressed and written.
    :param chunk_span: s of log time: a chunk is also written, whatever its size, by the first
        message logged this long after the last message already written, so a SIGKILL loses
        less than ``chunk_span`` of log time (0.2 s). ``None``: chunks by size only.
    :param overwrite: replace an existing file instead of raising :class:`BagError`.
    :param fsync: fsync after every chunk (survives power loss, not only process death).
    :param background: compress and write each full chunk on a worker thread while the caller
        fills the next (the in-process engine: its compiled periods release the GIL); a crash
        then loses at most one chunk more. Same bytes.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size: int = 256 * 1024,
        chunk_span: float | None = 0.2,
        overwrite: bool = False,
        fsync: bool = False,
        background: bool = False,
    ):
        self.path = Path(path)
        if chunk_size <= 0:
            raise BagError(f"{self.path}: chunk_size must be > 0, got {chunk_size}")
        if chunk_span is not None and not chunk_span > 0:
            raise BagError(f"{self.path}: chunk_span must be > 0 s or None, got {chunk_span}")
        if self.path.is_dir():
            raise BagError(f"{self.path}: is a directory, expected a .mcap file path")
        if not self.path.parent.is_dir():
            raise BagError(f"{self.path}: directory {self.path.parent} does not exist")
        if self.path.exists() and not overwrite:
            raise BagError(f"{self.path}: file exists (pass overwrite=True to replace it)")
        try:
            self._mcap = McapStream(
                self.path,
                chunk_size=chunk_size,
                profile="ros2",
                library=LIBRARY,
                overwrite=overwrite,
                fsync=fsync,
                background=background,
            )
        except OSError as exc:
            raise BagError(f"{self.path}: cannot open for writing ({exc.strerror})") from None
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _TopicState] = {}
        # int ns; the chunk in progress is written by the first message logged at _chunk_due
        self._chunk_span_ns = None if chunk_span is None else int(chunk_span * 1e9)
        self._chunk_due = _NEVER if chunk_span is None else _UNSET
        self._closed = False

    # -- context manager ---------------------------------------------------------------------
    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- topics ------------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type, in order of registration."""
        return {name: state.msg_type for name, state in self._topics.items()}

    @property
    def message_counts(self) -> dict[str, int]:
        """Topic name -> messages written so far."""
        return {name: state.count for name, state in self._topics.items()}

    @property
    def message_count(self) -> int:
        return sum(state.count for state in self._topics.values())

    def add_topic(
        self,
        topic: str,
        msg_type: str,
        qos: Sequence[Mapping[str, Any]] | Mapping[str, Any] | None = None,
        *,
        definition: str | None = None,
    ) -> int:
        """Register a topic; returns its channel id. Re-adding with the same type is a no-op.

        :param topic: absolute topic name, e.g. ``/MTMR/measured_js``.
        :param msg_type: ``pkg/msg/Type``; its .msg files must be installed unless
            ``definition`` (the full rosbag2 schema text) is given.
        :param qos: offered QoS profile(s) (dicts with rosbag2 keys); default :data:`DEFAULT_QOS`.
        """
        self._check_open()
        if not topic.startswith("/") or any(c.isspace() for c in topic):
            raise BagError(f"{self.path}: invalid topic name {topic!r} (must start with '/')")
        package, name = split_type(msg_type)
        msg_type = f"{package}/msg/{name}"
        if topic in self._topics:
            existing = self._topics[topic].msg_type
            if existing != msg_type:
                raise BagError(f"{self.path}: topic {topic} already added as {existing}")
            return self._topics[topic].channel_id
        if isinstance(qos, Mapping) or qos is None:
            qos = [qos]
        profiles = [normalise_qos(q) for q in qos]
        if msg_type not in self._schemas:
            text = definition if definition is not None else message_definition(msg_type)
            self._schemas[msg_type] = self._mcap.add_schema(
                name=msg_type, encoding="ros2msg", data=text.encode()
            )
        channel_id = self._mcap.add_channel(
            topic=topic,
            message_encoding="cdr",
            schema_id=self._schemas[msg_type],
            metadata={"offered_qos_profiles": qos_profiles_yaml(profiles)},
        )
        self._topics[topic] = _TopicState(channel_id, msg_type, profiles)
        return channel_id

    # -- messages ----------------------------------------------------------------------------
    def write(
        self,
        topic: str,
        data: bytes | bytearray | memoryview,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one serialized (CDR) message.

        :param data: CDR bytes including the 4-byte encapsulation header.
        :param log_time_ns: receive time, int ns (>= 0).
        :param publish_time_ns: send time, int ns; defaults to ``log_time_ns``.
        """
        # the per-message path of every bag, ~6 times a 1 ms step in-process: the checks that
        # cost nothing when passed (the bytes-like and u64 checks are McapStream's exceptions)
        if self._closed:
            self._check_open()
        state = self._topics.get(topic)
        if state is None:
            raise BagError(f"{self.path}: topic {topic} was not added (call add_topic first)")
        if type(log_time_ns) is not int:
            log_time_ns = int(log_time_ns)
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        elif type(publish_time_ns) is not int:
            publish_time_ns = int(publish_time_ns)
        try:
            if len(data) < 4:
                n = len(data)
                raise BagError(f"{self.path}: topic {topic}: {n} bytes is not a CDR message")
            self._mcap.add_message(
                state.channel_id, state.count & 0xFFFFFFFF, log_time_ns, publish_time_ns, data
            )
        except TypeError:  # not bytes-like (a str: concatenation; an int: len)
            raise BagError(
                f"{self.path}: topic {topic}: data must be bytes, got {type(data)}"
            ) from None
        except struct.error:
            what = "negative" if min(log_time_ns, publish_time_ns) < 0 else "out of range"
            raise BagError(f"{self.path}: topic {topic}: {what} timestamp") from None
        state.count += 1
        if log_time_ns >= self._chunk_due:
            self._chunk_span_reached(log_time_ns)

    def write_records(self, records: bytes, channels, log_times, offsets) -> None:
        """Append MCAP Message records made by the compiled core (`_compiled.Run`): the
        records back to back, and per record its channel id, log time [ns] and offset."""
        self._check_open()
        if not len(channels):
            return
        import numpy as np  # lazy: the bags package imports fast without it

        by_channel = {state.channel_id: state for state in self._topics.values()}
        unknown = set(np.unique(channels).tolist()) - by_channel.keys()
        if unknown:
            raise BagError(f"{self.path}: records on channels {sorted(unknown)} of no topic")
        counts = self._mcap.add_records(records, channels, log_times, offsets)
        for channel_id, count in counts.items():
            by_channel[channel_id].count += count
        last = int(np.max(log_times))
        if last >= self._chunk_due:
            self._chunk_span_reached(last)

    @property
    def chunk_span_ns(self) -> int | None:
        """The chunk span [ns] (None: chunks by size only)."""
        return self._chunk_span_ns

    def channel_id(self, topic: str) -> int:
        """The MCAP channel id of an added topic."""
        return self._topics[topic].channel_id

    def _chunk_span_reached(self, log_time_ns: int) -> None:
        # due chunk_span after the last message already in the file, not after the first of
        # this chunk: what a kill loses then stays under chunk_span even across a stall
        if self._chunk_due != _UNSET:
            self._mcap.close_chunk()
        self._chunk_due = log_time_ns + self._chunk_span_ns

    def flush(self) -> None:
        """Write the chunk in progress now (it then survives a crash)."""
        self._check_open()
        self._mcap.flush()
        if self._chunk_span_ns is not None and self._mcap.end_time is not None:
            self._chunk_due = self._mcap.end_time + self._chunk_span_ns

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """An MCAP metadata record (string keys and values), written now.

        ``rosbag2`` is reserved: :meth:`close` writes it.
        """
        self._check_open()
        if name == "rosbag2":
            raise BagError(f"{self.path}: metadata name 'rosbag2' is written by close()")
        items = dict(data)
        bad = [k for k, v in items.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise BagError(f"{self.path}: metadata {name!r}: {bad}: keys and values must be str")
        self._mcap.add_metadata(name, items)

    # -- closing -----------------------------------------------------------------------------
    def _rosbag2_metadata(self) -> str:
        topics = [(name, st.msg_type, st.qos, st.count) for name, st in self._topics.items()]
        return rosbag2_metadata(self.path.name, topics, self._mcap.start_time, self._mcap.end_time)

    def close(self) -> None:
        """Write the last chunk, the ``rosbag2`` metadata, summary and footer. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.close_chunk()
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": self._rosbag2_metadata()})
            self._mcap.finish()
        finally:
            self._mcap.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path}: bag is closed")


def rosbag2_metadata(
    file_name: str,
    topics: Sequence[tuple[str, str, list[dict[str, Any]], int]],
    start_ns: int | None,
    end_ns: int | None,
) -> str:
    """rosbag2's ``metadata.yaml`` text (version 9) for a one-file bag.

    :param topics: (name, 'pkg/msg/Type', offered QoS profiles, message count) per topic.
    :param start_ns: first / last log time, int ns (None for a bag without messages).
    """
    import yaml  # lazy: keeps this module's import fast

    start = start_ns or 0
    duration = (end_ns - start_ns) if start_ns is not None else 0
    count = sum(n for *_rest, n in topics)
    info = {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": name,
                    "type": msg_type,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": qos,
                    "type_description_hash": "",
                },
                "message_count": n,
            }
            for name, msg_type, qos, n in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
        ],
        "custom_data": {},
        "ros_distro": os.environ.get("ROS_DISTRO", "jazzy"),
    }
    # libyaml's emitter (PyYAML's wheels carry it): the pure-Python one took ~40 ms a bag
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    return yaml.dump(info, Dumper=dumper, sort_keys=False, default_flow_style=False)
