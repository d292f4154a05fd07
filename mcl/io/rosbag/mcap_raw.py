"""A record-by-record MCAP reader for files rosbags cannot open: a recorder killed before it
wrote the summary and footer (the common real case), or a copy cut short.

MCAP (https://mcap.dev/spec): 8 magic bytes, then records ``opcode u8, length u64, content``.
Messages live in Chunk records (optionally lz4 / zstd compressed) or at the top level. This
reader walks the records from the start, reads every complete chunk, decodes what it can of a
chunk that the cut runs through (an uncompressed chunk up to its last whole record, a
compressed one as far as its stream decodes), and stops at the first record that runs past the
end of the file or is damaged. It only parses; messages stay raw CDR bytes, deserialized by the
caller with rosbags' typestore (mcl.io.rosbag.ros2_salvage). It does not import rosbags.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_DATA_END = 0x0F
_MAX_RECORD = 1 << 32  # 4 GiB: a longer record length is damage, not data


class McapDamage(Exception):
    """The data stops or is damaged here (message: where and why)."""


@dataclass
class McapSchema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class McapChannel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    msgcount: int = 0


@dataclass
class McapScan:
    """What one pass over the file found."""

    channels: dict[int, McapChannel] = field(default_factory=dict)
    schemas: dict[int, McapSchema] = field(default_factory=dict)
    messages: int = 0
    complete: bool = False  # a Footer was reached
    damage: str | None = None  # where and why the data stops, when it does
    bytes_total: int = 0
    bytes_read: int = 0  # up to the end of the last record read whole
    last_log_time: int | None = None  # ns, of the last message read
    lost_chunk_end_time: int | None = None  # message_end_time of a chunk cut short
    lost_chunk_bytes: tuple[int, int] | None = None  # (decoded, declared) of that chunk


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    if pos + 4 > len(buf):
        raise McapDamage("string length runs past its record")
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise McapDamage("string runs past its record")
    return buf[pos:pos + n].decode("utf-8", errors="replace"), pos + n


def _decompressor(compression: str):
    """A function partial_bytes -> decoded bytes (as much as the stream allows)."""
    if compression == "":
        return lambda data, complete: data
    if compression == "zstd":
        try:
            from compression import zstd  # Python >= 3.14
        except ImportError:
            from backports import zstd

        def unzstd(data, complete):
            if complete:
                return zstd.decompress(data)
            return zstd.ZstdDecompressor().decompress(data)

        return unzstd
    if compression == "lz4":
        import lz4.frame

        def unlz4(data, complete):
            if complete:
                return lz4.frame.decompress(data)
            return lz4.frame.LZ4FrameDecompressor().decompress(data)

        return unlz4
    raise McapDamage(f"unsupported chunk compression '{compression}'")


class McapFile:
    """Sequential access to one .mcap file (see the module doc)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        with open(self.path, "rb") as f:
            magic = f.read(8)
        if magic != MAGIC:
            raise McapDamage(f"{self.path} is not an MCAP file (bad magic)")

    # -- record walking ------------------------------------------------------------------
    def _inner(self, data: bytes, scan: McapScan, wanted, chunk_complete: bool):
        """Records of a chunk's (possibly partial) payload."""
        pos, end = 0, len(data)
        while pos < end:
            if pos + 9 > end:
                if chunk_complete:
                    raise McapDamage("chunk ends inside a record")
                return
            op = data[pos]
            (n,) = struct.unpack_from("<Q", data, pos + 1)
            body = pos + 9
            if body + n > end:
                if chunk_complete:
                    raise McapDamage("chunk record runs past the chunk")
                return  # the cut
            yield from self._record(op, data[body:body + n], scan, wanted)
            pos = body + n

    def _record(self, op: int, body: bytes, scan: McapScan, wanted):
        if op == _OP_SCHEMA:
            if len(body) < 2:
                raise McapDamage("short Schema record")
            (sid,) = struct.unpack_from("<H", body, 0)
            name, p = _string(body, 2)
            enc, p = _string(body, p)
            if p + 4 > len(body):
                raise McapDamage("short Schema record")
            (n,) = struct.unpack_from("<I", body, p)
            scan.schemas.setdefault(sid, McapSchema(sid, name, enc, bytes(body[p + 4:p + 4 + n])))
        elif op == _OP_CHANNEL:
            if len(body) < 4:
                raise McapDamage("short Channel record")
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, p = _string(body, 4)
            enc, p = _string(body, p)
            scan.channels.setdefault(cid, McapChannel(cid, sid, topic, enc))
        elif op == _OP_MESSAGE:
            if len(body) < 22:
                raise McapDamage("short Message record")
            cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", body, 0)
            ch = scan.channels.get(cid)
            if ch is None:
                raise McapDamage(f"message on channel {cid} before its Channel record")
            ch.msgcount += 1
            scan.messages += 1
            scan.last_log_time = log_time
            if cid in wanted:
                yield cid, log_time, bytes(body[22:])

    def records(self, scan: McapScan, wanted=frozenset()) -> Iterator[tuple[int, int, bytes]]:
        """(channel id, log time ns, raw message) of the wanted channels, in file order.
        Fills ``scan``; stops (without raising) where the data stops, noting it in
        ``scan.damage``."""
        size = self.path.stat().st_size
        scan.bytes_total = size
        with open(self.path, "rb") as f:
            f.seek(8)
            pos = 8
            scan.bytes_read = pos
            while True:
                head = f.read(9)
                if not head:
                    scan.damage = f"file ends at byte {pos} without a footer"
                    return
                if len(head) < 9:
                    scan.damage = f"file ends inside the record at byte {pos}"
                    return
                op = head[0]
                (n,) = struct.unpack_from("<Q", head, 1)
                if n > _MAX_RECORD:
                    scan.damage = f"implausible record length {n} at byte {pos}"
                    return
                if op == _OP_FOOTER:
                    scan.complete = True
                    scan.bytes_read = pos + 9 + n
                    return
                if op == _OP_CHUNK:
                    body = f.read(n)
                    complete = len(body) == n
                    try:
                        yield from self._chunk(body, complete, scan, wanted)
                    except McapDamage as e:
                        scan.damage = f"chunk at byte {pos}: {e}"
                        return
                    if not complete:
                        scan.damage = (f"file ends inside the chunk at byte {pos} "
                                       f"({len(body)} of its {n} bytes are there)")
                        return
                elif op in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
                    body = f.read(n)
                    if len(body) < n:
                        scan.damage = f"file ends inside the record at byte {pos}"
                        return
                    try:
                        yield from self._record(op, body, scan, wanted)
                    except McapDamage as e:
                        scan.damage = f"record at byte {pos}: {e}"
                        return
                else:  # header, indexes, statistics, attachments, metadata, data end: skip
                    if pos + 9 + n > size:
                        scan.damage = f"file ends inside the record at byte {pos}"
                        return
                    f.seek(n, 1)
                pos += 9 + n
                scan.bytes_read = pos

    def _chunk(self, body: bytes, complete: bool, scan: McapScan, wanted):
        if len(body) < 32:
            raise McapDamage("chunk header is cut")
        _start, end_time, usize, _crc = struct.unpack_from("<QQQI", body, 0)
        compression, p = _string(body, 28)
        if p + 8 > len(body):
            raise McapDamage("chunk header is cut")
        (rlen,) = struct.unpack_from("<Q", body, p)
        data = body[p + 8:p + 8 + rlen]
        whole = complete and len(data) == rlen
        try:
            payload = _decompressor(compression)(data, whole)
        except McapDamage:
            raise
        except Exception as e:
            if whole:
                raise McapDamage(f"cannot decompress ({compression}): {e}") from None
            payload = b""
        if not whole:
            scan.lost_chunk_end_time = end_time
            scan.lost_chunk_bytes = (len(payload), usize)
        yield from self._inner(payload, scan, wanted, whole)
