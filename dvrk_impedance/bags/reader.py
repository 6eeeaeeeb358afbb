"""ROS 2 bags in MCAP: a crash-safe writer and a fast reader into numpy arrays.

Pure Python (no rclpy), so the recorder, the analysis and the tests share one implementation.

File layout written by :class:`BagWriter` follows rosbag2's MCAP storage plugin:

- profile ``ros2``; one schema per message type, encoding ``ros2msg``, whose text is the ``.msg``
  definition followed by every dependency, each once, separated the rosbag2 way (a line of 80
  ``=`` then ``MSG: pkg/msg/Type``);
- one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` holding the
  rosbag2 QoS YAML;
- zstd-compressed chunks; at close a ``rosbag2`` metadata record (``serialized_metadata``: the
  rosbag2 ``metadata.yaml`` content, version 9) and the usual summary and footer.

Every byte the MCAP writer emits goes straight to the OS (no user-space buffering), and the
writer only emits whole chunks, so a process killed with SIGKILL leaves a file whose completed
chunks are readable by :func:`read_bag`, which iterates records without needing the summary.

Times: ``log_time`` / ``publish_time`` are integer nanoseconds (the recorder uses the receive
time, Unix epoch); reader arrays are float seconds.
"""

from __future__ import annotations

import os
import re
import struct
import sys
import time
import zlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import RecordLengthLimitExceeded
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

__all__ = [
    "BagError",
    "BagWriter",
    "Bag",
    "TopicData",
    "TopicInfo",
    "RawMessage",
    "DEFAULT_QOS",
    "FAST_TYPES",
    "message_definition",
    "qos_profiles_yaml",
    "parse_qos_profiles",
    "iter_raw_messages",
    "read_bag",
]

SEPARATOR = "=" * 80
# rmw's "infinite" duration (RMW_DURATION_INFINITE), as rosbag2 writes it.
DURATION_INFINITE = {"sec": 9223372036, "nsec": 854775807}
DEFAULT_QOS: dict[str, Any] = {
    "history": "keep_last",
    "depth": 1000,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": dict(DURATION_INFINITE),
    "lifespan": dict(DURATION_INFINITE),
    "liveliness": "automatic",
    "liveliness_lease_duration": dict(DURATION_INFINITE),
    "avoid_ros_namespace_conventions": False,
}
_QOS_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")

LIBRARY = "dvrk_impedance.bags"
CDR_LE = b"\x00\x01"  # encapsulation id of little-endian plain CDR


class BagError(Exception):
    """A bag cannot be written or read; the message names the file (or topic) and the problem."""


# --------------------------------------------------------------------------------------------
# Message definitions (schemas)
# --------------------------------------------------------------------------------------------

_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split()
)
_TYPE_RE = re.compile(r"^([A-Za-z0-9_]+)/(?:msg/)?([A-Za-z0-9_]+)$")


def _split_type(msg_type: str) -> tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type'); BagError otherwise."""
    match = _TYPE_RE.match(msg_type)
    if not match:
        raise BagError(f"message type {msg_type!r}: expected 'pkg/msg/Type'")
    return match.group(1), match.group(2)


def _share_dirs(package: str) -> list[Path]:
    """Candidate share/<package> directories: this interpreter's prefix, then the ament index."""
    dirs = [Path(sys.prefix) / "share" / package]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share" / package)
    try:  # optional: resolves packages installed in other overlays
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory(package)))
    except Exception:  # not installed, or the package is unknown to the index
        pass
    return dirs


def _msg_text(package: str, name: str) -> str:
    for share in _share_dirs(package):
        path = share / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text(encoding="utf-8")
    raise BagError(
        f"message type {package}/msg/{name}: no {name}.msg under share/{package}/msg "
        f"(looked in {sys.prefix} and the ament index)"
    )


def _msg_dependencies(package: str, text: str) -> list[str]:
    """Complex field types of a .msg text, in order of first use, as 'pkg/msg/Type'."""
    deps: list[str] = []
    for raw_line in text.splitlines():
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        type_token = tokens[0]
        if len(tokens) > 1 and ("=" in tokens[1] or tokens[2:3] and tokens[2].startswith("=")):
            continue  # constant (NAME=value): always a primitive type
        base = re.sub(r"\[.*\]$", "", type_token)  # strip array suffix: [], [N], [<=N]
        base = base.split("<=", 1)[0]  # strip string bound: string<=N
        if base in _PRIMITIVES:
            continue
        if "/" in base:
            dep_pkg, dep_name = _split_type(base)
        else:
            dep_pkg, dep_name = package, base
        full = f"{dep_pkg}/msg/{dep_name}"
        if full not in deps:
            deps.append(full)
    return deps


def message_definition(msg_type: str) -> str:
    """Full ``ros2msg`` schema text for ``msg_type`` ('pkg/msg/Type'), as rosbag2 writes it.

    The type's own .msg text, then for each dependency not yet written (depth first, in order of
    first use): a newline, 80 ``=``, ``MSG: pkg/msg/Type`` and that type's text.
    """
    package, name = _split_type(msg_type)
    seen = {f"{package}/msg/{name}"}

    def expand(pkg: str, type_name: str) -> str:
        text = _msg_text(pkg, type_name)
        out = text
        for dep in _msg_dependencies(pkg, text):
            if dep in seen:
                continue
            seen.add(dep)
            dep_pkg, dep_name = _split_type(dep)
            body = expand(dep_pkg, dep_name)
            out += f"\n{SEPARATOR}\nMSG: {dep}\n{body}"
        return out

    return expand(package, name)


# --------------------------------------------------------------------------------------------
# QoS YAML
# --------------------------------------------------------------------------------------------


def _normalise_qos(profile: Mapping[str, Any] | None) -> dict[str, Any]:
    qos = {**DEFAULT_QOS, **(dict(profile) if profile else {})}
    for key in _QOS_DURATIONS:
        value = qos[key]
        if isinstance(value, int):  # nanoseconds
            value = {"sec": value // 1_000_000_000, "nsec": value % 1_000_000_000}
        qos[key] = {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    for key in ("history", "reliability", "durability", "liveliness"):
        qos[key] = str(qos[key]).lower()
    qos["depth"] = int(qos["depth"])
    qos["avoid_ros_namespace_conventions"] = bool(qos["avoid_ros_namespace_conventions"])
    unknown = set(qos) - set(DEFAULT_QOS)
    if unknown:
        raise BagError(f"QoS profile: unknown keys {sorted(unknown)}")
    return qos


def qos_profiles_yaml(profiles: Sequence[Mapping[str, Any]] | Mapping[str, Any] | None) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML string for one profile or a list of them.

    Missing keys take :data:`DEFAULT_QOS`; durations are ``{sec, nsec}`` dicts or int ns.
    """
    if profiles is None or isinstance(profiles, Mapping):
        profiles = [profiles]
    lines: list[str] = []
    for profile in profiles:
        qos = _normalise_qos(profile)
        lines.append(f"- history: {qos['history']}")
        lines.append(f"  depth: {qos['depth']}")
        lines.append(f"  reliability: {qos['reliability']}")
        lines.append(f"  durability: {qos['durability']}")
        for key in ("deadline", "lifespan"):
            lines += [f"  {key}:", f"    sec: {qos[key]['sec']}", f"    nsec: {qos[key]['nsec']}"]
        lines.append(f"  liveliness: {qos['liveliness']}")
        lease = qos["liveliness_lease_duration"]
        lines += ["  liveliness_lease_duration:", f"    sec: {lease['sec']}"]
        lines.append(f"    nsec: {lease['nsec']}")
        avoid = "true" if qos["avoid_ros_namespace_conventions"] else "false"
        lines.append(f"  avoid_ros_namespace_conventions: {avoid}")
    return "\n".join(lines)


def parse_qos_profiles(text: str) -> list[dict[str, Any]]:
    """Inverse of :func:`qos_profiles_yaml` (any rosbag2 QoS YAML); [] for empty text."""
    if not text.strip():
        return []
    import yaml  # lazy: keeps this module's import fast

    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagError(f"offered_qos_profiles: invalid YAML ({exc})") from None
    return [dict(item) for item in items or []]


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------


class _WriteThroughFile:
    """Binary output for mcap.Writer that hands every write straight to the OS.

    mcap.Writer already assembles each record group (a whole chunk, then its message indexes)
    in memory, so writing them with os.write means what is on disk is always whole records up
    to the last completed chunk: nothing sits in a user-space buffer when the process is killed.
    """

    def __init__(self, path: Path, overwrite: bool, fsync: bool):
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
        self._fd = os.open(path, flags, 0o644)
        self._pos = 0
        self._fsync = fsync

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        if self._fsync:
            os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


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
    :param chunk_interval: seconds (wall clock) after which a non-empty chunk is written even if
        smaller, bounding what a SIGKILL can lose. ``None`` disables.
    :param overwrite: replace an existing file instead of raising :class:`BagError`.
    :param fsync: fsync after every chunk (survives power loss, not only process death).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size: int = 256 * 1024,
        chunk_interval: float | None = 1.0,
        overwrite: bool = False,
        fsync: bool = False,
    ):
        self.path = Path(path)
        if chunk_size <= 0:
            raise BagError(f"{self.path}: chunk_size must be > 0, got {chunk_size}")
        if self.path.is_dir():
            raise BagError(f"{self.path}: is a directory, expected a .mcap file path")
        if not self.path.parent.is_dir():
            raise BagError(f"{self.path}: directory {self.path.parent} does not exist")
        if self.path.exists() and not overwrite:
            raise BagError(f"{self.path}: file exists (pass overwrite=True to replace it)")
        try:
            self._file = _WriteThroughFile(self.path, overwrite, fsync)
        except OSError as exc:
            raise BagError(f"{self.path}: cannot open for writing ({exc.strerror})") from None
        self._mcap = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD,
            enable_crcs=True,
        )
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _TopicState] = {}
        self._chunk_interval = chunk_interval
        self._chunk_opened: float | None = None  # monotonic time of the first unwritten message
        self._start_ns: int | None = None
        self._end_ns: int | None = None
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
        package, name = _split_type(msg_type)
        msg_type = f"{package}/msg/{name}"
        if topic in self._topics:
            existing = self._topics[topic].msg_type
            if existing != msg_type:
                raise BagError(f"{self.path}: topic {topic} already added as {existing}")
            return self._topics[topic].channel_id
        if isinstance(qos, Mapping) or qos is None:
            qos = [qos]
        profiles = [_normalise_qos(q) for q in qos]
        if msg_type not in self._schemas:
            text = definition if definition is not None else message_definition(msg_type)
            self._schemas[msg_type] = self._mcap.register_schema(
                name=msg_type, encoding="ros2msg", data=text.encode()
            )
        channel_id = self._mcap.register_channel(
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
        self._check_open()
        state = self._topics.get(topic)
        if state is None:
            raise BagError(f"{self.path}: topic {topic} was not added (call add_topic first)")
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise BagError(f"{self.path}: topic {topic}: data must be bytes, got {type(data)}")
        if len(data) < 4:
            raise BagError(f"{self.path}: topic {topic}: {len(data)} bytes is not a CDR message")
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        if log_time_ns < 0 or publish_time_ns < 0:
            raise BagError(f"{self.path}: topic {topic}: negative timestamp")
        self._mcap.add_message(
            channel_id=state.channel_id,
            log_time=log_time_ns,
            data=bytes(data),
            publish_time=publish_time_ns,
            sequence=state.count & 0xFFFFFFFF,
        )
        state.count += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
        self._end_ns = log_time_ns if self._end_ns is None else max(self._end_ns, log_time_ns)
        if self._chunk_interval is not None:
            now = time.monotonic()
            if self._chunk_opened is None:
                self._chunk_opened = now
            elif now - self._chunk_opened >= self._chunk_interval:
                self.flush()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """An MCAP metadata record (string keys and values), e.g. what robot and scene a run
        used; readers find it in ``Bag.metadata[name]``."""
        self._check_open()
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
            raise BagError(f"{self.path}: metadata {name!r}: keys and values must be strings")
        self._mcap.add_metadata(name, dict(data))

    def flush(self) -> None:
        """Write the chunk in progress now (it then survives a crash)."""
        self._check_open()
        self._mcap.flush()
        self._chunk_opened = None

    # -- closing -----------------------------------------------------------------------------
    def _rosbag2_metadata(self) -> str:
        import yaml  # lazy: keeps this module's import fast

        start = self._start_ns or 0
        duration = (self._end_ns - self._start_ns) if self._start_ns is not None else 0
        count = self.message_count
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
                        "type": state.msg_type,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": state.qos,
                        "type_description_hash": "",
                    },
                    "message_count": state.count,
                }
                for name, state in self._topics.items()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [
                {
                    "path": self.path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": {},
            "ros_distro": os.environ.get("ROS_DISTRO", "jazzy"),
        }
        return yaml.safe_dump(info, sort_keys=False, default_flow_style=False)

    def close(self) -> None:
        """Write the last chunk, the ``rosbag2`` metadata, summary and footer. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.flush()
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": self._rosbag2_metadata()})
            self._mcap.finish()
        finally:
            self._file.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path}: bag is closed")


# --------------------------------------------------------------------------------------------
# Raw reading
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RawMessage:
    """One serialized message: ``data`` is CDR, times are int ns."""

    topic: str
    msg_type: str
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class TopicInfo:
    """What the bag says about a topic."""

    name: str
    msg_type: str
    count: int
    qos: list[dict[str, Any]]
    schema_text: str


_MSG_HEADER = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_RECORD_HEADER = struct.Struct("<BQ")  # opcode, length
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x03, 0x04, 0x05


def _resolve_path(path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    if path.is_dir():  # a rosbag2 directory: take its single .mcap file
        files = sorted(path.glob("*.mcap"))
        if len(files) != 1:
            raise BagError(f"{path}: directory holds {len(files)} .mcap files, expected 1")
        path = files[0]
    if not path.exists():
        raise BagError(f"{path}: no such file")
    if not path.is_file():
        raise BagError(f"{path}: not a regular file")
    return path


class _Scan:
    """One sequential pass over an MCAP file, tolerant of a truncated tail.

    Uses mcap's StreamReader for the file-level records and unpacks chunk contents directly
    (decompress once, struct.unpack_from per record), which is what makes reading fast.
    """

    def __init__(self, path: Path, topics: Iterable[str] | None):
        self.path = path
        self.wanted = None if topics is None else set(topics)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.header: Header | None = None
        self.complete = False  # footer and closing magic read
        self.truncated = False
        self.chunks = 0
        self.size = path.stat().st_size

    def _channel_wanted(self, channel_id: int) -> Channel | None:
        channel = self.channels.get(channel_id)
        if channel is None:
            return None
        if self.wanted is not None and channel.topic not in self.wanted:
            return None
        return channel

    def _chunk_records(self, chunk: Chunk) -> Iterator[tuple[int, int, int, bytes]]:
        if chunk.compression == "zstd":
            import zstandard

            data = zstandard.ZstdDecompressor().decompress(
                chunk.data, max_output_size=chunk.uncompressed_size
            )
        elif chunk.compression == "lz4":
            try:
                import lz4.frame  # type: ignore[import-not-found]
            except ImportError:
                raise BagError(f"{self.path}: lz4 chunks need the lz4 package") from None
            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise BagError(f"{self.path}: unsupported chunk compression {chunk.compression!r}")
        if len(data) != chunk.uncompressed_size:
            raise ValueError("chunk size mismatch")
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise ValueError("chunk CRC mismatch")
        pos, end = 0, len(data)
        unpack_record, unpack_msg = _RECORD_HEADER.unpack_from, _MSG_HEADER.unpack_from
        while pos < end:
            opcode, length = unpack_record(data, pos)
            body = pos + 9
            pos = body + length
            if opcode == _OP_MESSAGE:
                channel_id, _seq, log_time, publish_time = unpack_msg(data, body)
                yield channel_id, log_time, publish_time, data[body + 22 : pos]
            elif opcode in (_OP_SCHEMA, _OP_CHANNEL):
                self._add_definition(_parse_inner(opcode, data[body:pos]))

    def _add_definition(self, record: Schema | Channel) -> None:
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        else:
            self.channels[record.id] = record

    def messages(self) -> Iterator[tuple[Channel, int, int, bytes]]:
        """Yield (channel, log_time, publish_time, data) in file order."""
        try:
            stream = open(self.path, "rb")
        except OSError as exc:
            raise BagError(f"{self.path}: cannot open ({exc.strerror})") from None
        with stream:
            if self.size == 0:
                raise BagError(f"{self.path}: empty file (0 bytes)")
            magic = stream.read(8)
            stream.seek(0)
            if magic != b"\x89MCAP0\r\n":
                raise BagError(f"{self.path}: not an MCAP file (bad magic bytes)")
            reader = StreamReader(stream, emit_chunks=True, record_size_limit=self.size)
            records = reader.records
            while True:
                try:
                    record = next(records)
                    # a chunk is decoded whole before yielding so a damaged one yields nothing
                    batch = list(self._chunk_records(record)) if isinstance(record, Chunk) else []
                except StopIteration:  # footer and closing magic read
                    self.complete = True
                    break
                except BagError:
                    raise
                except Exception as exc:  # any parse failure: a cut tail, or corruption
                    # a record running past the end of the file (length over the limit, or a
                    # short read) means the tail was cut: SIGKILL, full disk, copy in progress
                    if stream.tell() >= self.size or isinstance(exc, RecordLengthLimitExceeded):
                        self.truncated = True
                        break
                    raise BagError(f"{self.path}: corrupt MCAP data ({exc})") from None
                if isinstance(record, Header):
                    self.header = record
                elif isinstance(record, (Schema, Channel)):
                    self._add_definition(record)
                elif isinstance(record, Metadata):
                    self.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Message):
                    batch = [(record.channel_id, record.log_time, record.publish_time, record.data)]
                if isinstance(record, Chunk):
                    self.chunks += 1
                for channel_id, log_time, publish_time, data in batch:
                    channel = self._channel_wanted(channel_id)
                    if channel is not None:
                        yield channel, log_time, publish_time, data
            if not self.complete:
                self.truncated = True
        if self.header is None:
            raise BagError(f"{self.path}: truncated before the MCAP header")
        if self.truncated and self.chunks == 0 and not self.channels:
            raise BagError(f"{self.path}: truncated before the first complete chunk")

    def schema_of(self, channel: Channel) -> Schema | None:
        return self.schemas.get(channel.schema_id)


def _parse_inner(opcode: int, body: bytes) -> Schema | Channel:
    """Schema / Channel record bodies found inside a chunk."""
    from io import BytesIO

    from mcap.data_stream import ReadDataStream

    stream = ReadDataStream(BytesIO(body))
    return Schema.read(stream) if opcode == _OP_SCHEMA else Channel.read(stream)


def _msg_type_of(scan: _Scan, channel: Channel) -> str:
    schema = scan.schema_of(channel)
    return schema.name if schema is not None else ""


def iter_raw_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[RawMessage]:
    """Serialized messages in file order (a truncated tail ends the iteration cleanly)."""
    scan = _Scan(_resolve_path(path), topics)
    for channel, log_time, publish_time, data in scan.messages():
        yield RawMessage(channel.topic, _msg_type_of(scan, channel), log_time, publish_time, data)


# --------------------------------------------------------------------------------------------
# CDR decoding into arrays
# --------------------------------------------------------------------------------------------
# Offsets below are absolute in the message buffer; CDR alignment is relative to byte 4 (after
# the encapsulation header), hence the "- 4" / "+ 4" in the align helpers.

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: sec, nanosec


def _align(pos: int, size: int) -> int:
    rel = pos - 4
    return 4 + ((rel + size - 1) & ~(size - 1))


def _read_string(buf: bytes, pos: int) -> tuple[str, int]:
    pos = _align(pos, 4)
    (length,) = _U32.unpack_from(buf, pos)
    pos += 4
    text = buf[pos : pos + length - 1].decode() if length else ""
    return text, pos + length


def _header(buf: bytes) -> tuple[float, str, int]:
    """std_msgs/Header at the start of ``buf`` -> (stamp s, frame_id, next offset)."""
    sec, nanosec = _STAMP.unpack_from(buf, 4)
    frame_id, pos = _read_string(buf, 12)
    return sec + nanosec * 1e-9, frame_id, pos


@dataclass
class _Layout:
    """Where the float64 payload of a fixed-shape message sits: (field, offset, count)."""

    length: int
    spans: list[tuple[str, int, int]]
    names: list[str] = field(default_factory=list)
    frame_id: str = ""


def _joint_state_layout(buf: bytes) -> _Layout:
    _stamp, frame_id, pos = _header(buf)
    pos = _align(pos, 4)
    (count,) = _U32.unpack_from(buf, pos)
    pos += 4
    names = []
    for _ in range(count):
        name, pos = _read_string(buf, pos)
        names.append(name)
    spans = []
    for key in ("position", "velocity", "effort"):
        pos = _align(pos, 4)
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        if n:
            pos = _align(pos, 8)
        spans.append((key, pos, n))
        pos += 8 * n
    return _Layout(pos, spans, names, frame_id)


def _stamped_layout(keys: Sequence[tuple[str, int]]) -> Any:
    """Layout function for Header + consecutive float64 groups (PoseStamped, WrenchStamped...)."""

    def layout(buf: bytes) -> _Layout:
        _stamp, frame_id, pos = _header(buf)
        spans = []
        pos = _align(pos, 8)
        for key, n in keys:
            spans.append((key, pos, n))
            pos += 8 * n
        return _Layout(pos, spans, frame_id=frame_id)

    return layout


_LAYOUTS = {
    "sensor_msgs/msg/JointState": _joint_state_layout,
    "geometry_msgs/msg/PoseStamped": _stamped_layout([("position", 3), ("orientation", 4)]),
    "geometry_msgs/msg/WrenchStamped": _stamped_layout([("force", 3), ("torque", 3)]),
    "geometry_msgs/msg/TwistStamped": _stamped_layout([("linear", 3), ("angular", 3)]),
    "geometry_msgs/msg/AccelStamped": _stamped_layout([("linear", 3), ("angular", 3)]),
    "geometry_msgs/msg/PointStamped": _stamped_layout([("point", 3)]),
    "geometry_msgs/msg/Vector3Stamped": _stamped_layout([("vector", 3)]),
}


FAST_TYPES = frozenset(_LAYOUTS)  # types decoded by the vectorised CDR parser


def _decode_fixed(msg_type: str, datas: list[bytes]) -> dict[str, Any]:
    """Decode little-endian CDR messages of a known type into arrays.

    Fast path: when all messages have the same byte length and the same non-numeric bytes
    (frame_id, joint names, sequence lengths) as the first one, the float64 payloads sit at
    the same offsets in every message and are read as strided numpy views in one go.
    Otherwise each message is parsed on its own (ragged arrays are NaN-padded).
    """
    import numpy as np

    layout_of = _LAYOUTS[msg_type]
    n_msgs = len(datas)
    first = layout_of(datas[0])
    out: dict[str, Any] = {"names": first.names, "frame_id": first.frame_id}
    length = len(datas[0])
    same_length = all(len(d) == length for d in datas)
    if same_length and first.length == length:
        rows = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(n_msgs, length)
        structural = np.ones(length, dtype=bool)
        structural[4:12] = False  # header stamp
        for _key, offset, count in first.spans:
            structural[offset : offset + 8 * count] = False
        if np.all(rows[:, structural] == rows[0, structural]):
            sec = rows[:, 4:8].copy().view("<i4")[:, 0].astype(np.float64)
            nanosec = rows[:, 8:12].copy().view("<u4")[:, 0].astype(np.float64)
            out["stamp"] = sec + nanosec * 1e-9
            for key, offset, count in first.spans:
                block = rows[:, offset : offset + 8 * count].copy()
                out[key] = block.view("<f8").reshape(n_msgs, count)
            return out
    # general path: ragged or varying layouts
    stamps = np.empty(n_msgs)
    values: dict[str, list[tuple[float, ...]]] = {key: [] for key, _o, _c in first.spans}
    for i, buf in enumerate(datas):
        layout = layout_of(buf)
        stamps[i] = _header(buf)[0]
        for key, offset, count in layout.spans:
            values[key].append(struct.unpack_from(f"<{count}d", buf, offset))
    out["stamp"] = stamps
    for key, rows_list in values.items():
        width = max((len(r) for r in rows_list), default=0)
        arr = np.full((n_msgs, width), np.nan)
        for i, row in enumerate(rows_list):
            arr[i, : len(row)] = row
        out[key] = arr
    return out


def _decode_generic(schema: Schema, datas: list[bytes]) -> dict[str, Any]:
    """Any type, through mcap_ros2's dynamic decoder: a list of message objects (+ stamps)."""
    import numpy as np
    from mcap_ros2.decoder import DecoderFactory

    decoder = DecoderFactory().decoder_for("cdr", schema)
    if decoder is None:
        raise BagError(f"schema {schema.name}: no CDR decoder")
    messages = [decoder(d) for d in datas]
    out: dict[str, Any] = {"messages": messages}
    if schema.name == "rosgraph_msgs/msg/Clock":
        out["clock"] = np.array([m.clock.sec + m.clock.nanosec * 1e-9 for m in messages])
    elif messages and hasattr(messages[0], "header"):
        out["stamp"] = np.array(
            [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in messages]
        )
    return out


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

    def __init__(self, path: Path, scan: _Scan, raw: dict[str, tuple[list, list, list]]):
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
                if msg_type in _LAYOUTS and all(d[:2] == CDR_LE for d in datas):
                    fields = _decode_fixed(msg_type, datas)
                elif name in self._schemas:
                    fields = _decode_generic(self._schemas[name], datas)
            except (struct.error, UnicodeDecodeError, ValueError, IndexError) as exc:
                raise BagError(
                    f"{self.path}: topic {name}: cannot decode {msg_type} ({exc})"
                ) from None
        elif msg_type in _LAYOUTS:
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

    :param path: ``.mcap`` file, or a rosbag2 directory holding one.
    :param topics: only keep these topics; each must be in the bag.
    :raises BagError: missing, empty, non-MCAP, truncated before any chunk, corrupt, or lacking
        a requested topic.
    """
    path = _resolve_path(path)
    wanted = None if topics is None else list(topics)
    scan = _Scan(path, wanted)
    raw: dict[str, tuple[list, list, list]] = {}
    for channel, log_time, publish_time, data in scan.messages():
        entry = raw.get(channel.topic)
        if entry is None:
            entry = raw[channel.topic] = ([], [], [])
        entry[0].append(log_time)
        entry[1].append(publish_time)
        entry[2].append(data)
    bag = Bag(path, scan, raw)
    if wanted is not None:
        missing = [name for name in wanted if name not in bag.topics]
        if missing:
            have = ", ".join(sorted(c.topic for c in scan.channels.values())) or "none"
            raise BagError(f"{path}: missing topics {', '.join(missing)} (bag has: {have})")
    return bag
