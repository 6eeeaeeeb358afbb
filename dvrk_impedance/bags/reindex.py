"""dvrk-reindex BAG [-o OUT | --in-place]: rewrite a crash-cut bag so that every reader opens it.

A recording that ends without closing its file (SIGKILL, power loss, a full disk) has no
summary, no ``rosbag2`` metadata record and no footer. :func:`~.reader.read_bag` reads its
complete chunks anyway, but mcap's indexed reader, mcap_ros2 and rosbags need the summary and
read nothing. Like ``ros2 bag reindex``, this reads the complete chunks sequentially and writes
them again: every schema, channel (with its metadata), metadata record and message (log and
publish time, sequence, bytes) is kept; the ``rosbag2`` metadata is rebuilt from what was
recovered; the summary and footer are written. A complete bag comes out with the same content.

    dvrk-reindex bags/run.mcap                 # -> bags/run.reindexed.mcap
    dvrk-reindex bags/run.mcap -o fixed.mcap
    dvrk-reindex bags/run.mcap --in-place      # temp file beside it, then renamed over it

The output is always written to a temporary file in the output's directory and renamed when
complete, so an interrupted repair never leaves a half-written bag (or a damaged original).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from mcap.records import Channel
from mcap.writer import CompressionType, Writer

from dvrk_impedance.bags.scan import Scan, resolve_path
from dvrk_impedance.bags.schemas import BagError, parse_qos_profiles
from dvrk_impedance.bags.writer import rosbag2_metadata
from dvrk_impedance.errors import EXIT_BAD_INPUT

CHUNK_SIZE = 1 << 20  # bytes, uncompressed: nothing is being recorded, so large chunks


@dataclass
class Reindexed:
    """What a repair did: ``counts`` topic -> messages written; ``truncated`` the source state."""

    source: Path
    output: Path
    truncated: bool
    chunks: int
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


class _Copy:
    """The output MCAP while it is written: schemas and channels registered on first use."""

    def __init__(self, stream: IO[bytes], scan: Scan, chunk_size: int):
        self.mcap = Writer(
            stream, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_crcs=True
        )
        self.scan = scan
        self.started = False
        self.schema_ids: dict[int, int] = {}  # source id -> output id
        self.channel_ids: dict[int, int] = {}
        self.counts: dict[int, int] = {}  # source channel id -> messages
        self.start_ns: int | None = None
        self.end_ns: int | None = None

    def _start(self) -> None:
        if not self.started:
            header = self.scan.header
            self.mcap.start(profile=header.profile, library=header.library)
            self.started = True

    def channel(self, channel: Channel) -> int:
        out = self.channel_ids.get(channel.id)
        if out is not None:
            return out
        self._start()
        schema, schema_id = self.scan.schema_of(channel), 0
        if schema is not None:
            if schema.id not in self.schema_ids:
                self.schema_ids[schema.id] = self.mcap.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            schema_id = self.schema_ids[schema.id]
        out = self.mcap.register_channel(
            channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
        )
        self.channel_ids[channel.id] = out
        self.counts[channel.id] = 0
        return out

    def message(self, channel: Channel, sequence: int, log_ns: int, publish_ns: int, data) -> None:
        self.mcap.add_message(self.channel(channel), log_ns, data, publish_ns, sequence)
        self.counts[channel.id] += 1
        self.start_ns = log_ns if self.start_ns is None else min(self.start_ns, log_ns)
        self.end_ns = log_ns if self.end_ns is None else max(self.end_ns, log_ns)

    def finish(self, file_name: str) -> dict[str, int]:
        """Channels without recovered messages, metadata, rosbag2 metadata, summary, footer."""
        for channel in self.scan.channels.values():
            self.channel(channel)
        self._start()
        for name, data in self.scan.metadata.items():
            if name != "rosbag2":  # rebuilt below from what was recovered
                self.mcap.add_metadata(name, data)
        topics = []
        for source_id, count in self.counts.items():
            channel = self.scan.channels[source_id]
            schema = self.scan.schema_of(channel)
            qos = parse_qos_profiles(channel.metadata.get("offered_qos_profiles", ""))
            topics.append((channel.topic, schema.name if schema else "", qos, count))
        text = rosbag2_metadata(file_name, topics, self.start_ns, self.end_ns)
        self.mcap.add_metadata("rosbag2", {"serialized_metadata": text})
        self.mcap.finish()
        return {topic: count for topic, _type, _qos, count in topics}


def default_output(source: Path) -> Path:
    """``run.mcap`` -> ``run.reindexed.mcap`` beside it."""
    return source.with_name(f"{source.stem}.reindexed.mcap")


def _target(source: Path, output: str | os.PathLike[str] | None, in_place: bool, overwrite: bool):
    if in_place:
        if output is not None:
            raise BagError("give either -o OUT or --in-place, not both")
        return source
    target = Path(output) if output is not None else default_output(source)
    if target.exists() and target.resolve() == source.resolve():
        raise BagError(f"{target}: is the input bag; pass --in-place to replace it")
    if target.is_dir():
        raise BagError(f"{target}: is a directory, expected a .mcap file path")
    if not target.parent.is_dir():
        raise BagError(f"{target}: directory {target.parent} does not exist")
    if target.exists() and not overwrite:
        raise BagError(f"{target}: file exists (pass --overwrite to replace it)")
    return target


def reindex(
    source: str | os.PathLike[str],
    output: str | os.PathLike[str] | None = None,
    *,
    in_place: bool = False,
    overwrite: bool = False,
    chunk_size: int = CHUNK_SIZE,
) -> Reindexed:
    """Rewrite ``source`` (complete or crash-cut) into a complete, indexed bag.

    :param output: default ``<stem>.reindexed.mcap`` beside the source.
    :param in_place: replace the source (written to a temporary file first, then renamed).
    :raises BagError: unreadable source (see :func:`~.reader.read_bag`), bad output path.
    """
    source = resolve_path(source)
    target = _target(source, output, in_place, overwrite)
    scan = Scan(source, None)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as stream:
            copy = _Copy(stream, scan, chunk_size)
            for channel, sequence, log_ns, publish_ns, data in scan.messages():
                copy.message(channel, sequence, log_ns, publish_ns, data)
            counts = copy.finish(target.name)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(tmp, source.stat().st_mode & 0o777)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Reindexed(source, target, scan.truncated, scan.chunks, counts)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dvrk-reindex",
        description="Rewrite a crash-cut MCAP bag (no summary / footer) into a complete one.",
    )
    parser.add_argument("bag", help="bag file (.mcap) or rosbag2 directory")
    parser.add_argument("-o", "--output", help="output path (default <stem>.reindexed.mcap)")
    parser.add_argument("--in-place", action="store_true", help="replace the input bag")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        result = reindex(args.bag, args.output, in_place=args.in_place, overwrite=args.overwrite)
    except BagError as exc:
        print(f"dvrk-reindex: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"dvrk-reindex: error: {exc.filename or args.bag}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT
    state = "truncated (no summary / footer)" if result.truncated else "complete"
    print(f"source: {result.source} ({state}, {result.chunks} complete chunks)")
    print(f"bag: {result.output}")
    for topic, count in result.counts.items():
        print(f"  {topic}: {count}")
    print(f"total: {result.message_count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
