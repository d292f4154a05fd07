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
