"""Occupancy grid maps from known poses (Probabilistic Robotics ch. 9; GMapping's counting
model).

Every beam counts a miss in each cell it crosses before its end point and a hit in the cell of
its return; beams with no return (or beyond ``max_range``) count misses up to ``free_cutoff``.
A cell is occupied when hits / (hits + misses) > ``occupied_ratio`` (GMapping's occ_thresh
0.25: a wall cell also crossed at grazing incidence by other beams stays a wall), free when it
was seen otherwise, unknown when no beam reached it. Written as a trinary map_server map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, TrajectoryError
from .kernels.mapping import count_beams
from .maps import FREE, OCCUPIED, UNKNOWN, OccupancyMap


@dataclass(frozen=True)
class MappingConfig:
    resolution: float = 0.05
    max_range: float = 30.0  # returns farther than this are treated as no return
    free_cutoff: float = 8.0  # no-return beams clear free space up to this range
    occupied_ratio: float = 0.25  # hits / visits above which a cell is occupied
    # metres before a return in which its beam counts no misses (0: up to the return's cell)
    hit_margin: float = 0.2
    min_visits: int = 1  # cells seen fewer times stay unknown
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    margin: float = 1.0  # metres of unknown border around what was seen

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ConfigError(f"--resolution must be > 0, got {self.resolution}")
        if not 0.0 < self.occupied_ratio < 1.0:
            raise ConfigError(f"occupied_ratio must be in (0, 1), got {self.occupied_ratio}")
        if self.min_visits < 1:
            raise ConfigError("min_visits must be >= 1")
        if not (math.isfinite(self.hit_margin) and self.hit_margin >= 0):
            raise ConfigError(f"hit_margin must be >= 0, got {self.hit_margin}")
        if self.max_range <= 0 or self.free_cutoff < 0:
            raise ConfigError("max_range must be > 0 and free_cutoff >= 0")


def _endpoints(ranges: np.ndarray, bearings: np.ndarray, laser_xy: np.ndarray, pose: np.ndarray,
               range_min: float, range_max: float, cfg: MappingConfig
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(laser position (2,), end points (k, 2), hit flags (k,)) in the map frame."""
    r = np.asarray(ranges, dtype=np.float64)
    valid_hit = np.isfinite(r) & (r >= range_min) & (r < min(range_max, cfg.max_range))
    no_return = ~np.isnan(r) & ~valid_hit & ((r >= range_max) | (r >= cfg.max_range))
    use = valid_hit | (no_return & (cfg.free_cutoff > 0))
    rr = np.where(valid_hit, r, cfg.free_cutoff)[use]
    b = bearings[use]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    lx = pose[0] + c * laser_xy[0] - s * laser_xy[1]
    ly = pose[1] + s * laser_xy[0] + c * laser_xy[1]
    ends = np.column_stack([lx + rr * np.cos(pose[2] + b), ly + rr * np.sin(pose[2] + b)])
    return np.array([lx, ly]), ends, valid_hit[use]


class GridMapper:
    """Accumulates scans at known poses into hit/miss counts on a grid covering ``bounds``
    (xmin, xmax, ymin, ymax) in the map frame."""

    def __init__(self, bounds: tuple[float, float, float, float], cfg: MappingConfig) -> None:
        self.cfg = cfg
        xmin, xmax, ymin, ymax = bounds
        res = cfg.resolution
        xmin, ymin = xmin - cfg.margin, ymin - cfg.margin
        w = int(math.ceil((xmax + cfg.margin - xmin) / res))
        h = int(math.ceil((ymax + cfg.margin - ymin) / res))
        if w * h > 400_000_000:
            raise ConfigError(f"map of {w} x {h} cells is too large; raise --resolution")
        self.origin = (math.floor(xmin / res) * res, math.floor(ymin / res) * res)
        self.hits = np.zeros((h, w), dtype=np.int32)
        self.misses = np.zeros((h, w), dtype=np.int32)
        self.n_scans = 0

    def add(self, ranges: np.ndarray, bearings: np.ndarray, laser_xy: np.ndarray,
            pose: np.ndarray, range_min: float, range_max: float) -> None:
        """Integrate one scan: ranges (n,), beam bearings in the base frame (n,), the laser
        position in the base frame (2,), the base pose in the map frame (3,)."""
        origin, ends, hit = _endpoints(ranges, bearings, laser_xy, pose, range_min, range_max,
                                       self.cfg)
        inv = 1.0 / self.cfg.resolution
        o = (origin - self.origin) * inv
        e = np.ascontiguousarray((ends - self.origin) * inv)
        count_beams(self.hits, self.misses, float(o[0]), float(o[1]), e, hit.astype(np.bool_),
                    self.cfg.hit_margin * inv)
        self.n_scans += 1

    def to_map(self, source: str = "") -> OccupancyMap:
        visits = self.hits + self.misses
        seen = visits >= self.cfg.min_visits
        occ = seen & (self.hits > self.cfg.occupied_ratio * visits)
        data = np.full(self.hits.shape, UNKNOWN, dtype=np.int8)
        data[seen] = FREE
        data[occ] = OCCUPIED
        return OccupancyMap(data, self.cfg.resolution, (self.origin[0], self.origin[1], 0.0),
                            self.cfg.occupied_thresh, self.cfg.free_thresh, source=source)


def scan_bounds(ranges: np.ndarray, bearings: np.ndarray, laser_xy: np.ndarray,
                pose: np.ndarray, range_min: float, range_max: float, cfg: MappingConfig
                ) -> tuple[float, float, float, float]:
    origin, ends, _ = _endpoints(ranges, bearings, laser_xy, pose, range_min, range_max, cfg)
    pts = np.vstack([origin[None, :], ends])
    return (float(pts[:, 0].min()), float(pts[:, 0].max()), float(pts[:, 1].min()),
            float(pts[:, 1].max()))


def nearest_indices(scan_stamps: np.ndarray, pose_stamps: np.ndarray, max_dt: float
                    ) -> np.ndarray:
    """Index into the sorted ``pose_stamps`` of the nearest pose for every scan stamp, -1 where
    none lies within max_dt."""
    scan_stamps = np.atleast_1d(np.asarray(scan_stamps, dtype=np.float64))
    pose_stamps = np.asarray(pose_stamps, dtype=np.float64)
    if len(pose_stamps) == 0 or len(scan_stamps) == 0:
        return np.full(len(scan_stamps), -1, dtype=np.int64)
    if len(pose_stamps) == 1:
        best = np.zeros(len(scan_stamps), dtype=np.int64)
    else:
        j = np.clip(np.searchsorted(pose_stamps, scan_stamps), 1, len(pose_stamps) - 1)
        left = np.abs(scan_stamps - pose_stamps[j - 1]) <= np.abs(pose_stamps[j] - scan_stamps)
        best = np.where(left, j - 1, j)
    ok = np.abs(pose_stamps[best] - scan_stamps) <= max_dt
    return np.where(ok, best, -1)


def match_poses(scan_stamps: np.ndarray, pose_stamps: np.ndarray, max_dt: float,
                what: str = "poses") -> np.ndarray:
    """nearest_indices, with a TrajectoryError when nothing matches."""
    scan_stamps = np.asarray(scan_stamps, dtype=np.float64)
    pose_stamps = np.asarray(pose_stamps, dtype=np.float64)
    if len(pose_stamps) == 0 or len(scan_stamps) == 0:
        raise TrajectoryError(f"{what}: nothing to match ({len(pose_stamps)} poses, "
                              f"{len(scan_stamps)} scans)")
    idx = nearest_indices(scan_stamps, pose_stamps, max_dt)
    if not (idx >= 0).any():
        raise TrajectoryError(
            f"{what} do not match the recording: no pose within {max_dt} s of any scan "
            f"(scans {scan_stamps.min():.3f}..{scan_stamps.max():.3f}, poses "
            f"{pose_stamps.min():.3f}..{pose_stamps.max():.3f})")
    return idx
