"""Step 6 of the method, using the mirrors: folding the beams that cross a mirror.

* :func:`cross_segments` / :func:`cross_spanned`: the crossing test (per beam the nearest mirror its
  ray crosses before the return, the return unfolded through the mirrors);
* :func:`fold_beams`: one scan's folding (crossings and the beams verified one by one beside
  a track): ``surface`` range to the crossing, ``drop`` NaN, the moved return for
  ``reflect``;
* :func:`surface_from_segments`: the surface where this scan measured it (surface_from
  ``scan``);
* :func:`rerender`: reflect mode, the moved returns written into the beams that point at
  them (the stage interface carries ranges only).

The crossing test takes the beams as :class:`Beams`, its options as :class:`CrossOptions` and
writes :class:`Crossings`. Conventions in :mod:`mirror_pre.gaps`.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from .common import EPS
from .crossings import ALL_SEGMENTS, NO_BG, Beams, nearest_crossings, reflect_dir, trace_ray

#: a crossing counts at least ``tol`` before the return; returns unfolded through up to
#: ``max_bounces`` mirrors when ``want_ends``
CrossOptions = namedtuple("CrossOptions", ["tol", "max_bounces", "want_ends"])
#: per beam the range to the crossing ``t`` (n,) (NaN none), the segment ``seg`` (n,) (-1
#: none) and (want_ends) the return unfolded ``ends`` (n, 2) (NaN for no return)
Crossings = namedtuple("Crossings", ["t", "seg", "ends"])


@njit(cache=True)
def cross_segments(beams, segs: np.ndarray, opt, out) -> int:
    """Crossing test (method step 6): for every beam of ``beams`` (Beams), the nearest
    segment of ``segs`` (robot frame) its ray crosses before the return (at least opt.tol
    before it; any crossing for a no-return beam), opt: CrossOptions. Into ``out``
    (Crossings): the range to the crossing (NaN none), the segment (-1 none); with
    opt.want_ends the point unfolded through the mirrors (NaN for no return). Returns the
    number of beams that cross."""
    return cross_spanned(beams, segs, opt, NO_BG.copy(), out)  # mutable: one specialisation


@njit(cache=True)
def cross_spanned(beams, segs, opt, bg, out) -> int:
    """cross_segments, testing per segment only the beams crossings.beam_span gives for the
    beam geometry ``bg`` (bundles.Scan.beam_geometry; NO_BG: every beam)."""
    r = beams.ranges
    valid = beams.valid
    u = beams.u
    lx = beams.laser_x
    ly = beams.laser_y
    fold_tol = opt.tol
    max_bounces = opt.max_bounces
    want_ends = opt.want_ends
    out_t = out.t
    out_seg = out.seg
    out_end = out.ends
    n = r.shape[0]
    for k in range(n):
        out_t[k] = r[k] - fold_tol if valid[k] else np.inf
        out_seg[k] = -1
    nearest_crossings(segs, ALL_SEGMENTS.copy(), beams, bg, (0.0, 1.0, EPS), out_t, out_seg)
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
                rx, ry = reflect_dir(segs, best, ux, uy)
                hx = lx + tbest * ux
                hy = ly + tbest * uy
                qx, qy, _, _ = trace_ray((hx, hy, rx, ry, r[k] - tbest), segs, best,
                                         max_bounces - 1)
                out_end[k, 0] = qx
                out_end[k, 1] = qy
            else:
                out_end[k, 0] = np.nan
                out_end[k, 1] = np.nan
    return cnt


@njit(cache=True)
def fold_beams(scan, segs: np.ndarray, opt, use_growth: bool, grow_t: np.ndarray,
               grow_end: np.ndarray, out: np.ndarray, folded: np.ndarray,
               ends: np.ndarray) -> int:
    """Folding (method step 6) of ``scan`` (bundles.Scan): the beams crossing one of
    ``segs`` (robot frame; the :func:`cross_segments` test with opt: bundles.FoldOptions
    tol, max_bounces) and, where none does and ``use_growth``, the beams with a finite
    ``grow_t`` (verified one by one beside a track: the range to its line, ``grow_end`` the
    return unfolded). ``out`` the ranges: the crossing's range (NaN with opt.drop), else the
    range as measured; ``folded`` which beams; with opt.want_ends ``ends`` (n, 2) the returns
    unfolded through the mirrors (NaN for no return). Returns the number of beams folded."""
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    bg = scan.beam_geometry
    fold_tol = opt.tol
    max_bounces = opt.max_bounces
    want_ends = opt.want_ends
    drop = opt.drop
    n = r.shape[0]
    t = np.empty(n)
    seg = np.empty(n, dtype=np.int64)
    if segs.shape[0] > 0:
        cross_spanned(Beams(r, valid, u, lx, ly), segs,
                      CrossOptions(fold_tol, max_bounces, want_ends), bg,
                      Crossings(t, seg, ends))
    else:
        for k in range(n):
            seg[k] = -1
            if want_ends:
                ends[k, 0] = np.nan
                ends[k, 1] = np.nan
    grown = use_growth and grow_t.shape[0] == n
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
def surface_from_segments(scan, segs: np.ndarray, reach: float, match: float,
                          out: np.ndarray, folded: np.ndarray) -> int:
    """The surface fold from measured mirror lines (surface_from 'scan'): ``out`` holds, for
    the ``folded`` beams of ``scan`` (bundles.Scan), the range to their first mirror
    crossing; each becomes the range to where the beam crosses one of ``segs`` (robot frame,
    each extended by ``reach`` at both ends) when that lies within ``match`` of the first
    crossing, else NaN (no return). Returns how many folded beams keep a range."""
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    bg = scan.beam_geometry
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
        cross_spanned(Beams(r, valid, u, lx, ly), ext, CrossOptions(0.0, 1, False), bg,
                      Crossings(t, seg, ends))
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


def rerender(out: np.ndarray, ends: np.ndarray, moved: np.ndarray, lx: float, ly: float,
             b: np.ndarray, uniform: bool, circular: bool, inc: float,
             min_range: float) -> None:
    """reflect mode: write the moved returns ``ends[moved]`` (robot frame) into the beams
    that point at them (the nearest bearing), when nearer than what that beam saw (or it saw
    nothing); only for uniformly spaced bearings (b[0] + k inc)."""
    if not uniform or not moved.any():
        return
    n = out.size
    e = ends[moved]
    ok = np.all(np.isfinite(e), axis=1)
    e = e[ok]
    if e.size == 0:
        return
    rr = np.hypot(e[:, 0] - lx, e[:, 1] - ly)
    ang = np.arctan2(e[:, 1] - ly, e[:, 0] - lx)
    if inc > 0:
        kk = np.rint(((ang - b[0]) % (2 * math.pi)) / inc).astype(np.int64)
    else:
        kk = np.rint(((b[0] - ang) % (2 * math.pi)) / -inc).astype(np.int64)
    if circular:
        kk %= n
    keep = (kk >= 0) & (kk < n)
    for k, v in zip(kk[keep], rr[keep]):
        cur = out[k]
        if not (math.isfinite(cur) and cur >= min_range) or v < cur:
            out[k] = v


def warm_up() -> None:
    """Compile (or load from the cache) the crossing test on a tiny input."""
    n = 16
    r = np.full(n, 2.0)
    r[5:9] = 6.0
    b = np.linspace(-1.0, 1.0, n)
    u = np.ascontiguousarray(np.column_stack([np.cos(b), np.sin(b)]))
    v = np.isfinite(r)
    segs = np.array([[1.0, -1.0, 1.0, 1.0]])
    cross_segments(Beams(r, v, u, 0.0, 0.0), segs, CrossOptions(0.05, 3, True),
                   Crossings(np.empty(n), np.empty(n, dtype=np.int64), np.empty((n, 2))))
