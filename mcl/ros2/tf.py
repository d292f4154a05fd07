"""A transform buffer for /tf and /tf_static (what tf2's BufferCore does, for a planar robot).

Transforms are 7-tuples (x, y, z, qx, qy, qz, qw) of a child frame in its parent. Each dynamic
edge keeps ``cache_s`` seconds of history (tf2's default 10 s); a lookup at a stamp between two
samples interpolates (translation linearly, rotation by slerp), at a sample's stamp returns it
exactly, and outside the history fails with the reason (``future``: not there yet, wait for
it; ``past``: older than the cache; ``unconnected``: no chain between the frames). Static edges
hold at every stamp. Stamps are integer nanoseconds.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

Tf = tuple  # (x, y, z, qx, qy, qz, qw)
IDENTITY: Tf = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def _rotate(qx, qy, qz, qw, vx, vy, vz):
    # v' = q v q*, expanded
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (vx + qw * tx + (qy * tz - qz * ty), vy + qw * ty + (qz * tx - qx * tz),
            vz + qw * tz + (qx * ty - qy * tx))


def compose(a: Tf, b: Tf) -> Tf:
    """``a * b``: b (expressed in a's child frame) in a's parent frame."""
    ax, ay, az, aqx, aqy, aqz, aqw = a
    bx, by, bz, bqx, bqy, bqz, bqw = b
    rx, ry, rz = _rotate(aqx, aqy, aqz, aqw, bx, by, bz)
    return (ax + rx, ay + ry, az + rz,
            aqw * bqx + aqx * bqw + aqy * bqz - aqz * bqy,
            aqw * bqy - aqx * bqz + aqy * bqw + aqz * bqx,
            aqw * bqz + aqx * bqy - aqy * bqx + aqz * bqw,
            aqw * bqw - aqx * bqx - aqy * bqy - aqz * bqz)


def inverse(a: Tf) -> Tf:
    x, y, z, qx, qy, qz, qw = a
    rx, ry, rz = _rotate(-qx, -qy, -qz, qw, x, y, z)
    return (-rx, -ry, -rz, -qx, -qy, -qz, qw)


def interpolate(a: Tf, b: Tf, s: float) -> Tf:
    ax, ay, az, *qa = a
    bx, by, bz, *qb = b
    dot = sum(p * q for p, q in zip(qa, qb))
    if dot < 0.0:
        qb, dot = [-q for q in qb], -dot
    if dot > 0.9995:
        q = [p + s * (q - p) for p, q in zip(qa, qb)]
    else:
        th = math.acos(min(1.0, dot))
        sa, sb = math.sin((1.0 - s) * th) / math.sin(th), math.sin(s * th) / math.sin(th)
        q = [sa * p + sb * q for p, q in zip(qa, qb)]
    n = math.sqrt(sum(v * v for v in q)) or 1.0
    return (ax + s * (bx - ax), ay + s * (by - ay), az + s * (bz - az), *(v / n for v in q))


def normalized(tf: Tf) -> Tf | None:
    """The transform with a unit quaternion, or None when it is not finite / degenerate."""
    if len(tf) != 7 or not all(math.isfinite(v) for v in tf):
        return None
    n = math.sqrt(sum(v * v for v in tf[3:]))
    if not (0.5 < n < 1.5):
        return None
    return (*tf[:3], *(v / n for v in tf[3:]))


class LookupError_(Exception):
    """A failed lookup; ``reason`` is ``future`` | ``past`` | ``unconnected``."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass
class _Edge:
    parent: str
    static: bool
    stamps: list  # int ns, increasing (one entry for static edges)
    values: list  # Tf


def _frame(name: str) -> str:
    return name.strip().lstrip("/")


class TfBuffer:
    def __init__(self, cache_s: float = 10.0) -> None:
        self.cache_ns = int(cache_s * 1e9)
        self.edges: dict[str, _Edge] = {}  # child -> edge

    def clear(self) -> None:
        """Forget the dynamic transforms (keep /tf_static), as tf2 on a jump back in time."""
        self.edges = {c: e for c, e in self.edges.items() if e.static}

    def set(self, parent: str, child: str, stamp_ns: int, tf: Tf, static: bool) -> str | None:
        """Add a transform; returns a problem description (and stores nothing) when the
        transform is not usable."""
        parent, child = _frame(parent), _frame(child)
        if not parent or not child or parent == child:
            return f"transform with frames '{parent}' -> '{child}'"
        tf = normalized(tuple(float(v) for v in tf))
        if tf is None:
            return f"transform {parent} -> {child} is not finite or has no unit quaternion"
        e = self.edges.get(child)
        if static or e is None or e.static != static or e.parent != parent:
            if e is not None and not static and e.static:
                return f"{parent} -> {child} on /tf, but it is a static transform"
            self.edges[child] = _Edge(parent, static, [stamp_ns], [tf])
            return None
        if stamp_ns > e.stamps[-1]:
            e.stamps.append(stamp_ns)
            e.values.append(tf)
        else:
            i = bisect.bisect_left(e.stamps, stamp_ns)
            if i < len(e.stamps) and e.stamps[i] == stamp_ns:
                e.values[i] = tf
            else:
                e.stamps.insert(i, stamp_ns)
                e.values.insert(i, tf)
        # drop history older than the cache (relative to the newest sample)
        cut = bisect.bisect_left(e.stamps, e.stamps[-1] - self.cache_ns)
        if cut > 0:
            del e.stamps[:cut]
            del e.values[:cut]
        return None

    def latest_stamp(self, child: str) -> int | None:
        e = self.edges.get(_frame(child))
        return None if e is None or e.static else e.stamps[-1]

    def _edge_at(self, child: str, e: _Edge, stamp_ns: int | None) -> Tf:
        if e.static:
            return e.values[0]
        if stamp_ns is None:  # latest
            return e.values[-1]
        st = e.stamps
        i = bisect.bisect_left(st, stamp_ns)
        if i < len(st) and st[i] == stamp_ns:
            return e.values[i]
        if i == len(st):
            raise LookupError_("future", f"{e.parent} -> {child} at {stamp_ns * 1e-9:.3f} s is "
                               f"after the newest transform ({st[-1] * 1e-9:.3f} s)")
        if i == 0:
            raise LookupError_("past", f"{e.parent} -> {child} at {stamp_ns * 1e-9:.3f} s is "
                               f"before the oldest transform ({st[0] * 1e-9:.3f} s)")
        s = (stamp_ns - st[i - 1]) / (st[i] - st[i - 1])
        return interpolate(e.values[i - 1], e.values[i], s)

    def _chain(self, frame: str) -> list[str]:
        out = [frame]
        seen = {frame}
        while out[-1] in self.edges:
            p = self.edges[out[-1]].parent
            if p in seen:
                break
            out.append(p)
            seen.add(p)
        return out

    def lookup(self, target: str, source: str, stamp_ns: int | None) -> Tf:
        """The pose of frame ``source`` in frame ``target`` at ``stamp_ns`` (None: latest),
        as tf2's lookupTransform(target, source, stamp). Raises LookupError_."""
        target, source = _frame(target), _frame(source)
        if target == source:
            return IDENTITY
        up_s, up_t = self._chain(source), self._chain(target)
        common = next((f for f in up_s if f in set(up_t)), None)
        if common is None:
            known = ", ".join(f"{e.parent}->{c}" for c, e in sorted(self.edges.items())[:12])
            raise LookupError_("unconnected", f"no transform from '{target}' to '{source}' "
                               f"(known: {known or 'none'})")
        # root_T_source and root_T_target, root = the common ancestor
        def to_common(chain: list[str]) -> Tf:
            tf = IDENTITY
            for f in chain[: chain.index(common)]:
                tf = compose(self._edge_at(f, self.edges[f], stamp_ns), tf)
            return tf

        return compose(inverse(to_common(up_t)), to_common(up_s))

    def describe(self) -> str:
        return ", ".join(f"{e.parent}->{c}{' (static)' if e.static else ''}"
                         for c, e in sorted(self.edges.items())) or "none"
