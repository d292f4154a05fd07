"""Weighted pose statistics of a particle set or of one of its clusters (no BLAS: numpy's dot
products call OpenBLAS, whose threads fight the filter's own for the cores). Two passes per
set, sin/cos by polynomial (kernels.trig) so the passes vectorise."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .resample import cluster_bins
from .trig import sincos

_TWO_PI = 2.0 * math.pi


@njit(cache=True)
def _yaw_sincos(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(flat view of p (N, 3), sin yaw (N,), cos yaw (N,)): one vectorised pass (no sums in
    it: a floating-point sum does not vectorise without reordering it)."""
    if not p.flags.c_contiguous:
        raise ValueError("pose statistics need C-contiguous (N, 3) poses")
    f = p.ravel()
    n = p.shape[0]
    sn = np.empty(n)
    cs = np.empty(n)
    for i in range(n):
        sn[i], cs[i] = sincos(f[3 * i + 2])
    return f, sn, cs


@njit(cache=True)
def _moments(f: np.ndarray, sn: np.ndarray, cs: np.ndarray, w: np.ndarray,
             labels: np.ndarray, which: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(mean, cov, total weight) of the poses (flat ``f``, their yaw's sin ``sn`` and cos
    ``cs``) with ``labels[i] == which`` (all when which < 0; labels may then be empty).
    Non-positive total weight counts every selected pose equally."""
    n = sn.shape[0]
    total = 0.0
    count = 0.0
    mx = my = sc = ss = 0.0
    for i in range(n):
        if which < 0 or labels[i] == which:
            wi = w[i]
            total += wi
            count += 1.0
            mx += wi * f[3 * i]
            my += wi * f[3 * i + 1]
            sc += wi * cs[i]
            ss += wi * sn[i]
    uniform = not total > 0.0
    if uniform:  # rare: the same sums with weight 1 each
        total = count
        mx = my = sc = ss = 0.0
        for i in range(n):
            if which < 0 or labels[i] == which:
                mx += f[3 * i]
                my += f[3 * i + 1]
                sc += cs[i]
                ss += sn[i]
    mx /= total
    my /= total
    myaw = math.atan2(ss, sc)
    r2 = np.empty(n)  # yaw residuals wrapped to [-pi, pi), a vectorised pass
    for i in range(n):
        d = f[3 * i + 2] - myaw
        r2[i] = d - _TWO_PI * np.floor((d + math.pi) / _TWO_PI)
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    inv = 1.0 / total
    for i in range(n):
        if which < 0 or labels[i] == which:
            wi = (1.0 if uniform else w[i]) * inv
            r0 = f[3 * i] - mx
            r1 = f[3 * i + 1] - my
            c00 += wi * r0 * r0
            c01 += wi * r0 * r1
            c02 += wi * r0 * r2[i]
            c11 += wi * r1 * r1
            c12 += wi * r1 * r2[i]
            c22 += wi * r2[i] * r2[i]
    cov = np.empty((3, 3))
    cov[0, 0] = c00
    cov[0, 1] = cov[1, 0] = c01
    cov[0, 2] = cov[2, 0] = c02
    cov[1, 1] = c11
    cov[1, 2] = cov[2, 1] = c12
    cov[2, 2] = c22
    mean = np.empty(3)
    mean[0] = mx
    mean[1] = my
    mean[2] = myaw
    return mean, cov, total


@njit(cache=True)
def pose_moments(p: np.ndarray, w: np.ndarray, labels: np.ndarray, which: int
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """(mean (3,), covariance (3, 3), total weight) of the poses p (N, 3) with weights w (N,)
    and ``labels[i] == which`` (every pose when which < 0; labels may then be empty).

    Mean: weighted x, y and the circular mean of yaw; covariance of the residuals with yaw
    wrapped to [-pi, pi). Non-positive total weight counts every selected pose equally.
    One kernel for the whole set and for a cluster: each top-level kernel compiles (and
    vectorises) its callees again, so fewer of them is less JIT on a fresh install."""
    f, sn, cs = _yaw_sincos(p)
    return _moments(f, sn, cs, w, labels, which)


@njit(cache=True)
def weighted_pose_stats(p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """pose_moments of every pose (the localizer calls pose_moments itself)."""
    return pose_moments(p, w, np.empty(0, dtype=np.int64), -1)


@njit(cache=True)
def set_estimate(p: np.ndarray, w: np.ndarray, bin_xy: float, bin_theta: float
                 ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray, float, int,
                            np.ndarray]:
    """What the localizer reports per update, in one call: (mean, cov, total weight) of the
    whole set, (mean, cov, weight share) of its heaviest cluster (connected (x, y, yaw)
    histogram bins, ``cluster_labels``; the first of equal ones), the number of clusters,
    and the histogram bin of each particle (``cluster_bins``: the resampler's KLD count
    reuses them). One cluster: the whole set's mean and cov, share 1. The yaw sin/cos pass
    is shared by the two moments."""
    labels, bin_of = cluster_bins(p, bin_xy, bin_theta)
    n_clusters = 1
    for i in range(labels.shape[0]):
        n_clusters = max(n_clusters, labels[i] + 1)
    f, sn, cs = _yaw_sincos(p)
    mean, cov, total = _moments(f, sn, cs, w, labels, -1)
    if n_clusters == 1:
        return mean, cov, total, mean, cov, 1.0, 1, bin_of
    cw = np.zeros(n_clusters)
    for i in range(labels.shape[0]):
        cw[labels[i]] += w[i]
    best = 0
    s = 0.0
    for c in range(n_clusters):
        s += cw[c]
        if cw[c] > cw[best]:
            best = c
    b_mean, b_cov, _ = _moments(f, sn, cs, w, labels, best)
    return mean, cov, total, b_mean, b_cov, cw[best] / max(s, 1e-300), n_clusters, bin_of
