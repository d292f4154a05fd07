"""ROS 1 bags read record by record, without their index (a killed recording, a
``.bag.active`` file, a truncated copy): the stream ends where the data stops."""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ...errors import RecordingError
from .common import NS, SeqConnection, normalize_msgtype, normalize_topic

# --------------------------------------------------------------------------- bag backends


class Truncated(Exception):
    """The bag's data ends (or is damaged) before its records do."""


def _parse_header(buf: bytes) -> dict[str, bytes]:
    fields: dict[str, bytes] = {}
    pos, end = 0, len(buf)
    while pos + 4 <= end:
        (n,) = struct.unpack_from("<I", buf, pos)
        pos += 4
        if pos + n > end:
            raise Truncated("record header field runs past the header")
        field = buf[pos:pos + n]
        pos += n
        key, sep, value = field.partition(b"=")
        if not sep:
            raise Truncated("record header field has no '='")
        fields[key.decode("latin-1")] = value
    return fields


_OP_MSGDATA, _OP_BAGHEADER, _OP_CHUNK, _OP_CONNECTION = 0x02, 0x03, 0x05, 0x07


class Ros1Sequential:
    """Reads a ROS 1 bag record by record, without its index (which may be missing)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        self._connections: dict[int, SeqConnection] = {}
        self.truncated: str | None = None
        with path.open("rb") as f:
            magic = f.readline()
            if magic != b"#ROSBAG V2.0\n":
                raise RecordingError(f"{path} is not a ROS 1 bag (version 2.0): bad file magic")
            self.data_start = f.tell()
        counts: dict[int, int] = {}
        try:
            for _conn_id, _t, _raw in self._records(count_only=counts):
                pass
        except Truncated as e:
            self.truncated = str(e)
        self.connections = [c._replace(msgcount=counts.get(c.id, 0))
                            for c in self._connections.values()]
        self.typestore = get_typestore(Stores.EMPTY)
        types: dict = {}
        for c in self.connections:
            try:
                types.update(get_types_from_msg(c.msgdef, c.msgtype))
            except Exception as e:
                raise RecordingError(f"{path}: cannot parse the message definition of "
                                     f"{c.msgtype} (topic {c.topic}): {e}") from None
        self.typestore.register(types)

    def _connection(self, header: dict[str, bytes], data: bytes) -> None:
        conn_id = struct.unpack("<I", header["conn"])[0]
        if conn_id in self._connections:
            return
        fields = _parse_header(data)
        self._connections[conn_id] = SeqConnection(
            conn_id,
            normalize_topic(header.get("topic", fields.get("topic", b"")).decode()),
            normalize_msgtype(fields["type"].decode()),
            fields.get("message_definition", b"").decode(),
            fields.get("md5sum", b"").decode(),
            0,
        )

    def _chunk_records(self, data: bytes, wanted, count_only):
        pos, end = 0, len(data)
        while pos < end:
            if pos + 4 > end:
                raise Truncated("chunk ends inside a record")
            (hlen,) = struct.unpack_from("<I", data, pos)
            hstart = pos + 4
            if hstart + hlen + 4 > end:
                raise Truncated("chunk ends inside a record header")
            header = _parse_header(data[hstart:hstart + hlen])
            (dlen,) = struct.unpack_from("<I", data, hstart + hlen)
            dstart = hstart + hlen + 4
            if dstart + dlen > end:
                raise Truncated("chunk ends inside a message")
            pos = dstart + dlen
            op = header.get("op", b"\xff")[0]
            if op == _OP_CONNECTION:
                self._connection(header, data[dstart:pos])
            elif op == _OP_MSGDATA:
                (conn_id,) = struct.unpack("<I", header["conn"])
                if count_only is not None:
                    count_only[conn_id] = count_only.get(conn_id, 0) + 1
                elif conn_id in wanted:
                    sec, nsec = struct.unpack("<II", header["time"])
                    yield conn_id, sec * NS + nsec, data[dstart:pos]

    @staticmethod
    def _decompress(compression: str, data: bytes, complete: bool) -> bytes:
        if compression == "none":
            return data
        if compression == "bz2":
            if complete:
                return bz2.decompress(data)
            return bz2.BZ2Decompressor().decompress(data)
        if compression == "lz4":
            import lz4.frame

            if complete:
                return lz4.frame.decompress(data)
            return lz4.frame.LZ4FrameDecompressor().decompress(data)
        raise Truncated(f"unsupported chunk compression '{compression}'")

    def _records(self, wanted=frozenset(), count_only=None):
        with self.path.open("rb") as f:
            f.seek(self.data_start)
            while True:
                start = f.tell()
                raw = f.read(4)
                if not raw:
                    return
                if len(raw) < 4:
                    raise Truncated(f"file ends inside a record at byte {start}")
                (hlen,) = struct.unpack("<I", raw)
                if hlen > 1 << 28:
                    raise Truncated(f"implausible record header length {hlen} at byte {start}")
                hbuf = f.read(hlen)
                raw = f.read(4)
                if len(hbuf) < hlen or len(raw) < 4:
                    raise Truncated(f"file ends inside a record header at byte {start}")
                header = _parse_header(hbuf)
                (dlen,) = struct.unpack("<I", raw)
                op = header.get("op", b"\xff")[0]
                if op == _OP_CHUNK:
                    data = f.read(dlen)
                    complete = len(data) == dlen
                    try:
                        payload = self._decompress(header["compression"].decode(), data,
                                                   complete)
                    except Truncated:
                        raise
                    except Exception as e:
                        raise Truncated(f"chunk at byte {start} cannot be decompressed: "
                                         f"{e}") from None
                    yield from self._chunk_records(payload, wanted, count_only)
                    if not complete:
                        raise Truncated(f"file ends inside the chunk at byte {start}")
                elif op == _OP_CONNECTION:
                    data = f.read(dlen)
                    if len(data) < dlen:
                        raise Truncated(f"file ends inside a record at byte {start}")
                    self._connection(header, data)
                elif op == _OP_MSGDATA:  # not valid in v2.0 outside chunks, but harmless
                    data = f.read(dlen)
                    if len(data) < dlen:
                        raise Truncated(f"file ends inside a message at byte {start}")
                    (conn_id,) = struct.unpack("<I", header["conn"])
                    if count_only is not None:
                        count_only[conn_id] = count_only.get(conn_id, 0) + 1
                    elif conn_id in wanted:
                        sec, nsec = struct.unpack("<II", header["time"])
                        yield conn_id, sec * NS + nsec, data
                else:  # bag header, index data, chunk info: skip
                    if f.seek(dlen, 1) > self.size:
                        raise Truncated(f"file ends inside a record at byte {start}")

    def messages(self, connections) -> Iterator[tuple[Any, int, bytes]]:
        by_id = {c.id: c for c in connections}
        for conn_id, t, raw in self._records(wanted=frozenset(by_id)):
            yield by_id[conn_id], t, raw
        if self.truncated:
            raise Truncated(self.truncated)

    def deserialize(self, raw: bytes, msgtype: str):
        return self.typestore.deserialize_ros1(raw, msgtype)

    def close(self) -> None:
        pass
