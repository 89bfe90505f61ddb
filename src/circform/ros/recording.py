"""Read a launch's ``recording.mcap`` even when it was never finished (the launcher was killed).

A finished MCAP file ends with a summary section and a footer; a file whose writer was killed
(SIGKILL, power loss) has neither, and its last record may be cut. MCAP readers that seek (the
``mcap`` package's :func:`mcap.reader.make_reader` on a file, Foxglove) read the footer first and
reject such a file. The launcher writes small chunks and flushes them every second, so such a file
holds the run up to its last complete chunk; here it is read record by record up to there
(:func:`read_messages`), and :func:`recover` rewrites it as a complete file every reader takes.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from circform.errors import StateError

MAGIC = b"\x89MCAP0\r\n"
OPCODE_FOOTER = 0x02
RECORD_HEADER = struct.Struct("<BQ")


@dataclass(frozen=True)
class Extent:
    """What a scan of the file found: bytes of complete records, and whether it is finished."""

    complete_bytes: int
    file_bytes: int
    finished: bool


def scan(path: Path) -> Extent:
    """Walk the record headers of ``path``: where the last complete record ends.

    Raises StateError when the file does not start with the MCAP magic.
    """
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        if fh.read(len(MAGIC)) != MAGIC:
            raise StateError(f"{path}: not an MCAP file (no MCAP magic at the start)")
        pos = len(MAGIC)
        while pos + RECORD_HEADER.size <= size:
            fh.seek(pos)
            opcode, length = RECORD_HEADER.unpack(fh.read(RECORD_HEADER.size))
            end = pos + RECORD_HEADER.size + length
            if end > size:
                break
            pos = end
            if opcode == OPCODE_FOOTER:
                return Extent(pos, size, finished=size >= pos + len(MAGIC))
    return Extent(pos, size, finished=False)


class _Prefix:
    """The first ``limit`` bytes of a file, as a stream (what the stream reader reads)."""

    def __init__(self, fh: BinaryIO, limit: int) -> None:
        self.fh, self.left = fh, limit

    def read(self, n: int = -1) -> bytes:
        n = self.left if n < 0 else min(n, self.left)
        data = self.fh.read(n)
        self.left -= len(data)
        return data


def read_records(path: Path) -> Iterator[Any]:
    """Every record of ``path`` up to its last complete one (chunks opened, CRCs checked).

    A chunk whose CRC does not match (a torn write) ends the read there.
    """
    from mcap.exceptions import EndOfFile
    from mcap.records import Footer
    from mcap.stream_reader import CRCValidationError, StreamReader

    extent = scan(path)
    with open(path, "rb") as fh:
        reader = StreamReader(_Prefix(fh, extent.complete_bytes), validate_crcs=True)
        try:
            for record in reader.records:
                yield record
                if isinstance(record, Footer):
                    return
        except (EndOfFile, CRCValidationError):
            return


def read_messages(path: Path, *, decode: bool = True) -> Iterator[tuple[str, int, Any]]:
    """``(topic, log_time_ns, message)`` of every message up to the last complete chunk.

    ``decode = True`` decodes ROS 2 CDR messages into message objects (``mcap_ros2``); else the
    raw bytes. Works on finished and unfinished files alike.
    """
    from mcap.records import Channel, Message, Schema

    decoders: dict[int, Any] = {}
    factory = None
    if decode:
        from mcap_ros2.decoder import DecoderFactory

        factory = DecoderFactory()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for record in read_records(path):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            channel = channels[record.channel_id]
            if factory is None:
                yield channel.topic, record.log_time, record.data
                continue
            decoder = decoders.get(channel.id)
            if decoder is None:
                schema = schemas.get(channel.schema_id)
                decoder = factory.decoder_for(channel.message_encoding, schema)
                if decoder is None:
                    raise StateError(
                        f"{path}: no decoder for {channel.topic} ({channel.message_encoding})"
                    )
                decoders[channel.id] = decoder
            yield channel.topic, record.log_time, decoder(record.data)


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover` did."""

    path: Path
    was_finished: bool
    messages: int
    last_log_time_ns: int | None
    lost_bytes: int
    """Bytes after the last complete record (the chunk being written when the writer died)."""


def recover(path: Path, out: Path | None = None) -> Recovery:
    """Rewrite ``path`` (or write ``out``) as a finished MCAP of everything that was complete.

    A finished file is left as it is (unless ``out`` asks for a copy). The rewrite goes to a
    temporary file first and replaces the target only when complete.
    """
    from mcap.records import Channel, Header, Message, Schema
    from mcap.writer import Writer

    path = Path(path)
    extent = scan(path)
    target = Path(out) if out is not None else path
    if extent.finished and target == path:
        count, last = 0, None
        for _, log_time, _ in read_messages(path, decode=False):
            count, last = count + 1, log_time
        return Recovery(path, True, count, last, 0)
    tmp = target.with_name(f".{target.name}.recover-{os.getpid()}")
    count, last = 0, None
    try:
        with open(tmp, "wb") as fh:
            writer = Writer(fh)
            started = False
            schema_ids: dict[int, int] = {}
            channel_ids: dict[int, int] = {}
            for record in read_records(path):
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
                    started = True
                    continue
                if not started:
                    writer.start(profile="ros2", library="circform recover")
                    started = True
                if isinstance(record, Schema):
                    schema_ids[record.id] = writer.register_schema(
                        record.name, record.encoding, record.data
                    )
                elif isinstance(record, Channel):
                    channel_ids[record.id] = writer.register_channel(
                        record.topic,
                        record.message_encoding,
                        schema_ids.get(record.schema_id, 0),
                        dict(record.metadata),
                    )
                elif isinstance(record, Message):
                    writer.add_message(
                        channel_ids[record.channel_id],
                        log_time=record.log_time,
                        data=record.data,
                        publish_time=record.publish_time,
                        sequence=record.sequence,
                    )
                    count, last = count + 1, record.log_time
            if not started:
                writer.start(profile="ros2", library="circform recover")
            writer.finish()
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()
    return Recovery(target, extent.finished, count, last, extent.file_bytes - extent.complete_bytes)
