"""McapStream: a chunked, indexed MCAP file written record by record, straight to the OS.

The bytes are those ``mcap.writer.Writer(chunk_size, compression=ZSTD, enable_crcs=True)``
writes for the same calls (test_mcap_stream.py compares the two files byte for byte): header;
schema and channel records inside the chunk in progress; zstd chunks (uncompressed CRC) each
followed by its message indexes; metadata records; data end; summary (schemas, channels,
statistics, chunk indexes, attachment and metadata indexes, summary offsets) and footer.

Why not mcap's Writer: its per-message path (a Message dataclass, RecordBuilder's BytesIO
seeks and one ``struct.pack`` per field) costs ~15-20 us, as much as a whole physics and control
step of the in-process engine. Here a message is one precompiled ``struct`` pack appended to a
bytearray plus two index numbers; everything per chunk or per file (the rare records) still goes
through ``mcap.records`` and its RecordBuilder.

Crash safety: a chunk and its message indexes leave in one ``os.write`` (no user-space
buffering), so a process killed with SIGKILL leaves whole records up to the last completed chunk.

``background=True`` compresses and writes each full chunk on a worker thread (zstd, crc32 and
``os.write`` release the GIL) while the caller goes on filling the next one: the in-process
engine's compiled periods then run beside the compression instead of after it. At most one
chunk is in flight (the next waits for it), so a crash loses at most one chunk more; the
bytes are the same.
"""

from __future__ import annotations

import os
import struct
import zlib
from array import array
from collections import defaultdict
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
# opcode, record length, channel id, sequence, log time, publish time
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE.size - 9  # record length = these + the data
_OP_MESSAGE = int(Opcode.MESSAGE)  # a plain int: packing the IntEnum costs ~0.3 us a message
_FOOTER_CRC_HEAD = struct.Struct("<BQQQ")  # the footer up to its crc, which the crc covers
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel id, entries' bytes


def _record(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _index_entries() -> array:
    # int64 in native order: the compiled core's (log_time, offset) pairs append as raw bytes
    return array("q")


def _message_index(channel_id: int, entries: array) -> bytes:
    """A MessageIndex record from a flat [log_time, offset, log_time, offset, ...] array
    (every entry >= 0, so its int64 bytes are the u64 MCAP asks for)."""
    size = 8 * len(entries)
    head = _MESSAGE_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + size, channel_id, size)
    return head + entries.tobytes()


class McapStream:
    """Writes one MCAP file; ``add_message`` is the only per-message call.

    :param chunk_size: a chunk is written once its uncompressed records exceed this (bytes).
    :param fsync: fsync after every chunk and at the end (survives power loss too).
    :param background: compress and write full chunks on a worker thread (module docstring).
    """

    def __init__(
        self,
        path: Path,
        *,
        chunk_size: int,
        profile: str,
        library: str,
        overwrite: bool,
        fsync: bool,
        background: bool = False,
    ):
        import zstandard  # lazy: only files being written need it

        self._compress = zstandard.compress
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
        self._fd = os.open(path, flags, 0o644)
        self._pos = 0
        self._fsync = fsync
        self._chunk_size = chunk_size
        self._chunk = bytearray()
        # channel id -> [log_time, offset, ...] in the chunk in progress; dict order = order
        # of each channel's first message in the chunk, the order mcap writes the indexes in
        self._index: defaultdict[int, array] = defaultdict(_index_entries)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._channel_counts: dict[int, int] = {}  # in order of each channel's first message
        self._start_time: int | None = None  # log time range of the messages in written chunks
        self._end_time: int | None = None
        self._worker = ThreadPoolExecutor(1, "mcap-chunks") if background else None
        self._in_flight: Future | None = None
        self._write(MAGIC + _record(Header(profile=profile, library=library)))

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view) :]
        self._pos += len(data)

    # -- data section ------------------------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._add_to_chunk(_record(schema))
        return schema.id

    def add_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            metadata=metadata,
            schema_id=schema_id,
        )
        self._channels.append(channel)
        self._add_to_chunk(_record(channel))
        return channel.id

    def _add_to_chunk(self, record: bytes) -> None:
        self._chunk += record
        if len(self._chunk) > self._chunk_size:
            self.close_chunk()

    def add_message(
        self, channel_id: int, sequence: int, log_time: int, publish_time: int, data
    ) -> None:
        """Append a Message record to the chunk in progress; the chunk leaves when full.

        Raises ``struct.error`` for a field out of its unsigned range and ``TypeError`` for
        ``data`` that is not a bytes-like object, changing nothing.
        """
        # one allocation for header + data, made before any state changes: data that is not
        # a buffer (TypeError) or a field out of range (struct.error) leaves the chunk as it was
        record = (
            _MESSAGE.pack(
                _OP_MESSAGE,
                _MESSAGE_FIELDS + len(data),
                channel_id,
                sequence,
                log_time,
                publish_time,
            )
            + data
        )
        chunk = self._chunk
        self._index[channel_id].extend((log_time, len(chunk)))
        chunk += record
        if len(chunk) > self._chunk_size:
            self.close_chunk()

    def add_records(self, records: bytes, channels, log_times, offsets) -> dict[int, int]:
        """Append Message records made elsewhere (the compiled core's period recording):
        `records` back to back, each record's channel id, log time and offset in `records`
        (sequences or, cheaper, numpy arrays). Returns channel id -> records added."""
        import numpy as np  # lazy: the bags package imports fast without it

        chunk, index = self._chunk, self._index
        channels = np.asarray(channels)
        entries = np.empty((len(channels), 2), dtype=np.int64)
        entries[:, 0], entries[:, 1] = log_times, offsets
        entries[:, 1] += len(chunk)
        # One stable sort groups each channel's entries, in record order (a mask per channel
        # cost more than the rest of the call); the groups go in order of each channel's
        # first record, as add_message would have indexed them.
        ids, first, counts = np.unique(channels, return_index=True, return_counts=True)
        grouped = entries[np.argsort(channels, kind="stable")]
        ends = np.cumsum(counts).tolist()
        ids, counts = ids.tolist(), counts.tolist()
        for k in np.argsort(first).tolist():
            index[ids[k]].frombytes(grouped[ends[k] - counts[k] : ends[k]].tobytes())
        chunk += records
        if len(chunk) > self._chunk_size:
            self.close_chunk()
        return dict(zip(ids, counts, strict=True))

    @property
    def channel_counts(self) -> dict[int, int]:
        """Channel id -> messages in written chunks, in order of each channel's first one."""
        self.wait()
        return self._channel_counts

    @property
    def start_time(self) -> int | None:
        """First log time [ns] of the messages in written chunks (None: none yet)."""
        self.wait()
        return self._start_time

    @property
    def end_time(self) -> int | None:
        """Last log time [ns] of the messages in written chunks (None: none yet)."""
        self.wait()
        return self._end_time

    def close_chunk(self) -> None:
        """Compress and write the chunk in progress with its message indexes (none: no-op);
        with ``background``, on the worker thread once the chunk before is written."""
        index = self._index
        if not index:  # schema / channel records alone wait for the next message, as in mcap
            return
        data = self._chunk
        self._chunk = bytearray()
        self._index = defaultdict(_index_entries)
        if self._worker is None:
            self._write_chunk(data, index)
            return
        self.wait()
        self._in_flight = self._worker.submit(self._write_chunk, data, index)

    def wait(self) -> None:
        """Until the chunk in flight is written (re-raises what its writing raised)."""
        in_flight, self._in_flight = self._in_flight, None
        if in_flight is not None:
            in_flight.result()

    def flush(self) -> None:
        """Write the chunk in progress now and wait until it is on file."""
        self.close_chunk()
        self.wait()

    def _write_chunk(self, data: bytearray, index: dict[int, array]) -> None:
        start = min(min(entries[0::2]) for entries in index.values())
        end = max(max(entries[0::2]) for entries in index.values())
        compressed = self._compress(data)
        record = _record(
            Chunk(
                compression="zstd",
                data=compressed,
                message_start_time=start,
                message_end_time=end,
                uncompressed_crc=zlib.crc32(data),
                uncompressed_size=len(data),
            )
        )
        chunk_start = self._pos
        parts = [record]
        offsets = {}
        offset = chunk_start + len(record)
        for channel_id, entries in index.items():
            parts.append(_message_index(channel_id, entries))
            offsets[channel_id] = offset
            offset += len(parts[-1])
            self._channel_counts[channel_id] = (
                self._channel_counts.get(channel_id, 0) + len(entries) // 2
            )
        self._write(b"".join(parts))
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start,
                message_end_time=end,
                chunk_start_offset=chunk_start,
                chunk_length=len(record),
                message_index_offsets=offsets,
                message_index_length=offset - chunk_start - len(record),
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )
        self._start_time = start if self._start_time is None else min(self._start_time, start)
        self._end_time = end if self._end_time is None else max(self._end_time, end)
        if self._fsync:
            os.fsync(self._fd)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record, written now (outside the chunk in progress, as mcap does)."""
        self.wait()
        record = _record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(self._pos, len(record), name))
        self._write(record)

    # -- end of file -------------------------------------------------------------------------
    def finish(self) -> None:
        """Write the last chunk, data end, summary and footer; close the file."""
        try:
            self.flush()
            self._write(_record(DataEnd(data_section_crc=0)))
            self._write(self._summary_and_footer())
            if self._fsync:
                os.fsync(self._fd)
        finally:
            self.close()

    def close(self) -> None:
        """Close the file as it is (what is on disk: every chunk written so far, the one in
        flight included)."""
        try:
            if self._worker is not None:
                worker, self._worker = self._worker, None
                try:
                    self.wait()
                finally:
                    worker.shutdown()
        finally:
            if self._fd >= 0:
                os.close(self._fd)
                self._fd = -1

    def _summary_and_footer(self) -> bytes:
        statistics = Statistics(
            attachment_count=0,
            channel_count=len(self._channels),
            channel_message_counts=self._channel_counts,
            chunk_count=len(self._chunk_indexes),
            message_count=sum(self._channel_counts.values()),
            message_end_time=self._end_time or 0,
            message_start_time=self._start_time or 0,
            metadata_count=len(self._metadata_indexes),
            schema_count=len(self._schemas),
        )
        groups = [
            (Opcode.SCHEMA, self._schemas),
            (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [statistics]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        summary_start = self._pos
        builder = RecordBuilder()
        offsets = []
        for opcode, records in groups:
            group_start = builder.count
            for record in records:
                record.write(builder)
            offsets.append(
                SummaryOffset(opcode, summary_start + group_start, builder.count - group_start)
            )
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(
            _FOOTER_CRC_HEAD.pack(Opcode.FOOTER, 20, summary_start, summary_offset_start),
            zlib.crc32(summary),
        )
        footer = _record(Footer(summary_start, summary_offset_start, crc))
        return summary + footer + MAGIC
