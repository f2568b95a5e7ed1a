"""A chunked MCAP writer that takes many messages of a channel at once, as a byte array.

The ``mcap`` package's ``Writer`` costs about 6 µs of Python per message; a 20 s episode at 10 ms
has about 16,000 messages, more than the episode's whole speed budget leaves. Here the messages of
a block of ``T`` times are given per channel as a (T, size) byte array, the Message records' fixed
31-byte headers are filled in with NumPy, and the channels are interleaved row by row
(:meth:`McapWriter.add_block`), so that a chunk holds its messages in log-time order. Everything else (the
header, schemas, channels, metadata, chunks, message indexes, the summary with its statistics,
chunk and metadata indexes and summary offsets, the footer) follows the MCAP specification as the
``mcap`` package writes it, with that package's record classes where a record is written once.

Schemas and channels are written outside chunks, when registered, so a file cut anywhere names
every channel whose messages it holds. Each :meth:`McapWriter.flush` writes the messages added since
the last one as a zstd chunk, followed by its message indexes, and pushes them to the operating system.
"""

from __future__ import annotations

import dataclasses
import struct
import zlib
from collections import defaultdict
from typing import BinaryIO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)

MAGIC = b"\x89MCAP0\r\n"
HEADER_BYTES = 31  # opcode, record length, channel id, sequence, log time, publish time
_HEADER = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"), ("log", "<u8"),
                    ("publish", "<u8")])
assert _HEADER.itemsize == HEADER_BYTES
#: zstd level of the chunks: level 1 compresses an episode as small as the default 3 does, in 60 % of the time
ZSTD_LEVEL = 1


@dataclasses.dataclass
class _Block:
    channels: list[int]  # one per column group, in row order
    log_ns: np.ndarray
    records: list[np.ndarray]  # per channel, (T, record size) bytes: interleaved row by row when written


def _record_bytes(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class McapWriter:
    """Writes an MCAP file to ``stream`` (opened for binary writing); :meth:`finish` completes it.

    Args:
        stream: the file.
        library: the Header's library string.
    """

    def __init__(self, stream: BinaryIO, library: str = "linn-bench") -> None:
        self.stream = stream
        self.offset = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._pending: list[_Block] = []
        self._sequence: dict[int, int] = defaultdict(int)
        self._headers: dict[tuple[int, int], np.ndarray] = {}
        self.counts: dict[int, int] = defaultdict(int)
        self.start_ns: int | None = None
        self.end_ns = 0
        self._zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        self._write(MAGIC)
        self._write(_record_bytes(Header(profile="", library=library)))

    def _write(self, data: bytes) -> None:
        self.stream.write(data)
        self.offset += len(data)

    @property
    def message_count(self) -> int:
        """Messages added so far."""
        return sum(self.counts.values())

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register (and write) a schema; returns its id."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._write(_record_bytes(schema))
        return schema.id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int,
                    metadata: dict[str, str] | None = None) -> int:
        """Register (and write) a channel; returns its id."""
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels.append(channel)
        self._write(_record_bytes(channel))
        return channel.id

    def _header(self, channel_id: int, size: int) -> np.ndarray:
        """The constant 31 bytes before a message of ``size`` bytes on a channel (times and sequence zero)."""
        key = (channel_id, size)
        header = self._headers.get(key)
        if header is None:
            header = np.zeros(1, dtype=_HEADER)
            header["op"], header["length"], header["channel"] = int(Opcode.MESSAGE), HEADER_BYTES - 9 + size, channel_id
            header = self._headers[key] = header.view(np.uint8)
        return header

    def add_block(self, log_ns: np.ndarray, parts: list[tuple[int, np.ndarray]]) -> None:
        """Queue, for the next chunk, one message per row and part, all rows at the times ``log_ns``.

        The messages are written row by row: every part's message of the first time, then of the
        second, and so on.

        Args:
            log_ns: (T,) log times in ns (the publish times too).
            parts: (channel id, (T, size) message bytes), one per channel (a size per part).
        """
        log_ns = np.ascontiguousarray(log_ns, dtype="<i8").reshape(-1)
        rows = log_ns.size
        if rows == 0 or not parts:
            return
        times = log_ns.view(np.uint8).reshape(rows, 8)
        records = []
        for channel_id, payload in parts:
            size = payload.shape[1]
            out = np.empty((rows, HEADER_BYTES + size), dtype=np.uint8)
            out[:, :HEADER_BYTES] = self._header(channel_id, size)
            first = self._sequence[channel_id]
            sequence = np.arange(first, first + rows, dtype=np.uint64) & np.uint64(0xFFFFFFFF)
            out[:, 11:15] = sequence.astype("<u4").view(np.uint8).reshape(rows, 4)
            out[:, 15:23] = times
            out[:, 23:31] = times
            out[:, HEADER_BYTES:] = payload
            records.append(out)
            self._sequence[channel_id] = first + rows
            self.counts[channel_id] += rows
        first, last = int(log_ns.min()), int(log_ns.max())
        self.start_ns = first if self.start_ns is None else min(self.start_ns, first)
        self.end_ns = max(self.end_ns, last)
        self._pending.append(_Block([c for c, _ in parts], log_ns, records))

    def add_message(self, channel_id: int, log_ns: int, data: bytes) -> None:
        """Queue one message (of any size) for the next chunk."""
        self.add_block(np.array([log_ns]), [(channel_id, np.frombuffer(data, dtype=np.uint8)[None, :])])

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a Metadata record (outside chunks) and index it."""
        record = _record_bytes(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=self.offset, length=len(record), name=name))
        self._write(record)

    def flush(self) -> None:
        """Write the queued messages as one chunk and its message indexes; flush the stream."""
        if self._pending:
            self._write_chunk()
        self.stream.flush()

    def _write_chunk(self) -> None:
        pieces: list[bytes] = []
        index: dict[int, list[np.ndarray]] = defaultdict(list)
        position = 0
        for block in self._pending:
            records = block.records[0] if len(block.records) == 1 else np.hstack(block.records)
            rows, width = records.shape
            columns = np.cumsum([0] + [part.shape[1] for part in block.records[:-1]], dtype=np.uint64)
            entries = np.empty((len(block.channels), rows, 2), dtype="<u8")  # (log time, offset in the chunk)
            entries[:, :, 0] = block.log_ns
            entries[:, :, 1] = (np.uint64(position) + np.arange(rows, dtype=np.uint64) * np.uint64(width))[None, :] \
                + columns[:, None]
            for channel_id, table in zip(block.channels, entries):
                index[channel_id].append(table)
            pieces.append(records.tobytes())
            position += rows * width
        start = min(int(b.log_ns.min()) for b in self._pending)
        end = max(int(b.log_ns.max()) for b in self._pending)
        self._pending = []
        raw = b"".join(pieces)
        compressed = self._zstd.compress(raw)
        chunk = _record_bytes(Chunk(message_start_time=start, message_end_time=end, uncompressed_size=len(raw),
                                    uncompressed_crc=zlib.crc32(raw), compression="zstd", data=compressed))
        chunk_at = self.offset
        self._write(chunk)
        indexes_at = self.offset
        offsets: dict[int, int] = {}
        parts = []
        for channel_id, entries in index.items():
            records = entries[0].tobytes() if len(entries) == 1 else np.concatenate(entries).tobytes()
            offsets[channel_id] = indexes_at + sum(len(p) for p in parts)
            parts.append(struct.pack("<BQHI", int(Opcode.MESSAGE_INDEX), 2 + 4 + len(records), channel_id,
                                     len(records)) + records)
        message_indexes = b"".join(parts)
        self._write(message_indexes)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_at, chunk_length=len(chunk),
            message_index_offsets=offsets, message_index_length=len(message_indexes), compression="zstd",
            compressed_size=len(compressed), uncompressed_size=len(raw)))

    def finish(self) -> None:
        """Write the last chunk, the data end, the summary and the footer."""
        self.flush()
        self._write(_record_bytes(DataEnd(data_section_crc=0)))
        summary_start = self.offset
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []
        statistics = Statistics(
            message_count=self.message_count, schema_count=len(self._schemas), channel_count=len(self._channels),
            attachment_count=0, metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self.start_ns or 0, message_end_time=self.end_ns,
            channel_message_counts=dict(self.counts))
        for opcode, records in ((Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
                                (Opcode.STATISTICS, [statistics]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
                                (Opcode.METADATA_INDEX, self._metadata_indexes)):
            if not records:
                continue
            group_start = builder.count
            for record in records:
                record.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                         group_length=builder.count - group_start))
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", int(Opcode.FOOTER), 8 + 8 + 4, summary_start, summary_offset_start), crc)
        self._write(summary)
        self._write(_record_bytes(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                         summary_crc=crc)))
        self._write(MAGIC)
        self.stream.flush()
