"""ROS 1 ``.bag`` and ROS 2 (sqlite3 / mcap) bag reading and writing.

This is the only module of the project that imports ``rosbags``. Readers yield the ROS-free
stream of :mod:`mcl.recording`: scans (sensor_msgs/LaserScan) with the odometry pose of the base
interpolated at each scan stamp, from /tf (``odom -> ... -> base``) or nav_msgs/Odometry, and the
laser mount from /tf_static.

ROS 1 bags whose index is missing or damaged (a recording that was killed, a ``.bag.active``
file, a truncated copy) are read record by record from the start; the stream then ends with a
:class:`~mcl.errors.RecordingError` at the point where the data stops.
"""

from __future__ import annotations

import bisect
import bz2
import math
import re
import struct
from collections import deque
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..config import RecordingConfig
from ..errors import RecordingError, ScanError
from ..recording import Frame, Recording, RecordingStats
from ..textfiles import parse_yaml, read_text
from ..types import LaserMount, OdomSample, Pose2D, Scan, wrap_angle

__all__ = ["RosbagRecording", "open_rosbag", "write_rosbag"]

LASERSCAN_TYPES = frozenset({"sensor_msgs/msg/LaserScan", "sensor_msgs/LaserScan"})
ODOMETRY_TYPES = frozenset({"nav_msgs/msg/Odometry", "nav_msgs/Odometry"})
TF_TYPES = frozenset({"tf2_msgs/msg/TFMessage", "tf2_msgs/TFMessage", "tf/msg/tfMessage",
                      "tf/tfMessage"})
TF_TOPICS = ("/tf", "tf")
TF_STATIC_TOPICS = ("/tf_static", "tf_static")
WRITE_FORMATS = ("ros1", "sqlite3", "mcap")

_TFMESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms"
_NS = 1_000_000_000


# --------------------------------------------------------------------------- 3-D transforms
# A transform is a tuple (tx, ty, tz, qx, qy, qz, qw) with a unit quaternion: the pose of a
# child frame in its parent frame. Plain tuples are much faster than numpy for single poses.

_IDENTITY = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def _tf_from_parts(t, q) -> tuple:
    n = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    vals = (t.x, t.y, t.z, q.x, q.y, q.z, q.w)
    if not (n > 1e-9 and all(math.isfinite(v) for v in vals)):
        raise ValueError(f"transform is not finite or has a zero quaternion: {vals}")
    return (float(t.x), float(t.y), float(t.z), q.x / n, q.y / n, q.z / n, q.w / n)


def _rotate(qx, qy, qz, qw, vx, vy, vz):
    # v' = v + 2w (q x v) + 2 q x (q x v)
    cx = qy * vz - qz * vy
    cy = qz * vx - qx * vz
    cz = qx * vy - qy * vx
    dx = qy * cz - qz * cy
    dy = qz * cx - qx * cz
    dz = qx * cy - qy * cx
    return (vx + 2.0 * (qw * cx + dx), vy + 2.0 * (qw * cy + dy), vz + 2.0 * (qw * cz + dz))


def _compose(a: tuple, b: tuple) -> tuple:
    """``a * b``: b (expressed in a's child frame) in a's parent frame."""
    ax, ay, az, aqx, aqy, aqz, aqw = a
    bx, by, bz, bqx, bqy, bqz, bqw = b
    rx, ry, rz = _rotate(aqx, aqy, aqz, aqw, bx, by, bz)
    return (
        ax + rx, ay + ry, az + rz,
        aqw * bqx + aqx * bqw + aqy * bqz - aqz * bqy,
        aqw * bqy - aqx * bqz + aqy * bqw + aqz * bqx,
        aqw * bqz + aqx * bqy - aqy * bqx + aqz * bqw,
        aqw * bqw - aqx * bqx - aqy * bqy - aqz * bqz,
    )


def _inverse(a: tuple) -> tuple:
    x, y, z, qx, qy, qz, qw = a
    rx, ry, rz = _rotate(-qx, -qy, -qz, qw, x, y, z)
    return (-rx, -ry, -rz, -qx, -qy, -qz, qw)


def _planar(a: tuple) -> Pose2D:
    """Project to the plane: x, y and the yaw of the child's x axis."""
    x, y, _z, qx, qy, qz, qw = a
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)
    return Pose2D(float(x), float(y), wrap_angle(float(yaw)))


def _z_axis_z(a: tuple) -> float:
    """z component of the child's z axis in the parent frame (R[2, 2])."""
    _x, _y, _z, qx, qy, qz, qw = a
    return qw * qw - qx * qx - qy * qy + qz * qz


def _frame(name: str) -> str:
    return name.strip().lstrip("/")


def _stamp(t) -> float:
    return float(t.sec) + float(t.nanosec) * 1e-9


class _TfGraph:
    """Edges child -> (parent, transform) of a tf tree; chains are looked up through it."""

    def __init__(self) -> None:
        self.edges: dict[str, tuple[str, tuple]] = {}

    def set(self, parent: str, child: str, tf: tuple) -> None:
        self.edges[child] = (parent, tf)

    def describe(self, limit: int = 12) -> str:
        items = [f"{p}->{c}" for c, (p, _) in self.edges.items()]
        if not items:
            return "none"
        more = f", ... ({len(items) - limit} more)" if len(items) > limit else ""
        return ", ".join(items[:limit]) + more


def _ancestry(parents: dict[str, str], frame: str) -> list[str]:
    out = [frame]
    seen = {frame}
    while frame in parents:
        frame = parents[frame]
        if frame in seen:  # a cycle: tf data is broken, stop walking
            break
        seen.add(frame)
        out.append(frame)
    return out


def _chain(parents: dict[str, str], target: str, source: str) -> list[tuple[str, bool]] | None:
    """Steps whose product is the pose of ``source`` in ``target``.

    Each step is ``(child, forward)``: the edge (parent <- child) as is, or inverted.
    None when the frames are not connected.
    """
    if target == source:
        return []
    up_s = _ancestry(parents, source)
    up_t = _ancestry(parents, target)
    pos_t = {f: i for i, f in enumerate(up_t)}
    common = next((i for i, f in enumerate(up_s) if f in pos_t), None)
    if common is None:
        return None
    j = pos_t[up_s[common]]
    steps = [(up_t[k], False) for k in range(j)]  # inv(T_C_target)
    steps += [(up_s[k], True) for k in range(common - 1, -1, -1)]  # T_C_source
    return steps


def _evaluate(steps: list[tuple[str, bool]], values: dict[str, tuple]) -> tuple:
    out = _IDENTITY
    for child, forward in steps:
        tf = values[child]
        out = _compose(out, tf if forward else _inverse(tf))
    return out


# --------------------------------------------------------------------------- bag backends


class _Truncated(Exception):
    """The bag's data ends (or is damaged) before its records do."""


class _SeqConnection(NamedTuple):
    id: int
    topic: str
    msgtype: str
    msgdef: str
    md5sum: str
    msgcount: int


def _normalize_msgtype(name: str) -> str:
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def _normalize_topic(name: str) -> str:
    lead = "/" if name.startswith("/") else ""
    return lead + "/".join(x for x in name.split("/") if x)


def _parse_header(buf: bytes) -> dict[str, bytes]:
    fields: dict[str, bytes] = {}
    pos, end = 0, len(buf)
    while pos + 4 <= end:
        (n,) = struct.unpack_from("<I", buf, pos)
        pos += 4
        if pos + n > end:
            raise _Truncated("record header field runs past the header")
        field = buf[pos:pos + n]
        pos += n
        key, sep, value = field.partition(b"=")
        if not sep:
            raise _Truncated("record header field has no '='")
        fields[key.decode("latin-1")] = value
    return fields


_OP_MSGDATA, _OP_BAGHEADER, _OP_CHUNK, _OP_CONNECTION = 0x02, 0x03, 0x05, 0x07


class _Ros1Sequential:
    """Reads a ROS 1 bag record by record, without its index (which may be missing)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        self._connections: dict[int, _SeqConnection] = {}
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
        except _Truncated as e:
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
        self._connections[conn_id] = _SeqConnection(
            conn_id,
            _normalize_topic(header.get("topic", fields.get("topic", b"")).decode()),
            _normalize_msgtype(fields["type"].decode()),
            fields.get("message_definition", b"").decode(),
            fields.get("md5sum", b"").decode(),
            0,
        )

    def _chunk_records(self, data: bytes, wanted, count_only):
        pos, end = 0, len(data)
        while pos < end:
            if pos + 4 > end:
                raise _Truncated("chunk ends inside a record")
            (hlen,) = struct.unpack_from("<I", data, pos)
            hstart = pos + 4
            if hstart + hlen + 4 > end:
                raise _Truncated("chunk ends inside a record header")
            header = _parse_header(data[hstart:hstart + hlen])
            (dlen,) = struct.unpack_from("<I", data, hstart + hlen)
            dstart = hstart + hlen + 4
            if dstart + dlen > end:
                raise _Truncated("chunk ends inside a message")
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
                    yield conn_id, sec * _NS + nsec, data[dstart:pos]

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
        raise _Truncated(f"unsupported chunk compression '{compression}'")

    def _records(self, wanted=frozenset(), count_only=None):
        with self.path.open("rb") as f:
            f.seek(self.data_start)
            while True:
                start = f.tell()
                raw = f.read(4)
                if not raw:
                    return
                if len(raw) < 4:
                    raise _Truncated(f"file ends inside a record at byte {start}")
                (hlen,) = struct.unpack("<I", raw)
                if hlen > 1 << 28:
                    raise _Truncated(f"implausible record header length {hlen} at byte {start}")
                hbuf = f.read(hlen)
                raw = f.read(4)
                if len(hbuf) < hlen or len(raw) < 4:
                    raise _Truncated(f"file ends inside a record header at byte {start}")
                header = _parse_header(hbuf)
                (dlen,) = struct.unpack("<I", raw)
                op = header.get("op", b"\xff")[0]
                if op == _OP_CHUNK:
                    data = f.read(dlen)
                    complete = len(data) == dlen
                    try:
                        payload = self._decompress(header["compression"].decode(), data,
                                                   complete)
                    except _Truncated:
                        raise
                    except Exception as e:
                        raise _Truncated(f"chunk at byte {start} cannot be decompressed: "
                                         f"{e}") from None
                    yield from self._chunk_records(payload, wanted, count_only)
                    if not complete:
                        raise _Truncated(f"file ends inside the chunk at byte {start}")
                elif op == _OP_CONNECTION:
                    data = f.read(dlen)
                    if len(data) < dlen:
                        raise _Truncated(f"file ends inside a record at byte {start}")
                    self._connection(header, data)
                elif op == _OP_MSGDATA:  # not valid in v2.0 outside chunks, but harmless
                    data = f.read(dlen)
                    if len(data) < dlen:
                        raise _Truncated(f"file ends inside a message at byte {start}")
                    (conn_id,) = struct.unpack("<I", header["conn"])
                    if count_only is not None:
                        count_only[conn_id] = count_only.get(conn_id, 0) + 1
                    elif conn_id in wanted:
                        sec, nsec = struct.unpack("<II", header["time"])
                        yield conn_id, sec * _NS + nsec, data
                else:  # bag header, index data, chunk info: skip
                    if f.seek(dlen, 1) > self.size:
                        raise _Truncated(f"file ends inside a record at byte {start}")

    def messages(self, connections) -> Iterator[tuple[Any, int, bytes]]:
        by_id = {c.id: c for c in connections}
        for conn_id, t, raw in self._records(wanted=frozenset(by_id)):
            yield by_id[conn_id], t, raw
        if self.truncated:
            raise _Truncated(self.truncated)

    def deserialize(self, raw: bytes, msgtype: str):
        return self.typestore.deserialize_ros1(raw, msgtype)

    def close(self) -> None:
        pass


class _AnyBackend:
    def __init__(self, paths: list[Path], is2: bool) -> None:
        default = get_typestore(Stores.ROS2_HUMBLE) if is2 else None
        self.reader = AnyReader(paths, default_typestore=default)
        self.reader.open()
        self.connections = list(self.reader.connections)

    def messages(self, connections):
        return self.reader.messages(connections=connections)

    def deserialize(self, raw: bytes, msgtype: str):
        return self.reader.deserialize(raw, msgtype)

    def close(self) -> None:
        if self.reader.stack is not None:
            self.reader.close()


def _ros2_typestore(schemas=()):
    """rosbags' Humble typestore, plus the ``ros2msg`` definitions a bag carries for types it
    does not know (best effort: a type that cannot be registered is only an error when one of
    its messages is decoded)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    for name, encoding, text in schemas:
        name = _normalize_msgtype(name)
        if encoding != "ros2msg" or name in store.fielddefs:
            continue
        try:
            store.register(get_types_from_msg(text.split("\n====")[0], name))
        except Exception:
            pass
    return store


def _metadata_counts(folder: Path | None) -> dict[str, int]:
    """Message counts per topic from a ROS 2 ``metadata.yaml`` (empty when there is none or
    it cannot be read)."""
    if folder is None or not (folder / "metadata.yaml").is_file():
        return {}
    try:
        doc = parse_yaml(read_text(folder / "metadata.yaml", "ROS 2 bag metadata",
                                   RecordingError).text, "metadata.yaml", RecordingError)
        info = doc["rosbag2_bagfile_information"]["topics_with_message_count"]
        return {_normalize_topic(t["topic_metadata"]["name"]): int(t["message_count"])
                for t in info}
    except Exception:
        return {}


def _lost_note(read: dict[str, int], listed: dict[str, int]) -> str:
    lost = {t: n - read.get(t, 0) for t, n in listed.items() if n > read.get(t, 0)}
    if not lost:
        return f"; metadata.yaml lists {sum(listed.values())} messages, all read" \
            if listed else ""
    total = sum(listed.values())
    return (f"; metadata.yaml lists {total} messages, {total - sum(lost.values())} were read "
            f"({', '.join(f'{t}: {n} lost' for t, n in sorted(lost.items()))})")


class _McapSequential:
    """ROS 2 mcap files read record by record (mcl.io.mcap_raw), for files rosbags refuses:
    no footer/summary (a recorder killed mid-run) or a copy cut short."""

    def __init__(self, files: list[Path], folder: Path | None) -> None:
        from .mcap_raw import McapFile, McapScan

        self.files = [McapFile(f) for f in files]
        self.scans = [McapScan() for _ in files]
        for mf, scan in zip(self.files, self.scans):
            for _ in mf.records(scan):
                pass
        self.connections: list[_SeqConnection] = []
        self._key: dict[tuple[int, int], _SeqConnection] = {}
        schemas = []
        for i, scan in enumerate(self.scans):
            for ch in scan.channels.values():
                sch = scan.schemas.get(ch.schema_id)
                if sch is None:
                    continue
                if ch.message_encoding != "cdr":
                    continue
                text = sch.data.decode("utf-8", errors="replace")
                schemas.append((sch.name, sch.encoding, text))
                conn = _SeqConnection(len(self.connections) + 1, _normalize_topic(ch.topic),
                                      _normalize_msgtype(sch.name), text, "", ch.msgcount)
                self.connections.append(conn)
                self._key[(i, ch.id)] = conn
        self.typestore = _ros2_typestore(schemas)
        notes = []
        for mf, scan in zip(self.files, self.scans):
            if scan.complete or scan.damage is None:
                continue
            note = (f"{mf.path.name}: {scan.damage}; read {scan.messages} messages, "
                    f"whole records up to byte {scan.bytes_read} of {scan.bytes_total}")
            if scan.lost_chunk_end_time is not None and scan.last_log_time is not None:
                lost_s = max(scan.lost_chunk_end_time - scan.last_log_time, 0) / _NS
                done, size = scan.lost_chunk_bytes or (0, 0)
                note += (f"; the cut chunk held {lost_s:.2f} s more after the last message "
                         f"read ({done} of its {size} bytes decoded), what followed it is "
                         f"unknown")
            notes.append(note)
        read: dict[str, int] = {}
        for c in self.connections:
            read[c.topic] = read.get(c.topic, 0) + c.msgcount
        lost = _lost_note(read, _metadata_counts(folder))
        self.truncated = ("; ".join(notes) + lost) if notes or lost else None

    def messages(self, connections) -> Iterator[tuple[Any, int, bytes]]:
        from .mcap_raw import McapScan

        ids = {c.id for c in connections}
        for i, mf in enumerate(self.files):
            wanted = {cid: c for (fi, cid), c in self._key.items() if fi == i and c.id in ids}
            if not wanted:
                continue
            for cid, t, raw in mf.records(McapScan(), frozenset(wanted)):
                yield wanted[cid], t, raw

    def deserialize(self, raw: bytes, msgtype: str):
        return self.typestore.deserialize_cdr(raw, msgtype)

    def close(self) -> None:
        pass


class _SqliteSalvage:
    """A ROS 2 sqlite3 bag that sqlite calls malformed (a truncated copy): the file is padded
    to the size its header declares in a temporary copy, then the ``messages`` table is read in
    row order up to the first damaged page."""

    def __init__(self, files: list[Path], folder: Path | None) -> None:
        import sqlite3
        import tempfile

        self._tmp = tempfile.TemporaryDirectory(prefix="mcl-salvage-")
        self.dbs = []
        notes = []
        self.connections: list[_SeqConnection] = []
        self._key: dict[tuple[int, int], _SeqConnection] = {}
        schemas = []
        for i, f in enumerate(files):
            raw = f.read_bytes()
            if len(raw) < 100 or not raw.startswith(b"SQLite format 3\x00"):
                raise RecordingError(f"{f} is not an sqlite3 database")
            page = int.from_bytes(raw[16:18], "big")
            page = 65536 if page == 1 else page
            declared = int.from_bytes(raw[28:32], "big") * page
            copy = Path(self._tmp.name) / f"{i}.db3"
            copy.write_bytes(raw + b"\0" * max(declared - len(raw), 0))
            con = sqlite3.connect(f"file:{copy}?mode=ro", uri=True)
            try:
                topics = con.execute("SELECT id, name, type, serialization_format "
                                     "FROM topics").fetchall()
            except sqlite3.Error as e:
                raise RecordingError(f"{f}: the topics table is lost ({e})") from None
            counts, last, err = self._scan(con, None)
            for tid, name, typ, fmt in topics:
                if fmt != "cdr":
                    continue
                conn = _SeqConnection(len(self.connections) + 1, _normalize_topic(name),
                                      _normalize_msgtype(typ), "", "", counts.get(tid, 0))
                self.connections.append(conn)
                self._key[(i, tid)] = conn
                schemas.append((typ, "", ""))
            self.dbs.append(con)
            if err is not None or len(raw) < declared:
                notes.append(f"{f.name}: {len(raw)} of the {declared} bytes its header declares"
                             f" are there; read {sum(counts.values())} messages (up to message"
                             f" id {last}) before {err or 'the end'}")
        self.typestore = _ros2_typestore()
        read: dict[str, int] = {}
        for c in self.connections:
            read[c.topic] = read.get(c.topic, 0) + c.msgcount
        lost = _lost_note(read, _metadata_counts(folder))
        self.truncated = ("; ".join(notes) + lost) if notes or lost else None

    @staticmethod
    def _scan(con, wanted):
        """(counts per topic id, last id, error text or None) of a row-order pass; with
        ``wanted`` a generator of rows instead."""
        import sqlite3

        counts: dict[int, int] = {}
        last = None
        try:
            for mid, tid, _t in con.execute("SELECT id, topic_id, timestamp FROM messages"):
                if tid is None or mid is None:
                    break
                counts[tid] = counts.get(tid, 0) + 1
                last = mid
        except sqlite3.Error as e:
            return counts, last, f"a damaged page ({e})"
        return counts, last, None

    def messages(self, connections) -> Iterator[tuple[Any, int, bytes]]:
        import sqlite3

        ids = {c.id for c in connections}
        for i, con in enumerate(self.dbs):
            wanted = {tid: c for (fi, tid), c in self._key.items() if fi == i and c.id in ids}
            if not wanted:
                continue
            try:
                for tid, t, data in con.execute("SELECT topic_id, timestamp, data "
                                                "FROM messages"):
                    if tid is None or t is None or data is None:
                        break
                    if tid in wanted:
                        yield wanted[tid], int(t), bytes(data)
            except sqlite3.Error:
                pass  # the damage: noted at open

    def deserialize(self, raw: bytes, msgtype: str):
        return self.typestore.deserialize_cdr(raw, msgtype)

    def close(self) -> None:
        for con in self.dbs:
            con.close()
        self.dbs = []
        self._tmp.cleanup()


def _first_line(e: BaseException) -> str:
    text = str(e).strip() or type(e).__name__
    return text.splitlines()[0]


def _resolve_path(path: Path) -> tuple[Path, list[Path], str, bool]:
    """(the bag, paths for the reader, source name, ros1_sequential)."""
    if not path.exists():
        raise RecordingError(f"recording {path} does not exist")
    name = path.name.lower()
    if path.is_file() and name.endswith(".bag"):
        return path, [path], "ros1", False
    if path.is_file() and name.endswith(".bag.active"):
        return path, [path], "ros1", True
    if path.is_file() and path.suffix.lower() in (".db3", ".mcap"):
        if (path.parent / "metadata.yaml").exists():
            return _resolve_path(path.parent)
        return path, [path], "ros2-sqlite3" if path.suffix.lower() == ".db3" else "ros2-mcap", False
    if path.is_dir():
        meta = path / "metadata.yaml"
        storage = ""
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".db3", ".mcap"))
        if meta.exists():
            try:
                text = read_text(meta, "ROS 2 bag metadata", RecordingError).text
                parse_yaml(text, f"ROS 2 bag metadata {meta}", RecordingError)  # the guards
                m = re.search(r"storage_identifier:\s*['\"]?(\w+)", text)
            except RecordingError:
                if not files:
                    raise
                m = None  # unreadable metadata.yaml: the storage files are read directly
            storage = m.group(1) if m else ""
            if storage:
                return path, [path], f"ros2-{storage}", False
            if not files:
                raise RecordingError(f"{meta} has no storage_identifier: not a ROS 2 bag?")
        if files:  # a bag folder without metadata.yaml (e.g. an interrupted recording)
            kinds = {p.suffix.lower() for p in files}
            if len(kinds) > 1:
                raise RecordingError(f"bag folder {path} mixes .db3 and .mcap files and has no "
                                     f"metadata.yaml")
            return path, files, "ros2-sqlite3" if ".db3" in kinds else "ros2-mcap", False
        raise RecordingError(f"{path} is a folder without metadata.yaml, .db3 or .mcap files: "
                             f"not a ROS 2 bag")
    raise RecordingError(f"{path} is not a ROS bag (expected a .bag file, a ROS 2 bag folder, "
                         f"or a .db3 / .mcap file)")


# --------------------------------------------------------------------------- the reader


class RosbagRecording(Recording):
    """A ROS 1 or ROS 2 bag as a :class:`mcl.recording.Recording`.

    Besides the base attributes: ``odom_source`` ("tf", "odometry", or "none" when
    ``recording.odom_source`` is "none": then no odometry is read, ``has_odometry`` is False
    and every frame has ``odom=None``), ``odom_topic`` (the
    Odometry topic when that is the source), ``odom_chain`` (frames from the odom frame to the
    base frame when /tf is the source), ``scan_frame_id``, ``laser_mount_source``.
    """

    def __init__(self, path: str | Path, cfg: RecordingConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg if cfg is not None else RecordingConfig()
        bag, paths, self.source, sequential = _resolve_path(Path(path))
        self.path = str(bag)
        self._open_notes: list[str] = []
        self._backend: Any = None
        self.odom_topic = ""
        self.odom_chain: list[str] = []
        self.laser_mount_source = ""
        if bag.is_dir() and (bag / "metadata.yaml").exists() and paths != [bag]:
            self._open_notes.append(f"{bag / 'metadata.yaml'} is unreadable or has no "
                                    f"storage_identifier; read the storage files directly")
        self._open(paths, sequential)
        try:
            self._setup()
        except BaseException:
            self.close()
            raise
        self.stats = RecordingStats(notes=list(self._open_notes))

    # -- opening -------------------------------------------------------------------------

    def _open(self, paths: list[Path], sequential: bool) -> None:
        if not sequential:
            try:
                self._backend = _AnyBackend(paths, is2=self.source != "ros1")
                return
            except Exception as e:
                if self.source != "ros1":
                    self._open_ros2_fallback(paths, _first_line(e))
                    return
                reason = _first_line(e)
        else:
            reason = "an unfinished .bag.active recording"
        try:
            self._backend = _Ros1Sequential(paths[0])
        except RecordingError:
            raise
        except Exception as e:
            raise RecordingError(f"cannot open ROS 1 bag {self.path}: {_first_line(e)} "
                                 f"(index: {reason})") from None
        self._open_notes.append(f"bag index unusable ({reason}); read the records in file order")
        if self._backend.truncated:
            self._open_notes.append(f"bag data ends early: {self._backend.truncated}")

    def _open_ros2_fallback(self, paths: list[Path], reason: str) -> None:
        """rosbags refused the ROS 2 bag: read its storage files ourselves (see the salvage
        backends), or raise RecordingError with rosbags' reason."""
        folder = paths[0] if paths[0].is_dir() else None
        suffix = ".mcap" if self.source == "ros2-mcap" else ".db3"
        files = (sorted(p for p in folder.iterdir() if p.suffix.lower() == suffix)
                 if folder is not None else list(paths))
        if folder is not None and files:
            try:  # e.g. a metadata.yaml rosbags cannot parse (not UTF-8, hand-edited)
                self._backend = _AnyBackend(files, is2=True)
                self._open_notes.append(f"rosbags cannot use {folder / 'metadata.yaml'} "
                                        f"({reason}); read the {suffix} files directly")
                return
            except Exception:
                pass
        backend = _McapSequential if suffix == ".mcap" else _SqliteSalvage
        try:
            if not files:
                raise RecordingError("no storage files")
            self._backend = backend(files, folder)
        except Exception as e:
            why = f"{reason}; reading it record by record failed too: {_first_line(e)}" \
                if files else reason
            raise RecordingError(f"cannot open ROS 2 bag {self.path}: {why}") from None
        self._open_notes.append(f"rosbags cannot open the bag ({reason}); read its records "
                                f"in file order")
        if self._backend.truncated:
            self._open_notes.append(f"bag data ends early: {self._backend.truncated}")

    def _read(self, connections, what: str, tolerate_truncation: bool = True):
        """Deserialized messages of ``connections`` (for the set-up passes)."""
        if not connections:  # rosbags reads every message for an empty filter
            return
        it = self._backend.messages(connections)
        idx = 0
        while True:
            try:
                conn, t, raw = next(it)
            except StopIteration:
                return
            except _Truncated:
                if tolerate_truncation:
                    return
                raise
            except Exception as e:
                raise RecordingError(f"{self.path}: cannot read {what} (after message {idx}): "
                                     f"{_first_line(e)}") from None
            try:
                msg = self._backend.deserialize(raw, conn.msgtype)
            except Exception as e:
                raise RecordingError(f"{self.path}: cannot decode {conn.msgtype} message {idx} "
                                     f"on {conn.topic}: {_first_line(e)}") from None
            idx += 1
            yield conn, t, msg

    def _setup(self) -> None:
        cfg = self.cfg
        conns = self._backend.connections
        by_type: dict[str, dict[str, list]] = {"scan": {}, "odom": {}, "tf": {}, "tf_static": {}}
        other = 0
        for c in conns:
            if c.msgtype in LASERSCAN_TYPES:
                by_type["scan"].setdefault(c.topic, []).append(c)
            elif c.msgtype in ODOMETRY_TYPES:
                by_type["odom"].setdefault(c.topic, []).append(c)
            elif c.msgtype in TF_TYPES and c.topic in TF_TOPICS:
                by_type["tf"].setdefault(c.topic, []).append(c)
            elif c.msgtype in TF_TYPES and c.topic in TF_STATIC_TOPICS:
                by_type["tf_static"].setdefault(c.topic, []).append(c)
            else:
                other += max(int(c.msgcount or 0), 0)
        self._unknown_records = other

        # --- scan topic
        scans = by_type["scan"]
        if cfg.scan_topic:
            want = [t for t in scans if t == cfg.scan_topic or t.lstrip("/") ==
                    cfg.scan_topic.lstrip("/")]
            if not want:
                all_topics = sorted({c.topic for c in conns})
                raise RecordingError(
                    f"{self.path}: scan topic '{cfg.scan_topic}' (recording.scan_topic) is not "
                    f"a sensor_msgs/LaserScan topic of this bag (LaserScan topics: "
                    f"{', '.join(sorted(scans)) or 'none'}; all topics: "
                    f"{', '.join(all_topics) or 'none'})")
            self.scan_topic = want[0]
        elif len(scans) == 1:
            self.scan_topic = next(iter(scans))
        elif not scans:
            raise RecordingError(f"{self.path}: no sensor_msgs/LaserScan topic (topics: "
                                 f"{', '.join(sorted({c.topic for c in conns})) or 'none'})")
        else:
            raise RecordingError(
                f"{self.path}: several sensor_msgs/LaserScan topics ({', '.join(sorted(scans))});"
                f" choose one with the recording.scan_topic config key (--scan-topic)")
        self._scan_conns = scans[self.scan_topic]
        self.n_scans_hint = sum(int(c.msgcount or 0) for c in self._scan_conns) or None
        self._tf_conns = [c for v in by_type["tf"].values() for c in v]
        static_conns = [c for v in by_type["tf_static"].values() for c in v]

        # --- static transforms
        static = _TfGraph()
        for _c, _t, msg in self._read(static_conns, "/tf_static"):
            for tr in msg.transforms:
                try:
                    tf = _tf_from_parts(tr.transform.translation, tr.transform.rotation)
                except ValueError as e:
                    self._open_notes.append(f"ignored a /tf_static transform "
                                            f"{tr.header.frame_id}->{tr.child_frame_id}: {e}")
                    continue
                static.set(_frame(tr.header.frame_id), _frame(tr.child_frame_id), tf)
        self._static = static

        # --- the scan frame, from the first scan
        self.scan_frame_id = ""
        first_scan_seen = False
        for _c, _t, msg in self._read(self._scan_conns, self.scan_topic):
            self.scan_frame_id = _frame(msg.header.frame_id)
            first_scan_seen = True
            break
        if not first_scan_seen:
            raise RecordingError(f"{self.path}: scan topic {self.scan_topic} has no messages")

        base, odom = _frame(cfg.base_frame_id), _frame(cfg.odom_frame_id)
        self._base, self._odom = base, odom
        laser = self.scan_frame_id
        static_parents = {c: p for c, (p, _) in static.edges.items()}

        need_mount = (cfg.laser_pose is None and laser not in ("", base)
                      and _chain(static_parents, base, laser) is None)
        need_chain = cfg.odom_source in ("auto", "tf") and bool(self._tf_conns)

        # --- discovery pass over /tf: the odom chain and (fallback) the laser mount
        dynamic = _TfGraph()
        chain_steps = None
        mount_steps = None
        if need_chain or need_mount:
            for _c, _t, msg in self._read(self._tf_conns, "/tf"):
                new = False
                for tr in msg.transforms:
                    child = _frame(tr.child_frame_id)
                    if child in dynamic.edges:
                        continue
                    try:
                        tf = _tf_from_parts(tr.transform.translation, tr.transform.rotation)
                    except ValueError:
                        continue
                    dynamic.set(_frame(tr.header.frame_id), child, tf)
                    new = True
                if not new:
                    continue
                parents = {**static_parents, **{c: p for c, (p, _) in dynamic.edges.items()}}
                if need_chain and chain_steps is None:
                    steps = _chain(parents, odom, base)
                    if steps is not None and any(c in dynamic.edges for c, _ in steps):
                        chain_steps = steps
                if need_mount and mount_steps is None:
                    mount_steps = _chain(parents, base, laser)
                if (chain_steps is not None or not need_chain) and \
                        (mount_steps is not None or not need_mount):
                    break
        self._dynamic = dynamic

        self._setup_odometry(by_type["odom"], chain_steps)
        self._setup_mount(mount_steps)

    def _setup_odometry(self, odom_topics: dict[str, list], chain_steps) -> None:
        cfg = self.cfg
        base, odom = self._base, self._odom
        self._chain_steps = None
        self._odom_conns: list = []
        if cfg.odom_source == "none":
            self.odom_source = "none"
            self.has_odometry = False
            self._open_notes.append("odometry not read (recording.odom_source is 'none'): "
                                    "frames carry no odometry")
            return
        if chain_steps is not None:
            self.odom_source = "tf"
            self._chain_steps = chain_steps
            self._chain_dynamic = {c: self._dynamic.edges[c][0] for c, _ in chain_steps
                                   if c in self._dynamic.edges}
            self._chain_static = {c: self._static.edges[c][1] for c, _ in chain_steps
                                  if c not in self._dynamic.edges}
            parents = {**{c: p for c, (p, _) in self._static.edges.items()},
                       **{c: p for c, (p, _) in self._dynamic.edges.items()}}
            self.odom_chain = list(reversed(_ancestry(parents, base)))
            if odom in self.odom_chain:
                self.odom_chain = self.odom_chain[self.odom_chain.index(odom):]
            return

        tf_desc = (f"no /tf topic for the transform chain from '{odom}' to '{base}'"
                   if not self._tf_conns else
                   f"no transform chain from '{odom}' to '{base}' on /tf (edges seen: "
                   f"{self._dynamic.describe()})")
        if cfg.odom_source == "tf":
            raise RecordingError(f"{self.path}: no odometry: {tf_desc} (recording.odom_source "
                                 f"is 'tf'; check recording.odom_frame_id / base_frame_id)")
        # odometry messages
        if cfg.odom_topic:
            want = [t for t in odom_topics if t.lstrip("/") == cfg.odom_topic.lstrip("/")]
            if not want:
                raise RecordingError(
                    f"{self.path}: odometry topic '{cfg.odom_topic}' (recording.odom_topic) is "
                    f"not a nav_msgs/Odometry topic of this bag (Odometry topics: "
                    f"{', '.join(sorted(odom_topics)) or 'none'}; {tf_desc})")
            topic = want[0]
        elif len(odom_topics) == 1:
            topic = next(iter(odom_topics))
        elif not odom_topics:
            raise RecordingError(
                f"{self.path}: no odometry: {tf_desc}, and no nav_msgs/Odometry topic "
                f"(looked for /tf frames '{odom}' -> '{base}', set by recording.odom_frame_id / "
                f"recording.base_frame_id, and any nav_msgs/Odometry topic)")
        else:
            raise RecordingError(
                f"{self.path}: {tf_desc}, and several nav_msgs/Odometry topics "
                f"({', '.join(sorted(odom_topics))}); choose one with recording.odom_topic")
        self.odom_source = "odometry"
        self.odom_topic = topic
        self._odom_conns = odom_topics[topic]
        if cfg.odom_source == "auto" and self._tf_conns:
            self._open_notes.append(f"odometry from {topic} ({tf_desc})")

    def _setup_mount(self, mount_steps) -> None:
        cfg = self.cfg
        base, laser = self._base, self.scan_frame_id
        flip = cfg.laser_upside_down
        if cfg.laser_pose is not None:
            x, y, yaw = cfg.laser_pose
            self.laser_mount = LaserMount(x, y, wrap_angle(yaw), bool(flip))
            self.laser_mount_source = "config"
            return
        if laser in ("", base):
            self.laser_mount = LaserMount(0.0, 0.0, 0.0, bool(flip))
            self.laser_mount_source = "identity"
            if laser == "":
                self._open_notes.append("the scans have no frame_id: laser mount taken as the "
                                        "base frame")
            return
        static_parents = {c: p for c, (p, _) in self._static.edges.items()}
        steps = _chain(static_parents, base, laser)
        values = {c: tf for c, (_p, tf) in self._static.edges.items()}
        self.laser_mount_source = "/tf_static"
        if steps is None and mount_steps is not None:
            steps = mount_steps
            values.update({c: tf for c, (_p, tf) in self._dynamic.edges.items()})
            self.laser_mount_source = "/tf"
            self._open_notes.append(f"laser mount {base}->{laser} taken from /tf (first "
                                    f"transforms), not /tf_static")
        if steps is None:
            raise RecordingError(
                f"{self.path}: no transform from the base frame '{base}' to the laser frame "
                f"'{laser}' in /tf_static or /tf (/tf_static edges: "
                f"{self._static.describe()}); set the recording.laser_pose config key "
                f"([x, y, yaw] of the laser in the base frame) or pass --laser-pose x,y,yaw "
                f"(or fix recording.base_frame_id)")
        tf = _evaluate(steps, values)
        zz = _z_axis_z(tf)
        if abs(zz) < 0.5:
            raise RecordingError(
                f"{self.path}: the laser frame '{laser}' is tilted more than 60 degrees from "
                f"the base frame '{base}' plane: not a planar scan; set recording.laser_pose "
                f"(--laser-pose) if the transform is wrong")
        if abs(zz) < math.cos(math.radians(5.0)):
            self._open_notes.append(f"laser frame '{laser}' is tilted "
                                    f"{math.degrees(math.acos(min(1.0, abs(zz)))):.1f} deg; "
                                    f"projected to the base plane")
        p = _planar(tf)
        upside = zz < 0.0 if flip is None else bool(flip)
        self.laser_mount = LaserMount(p.x, p.y, p.yaw, upside)

    # -- streaming -----------------------------------------------------------------------

    def _make_scan(self, msg, t_ns: int) -> Scan:
        stamp = _stamp(msg.header.stamp)
        if stamp == 0.0:
            stamp = t_ns * 1e-9
            if not self._zero_stamp_noted:
                self._zero_stamp_noted = True
                self.stats.notes.append(f"LaserScan header stamps are 0 on {self.scan_topic}: "
                                        f"using the bag's log time")
        return Scan(
            stamp=stamp,
            ranges=np.array(msg.ranges, dtype=np.float32),
            angle_min=float(msg.angle_min),
            angle_increment=float(msg.angle_increment),
            range_min=float(msg.range_min),
            range_max=float(msg.range_max),
            time_increment=float(msg.time_increment),
            scan_time=float(msg.scan_time),
            angle_max=float(msg.angle_max),
        )

    def frames(self) -> Iterator[Frame]:
        """Scans with the interpolated odometry pose, in stamp order (see the module doc)."""
        if self._backend is None:
            raise RecordingError(f"{self.path}: recording is closed")
        st = self.stats = RecordingStats(notes=list(self._open_notes),
                                         unknown_records=self._unknown_records)
        self._zero_stamp_noted = False
        gap = float(self.cfg.max_odom_gap)
        tf_source = self._chain_steps is not None
        scan_topic = self.scan_topic
        conns = list(self._scan_conns) + (self._tf_conns if tf_source else self._odom_conns)

        ot: list[float] = []  # odometry sample stamps (strictly increasing) and poses
        ox: list[float] = []
        oy: list[float] = []
        oa: list[float] = []
        pending: deque[Scan] = deque()
        last_scan = -math.inf
        index = 0
        scan_msg = 0
        odom_rejected = 0
        chain_values = dict(self._chain_static) if tf_source else {}
        chain_dyn = self._chain_dynamic if tf_source else {}
        steps = self._chain_steps
        odom_fix: list = []  # [steps or None] for Odometry child_frame_id != base

        def add_odom(stamp: float, pose: Pose2D) -> None:
            nonlocal odom_rejected
            if ot and stamp <= ot[-1]:
                odom_rejected += 1
                return
            ot.append(stamp)
            ox.append(pose.x)
            oy.append(pose.y)
            oa.append(pose.yaw)
            st.odom_read += 1

        no_odom = not self.has_odometry  # recording.odom_source "none": scans only

        def drain(final: bool) -> Iterator[Frame]:
            nonlocal index
            while pending and no_odom:
                yield Frame(index, pending.popleft(), None)
                index += 1
            while pending:
                s = pending[0].stamp
                pose = None
                if not ot:
                    if not final:
                        return
                elif s < ot[0]:
                    if ot[0] - s <= gap:
                        pose = Pose2D(ox[0], oy[0], oa[0])
                elif s <= ot[-1]:
                    i = bisect.bisect_left(ot, s)
                    if ot[i] == s:
                        pose = Pose2D(ox[i], oy[i], oa[i])
                    else:
                        t0, t1 = ot[i - 1], ot[i]
                        if min(s - t0, t1 - s) <= gap:
                            f = (s - t0) / (t1 - t0)
                            pose = Pose2D(ox[i - 1] + f * (ox[i] - ox[i - 1]),
                                          oy[i - 1] + f * (oy[i] - oy[i - 1]),
                                          wrap_angle(oa[i - 1] + f * wrap_angle(oa[i] - oa[i - 1])))
                    if i > 65536:  # forget samples no later scan can need
                        cut = i - 1
                        del ot[:cut], ox[:cut], oy[:cut], oa[:cut]
                else:
                    if not final:
                        return
                    if s - ot[-1] <= gap:
                        pose = Pose2D(ox[-1], oy[-1], oa[-1])
                scan = pending.popleft()
                if pose is None:
                    st.skipped_no_odom += 1
                    continue
                yield Frame(index, scan, pose)
                index += 1

        def finish() -> None:
            if odom_rejected:
                st.notes.append(f"ignored {odom_rejected} odometry samples whose stamp was not "
                                f"after the previous sample's")
            if st.skipped_no_odom:
                st.notes.append(f"skipped {st.skipped_no_odom} scans farther than "
                                f"max_odom_gap={gap:g} s from any odometry sample")

        expected: dict[str, int] = {}
        for c in conns:
            expected[c.topic] = expected.get(c.topic, 0) + max(int(c.msgcount or 0), 0)
        read: dict[str, int] = dict.fromkeys(expected, 0)
        it = self._backend.messages(conns)
        n_msg = 0
        last_topic = ""
        while True:
            try:
                conn, t_ns, raw = next(it)
            except StopIteration:
                break
            except Exception as e:
                yield from drain(final=True)
                finish()
                where = (f"after message {n_msg} (the last one read: {last_topic})" if n_msg
                         else "before its first message")
                kind = "truncated" if isinstance(e, _Truncated) else "corrupt"
                raise RecordingError(f"{self.path}: bag is {kind} or unreadable {where}: "
                                     f"{_first_line(e)}") from None
            n_msg += 1
            last_topic = conn.topic
            read[conn.topic] = read.get(conn.topic, 0) + 1
            try:
                msg = self._backend.deserialize(raw, conn.msgtype)
            except Exception as e:
                yield from drain(final=True)
                finish()
                raise RecordingError(f"{self.path}: cannot decode message {n_msg - 1} "
                                     f"({conn.msgtype} on {conn.topic}): "
                                     f"{_first_line(e)}") from None

            if conn.topic == scan_topic:
                st.scans_read += 1
                scan_msg += 1
                try:
                    scan = self._make_scan(msg, t_ns)
                except ScanError as e:
                    st.skipped_bad_scan += 1
                    if st.skipped_bad_scan == 1:
                        st.notes.append(f"skipped malformed LaserScan #{scan_msg - 1} on "
                                        f"{conn.topic} (bag message {n_msg - 1}): {e}")
                    continue
                if scan.stamp <= last_scan:
                    st.skipped_non_monotonic += 1
                    continue
                last_scan = scan.stamp
                pending.append(scan)
                yield from drain(final=False)
            elif tf_source:
                updated = False
                stamp = -math.inf
                for tr in msg.transforms:
                    child = _frame(tr.child_frame_id)
                    parent = chain_dyn.get(child)
                    if parent is None or _frame(tr.header.frame_id) != parent:
                        continue
                    try:
                        chain_values[child] = _tf_from_parts(tr.transform.translation,
                                                             tr.transform.rotation)
                    except ValueError:
                        continue
                    updated = True
                    s = _stamp(tr.header.stamp)
                    stamp = max(stamp, s if s > 0.0 else t_ns * 1e-9)
                if updated and len(chain_values) == len(steps):
                    add_odom(stamp, _planar(_evaluate(steps, chain_values)))
                    yield from drain(final=False)
            else:
                p = msg.pose.pose
                try:
                    tf = _tf_from_parts(p.position, p.orientation)
                except ValueError:
                    odom_rejected += 1
                    continue
                if not odom_fix:
                    odom_fix.append(self._odometry_child_fix(msg))
                if odom_fix[0] is not None:
                    tf = _compose(tf, odom_fix[0])
                s = _stamp(msg.header.stamp)
                add_odom(s if s > 0.0 else t_ns * 1e-9, _planar(tf))
                yield from drain(final=False)

        yield from drain(final=True)
        finish()
        for topic, n in expected.items():  # rosbags skips some damaged mcap data silently
            if read.get(topic, 0) < n:
                st.notes.append(f"the bag lists {n} messages on {topic} but only "
                                f"{read.get(topic, 0)} could be read (damaged data?)")

    def _odometry_child_fix(self, msg) -> tuple | None:
        """Transform from the Odometry child frame to the base frame, when they differ."""
        child = _frame(msg.child_frame_id)
        parent = _frame(msg.header.frame_id)
        if parent and parent != self._odom:
            self.stats.notes.append(f"{self.odom_topic} poses are in frame '{parent}', not "
                                    f"'{self._odom}' (recording.odom_frame_id); used as is")
        if not child or child == self._base:
            return None
        parents = {c: p for c, (p, _) in self._static.edges.items()}
        steps = _chain(parents, child, self._base)
        if steps is None:
            self.stats.notes.append(f"{self.odom_topic} child_frame_id is '{child}', not "
                                    f"'{self._base}', and /tf_static does not connect them; "
                                    f"used as the base pose")
            return None
        return _evaluate(steps, {c: tf for c, (_p, tf) in self._static.edges.items()})

    def close(self) -> None:
        backend, self._backend = self._backend, None
        if backend is not None:
            try:
                backend.close()
            except Exception:  # closing a half-broken reader must not mask the real error
                pass


def open_rosbag(path: str | Path, cfg: RecordingConfig | None = None) -> RosbagRecording:
    """Open a ROS 1 ``.bag`` file or a ROS 2 bag (folder, or one of its .db3 / .mcap files).

    Topics, the odometry source and the laser mount are resolved here (errors are
    :class:`~mcl.errors.RecordingError`); ``frames()`` then streams the scans.
    """
    return RosbagRecording(path, cfg)


# --------------------------------------------------------------------------- the writer


def _ns(stamp: float, what: str) -> int:
    if not math.isfinite(stamp) or stamp < 0.0:
        raise RecordingError(f"cannot write a bag: {what} stamp {stamp} is negative or not "
                             f"finite")
    return int(round(stamp * 1e9))


def _quat_yaw(yaw: float, upside_down: bool = False) -> tuple[float, float, float, float]:
    """(x, y, z, w) of Rz(yaw) (* Rx(pi) when upside down)."""
    c, s = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    if upside_down:  # Rz(yaw) * Rx(pi) = (c, 0, 0, s) * (0, 1, 0, 0) in (w, x, y, z)
        return (c, s, 0.0, 0.0)
    return (0.0, 0.0, s, c)


def _twists(odom: list[OdomSample]) -> list[tuple[float, float, float]]:
    """Body-frame (vx, vy, wz) by central (one-sided at the ends) finite differences."""
    out = []
    n = len(odom)
    for i in range(n):
        a, b = max(i - 1, 0), min(i + 1, n - 1)
        dt = odom[b].stamp - odom[a].stamp
        if a == b or dt <= 0.0:
            out.append((0.0, 0.0, 0.0))
            continue
        pa, pb, p = odom[a].pose, odom[b].pose, odom[i].pose
        vx, vy = (pb.x - pa.x) / dt, (pb.y - pa.y) / dt
        c, s = math.cos(p.yaw), math.sin(p.yaw)
        out.append((c * vx + s * vy, -s * vx + c * vy, wrap_angle(pb.yaw - pa.yaw) / dt))
    return out


def write_rosbag(
    path: str | Path,
    scans: Iterable[Scan],
    odom: Iterable[OdomSample],
    laser_mount: LaserMount | None,
    fmt: str = "mcap",
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    odom_frame: str = "odom",
    base_frame: str = "base_link",
    laser_frame: str = "laser",
    write_tf: bool = True,
    write_odometry: bool = True,
    write_tf_static: bool = True,
) -> Path:
    """Write scans and odometry as a ROS bag that :func:`open_rosbag` (and ROS) can read.

    ``fmt``: "ros1" (``path`` is the .bag file), "sqlite3" or "mcap" (``path`` is the bag
    folder). Writes sensor_msgs/LaserScan on ``scan_topic`` (frame ``laser_frame``),
    nav_msgs/Odometry on ``odom_topic`` (twist by finite differences), /tf (odom -> base, one
    per odometry sample) and /tf_static (base -> laser, once at the start; an upside-down mount
    is a roll of pi). Log times are the stamps. An existing ``path`` is never overwritten.
    """
    path = Path(path)
    if fmt not in WRITE_FORMATS:
        raise RecordingError(f"unknown bag format '{fmt}' (choices: {', '.join(WRITE_FORMATS)})")
    if path.exists():
        raise RecordingError(f"{path} already exists; not overwriting it")
    if fmt == "ros1" and path.suffix != ".bag":
        raise RecordingError(f"a ROS 1 bag needs a .bag file name, got {path}")
    scans = list(scans)
    odom = list(odom)
    mount = laser_mount if laser_mount is not None else LaserMount()
    for s in scans:
        if not isinstance(s, Scan):
            raise RecordingError(f"write_rosbag: scans must be mcl.types.Scan, got "
                                 f"{type(s).__name__}")
    for o in odom:
        if not isinstance(o, OdomSample):
            raise RecordingError(f"write_rosbag: odom must be mcl.types.OdomSample, got "
                                 f"{type(o).__name__}")
        if not o.pose.is_finite():
            raise RecordingError(f"write_rosbag: odometry pose at {o.stamp} is not finite")
    for a, b in zip(odom, odom[1:], strict=False):
        if not b.stamp > a.stamp:
            raise RecordingError(f"write_rosbag: odometry stamps must increase ({a.stamp} then "
                                 f"{b.stamp})")
    odom_frame, base_frame, laser_frame = (_frame(odom_frame), _frame(base_frame),
                                           _frame(laser_frame))
    ros1 = fmt == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.fielddefs:
        ts.register(get_types_from_msg(_TFMESSAGE_MSG, "tf2_msgs/msg/TFMessage"))
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Vec3, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]

    def header(ns: int, frame: str):
        stamp = Time(sec=ns // _NS, nanosec=ns % _NS)
        return Header(seq=0, stamp=stamp, frame_id=frame) if ros1 else \
            Header(stamp=stamp, frame_id=frame)

    def transform(ns, parent, child, x, y, z, q):
        return T["geometry_msgs/msg/TransformStamped"](
            header=header(ns, parent), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=Vec3(x=x, y=y, z=z), rotation=Quat(x=q[0], y=q[1], z=q[2], w=q[3])))

    TF = T["tf2_msgs/msg/TFMessage"]
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr

    # (log time ns, order, topic key, message)
    out: list[tuple[int, int, str, Any]] = []
    for s in scans:
        ns = _ns(s.stamp, "scan")
        n = s.n_beams
        out.append((ns, 2, "scan", T["sensor_msgs/msg/LaserScan"](
            header=header(ns, laser_frame),
            angle_min=s.angle_min, angle_max=s.angle_min + (n - 1) * s.angle_increment,
            angle_increment=s.angle_increment, time_increment=s.time_increment,
            scan_time=s.scan_time, range_min=s.range_min, range_max=s.range_max,
            ranges=np.ascontiguousarray(s.ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32))))
    twists = _twists(odom) if write_odometry else []
    cov = np.zeros(36, dtype=np.float64)
    for i, o in enumerate(odom):
        ns = _ns(o.stamp, "odometry")
        q = _quat_yaw(o.pose.yaw)
        if write_tf:
            out.append((ns, 1, "tf", TF(transforms=[
                transform(ns, odom_frame, base_frame, o.pose.x, o.pose.y, 0.0, q)])))
        if write_odometry:
            vx, vy, wz = twists[i]
            out.append((ns, 1, "odom", T["nav_msgs/msg/Odometry"](
                header=header(ns, odom_frame), child_frame_id=base_frame,
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=o.pose.x, y=o.pose.y, z=0.0),
                        orientation=Quat(x=q[0], y=q[1], z=q[2], w=q[3])),
                    covariance=cov),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=Vec3(x=vx, y=vy, z=0.0),
                                                       angular=Vec3(x=0.0, y=0.0, z=wz)),
                    covariance=cov))))
    if write_tf_static:
        t0 = min((m[0] for m in out), default=0)
        out.append((t0, 0, "tf_static", TF(transforms=[
            transform(t0, base_frame, laser_frame, mount.x, mount.y, 0.0,
                      _quat_yaw(mount.yaw, mount.upside_down))])))
    out.sort(key=lambda m: (m[0], m[1]))

    types = {"scan": "sensor_msgs/msg/LaserScan", "odom": "nav_msgs/msg/Odometry",
             "tf": "tf2_msgs/msg/TFMessage", "tf_static": "tf2_msgs/msg/TFMessage"}
    topics = {"scan": scan_topic, "odom": odom_topic, "tf": "/tf", "tf_static": "/tf_static"}
    used = sorted({m[2] for m in out}, key=list(types).index)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        if ros1:
            writer: Any = Writer1(path)
        else:
            writer = Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP
                             if fmt == "mcap" else StoragePlugin.SQLITE3)
        with writer:
            conns = {}
            for key in used:
                if ros1:
                    conns[key] = writer.add_connection(
                        topics[key], types[key], typestore=ts, callerid="/mcl_write_rosbag",
                        latching=1 if key == "tf_static" else None)
                else:
                    qos = [Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE,
                               QosDurability.TRANSIENT_LOCAL, QosTime(0, 0), QosTime(0, 0),
                               QosLiveliness.AUTOMATIC, QosTime(0, 0), False)] \
                        if key == "tf_static" else []
                    conns[key] = writer.add_connection(topics[key], types[key], typestore=ts,
                                                       offered_qos_profiles=qos)
            for ns, _order, key, msg in out:
                writer.write(conns[key], ns, serialize(msg, types[key]))
    except RecordingError:
        raise
    except Exception as e:
        raise RecordingError(f"cannot write bag {path}: {_first_line(e)}") from None
    return path
