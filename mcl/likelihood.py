"""Likelihood field: distance to the nearest obstacle per cell, and the per-cell sensor term
precomputed as float32 so the hot loop does one gather per beam.

Per beam (nav2_amcl, Probabilistic Robotics Table 6.3), with d the distance of the beam's end
point to the nearest occupied cell, capped at laser_likelihood_max_dist (off-map: the cap):

    pz(d) = z_hit * exp(-d^2 / (2 sigma_hit^2)) + z_rand / range_max
"""

from __future__ import annotations

import math

import numpy as np

from .config import LaserConfig
from .kernels.edt import distance_transform
from .maps import OccupancyMap

# What the per-cell table holds, by how beams are combined.
TERM_LOG = "log"  # log pz      (tempered log-sum, likelihood_field_prob)
TERM_CUBE = "cube"  # pz^3     (nav2's ad-hoc 1 + sum pz^3)


class LikelihoodField:
    """Distance field and per-cell terms of an OccupancyMap.

    ``dist_m``: float32 (H, W) capped distance (metres) from each cell centre to the nearest
    occupied cell centre. ``blocked``: uint8 (H, W) cells that stop a ray (occupied, plus unknown
    when unknown space is penalized). ``skip_cells``: float32 (H, W) distance (cells) to the
    nearest blocked cell, capped, for the ray caster's leaps.
    """

    def __init__(self, omap: OccupancyMap, laser: LaserConfig | None = None) -> None:
        laser = laser or LaserConfig()
        self.map = omap
        self.max_dist = float(laser.laser_likelihood_max_dist)
        self.z_hit = float(laser.z_hit)
        self.z_rand = float(laser.z_rand)
        self.sigma_hit = float(laser.sigma_hit)
        self.penalize_unknown = laser.unknown_space == "penalized"
        occ = omap.occupied
        res = omap.resolution
        cap_cells = self.max_dist / res
        if occ.any():
            d = distance_transform(occ)
        else:
            d = np.full(occ.shape, np.inf)
        np.minimum(d, cap_cells, out=d)
        self.dist_m = (d * res).astype(np.float32)
        blocked = occ | omap.unknown if self.penalize_unknown else occ
        if self.penalize_unknown and omap.unknown.any():
            d = distance_transform(blocked)
            np.minimum(d, cap_cells, out=d)
        self.blocked = blocked.astype(np.uint8)
        self.skip_cells = d.astype(np.float32)
        self._tables: dict[tuple[str, float], tuple[np.ndarray, float]] = {}

    def pz(self, d_m: np.ndarray | float, range_max: float) -> np.ndarray:
        d = np.minimum(np.asarray(d_m, dtype=np.float64), self.max_dist)
        return self.z_hit * np.exp(-d * d / (2.0 * self.sigma_hit ** 2)) + self.z_rand / range_max

    def table(self, kind: str, range_max: float) -> tuple[np.ndarray, float]:
        """(per-cell term float32 (H, W), term for off-map end points) for ``kind`` in
        {"log", "cube"}; cached per range_max (z_rand / range_max enters every cell)."""
        key = (kind, float(range_max))
        hit = self._tables.get(key)
        if hit is not None:
            return hit
        if len(self._tables) > 4:  # a recording with varying range_max: keep memory bounded
            self._tables.clear()
        p = self.pz(self.dist_m, range_max)
        p_off = float(self.pz(self.max_dist, range_max))
        if self.penalize_unknown:
            p[self.map.unknown] = p_off
        if kind == TERM_LOG:
            t, off = np.log(p), math.log(p_off)
        elif kind == TERM_CUBE:
            t, off = p * p * p, p_off ** 3
        else:
            raise ValueError(kind)
        out = (np.ascontiguousarray(t, dtype=np.float32), float(off))
        self._tables[key] = out
        return out

    def distance_at(self, xy_map: np.ndarray) -> np.ndarray:
        """Capped obstacle distance (m) at map-frame points (K, 2); off-map points get the cap
        (and unknown cells too when unknown space is penalized)."""
        g = self.map.world_to_grid(np.asarray(xy_map, dtype=np.float64).reshape(-1, 2))
        ix = np.floor(g[:, 0]).astype(np.int64)
        iy = np.floor(g[:, 1]).astype(np.int64)
        ok = (ix >= 0) & (iy >= 0) & (ix < self.map.width) & (iy < self.map.height)
        out = np.full(len(g), self.max_dist, dtype=np.float64)
        out[ok] = self.dist_m[iy[ok], ix[ok]]
        if self.penalize_unknown:
            unk = np.zeros(len(g), dtype=bool)
            unk[ok] = self.map.unknown[iy[ok], ix[ok]]
            out[unk] = self.max_dist
        return out

    def score_points(self, xy_map: np.ndarray) -> np.ndarray:
        """Per-point match in [0, 1]: exp(-d^2 / (2 sigma_hit^2)), 1 on an obstacle. This is
        the scoring function handed to preprocessing stages (mirror verification)."""
        d = self.distance_at(xy_map)
        return np.exp(-d * d / (2.0 * self.sigma_hit ** 2))
