"""3-D transforms and the /tf graph: compose, invert, project to the plane, find the chain
between two frames."""

from __future__ import annotations

import math

from ...types import Pose2D, wrap_angle

# --------------------------------------------------------------------------- 3-D transforms
# A transform is a tuple (tx, ty, tz, qx, qy, qz, qw) with a unit quaternion: the pose of a
# child frame in its parent frame. Plain tuples are much faster than numpy for single poses.

_IDENTITY = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def tf_from_parts(t, q) -> tuple:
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


def compose(a: tuple, b: tuple) -> tuple:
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


def planar(a: tuple) -> Pose2D:
    """Project to the plane: x, y and the yaw of the child's x axis."""
    x, y, _z, qx, qy, qz, qw = a
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)
    return Pose2D(float(x), float(y), wrap_angle(float(yaw)))


def z_axis_z(a: tuple) -> float:
    """z component of the child's z axis in the parent frame (R[2, 2])."""
    _x, _y, _z, qx, qy, qz, qw = a
    return qw * qw - qx * qx - qy * qy + qz * qz


def frame_name(name: str) -> str:
    return name.strip().lstrip("/")


def header_stamp(t) -> float:
    return float(t.sec) + float(t.nanosec) * 1e-9


class TfGraph:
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


def ancestry(parents: dict[str, str], frame: str) -> list[str]:
    out = [frame]
    seen = {frame}
    while frame in parents:
        frame = parents[frame]
        if frame in seen:  # a cycle: tf data is broken, stop walking
            break
        seen.add(frame)
        out.append(frame)
    return out


def tf_chain(parents: dict[str, str], target: str, source: str) -> list[tuple[str, bool]] | None:
    """Steps whose product is the pose of ``source`` in ``target``.

    Each step is ``(child, forward)``: the edge (parent <- child) as is, or inverted.
    None when the frames are not connected.
    """
    if target == source:
        return []
    up_s = ancestry(parents, source)
    up_t = ancestry(parents, target)
    pos_t = {f: i for i, f in enumerate(up_t)}
    common = next((i for i, f in enumerate(up_s) if f in pos_t), None)
    if common is None:
        return None
    j = pos_t[up_s[common]]
    steps = [(up_t[k], False) for k in range(j)]  # inv(T_C_target)
    steps += [(up_s[k], True) for k in range(common - 1, -1, -1)]  # T_C_source
    return steps


def evaluate_chain(steps: list[tuple[str, bool]], values: dict[str, tuple]) -> tuple:
    out = _IDENTITY
    for child, forward in steps:
        tf = values[child]
        out = compose(out, tf if forward else _inverse(tf))
    return out
