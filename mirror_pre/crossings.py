"""numba kernels of rays against mirror segments: where a ray meets a segment
(_ray_segment), the beams that can cross one (beam_span, _span_beams), the nearest crossing
per beam (_nearest_crossings; explain_beams), the ray walk reflecting at segments (_trace,
trace_ray, trace_ray_masked), the crossing test and folding (method step 6: cross_segments,
_cross, fold_beams, surface_from_segments) and the beams meeting a segment's surface or
passing it (surface_hits).
Conventions in :mod:`mirror_pre.kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kernels_common import EPS, TWO_PI

_ALL = np.zeros(0, dtype=np.bool_)  # "every segment" for _nearest_crossings
NO_BG = np.zeros(3)  # beam geometry unknown: every beam is tested (beam_span)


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
def beam_span(ax: float, ay: float, bx: float, by: float, lx: float, ly: float,
              bg: np.ndarray, n: int):
    """The beams whose rays can cross segment a-b: for a full-turn uniform scan (bg = (b0,
    inc, 1)) those with bearings within the angle the segment spans from the laser, two
    beams more either side (the bearings are uniform to 1e-6 of the increment), as two
    ranges [s0, e0) and [s1, e1) in increasing order of beam; all beams otherwise (and when
    the segment spans nearly half a turn or more, or passes the laser)."""
    if bg[2] == 0.0:
        return 0, n, 0, 0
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
def _nearest_crossings(segs: np.ndarray, use: np.ndarray, u: np.ndarray, lx: float, ly: float,
                       bg: np.ndarray, v_lo: float, v_hi: float, eps: float, tb: np.ndarray,
                       best: np.ndarray) -> None:
    """Per beam the nearest crossing, closer than ``tb[k]``, of the segments (``use[s]``; all
    when ``use`` is empty) at a segment parameter in [v_lo, v_hi]: updates ``tb`` (range) and
    ``best`` (segment) in place, testing per segment only the beams beam_span gives."""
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
        s0, e0, s1, e1 = beam_span(ax, ay, segs[s, 2], segs[s, 3], lx, ly, bg, n)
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
def _span_beams(s0: int, e0: int, s1: int, e1: int) -> np.ndarray:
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
def explain_beams(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float, ly: float,
                  segs: np.ndarray, use: np.ndarray, tol: float, bg: np.ndarray,
                  out_q: np.ndarray, out_t: np.ndarray) -> int:
    """The beams a tracked mirror explains: per beam the nearest of the segments with
    ``use[s]`` its ray crosses at least ``tol`` before its return (anywhere, for a no-return
    beam; the first of equals). ``out_q`` the segment (-1 none), ``out_t`` the range to the
    crossing (the range folded to the mirror surface; r[k] where none). ``bg``: see
    beam_span. Returns how many beams cross."""
    n = r.shape[0]
    tb = np.empty(n)
    for k in range(n):
        tb[k] = r[k] - tol if valid[k] else np.inf
        out_q[k] = -1
    _nearest_crossings(segs, use, u, lx, ly, bg, 0.0, 1.0, 1e-12, tb, out_q)
    cnt = 0
    for k in range(n):
        if out_q[k] >= 0:
            out_t[k] = tb[k]
            cnt += 1
        else:
            out_t[k] = r[k]
    return cnt


@njit(cache=True, inline="always")
def _reflect_dir(segs: np.ndarray, s: int, dx: float, dy: float) -> tuple[float, float]:
    """The direction (dx, dy) reflected at segment s (mirror symmetry about its line)."""
    ex = segs[s, 2] - segs[s, 0]
    ey = segs[s, 3] - segs[s, 1]
    ln = math.sqrt(ex * ex + ey * ey)
    nx = -ey / ln
    ny = ex / ln
    dn = dx * nx + dy * ny
    return dx - 2.0 * dn * nx, dy - 2.0 * dn * ny


@njit(cache=True, inline="always")
def _trace(ox: float, oy: float, dx: float, dy: float, length: float, segs: np.ndarray,
           use: np.ndarray, masked: bool, skip: int, max_bounces: int):
    """The reflecting ray walk behind trace_ray / trace_ray_masked: with ``masked`` only the
    segments with use[s] count. Returns (end x, end y, bounces, last segment)."""
    px = ox
    py = oy
    remaining = length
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
        dx, dy = _reflect_dir(segs, best, dx, dy)
        bounces += 1
        last = best
    return px + remaining * dx, py + remaining * dy, bounces, last


@njit(cache=True)
def trace_ray(ox: float, oy: float, dx: float, dy: float, length: float, segs: np.ndarray,
              skip: int, max_bounces: int):
    """Follow a ray of ``length`` from (ox, oy) along the unit (dx, dy), reflecting at any of
    ``segs`` it crosses (not segment ``skip`` first). Returns the end point, the bounces made
    and the index of the last segment reflected at (-1 none)."""
    return _trace(ox, oy, dx, dy, length, segs, np.empty(0, dtype=np.bool_), False, skip,
                  max_bounces)


@njit(cache=True)
def cross_segments(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float,
                   ly: float, segs: np.ndarray, fold_tol: float, max_bounces: int,
                   want_ends: bool, out_t: np.ndarray, out_seg: np.ndarray,
                   out_end: np.ndarray) -> int:
    """Crossing test (method step 6): for every beam, the nearest segment its ray crosses
    before the return (at least ``fold_tol`` before it; any crossing for a no-return beam).
    ``out_t`` the range to the crossing (NaN none), ``out_seg`` the segment (-1 none); with
    ``want_ends`` ``out_end`` the point unfolded through the mirrors (NaN for no return).
    Returns the number of beams that cross."""
    return _cross(r, valid, u, lx, ly, segs, fold_tol, max_bounces, want_ends, NO_BG,
                  out_t, out_seg, out_end)


@njit(cache=True)
def _cross(r, valid, u, lx, ly, segs, fold_tol, max_bounces, want_ends, bg, out_t, out_seg,
           out_end) -> int:
    """cross_segments, testing per segment only the beams beam_span gives (bg)."""
    n = r.shape[0]
    for k in range(n):
        out_t[k] = r[k] - fold_tol if valid[k] else np.inf
        out_seg[k] = -1
    _nearest_crossings(segs, _ALL, u, lx, ly, bg, 0.0, 1.0, EPS, out_t, out_seg)
    cnt = 0
    for k in range(n):
        best = out_seg[k]
        if best < 0:
            out_t[k] = np.nan
            if want_ends:
                out_end[k, 0] = np.nan
                out_end[k, 1] = np.nan
            continue
        cnt += 1
        if want_ends:
            tbest = out_t[k]
            if valid[k]:
                ux = u[k, 0]
                uy = u[k, 1]
                rx, ry = _reflect_dir(segs, best, ux, uy)
                hx = lx + tbest * ux
                hy = ly + tbest * uy
                qx, qy, _, _ = trace_ray(hx, hy, rx, ry, r[k] - tbest, segs, best,
                                         max_bounces - 1)
                out_end[k, 0] = qx
                out_end[k, 1] = qy
            else:
                out_end[k, 0] = np.nan
                out_end[k, 1] = np.nan
    return cnt


@njit(cache=True)
def fold_beams(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float, ly: float,
               segs: np.ndarray, fold_tol: float, max_bounces: int, want_ends: bool,
               grow_t: np.ndarray, grow_end: np.ndarray, drop: bool, bg: np.ndarray,
               out: np.ndarray, folded: np.ndarray, ends: np.ndarray) -> int:
    """Folding (method step 6) of one scan: the beams crossing one of ``segs`` (the
    :func:`cross_segments` test) and, where none does, the beams with a finite ``grow_t``
    (verified one by one beside a track: the range to its line, ``grow_end`` the return
    unfolded; pass empty arrays for none). ``out`` the ranges: the crossing's range (NaN
    with ``drop``), else the range as measured; ``folded`` which beams; with ``want_ends``
    ``ends`` (n, 2) the returns unfolded through the mirrors (NaN for no return); ``bg``: see
    beam_span. Returns the number of beams folded."""
    n = r.shape[0]
    t = np.empty(n)
    seg = np.empty(n, dtype=np.int64)
    if segs.shape[0] > 0:
        _cross(r, valid, u, lx, ly, segs, fold_tol, max_bounces, want_ends, bg, t, seg, ends)
    else:
        for k in range(n):
            seg[k] = -1
            if want_ends:
                ends[k, 0] = np.nan
                ends[k, 1] = np.nan
    grown = grow_t.shape[0] == n
    nm = 0
    for k in range(n):
        f = seg[k] >= 0
        tk = t[k]
        if not f and grown and math.isfinite(grow_t[k]):
            f = True
            tk = grow_t[k]
            if want_ends:
                ends[k, 0] = grow_end[k, 0]
                ends[k, 1] = grow_end[k, 1]
        folded[k] = f
        if f:
            nm += 1
            out[k] = np.nan if drop else tk
        else:
            out[k] = r[k]
    return nm


@njit(cache=True)
def surface_from_segments(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float,
                          ly: float, segs: np.ndarray, reach: float, match: float,
                          bg: np.ndarray, out: np.ndarray, folded: np.ndarray) -> int:
    """The surface fold from measured mirror lines (MirrorStage, surface_from 'scan'):
    ``out`` holds, for the ``folded`` beams, the range to their first mirror crossing; each
    becomes the range to where the beam crosses one of ``segs`` (robot frame, each extended
    by ``reach`` at both ends) when that lies within ``match`` of the first crossing, else
    NaN (no return). Returns how many folded beams keep a range."""
    n = r.shape[0]
    m = segs.shape[0]
    ext = np.empty((m, 4))
    for q in range(m):
        dx = segs[q, 2] - segs[q, 0]
        dy = segs[q, 3] - segs[q, 1]
        ln = math.sqrt(dx * dx + dy * dy)
        f = reach / ln if ln > 1e-9 else 0.0
        ext[q, 0] = segs[q, 0] - f * dx
        ext[q, 1] = segs[q, 1] - f * dy
        ext[q, 2] = segs[q, 2] + f * dx
        ext[q, 3] = segs[q, 3] + f * dy
    t = np.empty(n)
    seg = np.empty(n, dtype=np.int64)
    ends = np.empty((1, 2))
    if m > 0:
        _cross(r, valid, u, lx, ly, ext, 0.0, 1, False, bg, t, seg, ends)
    kept = 0
    for k in range(n):
        if not folded[k]:
            continue
        if m > 0 and seg[k] >= 0 and abs(t[k] - out[k]) <= match:
            out[k] = t[k]
            kept += 1
        else:
            out[k] = np.nan
    return kept


@njit(cache=True)
def surface_hits(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float, ly: float,
                 segs: np.ndarray, tol: float, cos_min: float, cos_max: float, shrink: float,
                 bg: np.ndarray, out_surface: np.ndarray, out_through: np.ndarray) -> None:
    """Per segment: beams whose ray meets its inner part (``shrink`` of its length cut at both
    ends) at an incidence with cos in [cos_min, cos_max] and return there (within ``tol``:
    the surface reflects diffusely, a wall) or pass it (more than ``tol`` beyond, or no
    return: consistent with a mirror). Nearest segment per beam only (the first of equals).
    ``bg``: see beam_span."""
    n = r.shape[0]
    ns = segs.shape[0]
    for s in range(ns):
        out_surface[s] = 0
        out_through[s] = 0
    tb = np.full(n, np.inf)
    best = np.full(n, -1, dtype=np.int64)
    _nearest_crossings(segs, _ALL, u, lx, ly, bg, shrink, 1.0 - shrink, EPS, tb, best)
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
def trace_ray_masked(ox: float, oy: float, dx: float, dy: float, length: float,
                     segs: np.ndarray, use: np.ndarray, max_bounces: int, skip: int = -1):
    """trace_ray over the segments with use[s] only (not ``skip`` for the first leg);
    returns the end point."""
    x, y, _, _ = _trace(ox, oy, dx, dy, length, segs, use, True, skip, max_bounces)
    return x, y
