"""numba kernels of the zones beside the tracked mirrors: the beams crossing a mirror's line
near or beyond its ends, classified (zone_beams; every track: batch_zones), and the run logic
that grows a track along them (grow_runs, for MirrorStage._grow). Conventions in
:mod:`mirror_pre.kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .crossings import _span_beams, beam_span, trace_ray
from .kernels_common import EPS, argsort_small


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
