"""Resampling and KLD set sizing, O(N) (nav2_amcl's resampler is a linear search per draw,
O(N^2)). References: Thrun et al., Probabilistic Robotics, Table 4.4 (low-variance sampler);
Fox, "Adapting the sample size in particle filters through KLD-sampling", IJRR 2003, eq. (12).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .random import fill_uniform, uniform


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
    a = yaw + math.pi
    a -= 2.0 * math.pi * np.floor(a / (2.0 * math.pi))  # [0, 2 pi] (fmod is ~10x slower)
    it = np.int64(np.floor(a / bin_theta))
    if it >= n_theta:  # a = 2 pi by rounding (an integer % would cost a division)
        it -= n_theta
    return (ix << 42) | (iy << 21) | it


@njit(cache=True)
def _table_size(n: int) -> int:
    """Power of two >= 2 n (load factor <= 1/2)."""
    size = 16
    while size < 2 * n:
        size *= 2
    return size


FIRST_TABLE = 1024  # slots: a converged set's few hundred bins in 17 KiB, in L1
DENSE_CELLS = 1 << 16  # cells of the dense bin box that is always worth it (512 KiB)


@njit(cache=True)
def _rehash(keys: np.ndarray, nb: int, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A hash table of ``size`` slots (table, used, bin_of_slot) holding keys[:nb] as bins
    0..nb-1. The tables start small (FIRST_TABLE) and double when half full: a spread set
    has up to N bins, a converged one a few hundred, and a table sized for N would not stay
    in cache (20k particles: 1.1 MiB)."""
    table = np.empty(size, dtype=np.int64)
    used = np.zeros(size, dtype=np.uint8)
    bin_of_slot = np.empty(size, dtype=np.int64)
    for b in range(nb):
        slot, _ = _slot(table, used, keys[b])
        table[slot] = keys[b]
        used[slot] = 1
        bin_of_slot[slot] = b
    return table, used, bin_of_slot


@njit(cache=True, inline="always")
def _slot(table: np.ndarray, used: np.ndarray, key: np.int64) -> tuple[int, bool]:
    """Open addressing, linear probing, Fibonacci hashing: (slot of key, whether it was
    there). A flat array instead of a numba typed Dict: same O(1), and a fraction of the
    compile time (a typed Dict costs seconds of JIT on a fresh install)."""
    mask = table.shape[0] - 1
    h = (np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(20)
    i = np.int64(h & np.uint64(mask))
    while used[i]:
        if table[i] == key:
            return i, True
        i = (i + 1) & mask
    return i, False


class ResampleParams(NamedTuple):
    """The resampler as :func:`resample_poses` reads it (mcl.config.ParticleFilterConfig)."""

    systematic: bool  # resampler "systematic" (else multinomial)
    n_min: int  # min_particles
    n_max: int  # max_particles
    bin_xy: float  # kld_bin_xy (m)
    bin_theta: float  # kld_bin_theta (rad)
    pf_err: float  # KLD bound: error
    z: float  # KLD bound: standard normal quantile of pf_z


@njit(cache=True)
def resample_poses(poses: np.ndarray, weights: np.ndarray, bin_of: np.ndarray,
                   params: ResampleParams, whole: bool, stream: np.ndarray) -> np.ndarray:
    """The resampled set (n, 3) in one call, its randomness drawn from ``stream`` (a
    kernels.random state, advanced): n_max indices by :func:`systematic_indices` (offset one
    uniform) or :func:`multinomial_indices` (n_max sorted uniforms), walked in a random order
    (Fisher-Yates by n_max more uniforms: position j swaps with j + floor(u_j (n_max - j));
    the KLD count needs a random order of the candidates, and only as far as it keeps them)
    and counted by histogram bin until the count reaches the KLD bound
    (stop at the first j + 1 >= n_min that reaches kld_limit of the bins seen so far); all
    n_max rows with ``whole``.

    ``bin_of`` (N,): the histogram bin of each particle (0..nb-1, as :func:`cluster_bins`
    gives them for these poses and params' bin sizes): a drawn copy is in its parent's bin,
    so the count needs no hashing. Empty: computed here."""
    n = poses.shape[0]
    if bin_of.shape[0] != n:
        bin_of = _bin_table(poses, params.bin_xy, params.bin_theta)[0]
    n_max = params.n_max
    u = np.empty(n_max)
    if params.systematic:
        idx = systematic_indices(weights, n_max, uniform(stream))
    else:
        fill_uniform(stream, u)
        idx = multinomial_indices(weights, np.sort(u))
    fill_uniform(stream, u)
    nb = 0
    for i in range(n):
        nb = max(nb, bin_of[i] + 1)
    seen = np.zeros(nb, dtype=np.uint8)
    k = 0
    limit = 0.0
    m = n_max
    for j in range(n_max):
        r = min(j + np.int64(u[j] * (n_max - j)), n_max - 1)
        t = idx[r]
        idx[r] = idx[j]
        idx[j] = t
        if whole:
            continue
        b = bin_of[t]
        if not seen[b]:
            seen[b] = 1
            k += 1
            limit = kld_limit(k, params.pf_err, params.z)
        if j + 1 >= params.n_min and j + 1 >= limit:
            m = j + 1
            break
    out = np.empty((m, 3))
    for j in range(m):
        i = idx[j]
        out[j, 0] = poses[i, 0]
        out[j, 1] = poses[i, 1]
        out[j, 2] = poses[i, 2]
    return out


@njit(cache=True)
def _find(parent: np.ndarray, a: int) -> int:
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True, error_model="numpy")  # no ZeroDivisionError branch: the loop vectorises
def _bin_keys(particles: np.ndarray, bin_xy: float, bin_theta: float, n_theta: int
              ) -> np.ndarray:
    """bin_key of each particle (N,), in a pass of its own (no hashing in it)."""
    n = particles.shape[0]
    keys = np.empty(n, dtype=np.int64)
    if n == 0:
        return keys
    if not particles.flags.c_contiguous:
        raise ValueError("histogram bins need C-contiguous (N, 3) poses")
    f = particles.ravel()
    for i in range(n):
        keys[i] = bin_key(f[3 * i], f[3 * i + 1], f[3 * i + 2], bin_xy, bin_theta, n_theta)
    return keys


@njit(cache=True)
def _bin_table(particles: np.ndarray, bin_xy: float, bin_theta: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The occupied (x, y, yaw) histogram bins of the particles: (bin_of (N,) the bin of
    each particle, numbered 0..nb-1 by first particle; keys (nb,) their keys; the hash table
    (table, used, bin_of_slot) of the keys; n_theta). A flat hash table: no sort, no
    np.unique, O(N), and little to compile."""
    n = particles.shape[0]
    n_theta = max(1, int(math.ceil(2.0 * math.pi / bin_theta - 1e-9)))
    bins = np.empty(n, dtype=np.int64)  # key per bin, in order of first particle
    bin_of = np.empty(n, dtype=np.int64)
    keys = _bin_keys(particles, bin_xy, bin_theta, n_theta)
    if n > 0:
        # a compact set (tracking) fits a dense box of cells: one load per particle instead
        # of a hash probe (data-dependent branches: ~17 ns a particle)
        mask21 = (np.int64(1) << 21) - 1
        x0 = x1 = keys[0] >> 42
        y0 = y1 = (keys[0] >> 21) & mask21
        for i in range(n):
            kx = keys[i] >> 42
            ky = (keys[i] >> 21) & mask21
            x0 = min(x0, kx)
            x1 = max(x1, kx)
            y0 = min(y0, ky)
            y1 = max(y1, ky)
        nx, ny = x1 - x0 + 1, y1 - y0 + 1
        if nx * ny * n_theta <= max(4 * n, DENSE_CELLS):
            cell_bin = np.full(nx * ny * n_theta, -1, dtype=np.int64)
            nb = 0
            for i in range(n):
                key = keys[i]
                c = (((key >> 42) - x0) * ny + (((key >> 21) & mask21) - y0)) * n_theta + (
                    key & mask21)
                b = cell_bin[c]
                if b < 0:
                    b = nb
                    cell_bin[c] = nb
                    bins[nb] = key
                    nb += 1
                bin_of[i] = b
            table, used, bin_of_slot = _rehash(bins, nb, _table_size(nb))
            return bin_of, bins[:nb], table, used, bin_of_slot, n_theta
    table, used, bin_of_slot = _rehash(bins, 0, min(FIRST_TABLE, _table_size(n)))
    nb = 0
    for i in range(n):
        key = keys[i]
        slot, seen = _slot(table, used, key)
        if seen:
            bin_of[i] = bin_of_slot[slot]
            continue
        bins[nb] = key
        if 2 * (nb + 1) > table.shape[0]:
            table, used, bin_of_slot = _rehash(bins, nb + 1, 2 * table.shape[0])
        else:
            table[slot] = key
            used[slot] = 1
            bin_of_slot[slot] = nb
        bin_of[i] = nb
        nb += 1
    return bin_of, bins[:nb], table, used, bin_of_slot, n_theta


@njit(cache=True)
def cluster_bins(particles: np.ndarray, bin_xy: float, bin_theta: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(labels, bin_of): :func:`cluster_labels` and the histogram bin of each particle
    (0..nb-1, numbered by first particle; what :func:`resample_poses` counts KLD bins by)."""
    bin_of, bins, table, used, bin_of_slot, n_theta = _bin_table(particles, bin_xy, bin_theta)
    n = particles.shape[0]
    nb = bins.shape[0]
    parent = np.arange(nb)
    mask21 = (np.int64(1) << 21) - 1
    for b in range(nb):
        key = bins[b]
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
                    slot, seen = _slot(table, used, nkey)
                    if seen:
                        ra = _find(parent, b)
                        rb = _find(parent, bin_of_slot[slot])
                        if ra != rb:
                            parent[ra] = rb
    # labels numbered by first particle: bins are numbered by first particle too, so the
    # first bin of each component (in bin order) names it; then one gather per particle
    root_label = np.full(nb, -1, dtype=np.int64)
    bin_label = np.empty(nb, dtype=np.int64)
    n_labels = 0
    for b in range(nb):
        r = _find(parent, b)
        if root_label[r] < 0:
            root_label[r] = n_labels
            n_labels += 1
        bin_label[b] = root_label[r]
    labels = np.empty(n, dtype=np.int64)
    for i in range(n):
        labels[i] = bin_label[bin_of[i]]
    return labels, bin_of


@njit(cache=True)
def cluster_labels(particles: np.ndarray, bin_xy: float, bin_theta: float) -> np.ndarray:
    """Connected components of occupied (x, y, yaw) histogram bins, 26-neighbourhood with the
    yaw axis wrapped (nav2's pf_cluster_stats does the same on its kd-tree leaves).
    Returns a label in 0..n_clusters-1 for each particle (numbered by first particle)."""
    return cluster_bins(particles, bin_xy, bin_theta)[0]
