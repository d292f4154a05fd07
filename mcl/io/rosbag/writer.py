"""Writing scans and odometry as a ROS 1 / ROS 2 (sqlite3, mcap) bag."""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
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

from ...errors import RecordingError
from ...types import LaserMount, OdomSample, Scan, wrap_angle
from .common import NS, TFMESSAGE_MSG, WRITE_FORMATS, first_line
from .tf import frame_name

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
    odom_frame, base_frame, laser_frame = (frame_name(odom_frame), frame_name(base_frame),
                                           frame_name(laser_frame))
    ros1 = fmt == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.fielddefs:
        ts.register(get_types_from_msg(TFMESSAGE_MSG, "tf2_msgs/msg/TFMessage"))
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Vec3, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]

    def header(ns: int, frame: str):
        stamp = Time(sec=ns // NS, nanosec=ns % NS)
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
        raise RecordingError(f"cannot write bag {path}: {first_line(e)}") from None
    return path
