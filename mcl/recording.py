"""The recording stream every reader yields (ROS-free): scans with odometry at their stamps.

Readers live in ``mcl.io`` (``mcl.io.open_recording``); this module only holds the types so the
filter, the simulator and the diagnosis can consume recordings without any I/O dependency.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

from .types import LaserMount, Pose2D, Scan


@dataclass(frozen=True)
class Frame:
    """One scan and the odometry pose of the base (odom frame) interpolated at its stamp.

    ``index`` counts scans yielded from 0. ``odom`` is None only for recordings without any
    odometry source.
    """

    index: int
    scan: Scan
    odom: Pose2D | None


@dataclass
class RecordingStats:
    """Counters a reader fills while it streams (reported in summary.json)."""

    scans_read: int = 0
    odom_read: int = 0
    skipped_non_monotonic: int = 0  # scans whose stamp is not after the previous scan's
    skipped_no_odom: int = 0  # scans outside the odometry's time span (beyond max_odom_gap)
    skipped_bad_scan: int = 0  # malformed LaserScan messages (e.g. angle_increment 0)
    unknown_records: int = 0  # CARMEN lines / bag messages of types we do not read
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items()}


class Recording:
    """Base class of readers. Subclasses set the attributes and implement ``frames``."""

    path: str = ""
    source: str = ""  # "ros1", "ros2-sqlite3", "ros2-mcap", "carmen"
    laser_mount: LaserMount = LaserMount()
    scan_topic: str = ""
    has_odometry: bool = True
    n_scans_hint: int | None = None  # scans the source declares (for progress bars)

    def __init__(self) -> None:
        self.stats = RecordingStats()

    def frames(self) -> Iterator[Frame]:
        raise NotImplementedError

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        pass


def compensate_latency(frames: Iterator[Frame], latency: float) -> Iterator[Frame]:
    """Re-interpolate each frame's odometry at ``stamp - latency``.

    ``latency`` (s) > 0 when a scan's header stamp is later than the moment it was measured
    (the sim-vs-real diagnosis's ``latency.delay_s``). The odometry is interpolated linearly
    (yaw by the shortest arc) between the odometry poses of the recent frames, so no look-ahead
    is needed for latency >= 0; for latency < 0 the frame is held back until the next one
    arrives. Frames before enough history exists keep the nearest odometry.
    """
    import math
    from collections import deque

    from .types import wrap_angle

    def interp(hist, t: float) -> Pose2D | None:
        if hist[0][0] >= t:
            return hist[0][1]
        for (t0, p0), (t1, p1) in zip(hist, list(hist)[1:]):
            if t0 <= t <= t1:
                a = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
                return Pose2D(p0.x + a * (p1.x - p0.x), p0.y + a * (p1.y - p0.y),
                              wrap_angle(p0.yaw + a * wrap_angle(p1.yaw - p0.yaw)))
        return hist[-1][1]

    if latency == 0.0:
        yield from frames
        return
    hist: deque = deque(maxlen=64)
    pending: deque = deque()
    for f in frames:
        if f.odom is None:
            yield f
            continue
        hist.append((f.scan.stamp, f.odom))
        pending.append(f)
        while pending:
            g = pending[0]
            t = g.scan.stamp - latency
            if t > hist[-1][0] and latency < 0.0:
                break  # needs odometry from a later frame
            pending.popleft()
            yield Frame(g.index, g.scan, interp(hist, t) if math.isfinite(t) else g.odom)
    for g in pending:
        yield Frame(g.index, g.scan, interp(hist, g.scan.stamp - latency))
