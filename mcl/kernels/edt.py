"""Exact Euclidean distance transform (Felzenszwalb & Huttenlocher, "Distance Transforms of
Sampled Functions", Theory of Computing 8, 2012), parallel over rows and columns.

scipy.ndimage.distance_transform_edt gives the same numbers (it is the reference in the tests)
but is single-threaded and holds the GIL: about 7 s for a 12000 x 4000 map here; this takes a
fraction of that on two cores.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, parallel=True)
def _columns_sq(obstacle: np.ndarray, big: float) -> np.ndarray:
    """Squared 1-D distance (cells) to the nearest obstacle along each column."""
    h, w = obstacle.shape
    out = np.empty((h, w), dtype=np.float64)
    for x in prange(w):
        d = big
        for y in range(h):
            if obstacle[y, x]:
                d = 0.0
            else:
                d = d + 1.0 if d < big else big
            out[y, x] = d
        d = big
        for y in range(h - 1, -1, -1):
            if obstacle[y, x]:
                d = 0.0
            else:
                d = d + 1.0 if d < big else big
            if d < out[y, x]:
                out[y, x] = d
        for y in range(h):
            out[y, x] = out[y, x] * out[y, x]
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


def distance_transform(obstacle: np.ndarray) -> np.ndarray:
    """Euclidean distance (in cells, float64) from each cell centre to the nearest obstacle
    cell centre. ``obstacle``: bool (H, W). Cells farther than the map diagonal (no obstacle at
    all) get a value larger than the diagonal."""
    obstacle = np.ascontiguousarray(obstacle, dtype=np.bool_)
    h, w = obstacle.shape
    big = float(h + w + 1)
    sq = _columns_sq(obstacle, big)
    _rows_envelope(sq)
    return np.sqrt(sq)
