"""``mcl node``: the localizer as a ROS 2 participant, a drop-in for nav2_amcl.

Two layers:

- :class:`NodeCore`: the node's logic without a network. It takes decoded messages (the structs
  of :mod:`mcl.ros2.msgs`) through ``on_scan``, ``on_tf``, ``on_initialpose``, ``on_map`` and
  the service actions, and ``process()`` returns the messages to publish. Scans are processed
  one by one in arrival order, each once the odom -> base transform at its stamp is in the tf
  buffer (tf2's message filter), so a run is deterministic: the same scans and transforms give
  the poses ``mcl localize`` gives for the same recording and seed.
- :class:`mcl.ros2.dds_node.RosNode`: binds a NodeCore to DDS (:mod:`mcl.ros2.transport`):
  readers and writers with nav2_amcl's topics and QoS, the three nav2 services, the loop.

Bad input never stops the node: a malformed scan, a scan without its transform, stamps going
backwards, an initial pose in another frame or off the map, a new map mid-run: one log line (a
repeated problem at most once per ``warn_period_s``), a count in the health report, and the node
goes on.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..config import Config
from ..errors import MclError
from ..localizer import Localizer
from ..maps import OccupancyMap
from ..types import Estimate, LaserMount, Pose2D, Scan
from . import convert as cv
from . import msgs as m
from .tf import LookupError_, TfBuffer

LEVELS = {"ok": 0, "uncertain": 1, "lost": 2}  # diagnostic_msgs/DiagnosticStatus levels
JUMP_BACK_NS = 1_000_000_000  # a scan this much older than the last one: time was reset


@dataclass(frozen=True)
class NodeOptions:
    """What the node needs beyond the filter's Config (nav2 names where nav2 has them)."""

    global_frame_id: str = "map"
    odom_frame_id: str = "odom"
    base_frame_id: str = "base_link"
    scan_topic: str = "scan"
    map_topic: str = "map"
    transform_tolerance: float = 1.0  # s: map -> odom is future-dated by this
    tf_broadcast: bool = True
    initial_pose: Pose2D | None = None  # map frame
    initial_cov: tuple | None = None  # 3x3 as nested tuples; None: the config's initial_cov_*
    global_localization: bool = False
    first_map_only: bool = False
    always_reset_initial_pose: bool = False
    save_pose_rate: float = 0.5  # Hz; 0: never
    saved_pose_filepath: str = ""  # "" : do not save
    tf_wait: float = 0.5  # s a scan waits for its odom transform (tf2 message filter)
    max_queue: int = 20  # scans waiting; beyond this the oldest is dropped (node too slow)
    warn_period: float = 10.0  # s between two log lines of the same problem
    diagnostics_period: float = 1.0  # s between two /diagnostics messages
    node_name: str = "amcl"


@dataclass
class _Issue:
    count: int = 0
    last_log: float = -math.inf
    message: str = ""


@dataclass
class _Pending:
    stamp_ns: int
    frame: str
    scan: Scan
    received: float


@dataclass
class Outputs:
    """Messages to publish after a step, in publishing order (pose first)."""

    amcl_pose: list = field(default_factory=list)
    tf: list = field(default_factory=list)
    particle_cloud: list = field(default_factory=list)  # callables making the message
    health: list = field(default_factory=list)
    diagnostics: list = field(default_factory=list)

    def extend(self, other: Outputs) -> None:
        for k in self.__dataclass_fields__:
            getattr(self, k).extend(getattr(other, k))

    def __bool__(self) -> bool:
        return any(getattr(self, k) for k in self.__dataclass_fields__)


Log = Callable[[str, str], None]  # (level, text)


class NodeCore:
    """The node without the network (see the module doc)."""

    def __init__(self, config: Config, options: NodeOptions, omap: OccupancyMap | None = None,
                 stage_factory: Callable[[], object] | None = None,
                 log: Log | None = None, clock: Callable[[], float] = time.monotonic,
                 on_estimate: Callable[[Scan, Estimate], None] | None = None) -> None:
        from ..preprocess import NoPreprocessing

        self.config = config
        self.opt = options
        self.stage_factory = stage_factory or NoPreprocessing
        self.log = log or (lambda level, text: None)
        self.clock = clock
        self.on_estimate = on_estimate
        self.tf = TfBuffer()
        self.issues: dict[str, _Issue] = {}
        self.pending: deque[_Pending] = deque()
        self.map: OccupancyMap | None = None
        self.field = None
        self.loc: Localizer | None = None
        self.mount: LaserMount | None = None
        self.stage = None
        self._init: tuple | None = None  # how to initialise the next localizer
        if options.initial_pose is not None:
            self._init = ("pose", options.initial_pose, options.initial_cov)
        elif options.global_localization:
            self._init = ("global",)
        self._start_init = self._init
        self.last_scan_ns: int | None = None
        self.last_estimate: Estimate | None = None
        self.last_pose_msg: m.PoseWithCovarianceStamped | None = None
        self.last_map_odom: Pose2D | None = None
        self._last_diag = -math.inf
        self._last_save = -math.inf
        self.n_processed = 0
        self.n_dropped = 0
        if omap is not None:
            self.set_map(omap)

    # -- problems ------------------------------------------------------------------------
    def warn(self, key: str, text: str) -> None:
        """Count a problem; log it unless the same one was logged within warn_period."""
        iss = self.issues.setdefault(key, _Issue())
        iss.count += 1
        iss.message = text
        now = self.clock()
        if now - iss.last_log >= self.opt.warn_period:
            iss.last_log = now
            more = f" (x{iss.count} so far)" if iss.count > 1 else ""
            self.log("warn", f"{text}{more}")

    # -- map -----------------------------------------------------------------------------
    def set_map(self, omap: OccupancyMap) -> None:
        from ..likelihood import LikelihoodField

        old = self.map
        self.map = omap
        self.field = LikelihoodField(omap, self.config.laser)
        if old is not None:
            if old.resolution != omap.resolution:
                self.warn("map_changed", f"map changed mid-run: resolution {old.resolution} -> "
                          f"{omap.resolution} m ({omap.width} x {omap.height} cells); filter "
                          f"re-initialised at the last pose")
            else:
                self.warn("map_changed", f"new map ({omap.width} x {omap.height} cells); "
                          f"filter re-initialised at the last pose")
            if self.last_estimate is not None and self._on_map(self.last_estimate.pose):
                est = self.last_estimate
                self._init = ("pose", est.pose, tuple(map(tuple, est.covariance)))
            self.loc = None

    def on_map(self, msg: m.OccupancyGrid) -> None:
        if self.map is not None and self.opt.first_map_only:
            return
        if msg.header.frame_id and msg.header.frame_id.lstrip("/") != self.opt.global_frame_id:
            self.warn("map_frame", f"map in frame '{msg.header.frame_id}', not "
                      f"'{self.opt.global_frame_id}': taken as '{self.opt.global_frame_id}'")
        try:
            omap = cv.map_of(msg, source=self.opt.map_topic)
        except MclError as e:
            self.warn("bad_map", f"ignoring a malformed map message: {e}")
            return
        self.log("info", f"map from /{self.opt.map_topic.lstrip('/')}: {omap.width} x "
                 f"{omap.height} cells at {omap.resolution:g} m")
        self.set_map(omap)

    def _on_map(self, pose: Pose2D) -> bool:
        try:
            self.map.check_pose(pose.x, pose.y)
            return True
        except MclError:
            return False

    # -- tf ------------------------------------------------------------------------------
    def on_tf(self, msg: m.TFMessage, static: bool) -> None:
        for ts in msg.transforms:
            t = ts.transform
            stamp = cv.time_to_ns(ts.header.stamp)
            if not static:
                child = ts.child_frame_id.lstrip("/")
                last = self.tf.latest_stamp(child)
                if last is not None and last - stamp > JUMP_BACK_NS:
                    self.warn("tf_jump_back", f"/tf {ts.header.frame_id} -> {child} jumped back "
                              f"{(last - stamp) * 1e-9:.1f} s in time: tf buffer cleared")
                    self.tf.clear()
            err = self.tf.set(ts.header.frame_id, ts.child_frame_id, stamp,
                              (t.translation.x, t.translation.y, t.translation.z,
                               t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w), static)
            if err:
                self.warn("bad_tf", f"ignoring a transform: {err}")

    # -- initial pose and the services ---------------------------------------------------
    def on_initialpose(self, msg: m.PoseWithCovarianceStamped) -> bool:
        """/initialpose or the set_initial_pose service; False when rejected."""
        frame = msg.header.frame_id.lstrip("/")
        if frame != self.opt.global_frame_id:
            self.warn("initialpose_frame", f"ignoring an initial pose in frame '{frame}': "
                      f"initial poses must be in the '{self.opt.global_frame_id}' frame")
            return False
        pose = cv.pose2d_of(msg.pose.pose)
        cov = cv.covariance3(msg.pose.covariance)
        if not pose.is_finite() or not np.all(np.isfinite(cov)):
            self.warn("initialpose_bad", "ignoring an initial pose that is not finite")
            return False
        if self.map is not None:
            try:
                self.map.check_pose(pose.x, pose.y)
            except MclError as e:
                self.warn("initialpose_off_map", f"ignoring the initial pose: {e}")
                return False
        # an all-zero covariance (some tools send none): the configured initial spread
        covt = None if not np.any(cov) else tuple(map(tuple, cov))
        self.log("info", f"initial pose ({pose.x:.3f}, {pose.y:.3f}, {pose.yaw:.3f})")
        return self._apply_init(("pose", pose, covt))

    def reinitialize_global(self) -> None:
        self.log("info", "global localization: particles spread over the free space")
        self._apply_init(("global",))

    def request_nomotion_update(self) -> None:
        if self.loc is not None:
            self.loc.request_update()

    def _apply_init(self, init: tuple) -> bool:
        self._init = init
        if self.loc is None:
            return True
        try:
            self._initialise(self.loc, init)
        except MclError as e:
            self.warn("initialpose_bad", f"ignoring the initial pose: {e}")
            return False
        self._init = None
        return True

    def _initialise(self, loc: Localizer, init: tuple) -> None:
        if init[0] == "global":
            loc.start_global()
        else:
            cov = None if init[2] is None else np.array(init[2], dtype=np.float64)
            loc.set_pose(init[1], cov)

    # -- scans ---------------------------------------------------------------------------
    def on_scan(self, msg: m.LaserScan) -> None:
        try:
            scan = cv.scan_of(msg)
        except MclError as e:
            self.warn("bad_scan", f"ignoring a malformed scan: {e}")
            return
        stamp = cv.time_to_ns(msg.header.stamp)
        if self.last_scan_ns is not None and stamp <= self.last_scan_ns:
            if self.last_scan_ns - stamp > JUMP_BACK_NS:
                self._time_reset(stamp)
            else:
                self.warn("stamp_backwards", f"ignoring a scan stamped {stamp * 1e-9:.3f} s, "
                          f"not after the previous scan ({self.last_scan_ns * 1e-9:.3f} s)")
                return
        self.last_scan_ns = stamp
        self.pending.append(_Pending(stamp, msg.header.frame_id.lstrip("/"), scan,
                                     self.clock()))
        while len(self.pending) > self.opt.max_queue:
            self.pending.popleft()
            self.n_dropped += 1
            self.warn("queue_full", f"more than {self.opt.max_queue} scans waiting: dropping "
                      f"the oldest (the node falls behind the scan rate)")

    def _time_reset(self, stamp: int) -> None:
        self.warn("time_reset", f"scan stamps jumped back {(self.last_scan_ns - stamp) * 1e-9:.1f}"
                  f" s (a replay restarted?): filter re-initialised")
        latest = self.tf.latest_stamp(self.opt.base_frame_id)
        if latest is None or latest - stamp > JUMP_BACK_NS:
            self.tf.clear()  # (unless /tf jumped back first and holds the new timeline)
        self.pending.clear()
        self.loc = None
        self._init = self._start_init
        if self.stage is not None:
            self.stage.reset()

    def process(self) -> Outputs:
        """Run every waiting scan whose transforms are known, in order."""
        out = Outputs()
        now = self.clock()
        while self.pending:
            p = self.pending[0]
            try:
                odom, mount = self._lookup(p)
            except LookupError_ as e:
                if e.reason in ("future", "unconnected") and now - p.received < self.opt.tf_wait:
                    break  # its odometry is on the way (or the frames after a buffer reset)
                self.pending.popleft()
                self.n_dropped += 1
                self.warn("missing_transform", f"dropping a scan in frame '{p.frame or '?'}': {e}")
                continue
            self.pending.popleft()
            try:
                step = self._update(p, odom, mount)
            except Exception as e:  # a bug must not take the robot's localization down
                self.warn("internal_error", f"scan at {p.stamp_ns * 1e-9:.3f} s not used: "
                          f"internal error {type(e).__name__}: {e}")
                continue
            if step is not None:
                out.extend(step)
        out.extend(self.periodic(now))
        return out

    def _lookup(self, p: _Pending) -> tuple[Pose2D, LaserMount]:
        o = self.opt
        laser = p.frame or o.base_frame_id
        mount = cv.mount_from(self.tf.lookup(o.base_frame_id, laser, None))
        t = p.stamp_ns - int(round(self.config.recording.scan_latency * 1e9))
        x, y, _z, qx, qy, qz, qw = self.tf.lookup(o.odom_frame_id, o.base_frame_id, t)
        odom = Pose2D(float(x), float(y), cv.yaw_of(m.Quaternion(x=qx, y=qy, z=qz, w=qw)))
        return odom, mount

    def _ensure_localizer(self, mount: LaserMount) -> bool:
        if self.loc is not None and mount == self.mount:
            return True
        if self.loc is not None:
            self.warn("mount_changed", f"laser mount changed to ({mount.x:.3f}, {mount.y:.3f}, "
                      f"{mount.yaw:.3f}): filter re-initialised at the last pose")
            if self.last_estimate is not None:
                est = self.last_estimate
                self._init = ("pose", est.pose, tuple(map(tuple, est.covariance)))
        if self._init is None:
            self.warn("no_initial_pose", "no initial pose yet: publish one on /initialpose, "
                      "call set_initial_pose or start with --initial-pose / --global")
            return False
        self.stage = self.stage_factory()
        loc = Localizer(self.map, self.config, mount, self.stage, field=self.field)
        try:
            self._initialise(loc, self._init)
        except MclError as e:
            self.warn("initialpose_bad", f"cannot initialise the filter: {e}")
            self._init = None
            return False
        self.loc, self.mount, self._init = loc, mount, None
        return True

    def _update(self, p: _Pending, odom: Pose2D, mount: LaserMount) -> Outputs | None:
        if self.map is None:
            self.warn("no_map", f"no map yet (waiting on /{self.opt.map_topic.lstrip('/')})")
            return None
        if not self._ensure_localizer(mount):
            return None
        try:
            est = self.loc.update(odom, p.scan)
        except MclError as e:
            self.warn("update_failed", f"scan at {p.stamp_ns * 1e-9:.3f} s not used: {e}")
            return None
        if est.health is not None and est.health.skipped:
            self.warn("skipped", f"scan at {p.stamp_ns * 1e-9:.3f} s not used: "
                      f"{est.health.skipped}")
            return None
        self.n_processed += 1
        self.last_estimate = est
        out = Outputs()
        o = self.opt
        header = m.Header(stamp=cv.ns_to_time(p.stamp_ns), frame_id=o.global_frame_id)
        pose = m.PoseWithCovarianceStamped(
            header=header, pose=m.PoseWithCovariance(pose=cv.pose_msg(est.pose),
                                                     covariance=cv.covariance6(est.covariance)))
        self.last_pose_msg = pose
        out.amcl_pose.append(pose)
        self.last_map_odom = est.pose.compose(odom.inverse())
        if o.tf_broadcast:
            out.tf.append(self.map_odom_msg(p.stamp_ns))
        if est.updated:  # built only when someone listens (RosNode.publish)
            out.particle_cloud.append(lambda h=header: self.particle_cloud(h))
        out.health.append(m.String(data=self.health_json(est)))
        if self.on_estimate is not None:
            self.on_estimate(p.scan, est)
        return out

    def map_odom_msg(self, stamp_ns: int) -> m.TFMessage:
        stamp = stamp_ns + int(round(self.opt.transform_tolerance * 1e9))
        return m.TFMessage(transforms=[cv.transform_msg(
            self.opt.global_frame_id, self.opt.odom_frame_id, self.last_map_odom, stamp)])

    def particle_cloud(self, header: m.Header) -> m.ParticleCloud:
        """/particle_cloud of the current set (nav2: after every filter update)."""
        ps = self.loc.particles
        return cv.particle_cloud_msg(header, ps.poses, np.asarray(ps.weights))

    # -- health --------------------------------------------------------------------------
    def health_dict(self, est: Estimate | None) -> dict:
        """The compact health report (/amcl/health): the localizer's Health when it made one,
        else what the estimate tells, plus the node's input problems."""
        d: dict = {}
        if est is not None:
            d["stamp"] = est.stamp
            if est.health is not None:
                d.update(est.health.to_dict())
            else:
                d.update(status="ok" if est.converged else "uncertain",
                         reason="" if est.converged else "not converged",
                         ess=est.ess, cluster_weight=est.cluster_weight,
                         cov_xx=float(est.covariance[0, 0]), cov_yy=float(est.covariance[1, 1]),
                         cov_aa=float(est.covariance[2, 2]), assessed="estimate")
            d.update(pose={"x": est.pose.x, "y": est.pose.y, "yaw": est.pose.yaw},
                     converged=est.converged, updated=est.updated,
                     update_ms=est.timing_ms.get("total"))
        else:
            d.update(status="lost", reason="no estimate yet")
        d["scans_processed"] = self.n_processed
        d["scans_dropped"] = self.n_dropped
        d["input_issues"] = {k: {"count": v.count, "last": v.message}
                             for k, v in self.issues.items()}
        return _finite(d)

    def health_json(self, est: Estimate | None) -> str:
        from ..jsonutil import jsonable

        try:
            return json.dumps(_finite(jsonable(self.health_dict(est))), allow_nan=False)
        except (TypeError, ValueError) as e:  # evidence that is not JSON: say so, keep going
            return json.dumps({"status": "uncertain", "reason": f"health not reportable: {e}"})

    def diagnostics(self) -> m.DiagnosticArray:
        h = self.health_dict(self.last_estimate)
        now_ns = self.last_scan_ns or 0
        name = f"{self.opt.node_name}: localization"
        values = [m.KeyValue(key=k, value=_kv(v)) for k, v in h.items()
                  if k not in ("status", "reason", "input_issues", "pose")]
        if "pose" in h:
            values += [m.KeyValue(key=f"pose.{k}", value=_kv(v)) for k, v in h["pose"].items()]
        loc = m.DiagnosticStatus(level=LEVELS.get(h.get("status"), 1), name=name,
                                 message=h.get("status", "") + (f": {h['reason']}"
                                                                 if h.get("reason") else ""),
                                 hardware_id="mcl", values=values)
        iss = h["input_issues"]
        inp = m.DiagnosticStatus(
            level=1 if any(self.clock() - self.issues[k].last_log < self.opt.warn_period
                           for k in iss) else 0,
            name=f"{self.opt.node_name}: input", hardware_id="mcl",
            message="; ".join(f"{k} x{v['count']}" for k, v in iss.items()) or "ok",
            values=[m.KeyValue(key=k, value=f"{v['count']}: {v['last']}")
                    for k, v in iss.items()])
        return m.DiagnosticArray(header=m.Header(stamp=cv.ns_to_time(now_ns)),
                                 status=[loc, inp])

    def periodic(self, now: float) -> Outputs:
        out = Outputs()
        if now - self._last_diag >= self.opt.diagnostics_period:
            self._last_diag = now
            out.diagnostics.append(self.diagnostics())
        if (self.opt.saved_pose_filepath and self.opt.save_pose_rate > 0
                and self.last_pose_msg is not None
                and now - self._last_save >= 1.0 / self.opt.save_pose_rate):
            self._last_save = now
            self.save_pose()
        return out

    def save_pose(self) -> None:
        """nav2's saved pose file (``key: value`` lines), written atomically."""
        import os

        p = self.last_pose_msg
        if p is None or not self.opt.saved_pose_filepath:
            return
        path = self.opt.saved_pose_filepath
        q = p.pose.pose.orientation
        stamp = cv.ns_to_s(cv.time_to_ns(p.header.stamp))
        text = (f"timestamp: {stamp:.9f}\nframe_id: {p.header.frame_id}\n"
                f"x: {p.pose.pose.position.x:.6f}\ny: {p.pose.pose.position.y:.6f}\n"
                f"z: {p.pose.pose.position.z:.6f}\nyaw: {cv.yaw_of(q):.6f}\n")
        try:
            with open(path + ".tmp", "w") as fh:
                fh.write(text)
            os.replace(path + ".tmp", path)
        except OSError as e:
            self.warn("save_pose", f"cannot save the pose to {path}: {e.strerror or e}")


def load_saved_pose(path: str) -> tuple[Pose2D, str] | None:
    """The pose of nav2's saved pose file (None when there is none or it is unreadable)."""
    try:
        lines = open(path).read().splitlines()
    except OSError:
        return None
    vals: dict[str, str] = {}
    for line in lines:
        if not line.strip() or line.startswith("#") or ":" not in line:
            continue
        k, v = line.split(":", 1)
        vals[k.strip()] = v.strip()
    try:
        pose = Pose2D(float(vals.get("x", 0.0)), float(vals.get("y", 0.0)),
                      float(vals.get("yaw", 0.0)))
    except ValueError:
        return None
    return (pose, vals.get("frame_id", "map")) if pose.is_finite() else None


def _kv(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return json.dumps(v) if isinstance(v, (dict, list)) else str(v)


def _finite(d):
    """NaN / inf as None, so the report is strict JSON."""
    if isinstance(d, dict):
        return {k: _finite(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_finite(v) for v in d]
    if isinstance(d, float) and not math.isfinite(d):
        return None
    if isinstance(d, (np.floating, np.integer)):
        return _finite(d.item())
    return d
