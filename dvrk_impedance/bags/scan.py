"""One sequential pass over an MCAP file, tolerant of a crash-cut tail (no summary needed).

The file-level records are read here, indexes skipped without being parsed, and chunk
contents unpacked directly (decompressed once, ``struct.unpack_from`` per record): this is
what makes :func:`~.reader.read_bag` fast, and what lets ``dvrk-reindex`` recover a cut file.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from mcap.records import Channel, Header, Metadata, Schema

from dvrk_impedance.bags.schemas import BagError

_MSG_HEADER = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_RECORD_HEADER = struct.Struct("<BQ")  # opcode, length
_CHUNK_HEADER = struct.Struct("<QQQII")  # start, end time, size, crc, compression length
_U64 = struct.Struct("<Q")
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_METADATA = 0x0C
_MAGIC = b"\x89MCAP0\r\n"
# records read; the others (message / chunk / metadata indexes, statistics, attachments,
# summary offsets, data end) are skipped unparsed, which is most of what makes reading fast
_READ = frozenset((_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK))
_READ |= {_OP_METADATA}


def resolve_path(path: str | os.PathLike[str]) -> Path:
    """The .mcap file of ``path`` (a file, or a rosbag2 directory holding one); BagError."""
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


class Scan:
    """One sequential pass over an MCAP file, tolerant of a truncated tail.

    Reads the file-level records itself, skipping indexes without parsing them, and unpacks
    chunk contents directly (decompress once, ``struct.unpack_from`` per record). A record
    that runs past the end of the file means the tail was cut (SIGKILL, full disk, a copy in
    progress): the pass ends there with ``truncated``; a record that is whole but does not
    parse is corruption (:class:`BagError`).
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

    def _file_records(self, stream: Any) -> Iterator[tuple[int, bytes]]:
        """(opcode, body) of the records in :data:`_READ`, up to the footer or a cut."""
        pos, size, read = 8, self.size, stream.read
        while True:
            head = read(9)
            if len(head) < 9:
                return
            opcode, length = _RECORD_HEADER.unpack(head)
            pos += 9 + length
            if pos > size:
                return
            if opcode not in _READ:
                stream.seek(pos)
                continue
            body = read(length)
            if len(body) < length:
                return
            if opcode == _OP_FOOTER:
                self.complete = read(8) == _MAGIC
                return
            yield opcode, body

    def _chunk_data(self, body: bytes) -> bytes:
        """The uncompressed records of a Chunk record's body (CRC checked)."""
        _start, _end, size, crc, name_length = _CHUNK_HEADER.unpack_from(body, 0)
        pos = _CHUNK_HEADER.size + name_length
        compression = body[_CHUNK_HEADER.size : pos].decode()
        (length,) = _U64.unpack_from(body, pos)
        packed = body[pos + 8 : pos + 8 + length]
        if compression == "zstd":
            import zstandard

            data = zstandard.ZstdDecompressor().decompress(packed, max_output_size=size)
        elif compression == "lz4":
            try:
                import lz4.frame  # type: ignore[import-not-found]
            except ImportError:
                raise BagError(f"{self.path}: lz4 chunks need the lz4 package") from None
            data = lz4.frame.decompress(packed)
        elif compression == "":
            data = packed
        else:
            raise BagError(f"{self.path}: unsupported chunk compression {compression!r}")
        if len(data) != size:
            raise ValueError("chunk size mismatch")
        if crc and zlib.crc32(data) != crc:
            raise ValueError("chunk CRC mismatch")
        return data

    def _chunk_messages(self, data: bytes) -> list[tuple[int, int, int, int, bytes]]:
        """(channel_id, sequence, log_time, publish_time, data) of a chunk's messages; its
        schemas and channels are registered on the way."""
        out = []
        pos, end = 0, len(data)
        unpack_record, unpack_msg = _RECORD_HEADER.unpack_from, _MSG_HEADER.unpack_from
        while pos < end:
            opcode, length = unpack_record(data, pos)
            body = pos + 9
            pos = body + length
            if opcode == _OP_MESSAGE:
                out.append((*unpack_msg(data, body), data[body + 22 : pos]))
            elif opcode in (_OP_SCHEMA, _OP_CHANNEL):
                self._add_record(opcode, data[body:pos])
        return out

    def _add_record(self, opcode: int, body: bytes) -> list[tuple[int, int, int, int, bytes]]:
        """Register a definition / metadata record; a chunk or message gives its messages."""
        if opcode == _OP_CHUNK:
            messages = self._chunk_messages(self._chunk_data(body))
            self.chunks += 1
            return messages
        if opcode == _OP_MESSAGE:
            return [(*_MSG_HEADER.unpack_from(body, 0), body[22:])]
        record = _parse_record(opcode, body)
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        else:
            self.header = record
        return []

    def _batches(self) -> Iterator[list[tuple[int, int, int, int, bytes]]]:
        """The messages of each record in file order, a chunk's all at once:
        (channel_id, sequence, log_time, publish_time, data)."""
        try:
            stream = open(self.path, "rb")
        except OSError as exc:
            raise BagError(f"{self.path}: cannot open ({exc.strerror})") from None
        with stream:
            if self.size == 0:
                raise BagError(f"{self.path}: empty file (0 bytes)")
            if stream.read(8) != _MAGIC:
                raise BagError(f"{self.path}: not an MCAP file (bad magic bytes)")
            for opcode, body in self._file_records(stream):
                try:  # a chunk is decoded whole before yielding: a damaged one yields nothing
                    batch = self._add_record(opcode, body)
                except BagError:
                    raise
                except Exception as exc:  # a whole record that does not parse
                    raise BagError(f"{self.path}: corrupt MCAP data ({exc})") from None
                if self.header is None:
                    raise BagError(f"{self.path}: corrupt MCAP data (no header record first)")
                yield batch
        self.truncated = not self.complete
        if self.header is None:
            raise BagError(f"{self.path}: truncated before the MCAP header")
        if self.truncated and self.chunks == 0 and not self.channels:
            raise BagError(f"{self.path}: truncated before the first complete chunk")

    def messages(self) -> Iterator[tuple[Channel, int, int, int, bytes]]:
        """Yield (channel, sequence, log_time, publish_time, data) in file order."""
        for batch in self._batches():
            for channel_id, sequence, log_time, publish_time, data in batch:
                channel = self._channel_wanted(channel_id)
                if channel is not None:
                    yield channel, sequence, log_time, publish_time, data

    def by_topic(self) -> dict[str, tuple[list[int], list[int], list[bytes]]]:
        """Every wanted message, per topic: (log_times, publish_times, datas), each in file
        order. The same pass as `messages`, without a generator step per message (a bag
        holds tens of thousands: this is most of `read_bag`)."""
        out: dict[str, tuple[list[int], list[int], list[bytes]]] = {}
        lists: dict[int, tuple | None] = {}  # channel id -> its topic's lists (None: unwanted)
        for batch in self._batches():
            for channel_id, _sequence, log_time, publish_time, data in batch:
                entry = lists.get(channel_id, False)
                if entry is False:
                    channel = self._channel_wanted(channel_id)
                    entry = None if channel is None else out.setdefault(channel.topic, ([], [], []))
                    if channel_id in self.channels:  # one not defined yet: looked up again
                        lists[channel_id] = entry
                if entry is not None:
                    entry[0].append(log_time)
                    entry[1].append(publish_time)
                    entry[2].append(data)
        return out

    def schema_of(self, channel: Channel) -> Schema | None:
        return self.schemas.get(channel.schema_id)


def _parse_record(opcode: int, body: bytes) -> Header | Schema | Channel | Metadata:
    """A Header, Schema, Channel or Metadata record body, through mcap's own parsers."""
    from io import BytesIO

    from mcap.data_stream import ReadDataStream

    kinds = {_OP_HEADER: Header, _OP_SCHEMA: Schema, _OP_CHANNEL: Channel, _OP_METADATA: Metadata}
    return kinds[opcode].read(ReadDataStream(BytesIO(body)))
