"""Occupancy grid mapping with known poses: per-cell hit and miss counts along each beam
(cells traversed by the exact grid traversal). The classification is done by the caller
(hit ratio, as GMapping's occupancy threshold; log-odds is the same statistic with other
weights)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def count_beams(hits: np.ndarray, misses: np.ndarray, ox: float, oy: float, ends: np.ndarray,
                hit: np.ndarray, hit_margin: float = 0.0) -> None:
    """Add one scan to the counts (H, W) int32 in place.

    ox, oy: the laser position in grid cells; ends (M, 2): beam end points in cells; hit (M,):
    True where the end point is a return (its cell gets a hit), False for a free-space-only
    beam (its end cell gets a miss too). Every cell the segment traverses before the end cell
    gets a miss. Cells outside the grid are ignored.

    hit_margin (cells): a return's beam counts misses only in the cells it leaves at least
    this far before its end point (the cells around a noisy surface are not crossed out by
    the longer readings of the same surface); free-space-only beams count to their end.
    """
    h, w = hits.shape
    for k in range(ends.shape[0]):
        ex = ends[k, 0]
        ey = ends[k, 1]
        dx = ex - ox
        dy = ey - oy
        length = math.sqrt(dx * dx + dy * dy)
        stop = length - hit_margin if hit[k] else np.inf
        ix = int(math.floor(ox))
        iy = int(math.floor(oy))
        jx = int(math.floor(ex))
        jy = int(math.floor(ey))
        if length > 1e-12:
            dx /= length
            dy /= length
            if dx > 0.0:
                sx, tdx, tmx = 1, 1.0 / dx, (ix + 1.0 - ox) / dx
            elif dx < 0.0:
                sx, tdx, tmx = -1, -1.0 / dx, (ox - ix) / -dx
            else:
                sx, tdx, tmx = 0, np.inf, np.inf
            if dy > 0.0:
                sy, tdy, tmy = 1, 1.0 / dy, (iy + 1.0 - oy) / dy
            elif dy < 0.0:
                sy, tdy, tmy = -1, -1.0 / dy, (oy - iy) / -dy
            else:
                sy, tdy, tmy = 0, np.inf, np.inf
            n_steps = abs(jx - ix) + abs(jy - iy)
            for _ in range(n_steps):
                if ix == jx and iy == jy:
                    break
                if min(tmx, tmy) > stop:
                    break
                if 0 <= ix < w and 0 <= iy < h:
                    misses[iy, ix] += 1
                if tmx < tmy:
                    tmx += tdx
                    ix += sx
                else:
                    tmy += tdy
                    iy += sy
        if 0 <= jx < w and 0 <= jy < h:
            if hit[k]:
                hits[jy, jx] += 1
            else:
                misses[jy, jx] += 1
