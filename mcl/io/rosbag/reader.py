"""The ROS 1 / ROS 2 bag reader: :class:`RosbagRecording` (see the package doc)."""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ...config import RecordingConfig
from ...errors import RecordingError, ScanError
from ...recording import Frame, Recording, RecordingStats
from ...types import Pose2D, Scan, wrap_angle
from .common import (
    LASERSCAN_TYPES,
    ODOMETRY_TYPES,
    TF_STATIC_TOPICS,
    TF_TOPICS,
    TF_TYPES,
    first_line,
)
from .mount import laser_mount
from .ros1_raw import Ros1Sequential, Truncated
from .ros2_salvage import McapSequential, SqliteSalvage
from .storage import AnyBackend, resolve_bag
from .tf import (
    TfGraph,
    ancestry,
    compose,
    evaluate_chain,
    frame_name,
    header_stamp,
    planar,
    tf_chain,
    tf_from_parts,
)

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
        bag, paths, self.source, sequential = resolve_bag(Path(path))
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
                self._backend = AnyBackend(paths, is2=self.source != "ros1")
                return
            except Exception as e:
                if self.source != "ros1":
                    self._open_ros2_fallback(paths, first_line(e))
                    return
                reason = first_line(e)
        else:
            reason = "an unfinished .bag.active recording"
        try:
            self._backend = Ros1Sequential(paths[0])
        except RecordingError:
            raise
        except Exception as e:
            raise RecordingError(f"cannot open ROS 1 bag {self.path}: {first_line(e)} "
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
                self._backend = AnyBackend(files, is2=True)
                self._open_notes.append(f"rosbags cannot use {folder / 'metadata.yaml'} "
                                        f"({reason}); read the {suffix} files directly")
                return
            except Exception:
                pass
        backend = McapSequential if suffix == ".mcap" else SqliteSalvage
        try:
            if not files:
                raise RecordingError("no storage files")
            self._backend = backend(files, folder)
        except Exception as e:
            why = f"{reason}; reading it record by record failed too: {first_line(e)}" \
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
            except Truncated:
                if tolerate_truncation:
                    return
                raise
            except Exception as e:
                raise RecordingError(f"{self.path}: cannot read {what} (after message {idx}): "
                                     f"{first_line(e)}") from None
            try:
                msg = self._backend.deserialize(raw, conn.msgtype)
            except Exception as e:
                raise RecordingError(f"{self.path}: cannot decode {conn.msgtype} message {idx} "
                                     f"on {conn.topic}: {first_line(e)}") from None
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
        static = TfGraph()
        for _c, _t, msg in self._read(static_conns, "/tf_static"):
            for tr in msg.transforms:
                try:
                    tf = tf_from_parts(tr.transform.translation, tr.transform.rotation)
                except ValueError as e:
                    self._open_notes.append(f"ignored a /tf_static transform "
                                            f"{tr.header.frame_id}->{tr.child_frame_id}: {e}")
                    continue
                static.set(frame_name(tr.header.frame_id), frame_name(tr.child_frame_id), tf)
        self._static = static

        # --- the scan frame, from the first scan
        self.scan_frame_id = ""
        first_scan_seen = False
        for _c, _t, msg in self._read(self._scan_conns, self.scan_topic):
            self.scan_frame_id = frame_name(msg.header.frame_id)
            first_scan_seen = True
            break
        if not first_scan_seen:
            raise RecordingError(f"{self.path}: scan topic {self.scan_topic} has no messages")

        base, odom = frame_name(cfg.base_frame_id), frame_name(cfg.odom_frame_id)
        self._base, self._odom = base, odom
        laser = self.scan_frame_id
        static_parents = {c: p for c, (p, _) in static.edges.items()}

        need_mount = (cfg.laser_pose is None and laser not in ("", base)
                      and tf_chain(static_parents, base, laser) is None)
        need_chain = cfg.odom_source in ("auto", "tf") and bool(self._tf_conns)

        # --- discovery pass over /tf: the odom chain and (fallback) the laser mount
        dynamic = TfGraph()
        chain_steps = None
        mount_steps = None
        if need_chain or need_mount:
            for _c, _t, msg in self._read(self._tf_conns, "/tf"):
                new = False
                for tr in msg.transforms:
                    child = frame_name(tr.child_frame_id)
                    if child in dynamic.edges:
                        continue
                    try:
                        tf = tf_from_parts(tr.transform.translation, tr.transform.rotation)
                    except ValueError:
                        continue
                    dynamic.set(frame_name(tr.header.frame_id), child, tf)
                    new = True
                if not new:
                    continue
                parents = {**static_parents, **{c: p for c, (p, _) in dynamic.edges.items()}}
                if need_chain and chain_steps is None:
                    steps = tf_chain(parents, odom, base)
                    if steps is not None and any(c in dynamic.edges for c, _ in steps):
                        chain_steps = steps
                if need_mount and mount_steps is None:
                    mount_steps = tf_chain(parents, base, laser)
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
            self.odom_chain = list(reversed(ancestry(parents, base)))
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
        self.laser_mount, self.laser_mount_source, notes = laser_mount(
            self.cfg, self._base, self.scan_frame_id, self._static, self._dynamic, mount_steps,
            self.path)
        self._open_notes.extend(notes)

    # -- streaming -----------------------------------------------------------------------

    def _make_scan(self, msg, t_ns: int) -> Scan:
        stamp = header_stamp(msg.header.stamp)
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
                kind = "truncated" if isinstance(e, Truncated) else "corrupt"
                raise RecordingError(f"{self.path}: bag is {kind} or unreadable {where}: "
                                     f"{first_line(e)}") from None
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
                                     f"{first_line(e)}") from None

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
                    child = frame_name(tr.child_frame_id)
                    parent = chain_dyn.get(child)
                    if parent is None or frame_name(tr.header.frame_id) != parent:
                        continue
                    try:
                        chain_values[child] = tf_from_parts(tr.transform.translation,
                                                             tr.transform.rotation)
                    except ValueError:
                        continue
                    updated = True
                    s = header_stamp(tr.header.stamp)
                    stamp = max(stamp, s if s > 0.0 else t_ns * 1e-9)
                if updated and len(chain_values) == len(steps):
                    add_odom(stamp, planar(evaluate_chain(steps, chain_values)))
                    yield from drain(final=False)
            else:
                p = msg.pose.pose
                try:
                    tf = tf_from_parts(p.position, p.orientation)
                except ValueError:
                    odom_rejected += 1
                    continue
                if not odom_fix:
                    odom_fix.append(self._odometry_child_fix(msg))
                if odom_fix[0] is not None:
                    tf = compose(tf, odom_fix[0])
                s = header_stamp(msg.header.stamp)
                add_odom(s if s > 0.0 else t_ns * 1e-9, planar(tf))
                yield from drain(final=False)

        yield from drain(final=True)
        finish()
        for topic, n in expected.items():  # rosbags skips some damaged mcap data silently
            if read.get(topic, 0) < n:
                st.notes.append(f"the bag lists {n} messages on {topic} but only "
                                f"{read.get(topic, 0)} could be read (damaged data?)")

    def _odometry_child_fix(self, msg) -> tuple | None:
        """Transform from the Odometry child frame to the base frame, when they differ."""
        child = frame_name(msg.child_frame_id)
        parent = frame_name(msg.header.frame_id)
        if parent and parent != self._odom:
            self.stats.notes.append(f"{self.odom_topic} poses are in frame '{parent}', not "
                                    f"'{self._odom}' (recording.odom_frame_id); used as is")
        if not child or child == self._base:
            return None
        parents = {c: p for c, (p, _) in self._static.edges.items()}
        steps = tf_chain(parents, child, self._base)
        if steps is None:
            self.stats.notes.append(f"{self.odom_topic} child_frame_id is '{child}', not "
                                    f"'{self._base}', and /tf_static does not connect them; "
                                    f"used as the base pose")
            return None
        return evaluate_chain(steps, {c: tf for c, (_p, tf) in self._static.edges.items()})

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
