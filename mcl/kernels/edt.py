"""Exact Euclidean distance transform (Felzenszwalb & Huttenlocher, "Distance Transforms of
Sampled Functions", Theory of Computing 8, 2012), parallel over column blocks and rows.

scipy.ndimage.distance_transform_edt gives the same numbers (it is the reference in the tests)
but is single-threaded and holds the GIL: about 7 s for a 12000 x 4000 map here.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_BLOCK = 64  # columns per work item: the column pass then reads rows contiguously


@njit(cache=True, parallel=True)
def _columns_sq(obstacle: np.ndarray, big: float) -> np.ndarray:
    """Squared 1-D distance (cells) to the nearest obstacle along each column."""
    h, w = obstacle.shape
    out = np.empty((h, w), dtype=np.float64)
    n_blocks = (w + _BLOCK - 1) // _BLOCK
    for b in prange(n_blocks):
        x0 = b * _BLOCK
        x1 = min(w, x0 + _BLOCK)
        d = np.full(x1 - x0, big)
        for y in range(h):
            for x in range(x0, x1):
                if obstacle[y, x]:
                    d[x - x0] = 0.0
                elif d[x - x0] < big:
                    d[x - x0] += 1.0
                out[y, x] = d[x - x0]
        d[:] = big
        for y in range(h - 1, -1, -1):
            for x in range(x0, x1):
                if obstacle[y, x]:
                    d[x - x0] = 0.0
                elif d[x - x0] < big:
                    d[x - x0] += 1.0
                v = min(out[y, x], d[x - x0])
                out[y, x] = v * v
    return out


@njit(cache=True, parallel=True)
def _rows_envelope(f: np.ndarray) -> None:
    """In place: lower envelope of parabolas along each row (FH Algorithm 1)."""
    h, w = f.shape
    for y in prange(h):
        v = np.empty(w, dtype=np.int64)
        z = np.empty(w + 1, dtype=np.float64)
        row = f[y].copy()
        k = 0
        v[0] = 0
        z[0] = -np.inf
        z[1] = np.inf
        for q in range(1, w):
            s = ((row[q] + q * q) - (row[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
            while s <= z[k]:
                k -= 1
                s = ((row[q] + q * q) - (row[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
            k += 1
            v[k] = q
            z[k] = s
            z[k + 1] = np.inf
        k = 0
        for q in range(w):
            while z[k + 1] < q:
                k += 1
            dq = q - v[k]
            f[y, q] = dq * dq + row[v[k]]


@njit(cache=True, parallel=True)
def _cap_index(sq: np.ndarray, cap_sq: int) -> np.ndarray:
    """Squared distances -> int32 indices, everything beyond the cap -> cap_sq + 1."""
    h, w = sq.shape
    out = np.empty((h, w), dtype=np.int32)
    for y in prange(h):
        for x in range(w):
            v = sq[y, x]
            out[y, x] = np.int32(v) if v <= cap_sq else np.int32(cap_sq + 1)
    return out


@njit(cache=True, parallel=True)
def lut_gather(index: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """out[y, x] = lut[index[y, x]] as float32 (a per-cell table from a per-distance one)."""
    h, w = index.shape
    out = np.empty((h, w), dtype=np.float32)
    for y in prange(h):
        for x in range(w):
            out[y, x] = lut[index[y, x]]
    return out


def squared_distance_transform(obstacle: np.ndarray) -> np.ndarray:
    """Squared Euclidean distance (cells^2, float64, exact integers) from each cell centre to
    the nearest obstacle cell centre; without any obstacle, values beyond the map diagonal."""
    obstacle = np.ascontiguousarray(obstacle, dtype=np.bool_)
    h, w = obstacle.shape
    big = float(h + w + 1)
    sq = _columns_sq(obstacle, big)
    _rows_envelope(sq)
    return sq


def capped_distance_index(obstacle: np.ndarray, cap_cells: float) -> tuple[np.ndarray, int]:
    """(int32 index of the squared distance per cell, capped; the cap index). Index k <= cap
    means distance sqrt(k) cells; cap + 1 means "beyond cap_cells". Per-cell quantities are then
    ``lut_gather(index, lut)`` with a lut of cap + 2 entries."""
    cap_sq = int(np.floor(cap_cells * cap_cells))
    return _cap_index(squared_distance_transform(obstacle), cap_sq), cap_sq


def distance_transform(obstacle: np.ndarray) -> np.ndarray:
    """Euclidean distance (in cells, float64) from each cell centre to the nearest obstacle
    cell centre. ``obstacle``: bool (H, W). Cells farther than the map diagonal (no obstacle at
    all) get a value larger than the diagonal."""
    return np.sqrt(squared_distance_transform(obstacle))
