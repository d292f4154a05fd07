"""Weighted pose statistics in one pass per moment (no BLAS: numpy's dot products call
OpenBLAS, whose threads fight the filter's own for the cores)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def weighted_pose_stats(p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(mean (3,), covariance (3, 3), total weight) of poses p (N, 3) with weights w (N,).

    Mean: weighted x, y and the circular mean of yaw; covariance of the residuals with yaw
    wrapped to [-pi, pi). Non-positive total weight counts every pose equally.
    """
    n = p.shape[0]
    total = 0.0
    for i in range(n):
        total += w[i]
    uniform = not total > 0.0
    if uniform:
        total = float(n)
    mx = my = sc = ss = 0.0
    for i in range(n):
        wi = 1.0 if uniform else w[i]
        mx += wi * p[i, 0]
        my += wi * p[i, 1]
        sc += wi * math.cos(p[i, 2])
        ss += wi * math.sin(p[i, 2])
    mx /= total
    my /= total
    myaw = math.atan2(ss, sc)
    cov = np.zeros((3, 3))
    for i in range(n):
        wi = (1.0 if uniform else w[i]) / total
        r0 = p[i, 0] - mx
        r1 = p[i, 1] - my
        r2 = (p[i, 2] - myaw + math.pi) % (2.0 * math.pi) - math.pi
        cov[0, 0] += wi * r0 * r0
        cov[0, 1] += wi * r0 * r1
        cov[0, 2] += wi * r0 * r2
        cov[1, 1] += wi * r1 * r1
        cov[1, 2] += wi * r1 * r2
        cov[2, 2] += wi * r2 * r2
    cov[1, 0] = cov[0, 1]
    cov[2, 0] = cov[0, 2]
    cov[2, 1] = cov[1, 2]
    mean = np.empty(3)
    mean[0] = mx
    mean[1] = my
    mean[2] = myaw
    return mean, cov, total
