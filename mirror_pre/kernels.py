"""numba kernels of the mirror stage: gap search, reflection (with unfolding through further
mirrors), crossing tests against mirror segments and a small 2-D ICP.

All geometry is in the robot (base) frame, metres; beams start at the laser position
(lx, ly) along the unit directions ``u`` (n, 2) = (cos b_k, sin b_k) of their bearings b_k
(computed once per scan: trigonometry per beam and kernel would dominate the cost);
``valid[k]`` says whether beam k returned (a no-return beam counts
as infinitely far). Segments are float64 arrays (m, 4): x1, y1, x2, y2. Nothing here allocates
per beam in the usual case; nothing returns NaN for degenerate input (degenerate candidates are
skipped).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

EPS = 1e-9
_ALL = np.zeros(0, dtype=np.bool_)  # "every segment" for _nearest_crossings
TWO_PI = 2.0 * math.pi
NO_BG = np.zeros(3)  # beam geometry unknown: every beam is tested (beam_span)


@njit(cache=True)
def valid_mask(r: np.ndarray, min_range: float, max_range: float) -> np.ndarray:
    """Returned beams: finite, >= min_range and (max_range > 0) < max_range."""
    n = r.shape[0]
    out = np.empty(n, dtype=np.bool_)
    for k in range(n):
        v = r[k]
        ok = math.isfinite(v) and v >= min_range
        if ok and max_range > 0.0 and v >= max_range:
            ok = False
        out[k] = ok
    return out


@njit(cache=True)
def sort_small(a: np.ndarray) -> None:
    """Sort ``a`` in place: insertion sort for the short arrays of the stage (np.sort costs
    some 0.3 us of overhead per call there), np.sort's for long ones. The same result."""
    n = a.shape[0]
    if n > 48:
        a.sort()
        return
    for i in range(1, n):
        v = a[i]
        j = i - 1
        while j >= 0 and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v


@njit(cache=True)
def argsort_small(key: np.ndarray) -> np.ndarray:
    """A stable argsort of ``key`` (insertion sort; mergesort for long arrays)."""
    n = key.shape[0]
    if n > 48:
        return np.argsort(key, kind="mergesort")
    idx = np.empty(n, dtype=np.int64)
    for i in range(n):
        idx[i] = i
    for i in range(1, n):
        o = idx[i]
        v = key[o]
        j = i - 1
        while j >= 0 and key[idx[j]] > v:
            idx[j + 1] = idx[j]
            j -= 1
        idx[j + 1] = o
    return idx


@njit(cache=True)
def _line_through(ax: float, ay: float, bx: float, by: float):
    """Unit normal (nx, ny) and offset c of the line through a and b (n . x = c); length."""
    ex = bx - ax
    ey = by - ay
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < EPS:
        return 0.0, 0.0, 0.0, 0.0
    nx = -ey / ln
    ny = ex / ln
    return nx, ny, nx * ax + ny * ay, ln


@njit(cache=True)
def find_gaps(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float, ly: float,
              d: float, tol: float, min_len: float, cos_max_inc: float, max_span: int,
              circular: bool, max_checks: int, out: np.ndarray) -> int:
    """Gap search (method step 1). Writes candidate pairs (i, j) into ``out`` (K, 2) int64 and
    returns how many: beam i returned, the next beam that returned is more than ``d``
    farther, beam j returned, the last beam before it that returned (inside the gap) is more
    than ``d`` farther than j, and every beam between lies behind the segment p_i-p_j (at
    most ``tol`` in front of it). No-return beams are skipped by the jump tests and lie
    behind any segment, so they never break a gap (nor make one: a gap needs returns).
    j is unwrapped (i < j < i + n) when ``circular`` (a full-turn scan), else j < n.
    Per i, candidates are listed in order of j, at most ``max_checks`` jump-backs examined.
    Segments shorter than ``min_len``, seen with incidence beyond acos(cos_max_inc) at both
    ends, or spanning an angle >= 170 deg are skipped.
    """
    return _find_gaps(r, valid, u, lx, ly, d, tol, min_len, cos_max_inc, max_span, circular,
                      max_checks, out, np.empty(0, dtype=np.int64), np.empty((0, 1), np.int64))


@njit(cache=True)
def _find_gaps(r, valid, u, lx, ly, d, tol, min_len, cos_max_inc, max_span, circular,
               max_checks, out, xq, pref) -> int:
    """find_gaps; with ``xq`` (n,) given (the track whose mirror each beam crosses, -1 none,
    pipeline.propose_gaps) only the sightings: gaps with an end beam no track explains and
    at least 60 % of their returns explained by one track (``pref`` (tracks + 1, 2 n + 1):
    row q < tracks counts the returns track q explains before each unwrapped beam, the last
    row all returns), the others are not tested further."""
    n = r.shape[0]
    sight = xq.shape[0] == n
    nt = pref.shape[0] - 1
    kmax = out.shape[0]
    cnt = 0
    last = n if circular else n - 1
    max_span = min(max_span, n)  # a full turn at most (indices below stay under 2 n)
    for i in range(last):
        if cnt >= kmax:
            break
        if not valid[i]:
            continue
        # the jump away: to the first beam after i that returned (no-return beams in
        # between are skipped; a gap without any return inside is no candidate)
        k1 = -1
        for ku in range(i + 1, i + max_span):
            if not circular and ku >= n:
                break
            k = ku - n if ku >= n else ku
            if valid[k]:
                k1 = k
                break
        if k1 < 0 or not (r[k1] - r[i] > d):
            continue
        pix = lx + r[i] * u[i, 0]
        piy = ly + r[i] * u[i, 1]
        a1 = 0.0  # the bearing of p_i, once needed
        have_a1 = False
        checks = 0
        jmax = i + max_span
        if not circular and jmax > n - 1:
            jmax = n - 1
        # the last beam before ju that returned, inside the gap
        i1 = i + 1 - n if i + 1 >= n else i + 1
        prev = i1 if valid[i1] else -1
        for ju in range(i + 2, jmax + 1):
            j = ju - n if ju >= n else ju
            if j == i:
                break
            if not valid[j]:
                continue
            jm = prev
            prev = j
            # the jump back: from the last return inside the gap (no-return beams skipped)
            if jm < 0 or not (r[jm] - r[j] > d):
                continue
            checks += 1
            if checks > max_checks:
                break
            # (the tests below only select: the cheap ones first)
            if sight:
                if xq[i] >= 0 and xq[j] >= 0:
                    continue
                m_all = pref[nt, ju] - pref[nt, i + 1]
                best = 0
                for q in range(nt):
                    best = max(best, pref[q, ju] - pref[q, i + 1])
                if not (m_all > 0 and best >= 0.6 * m_all):
                    continue
            pjx = lx + r[j] * u[j, 0]
            pjy = ly + r[j] * u[j, 1]
            nx, ny, c, ln = _line_through(pix, piy, pjx, pjy)
            if ln < min_len:
                continue
            ci = abs(nx * u[i, 0] + ny * u[i, 1])
            cj = abs(nx * u[j, 0] + ny * u[j, 1])
            if ci < cos_max_inc and cj < cos_max_inc:
                continue
            # angular span of the gap as seen from the laser
            if not have_a1:
                a1 = math.atan2(piy - ly, pix - lx)
                have_a1 = True
            a2 = math.atan2(pjy - ly, pjx - lx)
            span = abs((a2 - a1 + math.pi) % (2.0 * math.pi) - math.pi)
            if span >= 170.0 * math.pi / 180.0:
                continue
            cl = c - (nx * lx + ny * ly)
            ok = True
            for ku in range(i + 1, ju):
                k = ku - n if ku >= n else ku
                if not valid[k]:
                    continue
                den = nx * u[k, 0] + ny * u[k, 1]
                if abs(den) < EPS:
                    continue
                t = cl / den
                if t <= 0.0:
                    continue
                if r[k] < t - tol:
                    ok = False
                    break
            if ok:
                out[cnt, 0] = i
                out[cnt, 1] = ju
                cnt += 1
                if cnt >= kmax:
                    break
    return cnt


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
        ax = segs[best, 0]
        ay = segs[best, 1]
        ex = segs[best, 2] - ax
        ey = segs[best, 3] - ay
        ln = math.sqrt(ex * ex + ey * ey)
        nx = -ey / ln
        ny = ex / ln
        px += tbest * dx
        py += tbest * dy
        remaining -= tbest
        dn = dx * nx + dy * ny
        dx = dx - 2.0 * dn * nx
        dy = dy - 2.0 * dn * ny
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
def reflect_gap(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float,
                ly: float, i: int, ju: int, nx: float, ny: float, c: float, segs: np.ndarray,
                max_bounces: int, out_pts: np.ndarray, out_direct: np.ndarray,
                out_idx: np.ndarray) -> int:
    """Reflect the returns of the beams strictly between i and ju (indices mod n) across the
    line n . x = c (method step 2; (nx, ny) = (0, 0): the line through p_i and p_j), then
    unfold the reflected rays through ``segs`` (other mirrors) up to ``max_bounces - 1`` more
    times. Writes reflected points, the points as measured and the beam indices; returns how
    many (beams without return are left out; beams whose return lies in front of the line are
    kept as measured). The points "as measured" are unfolded through ``segs`` too.
    """
    n = r.shape[0]
    if nx == 0.0 and ny == 0.0:
        j = ju % n
        pix = lx + r[i] * u[i, 0]
        piy = ly + r[i] * u[i, 1]
        pjx = lx + r[j] * u[j, 0]
        pjy = ly + r[j] * u[j, 1]
        nx, ny, c, ln = _line_through(pix, piy, pjx, pjy)
        if ln < EPS:
            return 0
    cl = c - (nx * lx + ny * ly)
    m = 0
    for ku in range(i + 1, ju):
        k = ku % n
        if not valid[k]:
            continue
        if m >= out_pts.shape[0]:
            break
        ux = u[k, 0]
        uy = u[k, 1]
        px = lx + r[k] * ux
        py = ly + r[k] * uy
        den = nx * ux + ny * uy
        t = cl / den if abs(den) > EPS else -1.0
        if t <= 0.0 or t >= r[k]:
            qx = px
            qy = py
        else:
            hx = lx + t * ux
            hy = ly + t * uy
            rx = ux - 2.0 * den * nx
            ry = uy - 2.0 * den * ny
            if max_bounces > 1 and segs.shape[0] > 0:
                qx, qy, _, _ = trace_ray(hx, hy, rx, ry, r[k] - t, segs, -1, max_bounces - 1)
            else:
                qx = hx + (r[k] - t) * rx
                qy = hy + (r[k] - t) * ry
        out_pts[m, 0] = qx
        out_pts[m, 1] = qy
        if segs.shape[0] > 0 and max_bounces > 0:
            # as measured, but through the mirrors already known: a gap whose returns those
            # explain is not a new mirror
            px, py, _, _ = trace_ray(lx, ly, ux, uy, r[k], segs, -1, max_bounces)
        out_direct[m, 0] = px
        out_direct[m, 1] = py
        out_idx[m] = k
        m += 1
    return m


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
                ax = segs[best, 0]
                ay = segs[best, 1]
                ex = segs[best, 2] - ax
                ey = segs[best, 3] - ay
                ln = math.sqrt(ex * ex + ey * ey)
                nx = -ey / ln
                ny = ex / ln
                dn = ux * nx + uy * ny
                rx = ux - 2.0 * dn * nx
                ry = uy - 2.0 * dn * ny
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
def scan_inputs(r: np.ndarray, b: np.ndarray, b_prev: np.ndarray, pose: np.ndarray,
                cov: np.ndarray, lxy: np.ndarray, min_range: float, max_range: float,
                valid: np.ndarray):
    """The checks of one scan's inputs: (bearings equal to b_prev, bearings, pose (3,),
    covariance (3, 3) and laser position (2,) all finite, returned beams); ``valid`` the
    returned beams (valid_mask)."""
    n = b.shape[0]
    same = b_prev.shape[0] == n
    fin = True
    for k in range(n):
        v = b[k]
        if not math.isfinite(v):
            fin = False
        if same and v != b_prev[k]:
            same = False
    for k in range(3):
        fin = fin and math.isfinite(pose[k])
        for j in range(3):
            fin = fin and math.isfinite(cov[k, j])
    fin = fin and math.isfinite(lxy[0]) and math.isfinite(lxy[1])
    nv = 0
    for k in range(n):
        v = r[k]
        ok = math.isfinite(v) and v >= min_range
        if ok and max_range > 0.0 and v >= max_range:
            ok = False
        valid[k] = ok
        if ok:
            nv += 1
    return same, fin, nv


@njit(cache=True)
def clean_scores(sc: np.ndarray) -> np.ndarray:
    """Scores clipped to [0, 1], non-finite ones 0 (a new array)."""
    out = np.empty(sc.shape[0])
    for k in range(sc.shape[0]):
        v = sc[k]
        out[k] = min(max(v, 0.0), 1.0) if math.isfinite(v) else 0.0
    return out


def score_grid(score):
    """The lookup a scoring object carries, when it does (duck-typed: attributes
    ``grid_index`` int (H, W), ``grid_lut`` float (L,), ``origin`` (x, y, yaw), ``resolution``;
    a point's score is grid_lut[grid_index[iy, ix]] in its cell, grid_lut[-1] off the map, see
    :func:`grid_scores`), as (index, lut, origin (3,), resolution); None for a plain
    function."""
    index = getattr(score, "grid_index", None)
    lut = getattr(score, "grid_lut", None)
    if index is None or lut is None:
        return None
    index = np.asarray(index)
    lut = np.asarray(lut, dtype=np.float64)
    origin = np.asarray(getattr(score, "origin", None), dtype=np.float64).reshape(-1)
    res = float(getattr(score, "resolution", 0.0))
    if (index.ndim != 2 or index.dtype != np.int32 or lut.ndim != 1 or lut.size == 0
            or origin.size != 3 or not res > 0.0):
        return None
    return np.ascontiguousarray(index), np.ascontiguousarray(lut), origin, res


@njit(cache=True)
def grid_scores(pts: np.ndarray, index: np.ndarray, lut: np.ndarray, origin: np.ndarray,
                res: float, out: np.ndarray) -> None:
    """The scores of map-frame points (K, 2) from a grid lookup (:func:`score_grid`), into
    ``out`` (K,), as clean_scores leaves them: the cell (floor(gx), floor(gy)) of gx = (c dx + s
    dy) / res, gy = (-s dx + c dy) / res, (dx, dy) = p - origin[:2], (c, s) of origin[2]; its
    lut[index] on the map, lut[-1] off it (or for a point that is not finite, or an index out
    of the table); clipped to [0, 1], non-finite as 0."""
    h, w = index.shape
    nl = lut.shape[0]
    c = math.cos(origin[2])
    s = math.sin(origin[2])
    ox = origin[0]
    oy = origin[1]
    for k in range(pts.shape[0]):
        dx = pts[k, 0] - ox
        dy = pts[k, 1] - oy
        gx = (c * dx + s * dy) / res
        gy = (-s * dx + c * dy) / res
        v = lut[nl - 1]
        if gx >= 0.0 and gy >= 0.0 and gx < w and gy < h:
            q = index[int(gy), int(gx)]
            if 0 <= q < nl:
                v = lut[q]
        out[k] = min(max(v, 0.0), 1.0) if math.isfinite(v) else 0.0


# atan(t) ~ t P(t^2) on [0, 1] (a minimax fit; |error| < 4e-8 rad, checked on a grid of 2e6
# points and against math.atan2 in the tests): the beam lookups below use it with a margin
# ATAN_TOL of 25 times that and fall back to math.atan2 where the margin does not settle the
# answer
_ATAN_C = (0.9999993344130964, -0.3332985785880501, 0.19946541692414285,
           -0.13908537687820555, 0.09642009767155875, -0.055910223981833894,
           0.021861735227452272, -0.004054278870701194)
ATAN_TOL = 1e-6
HALF_PI = 0.5 * math.pi


@njit(cache=True, inline="always")
def atan2_approx(y: float, x: float) -> float:
    """math.atan2(y, x) to within 4e-8 rad for y != 0 (the sign of the result is that of y,
    as atan2's; (x, y) = (0, 0) gives 0). About a tenth of the cost of the libm call."""
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    if mx == 0.0:
        return 0.0
    t = min(ax, ay) / mx
    s = t * t
    c = _ATAN_C
    p = t * (c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * (c[5] + s * (
        c[6] + s * c[7])))))))
    if ay > ax:
        p = HALF_PI - p
    if x < 0.0:
        p = math.pi - p
    return -p if y < 0.0 else p


@njit(cache=True, inline="always")
def _rel_angle(ang: float, b0: float, inc: float) -> float:
    """(ang - b0) mod 2 pi for inc > 0 ((b0 - ang) mod 2 pi otherwise), the modulo by adding
    or subtracting 2 pi: the same result as Python's % here, where the float % would cost as
    much as an atan2."""
    rel = ang - b0 if inc > 0.0 else b0 - ang
    if rel < 0.0:
        while rel < -TWO_PI:
            rel += TWO_PI
        rel += TWO_PI
    else:
        while rel >= TWO_PI:
            rel -= TWO_PI
    return rel


@njit(cache=True, inline="always")
def _bearing_index(px: float, py: float, lx: float, ly: float, b0: float, inc: float) -> int:
    """The beam (by index, not wrapped) whose bearing is nearest to the point's: round of
    _rel_angle(bearing) / |inc|, bearing = math.atan2(py - ly, px - lx).

    The bearing comes from atan2_approx (within 4e-8 of atan2's) where that settles the
    answer: when its rel lies at least m = 2 ATAN_TOL (50 times that error) inside (0, 2 pi)
    and rel / |inc| at least m / |inc| inside a beam, atan2's rel lies on the same side of
    the modulo's jumps and less than m from it (the float steps add ~1e-15), so it rounds to
    the same beam. Otherwise (about one point in 10^4) math.atan2 gives it."""
    dx = px - lx
    dy = py - ly
    ainc = abs(inc)
    m = 2.0 * ATAN_TOL
    if dy != 0.0:
        rel = _rel_angle(atan2_approx(dy, dx), b0, inc)
        x = rel * (1.0 / ainc)
        k = round(x)
        if m <= rel <= TWO_PI - m and abs(x - k) * ainc <= 0.5 * ainc - m:
            return int(k)
    return int(round(_rel_angle(math.atan2(dy, dx), b0, inc) / ainc))


@njit(cache=True)
def _nearest_beam(px: float, py: float, sx: np.ndarray, sy: np.ndarray, use: np.ndarray,
                  lx: float, ly: float, b0: float, inc: float, circular: bool, window: int,
                  max_d2: float):
    """Index of the nearest usable scan point to (px, py) among the beams within ``window``
    of the point's bearing (all beams when ``window`` < 0); -1 if none within max_d2."""
    n = sx.shape[0]
    best = -1
    bd = max_d2
    if window < 0:
        for k in range(n):
            if not use[k]:
                continue
            dd = (sx[k] - px) ** 2 + (sy[k] - py) ** 2
            if dd < bd:
                bd = dd
                best = k
        return best, bd
    kc = _bearing_index(px, py, lx, ly, b0, inc)
    for dk in range(-window, window + 1):
        k = kc + dk
        if circular:  # (no integer modulo: it would dominate this loop)
            while k >= n:
                k -= n
            while k < 0:
                k += n
        elif k < 0 or k >= n:
            continue
        if not use[k]:
            continue
        dd = (sx[k] - px) ** 2 + (sy[k] - py) ** 2
        if dd < bd:
            bd = dd
            best = k
    return best, bd


@njit(cache=True, inline="always")
def _first_min(ja: int, da: float, jb: int, db: float):
    """Of two running minima (row, distance; row -1: none below the bound, the distance the
    bound) the smaller, the lower row of equals."""
    if jb >= 0 and (db < da or (db == da and (ja < 0 or jb < ja))):
        return jb, db
    return ja, da


@njit(cache=True)
def _nearest_padded(px: float, py: float, xyp: np.ndarray, n: int, off: int, lx: float,
                    ly: float, b0: float, inc: float, circular: bool, window: int,
                    max_d2: float):
    """_nearest_beam on the padded points of pad_scan (xyp[k + off] is beam k), without
    branches in the scan over the window (mispredicted branches cost more than the work);
    -2 when the bearing's window leaves the padding."""
    kc = _bearing_index(px, py, lx, ly, b0, inc)
    j0 = kc - window + off
    if j0 < 0 or j0 + 2 * window >= xyp.shape[0]:
        if not circular and (kc - window >= n or kc + window < 0):
            return -1, max_d2
        return -2, max_d2
    # four interleaved running minima (rows j0 + 4 q + c), each the first of its smallest
    # below max_d2, merged at the end (the smallest distance, the first row of equals): the
    # same as one run over the rows in order, without its chain of dependent compares
    b0_ = -1
    b1 = -1
    b2 = -1
    b3 = -1
    d0 = max_d2
    d1 = max_d2
    d2 = max_d2
    d3 = max_d2
    end = j0 + 2 * window + 1
    j = j0
    while j + 3 < end:
        dx = xyp[j, 0] - px
        dy = xyp[j, 1] - py
        dd = dx * dx + dy * dy
        better = dd < d0
        d0 = dd if better else d0
        b0_ = j if better else b0_
        dx = xyp[j + 1, 0] - px
        dy = xyp[j + 1, 1] - py
        dd = dx * dx + dy * dy
        better = dd < d1
        d1 = dd if better else d1
        b1 = j + 1 if better else b1
        dx = xyp[j + 2, 0] - px
        dy = xyp[j + 2, 1] - py
        dd = dx * dx + dy * dy
        better = dd < d2
        d2 = dd if better else d2
        b2 = j + 2 if better else b2
        dx = xyp[j + 3, 0] - px
        dy = xyp[j + 3, 1] - py
        dd = dx * dx + dy * dy
        better = dd < d3
        d3 = dd if better else d3
        b3 = j + 3 if better else b3
        j += 4
    while j < end:  # the rest (rows after all of chain 0's so far: still in order)
        dx = xyp[j, 0] - px
        dy = xyp[j, 1] - py
        dd = dx * dx + dy * dy
        better = dd < d0
        d0 = dd if better else d0
        b0_ = j if better else b0_
        j += 1
    best, bd = _first_min(b0_, d0, b1, d1)
    best2, bd2 = _first_min(b2, d2, b3, d3)
    best, bd = _first_min(best, bd, best2, bd2)
    if best < 0:
        return -1, bd
    k = best - off
    while k < 0:
        k += n
    while k >= n:
        k -= n
    return k, bd


@njit(cache=True)
def scan_normals(sx: np.ndarray, sy: np.ndarray, valid: np.ndarray, circular: bool,
                 max_step: float, out: np.ndarray) -> None:
    """Unit normals (n, 2) of the scan points from their neighbours on the same surface
    (neighbours within ``max_step``); (0, 0) where there is none."""
    n = sx.shape[0]
    m2 = max_step * max_step
    for k in range(n):
        out[k, 0] = 0.0
        out[k, 1] = 0.0
        if not valid[k]:
            continue
        km = k - 1
        kp = k + 1
        if circular:
            km %= n
            kp %= n
        ax = sx[k]
        ay = sy[k]
        bx = sx[k]
        by = sy[k]
        ok = False
        if 0 <= km < n and valid[km] and (sx[km] - sx[k]) ** 2 + (sy[km] - sy[k]) ** 2 < m2:
            ax = sx[km]
            ay = sy[km]
            ok = True
        if 0 <= kp < n and valid[kp] and (sx[kp] - sx[k]) ** 2 + (sy[kp] - sy[k]) ** 2 < m2:
            bx = sx[kp]
            by = sy[kp]
            ok = True
        if not ok:
            continue
        tx = bx - ax
        ty = by - ay
        ln = math.sqrt(tx * tx + ty * ty)
        if ln < EPS:
            continue
        out[k, 0] = -ty / ln
        out[k, 1] = tx / ln


@njit(cache=True)
def icp_2d(src: np.ndarray, sx: np.ndarray, sy: np.ndarray, normals: np.ndarray,
           use: np.ndarray, lx: float, ly: float, b0: float, inc: float, circular: bool,
           window: int, max_dist: float, iterations: int):
    """ICP of ``src`` (m, 2) against the scan points (sx, sy)[use]: point-to-line where the
    scan point has a normal, point-to-point otherwise; nearest neighbours searched by bearing
    (``window`` beams either side; all beams when < 0); Gauss-Newton with a little damping;
    the correspondence distance shrinks from 2 max_dist to max_dist. Returns (dx, dy, dtheta,
    correspondences, rms) of the rigid motion x -> R(dtheta) x + (dx, dy) that moves src onto
    the scan; (0, 0, 0, k, nan) with fewer than 3 correspondences.
    """
    n = sx.shape[0]
    fast = window >= 0 and 2 * window + 1 <= n
    xyp = np.empty((n + 2 * (window + 2) if fast else 1, 2))
    if fast:
        pad_scan(sx, sy, use, circular, window, xyp)
    return _icp(src, sx, sy, normals, use, xyp, lx, ly, b0, inc, circular, window, max_dist,
                iterations)


@njit(cache=True)
def pad_scan(sx: np.ndarray, sy: np.ndarray, use: np.ndarray, circular: bool, window: int,
             xyp: np.ndarray) -> None:
    """The scan points for icp_2d's neighbour search, padded by window + 2 beams either
    side (wrapped for a full turn): xyp (n + 2 (window + 2), 2), beam k at row k + window +
    2; unusable beams far away (1e30), so that the search is one branch-free run over 2
    window + 1 rows (same candidates, same order, same result as _nearest_beam)."""
    n = sx.shape[0]
    off = window + 2
    for j in range(xyp.shape[0]):
        k = j - off
        inside = 0 <= k < n
        if circular:
            while k < 0:
                k += n
            while k >= n:
                k -= n
            inside = True
        if inside and use[k]:
            xyp[j, 0] = sx[k]
            xyp[j, 1] = sy[k]
        else:
            xyp[j, 0] = 1e30
            xyp[j, 1] = 1e30


@njit(cache=True)
def pad_set(xyp: np.ndarray, n: int, window: int, circular: bool, k: int, x: float,
            y: float) -> None:
    """Beam k of a padded scan (pad_scan) to (x, y), in every row that holds it."""
    off = window + 2
    j = k + off
    xyp[j, 0] = x
    xyp[j, 1] = y
    if circular:
        if j + n < xyp.shape[0]:
            xyp[j + n, 0] = x
            xyp[j + n, 1] = y
        if j - n >= 0:
            xyp[j - n, 0] = x
            xyp[j - n, 1] = y


@njit(cache=True)
def _icp(src, sx, sy, normals, use, xyp, lx, ly, b0, inc, circular, window, max_dist,
         iterations):
    """icp_2d with the padded scan (pad_scan; one row: none, the plain search) passed in."""
    m = src.shape[0]
    th = 0.0
    tx = 0.0
    ty = 0.0
    n_corr = 0
    rms = np.nan
    its = max(iterations, 1)
    n = sx.shape[0]
    fast = xyp.shape[0] > 1
    off = window + 2
    for it in range(its):
        md = max_dist * (2.0 - it / max(its - 1, 1))
        c = math.cos(th)
        s = math.sin(th)
        a00 = 0.0
        a01 = 0.0
        a02 = 0.0
        a11 = 0.0
        a12 = 0.0
        a22 = 0.0
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        k = 0
        sse = 0.0
        for a in range(m):
            x = c * src[a, 0] - s * src[a, 1] + tx
            y = s * src[a, 0] + c * src[a, 1] + ty
            if fast:
                # _nearest_padded, written out: a call per point passing the array costs
                # two atomic reference-count updates, as much as the search
                md2 = md * md
                kc = _bearing_index(x, y, lx, ly, b0, inc)
                j0 = kc - window + off
                if j0 < 0 or j0 + 2 * window >= xyp.shape[0]:
                    bi = -1 if not circular and (kc - window >= n or kc + window < 0) else -2
                    dd = md2
                else:
                    bi = -1
                    dd = md2
                    for j in range(j0, j0 + 2 * window + 1):
                        ju = np.uint64(j)  # (j >= 0: no negative-index wraparound)
                        dx = xyp[ju, 0] - x
                        dy = xyp[ju, 1] - y
                        d2 = dx * dx + dy * dy
                        better = d2 < dd
                        dd = d2 if better else dd
                        bi = j if better else bi
                    if bi >= 0:
                        bi -= off
                        while bi < 0:
                            bi += n
                        while bi >= n:
                            bi -= n
                if bi == -2:  # the bearing lies outside the padding: the plain search
                    bi, dd = _nearest_beam(x, y, sx, sy, use, lx, ly, b0, inc, circular,
                                           window, md * md)
            else:
                bi, dd = _nearest_beam(x, y, sx, sy, use, lx, ly, b0, inc, circular, window,
                                       md * md)
            if bi < 0:
                continue
            ex = x - sx[bi]
            ey = y - sy[bi]
            nx = normals[bi, 0]
            ny = normals[bi, 1]
            if nx != 0.0 or ny != 0.0:
                e = nx * ex + ny * ey
                j2 = nx * (-y) + ny * x
                a00 += nx * nx
                a01 += nx * ny
                a02 += nx * j2
                a11 += ny * ny
                a12 += ny * j2
                a22 += j2 * j2
                g0 += nx * e
                g1 += ny * e
                g2 += j2 * e
                sse += e * e
            else:
                # x row: J = (1, 0, -y); y row: J = (0, 1, x)
                a00 += 1.0
                a02 += -y
                a11 += 1.0
                a12 += x
                a22 += x * x + y * y
                g0 += ex
                g1 += ey
                g2 += -y * ex + x * ey
                sse += dd
            k += 1
        n_corr = k
        if k < 3:
            return 0.0, 0.0, 0.0, k, np.nan
        rms = math.sqrt(sse / k)
        lam = 1e-6 * k + 1e-9
        a00 += lam
        a11 += lam
        a22 += lam
        # solve the symmetric 3x3 system A d = -g (Cramer)
        det = (a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02)
               + a02 * (a01 * a12 - a11 * a02))
        if abs(det) < 1e-18:
            break
        b0_ = -g0
        b1_ = -g1
        b2_ = -g2
        d0 = (b0_ * (a11 * a22 - a12 * a12) - a01 * (b1_ * a22 - a12 * b2_)
              + a02 * (b1_ * a12 - a11 * b2_)) / det
        d1 = (a00 * (b1_ * a22 - a12 * b2_) - b0_ * (a01 * a22 - a12 * a02)
              + a02 * (a01 * b2_ - b1_ * a02)) / det
        d2 = (a00 * (a11 * b2_ - b1_ * a12) - a01 * (a01 * b2_ - b1_ * a02)
              + b0_ * (a01 * a12 - a11 * a02)) / det
        # compose: T <- Delta o T
        cd = math.cos(d2)
        sd = math.sin(d2)
        ntx = cd * tx - sd * ty + d0
        nty = sd * tx + cd * ty + d1
        th += d2
        tx = ntx
        ty = nty
        if abs(d0) < 1e-6 and abs(d1) < 1e-6 and abs(d2) < 1e-7 and it > 0:
            break
    return tx, ty, th, n_corr, rms


def warm_up() -> None:
    """Compile (or load from the cache) the kernels on a tiny input."""
    n = 16
    r = np.full(n, 2.0)
    r[5:9] = 6.0
    b = np.linspace(-1.0, 1.0, n)
    u = np.ascontiguousarray(np.column_stack([np.cos(b), np.sin(b)]))
    v = valid_mask(r, 0.05, 0.0)
    segs = np.array([[1.0, -1.0, 1.0, 1.0]])
    t = np.empty(n)
    sg = np.empty(n, dtype=np.int64)
    ends = np.empty((n, 2))
    cross_segments(r, v, u, 0.0, 0.0, segs, 0.05, 3, True, t, sg, ends)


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
def fit_gap_line(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float, ly: float,
                 i: int, ju: int, w: int, tol: float, seg_tol: float, circular: bool):
    """The mirror line of gap (i, ju) from the returns beside it: among the lines through one
    return of beams i-w..i and one of j..j+w, the one with the most returns of both sides
    within ``tol`` (ties: the smaller squared residual), which keeps every return inside the
    gap behind it (at most seg_tol in front), refined by a least-squares fit of its inliers.
    Mirrors hang flush in walls or frames, so the wall either side is usually on the line
    even when the gap's own end beams are not (mirror images of a nearby corner, a frame
    edge). Returns (nx, ny, c, inliers) of n . x = c; inliers 0 when nothing fits."""
    m = 2 * (w + 1)
    return _fit_gap_line(r, valid, u, lx, ly, i, ju, w, tol, seg_tol, circular,
                         np.empty(m, dtype=np.int64), np.empty(m), np.empty(m),
                         np.empty((m * m, 4)))


@njit(cache=True)
def _fit_gap_line(r, valid, u, lx, ly, i, ju, w, tol, seg_tol, circular, side, px, py,
                  pairs):
    """fit_gap_line with its scratch passed in: side, px, py (2 (w + 1)), pairs
    ((2 (w + 1))^2, 4)."""
    n = r.shape[0]
    # candidate points (beam index unwrapped)
    m = 0
    for dk in range(w + 1):
        ku = i - dk
        if ku < 0:
            if not circular:
                break
            ku += n
        k = ku % n
        if valid[k]:
            px[m] = lx + r[k] * u[k, 0]
            py[m] = ly + r[k] * u[k, 1]
            side[m] = 0
            m += 1
    for dk in range(w + 1):
        ku = ju + dk
        if not circular and ku >= n:
            break
        k = ku % n
        if valid[k]:
            px[m] = lx + r[k] * u[k, 0]
            py[m] = ly + r[k] * u[k, 1]
            side[m] = 1
            m += 1
    # every pair's line and inlier count first (branch-free: the inlier test is
    # unpredictable); then the pairs in order of the key -count + min(sse / (tol^2 (m + 1)),
    # 0.999) (sse: the inliers' squared residuals; the first of equal keys), the costly check
    # that the gap's returns lie behind the line for each in turn until one passes. The key's
    # fraction is below 1, so that order is by count first: the keys (their sse) are computed
    # per count, the highest first, for the pairs of that count only (rows npair.. of
    # ``pairs`` hold them: at most (w + 1)^2 of its (2 (w + 1))^2 rows are pairs)
    npair = 0
    for a in range(m):
        if side[a] != 0:
            continue
        for b in range(m):
            if side[b] != 1:
                continue
            nx, ny, c, ln = _line_through(px[a], py[a], px[b], py[b])
            if ln < 0.1:
                continue
            cnt = 0
            for q in range(m):
                cnt += 1 if abs(nx * px[q] + ny * py[q] - c) <= tol else 0
            pairs[npair, 0] = nx
            pairs[npair, 1] = ny
            pairs[npair, 2] = c
            pairs[npair, 3] = cnt
            npair += 1
    best_in = 0
    bnx = 0.0
    bny = 0.0
    bc = 0.0
    above = np.inf  # the counts >= this are done
    found = False
    while not found:
        top = -1.0
        for q in range(npair):
            v = pairs[q, 3]
            if v < above and v > top:
                top = v
        if top < 0.0:
            break
        above = top
        ng = 0
        for q in range(npair):
            key = np.inf
            if pairs[q, 3] == top:
                nx = pairs[q, 0]
                ny = pairs[q, 1]
                c = pairs[q, 2]
                sse = 0.0
                for e in range(m):
                    dd = abs(nx * px[e] + ny * py[e] - c)
                    sse += dd * dd if dd <= tol else 0.0
                key = -top + min(sse / (tol * tol * (m + 1)), 0.999)
                ng += 1
            pairs[npair + q, 0] = key
        for _ in range(ng):  # best first (selection: the first one usually passes)
            q0 = -1
            kmin = np.inf
            for q in range(npair):
                if pairs[npair + q, 0] < kmin:
                    kmin = pairs[npair + q, 0]
                    q0 = q
            if q0 < 0:
                break
            nx = pairs[q0, 0]
            ny = pairs[q0, 1]
            c = pairs[q0, 2]
            pairs[npair + q0, 0] = np.inf
            cl = c - (nx * lx + ny * ly)
            ok = True
            for ku in range(i + 1, ju):
                k = ku - n if ku >= n else ku
                if not valid[k]:
                    continue
                den = nx * u[k, 0] + ny * u[k, 1]
                if abs(den) < EPS:
                    continue
                t = cl / den
                if t > 0.0 and r[k] < t - seg_tol:
                    ok = False
                    break
            if ok:
                best_in = int(-math.floor(kmin))
                bnx = nx
                bny = ny
                bc = c
                found = True
                break
    # total least squares over the inliers
    sx = 0.0
    sy = 0.0
    cnt = 0
    for q in range(m):
        if abs(bnx * px[q] + bny * py[q] - bc) <= tol:
            sx += px[q]
            sy += py[q]
            cnt += 1
    mx = sx / cnt
    my = sy / cnt
    sxx = 0.0
    sxy = 0.0
    syy = 0.0
    for q in range(m):
        if abs(bnx * px[q] + bny * py[q] - bc) <= tol:
            dx = px[q] - mx
            dy = py[q] - my
            sxx += dx * dx
            sxy += dx * dy
            syy += dy * dy
    # direction of the largest spread
    th = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    nx = -math.sin(th)
    ny = math.cos(th)
    if nx * bnx + ny * bny < 0.0:
        nx = -nx
        ny = -ny
    return nx, ny, nx * mx + ny * my, best_in


@njit(cache=True)
def zone_beams(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float, ly: float,
               seg: np.ndarray, grow: float, inner_too: bool, tol: float, cos_min: float,
               cos_normal: float, unfold: np.ndarray, self_idx: int, max_bounces: int,
               bg: np.ndarray, out_k: np.ndarray, out_s: np.ndarray, out_t: np.ndarray,
               out_cls: np.ndarray, out_ref: np.ndarray, out_dir: np.ndarray) -> int:
    """Beams whose ray crosses the line of mirror segment ``seg`` (x1, y1, x2, y2) within
    ``grow`` beyond its ends (and, with ``inner_too``, on the segment itself), at an incidence
    with |cos| >= cos_min. Per beam: index, coordinate s along p1->p2 (0 at p1), range t to
    the crossing, class (0 in front of the line: occluded, 1 passes it by more than ``tol``,
    2 no return, 3 returns from the line itself: a wall there, 4 the same within
    acos(cos_normal) of normal incidence, where a mirror too returns its surface), and for
    class 1 the return
    reflected across the line (unfolded through ``unfold``, in which this mirror, if present,
    is row ``self_idx``, -1 none) and as measured. In order of beam; only the beams beam_span
    (``bg``) gives for the line within ``grow`` of the segment are looked at."""
    n = r.shape[0]
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < EPS:
        return 0
    dx = ex / ln
    dy = ey / ln
    nx = -dy
    ny = dx
    c = nx * seg[0] + ny * seg[1]
    cl = c - (nx * lx + ny * ly)
    m = 0
    s0, e0, s1, e1 = beam_span(seg[0] - grow * dx, seg[1] - grow * dy, seg[2] + grow * dx,
                               seg[3] + grow * dy, lx, ly, bg, n)
    for k in _span_beams(s0, e0, s1, e1):
        if m >= out_k.shape[0]:
            break
        ux = u[k, 0]
        uy = u[k, 1]
        den = nx * ux + ny * uy
        if abs(den) < cos_min:
            continue
        t = cl / den
        if t <= 0.0:
            continue
        hx = lx + t * ux
        hy = ly + t * uy
        s = dx * (hx - seg[0]) + dy * (hy - seg[1])
        if s < -grow or s > ln + grow:
            continue
        if not inner_too and 0.0 <= s <= ln:
            continue
        if not valid[k]:
            cls = 2
        elif r[k] > t + tol:
            cls = 1
        elif r[k] >= t - tol:
            # from the line itself: a wall, or a mirror seen head-on (it returns its
            # surface near normal incidence)
            cls = 4 if abs(den) >= cos_normal else 3
        else:
            cls = 0
        out_k[m] = k
        out_s[m] = s
        out_t[m] = t
        out_cls[m] = cls
        if cls == 1:
            px = lx + r[k] * ux
            py = ly + r[k] * uy
            rx = ux - 2.0 * den * nx
            ry = uy - 2.0 * den * ny
            if max_bounces > 1 and unfold.shape[0] > 0:
                qx, qy, _, _ = trace_ray(hx, hy, rx, ry, r[k] - t, unfold, self_idx,
                                         max_bounces - 1)
            else:
                qx = hx + (r[k] - t) * rx
                qy = hy + (r[k] - t) * ry
            out_ref[m, 0] = qx
            out_ref[m, 1] = qy
            if max_bounces > 0 and unfold.shape[0] > 0:
                px, py, _, _ = trace_ray(lx, ly, ux, uy, r[k], unfold, -1, max_bounces)
            out_dir[m, 0] = px
            out_dir[m, 1] = py
        else:
            out_ref[m, 0] = 0.0
            out_ref[m, 1] = 0.0
            out_dir[m, 0] = 0.0
            out_dir[m, 1] = 0.0
        m += 1
    return m


# -- batched versions: one call per scan instead of one per candidate ---------------------
@njit(cache=True)
def trace_ray_masked(ox: float, oy: float, dx: float, dy: float, length: float,
                     segs: np.ndarray, use: np.ndarray, max_bounces: int, skip: int = -1):
    """trace_ray over the segments with use[s] only (not ``skip`` for the first leg);
    returns the end point."""
    x, y, _, _ = _trace(ox, oy, dx, dy, length, segs, use, True, skip, max_bounces)
    return x, y


@njit(cache=True)
def batch_lines(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float, ly: float,
                cands: np.ndarray, w: int, tol: float, seg_tol: float, circular: bool,
                out: np.ndarray, fitted: np.ndarray) -> None:
    """Initial line (nx, ny, c) with c >= 0 of every candidate: fit_gap_line when at least 3
    returns fit, else the line through p_i and p_j; (0, 0, 0) when degenerate."""
    mp = 2 * (w + 1)
    _fit_lines(r, valid, u, lx, ly, cands, w, tol, seg_tol, circular, out, fitted,
               np.empty(mp, dtype=np.int64), np.empty(mp), np.empty(mp),
               np.empty((mp * mp, 4)))


@njit(cache=True)
def _fit_lines(r, valid, u, lx, ly, cands, w, tol, seg_tol, circular, out, fitted, side, px,
               py, pairs) -> None:
    """batch_lines with the scratch of _fit_gap_line passed in."""
    n = r.shape[0]
    for c in range(cands.shape[0]):
        i = cands[c, 0]
        ju = cands[c, 1]
        nx, ny, cc, k = _fit_gap_line(r, valid, u, lx, ly, i, ju, w, tol, seg_tol,
                                      circular, side, px, py, pairs)
        fitted[c] = k >= 3
        if k < 3:
            j = ju % n
            pix = lx + r[i] * u[i, 0]
            piy = ly + r[i] * u[i, 1]
            pjx = lx + r[j] * u[j, 0]
            pjy = ly + r[j] * u[j, 1]
            nx, ny, cc, ln = _line_through(pix, piy, pjx, pjy)
            if ln < EPS:
                nx = 0.0
                ny = 0.0
                cc = 0.0
        if cc < 0.0:
            nx = -nx
            ny = -ny
            cc = -cc
        out[c, 0] = nx
        out[c, 1] = ny
        out[c, 2] = cc


@njit(cache=True)
def _similar(nx: float, ny: float, c: float, seg: np.ndarray, cos_gate: float,
             dist_gate: float) -> bool:
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < EPS:
        return False
    if abs(nx * (-ey / ln) + ny * (ex / ln)) < cos_gate:
        return False
    return (abs(nx * seg[0] + ny * seg[1] - c) < dist_gate
            and abs(nx * seg[2] + ny * seg[3] - c) < dist_gate)


@njit(cache=True)
def batch_reflect(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float,
                  ly: float, cands: np.ndarray, lines: np.ndarray, which: np.ndarray,
                  tr_segs: np.ndarray, max_bounces: int, cos_gate: float, dist_gate: float,
                  out_ref: np.ndarray, out_dir: np.ndarray, out_raw: np.ndarray,
                  out_idx: np.ndarray, out_depth: np.ndarray, offsets: np.ndarray,
                  max_pts: int = 0) -> int:
    """reflect_gap for the candidates ``which`` (indices into cands / lines), the tracks in
    ``tr_segs`` (robot frame) serving as further mirrors except those on the candidate's
    own line. Points of candidate which[q] are out_*[offsets[q]:offsets[q + 1]]: reflected,
    as measured but unfolded through the tracks (out_dir), as measured (out_raw);
    out_depth: how far behind the line the return lies (0 in front of it). With ``max_pts``
    > 0 a long gap is thinned to about that many returns (evenly spaced)."""
    n = r.shape[0]
    nt = tr_segs.shape[0]
    # row 0: the candidate's own line (a ray may come back to it after another mirror, as
    # between facing mirrors); rows 1..: the tracks
    segs = np.empty((nt + 1, 4))
    use = np.empty(nt + 1, dtype=np.bool_)
    for s in range(nt):
        segs[s + 1] = tr_segs[s]
    m = 0
    cap = out_ref.shape[0]
    for q in range(which.shape[0]):
        offsets[q] = m
        c = which[q]
        nx = lines[c, 0]
        ny = lines[c, 1]
        cc = lines[c, 2]
        if nx == 0.0 and ny == 0.0:
            continue
        any_use = False
        use[0] = True
        for s in range(nt):
            use[s + 1] = not _similar(nx, ny, cc, tr_segs[s], cos_gate, dist_gate)
            any_use = any_use or use[s + 1]
        # the line, long: beyond the mirror's ends a ray meets the wall and returns there
        segs[0, 0] = cc * nx + 50.0 * ny
        segs[0, 1] = cc * ny - 50.0 * nx
        segs[0, 2] = cc * nx - 50.0 * ny
        segs[0, 3] = cc * ny + 50.0 * nx
        unfold = max_bounces > 1
        cl = cc - (nx * lx + ny * ly)
        i = cands[c, 0]
        ju = cands[c, 1]
        stride = 1
        if max_pts > 0:
            nv = 0
            for ku in range(i + 1, ju):
                if valid[ku % n]:
                    nv += 1
            stride = max(1, (nv + max_pts - 1) // max_pts)
        seen = -1
        for ku in range(i + 1, ju):
            k = ku % n
            if not valid[k]:
                continue
            seen += 1
            if seen % stride:
                continue
            if m >= cap:
                break
            ux = u[k, 0]
            uy = u[k, 1]
            px = lx + r[k] * ux
            py = ly + r[k] * uy
            den = nx * ux + ny * uy
            t = cl / den if abs(den) > EPS else -1.0
            depth = 0.0
            if t <= 0.0 or t >= r[k]:
                qx = px
                qy = py
            else:
                depth = r[k] - t
                hx = lx + t * ux
                hy = ly + t * uy
                rx = ux - 2.0 * den * nx
                ry = uy - 2.0 * den * ny
                if unfold:
                    qx, qy = trace_ray_masked(hx, hy, rx, ry, r[k] - t, segs, use,
                                              max_bounces - 1, 0)
                else:
                    qx = hx + (r[k] - t) * rx
                    qy = hy + (r[k] - t) * ry
            out_raw[m, 0] = px
            out_raw[m, 1] = py
            if any_use and max_bounces > 0:
                use[0] = False  # as measured: without this candidate
                px, py = trace_ray_masked(lx, ly, ux, uy, r[k], segs, use, max_bounces)
                use[0] = True
            out_ref[m, 0] = qx
            out_ref[m, 1] = qy
            out_dir[m, 0] = px
            out_dir[m, 1] = py
            out_idx[m] = k
            out_depth[m] = depth
            m += 1
    offsets[which.shape[0]] = m
    return m


@njit(cache=True)
def batch_zones(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float,
                ly: float, tr_segs: np.ndarray, tr_conf: np.ndarray, grow: float, tol: float,
                cos_min: float, cos_normal: float, max_bounces: int, bg: np.ndarray,
                out_k: np.ndarray, out_s: np.ndarray, out_t: np.ndarray, out_cls: np.ndarray,
                out_ref: np.ndarray, out_dir: np.ndarray, offsets: np.ndarray) -> int:
    """zone_beams for every track (the other confirmed tracks unfold), concatenated; track
    q's entries are out_*[offsets[q]:offsets[q + 1]]."""
    nt = tr_segs.shape[0]
    use = np.empty(nt, dtype=np.bool_)
    m = 0
    for q in range(nt):
        offsets[q] = m
        # unfold through the confirmed tracks, this one first (a ray may come back to it
        # after another mirror; it starts on it, so it is skipped for the first leg)
        cnt = 1
        for s in range(nt):
            use[s] = tr_conf[s] and s != q
            if use[s]:
                cnt += 1
        unfold = np.empty((cnt, 4))
        unfold[0] = tr_segs[q]
        cnt = 1
        for s in range(nt):
            if use[s]:
                unfold[cnt] = tr_segs[s]
                cnt += 1
        if max_bounces <= 1:
            unfold = np.empty((0, 4))
        k = zone_beams(r, valid, u, lx, ly, tr_segs[q], grow, not tr_conf[q], tol,
                       cos_min, cos_normal, unfold, 0, max_bounces, bg, out_k[m:], out_s[m:],
                       out_t[m:], out_cls[m:], out_ref[m:], out_dir[m:])
        m += k
    offsets[nt] = m
    return m


@njit(cache=True)
def robust_end(q: np.ndarray, p: np.ndarray, tx: float, ty: float, sign: float,
               fallback: float, k: int, mid_near: float, w_good: float, w_rel: float
               ) -> float:
    """One end of a track along sign * (tx, ty) from its inner (q) and outer (p) end
    observations (x, y, weight); see mirror_pre.tracking.Track.ends. f(e) = #(q > e) -
    #(p < e) is evaluated on the gaps between the distinct sorted values (one merge sweep:
    f only falls along it)."""
    nq = q.shape[0]
    if nq == 0:
        return fallback
    w_best = 0.0
    for a in range(nq):
        w_best = max(w_best, q[a, 2])
    for a in range(p.shape[0]):
        w_best = max(w_best, p[a, 2])
    w_min = min(w_good, w_rel * w_best)
    qv = np.empty(nq)
    m = 0
    for a in range(nq):
        if q[a, 2] >= w_min:
            qv[m] = sign * (tx * q[a, 0] + ty * q[a, 1])
            m += 1
    if m == 0:
        return fallback
    qs = qv[:m]
    sort_small(qs)
    kk = min(k, m)
    bound = qs[m - kk]
    pv = np.empty(max(p.shape[0], 1))
    npv = 0
    for a in range(p.shape[0]):
        if p[a, 2] >= w_min:
            v = sign * (tx * p[a, 0] + ty * p[a, 1])
            if v >= bound - mid_near:
                pv[npv] = v
                npv += 1
    if npv == 0:
        return bound
    ps = pv[:npv]
    sort_small(ps)
    return _balance(qs, m, ps, npv)


@njit(cache=True)
def _balance(qs: np.ndarray, m: int, ps: np.ndarray, npv: int) -> float:
    """robust_end's crossing of f(e) = #(q > e) - #(p < e) for sorted qs[:m], ps[:npv]
    (both non-empty)."""
    # sweep the merged values; after each run of equal values x (the value below the gap)
    # f = (m - q's consumed) - p's consumed
    iq = 0
    ip = 0
    have_zero = False
    lo = 0.0
    hi = 0.0
    first = min(qs[0], ps[0])
    while iq < m or ip < npv:
        if ip >= npv or (iq < m and qs[iq] <= ps[ip]):
            x = qs[iq]
        else:
            x = ps[ip]
        while iq < m and qs[iq] == x:
            iq += 1
        while ip < npv and ps[ip] == x:
            ip += 1
        f = (m - iq) - ip
        if f == 0:
            if not have_zero:
                have_zero = True
                lo = x
            # the value above this gap (the last value above the last gap)
            if iq < m or ip < npv:
                if ip >= npv or (iq < m and qs[iq] <= ps[ip]):
                    hi = qs[iq]
                else:
                    hi = ps[ip]
            else:
                hi = x
        elif f < 0:
            if have_zero:
                break
            return x
    if have_zero:
        return 0.5 * (lo + hi)
    return first


@njit(cache=True)
def sort_projections(pts: np.ndarray, order: np.ndarray, n_prev: int, tx: float, ty: float,
                     sign: float, vals: np.ndarray) -> None:
    """vals[:n] = the sorted sign * (t . pts[a]) of the n = len(pts) points, order[:n] the
    permutation: the one of the previous call (over its n_prev points; new points at the
    end) insertion-sorted, which is O(n) when the line moved little since."""
    n = pts.shape[0]
    for a in range(min(n_prev, n), n):
        order[a] = a
    for i in range(n):
        a = order[i]
        vals[i] = sign * (tx * pts[a, 0] + ty * pts[a, 1])
    for i in range(1, n):
        v = vals[i]
        o = order[i]
        j = i - 1
        while j >= 0 and vals[j] > v:
            vals[j + 1] = vals[j]
            order[j + 1] = order[j]
            j -= 1
        vals[j + 1] = v
        order[j + 1] = o


@njit(cache=True)
def robust_end_ordered(q: np.ndarray, oq: np.ndarray, nq_prev: int, p: np.ndarray,
                       op: np.ndarray, np_prev: int, tx: float, ty: float, sign: float,
                       fallback: float, k: int, mid_near: float, w_good: float, w_rel: float
                       ) -> float:
    """robust_end with the points kept sorted between calls (sort_projections: oq, op the
    permutations of q and p as last sorted, over nq_prev / np_prev points). The same
    result."""
    nq = q.shape[0]
    npp = p.shape[0]
    if nq == 0:
        return fallback
    w_best = 0.0
    for a in range(nq):
        w_best = max(w_best, q[a, 2])
    for a in range(npp):
        w_best = max(w_best, p[a, 2])
    w_min = min(w_good, w_rel * w_best)
    vq = np.empty(nq)
    sort_projections(q, oq, nq_prev, tx, ty, sign, vq)
    m = 0
    for i in range(nq):
        if q[oq[i], 2] >= w_min:
            vq[m] = vq[i]
            m += 1
    if m == 0:
        return fallback
    bound = vq[m - min(k, m)]
    vp = np.empty(max(npp, 1))
    sort_projections(p, op, np_prev, tx, ty, sign, vp)
    npv = 0
    for i in range(npp):
        if p[op[i], 2] >= w_min and vp[i] >= bound - mid_near:
            vp[npv] = vp[i]
            npv += 1
    if npv == 0:
        return bound
    return _balance(vq, m, vp, npv)


@njit(cache=True)
def grow_runs(tr_segs: np.ndarray, tr_conf: np.ndarray, offsets: np.ndarray, zk: np.ndarray,
              zs: np.ndarray, zcls: np.ndarray, ok: np.ndarray, neutral: np.ndarray,
              step: float, min_ok: int, max_fail: int, out_fold: np.ndarray,
              out_ev: np.ndarray) -> int:
    """The run logic of MirrorStage._grow for every track and both ends (see there).
    out_fold (zone entries, bool): beams to fold; out_ev (2 * tracks, 4): per track and side
    (side +1 first) whether it grew, the zone entry of the last verified beam and of the
    outer return (-1 none). Returns the number of grow events."""
    nt = tr_segs.shape[0]
    m = zs.shape[0]
    for a in range(m):
        out_fold[a] = False
    n_ev = 0
    for q in range(nt):
        a0 = offsets[q]
        a1 = offsets[q + 1]
        seg = tr_segs[q]
        ln = math.sqrt((seg[2] - seg[0]) ** 2 + (seg[3] - seg[1]) ** 2)
        if not tr_conf[q]:
            for a in range(a0, a1):
                if ok[a] and 0.0 <= zs[a] <= ln:
                    out_fold[a] = True
        for si in range(2):
            side = 1.0 if si == 0 else -1.0
            row = 2 * q + si
            out_ev[row, 0] = 0
            out_ev[row, 1] = -1
            out_ev[row, 2] = -1
            out_ev[row, 3] = 0
            # entries beyond this end, nearest first
            cnt = 0
            for a in range(a0, a1):
                if (side > 0 and zs[a] > ln) or (side < 0 and zs[a] < 0.0):
                    cnt += 1
            if cnt == 0:
                continue
            idx = np.empty(cnt, dtype=np.int64)
            key = np.empty(cnt)
            cnt = 0
            for a in range(a0, a1):
                if (side > 0 and zs[a] > ln) or (side < 0 and zs[a] < 0.0):
                    idx[cnt] = a
                    key[cnt] = zs[a] * side
                    cnt += 1
            order = idx[argsort_small(key)]
            prev = ln if side > 0 else 0.0
            run_end = 0  # entries of order[:run_end] that are committed
            n_ok = 0
            fails = 0
            last_ok = -1
            outer = -1
            pend = 0
            for oi in range(cnt):
                a = order[oi]
                if abs(zs[a] - prev) > step:
                    break
                c = zcls[a]
                if c == 0:
                    continue
                prev = zs[a]
                if c == 1 and ok[a]:
                    run_end = oi + 1
                    n_ok += 1
                    fails = 0
                    last_ok = a
                    pend = 0
                elif c == 2 or c == 4 or neutral[a]:
                    pend += 1
                elif c == 1:
                    fails += 1
                    pend += 1
                    if fails > max_fail:
                        break
                else:
                    if pend == 0:
                        outer = a
                    break
            if n_ok < min_ok:
                continue
            for oi in range(run_end):
                a = order[oi]
                if zcls[a] != 0:
                    out_fold[a] = True
            out_ev[row, 0] = 1
            out_ev[row, 1] = last_ok
            out_ev[row, 2] = outer
            n_ev += 1
    return n_ev


@njit(cache=True)
def segs_to_robot(segs: np.ndarray, pose: np.ndarray, margin: float) -> np.ndarray:
    """Map-frame segments (m, 4) in the robot frame of ``pose``, each extended by
    ``margin`` at both ends."""
    out = np.empty((segs.shape[0], 4))
    segs_to_robot_into(segs, segs.shape[0], pose, margin, out)
    return out


@njit(cache=True)
def segs_to_robot_into(segs: np.ndarray, m: int, pose: np.ndarray, margin: float,
                       out: np.ndarray) -> None:
    """segs_to_robot of the first ``m`` rows into ``out`` (may be ``segs`` itself)."""
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    for q in range(m):
        for e in range(2):
            dx = segs[q, 2 * e] - pose[0]
            dy = segs[q, 2 * e + 1] - pose[1]
            out[q, 2 * e] = c * dx + s * dy
            out[q, 2 * e + 1] = -s * dx + c * dy
        if margin > 0.0:
            ex = out[q, 2] - out[q, 0]
            ey = out[q, 3] - out[q, 1]
            ln = math.sqrt(ex * ex + ey * ey)
            if ln > 0.0:
                ex /= ln
                ey /= ln
                out[q, 0] -= margin * ex
                out[q, 1] -= margin * ey
                out[q, 2] += margin * ex
                out[q, 3] += margin * ey
