"""Mirrors in occupancy maps (method step 6, mapping): the phantom structure a lidar sees behind
a mirror does not belong in the map, and the mirror itself is an obstacle.

Two ways in:

* while mapping (``mcl map build ... --mirrors mirrors.json``): :class:`MirrorFold` shortens
  every beam that crosses a mirror to the mirror surface before the scan is integrated, so the
  phantom room is never mapped and the mirror gets the hits (:func:`add_scan` does it on a
  :class:`mcl.mapping.GridMapper`);
* on an existing map (``mcl map clean MAP.yaml --mirrors mirrors.json --out CLEAN.yaml``):
  :func:`clean_map`. A map file does not say what was seen through a mirror, so the phantom is
  recognised by what makes it one: it lies behind the mirror, in view through it from the free
  space in front, and it is the mirror image of real structure in front. Occupied cells there
  whose reflection across the mirror line is occupied (within ``match_cells``) become unknown,
  as do free cells there whose reflection is free (``clear_free``); structure behind the
  mirror that is not a reflection (a real room behind the wall) stays. Then the mirror segment
  is drawn occupied.

The mirrors come from a mirrors.json as ``mcl localize`` writes it (``confirmed`` ones only,
unless ``all_tracks``) or from anything :func:`mirror_pre.load_mirrors` reads (a simulator's
truth.json). The phantom side of a mirror: its ``alpha`` normal points away from where the
robot saw it (the stage keeps the orientation of the first sighting); for mirrors without a
stored line the side with fewer free cells within 1 m, or both sides when that is unclear.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit

from .errors import MapError
from .maps import FREE, OCCUPIED, UNKNOWN, OccupancyMap, load_map, save_map


def mirror_segments(mirrors, all_tracks: bool = False) -> tuple[np.ndarray, list]:
    """(segments (m, 4) map frame, specs) from a mirrors file path, a parsed list of dicts or
    MirrorSpecs. MirrorConfigError (a ValueError) on a malformed file."""
    from mirror_pre import MirrorSpec, load_mirrors, parse_mirrors

    if isinstance(mirrors, (str, Path)):
        specs = load_mirrors(mirrors)
    elif isinstance(mirrors, np.ndarray):
        specs = parse_mirrors([list(map(float, row)) for row in mirrors.reshape(-1, 4)],
                              "<array>")
    else:
        specs = [m if isinstance(m, MirrorSpec) else None for m in mirrors]
        if any(s is None for s in specs):
            specs = parse_mirrors(list(mirrors), "<mirrors>")
    if not all_tracks:
        specs = [m for m in specs if m.confirmed]
    segs = np.array([[*m.p1, *m.p2] for m in specs], dtype=np.float64).reshape(-1, 4)
    return segs, specs


# -- while mapping -----------------------------------------------------------------------
class MirrorFold:
    """Shortens the beams of a scan that cross a mirror to the mirror surface.

    ``fold(ranges, bearings, laser_xy, pose)`` with ranges (n,) as read (NaN/inf no return),
    bearings (n,) in the base frame, laser_xy (2,) in the base frame and the base pose (3,)
    in the map frame; returns the ranges to integrate (a no-return beam that crosses a mirror
    becomes a return at the mirror: the mirror is an obstacle). ``folded`` counts the beams
    shortened so far."""

    def __init__(self, mirrors, all_tracks: bool = False, fold_tol: float = 0.05,
                 end_margin: float = 0.03) -> None:
        self.segs, self.specs = mirror_segments(mirrors, all_tracks)
        self.fold_tol = float(fold_tol)
        self.end_margin = float(end_margin)
        self.folded = 0
        self.beams = 0

    def __call__(self, ranges, bearings, laser_xy, pose) -> np.ndarray:
        from mirror_pre.crossings import Beams
        from mirror_pre.folding import Crossings, CrossOptions, cross_segments

        r = np.asarray(ranges, dtype=np.float64).copy()
        self.beams += r.size
        if self.segs.shape[0] == 0 or r.size == 0:
            return r
        b = np.ascontiguousarray(bearings, dtype=np.float64)
        pose = np.asarray(pose, dtype=np.float64)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        p1 = (self.segs[:, :2] - pose[:2]) @ np.array([[c, -s], [s, c]])
        p2 = (self.segs[:, 2:] - pose[:2]) @ np.array([[c, -s], [s, c]])
        d = p2 - p1
        ln = np.hypot(d[:, 0], d[:, 1])[:, None]
        u = d / np.where(ln > 0, ln, 1.0)
        segs = np.ascontiguousarray(np.hstack([p1 - self.end_margin * u,
                                               p2 + self.end_margin * u]))
        valid = np.isfinite(r) & (r > 0.0)
        t = np.empty(r.size)
        idx = np.empty(r.size, dtype=np.int64)
        ends = np.empty((1, 2))
        u = np.ascontiguousarray(np.column_stack([np.cos(b), np.sin(b)]))
        n = cross_segments(Beams(r, valid, u, float(laser_xy[0]), float(laser_xy[1])), segs,
                           CrossOptions(self.fold_tol, 1, False), Crossings(t, idx, ends))
        if n:
            hit = idx >= 0
            r[hit] = t[hit]
            self.folded += int(hit.sum())
        return r


def add_scan(mapper, ranges, bearings, laser_xy, pose, range_min: float, range_max: float,
             fold: MirrorFold | None) -> None:
    """``mapper.add`` (a :class:`mcl.mapping.GridMapper`) with the scan folded at mirrors."""
    if fold is not None:
        ranges = fold(ranges, bearings, laser_xy, pose)
    mapper.add(ranges, bearings, laser_xy, pose, range_min, range_max)


# -- an existing map ---------------------------------------------------------------------
@njit(cache=True)
def _seen_through(cells: np.ndarray, fronts: np.ndarray, p1x: float, p1y: float, p2x: float,
                  p2y: float, max_range: float, out: np.ndarray) -> None:
    """out[k]: the segment from some front point to cells[k] crosses the mirror p1-p2 and is
    at most max_range long."""
    ex = p2x - p1x
    ey = p2y - p1y
    r2 = max_range * max_range
    for k in range(cells.shape[0]):
        cx = cells[k, 0]
        cy = cells[k, 1]
        hit = False
        for f in range(fronts.shape[0]):
            fx = fronts[f, 0]
            fy = fronts[f, 1]
            dx = cx - fx
            dy = cy - fy
            if dx * dx + dy * dy > r2:
                continue
            den = dx * ey - dy * ex
            if den == 0.0:
                continue
            wx = p1x - fx
            wy = p1y - fy
            t = (wx * ey - wy * ex) / den
            if t <= 0.0 or t >= 1.0:
                continue
            v = (wx * dy - wy * dx) / den
            if 0.0 <= v <= 1.0:
                hit = True
                break
        out[k] = hit


def _side_counts(omap: OccupancyMap, p1, p2, nrm, reach: float) -> tuple[int, int]:
    """Free cells within ``reach`` of the segment on its ``nrm`` side and on the other."""
    iy, ix = np.nonzero(omap.free)
    c = omap.grid_to_world(np.stack([ix + 0.5, iy + 0.5], axis=-1))
    p1 = np.asarray(p1, float)
    p2 = np.asarray(p2, float)
    ln = float(np.hypot(*(p2 - p1)))
    u = (p2 - p1) / ln
    along = (c - p1) @ u
    d = (c - p1) @ np.asarray(nrm, float)
    near = (along > -reach) & (along < ln + reach) & (np.abs(d) < reach)
    return int((near & (d > 0)).sum()), int((near & (d < 0)).sum())


def _draw_segment(data: np.ndarray, omap: OccupancyMap, p1, p2, value: int) -> int:
    ln = math.hypot(p2[0] - p1[0], p2[1] - p1[1])
    k = max(2, int(math.ceil(ln / (0.25 * omap.resolution))) + 1)
    pts = np.linspace(np.asarray(p1, float), np.asarray(p2, float), k)
    g = np.floor(omap.world_to_grid(pts)).astype(np.int64)
    ok = (g[:, 0] >= 0) & (g[:, 1] >= 0) & (g[:, 0] < omap.width) & (g[:, 1] < omap.height)
    g = np.unique(g[ok], axis=0)
    before = int((data[g[:, 1], g[:, 0]] == value).sum())
    data[g[:, 1], g[:, 0]] = value
    return len(g) - before


def clean_map(omap: OccupancyMap, mirrors, max_range: float = 12.0, match_cells: int = 1,
              clear_free: bool = True, phantom_value: int = UNKNOWN, margin: float = 0.1,
              all_tracks: bool = False, front_stride: int = 3) -> tuple[OccupancyMap, dict]:
    """The map with the phantom structure behind ``mirrors`` removed and the mirror surfaces
    occupied (see the module docstring). Returns (new map, stats per mirror)."""
    segs, specs = mirror_segments(mirrors, all_tracks)
    data = omap.data.copy()
    res = omap.resolution
    iy, ix = np.mgrid[0:omap.height, 0:omap.width]
    centres = omap.grid_to_world(np.stack([ix + 0.5, iy + 0.5], axis=-1))
    occ = omap.occupied
    free = omap.free
    stats = []
    for spec, seg in zip(specs, segs):
        p1, p2 = seg[:2], seg[2:]
        ln = float(np.hypot(*(p2 - p1)))
        u = (p2 - p1) / ln
        nrm = np.array([math.cos(spec.alpha), math.sin(spec.alpha)])
        if abs(nrm @ u) > 1e-3:  # alpha does not belong to p1-p2: recompute
            nrm = np.array([-u[1], u[0]])
        rho = float(nrm @ p1)
        # the phantom side: where the normal points (away from the observer), unless the
        # stored line carries no orientation (p1/p2 only); then the side with less free space
        sides = [1.0]
        row = {"p1": p1.tolist(), "p2": p2.tolist(), "phantom_occupied": 0, "phantom_free": 0,
               "mirror_cells": 0, "side": "from the track"}
        if spec.cov is None and spec.n_scans == 0:
            # the phantom is what was seen through the mirror's aperture; the real side was
            # seen directly and holds more free space around the mirror
            f_normal, f_other = _side_counts(omap, p1, p2, nrm, 0.5 * max_range)
            if f_other > 1.15 * f_normal:
                sides, row["side"] = [1.0], "less free space"
            elif f_normal > 1.15 * f_other:
                sides, row["side"] = [-1.0], "less free space"
            else:
                sides, row["side"] = [], "unclear: only the mirror drawn"
        for side in sides:
            n_s = side * nrm
            rho_s = side * rho
            dist = centres[..., 0] * n_s[0] + centres[..., 1] * n_s[1] - rho_s
            along = (centres[..., 0] - p1[0]) * u[0] + (centres[..., 1] - p1[1]) * u[1]
            near = (dist > margin) & (dist < max_range) & (along > -max_range) & \
                (along < ln + max_range)
            behind = near & (occ | free)
            # front free space that could look through the mirror
            fr = (dist < -margin) & (dist > -max_range) & free
            fy, fx = np.nonzero(fr)
            keep = ((fy % front_stride) == 0) & ((fx % front_stride) == 0)
            fronts = np.ascontiguousarray(centres[fy[keep], fx[keep]])
            by, bx = np.nonzero(behind)
            cells = np.ascontiguousarray(centres[by, bx])
            seen = np.zeros(len(cells), dtype=np.bool_)
            if len(cells) and len(fronts):
                _seen_through(cells, fronts, float(p1[0]), float(p1[1]), float(p2[0]),
                              float(p2[1]), float(max_range), seen)
            by, bx, cells = by[seen], bx[seen], cells[seen]
            # their mirror images in front of the mirror
            d = cells @ n_s - rho_s
            refl = cells - 2.0 * d[:, None] * n_s
            g = np.floor(omap.world_to_grid(refl)).astype(np.int64)
            m = match_cells
            occ_img = np.zeros(len(cells), dtype=bool)
            free_img = np.zeros(len(cells), dtype=bool)
            for dy in range(-m, m + 1):
                for dx in range(-m, m + 1):
                    gx, gy = g[:, 0] + dx, g[:, 1] + dy
                    ok = (gx >= 0) & (gy >= 0) & (gx < omap.width) & (gy < omap.height)
                    occ_img[ok] |= occ[gy[ok], gx[ok]]
            gx, gy = g[:, 0], g[:, 1]
            ok = (gx >= 0) & (gy >= 0) & (gx < omap.width) & (gy < omap.height)
            free_img[ok] = free[gy[ok], gx[ok]] | occ[gy[ok], gx[ok]]
            ph_occ = occ[by, bx] & occ_img
            ph_free = free[by, bx] & free_img if clear_free else np.zeros(len(cells), bool)
            data[by[ph_occ], bx[ph_occ]] = phantom_value
            data[by[ph_free], bx[ph_free]] = UNKNOWN
            row["phantom_occupied"] += int(ph_occ.sum())
            row["phantom_free"] += int(ph_free.sum())
        row["mirror_cells"] = _draw_segment(data, omap, p1, p2, OCCUPIED)
        stats.append(row)
    out = OccupancyMap(data, res, omap.origin, omap.occupied_thresh, omap.free_thresh,
                       source=omap.source)
    return out, {"mirrors": stats, "n_mirrors": len(stats),
                 "phantom_occupied": sum(s["phantom_occupied"] for s in stats),
                 "phantom_free": sum(s["phantom_free"] for s in stats),
                 "mirror_cells": sum(s["mirror_cells"] for s in stats)}


def clean_map_file(map_yaml, mirrors, out_yaml, **kw) -> dict:
    """``mcl map clean``: load, :func:`clean_map`, save (map_server YAML + PGM)."""
    omap = load_map(map_yaml)
    try:
        clean, stats = clean_map(omap, mirrors, **kw)
    except ValueError as e:  # MirrorConfigError
        raise MapError(str(e)) from None
    out = Path(out_yaml)
    if out.resolve() == Path(map_yaml).resolve():
        raise MapError(f"--out {out} would overwrite the input map; choose another name")
    out.parent.mkdir(parents=True, exist_ok=True)
    save_map(clean, out)
    return {"map": str(out), "source": str(map_yaml), "width": clean.width,
            "height": clean.height, **stats}


__all__ = ["MirrorFold", "add_scan", "clean_map", "clean_map_file", "mirror_segments",
           "FREE", "OCCUPIED", "UNKNOWN"]
