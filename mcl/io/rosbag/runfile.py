"""``run.mcap``: a localization run as a ROS 2 bag in one MCAP file, streamed per scan.

Container: one MCAP file (profile ``ros2``, CDR messages, ``ros2msg`` schemas of ROS 2
Humble from rosbags' typestore, per-channel ``offered_qos_profiles``, and the ``rosbag2``
metadata record that rosbag2's own MCAP plugin writes), not a rosbag2 folder: Foxglove
opens the file as it is, rosbags (and so evo's ``bag2`` / ``mcap`` readers) read a lone
``.mcap`` file, and ``ros2 bag play run.mcap`` / ``ros2 bag info run.mcap`` take a storage
file directly (add ``-s mcap`` where rosbag2 does not detect the storage). rosbags' own
Writer writes MCAP only inside a rosbag2 folder, hence :mod:`.mcap_write`. Messages are
written in stamp order as the run goes (chunks of 512 KiB, LZ4: it compressed a MiB of this
data in a quarter of zstd's time here, 11 vs 41 ms on a busy 2-core machine, a pause the run
would notice; the file is ~15% larger); the summary and footer are written by :meth:`close`, which
the recorder calls however the run stops.

Topics (frames map -> odom -> base_link -> laser, REP 105; log time = the scan stamp):

=================  =====================================  ==========================================
topic              type                                   when
=================  =====================================  ==========================================
/scan              sensor_msgs/msg/LaserScan              every processed scan, as measured
/amcl_pose         geometry_msgs/msg/PoseWithCovarianceSt every processed scan (map frame)
/tf                tf2_msgs/msg/TFMessage                 every scan: map->odom, odom->base_link
/tf_static         tf2_msgs/msg/TFMessage                 base_link->laser at the start (and when
                                                          the mount changes); transient local
/map               nav_msgs/msg/OccupancyGrid             once, at the start; transient local
/diagnostics       diagnostic_msgs/msg/DiagnosticArray    every scan: the health (OK / WARN /
                                                          ERROR = ok / uncertain / lost, evidence)
/particlecloud     geometry_msgs/msg/PoseArray            filter updates: <= 200 particles
/mirrors           visualization_msgs/msg/MarkerArray     filter updates where the tracks changed
                                                          (else at least every 1 s): tracked
                                                          mirrors, 2-sigma band, ids (map frame)
/mirror_beams      visualization_msgs/msg/MarkerArray     filter updates that folded beams (and the
                                                          next one, to clear them): the folded
                                                          beams before (red) and after (green)
                                                          (base_link)
/ground_truth      geometry_msgs/msg/PoseStamped          the reference poses (``--gt``), in order
=================  =====================================  ==========================================
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.metadata import dump_qos_v8
from rosbags.typesys import Stores, get_typestore

from ...errors import RecordingError
from ...maps import OccupancyMap
from ...runview import MirrorView, RunFrame, mirror_band
from ...types import LaserMount, Pose2D
from . import cdr
from .common import first_line
from .mcap_write import McapStream

__all__ = ["RunFileWriter", "TOPICS", "FRAMES"]

FRAMES = {"map": "map", "odom": "odom", "base": "base_link", "laser": "laser"}

# key: (topic, type, latched)
TOPICS: dict[str, tuple[str, str, bool]] = {
    "scan": ("/scan", "sensor_msgs/msg/LaserScan", False),
    "pose": ("/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", False),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage", False),
    "tf_static": ("/tf_static", "tf2_msgs/msg/TFMessage", True),
    "map": ("/map", "nav_msgs/msg/OccupancyGrid", True),
    "health": ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", False),
    "particles": ("/particlecloud", "geometry_msgs/msg/PoseArray", False),
    "mirrors": ("/mirrors", "visualization_msgs/msg/MarkerArray", False),
    "beams": ("/mirror_beams", "visualization_msgs/msg/MarkerArray", False),
    "gt": ("/ground_truth", "geometry_msgs/msg/PoseStamped", False),
}
LEVELS = {"ok": 0, "uncertain": 1, "lost": 2}  # diagnostic_msgs/DiagnosticStatus OK/WARN/ERROR
MIRROR_REFRESH_NS = 1_000_000_000  # /mirrors: on a change, else again after this (seeking)
METADATA_VERSION = 8  # rosbag2 metadata version (QoS profiles with numeric enums)


def _qos(latched: bool) -> str:
    q = Qos(QosHistory.KEEP_LAST, 1 if latched else 10, QosReliability.RELIABLE,
            QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
            QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    return dump_qos_v8([q])


def _ns(stamp: float) -> int:
    return int(round(float(stamp) * 1e9))


def _num(v) -> str:
    v = float(v)
    return f"{v:.6g}" if math.isfinite(v) else "nan"


class RunFileWriter:
    """Streams :class:`~mcl.runview.RunFrame` s into one MCAP file (module docstring).

    ``frames``: frame names by role (``map``, ``odom``, ``base``, ``laser``); ``reference``:
    ground-truth base poses ((stamps (n,), poses (n, 3))) written on /ground_truth as the
    run reaches their stamps. Raises :class:`~mcl.errors.RecordingError` when the file
    cannot be written. ``close`` is idempotent.
    """

    def __init__(self, path: str | Path, frames: dict | None = None, reference=None,
                 chunk_size: int = 1 << 19) -> None:
        self.path = Path(path)
        self.frames = {**FRAMES, **(frames or {})}
        try:
            self._fh = open(self.path, "wb")
        except OSError as e:
            raise RecordingError(f"cannot write {self.path}: {e.strerror or e}") from None
        self._w = McapStream(self._fh, profile="ros2", library="mcl", chunk_size=chunk_size)
        self._ts = get_typestore(Stores.ROS2_HUMBLE)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.t_min = self.t_max = None
        self._last_ns = 0
        self._mount: LaserMount | None = None
        self._map_written = False
        self._mirror_sig = None
        self._beams_shown = True  # (the first update writes its folded beams, even none)
        self._mirror_ns = -MIRROR_REFRESH_NS
        self._ref = None
        self._ref_i = 0
        if reference is not None:
            st, ps = reference
            st = np.asarray(st, dtype=np.float64).reshape(-1)
            ps = np.asarray(ps, dtype=np.float64).reshape(-1, 3)
            order = np.argsort(st, kind="stable")
            self._ref = (st[order], ps[order])
        self.closed = False

    # -- channels ------------------------------------------------------------------------
    def _channel(self, key: str) -> int:
        cid = self._channels.get(key)
        if cid is None:
            topic, msgtype, latched = TOPICS[key]
            sid = self._schemas.get(msgtype)
            if sid is None:
                text, _ = self._ts.generate_msgdef(msgtype, ros_version=2)
                sid = self._w.register_schema(msgtype, "ros2msg", text.encode("utf-8"))
                self._schemas[msgtype] = sid
            cid = self._w.register_channel(topic, "cdr", sid,
                                           {"offered_qos_profiles": _qos(latched)})
            self._channels[key] = cid
            self.counts[key] = 0
        return cid

    def _put(self, key: str, ns: int, data: bytes) -> None:
        log = ns if ns > self._last_ns else self._last_ns  # log times never go back
        self._last_ns = log
        cid = self._channels.get(key) or self._channel(key)
        n = self.counts[key]
        self._w.add_message(cid, log, data, log, n)
        self.counts[key] = n + 1
        if self.t_min is None:
            self.t_min = log
        self.t_max = log

    # -- content -------------------------------------------------------------------------
    def write_map(self, omap: OccupancyMap, stamp: float) -> None:
        """The map, once (a later call does nothing)."""
        if self._map_written or omap is None:
            return
        ns = max(_ns(stamp), 0)
        self._put("map", ns, cdr.encode_occupancy_grid(
            ns, self.frames["map"], omap.resolution, omap.width, omap.height, omap.origin,
            omap.data))
        self._map_written = True

    def _static(self, mount: LaserMount, ns: int) -> None:
        f = self.frames
        self._put("tf_static", ns, cdr.encode_tf([
            (ns, f["base"], f["laser"], mount.x, mount.y, 0.0,
             cdr.quat_yaw(mount.yaw, mount.upside_down))]))
        self._mount = mount

    def _ground_truth(self, until: float) -> None:
        if self._ref is None:
            return
        st, ps = self._ref
        f = self.frames["map"]
        while self._ref_i < st.size and st[self._ref_i] <= until:
            i = self._ref_i
            ns = max(_ns(st[i]), 0)
            self._put("gt", ns, cdr.encode_pose_stamped(ns, f, Pose2D.from_array(ps[i])))
            self._ref_i += 1

    def add(self, fr: RunFrame) -> None:
        """One processed scan (see :class:`~mcl.runview.RunFrame`)."""
        f = self.frames
        ns = max(_ns(fr.stamp), 0)
        self._ground_truth(fr.stamp)
        if self._mount is None or fr.mount != self._mount:
            self._static(fr.mount, ns)
        est = fr.est
        mo, ob = fr.map_odom, fr.odom_base
        self._put("tf", ns, cdr.encode_tf([
            (ns, f["map"], f["odom"], mo.x, mo.y, 0.0, cdr.quat_yaw(mo.yaw)),
            (ns, f["odom"], f["base"], ob.x, ob.y, 0.0, cdr.quat_yaw(ob.yaw))]))
        s = fr.scan
        if s is not None:
            n = s.n_beams
            amax = s.angle_max if s.angle_max is not None else \
                s.angle_min + (n - 1) * s.angle_increment
            self._put("scan", ns, cdr.encode_laser_scan(
                ns, f["laser"], s.angle_min, amax, s.angle_increment, s.time_increment,
                s.scan_time, s.range_min, s.range_max, s.ranges))
        self._put("pose", ns, cdr.encode_pose_with_covariance_stamped(
            ns, f["map"], est.pose, est.covariance))
        self._put("health", ns, cdr.encode_diagnostic_array(ns, [self._health(est)]))
        if fr.particles is not None:
            self._put("particles", ns, cdr.encode_pose_array(ns, f["map"], fr.particles))
        if fr.mirrors is not None:
            sig = tuple((m.id, m.p1, m.p2, m.alpha, m.rho, m.cov.tobytes(), m.confirmed)
                        for m in fr.mirrors)
            if sig != self._mirror_sig or ns - self._mirror_ns >= MIRROR_REFRESH_NS:
                self._put("mirrors", ns, cdr.encode_marker_array(
                    ns, f["map"], self._mirror_markers(fr.mirrors)))
                self._mirror_sig, self._mirror_ns = sig, ns
        fb = fr.folded
        if fb is not None:
            some = fb.before.shape[0] > 0 or fb.after.shape[0] > 0
            if some or self._beams_shown:  # nothing folded twice running: nothing to clear
                self._put("beams", ns, cdr.encode_marker_array(ns, f["base"],
                                                               self._beam_markers(fb)))
            self._beams_shown = some

    def _health(self, est) -> tuple:
        h = est.health
        if h is None:
            return (1, "mcl: localization", "uncertain: no health assessment", "mcl",
                    [("status", "uncertain"), ("ess", _num(est.ess)),
                     ("updated", str(bool(est.updated)).lower())])
        # (the covariance is on /amcl_pose)
        values = [("status", h.status), ("fit", _num(h.fit)), ("ess", _num(h.ess)),
                  ("cluster_weight", _num(h.cluster_weight)),
                  ("updated", "true" if est.updated else "false"),
                  ("beams_valid", str(int(h.details.get("beams_valid", -1)))),
                  ("mirror_beams", str(int(est.preprocess.get("mirror_beams", 0))))]
        msg = h.status + (f": {h.reason}" if h.reason else "")
        return (LEVELS.get(h.status, 1), "mcl: localization", msg, "mcl", values)

    @staticmethod
    def _mirror_markers(mirrors: list[MirrorView]) -> list[cdr.Marker]:
        out = [cdr.Marker(ns="", id=0, action=cdr.DELETEALL)]
        for m in mirrors:
            rgb = (0.1, 0.8, 1.0) if m.confirmed else (1.0, 0.6, 0.1)
            left, right = mirror_band(m, 2.0)
            tri = []
            for i in range(left.shape[0] - 1):  # two triangles per band section
                tri += [left[i], right[i], left[i + 1], left[i + 1], right[i], right[i + 1]]
            mid = 0.5 * (np.asarray(m.p1) + np.asarray(m.p2))
            out += [
                cdr.Marker("mirrors", m.id, cdr.LINE_STRIP, scale=(0.04, 0.0, 0.0),
                           color=(*rgb, 1.0), points=np.array([m.p1, m.p2])),
                cdr.Marker("mirror_band_2sigma", m.id, cdr.TRIANGLE_LIST,
                           scale=(1.0, 1.0, 1.0), color=(*rgb, 0.3),
                           points=np.array(tri) if tri else None),
                cdr.Marker("mirror_ids", m.id, cdr.TEXT_VIEW_FACING, scale=(0.0, 0.0, 0.25),
                           color=(*rgb, 1.0),
                           text=f"mirror {m.id}{'' if m.confirmed else ' (tentative)'}",
                           pose=Pose2D(float(mid[0]), float(mid[1]), 0.0)),
            ]
        return out

    @staticmethod
    def _beam_markers(fb) -> list[cdr.Marker]:
        out = [cdr.Marker(ns="", id=0, action=cdr.DELETEALL)]
        if fb.before.shape[0]:
            out.append(cdr.Marker("folded_before", 0, cdr.POINTS, scale=(0.06, 0.06, 0.0),
                                  color=(1.0, 0.15, 0.15, 1.0), points=fb.before))
        if fb.after.shape[0]:
            out.append(cdr.Marker("folded_after", 0, cdr.POINTS, scale=(0.06, 0.06, 0.0),
                                  color=(0.2, 0.9, 0.2, 1.0), points=fb.after))
            o = np.asarray(fb.origin, dtype=np.float64)
            rays = np.repeat(fb.after, 2, axis=0)
            rays[0::2] = o
            out.append(cdr.Marker("folded_rays", 0, cdr.LINE_LIST, scale=(0.01, 0.0, 0.0),
                                  color=(0.2, 0.9, 0.2, 0.35), points=rays))
        return out

    # -- closing -------------------------------------------------------------------------
    def close(self) -> None:
        """Write the remaining ground truth up to the last stamp, the rosbag2 metadata
        record, the summary and the footer; close the file."""
        if self.closed:
            return
        self.closed = True
        try:
            if self.t_max is not None:
                self._ground_truth(self.t_max * 1e-9)
            self._w.add_metadata("rosbag2", {"serialized_metadata": self._rosbag2_metadata()})
            self._w.finish()
        except Exception as e:
            raise RecordingError(f"cannot finish {self.path}: {first_line(e)}") from None
        finally:
            try:
                self._fh.close()
            except OSError:
                pass

    def _rosbag2_metadata(self) -> str:
        t0 = self.t_min or 0
        dur = (self.t_max or 0) - t0
        total = sum(self.counts.values())
        info = {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [self.path.name],
            "duration": {"nanoseconds": dur},
            "starting_time": {"nanoseconds_since_epoch": t0},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": {"name": TOPICS[k][0], "type": TOPICS[k][1],
                                    "serialization_format": "cdr",
                                    "offered_qos_profiles": _qos(TOPICS[k][2])},
                 "message_count": n}
                for k, n in self.counts.items()],
            "compression_format": "",
            "compression_mode": "",
            "files": [{"path": self.path.name,
                       "starting_time": {"nanoseconds_since_epoch": t0},
                       "duration": {"nanoseconds": dur}, "message_count": total}],
            "custom_data": {"writer": "mcl"},
            "ros_distro": "humble",
        }
        return yaml.safe_dump(info, default_flow_style=False, sort_keys=False).strip()
