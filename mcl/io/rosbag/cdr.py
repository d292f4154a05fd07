"""Fast CDR (XCDR1, little endian) encoding of the few ROS 2 messages a run file holds.

rosbags' ``serialize_cdr`` is the reference (tests compare the bytes for every message
here), but it needs one Python object per element of a sequence: a PoseArray of 200
particles costs ~2.5 ms that way and ~20 us here, where the sequences are packed with
NumPy. Alignment is relative to the byte after the 4-byte encapsulation header
(``00 01 00 00``), as in rosbags and the rmw implementations.

Each ``encode_*`` returns the serialized message (bytes) of the ROS 2 Humble definition
(the schema text in the run file comes from rosbags' typestore for the same distro).
"""

from __future__ import annotations

import math
import struct

import numpy as np

from ...types import Pose2D

NS = 1_000_000_000

_I32 = struct.Struct("<i")
_U32 = struct.Struct("<I")
_F64x3 = struct.Struct("<3d")
_F64x7 = struct.Struct("<7d")
_F64x4 = struct.Struct("<4d")
_TIME = struct.Struct("<iI")
_ZEROS = [b"\x00" * k for k in range(8)]
_HEADERS: dict[tuple[int, str], bytes] = {}
_I32x3 = struct.Struct("<3i")
_F32x4 = struct.Struct("<4f")


class Cdr:
    """An append-only CDR buffer (little endian, encapsulation header first)."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def align(self, a: int) -> None:
        pad = (4 - len(self.buf)) % a  # offsets count from after the 4-byte header
        if pad:
            self.buf += _ZEROS[pad]

    def u8(self, v: int) -> None:
        self.buf.append(int(v) & 0xFF)

    def i32(self, v: int) -> None:
        buf = self.buf
        pad = -len(buf) % 4
        if pad:
            buf += _ZEROS[pad]
        buf += _I32.pack(int(v))

    def u32(self, v: int) -> None:
        buf = self.buf
        pad = -len(buf) % 4
        if pad:
            buf += _ZEROS[pad]
        buf += _U32.pack(int(v))

    def f32s(self, a) -> None:
        """Consecutive float32 values (no length)."""
        self.align(4)
        self.buf += np.ascontiguousarray(a, dtype="<f4").tobytes()

    def f64s(self, a) -> None:
        """Consecutive float64 values (no length)."""
        self.align(8)
        self.buf += np.ascontiguousarray(a, dtype="<f8").tobytes()

    def string(self, s: str) -> None:
        b = s.encode("utf-8")
        buf = self.buf
        pad = -len(buf) % 4
        if pad:
            buf += _ZEROS[pad]
        buf += _U32.pack(len(b) + 1)
        buf += b
        buf.append(0)

    def time(self, ns: int) -> None:
        sec, nsec = divmod(int(ns), NS)
        self.align(4)
        self.buf += _TIME.pack(sec, nsec)

    def header(self, ns: int, frame: str) -> None:
        if len(self.buf) != 4:  # inside a message: where the alignment falls
            self.time(ns)
            self.string(frame)
            return
        # a message's own header, the same bytes for every message of a scan's stamp
        key = (ns, frame)
        b = _HEADERS.get(key)
        if b is None:
            if len(_HEADERS) > 32:
                _HEADERS.clear()
            c = Cdr()
            c.time(ns)
            c.string(frame)
            b = _HEADERS[key] = bytes(c.buf[4:])
        self.buf += b

    def pose(self, p: Pose2D, z: float = 0.0, q: tuple | None = None) -> None:
        qx, qy, qz, qw = q if q is not None else quat_yaw(p.yaw)
        self.align(8)
        self.buf += _F64x7.pack(p.x, p.y, z, qx, qy, qz, qw)

    def bytes(self) -> bytes:
        return bytes(self.buf)


def quat_yaw(yaw: float, upside_down: bool = False) -> tuple[float, float, float, float]:
    """(x, y, z, w) of Rz(yaw) (* Rx(pi) when upside down)."""
    c, s = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    if upside_down:
        return (c, s, 0.0, 0.0)
    return (0.0, 0.0, s, c)


def poses7(poses: np.ndarray) -> np.ndarray:
    """(k, 7) geometry_msgs/Pose fields (x, y, z, qx, qy, qz, qw) of (k, 3) planar poses."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((p.shape[0], 7))
    out[:, 0:2] = p[:, 0:2]
    out[:, 5] = np.sin(0.5 * p[:, 2])
    out[:, 6] = np.cos(0.5 * p[:, 2])
    return out


def covariance6(cov3: np.ndarray) -> np.ndarray:
    """The 6x6 row-major (x, y, z, roll, pitch, yaw) covariance of a 3x3 (x, y, yaw) one."""
    c = np.asarray(cov3, dtype=np.float64)
    out = np.zeros((6, 6))
    ix = (0, 1, 5)
    for i in range(3):
        for j in range(3):
            out[ix[i], ix[j]] = c[i, j]
    return out.reshape(-1)


# --------------------------------------------------------------------------- messages

def encode_laser_scan(ns: int, frame: str, angle_min: float, angle_max: float,
                      angle_increment: float, time_increment: float, scan_time: float,
                      range_min: float, range_max: float, ranges: np.ndarray) -> bytes:
    """sensor_msgs/LaserScan (no intensities)."""
    c = Cdr()
    c.header(ns, frame)
    c.f32s([angle_min, angle_max, angle_increment, time_increment, scan_time, range_min,
            range_max])
    r = np.ascontiguousarray(ranges, dtype="<f4")
    c.u32(r.size)
    c.buf += r.tobytes()
    c.u32(0)
    return c.bytes()


def encode_pose_with_covariance_stamped(ns: int, frame: str, pose: Pose2D,
                                        cov3: np.ndarray) -> bytes:
    c = Cdr()
    c.header(ns, frame)
    c.pose(pose)
    c.f64s(covariance6(cov3))
    return c.bytes()


def encode_pose_stamped(ns: int, frame: str, pose: Pose2D) -> bytes:
    c = Cdr()
    c.header(ns, frame)
    c.pose(pose)
    return c.bytes()


def encode_pose_array(ns: int, frame: str, poses: np.ndarray) -> bytes:
    """geometry_msgs/PoseArray of (k, 3) planar poses."""
    c = Cdr()
    c.header(ns, frame)
    p7 = poses7(poses)
    c.u32(p7.shape[0])
    if p7.shape[0]:
        c.f64s(p7)
    return c.bytes()


def encode_tf(transforms: list[tuple[int, str, str, float, float, float, tuple]]) -> bytes:
    """tf2_msgs/TFMessage of (stamp ns, parent, child, x, y, z, quaternion (x, y, z, w))."""
    c = Cdr()
    c.u32(len(transforms))
    for ns, parent, child, x, y, z, q in transforms:
        c.header(ns, parent)
        c.string(child)
        c.align(8)
        c.buf += _F64x3.pack(x, y, z)
        c.buf += _F64x4.pack(*q)
    return c.bytes()


def encode_diagnostic_array(ns: int, statuses: list[tuple[int, str, str, str, list]]
                            ) -> bytes:
    """diagnostic_msgs/DiagnosticArray of (level, name, message, hardware_id,
    [(key, value), ...])."""
    c = Cdr()
    c.header(ns, "")
    c.u32(len(statuses))
    for level, name, message, hw, values in statuses:
        c.u8(level)
        c.string(name)
        c.string(message)
        c.string(hw)
        c.u32(len(values))
        for k, v in values:
            c.string(k)
            c.string(v)
    return c.bytes()


def encode_occupancy_grid(ns: int, frame: str, resolution: float, width: int, height: int,
                          origin: tuple[float, float, float], data: np.ndarray) -> bytes:
    """nav_msgs/OccupancyGrid (map_load_time = the stamp)."""
    c = Cdr()
    c.header(ns, frame)
    c.time(ns)  # info.map_load_time
    c.f32s([resolution])
    c.u32(width)
    c.u32(height)
    c.pose(Pose2D(origin[0], origin[1], origin[2]))
    d = np.ascontiguousarray(data, dtype=np.int8).reshape(-1)
    c.u32(d.size)
    c.buf += d.tobytes()
    return c.bytes()


# visualization_msgs/Marker types and actions
ARROW, CUBE, SPHERE, CYLINDER, LINE_STRIP, LINE_LIST, CUBE_LIST, SPHERE_LIST, POINTS, \
    TEXT_VIEW_FACING, MESH_RESOURCE, TRIANGLE_LIST = range(12)
ADD, DELETE, DELETEALL = 0, 2, 3


class Marker:
    """The fields of a visualization_msgs/Marker that the run file sets (the rest: zero /
    empty). ``points`` (k, 2) or (k, 3) metres; ``color`` (r, g, b, a) 0..1; ``pose`` the
    marker's pose (identity by default)."""

    __slots__ = ("ns", "id", "type", "action", "scale", "color", "points", "text", "pose",
                 "frame")

    def __init__(self, ns: str = "", id: int = 0, type: int = POINTS, action: int = ADD,
                 scale=(0.05, 0.05, 0.05), color=(1.0, 1.0, 1.0, 1.0), points=None,
                 text: str = "", pose: Pose2D | None = None, frame: str = "") -> None:
        self.ns, self.id, self.type, self.action = ns, id, type, action
        self.scale, self.color, self.points, self.text = scale, color, points, text
        self.pose, self.frame = pose, frame


def _marker_tails() -> tuple[bytes, bytes]:
    """The constant bytes after a marker's points, before and after its text (colors,
    texture, uv coordinates; mesh resource, mesh file, embedded materials): both start
    4-aligned in every marker, so they are the same bytes wherever they fall."""
    a = Cdr()
    a.u32(0)  # colors
    a.string("")  # texture_resource
    a.header(0, "")  # texture (sensor_msgs/CompressedImage): header, format, data
    a.string("")
    a.u32(0)
    a.u32(0)  # uv_coordinates
    b = Cdr()
    b.string("")  # mesh_resource
    b.string("")  # mesh_file.filename
    b.u32(0)  # mesh_file.data
    b.u8(0)  # mesh_use_embedded_materials
    return bytes(a.buf[4:]), bytes(b.buf[4:])


_PRE_TEXT, _POST_TEXT = _marker_tails()
_LIFETIME_LOCKED = _TIME.pack(0, 0) + b"\x00"  # lifetime 0 (forever), frame_locked False
_IDENTITY = _F64x7.pack(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def encode_marker_array(ns: int, frame: str, markers: list[Marker]) -> bytes:
    c = Cdr()
    c.u32(len(markers))
    buf = c.buf
    for m in markers:
        c.header(ns, m.frame or frame)
        c.string(m.ns)
        c.align(4)
        buf += _I32x3.pack(m.id, m.type, m.action)
        c.align(8)
        if m.pose is None:
            buf += _IDENTITY
        else:
            c.pose(m.pose)
        buf += _F64x3.pack(*m.scale)
        buf += _F32x4.pack(*m.color)
        buf += _LIFETIME_LOCKED
        if m.points is None or len(m.points) == 0:
            c.u32(0)
        else:
            pts = np.asarray(m.points, dtype=np.float64).reshape(len(m.points), -1)
            if pts.shape[1] == 2:
                pts = np.column_stack([pts, np.zeros(pts.shape[0])])
            c.u32(pts.shape[0])
            c.f64s(pts)
        c.align(4)
        buf += _PRE_TEXT
        c.string(m.text)
        c.align(4)
        buf += _POST_TEXT
    return c.bytes()
