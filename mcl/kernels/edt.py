"""Exact Euclidean distance transform (Felzenszwalb & Huttenlocher, "Distance Transforms of
Sampled Functions", Theory of Computing 8, 2012); parallel over column blocks and rows for
large maps.

scipy.ndimage.distance_transform_edt gives the same numbers (it is the reference in the tests)
but is single-threaded and holds the GIL: about 7 s for a 12000 x 4000 map here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_BLOCK = 64  # columns per work item: the column pass then reads rows contiguously
# Maps of fewer cells take the serial drivers (a 384 x 384 map: ~2 ms); only larger ones
# compile the parallel ones (a parfor costs ~1 s of JIT on a fresh install, each).
PARALLEL_MIN_CELLS = 1 << 20


@njit(cache=True)
def _columns_block(obstacle: np.ndarray, big: float, out: np.ndarray, x0: int, x1: int) -> None:
    """Squared 1-D distance (cells) to the nearest obstacle along columns x0..x1-1."""
    h = obstacle.shape[0]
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


@njit(cache=True)
def _row_envelope(f: np.ndarray, y: int, v: np.ndarray, z: np.ndarray) -> None:
    """In place: lower envelope of parabolas along row y (FH Algorithm 1); v, z scratch of
    W and W + 1 entries."""
    w = f.shape[1]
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


@njit(cache=True)
def _edt_serial(obstacle: np.ndarray, big: float) -> np.ndarray:
    h, w = obstacle.shape
    out = np.empty((h, w), dtype=np.float64)
    for x0 in range(0, w, _BLOCK):
        _columns_block(obstacle, big, out, x0, min(w, x0 + _BLOCK))
    v = np.empty(w, dtype=np.int64)
    z = np.empty(w + 1, dtype=np.float64)
    for y in range(h):
        _row_envelope(out, y, v, z)
    return out


@njit(cache=True, parallel=True)
def _edt_parallel(obstacle: np.ndarray, big: float) -> np.ndarray:
    """_edt_serial over column blocks, then rows, in parallel (same numbers)."""
    h, w = obstacle.shape
    out = np.empty((h, w), dtype=np.float64)
    n_blocks = (w + _BLOCK - 1) // _BLOCK
    for b in prange(n_blocks):
        _columns_block(obstacle, big, out, b * _BLOCK, min(w, (b + 1) * _BLOCK))
    for y in prange(h):
        _row_envelope(out, y, np.empty(w, dtype=np.int64), np.empty(w + 1, dtype=np.float64))
    return out


def lut_gather(index: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """out[y, x] = lut[index[y, x]] as float32 (a per-cell table from a per-distance one).
    NumPy's take: ~0.1 s for 48 M cells, and nothing to compile."""
    return np.asarray(lut, dtype=np.float32).take(index)


def squared_distance_transform(obstacle: np.ndarray) -> np.ndarray:
    """Squared Euclidean distance (cells^2, float64, exact integers) from each cell centre to
    the nearest obstacle cell centre; without any obstacle, values beyond the map diagonal."""
    obstacle = np.ascontiguousarray(obstacle, dtype=np.bool_)
    h, w = obstacle.shape
    big = float(h + w + 1)
    edt = _edt_parallel if h * w >= PARALLEL_MIN_CELLS else _edt_serial
    return edt(obstacle, big)


def capped_distance_index(obstacle: np.ndarray, cap_cells: float) -> tuple[np.ndarray, int]:
    """(int32 index of the squared distance per cell, capped; the cap index). Index k <= cap
    means distance sqrt(k) cells; cap + 1 means "beyond cap_cells". Per-cell quantities are then
    ``lut_gather(index, lut)`` with a lut of cap + 2 entries."""
    cap_sq = int(np.floor(cap_cells * cap_cells))
    sq = squared_distance_transform(obstacle)
    np.minimum(sq, cap_sq + 1, out=sq)  # exact integers: the cast below is exact too
    return sq.astype(np.int32), cap_sq


def distance_transform(obstacle: np.ndarray) -> np.ndarray:
    """Euclidean distance (in cells, float64) from each cell centre to the nearest obstacle
    cell centre. ``obstacle``: bool (H, W). Cells farther than the map diagonal (no obstacle at
    all) get a value larger than the diagonal."""
    return np.sqrt(squared_distance_transform(obstacle))


@njit(cache=True)
def _sift_up(key, cell, src, hole, k, c, s):
    """std::__push_heap: move the hole up to where (k, c, s) belongs (a max-heap by priority,
    smaller key = higher priority) and put it there."""
    while hole > 0:
        parent = (hole - 1) // 2
        if not key[parent] > k:  # std::less on nav2's CellData: a < b iff a.dist > b.dist
            break
        key[hole] = key[parent]
        cell[hole] = cell[parent]
        src[hole] = src[parent]
        hole = parent
    key[hole] = k
    cell[hole] = c
    src[hole] = s


@njit(cache=True)
def _heap_push(key, cell, src, n, k, c, s):
    """std::push_heap of (k, c, s) onto the n entries."""
    _sift_up(key, cell, src, n, k, c, s)


@njit(cache=True)
def _heap_pop(key, cell, src, n):
    """std::pop_heap (libstdc++ __adjust_heap then __push_heap) on n > 0 entries."""
    last = n - 1
    k, c, s = key[last], cell[last], src[last]
    length = last
    hole = 0
    child = 0
    while child < (length - 1) // 2:
        child = 2 * (child + 1)
        if key[child] > key[child - 1]:  # comp(first[right], first[left]): left wins
            child -= 1
        key[hole] = key[child]
        cell[hole] = cell[child]
        src[hole] = src[child]
        hole = child
    if (length & 1) == 0 and child == (length - 2) // 2:
        child = 2 * (child + 1)
        key[hole] = key[child - 1]
        cell[hole] = cell[child - 1]
        src[hole] = src[child - 1]
        hole = child - 1
    _sift_up(key, cell, src, hole, k, c, s)


@njit(cache=True)
def nav2_wavefront_index(occupied: np.ndarray, resolution: float, max_dist: float
                         ) -> tuple[np.ndarray, int]:
    """nav2_amcl's distance field (map_update_cspace), as (int32 squared-distance index per
    cell, cap index) like :func:`capped_distance_index`.

    nav2 does not compute the nearest obstacle: a wavefront from all occupied cells (a
    priority queue by distance, 4-neighbour expansion) gives each cell the distance to the
    obstacle cell whose front reached it first, which over-estimates the true distance in
    some cells (8 % of the cells of the quickmcl lab map). This reproduces it step for step,
    queue order and ties included (libstdc++'s binary heap, obstacles pushed column by column,
    neighbours pushed before the current cell is popped), so that a comparison with nav2_amcl
    can use its exact field. Distances beyond int(max_dist / resolution) cells are not
    propagated (index cap + 1, "at the cap"); cap = int(max_dist / resolution)^2.
    """
    h, w = occupied.shape
    radius = int(max_dist / resolution)
    cap_sq = radius * radius
    index = np.full((h, w), cap_sq + 1, dtype=np.int32)
    marked = np.zeros((h, w), dtype=np.uint8)
    n_cells = h * w
    key = np.empty(n_cells + 1, dtype=np.float32)
    cell = np.empty(n_cells + 1, dtype=np.int64)
    src = np.empty(n_cells + 1, dtype=np.int64)
    n = 0
    for i in range(w):  # nav2: for i in size_x, for j in size_y
        for j in range(h):
            if occupied[j, i]:
                index[j, i] = 0
                marked[j, i] = 1
                _heap_push(key, cell, src, n, np.float32(0.0), j * w + i, j * w + i)
                n += 1
    while n > 0:
        cj = cell[0] // w
        ci = cell[0] - cj * w
        sj = src[0] // w
        si = src[0] - sj * w
        s0 = src[0]
        for step in range(4):
            if step == 0:
                ni, nj = ci - 1, cj
                ok = ci > 0
            elif step == 1:
                ni, nj = ci, cj - 1
                ok = cj > 0
            elif step == 2:
                ni, nj = ci + 1, cj
                ok = ci < w - 1
            else:
                ni, nj = ci, cj + 1
                ok = cj < h - 1
            if not ok or marked[nj, ni]:
                continue
            di = abs(ni - si)
            dj = abs(nj - sj)
            if di > radius + 1 or dj > radius + 1:
                continue  # beyond nav2's cached table; its distance exceeds the radius anyway
            d2 = di * di + dj * dj
            dist = math.sqrt(d2)
            if dist > radius:
                continue
            index[nj, ni] = d2
            marked[nj, ni] = 1
            _heap_push(key, cell, src, n, np.float32(dist * resolution), nj * w + ni, s0)
            n += 1
        _heap_pop(key, cell, src, n)
        n -= 1
    return index, cap_sq
