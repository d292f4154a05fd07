"""ROS-free core data types.

Conventions (REP 103 / REP 105): metres, radians, right-handed frames, x forward, y left,
yaw counter-clockwise about +z. ``map`` is the fixed world frame, ``odom`` the drifting odometry
frame, ``base`` the robot body, ``laser`` the scanner frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import ScanError


def wrap_angle(a: float) -> float:
    """Wrap an angle in radians to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Pose2D:
    """A planar pose (x, y in metres, yaw in radians) of a child frame in a parent frame."""

    x: float
    y: float
    yaw: float

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw], dtype=np.float64)

    @staticmethod
    def from_array(a) -> Pose2D:
        return Pose2D(float(a[0]), float(a[1]), float(a[2]))

    def compose(self, other: Pose2D) -> Pose2D:
        """``self * other``: the pose ``other`` (expressed in this frame) in the parent frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            wrap_angle(self.yaw + other.yaw),
        )

    def inverse(self) -> Pose2D:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(-c * self.x - s * self.y, s * self.x - c * self.y, wrap_angle(-self.yaw))

    def relative_to(self, base: Pose2D) -> Pose2D:
        """``base^-1 * self``: this pose expressed in the frame ``base``."""
        return base.inverse().compose(self)

    def is_finite(self) -> bool:
        return math.isfinite(self.x) and math.isfinite(self.y) and math.isfinite(self.yaw)


@dataclass(frozen=True)
class LaserMount:
    """Pose of the laser frame in the base frame, projected to the plane.

    ``upside_down`` is True when the scanner's z axis points down (mounted inverted): its beam
    angles then turn clockwise as seen from above.
    """

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    upside_down: bool = False

    def as_pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, self.yaw)


@dataclass(frozen=True)
class Scan:
    """One planar laser scan, as sensor_msgs/LaserScan without ROS.

    ``ranges``: float32 array (n,), metres along each beam; NaN / inf / out-of-limits values are
    allowed and treated as invalid (+inf as "no return" per REP 117). Beam k has bearing
    ``angle_min + k * angle_increment`` in the laser frame. ``stamp`` in seconds (the header
    stamp). ``time_increment`` is the time between beams, ``scan_time`` between scans.
    """

    stamp: float
    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    time_increment: float = 0.0
    scan_time: float = 0.0
    angle_max: float | None = None

    def __post_init__(self) -> None:
        r = np.asarray(self.ranges)
        if r.ndim != 1:
            raise ScanError(f"scan ranges must be a 1-D array, got shape {r.shape}")
        if r.size == 0:
            raise ScanError("scan has no ranges (empty scan)")
        if not np.issubdtype(r.dtype, np.number):
            raise ScanError(f"scan ranges must be numeric, got dtype {r.dtype}")
        object.__setattr__(self, "ranges", np.ascontiguousarray(r, dtype=np.float32))
        for name in ("stamp", "angle_min", "angle_increment", "range_min", "range_max"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ScanError(f"scan {name} is not finite ({v})")
            object.__setattr__(self, name, v)
        if self.angle_increment == 0.0:
            raise ScanError("scan angle_increment is 0")
        if abs(self.angle_increment) * r.size > 2.0 * math.pi * 1.01 + abs(self.angle_increment):
            raise ScanError(
                f"scan angle_increment {self.angle_increment:.6g} rad x {r.size} beams spans "
                f"more than a full turn"
            )
        if self.angle_max is not None:
            expected = (float(self.angle_max) - self.angle_min) / self.angle_increment + 1.0
            # Drivers disagree whether angle_max is the last beam or one past it: allow +-1 beam.
            if not math.isfinite(expected) or abs(expected - r.size) > 1.5:
                raise ScanError(
                    f"scan has {r.size} ranges but angle_min/angle_max/angle_increment imply "
                    f"{expected:.1f} beams"
                )
        if self.range_min < 0.0 or self.range_max <= self.range_min:
            raise ScanError(
                f"scan range limits invalid: range_min={self.range_min}, range_max={self.range_max}"
            )

    @property
    def n_beams(self) -> int:
        return int(self.ranges.size)

    def bearings(self) -> np.ndarray:
        """Beam bearings in the laser frame (float64, radians)."""
        return self.angle_min + self.angle_increment * np.arange(self.n_beams, dtype=np.float64)

    def beam_times(self) -> np.ndarray:
        """Time of each beam relative to ``stamp`` (seconds), from ``time_increment``."""
        return self.time_increment * np.arange(self.n_beams, dtype=np.float64)


@dataclass(frozen=True)
class OdomSample:
    """Pose of the base in the odometry frame at time ``stamp`` (seconds)."""

    stamp: float
    pose: Pose2D


HEALTH_STATUSES = ("ok", "uncertain", "lost")


@dataclass(frozen=True)
class Health:
    """Is the pose right right now? The localizer's per-scan assessment (``Estimate.health``).

    ``status``: ``ok`` | ``uncertain`` | ``lost``; ``reason``: why it is not ``ok`` (empty when
    it is). The evidence: ``fit`` (how well the scan fits the map at the estimate, 0..1),
    ``ess`` (effective sample size), ``cluster_weight`` (the best cluster's share of the
    weight) and the best cluster's variances ``cov_xx``, ``cov_yy`` (m^2), ``cov_aa``
    (rad^2); ``details`` holds further evidence by name.

    ``skipped``: non-empty when the localizer refused this frame's input (e.g. an odometry
    jump no robot can make, |x| ~ 1e200): why; the estimate is then the previous one and the
    frame is not a processed scan. ``restored``: the particle set had become non-finite in
    this step and was restored from the last good estimate.
    """

    status: str
    reason: str = ""
    fit: float = math.nan
    ess: float = math.nan
    cluster_weight: float = math.nan
    cov_xx: float = math.nan
    cov_yy: float = math.nan
    cov_aa: float = math.nan
    details: dict = field(default_factory=dict)
    skipped: str = ""
    restored: bool = False

    def __post_init__(self) -> None:
        if self.status not in HEALTH_STATUSES:
            raise ValueError(f"health status must be one of {HEALTH_STATUSES}, got "
                             f"{self.status!r}")

    def to_dict(self) -> dict:
        return {"status": self.status, "reason": self.reason, "fit": self.fit,
                "ess": self.ess, "cluster_weight": self.cluster_weight, "cov_xx": self.cov_xx,
                "cov_yy": self.cov_yy, "cov_aa": self.cov_aa, "skipped": self.skipped,
                "restored": self.restored, **self.details}


@dataclass(frozen=True)
class Estimate:
    """What the localizer reports after each step (all in the map frame).

    ``pose``: weighted mean pose of the best cluster (circular mean for yaw).
    ``covariance``: 3x3 covariance of that cluster (x, y, yaw), m^2 / rad^2.
    ``mean_pose``/``mean_covariance``: the same over the whole particle set.
    ``converged``: the best cluster holds most of the weight and is compact.
    ``ess``: effective sample size 1 / sum(w^2) before resampling, ``n_particles`` the set size.
    ``updated``: whether this step ran the sensor update (False when gated by update_min_d/a).
    ``timing_ms``: wall time per stage of this step.
    ``health``: the per-scan health assessment (:class:`Health`); None where none was made.
    """

    stamp: float
    pose: Pose2D
    covariance: np.ndarray
    mean_pose: Pose2D
    mean_covariance: np.ndarray
    converged: bool
    ess: float
    n_particles: int
    updated: bool
    cluster_weight: float = 1.0
    n_clusters: int = 1
    timing_ms: dict = field(default_factory=dict)
    preprocess: dict = field(default_factory=dict)
    health: Health | None = None
