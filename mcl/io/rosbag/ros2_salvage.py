"""ROS 2 bags rosbags refuses: a truncated mcap (no footer; read with mcap_raw) or a
truncated sqlite3 database, read up to the damage with a note of what was lost."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ...errors import RecordingError
from ...textfiles import parse_yaml, read_text
from .common import NS, SeqConnection, normalize_msgtype, normalize_topic


def _ros2_typestore(schemas=()):
    """rosbags' Humble typestore, plus the ``ros2msg`` definitions a bag carries for types it
    does not know (best effort: a type that cannot be registered is only an error when one of
    its messages is decoded)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    for name, encoding, text in schemas:
        name = normalize_msgtype(name)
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
        return {normalize_topic(t["topic_metadata"]["name"]): int(t["message_count"])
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


class McapSequential:
    """ROS 2 mcap files read record by record (mcl.io.mcap_raw), for files rosbags refuses:
    no footer/summary (a recorder killed mid-run) or a copy cut short."""

    def __init__(self, files: list[Path], folder: Path | None) -> None:
        from .mcap_raw import McapFile, McapScan

        self.files = [McapFile(f) for f in files]
        self.scans = [McapScan() for _ in files]
        for mf, scan in zip(self.files, self.scans):
            for _ in mf.records(scan):
                pass
        self.connections: list[SeqConnection] = []
        self._key: dict[tuple[int, int], SeqConnection] = {}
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
                conn = SeqConnection(len(self.connections) + 1, normalize_topic(ch.topic),
                                      normalize_msgtype(sch.name), text, "", ch.msgcount)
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
                lost_s = max(scan.lost_chunk_end_time - scan.last_log_time, 0) / NS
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


class SqliteSalvage:
    """A ROS 2 sqlite3 bag that sqlite calls malformed (a truncated copy): the file is padded
    to the size its header declares in a temporary copy, then the ``messages`` table is read in
    row order up to the first damaged page."""

    def __init__(self, files: list[Path], folder: Path | None) -> None:
        import sqlite3
        import tempfile

        self._tmp = tempfile.TemporaryDirectory(prefix="mcl-salvage-")
        self.dbs = []
        notes = []
        self.connections: list[SeqConnection] = []
        self._key: dict[tuple[int, int], SeqConnection] = {}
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
                conn = SeqConnection(len(self.connections) + 1, normalize_topic(name),
                                      normalize_msgtype(typ), "", "", counts.get(tid, 0))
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
