"""The health monitor's scan-to-map fit in one pass (mcl.health.scan_fit; NumPy reference in
tests/kernels/test_health_kernels.py)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def count_fitting(ends: np.ndarray, ranges: np.ndarray, range_max: float, pose: np.ndarray,
                  grid_frame: np.ndarray, grid_index: np.ndarray, grid_lut: np.ndarray,
                  min_score: float) -> tuple[int, int]:
    """(fitting, valid): of the beams with range < range_max (``valid``), how many end points
    (``ends`` (M, 2) in the base frame), placed at base ``pose`` (x, y, yaw), score at least
    ``min_score`` in the map's score grid.

    Grid bundle as ``mcl.likelihood.GridScore``: ``grid_frame`` = (origin x, origin y, origin
    yaw, resolution), ``grid_index`` int32 (H, W) into ``grid_lut``, whose last entry is the
    score off the map (also for non-finite points)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    oc, os_ = math.cos(grid_frame[2]), math.sin(grid_frame[2])
    inv_res = 1.0 / grid_frame[3]
    h, w = grid_index.shape
    off = grid_lut[grid_lut.size - 1]
    n_valid = 0
    n_fit = 0
    for k in range(ends.shape[0]):
        if not ranges[k] < range_max:
            continue
        n_valid += 1
        x = pose[0] + c * ends[k, 0] - s * ends[k, 1] - grid_frame[0]
        y = pose[1] + s * ends[k, 0] + c * ends[k, 1] - grid_frame[1]
        gx = (oc * x + os_ * y) * inv_res
        gy = (-os_ * x + oc * y) * inv_res
        score = off
        if gx >= 0.0 and gy >= 0.0 and gx < w and gy < h:
            score = grid_lut[grid_index[int(gy), int(gx)]]
        if score >= min_score:
            n_fit += 1
    return n_fit, n_valid


@njit(cache=True)
def count_agreeing(prev_ends: np.ndarray, prev_ok: np.ndarray, ends: np.ndarray,
                   ok: np.ndarray, rel: np.ndarray, tol: np.ndarray) -> tuple[int, int]:
    """(agreeing, compared): of the end points ``ends`` (M, 2, base frame) with ``ok``, moved
    by ``rel`` (x, y, yaw: this base pose in the previous base frame, from the odometry),
    how many lie within ``tol[0] + tol[1] * range`` (range from the base origin) of the
    previous scan's surface: its end points ``prev_ends`` (P, 2) with ``prev_ok`` and the
    segments between consecutive ones (in beam order) shorter than ``tol[2]``."""
    c, s = math.cos(rel[2]), math.sin(rel[2])
    n_ok = 0
    n_agree = 0
    for k in range(ends.shape[0]):
        if not ok[k]:
            continue
        n_ok += 1
        x = rel[0] + c * ends[k, 0] - s * ends[k, 1]
        y = rel[1] + s * ends[k, 0] + c * ends[k, 1]
        r = math.hypot(ends[k, 0], ends[k, 1])
        lim = tol[0] + tol[1] * r
        lim2 = lim * lim
        hit = False
        for i in range(prev_ends.shape[0]):
            if not prev_ok[i]:
                continue
            ax, ay = prev_ends[i, 0], prev_ends[i, 1]
            dx, dy = x - ax, y - ay
            if dx * dx + dy * dy <= lim2:
                hit = True
                break
            j = i + 1
            if j < prev_ends.shape[0] and prev_ok[j]:
                ex, ey = prev_ends[j, 0] - ax, prev_ends[j, 1] - ay
                ll = ex * ex + ey * ey
                if 0.0 < ll <= tol[2] * tol[2]:
                    u = (dx * ex + dy * ey) / ll
                    if 0.0 < u < 1.0:
                        px, py = dx - u * ex, dy - u * ey
                        if px * px + py * py <= lim2:
                            hit = True
                            break
        if hit:
            n_agree += 1
    return n_agree, n_ok
