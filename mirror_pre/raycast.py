"""Ray casting in the scoring grid: does a beam pass through mapped structure where a mirror
is supposed to be? A return from behind a wall the map has on the mirror's line cannot have
been reached in a straight line: it is a mirror image (or the map is wrong there). The
verification uses it to accept a reflection that fits better than the points as measured
even when those fit the map too (an image that lands on mapped structure behind the mirror,
see verification.judge_candidates); a line through a doorway or between furniture has no
mapped structure on it where the beams pass.

The grid is the one a scoring object carries (stage_inputs.score_grid: ``index`` (H, W) into
``lut``), as the ray kernels take it: :class:`GridCells` (index, lut, origin, resolution;
occupied cells are those whose score reaches ``occupied``, the table's highest: distance 0 to
an obstacle in a likelihood field, :func:`occupied_level`), made from a bundles.MapGrid by
:func:`grid_cells` once per kernel call (a tuple: the arrays are not reference-counted per
ray, as a structref's fields would be).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

#: the scoring grid for the ray casts: index (H, W) into lut, origin (x, y, yaw) of cell (0,
#: 0), resolution (m; 0: no grid, nothing is blocked), the score of an occupied cell
GridCells = namedtuple("GridCells", ["index", "lut", "origin", "resolution", "occupied"])


def occupied_level(lut: np.ndarray) -> float:
    """The score of an occupied cell: the highest of the table but its last entry (the score
    off the map); +inf (nothing is occupied) for a table of one entry."""
    lut = np.asarray(lut, dtype=np.float64)
    if lut.size < 2:
        return math.inf
    top = float(np.max(lut[:-1]))
    return top if math.isfinite(top) else math.inf


@njit(cache=True, inline="always")
def grid_cells(grid):
    """The GridCells of a bundles.MapGrid."""
    return GridCells(grid.index, grid.lut, grid.origin, grid.resolution, grid.occupied)


@njit(cache=True)
def ray_blocked(ax: float, ay: float, bx: float, by: float, grid) -> bool:
    """True when the segment a -> b (map frame, metres) enters an occupied cell of ``grid``
    (GridCells: score >= grid.occupied): every cell the segment passes through is
    visited once (Amanatides & Woo's traversal, the cell of a as in stage_inputs.grid_scores),
    cells off the map are free. False for non-finite input or a grid of resolution 0."""
    index = grid.index
    lut = grid.lut
    origin = grid.origin
    res = grid.resolution
    occ = grid.occupied
    if not (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(bx)
            and math.isfinite(by) and res > 0.0):
        return False
    h, w = index.shape
    nl = lut.shape[0]
    c = math.cos(origin[2])
    s = math.sin(origin[2])
    gax = (c * (ax - origin[0]) + s * (ay - origin[1])) / res
    gay = (-s * (ax - origin[0]) + c * (ay - origin[1])) / res
    gbx = (c * (bx - origin[0]) + s * (by - origin[1])) / res
    gby = (-s * (bx - origin[0]) + c * (by - origin[1])) / res
    # clip the segment to the map (Liang-Barsky): nothing is occupied off it
    t0 = 0.0
    t1 = 1.0
    dx = gbx - gax
    dy = gby - gay
    for e in range(4):
        if e == 0:
            p, q = -dx, gax
        elif e == 1:
            p, q = dx, w - gax
        elif e == 2:
            p, q = -dy, gay
        else:
            p, q = dy, h - gay
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            t = q / p
            if p < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
    if t0 > t1:
        return False
    sx = gax + t0 * dx
    sy = gay + t0 * dy
    ex = gax + t1 * dx
    ey = gay + t1 * dy
    ix = min(max(int(math.floor(sx)), 0), w - 1)
    iy = min(max(int(math.floor(sy)), 0), h - 1)
    jx = min(max(int(math.floor(ex)), 0), w - 1)
    jy = min(max(int(math.floor(ey)), 0), h - 1)
    stepx = 1 if dx > 0.0 else -1
    stepy = 1 if dy > 0.0 else -1
    inf = math.inf
    tdx = abs(1.0 / dx) if dx != 0.0 else inf
    tdy = abs(1.0 / dy) if dy != 0.0 else inf
    if dx > 0.0:
        tmx = (ix + 1.0 - sx) * tdx
    elif dx < 0.0:
        tmx = (sx - ix) * tdx
    else:
        tmx = inf
    if dy > 0.0:
        tmy = (iy + 1.0 - sy) * tdy
    elif dy < 0.0:
        tmy = (sy - iy) * tdy
    else:
        tmy = inf
    steps = abs(jx - ix) + abs(jy - iy)
    for _ in range(steps + 1):
        q = index[iy, ix]
        if 0 <= q < nl and lut[q] >= occ:
            return True
        if ix == jx and iy == jy:
            break
        if tmx < tmy:
            tmx += tdx
            ix += stepx
        else:
            tmy += tdy
            iy += stepy
        if ix < 0 or iy < 0 or ix >= w or iy >= h:
            break
    return False


@njit(cache=True)
def band_blocked(pose: np.ndarray, beam, t: float, band: float, grid) -> bool:
    """Whether the ray ``beam`` = (lx, ly, ux, uy), from the sensor (lx, ly) along (ux, uy)
    (robot frame, pose the robot in the map), meets mapped structure of ``grid``
    (GridCells) within ``band`` of range ``t``: the stretch t - band .. t + band
    (clipped at the sensor) enters an occupied cell."""
    lx, ly, ux, uy = beam
    t0 = max(t - band, 0.0)
    t1 = t + band
    if not (t1 > t0):
        return False
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    x0 = lx + t0 * ux
    y0 = ly + t0 * uy
    x1 = lx + t1 * ux
    y1 = ly + t1 * uy
    return ray_blocked(pose[0] + c * x0 - s * y0, pose[1] + s * x0 + c * y0,
                       pose[0] + c * x1 - s * y1, pose[1] + s * x1 + c * y1, grid)
