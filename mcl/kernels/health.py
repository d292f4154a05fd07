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
