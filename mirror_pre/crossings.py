"""Rays against mirror segments, the geometry the steps share: where a ray meets a segment
(_ray_segment), the beams that can cross one (beam_span, span_beams), the nearest crossing
per beam (nearest_crossings; explain_beams: the beams a tracked mirror explains), the ray
walk reflecting at segments (_trace, trace_ray, trace_ray_masked) and the beams meeting a
segment's surface or passing it (surface_hits: the tracks' surface evidence). The crossing
test that folds beams is in :mod:`mirror_pre.folding`. A scan's beams travel as
:class:`Beams`, a ray as (x, y, dx, dy, length). Conventions in :mod:`mirror_pre.gaps`.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from .common import EPS, TWO_PI

ALL_SEGMENTS = np.zeros(0, dtype=np.bool_)  # "every segment" for nearest_crossings
NO_BG = np.zeros(3)  # beam geometry unknown: every beam is tested (beam_span)
#: a scan's beams (robot frame): ranges (n,), which returned (n,) bool, unit directions
#: (n, 2) and the sensor position
Beams = namedtuple("Beams", ["ranges", "valid", "u", "laser_x", "laser_y"])
#: the surface evidence's test: a beam returns from the surface within ``tol``, at an
#: incidence with cos in [cos_min, cos_max], on the segment less ``shrink`` of its length at
#: both ends
SurfaceOptions = namedtuple("SurfaceOptions", ["tol", "cos_min", "cos_max", "shrink"])


@njit(cache=True, inline="always")
def _ray_segment(ux: float, uy: float, wx: float, wy: float, ex: float, ey: float,
                 eps: float) -> tuple[float, float]:
    """Where the ray from the laser along (ux, uy) meets the segment a + v (ex, ey), with
    w = a - laser: (t along the ray, v along the segment); (inf, -1) when parallel (|det| <
    eps)."""
    den = ux * ey - uy * ex
    if abs(den) < eps:
        return np.inf, -1.0
    return (wx * ey - wy * ex) / den, (wx * uy - wy * ux) / den


@njit(cache=True)
def beam_span(seg, laser, bg: np.ndarray, n: int):
    """The beams (of n) whose rays from ``laser`` (lx, ly) can cross segment ``seg`` = (ax,
    ay, bx, by): for a full-turn uniform scan (bg = (b0, inc, 1)) those with bearings within
    the angle the segment spans from the laser, two beams more either side (the bearings are
    uniform to 1e-6 of the increment), as two ranges [s0, e0) and [s1, e1) in increasing
    order of beam; all beams otherwise (and when the segment spans nearly half a turn or
    more, or passes the laser)."""
    if bg[2] == 0.0:
        return 0, n, 0, 0
    ax, ay, bx, by = seg
    lx, ly = laser
    a1 = math.atan2(ay - ly, ax - lx)
    a2 = math.atan2(by - ly, bx - lx)
    d = a2 - a1
    if d >= math.pi:
        d -= TWO_PI
    elif d < -math.pi:
        d += TWO_PI
    if abs(d) >= math.pi - 1e-3 or ((ax - lx) ** 2 + (ay - ly) ** 2) < 1e-18 \
            or ((bx - lx) ** 2 + (by - ly) ** 2) < 1e-18:
        return 0, n, 0, 0
    start = a1 if d >= 0.0 else a2
    span = abs(d)
    b0 = bg[0]
    inc = bg[1]
    if inc > 0.0:
        rel = start - b0
    else:
        rel = b0 - (start + span)
    while rel < 0.0:
        rel += TWO_PI
    while rel >= TWO_PI:
        rel -= TWO_PI
    lo = rel / abs(inc)
    k_lo = int(math.floor(lo)) - 2
    k_hi = int(math.ceil(lo + span / abs(inc))) + 3  # exclusive
    if k_hi - k_lo >= n:
        return 0, n, 0, 0
    if k_lo < 0:
        return 0, k_hi, k_lo + n, n
    if k_hi > n:
        return 0, k_hi - n, k_lo, n
    return k_lo, k_hi, 0, 0


@njit(cache=True)
def nearest_crossings(segs: np.ndarray, use: np.ndarray, beams, bg: np.ndarray, window,
                      tb: np.ndarray, best: np.ndarray) -> None:
    """Per beam of ``beams`` (Beams; its directions and sensor) the nearest crossing, closer
    than ``tb[k]``, of the segments (``use[s]``; all when ``use`` is empty) at a segment
    parameter in window = (v_lo, v_hi, eps) (rays within eps of parallel do not cross):
    updates ``tb`` (range) and ``best`` (segment) in place, testing per segment only the
    beams beam_span gives."""
    u = beams.u
    lx = beams.laser_x
    ly = beams.laser_y
    v_lo, v_hi, eps = window
    n = tb.shape[0]
    for s in range(segs.shape[0]):
        if use.shape[0] > 0 and not use[s]:
            continue
        ax = segs[s, 0]
        ay = segs[s, 1]
        ex = segs[s, 2] - ax
        ey = segs[s, 3] - ay
        wx = ax - lx
        wy = ay - ly
        s0, e0, s1, e1 = beam_span((ax, ay, segs[s, 2], segs[s, 3]), (lx, ly), bg, n)
        for part in range(2):
            for k in range(s0 if part == 0 else s1, e0 if part == 0 else e1):
                t, v = _ray_segment(u[k, 0], u[k, 1], wx, wy, ex, ey, eps)
                if t <= 0.0 or t >= tb[k]:
                    continue
                if v < v_lo or v > v_hi:
                    continue
                tb[k] = t
                best[k] = s


@njit(cache=True)
def span_beams(s0: int, e0: int, s1: int, e1: int) -> np.ndarray:
    """The beams of beam_span's two ranges, in order."""
    out = np.empty(e0 - s0 + e1 - s1, dtype=np.int64)
    m = 0
    for k in range(s0, e0):
        out[m] = k
        m += 1
    for k in range(s1, e1):
        out[m] = k
        m += 1
    return out


@njit(cache=True)
def explain_beams(beams, segs: np.ndarray, use: np.ndarray, tol: float, bg: np.ndarray,
                  out_q: np.ndarray, out_t: np.ndarray) -> int:
    """The beams (Beams) a tracked mirror explains: per beam the nearest of the segments with
    ``use[s]`` its ray crosses at least ``tol`` before its return (anywhere, for a no-return
    beam; the first of equals). ``out_q`` the segment (-1 none), ``out_t`` the range to the
    crossing (the range folded to the mirror surface; r[k] where none). ``bg``: see
    beam_span. Returns how many beams cross."""
    r = beams.ranges
    valid = beams.valid
    n = r.shape[0]
    tb = np.empty(n)
    for k in range(n):
        tb[k] = r[k] - tol if valid[k] else np.inf
        out_q[k] = -1
    nearest_crossings(segs, use, beams, bg, (0.0, 1.0, 1e-12), tb, out_q)
    cnt = 0
    for k in range(n):
        if out_q[k] >= 0:
            out_t[k] = tb[k]
            cnt += 1
        else:
            out_t[k] = r[k]
    return cnt


@njit(cache=True, inline="always")
def reflect_dir(segs: np.ndarray, s: int, dx: float, dy: float) -> tuple[float, float]:
    """The direction (dx, dy) reflected at segment s (mirror symmetry about its line)."""
    ex = segs[s, 2] - segs[s, 0]
    ey = segs[s, 3] - segs[s, 1]
    ln = math.sqrt(ex * ex + ey * ey)
    nx = -ey / ln
    ny = ex / ln
    dn = dx * nx + dy * ny
    return dx - 2.0 * dn * nx, dy - 2.0 * dn * ny


@njit(cache=True, inline="always")
def _trace(ray, segs: np.ndarray, use: np.ndarray, masked: bool, skip: int,
           max_bounces: int):
    """The reflecting ray walk behind trace_ray / trace_ray_masked: with ``masked`` only the
    segments with use[s] count. Returns (end x, end y, bounces, last segment)."""
    px, py, dx, dy, remaining = ray
    bounces = 0
    last = skip
    for _ in range(max_bounces + 1):
        tbest = remaining
        best = -1
        for s in range(segs.shape[0]):
            if s == last or (masked and not use[s]):
                continue
            ax = segs[s, 0]
            ay = segs[s, 1]
            ex = segs[s, 2] - ax
            ey = segs[s, 3] - ay
            den = dx * ey - dy * ex
            if abs(den) < EPS:
                continue
            wx = ax - px
            wy = ay - py
            tn = wx * ey - wy * ex
            # t = tn / den <= 0 without the division: behind the ray (NaN goes on to it)
            if tn == 0.0 or (tn < 0.0 and den > 0.0) or (tn > 0.0 and den < 0.0):
                continue
            t = tn / den
            if t <= 1e-6 or t >= tbest:
                continue
            v = (wx * dy - wy * dx) / den
            if v < 0.0 or v > 1.0:
                continue
            tbest = t
            best = s
        if best < 0 or bounces >= max_bounces:
            break
        px += tbest * dx
        py += tbest * dy
        remaining -= tbest
        dx, dy = reflect_dir(segs, best, dx, dy)
        bounces += 1
        last = best
    return px + remaining * dx, py + remaining * dy, bounces, last


@njit(cache=True)
def trace_ray(ray, segs: np.ndarray, skip: int, max_bounces: int):
    """Follow ``ray`` = (ox, oy, dx, dy, length), of ``length`` from (ox, oy) along the unit
    (dx, dy), reflecting at any of ``segs`` it crosses (not segment ``skip`` first). Returns
    the end point, the bounces made and the index of the last segment reflected at (-1
    none)."""
    return _trace(ray, segs, np.empty(0, dtype=np.bool_), False, skip, max_bounces)


@njit(cache=True)
def surface_hits(beams, segs: np.ndarray, opt, bg: np.ndarray, out_surface: np.ndarray,
                 out_through: np.ndarray) -> None:
    """Per segment: beams (Beams) whose ray meets its inner part (opt: SurfaceOptions;
    opt.shrink of its length cut at both ends) at an incidence with cos in [opt.cos_min,
    opt.cos_max] and return there (within opt.tol: the surface reflects diffusely, a wall)
    or pass it (more than opt.tol beyond, or no return: consistent with a mirror). Nearest
    segment per beam only (the first of equals). ``bg``: see beam_span."""
    r = beams.ranges
    valid = beams.valid
    u = beams.u
    tol = opt.tol
    cos_min = opt.cos_min
    cos_max = opt.cos_max
    shrink = opt.shrink
    n = r.shape[0]
    ns = segs.shape[0]
    for s in range(ns):
        out_surface[s] = 0
        out_through[s] = 0
    tb = np.full(n, np.inf)
    best = np.full(n, -1, dtype=np.int64)
    # a copy: mutable like the other callers' arrays (a global is a read-only constant), so
    # nearest_crossings compiles once
    nearest_crossings(segs, ALL_SEGMENTS.copy(), beams, bg, (shrink, 1.0 - shrink, EPS), tb,
                      best)
    for k in range(n):
        s = best[k]
        if s < 0:
            continue
        ex = segs[s, 2] - segs[s, 0]
        ey = segs[s, 3] - segs[s, 1]
        ln = math.sqrt(ex * ex + ey * ey)
        bcos = abs(u[k, 0] * (-ey / ln) + u[k, 1] * (ex / ln))
        if bcos < cos_min or bcos > cos_max:
            continue
        if not valid[k] or r[k] > tb[k] + tol:
            out_through[s] += 1
        elif abs(r[k] - tb[k]) <= tol:
            out_surface[s] += 1


@njit(cache=True)
def trace_ray_masked(ray, segs: np.ndarray, use: np.ndarray, max_bounces: int,
                     skip: int = -1):
    """trace_ray over the segments with use[s] only (not ``skip`` for the first leg);
    returns the end point."""
    x, y, _, _ = _trace(ray, segs, use, True, skip, max_bounces)
    return x, y
