"""The stage's inputs per scan and the scores of points: the scan's checks, copied into the
scan bundle with its returned beams (scan_inputs), scores clipped to [0, 1] (clean_scores)
and the grid lookup a scoring object may carry (score_grid, its scores in numba:
grid_scores).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def scan_inputs(scan, r: np.ndarray, b: np.ndarray, b_prev: np.ndarray, pose: np.ndarray,
                cov: np.ndarray, lxy: np.ndarray, min_range: float, max_range: float):
    """The checks of one scan's inputs, which it copies into ``scan`` (bundles.Scan for as
    many beams: ranges, valid, pose, cov, laser): returns (bearings equal to b_prev,
    bearings, pose (3,), covariance (3, 3) and laser position (2,) all finite, returned
    beams); scan.valid: the returned beams (finite, >= min_range, < max_range when that is
    > 0)."""
    n = b.shape[0]
    same = b_prev.shape[0] == n
    fin = True
    for k in range(n):
        v = b[k]
        if not math.isfinite(v):
            fin = False
        if same and v != b_prev[k]:
            same = False
    for k in range(3):
        fin = fin and math.isfinite(pose[k])
        for j in range(3):
            fin = fin and math.isfinite(cov[k, j])
    fin = fin and math.isfinite(lxy[0]) and math.isfinite(lxy[1])
    valid = scan.valid
    ranges = scan.ranges
    nv = 0
    for k in range(n):
        v = r[k]
        ranges[k] = v
        ok = math.isfinite(v) and v >= min_range
        if ok and max_range > 0.0 and v >= max_range:
            ok = False
        valid[k] = ok
        if ok:
            nv += 1
    for k in range(3):
        scan.pose[k] = pose[k]
        for j in range(3):
            scan.cov[k, j] = cov[k, j]
    scan.laser[0] = lxy[0]
    scan.laser[1] = lxy[1]
    return same, fin, nv


@njit(cache=True)
def clean_scores(sc: np.ndarray) -> np.ndarray:
    """Scores clipped to [0, 1], non-finite ones 0 (a new array)."""
    out = np.empty(sc.shape[0])
    for k in range(sc.shape[0]):
        v = sc[k]
        out[k] = min(max(v, 0.0), 1.0) if math.isfinite(v) else 0.0
    return out


def score_grid(score):
    """The lookup a scoring object carries, when it does (duck-typed: attributes
    ``grid_index`` int (H, W), ``grid_lut`` float (L,), ``origin`` (x, y, yaw), ``resolution``;
    a point's score is grid_lut[grid_index[iy, ix]] in its cell, grid_lut[-1] off the map, see
    :func:`grid_scores`), as (index, lut, origin (3,), resolution); None for a plain
    function."""
    index = getattr(score, "grid_index", None)
    lut = getattr(score, "grid_lut", None)
    if index is None or lut is None:
        return None
    index = np.asarray(index)
    lut = np.asarray(lut, dtype=np.float64)
    origin = np.asarray(getattr(score, "origin", None), dtype=np.float64).reshape(-1)
    res = float(getattr(score, "resolution", 0.0))
    if (index.ndim != 2 or index.dtype != np.int32 or lut.ndim != 1 or lut.size == 0
            or origin.size != 3 or not res > 0.0):
        return None
    return np.ascontiguousarray(index), np.ascontiguousarray(lut), origin, res


@njit(cache=True)
def grid_scores(pts: np.ndarray, index: np.ndarray, lut: np.ndarray, origin: np.ndarray,
                res: float, out: np.ndarray) -> None:
    """The scores of map-frame points (K, 2) from a grid lookup (:func:`score_grid`), into
    ``out`` (K,), as clean_scores leaves them: the cell (floor(gx), floor(gy)) of gx = (c dx + s
    dy) / res, gy = (-s dx + c dy) / res, (dx, dy) = p - origin[:2], (c, s) of origin[2]; its
    lut[index] on the map, lut[-1] off it (or for a point that is not finite, or an index out
    of the table); clipped to [0, 1], non-finite as 0 (one point: :func:`grid_score`)."""
    frame = grid_frame(origin, res)
    for k in range(pts.shape[0]):
        out[k] = grid_score(index, lut, frame, pts[k, 0], pts[k, 1])


@njit(cache=True)
def grid_frame(origin: np.ndarray, res: float):
    """The map frame of a grid lookup as :func:`grid_score` takes it: (x, y, cos(yaw),
    sin(yaw), resolution) of origin (x, y, yaw) and res."""
    return (origin[0], origin[1], math.cos(origin[2]), math.sin(origin[2]), res)


@njit(cache=True)
def grid_score(index: np.ndarray, lut: np.ndarray, frame, x: float, y: float) -> float:
    """The score of the map-frame point (x, y) (:func:`grid_scores`; frame:
    :func:`grid_frame`)."""
    h, w = index.shape
    nl = lut.shape[0]
    ox, oy, c, s, res = frame
    dx = x - ox
    dy = y - oy
    gx = (c * dx + s * dy) / res
    gy = (-s * dx + c * dy) / res
    v = lut[nl - 1]
    if gx >= 0.0 and gy >= 0.0 and gx < w and gy < h:
        q = index[int(gy), int(gx)]
        if 0 <= q < nl:
            v = lut[q]
    return min(max(v, 0.0), 1.0) if math.isfinite(v) else 0.0
