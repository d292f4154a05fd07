"""Resampling and KLD set sizing, O(N) (nav2_amcl's resampler is a linear search per draw,
O(N^2)). References: Thrun et al., Probabilistic Robotics, Table 4.4 (low-variance sampler);
Fox, "Adapting the sample size in particle filters through KLD-sampling", IJRR 2003, eq. (12).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.core import types
from numba.typed import Dict


@njit(cache=True)
def systematic_indices(weights: np.ndarray, n_out: int, u0: float) -> np.ndarray:
    """Low-variance resampling: indices (n_out,) drawn at positions (u0 + j) / n_out of the
    cumulative weight. weights (N,) non-negative, summing to ~1; u0 in [0, 1)."""
    n = weights.shape[0]
    out = np.empty(n_out, dtype=np.int64)
    total = 0.0
    for i in range(n):
        total += weights[i]
    step = total / n_out
    u = u0 * step
    c = weights[0]
    i = 0
    for j in range(n_out):
        while u > c and i < n - 1:
            i += 1
            c += weights[i]
        out[j] = i
        u += step
    return out


@njit(cache=True)
def multinomial_indices(weights: np.ndarray, sorted_uniforms: np.ndarray) -> np.ndarray:
    """Multinomial resampling from pre-sorted uniforms in [0, 1): one merge pass, O(N + M)."""
    n = weights.shape[0]
    m = sorted_uniforms.shape[0]
    out = np.empty(m, dtype=np.int64)
    total = 0.0
    for i in range(n):
        total += weights[i]
    c = weights[0]
    i = 0
    for j in range(m):
        u = sorted_uniforms[j] * total
        while u > c and i < n - 1:
            i += 1
            c += weights[i]
        out[j] = i
    return out


@njit(cache=True)
def kld_limit(k: int, pf_err: float, z: float) -> float:
    """Fox 2003 eq. (12): samples needed so that the KL divergence between the sample-based and
    the true posterior over k occupied bins is below pf_err with the confidence whose standard
    normal quantile is z."""
    if k <= 1:
        return 0.0
    a = 2.0 / (9.0 * (k - 1))
    b = 1.0 - a + math.sqrt(a) * z
    return (k - 1) / (2.0 * pf_err) * b * b * b


@njit(cache=True, inline="always")
def bin_key(x: float, y: float, yaw: float, bin_xy: float, bin_theta: float,
            n_theta: int) -> np.int64:
    ix = np.int64(math.floor(x / bin_xy)) + 1048576
    iy = np.int64(math.floor(y / bin_xy)) + 1048576
    a = (yaw + math.pi) % (2.0 * math.pi)
    it = np.int64(math.floor(a / bin_theta)) % n_theta
    return (ix << 42) | (iy << 21) | it


@njit(cache=True)
def kld_sample_count(particles: np.ndarray, bin_xy: float, bin_theta: float, pf_err: float,
                     z: float, n_min: int, n_max: int) -> int:
    """Walk the (randomly ordered) candidate particles, counting occupied histogram bins, and
    stop as soon as the count reaches the KLD bound for the bins seen so far."""
    n_theta = max(1, int(math.ceil(2.0 * math.pi / bin_theta - 1e-9)))
    seen = Dict.empty(key_type=types.int64, value_type=types.int64)
    k = 0
    limit = 0.0
    n = min(particles.shape[0], n_max)
    for i in range(n):
        key = bin_key(particles[i, 0], particles[i, 1], particles[i, 2], bin_xy, bin_theta,
                      n_theta)
        if key not in seen:
            seen[key] = 1
            k += 1
            limit = kld_limit(k, pf_err, z)
        if i + 1 >= n_min and i + 1 >= limit:
            return i + 1
    return n


@njit(cache=True)
def _find(parent: np.ndarray, a: int) -> int:
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True)
def cluster_labels(particles: np.ndarray, bin_xy: float, bin_theta: float) -> np.ndarray:
    """Connected components of occupied (x, y, yaw) histogram bins, 26-neighbourhood with the
    yaw axis wrapped (nav2's pf_cluster_stats does the same on its kd-tree leaves).
    Returns a label in 0..n_clusters-1 for each particle."""
    n = particles.shape[0]
    n_theta = max(1, int(math.ceil(2.0 * math.pi / bin_theta - 1e-9)))
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        keys[i] = bin_key(particles[i, 0], particles[i, 1], particles[i, 2], bin_xy, bin_theta,
                          n_theta)
    uniq = np.unique(keys)
    nb = uniq.shape[0]
    parent = np.arange(nb)
    mask21 = (np.int64(1) << 21) - 1
    for b in range(nb):
        key = uniq[b]
        ix = (key >> 42) & mask21
        iy = (key >> 21) & mask21
        it = key & mask21
        for ddx in range(-1, 2):
            for ddy in range(-1, 2):
                for ddt in range(-1, 2):
                    if ddx == 0 and ddy == 0 and ddt == 0:
                        continue
                    jt = (it + ddt) % n_theta
                    nkey = ((ix + ddx) << 42) | ((iy + ddy) << 21) | jt
                    j = np.searchsorted(uniq, nkey)
                    if j < nb and uniq[j] == nkey:
                        ra = _find(parent, b)
                        rb = _find(parent, j)
                        if ra != rb:
                            parent[ra] = rb
    root_label = np.full(nb, -1, dtype=np.int64)
    n_labels = 0
    bin_label = np.empty(nb, dtype=np.int64)
    for b in range(nb):
        r = _find(parent, b)
        if root_label[r] < 0:
            root_label[r] = n_labels
            n_labels += 1
        bin_label[b] = root_label[r]
    labels = np.empty(n, dtype=np.int64)
    idx = np.searchsorted(uniq, keys)
    for i in range(n):
        labels[i] = bin_label[idx[i]]
    return labels
