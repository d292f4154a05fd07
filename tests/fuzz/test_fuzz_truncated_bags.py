"""Truncated and damaged ROS 2 bags (issue 11): an mcap cut anywhere (no footer: the recorder
was killed), with uncompressed, zstd or lz4 chunks, and a truncated sqlite3 bag are read up to
the cut, and the recording stats (summary.json counts.notes) say how much was lost; a
metadata.yaml that rosbags cannot use (Latin-1, nested, binary) does not stop the reading."""

from __future__ import annotations

import shutil
import struct

import numpy as np
import pytest

from mcl.errors import RecordingError
from mcl.io import open_recording, write_rosbag
from mcl.types import OdomSample, Pose2D, Scan

N_SCANS = 60


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("trunc")
    rng = np.random.default_rng(1)
    scans = [Scan(stamp=10.0 + 0.1 * i, ranges=rng.uniform(0.2, 9.0, 90).astype(np.float32),
                  angle_min=-1.5, angle_increment=3.0 / 89, range_min=0.1, range_max=10.0)
             for i in range(N_SCANS)]
    odom = [OdomSample(9.9 + 0.02 * j, Pose2D(0.01 * j, 0.0, 0.001 * j))
            for j in range(N_SCANS * 5 + 20)]
    return {fmt: write_rosbag(d / fmt, scans, odom, None, fmt=fmt)
            for fmt in ("mcap", "sqlite3")}


def _recompress(raw: bytes, compression: str, chunk_records: int = 40) -> bytes:
    """The mcap's data section re-chunked (``chunk_records`` records a chunk) and compressed,
    without the summary and footer: what a recorder killed mid-run leaves."""
    if compression == "zstd":
        try:
            from compression import zstd
        except ImportError:
            from backports import zstd
        comp = zstd.compress
    elif compression == "lz4":
        import lz4.frame

        comp = lz4.frame.compress
    else:
        def comp(b):
            return b
    out = [raw[:8]]
    pos = 8
    inner = []
    while pos + 9 <= len(raw):
        op = raw[pos]
        (n,) = struct.unpack_from("<Q", raw, pos + 1)
        body = raw[pos + 9:pos + 9 + n]
        pos += 9 + n
        if op == 0x06:  # chunk: take its records
            p = 28
            (clen,) = struct.unpack_from("<I", body, p)
            p += 4 + clen
            (rlen,) = struct.unpack_from("<Q", body, p)
            recs = body[p + 8:p + 8 + rlen]
            q = 0
            while q < len(recs):
                (m,) = struct.unpack_from("<Q", recs, q + 1)
                inner.append(recs[q:q + 9 + m])
                q += 9 + m
        elif op == 0x01:
            out.append(raw[pos - 9 - n:pos])
        elif op in (0x0F, 0x02):
            break
    for i in range(0, len(inner), chunk_records):
        data = b"".join(inner[i:i + chunk_records])
        c = comp(data)
        name = compression.encode() if compression != "none" else b""
        body = (struct.pack("<QQQI", 0, 2 ** 62, len(data), 0) + struct.pack("<I", len(name))
                + name + struct.pack("<Q", len(c)) + c)
        out.append(bytes([0x06]) + struct.pack("<Q", len(body)) + body)
    return b"".join(out)


def _read(path):
    with open_recording(path) as rec:
        frames = list(rec.frames())
    return frames, " ".join(rec.stats.notes)


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_truncated_mcap_reads_to_the_cut(bags, tmp_path, compression):
    src = next(bags["mcap"].glob("*.mcap"))
    full = _recompress(src.read_bytes(), compression)
    counts = []
    for frac in (1.0, 0.8, 0.5, 0.25):
        d = tmp_path / f"{compression}_{frac}"
        d.mkdir()
        (d / src.name).write_bytes(full[: int(len(full) * frac)])
        shutil.copy(bags["mcap"] / "metadata.yaml", d)
        frames, notes = _read(d)
        counts.append(len(frames))
        assert "ends early" in notes, notes
        assert ("all read" if frac == 1.0 else "lost") in notes, notes
        for f in frames:
            assert f.odom is not None and f.odom.is_finite()
    assert counts[0] >= N_SCANS - 2  # no footer, nothing cut: everything but the drain edge
    assert counts == sorted(counts, reverse=True) and counts[-1] > 0, counts
    assert counts[2] < counts[0]


def test_truncated_sqlite3_reads_what_is_there(bags, tmp_path):
    src = next(bags["sqlite3"].glob("*.db3"))
    raw = src.read_bytes()
    counts = []
    for frac in (0.9, 0.5):
        d = tmp_path / f"db_{frac}"
        d.mkdir()
        (d / src.name).write_bytes(raw[: int(len(raw) * frac)])
        frames, notes = _read(d)
        counts.append(len(frames))
        assert "ends early" in notes and "bytes its header declares" in notes, notes
    assert counts[0] >= counts[1] > 0
    d = tmp_path / "db_tiny"
    d.mkdir()
    (d / src.name).write_bytes(raw[:200])
    with pytest.raises(RecordingError, match=str(d)):
        _read(d)


@pytest.mark.parametrize("damage", ["latin1", "deep", "binary"])
def test_unusable_metadata_yaml(bags, tmp_path, damage):
    d = tmp_path / "bag"
    shutil.copytree(bags["mcap"], d)
    meta = (d / "metadata.yaml").read_bytes()
    new = {"latin1": b"# B\xfcro, aufgenommen von M\xfcller\n" + meta,
           "deep": meta + b"x: " + b"[" * 5000 + b"]" * 5000 + b"\n",
           "binary": b"\x00\x01\x02 not yaml"}[damage]
    (d / "metadata.yaml").write_bytes(new)
    frames, notes = _read(d)
    assert len(frames) >= N_SCANS - 2
    if damage != "latin1":
        assert "metadata.yaml" in notes
