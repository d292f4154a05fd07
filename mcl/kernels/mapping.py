"""Occupancy grid mapping with known poses: log-odds inverse sensor model along each beam
(Probabilistic Robotics Table 9.1 / 9.2), cells traversed by the exact grid traversal."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def integrate_beams(logodds: np.ndarray, ox: float, oy: float, ends: np.ndarray,
                    hit: np.ndarray, l_free: float, l_occ: float, l_min: float,
                    l_max: float) -> None:
    """Add one scan to ``logodds`` (H, W) float32 in place.

    ox, oy: the laser position in grid cells; ends (M, 2): beam end points in cells; hit (M,):
    True where the end point is a return (cell gets l_occ), False for a free-space-only beam
    (max range, cut off). Every cell the segment traverses before the end cell gets l_free.
    Cells outside the grid are ignored.
    """
    h, w = logodds.shape
    for k in range(ends.shape[0]):
        ex = ends[k, 0]
        ey = ends[k, 1]
        dx = ex - ox
        dy = ey - oy
        length = math.sqrt(dx * dx + dy * dy)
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
                if 0 <= ix < w and 0 <= iy < h:
                    v = logodds[iy, ix] + l_free
                    logodds[iy, ix] = v if v > l_min else l_min
                if tmx < tmy:
                    tmx += tdx
                    ix += sx
                else:
                    tmy += tdy
                    iy += sy
        if hit[k] and 0 <= jx < w and 0 <= jy < h:
            v = logodds[jy, jx] + l_occ
            logodds[jy, jx] = v if v < l_max else l_max
        elif not hit[k] and 0 <= jx < w and 0 <= jy < h:
            v = logodds[jy, jx] + l_free
            logodds[jy, jx] = v if v > l_min else l_min
