"""``mcl play``: a recording's /scan, /tf, /tf_static and /odom on a DDS domain, in time order,
like ``ros2 bag play`` (for testing the node, or any ROS 2 localizer, without ROS).

Any recording ``mcl localize`` reads (ROS 1 / ROS 2 bags, CARMEN logs) plays: what goes out is
what the localizer sees of it, one frame per scan: ``/tf`` odom -> base at the scan's stamp
(the recording's odometry interpolated there, as ``mcl localize`` uses it), ``/odom``
(nav_msgs/Odometry, the same pose with the twist since the previous frame), then the scan on
``/scan``; ``/tf_static`` base -> laser (the recording's laser mount) once, latched. A node that
looks up odom -> base at the scan's stamp therefore sees exactly the replay's odometry.

Pacing: real time scaled by ``rate`` (0: as fast as possible). ``sync`` waits after each scan
for the ``/amcl_pose`` of that stamp (bounded by ``sync_timeout``): a lock-step replay that no
queue can drop from, as fast as the localizer goes. The /amcl_pose arrivals are timed either way
(latency from the scan's publication to its pose).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..config import Config
from ..types import Pose2D
from . import convert as cv
from . import msgs as m
from . import qos as Q
from .transport import Participant


@dataclass
class PlayStats:
    published: int = 0
    loops: int = 0
    poses_seen: int = 0
    sync_timeouts: int = 0
    wall_s: float = 0.0
    duration_s: float = 0.0
    latencies_ms: list = field(default_factory=list)  # per scan whose pose came back
    latency_stamps: list = field(default_factory=list)  # those scans' stamps (s)
    matched: bool = False

    def to_dict(self) -> dict:
        import numpy as np

        lat = self.latencies_ms
        return {"published": self.published, "loops": self.loops,
                "poses_seen": self.poses_seen, "sync_timeouts": self.sync_timeouts,
                "wall_s": self.wall_s, "duration_s": self.duration_s,
                "subscriber_matched": self.matched,
                "latency_ms_p50": float(np.percentile(lat, 50)) if lat else None,
                "latency_ms_p99": float(np.percentile(lat, 99)) if lat else None}


class Player:
    def __init__(self, domain_id: int, odom_frame: str = "odom", base_frame: str = "base_link",
                 laser_frame: str = "laser", scan_topic: str = "scan",
                 publish_odom: bool = True) -> None:
        self.p = Participant(domain_id)
        self.frames = (odom_frame, base_frame, laser_frame)
        # a reliable writer matches best-effort and reliable readers alike
        self.w_scan = self.p.writer(scan_topic, m.LaserScan, Q.reliable(10))
        self.w_tf = self.p.writer("/tf", m.TFMessage, Q.reliable(100))
        self.w_static = self.p.writer("/tf_static", m.TFMessage, Q.latched(1))
        self.w_odom = self.p.writer("odom", m.Odometry, Q.reliable(10)) if publish_odom else None
        self._sent: dict[int, float] = {}  # scan stamp ns -> publication time
        self._seen: set[int] = set()
        self.stats = PlayStats()
        self.p.subscribe("amcl_pose", m.PoseWithCovarianceStamped, Q.latched(10), self._on_pose)

    def _on_pose(self, msg: m.PoseWithCovarianceStamped) -> None:
        t = time.perf_counter()
        ns = cv.time_to_ns(msg.header.stamp)
        self._seen.add(ns)
        t_pub = self._sent.pop(ns, None)
        if t_pub is not None:  # (not the latched pose of an earlier replay)
            self.stats.poses_seen += 1
            self.stats.latencies_ms.append((t - t_pub) * 1e3)
            self.stats.latency_stamps.append(cv.ns_to_s(ns))

    def wait_for_subscriber(self, timeout: float, stop: Callable[[], bool]) -> bool:
        """Wait until a reader matches the scan topic (and /tf), at most ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end and not stop():
            if (self.w_scan.get_publication_matched_status().current_count
                    and self.w_tf.get_publication_matched_status().current_count):
                self.stats.matched = True
                time.sleep(0.2)  # let the reader's side finish matching too
                return True
            time.sleep(0.02)
        return False

    def _pump(self, until: float) -> None:
        """Take /amcl_pose arrivals until the perf_counter time ``until``."""
        while True:
            left = until - time.perf_counter()
            self.p.spin_once(max(0.0, min(left, 0.05)) if left > 0 else 0.0)
            if left <= 0:
                return

    def play(self, recording: str | Path, config: Config | None = None, rate: float = 1.0,
             loop: bool = False, sync: bool = False, sync_timeout: float = 2.0,
             start_delay: float = 0.0, stop: Callable[[], bool] = lambda: False,
             progress: Callable[[int, int | None], None] | None = None) -> PlayStats:
        from ..io import open_recording

        config = config or Config()
        odom_f, base_f, laser_f = self.frames
        st = self.stats
        t_start = time.perf_counter()
        first_stamp = None
        span_done = 0.0
        while not stop():
            with open_recording(recording, config.recording) as rec:
                mount = rec.laser_mount
                self.w_static.write(m.TFMessage(transforms=[cv.transform_msg(
                    base_f, laser_f, mount.as_pose(), 0, mount.upside_down)]))
                if start_delay > 0 and st.loops == 0:
                    self._pump(time.perf_counter() + start_delay)
                t0 = time.perf_counter()
                s0 = None
                prev: tuple[float, Pose2D] | None = None
                loop_span = 0.0
                for frame in rec.frames():
                    if stop():
                        break
                    scan, odom = frame.scan, frame.odom
                    if s0 is None:
                        s0 = scan.stamp
                    if rate > 0 and not sync:
                        self._pump(t0 + (scan.stamp - s0) / rate)
                    ns = cv.s_to_ns(scan.stamp)
                    if odom is not None:
                        self.w_tf.write(m.TFMessage(transforms=[
                            cv.transform_msg(odom_f, base_f, odom, ns)]))
                        if self.w_odom is not None:
                            self.w_odom.write(self._odometry(ns, odom, prev))
                        prev = (scan.stamp, odom)
                    msg = cv.scan_msg(scan, laser_f, ns)
                    self._sent[ns] = time.perf_counter()
                    self.w_scan.write(msg)
                    st.published += 1
                    if first_stamp is None:
                        first_stamp = scan.stamp
                    loop_span = scan.stamp - s0
                    if progress is not None:
                        progress(st.published, rec.n_scans_hint)
                    if sync:
                        end = time.perf_counter() + sync_timeout
                        while ns not in self._seen and time.perf_counter() < end \
                                and not stop():
                            self.p.spin_once(0.01)
                        if ns not in self._seen:
                            st.sync_timeouts += 1
                    else:
                        self.p.spin_once(0.0)
            st.loops += 1
            span_done += loop_span
            if not loop:
                break
        self._pump(time.perf_counter() + 0.3)  # the last scans' poses
        st.wall_s = time.perf_counter() - t_start
        if first_stamp is not None:
            st.duration_s = span_done  # of recording played, all loops
        return st

    def _odometry(self, ns: int, odom: Pose2D, prev) -> m.Odometry:
        _odom_f, base_f, _ = self.frames
        vx = vy = wz = 0.0
        if prev is not None:
            dt = ns * 1e-9 - prev[0]
            if dt > 0:
                d = odom.relative_to(prev[1])
                vx, vy, wz = d.x / dt, d.y / dt, d.yaw / dt
        msg = m.Odometry(header=m.Header(stamp=cv.ns_to_time(ns), frame_id=self.frames[0]),
                         child_frame_id=base_f)
        msg.pose.pose = cv.pose_msg(odom)
        msg.twist.twist.linear.x, msg.twist.twist.linear.y = vx, vy
        msg.twist.twist.angular.z = wz if math.isfinite(wz) else 0.0
        return msg

    def close(self) -> None:
        self.p.close()
