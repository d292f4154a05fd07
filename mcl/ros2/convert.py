"""Messages <-> core types: stamps, planar poses, scans, maps (no network).

Stamps travel as integer nanoseconds inside the node (``builtin_interfaces/Time`` is exact in
them); the core types take seconds as floats, as the recording readers make them
(``sec + nanosec * 1e-9``).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import MapError, ScanError
from ..maps import OccupancyMap
from ..types import LaserMount, Pose2D, Scan, wrap_angle
from . import msgs as m

NS = 1_000_000_000


def time_to_ns(t: m.Time) -> int:
    return int(t.sec) * NS + int(t.nanosec)


def ns_to_time(ns: int) -> m.Time:
    sec, nsec = divmod(int(ns), NS)
    return m.Time(sec=sec, nanosec=nsec)


def ns_to_s(ns: int) -> float:
    """Seconds as the recording readers compute them from a stamp."""
    sec, nsec = divmod(int(ns), NS)
    return float(sec) + float(nsec) * 1e-9


def s_to_ns(stamp: float) -> int:
    """Nanoseconds of a float stamp (seconds), exact for stamps made by :func:`ns_to_s`."""
    sec = math.floor(stamp)
    nsec = int(round((stamp - sec) * 1e9))
    if nsec >= NS:
        sec, nsec = sec + 1, nsec - NS
    return int(sec) * NS + nsec


def quat_from_yaw(yaw: float, upside_down: bool = False) -> m.Quaternion:
    """Rz(yaw) (times Rx(pi) for a scanner mounted upside down)."""
    c, s = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    if upside_down:
        return m.Quaternion(x=c, y=s, z=0.0, w=0.0)
    return m.Quaternion(x=0.0, y=0.0, z=s, w=c)


def yaw_of(q) -> float:
    """Yaw of a quaternion's x axis projected to the plane (REP 103)."""
    return wrap_angle(math.atan2(2.0 * (q.w * q.z + q.x * q.y),
                                 q.w * q.w + q.x * q.x - q.y * q.y - q.z * q.z))


def pose_msg(p: Pose2D) -> m.Pose:
    return m.Pose(position=m.Point(x=p.x, y=p.y, z=0.0), orientation=quat_from_yaw(p.yaw))


def pose2d_of(pose: m.Pose) -> Pose2D:
    return Pose2D(float(pose.position.x), float(pose.position.y), yaw_of(pose.orientation))


def covariance6(cov3: np.ndarray) -> list[float]:
    """A 3x3 (x, y, yaw) covariance as ROS's row-major 6x6 (x y z roll pitch yaw)."""
    out = [0.0] * 36
    idx = (0, 1, 5)
    for i in range(3):
        for j in range(3):
            out[6 * idx[i] + idx[j]] = float(cov3[i, j])
    return out


def covariance3(cov6) -> np.ndarray:
    c = np.asarray(cov6, dtype=np.float64).reshape(6, 6)
    idx = [0, 1, 5]
    return c[np.ix_(idx, idx)].copy()


def scan_of(msg: m.LaserScan) -> Scan:
    """A Scan from a LaserScan message, as the bag readers build it (ScanError when it is
    malformed)."""
    ranges = np.asarray(msg.ranges, dtype=np.float32)
    if ranges.ndim != 1:
        raise ScanError("LaserScan ranges is not a 1-D array")
    return Scan(stamp=ns_to_s(time_to_ns(msg.header.stamp)), ranges=ranges,
                angle_min=float(msg.angle_min), angle_increment=float(msg.angle_increment),
                range_min=float(msg.range_min), range_max=float(msg.range_max),
                time_increment=float(msg.time_increment), scan_time=float(msg.scan_time),
                angle_max=float(msg.angle_max))


def scan_msg(scan: Scan, frame_id: str, stamp_ns: int | None = None) -> m.LaserScan:
    n = scan.n_beams
    amax = (scan.angle_max if scan.angle_max is not None
            else scan.angle_min + (n - 1) * scan.angle_increment)
    return m.LaserScan(
        header=m.Header(stamp=ns_to_time(s_to_ns(scan.stamp) if stamp_ns is None
                                         else stamp_ns), frame_id=frame_id),
        angle_min=scan.angle_min, angle_max=amax, angle_increment=scan.angle_increment,
        time_increment=scan.time_increment, scan_time=scan.scan_time,
        range_min=scan.range_min, range_max=scan.range_max,
        ranges=scan.ranges.astype(np.float32).tolist(), intensities=[])


def map_of(msg: m.OccupancyGrid, source: str = "/map") -> OccupancyMap:
    """An OccupancyMap from a nav_msgs/OccupancyGrid (MapError when malformed)."""
    info = msg.info
    w, h = int(info.width), int(info.height)
    data = np.asarray(msg.data, dtype=np.int8)
    if w <= 0 or h <= 0 or data.size != w * h:
        raise MapError(f"OccupancyGrid of {w} x {h} cells carries {data.size} values")
    o = info.origin
    return OccupancyMap(data.reshape(h, w), float(info.resolution),
                        (float(o.position.x), float(o.position.y), yaw_of(o.orientation)),
                        source=source)


def map_msg(omap: OccupancyMap, frame_id: str = "map", stamp_ns: int = 0) -> m.OccupancyGrid:
    ox, oy, oyaw = omap.origin
    return m.OccupancyGrid(
        header=m.Header(stamp=ns_to_time(stamp_ns), frame_id=frame_id),
        info=m.MapMetaData(map_load_time=ns_to_time(stamp_ns), resolution=omap.resolution,
                           width=omap.width, height=omap.height,
                           origin=pose_msg(Pose2D(ox, oy, oyaw))),
        data=omap.data.ravel().tolist())


def transform_msg(parent: str, child: str, pose: Pose2D, stamp_ns: int,
                  upside_down: bool = False) -> m.TransformStamped:
    return m.TransformStamped(
        header=m.Header(stamp=ns_to_time(stamp_ns), frame_id=parent), child_frame_id=child,
        transform=m.Transform(translation=m.Vector3(x=pose.x, y=pose.y, z=0.0),
                              rotation=quat_from_yaw(pose.yaw, upside_down)))


def mount_from(tf7: tuple) -> LaserMount:
    """The planar laser mount of a base -> laser transform (x, y, z, qx, qy, qz, qw)."""
    x, y, _z, qx, qy, qz, qw = tf7
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)
    zz = qw * qw - qx * qx - qy * qy + qz * qz  # R[2, 2]: the laser's z axis, up or down
    return LaserMount(float(x), float(y), wrap_angle(yaw), bool(zz < 0.0))


def particle_cloud_msg(header: m.Header, poses: np.ndarray, weights: np.ndarray
                       ) -> m.ParticleCloud:
    """nav2_msgs/ParticleCloud of planar particles, serialized with NumPy.

    Cyclone's Python serializer walks 2000 nested structs in ~60 ms; this writes the same CDR
    bytes (checked against it in the tests) in well under a millisecond. The returned message
    holds no particle structs: its ``serialize`` returns the prebuilt payload (what
    ``DataWriter.write`` sends); :func:`particle_cloud_bytes` is the payload itself.
    """
    raw = particle_cloud_bytes(header, poses, weights)
    msg = m.ParticleCloud(header=header, particles=[])
    msg.serialize = lambda use_version_2=None, _raw=raw: _raw  # instance override
    return msg


def particle_cloud_bytes(header: m.Header, poses: np.ndarray, weights: np.ndarray) -> bytes:
    """The XCDR1 little-endian payload (with its encapsulation header) of a ParticleCloud:
    header (stamp, frame_id), then the particle sequence, each 8 float64 (position x y z,
    orientation x y z w, weight), aligned to 8 from the start of the body."""
    import struct

    frame = header.frame_id.encode() + b"\0"
    body = bytearray(struct.pack("<iII", header.stamp.sec, header.stamp.nanosec, len(frame)))
    body += frame
    body += b"\0" * (-len(body) % 4)
    n = int(len(poses))
    body += struct.pack("<I", n)
    body += b"\0" * (-len(body) % 8)
    rows = np.zeros((n, 8), dtype="<f8")
    if n:
        rows[:, 0] = poses[:, 0]
        rows[:, 1] = poses[:, 1]
        rows[:, 5] = np.sin(0.5 * poses[:, 2])
        rows[:, 6] = np.cos(0.5 * poses[:, 2])
        rows[:, 7] = weights
    return b"\x00\x01\x00\x00" + bytes(body) + rows.tobytes()
