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
from .kernels.edt import (
    capped_distance_index,
    distance_transform,
    lut_gather,
    nav2_wavefront_index,
)
from .maps import OccupancyMap

# What the per-cell table holds, by how beams are combined.
TERM_LOG = "log"  # log pz      (tempered log-sum, likelihood_field_prob)
TERM_CUBE = "cube"  # pz^3     (nav2's ad-hoc 1 + sum pz^3)


class LikelihoodField:
    """Distance field and per-cell terms of an OccupancyMap.

    The exact EDT (or, with ``field_grid: nav2``, nav2_amcl's wavefront field on nav2's cell
    placement, see :attr:`grid_frame`) is computed once as squared cell distances, capped and
    stored as an int32 index into per-distance lookup tables (a cell's squared distance is an
    integer, so a term for every cell is one gather from a table of cap^2 + 2 entries).

    ``dist_m``: float32 (H, W) capped distance (metres) from each cell centre to the nearest
    occupied cell centre. ``blocked``: uint8 (H, W) cells that stop a ray (occupied, plus unknown
    when unknown space is penalized). ``skip_cells``: float32 (H, W) distance (cells) to the
    nearest blocked cell, capped, for the ray caster's leaps. Both are built on first use.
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
        # nav2_amcl's grid: cells centred half a cell off map_server's, its wavefront field
        self.nav2_grid = laser.field_grid == "nav2"
        if self.nav2_grid:
            self._index, cap_sq = nav2_wavefront_index(np.ascontiguousarray(occ), float(res),
                                                       self.max_dist)
        elif occ.any():
            self._index, cap_sq = capped_distance_index(occ, cap_cells)
        else:
            cap_sq = int(math.floor(cap_cells * cap_cells))
            self._index = np.full(occ.shape, cap_sq + 1, dtype=np.int32)
        d = np.sqrt(np.arange(cap_sq + 2, dtype=np.float64)) * res
        d[-1] = self.max_dist
        self._d_lut = np.minimum(d, self.max_dist)
        blocked = occ | omap.unknown if self.penalize_unknown else occ
        self.blocked = blocked.astype(np.uint8)
        self._dist_m: np.ndarray | None = None
        self._skip: np.ndarray | None = None
        self._tables: dict[tuple[str, float], tuple[np.ndarray, np.ndarray, float]] = {}
        self._scorer: GridScore | None = None

    @property
    def grid_frame(self) -> tuple[float, float, float, float]:
        """(origin x, origin y, origin yaw, 1 / resolution): how the likelihood-field kernel
        puts a map-frame point into a cell (``OccupancyMap.world_to_grid``, then floor)."""
        ox, oy, oyaw = self.map.origin
        res = float(self.map.resolution)
        if self.nav2_grid:  # nav2 (MAP_GXWX): cell i spans [i - 1/2, i + 1/2) resolutions
            c, s = math.cos(oyaw), math.sin(oyaw)
            ox, oy = ox - 0.5 * res * (c - s), oy - 0.5 * res * (s + c)
        return (float(ox), float(oy), float(oyaw), 1.0 / res)

    @property
    def dist_m(self) -> np.ndarray:
        if self._dist_m is None:
            self._dist_m = lut_gather(self._index, self._d_lut.astype(np.float32))
        return self._dist_m

    @property
    def skip_cells(self) -> np.ndarray:
        if self._skip is None:
            res = self.map.resolution
            if self.penalize_unknown and self.map.unknown.any():
                d = distance_transform(self.blocked.astype(bool))
                self._skip = np.minimum(d, self.max_dist / res).astype(np.float32)
            else:
                self._skip = lut_gather(self._index, (self._d_lut / res).astype(np.float32))
        return self._skip

    def pz(self, d_m: np.ndarray | float, range_max: float) -> np.ndarray:
        d = np.minimum(np.asarray(d_m, dtype=np.float64), self.max_dist)
        return self.z_hit * np.exp(-d * d / (2.0 * self.sigma_hit ** 2)) + self.z_rand / range_max

    def table(self, kind: str, range_max: float) -> tuple[np.ndarray, float]:
        """(per-cell term float32 (H, W), term for off-map end points) for ``kind`` in
        {"log", "cube"}; cached per range_max (z_rand / range_max enters every cell). The
        array is the interior (a view) of :meth:`padded`."""
        self.padded(kind, range_max)
        return self._tables[(kind, float(range_max))][1:]

    def padded(self, kind: str, range_max: float) -> tuple[np.ndarray, float]:
        """(per-cell term float32 (H + 2, W + 2) with a one-cell border holding the off-map
        term, that term): what the likelihood-field kernel reads. Cached per range_max."""
        key = (kind, float(range_max))
        hit = self._tables.get(key)
        if hit is not None:
            return hit[0], hit[2]
        if len(self._tables) > 4:  # a recording with varying range_max: keep memory bounded
            self._tables.clear()
        p_lut = self.pz(self._d_lut, range_max)
        p_off = float(self.pz(self.max_dist, range_max))
        if kind == TERM_LOG:
            lut, off = np.log(p_lut), math.log(p_off)
        elif kind == TERM_CUBE:
            lut, off = p_lut ** 3, p_off ** 3
        else:
            raise ValueError(kind)
        h, w = self._index.shape
        padded = np.full((h + 2, w + 2), np.float32(off), dtype=np.float32)
        t = padded[1:-1, 1:-1]
        t[...] = lut_gather(self._index, lut.astype(np.float32))
        if self.penalize_unknown:
            t[self.map.unknown] = off
        self._tables[key] = (padded, t, float(off))
        return padded, float(off)

    def distance_at(self, xy_map: np.ndarray) -> np.ndarray:
        """Capped obstacle distance (m) at map-frame points (K, 2); off-map points get the cap
        (and unknown cells too when unknown space is penalized)."""
        g = self.map.world_to_grid(np.asarray(xy_map, dtype=np.float64).reshape(-1, 2))
        if self.nav2_grid:
            g = g + 0.5
        finite = np.isfinite(g).all(axis=1)
        g = np.where(finite[:, None], g, -1.0)  # NaN / inf points count as off the map
        g = np.clip(g, -1.0, float(max(self.map.width, self.map.height)))  # no int overflow
        ix = np.floor(g[:, 0]).astype(np.int64)
        iy = np.floor(g[:, 1]).astype(np.int64)
        ok = finite & (ix >= 0) & (iy >= 0) & (ix < self.map.width) & (iy < self.map.height)
        out = np.full(len(g), self.max_dist, dtype=np.float64)
        out[ok] = self._d_lut.astype(np.float32)[self._index[iy[ok], ix[ok]]]
        if self.penalize_unknown:
            unk = np.zeros(len(g), dtype=bool)
            unk[ok] = self.map.unknown[iy[ok], ix[ok]]
            out[unk] = self.max_dist
        return out

    @property
    def score_points(self) -> GridScore:
        """The scoring function handed to preprocessing stages (mirror verification):
        ``field.score_points(xy_map)`` -> per-point match in [0, 1], exp(-d^2 / (2
        sigma_hit^2)), 1 on an obstacle. A :class:`GridScore` (built once): callable as
        before, and carrying the per-cell lookup so a stage can score inside its own kernels."""
        if self._scorer is None:
            self._scorer = GridScore(self)
        return self._scorer

    def _score_points(self, xy_map: np.ndarray) -> np.ndarray:
        d = self.distance_at(xy_map)
        return np.exp(-d * d / (2.0 * self.sigma_hit ** 2))


class GridScore:
    """``LikelihoodField.score_points``: a callable, map-frame points (K, 2) -> float64 (K,)
    match exp(-d^2 / (2 sigma_hit^2)) with d as in ``LikelihoodField.distance_at``, that also
    exposes the grid it reads, so that a preprocessing stage (duck-typed, no import of mcl)
    can do the same lookup inside its own compiled code:

    * ``grid_index``: int32 (H, W), per cell an index into ``grid_lut``;
    * ``grid_lut``: float64 (L,), the score per index; the last entry is the score of a point
      off the map (unknown cells, when unknown space is penalized, point at it too);
    * ``origin``: (x, y, yaw) of the map (``OccupancyMap.origin``), ``resolution``: m / cell.

    A point (x, y) lies in cell (floor(gx), floor(gy)), gx = (cos(yaw) dx + sin(yaw) dy) /
    resolution, gy = (-sin(yaw) dx + cos(yaw) dy) / resolution, (dx, dy) = (x, y) - origin
    (``OccupancyMap.world_to_grid``); its score is ``grid_lut[grid_index[iy, ix]]`` on the
    map, ``grid_lut[-1]`` off it or when not finite: the same numbers as calling it."""

    def __init__(self, field: LikelihoodField) -> None:
        self._field = field
        omap = field.map
        two_s2 = 2.0 * field.sigma_hit ** 2
        d = field._d_lut.astype(np.float32).astype(np.float64)  # as distance_at reads it
        off = math.exp(-field.max_dist * field.max_dist / two_s2)
        self.grid_lut = np.append(np.exp(-d * d / two_s2), off).astype(np.float64)
        index = field._index
        if field.penalize_unknown and omap.unknown.any():
            index = index.copy()
            index[omap.unknown] = self.grid_lut.size - 1
        self.grid_index = np.ascontiguousarray(index, dtype=np.int32)
        ox, oy, oyaw, _ = field.grid_frame  # map_server's origin (nav2's when field_grid: nav2)
        self.origin = (ox, oy, oyaw)
        self.resolution = float(omap.resolution)

    def __call__(self, xy_map: np.ndarray) -> np.ndarray:
        return self._field._score_points(xy_map)
