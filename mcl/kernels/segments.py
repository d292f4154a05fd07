"""Ray casting against a vector world: line segments with materials, circles and an occupancy
grid, with specular mirrors and transmitting glass (the simulator's lidar physics).

Coordinates: everything comes in *grid units* (cells) in the grid frame of the occupancy map,
like :func:`mcl.kernels.sensor.cast_ray` (which is reused for the grid part), so grid ranges
here are bit-identical to the grid caster's. The caller converts from the map frame.

Material codes (``mcl.sim.MATERIALS`` names them): -1 none, 0 grid cell, 1 wall,
2 mirror, 3 glass, 4 object (an unmapped circle). Kernels use the literals.

World arrays:
  segs (S, 6) float64: x1, y1, x2, y2 (cells), material code, transmission probability (glass);
  circles (C, 3) float64: x, y, radius (cells);
  blocked (H, W) uint8 / skip (H, W) float32: the grid and its skip distances as for
  ``cast_ray`` (a 1 x 1 free grid casts against no grid);
  params (5,) float64: normal_return_rad, max_bounces, footprint half width (rad), sub-rays per
  footprint (<= 1: a thin beam), edge tolerance (cells).

Physics per ray (nearest hit wins among segments, circles and grid cells; segments are
two-sided):
  mirror: incidence (angle between ray and surface normal) below normal_return_rad returns the
  surface itself; else the ray reflects, r = d - 2 (d.n) n, and continues from the hit point
  with the path length accumulating; meeting a mirror after max_bounces reflections returns
  nothing. glass: the k-th glass pane met uses uniform u[k] (randomness passed in, so kernels
  are pure): u < transmission passes straight through, else the pane returns. wall, grid
  cell, object: return. The incidence at a grid cell is that of the cell face entered (so a
  diagonal wall in a grid reads as its stair steps).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .sensor import cast_ray


@njit(cache=True)
def cast_world_ray(x0: float, y0: float, dx: float, dy: float, max_cells: float,
                   segs: np.ndarray, circles: np.ndarray, blocked: np.ndarray,
                   skip: np.ndarray, normal_return: float, max_bounces: int, u: np.ndarray):
    """One ray from (x0, y0) along the unit direction (dx, dy), total path up to ``max_cells``.

    Returns (range, incidence, hit_x, hit_y, bounces, first_material, first_segment,
    final_material): range in cells along the whole path (inf: no return); incidence (rad) at
    the last surface met (NaN if none); the true hit point of the return (cells, NaN if none);
    mirror reflections made; material of the first surface met (-1 none); index of the first
    surface if a segment, else -1; material of the last surface met (-1 none).
    """
    eps = 1e-9
    px = x0
    py = y0
    total = 0.0
    remaining = max_cells
    bounces = 0
    first_mat = -1
    first_seg = -1
    final_mat = -1
    last_seg = -1
    n_glass = 0
    nu = u.shape[0]
    inc = np.nan
    while remaining > eps:
        tbest = remaining
        kind = -1
        idx = -1
        nx = 0.0
        ny = 0.0
        for s in range(segs.shape[0]):
            if s == last_seg:
                continue
            ax = segs[s, 0]
            ay = segs[s, 1]
            ex = segs[s, 2] - ax
            ey = segs[s, 3] - ay
            den = dx * ey - dy * ex
            if den == 0.0:
                continue
            wx = ax - px
            wy = ay - py
            t = (wx * ey - wy * ex) / den
            if t <= eps or t >= tbest:
                continue
            v = (wx * dy - wy * dx) / den
            if v < 0.0 or v > 1.0:
                continue
            tbest = t
            kind = int(segs[s, 4])
            idx = s
            ln = math.sqrt(ex * ex + ey * ey)
            nx = -ey / ln
            ny = ex / ln
        for c in range(circles.shape[0]):
            cx = circles[c, 0]
            cy = circles[c, 1]
            rad = circles[c, 2]
            ox = px - cx
            oy = py - cy
            cc = ox * ox + oy * oy - rad * rad
            if cc <= 0.0:  # the ray starts inside: the object is ignored
                continue
            b = ox * dx + oy * dy
            if b >= 0.0:
                continue
            disc = b * b - cc
            if disc < 0.0:
                continue
            t = -b - math.sqrt(disc)
            if t <= eps or t >= tbest:
                continue
            tbest = t
            kind = 4
            idx = -1
            nx = (px + t * dx - cx) / rad
            ny = (py + t * dy - cy) / rad
        tg = cast_ray(blocked, skip, px, py, dx, dy, tbest)
        if tg < tbest:
            tbest = tg
            kind = 0
            idx = -1
            hx = px + tg * dx
            hy = py + tg * dy
            # The ray entered the blocked cell through an x face (hx integral) or a y face.
            if abs(hx - round(hx)) < abs(hy - round(hy)):
                nx = 1.0
                ny = 0.0
            else:
                nx = 0.0
                ny = 1.0
        if kind == -1:
            break
        hx = px + tbest * dx
        hy = py + tbest * dy
        dn = dx * nx + dy * ny
        inc = math.acos(min(abs(dn), 1.0))
        final_mat = kind
        if first_mat == -1:
            first_mat = kind
            first_seg = idx
        if kind == 2:  # mirror
            if inc < normal_return:
                return total + tbest, inc, hx, hy, bounces, first_mat, first_seg, kind
            if bounces >= max_bounces:
                break
            rx = dx - 2.0 * dn * nx
            ry = dy - 2.0 * dn * ny
            ln = math.sqrt(rx * rx + ry * ry)
            dx = rx / ln
            dy = ry / ln
            total += tbest
            remaining -= tbest
            px = hx
            py = hy
            bounces += 1
            last_seg = idx
            continue
        if kind == 3:  # glass
            ug = u[n_glass % nu] if nu > 0 else 1.0
            n_glass += 1
            if ug < segs[idx, 5]:
                total += tbest
                remaining -= tbest
                px = hx
                py = hy
                last_seg = idx
                continue
        return total + tbest, inc, hx, hy, bounces, first_mat, first_seg, kind
    return np.inf, inc, np.nan, np.nan, bounces, first_mat, first_seg, final_mat


@njit(cache=True)
def cast_beam(x0: float, y0: float, a: float, max_cells: float, segs: np.ndarray,
              circles: np.ndarray, blocked: np.ndarray, skip: np.ndarray, params: np.ndarray,
              u: np.ndarray):
    """One beam at angle ``a`` (rad, grid frame): cast_world_ray, or with a footprint
    (params[3] > 1 sub-rays) the mixed-pixel range; same returns as cast_world_ray."""
    normal_return = params[0]
    max_bounces = int(params[1])
    half_w = params[2]
    n_sub = int(params[3])
    edge_tol = params[4]
    r, inc, hx, hy, nb, fm, fs, lm = cast_world_ray(
        x0, y0, math.cos(a), math.sin(a), max_cells, segs, circles, blocked, skip,
        normal_return, max_bounces, u)
    if n_sub <= 1 or half_w <= 0.0:
        return r, inc, hx, hy, nb, fm, fs, lm
    tan_cap = math.tan(85.0 * math.pi / 180.0)
    zs = np.empty(n_sub)
    incs = np.empty(n_sub)
    mid = n_sub // 2
    for i in range(n_sub):
        if i == mid and n_sub % 2 == 1:
            zs[i] = r
            incs[i] = inc
            continue
        b = a + half_w * (2.0 * i / (n_sub - 1) - 1.0)
        zi, ii, _, _, _, _, _, _ = cast_world_ray(
            x0, y0, math.cos(b), math.sin(b), max_cells, segs, circles, blocked, skip,
            normal_return, max_bounces, u)
        zs[i] = zi
        incs[i] = ii
    delta = 2.0 * half_w / (n_sub - 1)
    edge = False
    for i in range(n_sub - 1):
        fa = math.isfinite(zs[i])
        fb = math.isfinite(zs[i + 1])
        if fa != fb:
            edge = True
            break
        if fa:
            ti = max(incs[i], incs[i + 1])
            ta = math.tan(ti) if ti < 85.0 * math.pi / 180.0 else tan_cap
            allow = edge_tol + 2.0 * min(zs[i], zs[i + 1]) * delta * ta
            if abs(zs[i] - zs[i + 1]) > allow:
                edge = True
                break
    if edge:
        acc = 0.0
        cnt = 0
        for i in range(n_sub):
            if math.isfinite(zs[i]):
                acc += zs[i]
                cnt += 1
        r = acc / cnt if cnt > 0 else np.inf
    return r, inc, hx, hy, nb, fm, fs, lm


@njit(cache=True, inline="always")
def _cast_into(j, origins, angles, max_cells, segs, circles, blocked, skip, params, uniforms,
               out_f, out_i):
    """Ray j of a batch: cast_beam, results into row j of out_f / out_i."""
    r, inc, hx, hy, nb, fm, fs, lm = cast_beam(
        origins[j, 0], origins[j, 1], angles[j], max_cells, segs, circles, blocked, skip,
        params, uniforms[j])
    out_f[j, 0] = r
    out_f[j, 1] = inc
    out_f[j, 2] = hx
    out_f[j, 3] = hy
    out_i[j, 0] = nb
    out_i[j, 1] = fm
    out_i[j, 2] = fs
    out_i[j, 3] = lm


@njit(cache=True)
def cast_world_rays(origins: np.ndarray, angles: np.ndarray, max_cells: float,
                    segs: np.ndarray, circles: np.ndarray, blocked: np.ndarray,
                    skip: np.ndarray, params: np.ndarray, uniforms: np.ndarray,
                    out_f: np.ndarray, out_i: np.ndarray) -> None:
    """cast_beam for R rays: origins (R, 2) cells, angles (R,) rad in the grid frame,
    uniforms (R, K) in [0, 1) for the glass draws (K may be 0: glass is then opaque).

    out_f (R, 4) float64: range (cells, inf = no return), incidence (rad), hit x, hit y (cells);
    out_i (R, 4) int64: bounces, first material, first segment, final material.

    Serial: one scan (hundreds of rays) is far below the cost of waking threads; see
    cast_world_rays_parallel for large batches.

    Footprint (mixed pixels): with params[3] = n > 1 sub-rays spread evenly over
    [angle - w, angle + w] (w = params[2]; the middle one is the centre ray), a beam whose
    footprint holds a depth edge returns the mean range of its returning sub-rays (energy
    weighted mixing of foreground and background; a footprint partly on nothing returns its
    returning part). An edge lies between neighbouring sub-rays when one returns and the other
    does not, or their ranges differ by more than params[4] + 2 z delta tan(min(incidence,
    85 deg)) (what a plane at that incidence allows over their angle delta). Bounces, materials
    and incidence stay those of the centre ray.
    """
    for j in range(origins.shape[0]):
        _cast_into(j, origins, angles, max_cells, segs, circles, blocked, skip, params,
                   uniforms, out_f, out_i)


@njit(cache=True, parallel=True)
def cast_world_rays_parallel(origins: np.ndarray, angles: np.ndarray, max_cells: float,
                             segs: np.ndarray, circles: np.ndarray, blocked: np.ndarray,
                             skip: np.ndarray, params: np.ndarray, uniforms: np.ndarray,
                             out_f: np.ndarray, out_i: np.ndarray) -> None:
    """cast_world_rays with the rays spread over threads (large batches)."""
    for j in prange(origins.shape[0]):
        _cast_into(j, origins, angles, max_cells, segs, circles, blocked, skip, params,
                   uniforms, out_f, out_i)
