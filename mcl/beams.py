"""Beam selection: drop invalid beams first, then choose max_beams evenly among the valid ones.

nav2_amcl strides over the raw array before dropping invalid beams (60 of 723 beams can leave
~23 usable ones) and its beam model loops forever when a scan has fewer beams than max_beams;
here the stride is over valid beams only and never below 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .config import LaserConfig
from .types import LaserMount, Scan


@dataclass(frozen=True)
class BeamSet:
    """The beams one sensor update uses, in the base frame.

    ``indices`` (M,) into the scan; ``ranges`` (M,) metres (no-return beams at range_max for
    the beam model); ``bearings`` (M,) beam directions in the base frame (rad);
    ``endpoints`` (M, 2) beam end points in the base frame (m); ``laser_xy`` (2,) the laser
    position in the base frame; ``range_max`` the effective maximum range; ``n_valid`` beams
    that passed the validity test before subsampling.
    """

    indices: np.ndarray
    ranges: np.ndarray
    bearings: np.ndarray
    endpoints: np.ndarray
    laser_xy: np.ndarray
    range_min: float
    range_max: float
    n_valid: int
    n_total: int

    @property
    def size(self) -> int:
        return int(self.indices.size)


def effective_limits(scan: Scan, laser: LaserConfig) -> tuple[float, float]:
    """nav2: laser_min_range / laser_max_range override the scan's limits when > 0."""
    rmin = laser.laser_min_range if laser.laser_min_range > 0 else scan.range_min
    rmax = laser.laser_max_range if laser.laser_max_range > 0 else scan.range_max
    rmin = max(rmin, scan.range_min)
    rmax = min(rmax, scan.range_max)
    return float(rmin), float(max(rmax, rmin + 1e-6))


def base_bearings(scan: Scan, mount: LaserMount) -> np.ndarray:
    """Beam directions of all beams of ``scan`` in the base frame."""
    a = scan.bearings()
    return mount.yaw - a if mount.upside_down else mount.yaw + a


def select_beams(scan: Scan, ranges: np.ndarray, mount: LaserMount, laser: LaserConfig,
                 keep_no_return: bool = False) -> BeamSet:
    """Choose the beams for one update from ``ranges`` (the scan's ranges, possibly corrected
    by a preprocessing stage).

    Valid: finite, >= range_min, < range_max. With ``keep_no_return`` (beam model) +inf and
    readings >= range_max count as valid no-return beams at range_max (REP 117: +inf means
    nothing within range). NaN and -inf are always invalid.
    """
    r = np.asarray(ranges, dtype=np.float64)
    rmin, rmax = effective_limits(scan, laser)
    valid = (r >= rmin) & (r < rmax)  # finite limits: NaN and +-inf fail one of the two
    if keep_no_return:
        no_return = (r >= rmax) & ~np.isnan(r)
        valid |= no_return
        r = np.where(no_return, rmax, r)
    idx = np.flatnonzero(valid)
    n_valid = int(idx.size)
    m = laser.max_beams
    if n_valid > m:
        idx = idx[_even_pick(n_valid, m)]
    a = scan.angle_min + scan.angle_increment * idx.astype(np.float64)
    bearings = mount.yaw - a if mount.upside_down else mount.yaw + a  # base_bearings()[idx]
    rr = r[idx]
    lx, ly = mount.x, mount.y
    ends = np.empty((idx.size, 2), dtype=np.float64)
    ends[:, 0] = lx + rr * np.cos(bearings)
    ends[:, 1] = ly + rr * np.sin(bearings)
    return BeamSet(idx, rr, bearings, ends, np.array([lx, ly]), rmin, rmax, n_valid,
                   scan.n_beams)


@lru_cache(maxsize=64)
def _even_pick(n_valid: int, m: int) -> np.ndarray:
    """m indices spread evenly over 0..n_valid-1 (fewer where rounding repeats one), as a
    read-only array: the same few (n_valid, m) pairs recur scan after scan."""
    pick = np.unique(np.round(np.linspace(0.0, n_valid - 1, m)).astype(np.int64))
    pick.flags.writeable = False
    return pick


def beam_stride_info(n_total: int, n_valid: int, m: int) -> str:
    """Human-readable note when a scan has fewer valid beams than requested."""
    if n_valid >= m:
        return ""
    return f"only {n_valid} of {n_total} beams valid (max_beams {m})"


__all__ = ["BeamSet", "select_beams", "base_bearings", "effective_limits"]
