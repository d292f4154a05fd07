"""A lean, streaming MCAP writer (https://mcap.dev/spec): chunked, indexed, with the summary
section (schemas, channels, statistics, metadata index, chunk indexes, summary offsets) and the
footer written by :meth:`McapStream.finish`.

Why not the ``mcap`` package's writer: it builds a record object per message and costs
~40 us a message on a busy 2-core machine, a run file writes five to ten messages a scan;
here a message is two ``struct`` packs into a ``bytearray`` (the tests read the files back
with the ``mcap`` package and with rosbags). Chunks are LZ4-frame compressed (``lz4``, a
rosbags dependency) with the CRC-32 of their records; the data section and summary CRCs
are 0 ("not computed", as the spec allows).
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

MAGIC = b"\x89MCAP0\r\n"

_REC = struct.Struct("<BQ")  # opcode, length
_MSG = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log time, publish time
_IDX = struct.Struct("<QQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX, \
    OP_CHUNK_INDEX = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = \
    0x0B, 0x0C, 0x0D, 0x0E, 0x0F


def _s(text: str) -> bytes:
    b = text.encode("utf-8")
    return _U32.pack(len(b)) + b


def _map(d: dict[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in d.items())
    return _U32.pack(len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return _REC.pack(op, len(body)) + body


class McapStream:
    """Write an MCAP file to ``fh`` (binary, opened by the caller): ``register_schema``,
    ``register_channel``, ``add_message`` (in log-time order), ``add_metadata``, ``finish``."""

    def __init__(self, fh: BinaryIO, profile: str = "ros2", library: str = "mcl",
                 chunk_size: int = 1 << 19, compression: str = "lz4") -> None:
        if compression not in ("lz4", ""):
            raise ValueError(f"MCAP chunk compression '{compression}': lz4 or '' (none)")
        self.fh = fh
        self.chunk_size = int(chunk_size)
        self.compression = compression
        self.schemas: list[bytes] = []  # the records, for the summary
        self.channels: list[bytes] = []
        self.chunk_indexes: list[bytes] = []
        self.metadata: list[tuple[int, int, str]] = []  # (offset, length, name)
        self.counts: dict[int, int] = {}
        self.t_start: int | None = None
        self.t_end = 0
        self._chunk = bytearray()
        self._index: dict[int, bytearray] = {}
        self._c0 = self._c1 = 0
        self.pos = 0
        self._write(MAGIC + _record(OP_HEADER, _s(profile) + _s(library)))

    def _write(self, b: bytes) -> None:
        self.fh.write(b)
        self.pos += len(b)

    # -- data ------------------------------------------------------------------------------
    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self.schemas) + 1
        rec = _record(OP_SCHEMA, _U16.pack(sid) + _s(name) + _s(encoding)
                      + _U32.pack(len(data)) + data)
        self.schemas.append(rec)
        self._chunk += rec
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        cid = len(self.channels) + 1
        rec = _record(OP_CHANNEL, _U16.pack(cid) + _U16.pack(schema_id) + _s(topic)
                      + _s(message_encoding) + _map(metadata or {}))
        self.channels.append(rec)
        self._chunk += rec
        self.counts[cid] = 0
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        ch = self._chunk
        if not self._index:  # the chunk's first message
            self._c0 = self._c1 = log_time
        idx = self._index.get(channel_id)
        if idx is None:
            idx = self._index[channel_id] = bytearray()
        idx += _IDX.pack(log_time, len(ch))
        ch += _MSG.pack(OP_MESSAGE, 22 + len(data), channel_id, sequence & 0xFFFFFFFF,
                        log_time, publish_time)
        ch += data
        if log_time > self._c1:
            self._c1 = log_time
        if log_time < self._c0:
            self._c0 = log_time
        self.counts[channel_id] += 1
        if self.t_start is None or log_time < self.t_start:
            self.t_start = log_time
        if log_time > self.t_end:
            self.t_end = log_time
        if len(ch) >= self.chunk_size:
            self._flush_chunk()

    def _flush_chunk(self) -> None:
        raw = bytes(self._chunk)
        if not raw:
            return
        if self.compression == "lz4":
            import lz4.frame

            data = lz4.frame.compress(raw)
        else:
            data = raw
        t0 = self._c0 if self._index else 0
        t1 = self._c1 if self._index else 0
        body = (_U64.pack(t0) + _U64.pack(t1) + _U64.pack(len(raw))
                + _U32.pack(zlib.crc32(raw)) + _s(self.compression)
                + _U64.pack(len(data)) + data)
        start = self.pos
        self._write(_record(OP_CHUNK, body))
        chunk_len = self.pos - start
        offsets = bytearray()
        idx_start = self.pos
        for cid, entries in self._index.items():
            offsets += _U16.pack(cid) + _U64.pack(self.pos)
            self._write(_record(OP_MESSAGE_INDEX, _U16.pack(cid) + _U32.pack(len(entries))
                                + bytes(entries)))
        self.chunk_indexes.append(_record(OP_CHUNK_INDEX, (
            _U64.pack(t0) + _U64.pack(t1) + _U64.pack(start) + _U64.pack(chunk_len)
            + _U32.pack(len(offsets)) + bytes(offsets) + _U64.pack(self.pos - idx_start)
            + _s(self.compression) + _U64.pack(len(data)) + _U64.pack(len(raw)))))
        self._chunk = bytearray()
        self._index = {}

    def add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        """A metadata record (outside the chunks, as the spec wants)."""
        self._flush_chunk()
        start = self.pos
        self._write(_record(OP_METADATA, _s(name) + _map(metadata)))
        self.metadata.append((start, self.pos - start, name))

    # -- the end ---------------------------------------------------------------------------
    def finish(self) -> None:
        """The last chunk, data end, the summary section and the footer."""
        self._flush_chunk()
        self._write(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = self.pos
        groups: list[tuple[int, int, int]] = []

        def group(op: int, records: list[bytes]) -> None:
            if records:
                start = self.pos
                for r in records:
                    self._write(r)
                groups.append((op, start, self.pos - start))

        group(OP_SCHEMA, self.schemas)
        group(OP_CHANNEL, self.channels)
        counts = b"".join(_U16.pack(k) + _U64.pack(v) for k, v in sorted(self.counts.items()))
        stats = (_U64.pack(sum(self.counts.values())) + _U16.pack(len(self.schemas))
                 + _U32.pack(len(self.channels)) + _U32.pack(0) + _U32.pack(len(self.metadata))
                 + _U32.pack(len(self.chunk_indexes)) + _U64.pack(self.t_start or 0)
                 + _U64.pack(self.t_end) + _U32.pack(len(counts)) + counts)
        group(OP_STATISTICS, [_record(OP_STATISTICS, stats)])
        group(OP_METADATA_INDEX, [
            _record(OP_METADATA_INDEX, _U64.pack(o) + _U64.pack(n) + _s(name))
            for o, n, name in self.metadata])
        group(OP_CHUNK_INDEX, self.chunk_indexes)
        offsets_start = self.pos
        for op, start, length in groups:
            self._write(_record(OP_SUMMARY_OFFSET, bytes([op]) + _U64.pack(start)
                                + _U64.pack(length)))
        self._write(_record(OP_FOOTER, _U64.pack(summary_start) + _U64.pack(offsets_start)
                            + _U32.pack(0)) + MAGIC)
        self.fh.flush()
