"""Per-beam sensor kernels: likelihood-field gather, beam-skip counting, beam model.

Coordinates: the likelihood-field sum takes map-frame particles and base-frame end points in
metres and the map's grid frame (it does the map->grid transform itself, per particle, so a
call has no NumPy work around it); the other kernels take particles in *grid units* (cells) in
the grid frame and beam end points in cells in the base frame. The hot loop does four FMAs, a
clamp into a padded table and one load per beam (Thrun et al., Probabilistic Robotics,
Table 6.3, with the per-cell term precomputed).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _gather(table: np.ndarray, gx: float, gy: float, off: float) -> float:
    h, w = table.shape
    if gx >= 0.0 and gy >= 0.0 and gx < w and gy < h:
        return table[int(gy), int(gx)]
    return off


CHUNK = 256  # particles per work item: their poses and cell indices stay in L1
FAR = 1.0e7  # cells: poses and end points are clamped to +-FAR (NaN -> -FAR), i.e. off the grid
# Not fastmath=True: no-NaN / no-inf flags would let LLVM drop the NaN guard below. Contraction
# (FMA) and the rest are what the vectoriser needs.
_FM = {"contract", "nsz", "arcp", "afn"}


@njit(cache=True, fastmath=_FM)
def _finite_or_far(v: float) -> float:
    if v < FAR and v > -FAR:
        return v
    return FAR if v >= FAR else -FAR  # NaN fails both tests above and lands at -FAR


@njit(cache=True, fastmath=_FM)
def _field_sum_block(particles: np.ndarray, i0: int, i1: int, ends: np.ndarray, frame,
                     padded: np.ndarray, out: np.ndarray) -> None:
    """out[i] for particles i0..i1-1; see sum_field_at_endpoints.

    Per beam two passes over the block: (1) the end point's cell index, computed branch-free
    (the point is clamped into the padded grid, whose one-cell border holds the off-grid
    term), int32 arithmetic: this vectorises on AVX2 (4 lanes) and AVX-512 (8) without needing
    a gather; (2) the loads and the sums, which LLVM turns into vector gathers where its cost
    model allows (AVX-512) and into unrolled scalar loads where it does not (AMD Zen with AVX2,
    where LLVM refuses AVX2 gathers). A single fused loop needs a masked gather with 64-bit
    float-to-int conversions (AVX-512DQ) to vectorise at all; without AVX-512 it ran scalar
    with four data-dependent branches per particle-beam.
    """
    ox, oy, oyaw, inv = frame
    hp, wp = padded.shape
    flat = padded.ravel()
    wf = float(wp)
    xmax = wp - 0.5
    ymax = hp - 0.5
    c0 = math.cos(oyaw)
    s0 = math.sin(oyaw)
    k = i1 - i0
    m = ends.shape[0]
    px = np.empty(k)
    py = np.empty(k)
    c = np.empty(k)
    s = np.empty(k)
    acc = np.zeros(k)
    idx = np.empty(k, dtype=np.int32)
    for j in range(k):
        dx = particles[i0 + j, 0] - ox
        dy = particles[i0 + j, 1] - oy
        # grid frame, shifted by the one-cell border of the padded table
        px[j] = _finite_or_far((c0 * dx + s0 * dy) * inv) + 1.0
        py[j] = _finite_or_far((-s0 * dx + c0 * dy) * inv) + 1.0
        a = particles[i0 + j, 2] - oyaw
        if not (a < FAR and a > -FAR):  # NaN / inf heading: the particle is off the grid
            a = 0.0
            px[j] = -FAR
        c[j] = math.cos(a) * inv
        s[j] = math.sin(a) * inv
    for b in range(m):
        bx = _finite_or_far(ends[b, 0])
        by = _finite_or_far(ends[b, 1])
        for j in range(k):
            gx = min(max(px[j] + c[j] * bx - s[j] * by, 0.5), xmax)
            gy = min(max(py[j] + s[j] * bx + c[j] * by, 0.5), ymax)
            # both >= 0.5, so truncation is floor: cell (ix, iy) -> flat iy * wp + ix, exact
            idx[j] = np.int32(math.trunc(gy) * wf + gx)
        for j in range(k):
            acc[j] += flat[idx[j]]
    for j in range(k):
        out[i0 + j] = acc[j]


@njit(cache=True, parallel=True)
def sum_field_at_endpoints(particles: np.ndarray, endpoints: np.ndarray, frame,
                           padded: np.ndarray, out: np.ndarray) -> None:
    """out[i] = sum_k padded[cell of particle i's beam end point k].

    particles: (N, 3) float64 map-frame poses (m, m, rad).
    endpoints: (M, 2) float64 beam end points in the base frame (m).
    frame: (origin x, origin y, origin yaw, 1 / resolution), the map's grid frame: a point
    lies in cell (floor(gx), floor(gy)) of the grid frame (``OccupancyMap.world_to_grid``).
    padded: (H + 2, W + 2) float32 per-cell term with a one-cell border holding the term for
    end points off the grid (``LikelihoodField.padded``): cell (ix, iy) is padded[iy + 1,
    ix + 1]. Non-finite poses or end points count as off the grid.

    Work is split into chunks of CHUNK particles (one work item each); inside a chunk the loop
    runs beam-major (see _field_sum_block). Results do not depend on the number of threads.
    """
    n = particles.shape[0]
    n_chunks = (n + CHUNK - 1) // CHUNK
    for ch in prange(n_chunks):
        i0 = ch * CHUNK
        _field_sum_block(particles, i0, min(n, i0 + CHUNK), endpoints, frame, padded, out)


@njit(cache=True)
def sum_field_at_endpoints_serial(particles: np.ndarray, endpoints: np.ndarray, frame,
                                  padded: np.ndarray, out: np.ndarray) -> None:
    """sum_field_at_endpoints on the calling thread (no thread-pool launch: for small sets,
    where the launch costs more than a second thread gains). Same results."""
    n = particles.shape[0]
    for i0 in range(0, n, CHUNK):
        _field_sum_block(particles, i0, min(n, i0 + CHUNK), endpoints, frame, padded, out)


@njit(cache=True, parallel=True)
def count_near_endpoints(particles: np.ndarray, endpoints: np.ndarray, dist: np.ndarray,
                         near: float, off_value: float) -> np.ndarray:
    """For each beam k, how many particles put its end point within ``near`` of an obstacle
    (nav2 beam skipping: beams most particles disagree on are skipped)."""
    n = particles.shape[0]
    m = endpoints.shape[0]
    counts = np.zeros(m, dtype=np.int64)
    for k in prange(m):
        bx = endpoints[k, 0]
        by = endpoints[k, 1]
        cnt = 0
        for i in range(n):
            c = math.cos(particles[i, 2])
            s = math.sin(particles[i, 2])
            d = _gather(dist, particles[i, 0] + c * bx - s * by,
                        particles[i, 1] + s * bx + c * by, off_value)
            if d < near:
                cnt += 1
        counts[k] = cnt
    return counts


@njit(cache=True)
def cast_ray(blocked: np.ndarray, skip: np.ndarray, x0: float, y0: float, dx: float,
             dy: float, max_cells: float) -> float:
    """Distance (cells) from (x0, y0) along the unit direction (dx, dy) to where the ray enters
    the first blocked cell, or ``max_cells`` when none is met within it or the ray leaves the
    grid.

    Amanatides & Woo grid traversal ("A fast voxel traversal algorithm", Eurographics 1987),
    exact cell by cell with integer stepping, accelerated by ``skip``: a per-cell distance
    (cells) to the nearest blocked cell centre. Where it exceeds 2 cells the ray leaps
    ``skip - 1.5`` cells, which cannot jump over a blocked cell (the point is within 0.71 of its
    cell centre, a blocked cell extends 0.71 around its own).
    """
    h, w = blocked.shape
    t = 0.0
    inf = np.inf
    while True:
        # (Re)start the traversal at the point at distance t.
        x = x0 + dx * t
        y = y0 + dy * t
        if x < 0.0 or y < 0.0 or x >= w or y >= h:
            return max_cells
        ix = int(x)
        iy = int(y)
        if dx > 0.0:
            step_x, t_dx, t_mx = 1, 1.0 / dx, t + (ix + 1.0 - x) / dx
        elif dx < 0.0:
            step_x, t_dx, t_mx = -1, -1.0 / dx, t + (x - ix) / -dx
        else:
            step_x, t_dx, t_mx = 0, inf, inf
        if dy > 0.0:
            step_y, t_dy, t_my = 1, 1.0 / dy, t + (iy + 1.0 - y) / dy
        elif dy < 0.0:
            step_y, t_dy, t_my = -1, -1.0 / dy, t + (y - iy) / -dy
        else:
            step_y, t_dy, t_my = 0, inf, inf
        leap = False
        while True:
            if blocked[iy, ix]:
                return t
            sk = float(skip[iy, ix])
            if sk > 2.0:
                t_leap = t + sk - 1.5
                # Only leap when it gets farther than the next cell boundary would.
                if t_leap > min(t_mx, t_my):
                    t = t_leap
                    leap = True
                    break
            if t_mx < t_my:
                t = t_mx
                t_mx += t_dx
                ix += step_x
                if ix < 0 or ix >= w:
                    return max_cells
            else:
                t = t_my
                t_my += t_dy
                iy += step_y
                if iy < 0 or iy >= h:
                    return max_cells
            if t >= max_cells:
                return max_cells
        if leap and t >= max_cells:
            return max_cells


@njit(cache=True, parallel=True)
def cast_rays(blocked: np.ndarray, skip: np.ndarray, origins: np.ndarray, angles: np.ndarray,
              max_cells: float) -> np.ndarray:
    """cast_ray for many rays: origins (R, 2) cells, angles (R,) rad -> ranges (R,) cells."""
    r = origins.shape[0]
    out = np.empty(r, dtype=np.float64)
    for j in prange(r):
        out[j] = cast_ray(blocked, skip, origins[j, 0], origins[j, 1], math.cos(angles[j]),
                          math.sin(angles[j]), max_cells)
    return out


@njit(cache=True, parallel=True, fastmath=True)
def beam_model_terms(particles: np.ndarray, laser: np.ndarray, bearings: np.ndarray,
                     ranges: np.ndarray, blocked: np.ndarray, skip: np.ndarray,
                     params: np.ndarray, cubic: bool, out: np.ndarray) -> None:
    """Beam model (Probabilistic Robotics Table 6.1, nav2's BeamModel) per particle.

    particles: (N, 3) grid-frame poses (cells, rad); laser: (2,) laser position in the base
    frame (cells); bearings: (M,) beam directions in the base frame (rad, mount yaw and flip
    applied); ranges: (M,) measured ranges in cells (>= range_max for no return).
    params (densities per metre as nav2 computes them, lengths in cells):
    [z_hit, z_short * lambda_short, z_max, z_rand / range_max_m, 1 / (2 sigma_hit^2),
    lambda_short per cell, range_max].
    out[i] = sum_k pz^3 when ``cubic`` (nav2) else sum_k log pz.
    """
    z_hit, short_gain, z_max, rand_term = params[0], params[1], params[2], params[3]
    inv2s2, lam, rmax = params[4], params[5], params[6]
    n = particles.shape[0]
    m = bearings.shape[0]
    for i in prange(n):
        c = math.cos(particles[i, 2])
        s = math.sin(particles[i, 2])
        ox = particles[i, 0] + c * laser[0] - s * laser[1]
        oy = particles[i, 1] + s * laser[0] + c * laser[1]
        acc = 0.0
        for k in range(m):
            a = particles[i, 2] + bearings[k]
            expected = cast_ray(blocked, skip, ox, oy, math.cos(a), math.sin(a), rmax)
            z = ranges[k]
            dz = z - expected
            pz = z_hit * math.exp(-dz * dz * inv2s2)
            if z < expected:
                pz += short_gain * math.exp(-lam * z)
            if z >= rmax:
                pz += z_max
            else:
                pz += rand_term
            if cubic:
                acc += pz * pz * pz
            else:
                acc += math.log(pz) if pz > 1e-300 else -690.0
        out[i] = acc
